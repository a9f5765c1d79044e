"""The single-joint study of thesis Section 2.4.1 (Figs. 2.6-2.11) and the state-space figures
(Figs. 2.1, 2.4, 2.5).

One joint (q in [-2, 2] rad, v_max 5 rad/s, a_max 10 rad/s^2, dt 0.1 s) always asks for the
largest acceleration toward its upper bound; the filter (naive, viability or robust bounds) cuts it
to ``ub`` and a disturbance in ``[-w_max, w_max]`` (uniform random, constant ``+w_max``, or
``w_max sign(v)``) is added, held over each period.

The study runs as a Drake diagram (constant request -> :class:`RobustViabilityFilter` -> the ideal
acceleration plant ``q'' = a + w``, with a :class:`HeldDisturbance`); every step of the diagram is
checked against the exact double-integrator step and the bounds (``diagram_step_consistency``).
:func:`simulate_loop` is the same study as a plain numpy loop, for fast checks.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from robust_dexterity.models.checks import check_count, check_finite, check_positive, check_range
from robust_dexterity.sims.common import pyplot, save_figure, save_replay

# The same violation table as the Baxter studies (one line per method).
from robust_dexterity.sims.viability.plant import (
    PLANTS,
    add_acceleration_plant,
    check_plant_kind,
    fixed_step_rk2,
    single_joint_model,
)
from robust_dexterity.sims.viability.tables import ViolationRow, format_table
from robust_dexterity.synthesis.viability import (
    DISTURBANCES,
    METHODS,
    JointLimits,
    acceleration_bounds,
    check_discrete_time_condition,
    disturbance,
    is_viable,
    step_double_integrator,
    step_violations,
    upper_bound_terms,
    violation_summary,
)
from robust_dexterity.systems.acceleration_plant import HeldDisturbance
from robust_dexterity.systems.viability_filter import RobustViabilityFilter, ViabilityFilterParams

STUDY_DISTURBANCES = ("random", "max", "sign")  # Figs. 2.6-2.7, 2.8-2.9, 2.10-2.11
# Position/velocity excesses below this are rounding, not violations (rad, rad/s).


@dataclass
class JointStudyParams:
    """Section 2.4.1: one joint pushed toward its upper bound."""

    q_min: float = -2.0  # rad
    q_max: float = 2.0  # rad
    v_max: float = 5.0  # rad/s
    a_max: float = 10.0  # rad/s^2 (the thesis' value in Sec. 2.3.3 and its code)
    dt: float = 0.1  # s, control period
    w_ratio: float = 1.0 / 3.0  # w_max = w_ratio a_max, the largest (2.14) admits
    steps: int = 100  # 10 s
    q0: float = 0.0
    v0: float = 0.0
    seed: int = 0  # for the random disturbance

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"steps = {self.steps} must be a positive integer")
        check_range("w_ratio", self.w_ratio, 0.0, 1.0, open_high=True)
        check_positive("dt", self.dt, "s")
        check_finite("q0", self.q0, "rad")
        check_finite("v0", self.v0, "rad/s")
        check_count("seed", self.seed, minimum=0)
        limits = self.limits  # validates the limits
        if not bool(is_viable(self.q0, self.v0, limits, self.w_max)):
            raise ValueError(
                f"initial state (q0, v0) = ({self.q0}, {self.v0}) is outside the robust kernel"
            )

    @property
    def limits(self) -> JointLimits:
        return JointLimits(self.q_min, self.q_max, self.v_max, self.a_max)

    @property
    def w_max(self) -> float:
        return self.w_ratio * self.a_max


@dataclass
class JointRun:
    """One simulated run; arrays over control steps (``q``, ``v``: steps + 1 samples)."""

    method: str
    disturbance: str
    plant: str  # "ideal" or "multibody"
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray  # command held over step k
    w: np.ndarray  # disturbance held over step k
    lb: np.ndarray
    ub: np.ndarray


# ------------------------------------------------------------------------------------------------
# Simulation: the numpy loop and the Drake diagram
# ------------------------------------------------------------------------------------------------


def simulate_loop(params: JointStudyParams, method: str, kind: str) -> JointRun:
    """The ideal discrete-time double integrator stepped in numpy."""
    limits, dt, w_max = params.limits, params.dt, params.w_max
    rng = np.random.default_rng(params.seed)
    n = int(params.steps)
    q, v = np.zeros(n + 1), np.zeros(n + 1)
    a, w, lb, ub = (np.zeros(n) for _ in range(4))
    q[0], v[0] = params.q0, params.v0
    for k in range(n):
        low, high = acceleration_bounds(q[k], v[k], limits, dt, w_max, method)
        lb[k], ub[k] = low[0], high[0]
        a[k] = ub[k]  # the largest admissible acceleration toward the upper bound
        w[k] = disturbance(kind, w_max, np.array([v[k]]), rng)[0]
        q[k + 1], v[k + 1] = step_double_integrator(q[k], v[k], a[k] + w[k], dt)
    return JointRun(method, kind, "ideal", dt * np.arange(n + 1), q, v, a, w, lb, ub)


@dataclass
class JointDiagramHandles:
    filter: object
    plant: object
    disturbance: object
    state_log: object
    command_log: object
    bounds_log: object
    disturbance_log: object
    plant_kind: str


def _add_plant(builder, params: JointStudyParams, plant_kind: str, meshcat):
    """The joint, the station of ``plant.py``: ``ideal`` ``q'' = a + w`` or ``multibody``, the
    one-link continuous ``MultibodyPlant`` of ``models/single_joint.sdf`` driven by the
    inverse-dynamics torque ``M (a + w)`` held over the period."""
    return add_acceleration_plant(
        builder,
        plant_kind,
        q0=[params.q0],
        v0=[params.v0],
        model=single_joint_model,
        torque_period=params.dt,
        meshcat=meshcat,
        name="joint",
    )


def build_joint_diagram(
    params: JointStudyParams, method: str, kind: str, plant_kind: str = "ideal", meshcat=None
):
    """Constant request a_max -> RobustViabilityFilter -> the joint (ideal or multibody), with
    the held disturbance. Returns ``(diagram, handles)``; the logs sample every control period.
    """

    check_plant_kind(plant_kind)
    builder = DiagramBuilder()
    dt = params.dt
    filt = builder.AddNamedSystem(
        "viability_filter",
        RobustViabilityFilter(ViabilityFilterParams(params.limits, dt, params.w_max, method)),
    )
    # Asking for a_max means "the largest admissible acceleration": the filter returns ub.
    request = builder.AddNamedSystem("request", ConstantVectorSource([params.a_max]))
    push = builder.AddNamedSystem(
        "disturbance", HeldDisturbance([params.w_max], dt, kind, seed=params.seed)
    )
    station = _add_plant(builder, params, plant_kind, meshcat)
    state, acceleration_in, disturbance_in = (
        station.state,
        station.acceleration,
        station.disturbance,
    )
    builder.Connect(request.get_output_port(), filt.GetInputPort("desired_acceleration"))
    builder.Connect(state, filt.GetInputPort("state"))
    builder.Connect(state, push.GetInputPort("state"))
    builder.Connect(filt.GetOutputPort("acceleration"), acceleration_in)
    builder.Connect(push.GetOutputPort("disturbance"), disturbance_in)
    handles = JointDiagramHandles(
        filter=filt,
        plant=station.plant,
        disturbance=push,
        state_log=LogVectorOutput(state, builder, dt),
        command_log=LogVectorOutput(filt.GetOutputPort("acceleration"), builder, dt),
        bounds_log=LogVectorOutput(filt.GetOutputPort("bounds"), builder, dt),
        disturbance_log=LogVectorOutput(push.GetOutputPort("disturbance"), builder, dt),
        plant_kind=plant_kind,
    )
    return builder.Build(), handles


def simulate_diagram(
    params: JointStudyParams,
    method: str,
    kind: str,
    plant_kind: str = "ideal",
    meshcat=None,
    replay: Path | None = None,
) -> JointRun:
    """Runs :func:`build_joint_diagram`. Both plants are continuous and integrated by fixed-step
    RK2 with the control period as step: exact for an acceleration constant over each period.
    With ``meshcat`` (multibody only) the run is recorded and, with ``replay``, saved as a
    self-contained HTML file."""

    diagram, handles = build_joint_diagram(params, method, kind, plant_kind, meshcat)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(fixed_step_rk2(params.dt), simulator)
    if plant_kind == "multibody":
        plant_context = handles.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
        handles.plant.SetPositionsAndVelocities(plant_context, [params.q0, params.v0])
    simulator.Initialize()
    recording = meshcat is not None and plant_kind == "multibody"
    if recording:
        meshcat.StartRecording(set_visualizations_while_recording=True)
    n = int(params.steps)
    simulator.AdvanceTo(n * params.dt)
    if recording:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        if replay is not None:
            save_replay(meshcat, replay)
    context = simulator.get_context()

    def data(logger):
        return logger.FindLog(context).data()

    # A periodic log at t_k is written before the discrete updates at t_k, so column k + 1 of the
    # command, bounds and disturbance logs is what was held over step k.
    x = data(handles.state_log)
    a, bounds, w = (
        data(handles.command_log),
        data(handles.bounds_log),
        data(handles.disturbance_log),
    )
    return JointRun(
        method,
        kind,
        plant_kind,
        params.dt * np.arange(n + 1),
        q=x[0, : n + 1],
        v=x[1, : n + 1],
        a=a[0, 1 : n + 1],
        w=w[0, 1 : n + 1],
        lb=bounds[0, 1 : n + 1],
        ub=bounds[1, 1 : n + 1],
    )


def step_consistency(run: JointRun, params: JointStudyParams) -> float:
    """Largest per-step difference between the diagram and the math it implements: the plant's
    next state vs the exact double-integrator step from its state with its held ``a + w``, and
    the filter's bounds vs :func:`acceleration_bounds` at its state.

    (Whole trajectories of diagram and numpy loop need not agree: the velocity-sign disturbance
    and the naive bounds are discontinuous, so an ulp of integration rounding at v = 0 can send
    them different ways.)
    """
    q_next, v_next = step_double_integrator(run.q[:-1], run.v[:-1], run.a + run.w, params.dt)
    lb, ub = acceleration_bounds(
        run.q[:-1], run.v[:-1], params.limits, params.dt, params.w_max, run.method
    )
    return float(
        max(
            np.max(np.abs(q_next - run.q[1:])),
            np.max(np.abs(v_next - run.v[1:])),
            np.max(np.abs(lb - run.lb)),
            np.max(np.abs(ub - run.ub)),
            np.max(np.abs(run.a - run.ub)),
        )
    )


def violation_metrics(run: JointRun, params: JointStudyParams) -> dict:
    """Largest position violation at any instant (exact within each step), largest velocity
    violation, and the number of control steps with either (``synthesis.viability``'s metric)."""
    position, velocity = step_violations(run.q, run.v, run.a + run.w, params.limits, params.dt)
    return {
        **violation_summary(position, velocity),
        "worst_joint": None,
        "max_position": float(run.q.max()),
    }


# ------------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------------

METHOD_STYLE = {
    "naive": dict(color="tab:red", label="naive (1.2)"),
    "viability": dict(color="tab:orange", label="viability (Del Prete 2018)"),
    "robust": dict(color="tab:blue", label="robust (Alg. 3-4)"),
}
DISTURBANCE_TITLE = {
    "random": "uniform random w in [-w_max, w_max] (Figs. 2.6, 2.7)",
    "max": "constant w = +w_max (Figs. 2.8, 2.9)",
    "sign": "w = w_max sign(v) (Figs. 2.10, 2.11)",
    "min": "constant w = -w_max",
}


def kernel_boundary(limits: JointLimits, w_max: float, samples: int = 400):
    """The robust kernel's boundary (2.5)-(2.7) as a closed polyline ``(q, v)``."""
    q = np.linspace(limits.q_min[0], limits.q_max[0], samples)
    braking = 2.0 * (limits.a_max[0] - w_max)
    v_up = np.minimum(limits.v_max[0], np.sqrt(braking * (limits.q_max[0] - q)))
    v_down = -np.minimum(limits.v_max[0], np.sqrt(braking * (q - limits.q_min[0])))
    return np.concatenate([q, q[::-1], q[:1]]), np.concatenate([v_up, v_down[::-1], v_up[:1]])


def plot_time(runs: dict[str, JointRun], params: JointStudyParams, path: Path) -> Path:
    """Position, velocity and command over time for each method (Figs. 2.6-2.11)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    first = next(iter(runs.values()))
    kind = first.disturbance
    for method, run in runs.items():
        style = METHOD_STYLE[method]
        axes[0].plot(run.t, run.q, **style)
        axes[1].plot(run.t, run.v, **style)
        axes[2].step(run.t[:-1], run.a, where="post", color=style["color"], label=style["label"])
    for ax, bound, name in (
        (axes[0], (params.q_min, params.q_max), "q [rad]"),
        (axes[1], (-params.v_max, params.v_max), "v [rad/s]"),
        (axes[2], (-params.a_max, params.a_max), "command u = ub [rad/s^2]"),
    ):
        for b in bound:
            ax.axhline(b, color="k", linestyle="--", linewidth=0.8)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8)
    axes[2].set_xlabel("t [s]")
    fig.suptitle(
        f"Single joint toward q_max, {DISTURBANCE_TITLE[kind]}, w_max = {params.w_max:.3g}\n"
        f"{PLANT_TITLE[first.plant]}"
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path


def plot_state_space(runs: dict[str, JointRun], params: JointStudyParams, path: Path) -> Path:
    """Trajectories in (q, v) with the nominal and robust kernel boundaries."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5.5))
    limits = params.limits
    for w, style in ((0.0, ":"), (params.w_max, "-")):
        qb, vb = kernel_boundary(limits, w)
        ax.plot(qb, vb, color="k", linestyle=style, linewidth=1, label=f"kernel, w_max = {w:.3g}")
    first = next(iter(runs.values()))
    for method, run in runs.items():
        ax.plot(run.q, run.v, marker=".", markersize=3, linewidth=0.8, **METHOD_STYLE[method])
    ax.set_xlabel("q [rad]")
    ax.set_ylabel("v [rad/s]")
    ax.set_title(f"State space, {DISTURBANCE_TITLE[first.disturbance]}\n{PLANT_TITLE[first.plant]}")
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path


def plot_kernels_fig_2_1(path: Path) -> Path:
    """Fig. 2.1: the kernel without disturbance and with w = a_max / 3 (q in [-0.5, 0.5],
    v_max 10, a_max 5)."""
    plt = pyplot()
    limits = JointLimits(-0.5, 0.5, 10.0, 5.0)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for w, style, label in ((0.0, "--", "w = 0"), (5.0 / 3.0, "-", "w = a_max / 3")):
        qb, vb = kernel_boundary(limits, w)
        ax.plot(qb, vb, style, label=label)
    ax.axhline(10.0, color="grey", linewidth=0.8)
    ax.axhline(-10.0, color="grey", linewidth=0.8)
    ax.set_xlabel("q [rad]")
    ax.set_ylabel("v [rad/s]")
    ax.set_title("Fig. 2.1: viability kernel, q in [-0.5, 0.5], v_max 10, a_max 5")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path


REGION_NAMES = (
    "0 unreachable (outside X)",
    "1 not viable",
    "2 position (2.33)",
    "3 velocity (2.45)",
    "4 a_max",
    "5 viability (2.46)",
)


def region_map(limits: JointLimits, dt: float, w_max: float, samples: int = 301):
    """Which upper bound dominates at each state (Figs. 2.4, 2.5): region index per grid cell."""
    q = np.linspace(limits.q_min[0] - 0.1, limits.q_max[0] + 0.1, samples)
    v = np.linspace(-1.25 * limits.v_max[0], 1.25 * limits.v_max[0], samples)
    Q, V = np.meshgrid(q, v)
    terms = upper_bound_terms(Q, V, limits, dt, w_max)
    stacked = np.stack([terms.position, terms.velocity, terms.actuator, terms.viability])
    region = 2 + np.argmin(stacked, axis=0)
    region = np.where(is_viable(Q, V, limits, w_max), region, 1)
    feasible = (Q >= limits.q_min) & (Q <= limits.q_max) & (np.abs(V) <= limits.v_max)
    return q, v, np.where(feasible, region, 0)


def plot_region_maps(path: Path) -> Path:
    """Figs. 2.4 and 2.5: q in [-0.5, 0.5], v_max 2, a_max 10, dt 0.1; w = 0 and w = a_max / 3
    (the caption's "w = v_max / 3" is a typo for a_max / 3)."""
    plt = pyplot()
    from matplotlib.colors import ListedColormap

    limits = JointLimits(-0.5, 0.5, 2.0, 10.0)
    colors = ListedColormap(["#dddddd", "#888888", "#4c72b0", "#55a868", "#c44e52", "#dd8452"])
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    for ax, w, title in (
        (axes[0], 0.0, "Fig. 2.4: w = 0"),
        (axes[1], 10.0 / 3, "Fig. 2.5: w = a_max/3"),
    ):
        check_discrete_time_condition(limits, 0.1, w)
        q, v, region = region_map(limits, 0.1, w)
        ax.pcolormesh(q, v, region, cmap=colors, vmin=-0.5, vmax=5.5, shading="nearest")
        ax.set_title(title)
        ax.set_xlabel("q [rad]")
    axes[0].set_ylabel("v [rad/s]")
    handles = [plt.Rectangle((0, 0), 1, 1, color=colors(i)) for i in range(6)]
    fig.legend(handles, REGION_NAMES, loc="lower center", ncol=6, fontsize=8)
    fig.suptitle("Which acceleration upper bound dominates (q in [-0.5, 0.5], v_max 2, a_max 10)")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    save_figure(fig, path, dpi=120)
    return path


# ------------------------------------------------------------------------------------------------
# The study
# ------------------------------------------------------------------------------------------------


@dataclass
class JointViolationRow(ViolationRow):
    """A method's line of the single joint's table, with the largest position reached."""

    max_position: float = 0.0  # rad


@dataclass
class JointStudyResult:
    """:func:`run_study`'s result (its JSON: ``single_joint.json``)."""

    scenario: str  # "single_joint"
    params: dict  # dataclasses.asdict(JointStudyParams) and w_max
    # tables[plant][disturbance][method]
    tables: dict[str, dict[str, dict[str, JointViolationRow]]]
    diagram_step_consistency: dict[str, float]  # largest per-step difference, per plant
    figures: list[Path] = field(default_factory=list)
    replays: list[Path] = field(default_factory=list)


def run_study(
    params: JointStudyParams | None = None,
    methods=METHODS,
    disturbances=STUDY_DISTURBANCES,
    out_dir: Path | None = None,
    figures: bool = True,
    progress: bool = False,
    plants=PLANTS,
    meshcat=None,
) -> JointStudyResult:
    """Every method under every disturbance on each plant, as Drake diagrams, each step checked
    against the exact double integrator and the bounds.

    Returns ``tables[plant][disturbance][method]`` (violation metrics), the largest per-step
    inconsistency per plant, and the figure (and, with ``meshcat``, replay) paths.
    """
    params = params or JointStudyParams()
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"method = {m!r}; valid: {', '.join(METHODS)}")
    for d in disturbances:
        if d not in DISTURBANCES:
            raise ValueError(f"disturbance = {d!r}; valid: {', '.join(DISTURBANCES)}")
    for plant in plants:
        if plant not in PLANTS:
            raise ValueError(f"plant = {plant!r}; valid: {', '.join(PLANTS)}")
    check_discrete_time_condition(params.limits, params.dt, params.w_max)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
    tables: dict[str, dict[str, dict[str, JointViolationRow]]] = {}
    runs: dict[str, dict[str, dict[str, JointRun]]] = {}
    consistency: dict[str, float] = {}
    replays: list[Path] = []
    cases = [(p, d, m) for p in plants for d in disturbances for m in methods]
    iterator = cases
    if progress:
        from tqdm import tqdm

        iterator = tqdm(cases, desc="single joint", file=sys.stderr, leave=False)
    for plant, kind, method in iterator:
        replay = None
        if meshcat is not None and plant == "multibody" and out_dir is not None:
            replay = out_dir / f"joint_{kind}_{method}_replay.html"
            meshcat.Delete()
            meshcat.DeleteRecording()
        run = simulate_diagram(params, method, kind, plant, meshcat, replay)
        if replay is not None:
            replays.append(replay)
        consistency[plant] = max(consistency.get(plant, 0.0), step_consistency(run, params))
        runs.setdefault(plant, {}).setdefault(kind, {})[method] = run
        row = JointViolationRow(**violation_metrics(run, params))
        tables.setdefault(plant, {}).setdefault(kind, {})[method] = row
    result = JointStudyResult(
        scenario="single_joint",
        params={**dataclasses.asdict(params), "w_max": params.w_max},
        tables=tables,
        diagram_step_consistency=consistency,
        replays=replays,
    )
    if figures and out_dir is not None:
        for plant, by_kind in runs.items():
            for kind, by_method in by_kind.items():
                result.figures.append(
                    plot_time(by_method, params, out_dir / f"joint_{plant}_time_{kind}.png")
                )
                result.figures.append(
                    plot_state_space(
                        by_method, params, out_dir / f"joint_{plant}_state_space_{kind}.png"
                    )
                )
        result.figures.append(plot_kernels_fig_2_1(out_dir / "kernel_fig2_1.png"))
        result.figures.append(plot_region_maps(out_dir / "region_map_fig2_4_2_5.png"))
    return result


PLANT_TITLE = {
    "ideal": "ideal plant q'' = a + w",
    "multibody": "one-link MultibodyPlant, held inverse-dynamics torque",
}


def print_tables(result: JointStudyResult, file=None) -> None:
    file = file or sys.stdout
    p = result.params
    for plant, by_kind in result.tables.items():
        for kind, rows in by_kind.items():
            title = (
                f"single joint, {PLANT_TITLE[plant]}, disturbance {kind}, w_max = "
                f"{p['w_max']:.4g} (q in [{p['q_min']}, {p['q_max']}], v_max {p['v_max']}, "
                f"a_max {p['a_max']}, dt {p['dt']}, {p['steps']} steps)"
            )
            print(format_table(title, rows), file=file)
        print(
            f"  {plant}: Drake diagram vs the exact double integrator and the bounds, per step: "
            f"max |difference| = {result.diagram_step_consistency[plant]:.2e}",
            file=file,
        )
