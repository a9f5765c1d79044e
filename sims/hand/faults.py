"""``rdex hand faults``: the scenario controller's closed loop under faults (issue 13).

Five faults, each a small system in the closed-loop diagram (``build_closed_loop``'s optional
``sensor_fault`` / ``actuator_fault`` hooks) or a change of the true plant, never of the controller:

* ``noise``: Gaussian noise of standard deviation ``level`` (rad) on the four joint encoders,
  redrawn every controller tick (``EncoderNoise``, between the plant and the controller);
* ``delay``: the joint torques reach the plant ``level`` controller ticks later than without the
  fault (a ``ZeroOrderHold`` / ``DiscreteTimeDelay`` between the controller and the plant);
* ``saturation``: each joint torque clipped to +-``level`` N m (``Saturation``);
* ``friction``: the true Coulomb coefficient is ``level`` times the designed one (the controller
  keeps its own ``friction``);
* ``contact``: the true contact offset delta at the edges of Delta (the controller assumes 0):
  ``level`` = -4 mm or +5 mm, half the runs each in the campaign.

Campaign: per fault, ``runs`` draws of the Monte Carlo of ``sims.hand.montecarlo`` (delta on Delta,
initial pose around IC1, seeds ``SeedSequence(seed, spawn_key=(k,))``) at the fault's campaign
level (``CAMPAIGN_LEVELS``), plus the same draws without fault; a run succeeds as in the Monte Carlo
(grasp kept, slip and RMS tracking errors within bounds). Rates come with two-sided 95 %
Clopper-Pearson intervals. The first failure point of each fault: bisection over its severity
(``SEVERITY``: noise 0-100 mrad, delay 0-256 ticks, saturation limit from the nominal run's peak
torque down to 0, friction ratio 1 down to 0, delta 0 out to each edge of Delta) on the nominal
case (IC1 pose, delta = 0), ``BISECTIONS`` steps (``--bisections``), reported as the last level that succeeded and
the first that failed.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.primitives import DiscreteTimeDelay, Saturation, ZeroOrderHold
from robust_dexterity.models.checks import check_count, check_finite, check_positive
from robust_dexterity.sims.command import Command, add_campaign_flags, add_flag, run_study_command
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig, run_closed_loop
from robust_dexterity.sims.hand.gains import controller_gain, controller_params
from robust_dexterity.sims.hand.montecarlo import clopper_pearson as montecarlo_clopper_pearson
from robust_dexterity.sims.hand.montecarlo import draw_cases
from robust_dexterity.sims.hand.results import (
    CampaignLevels,
    FaultRun,
    FaultsResult,
    FaultSummary,
    FirstFailure,
)
from robust_dexterity.sims.parallel import TasksInterrupted, interrupt_once, run_tasks
from robust_dexterity.sims.report import Section, Table
from robust_dexterity.synthesis.grasp import DELTA_RANGE

FAULTS = ("noise", "delay", "saturation", "friction", "contact")
# Levels of the success-rate campaign (contact: both edges of Delta).
CAMPAIGN_LEVELS = {
    "noise": 2e-3,  # rad
    "delay": 1,  # ticks (1 ms)
    "saturation": None,  # N m: half the nominal run's peak torque (measured at start)
    "friction": 0.5,  # true / designed
    "contact": "edges",
}
BISECTIONS = 7
CONFIDENCE = 0.95


class EncoderNoise(LeafSystem):
    """[q, v] (8) -> [q + n_k, v]: Gaussian noise of ``std`` rad on the four encoders, a new draw
    at every ``period`` (the controller's tick), from a table drawn at construction (``seed``), so
    a run is reproducible and the system stateless."""

    def __init__(self, std: float, period: float, duration: float, seed: int):
        super().__init__()
        check_positive("encoder noise std", std, "rad", allow_zero=True)
        ticks = math.ceil(duration / period) + 2
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        self._noise = np.hstack([std * rng.standard_normal((ticks, 4)), np.zeros((ticks, 4))])
        self._period = period
        self.DeclareVectorInputPort("hand_state", 8)
        self.DeclareVectorOutputPort("sensed_state", 8, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        k = min(int(context.get_time() / self._period + 1e-9), len(self._noise) - 1)
        output.SetFromVector(self.get_input_port().Eval(context) + self._noise[k])


@dataclass(frozen=True)
class LoopFault:
    """One fault at one level (see the module docstring for the units)."""

    kind: str = "none"
    level: float = 0.0
    seed: int = 0  # noise draws

    def __post_init__(self) -> None:
        if self.kind not in (*FAULTS, "none"):
            raise ValueError(f"fault = {self.kind!r}; valid: {', '.join(FAULTS)}")
        level = check_finite(f"{self.kind} level", self.level)
        if self.kind == "delay" and (level != int(level) or level < 0):
            raise ValueError(f"delay = {self.level!r} must be a whole number of ticks >= 0")
        if self.kind in ("noise", "saturation") and level < 0:
            raise ValueError(f"{self.kind} level = {self.level!r} must be >= 0")
        if self.kind == "friction" and not 0 <= level:
            raise ValueError(f"friction ratio = {self.level!r} must be >= 0")

    def hooks(self, params, duration: float) -> dict:
        """``build_closed_loop`` keyword arguments adding this fault's system."""
        period = params.control_period
        if self.kind == "noise":

            def sensor(builder, port):
                noise = builder.AddNamedSystem(
                    "encoder_noise", EncoderNoise(self.level, period, duration, self.seed)
                )
                builder.Connect(port, noise.get_input_port())
                return noise.get_output_port()

            return {"sensor_fault": sensor}
        if self.kind == "delay" and self.level > 0:

            def delayed(builder, port):
                # Drake updates simultaneous discrete systems from the old values, so a
                # zero-order hold at the controller's ticks already holds the command one tick
                # longer, and DiscreteTimeDelay(n - 1) n ticks (measured in the tests).
                ticks = int(self.level)
                system = (
                    ZeroOrderHold(period, 4)
                    if ticks == 1
                    else DiscreteTimeDelay(period, ticks - 1, 4)
                )
                delay = builder.AddNamedSystem("torque_delay", system)
                builder.Connect(port, delay.get_input_port())
                return delay.get_output_port()

            return {"actuator_fault": delayed}
        if self.kind == "saturation":

            def saturated(builder, port):
                limit = np.full(4, float(self.level))
                clip = builder.AddNamedSystem("torque_saturation", Saturation(-limit, limit))
                builder.Connect(port, clip.get_input_port())
                return clip.get_output_port()

            return {"actuator_fault": saturated}
        return {}

    def config(self, config: ClosedLoopConfig) -> ClosedLoopConfig:
        """The true plant under this fault (friction, contact offset)."""
        if self.kind == "friction":
            geometry = dataclasses.replace(
                config.geometry, friction=config.geometry.friction * self.level
            )
            return dataclasses.replace(config, geometry=geometry)
        if self.kind == "contact":
            return dataclasses.replace(config, delta=float(self.level))
        return config


def run_faulty(config: ClosedLoopConfig, gain, fault: LoopFault):
    """One closed-loop run under ``fault`` (the ``ClosedLoopResult``)."""
    params = controller_params(np.asarray(gain))
    return run_closed_loop(fault.config(config), params, **fault.hooks(params, config.duration))


def _metrics(config, gain, fault) -> dict:
    try:
        m = run_faulty(config, gain, fault).metrics
    except (RuntimeError, ValueError) as err:
        m = {"completed": False, "failure": str(err), "success": False, "grasp_kept": False}
    keep = ("completed", "failure", "success", "grasp_kept", "rms_position_error_mm", "slip_mm")
    return {k: m.get(k) for k in keep}


def run_fault_task(task) -> FaultRun:
    """Top-level task: (fault, case, gain) -> one row."""
    fault, case, gain = task
    config = ClosedLoopConfig(
        ic=1, delta=case.delta, initial_pose=np.array(case.initial_pose), duration=case.duration
    )
    return FaultRun(
        fault=fault.kind, level=fault.level, index=case.index, **_metrics(config, gain, fault)
    )


def clopper_pearson(successes: int, trials: int, confidence: float = CONFIDENCE):
    """The Monte Carlo's two-sided exact interval, at this study's confidence."""
    return montecarlo_clopper_pearson(successes, trials, confidence)


def campaign_tasks(runs: int, seed: int, duration: float, gain, saturation: float, faults=FAULTS):
    cases = draw_cases(runs, seed, ("c",), duration)
    tasks = []
    for kind in ("none", *faults):
        for case in cases:
            if kind == "contact":
                level = DELTA_RANGE[case.index % 2]  # alternate the two edges
            elif kind == "saturation":
                level = saturation
            else:
                level = CAMPAIGN_LEVELS.get(kind, 0.0)
            fault = LoopFault(kind, level, seed=case.index)
            tasks.append((fault, case, gain))
    return tasks


def summarize(rows: list[FaultRun]) -> dict[str, FaultSummary]:
    out = {}
    for kind in dict.fromkeys(r.fault for r in rows):
        mine = [r for r in rows if r.fault == kind]
        n, k = len(mine), sum(bool(r.success) for r in mine)
        kept = sum(bool(r.grasp_kept) for r in mine)
        levels = sorted({r.level for r in mine})
        out[kind] = FaultSummary(
            runs=n,
            levels=levels,
            success_rate=k / n,
            success_interval=clopper_pearson(k, n),
            grasp_kept_rate=kept / n,
            grasp_kept_interval=clopper_pearson(kept, n),
        )
    return out


# ---- first failure points ------------------------------------------------------------------------

SEVERITY = {
    "noise": lambda s, peak: 0.1 * s,  # rad
    "delay": lambda s, peak: float(round(256 * s)),  # ticks
    "saturation": lambda s, peak: peak * (1.0 - s),  # N m
    "friction": lambda s, peak: 1.0 - s,  # ratio
    "contact-": lambda s, peak: DELTA_RANGE[0] * s,  # m
    "contact+": lambda s, peak: DELTA_RANGE[1] * s,
}


def _bisect_task(task) -> FirstFailure:
    name, gain, duration, peak, bisections = task
    kind = name.rstrip("+-")
    config = ClosedLoopConfig(ic=1, duration=duration)
    level = SEVERITY[name]
    ok = lambda s: bool(_metrics(config, gain, LoopFault(kind, level(s, peak)))["success"])  # noqa: E731
    evaluations = 2
    if not ok(0.0):
        return FirstFailure(
            fault=name,
            first_failure=level(0.0, peak),
            last_success=None,
            evaluations=1,
            note="fails without the fault",
        )
    if ok(1.0):
        return FirstFailure(
            fault=name,
            first_failure=None,
            last_success=level(1.0, peak),
            evaluations=evaluations,
            note="no failure over the searched range",
        )
    lo, hi = 0.0, 1.0
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if kind == "delay" and level(mid, peak) in (level(lo, peak), level(hi, peak)):
            break  # whole ticks: the bracket is one tick wide
        evaluations += 1
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return FirstFailure(
        fault=name,
        first_failure=level(hi, peak),
        last_success=level(lo, peak),
        evaluations=evaluations,
        note="",
    )


def nominal_peak_torque(gain, duration: float) -> float:
    """Largest |joint torque| of the fault-free nominal run (N m): the saturation scale."""
    return float(
        np.abs(
            run_faulty(ClosedLoopConfig(ic=1, duration=duration), gain, LoopFault()).torque
        ).max()
    )


def run_faults(
    gain,
    *,
    runs: int = 200,
    seed: int = 0,
    duration: float = 4.0,
    workers: int | None = None,
    scheduler: str | None = None,
    bisect: bool = True,
    bisections: int = BISECTIONS,
    progress: bool = False,
) -> FaultsResult:
    peak = nominal_peak_torque(gain, duration)
    tasks = campaign_tasks(runs, seed, duration, gain, 0.5 * peak)
    names = list(SEVERITY) if bisect else []
    # The bisections (several runs each, in sequence) first, so they do not trail the pool.
    all_tasks = [(name, gain, duration, peak, bisections) for name in names] + tasks

    rows, backend = run_tasks(
        _any_task,
        all_tasks,
        workers=workers,
        scheduler=scheduler,
        progress="faults" if progress else None,
    )
    bisection, campaign = rows[: len(names)], rows[len(names) :]
    return FaultsResult(
        runs=runs,
        seed=seed,
        duration_s=duration,
        nominal_peak_torque_Nm=peak,
        bisections=bisections,
        campaign_levels=CampaignLevels(
            **{**CAMPAIGN_LEVELS, "saturation": 0.5 * peak, "contact": list(DELTA_RANGE)}
        ),
        confidence=CONFIDENCE,
        **backend,
        summary=summarize(campaign),
        first_failure=bisection,
        rows=campaign,
    )


def _any_task(task):
    return _bisect_task(task) if isinstance(task[0], str) else run_fault_task(task)


def report_section(result: FaultsResult) -> Section:
    """The campaign as a section of the HTML report (``sims.report``), for ``rdex demo``."""
    rows = []
    for kind, summary in result.summary.items():
        lo, hi = summary.success_interval
        glo, ghi = summary.grasp_kept_interval
        rows.append(
            [
                kind,
                ", ".join(f"{v:g}" for v in summary.levels) + f" {UNITS[kind]}",
                str(summary.runs),
                f"{summary.success_rate:.1%} [{lo:.1%}, {hi:.1%}]",
                f"{summary.grasp_kept_rate:.1%} [{glo:.1%}, {ghi:.1%}]",
            ]
        )
    first = []
    for b in result.first_failure:
        unit = UNITS[b.fault.rstrip("+-")]
        first.append(
            [
                b.fault,
                "none in range" if b.first_failure is None else f"{b.first_failure:.4g} {unit}",
                "-" if b.last_success is None else f"{b.last_success:.4g} {unit}",
                str(b.evaluations),
            ]
        )
    section = Section(
        "Faults in the hand loop",
        f"The closed loop under faults ({result.runs} runs per fault, {result.duration_s:g} s "
        "each; success = grasp kept, slip and RMS tracking within bounds), two-sided "
        f"{result.confidence:.0%} Clopper-Pearson intervals; first failure points by bisection "
        "on the nominal case (docs/closed_loop.md).",
    )
    section.tables.append(
        Table(["fault", "level", "runs", "success [CI]", "grasp kept [CI]"], rows)
    )
    section.tables.append(
        Table(["fault", "first failure", "last success", "runs"], first, "bisection")
    )
    return section


# ---- command line ----------------------------------------------------------------------------

UNITS = {
    "noise": "rad",
    "delay": "ticks",
    "saturation": "N m",
    "friction": "x mu",
    "contact": "m",
    "none": "",
}


def format_report(result: FaultsResult) -> str:
    interval = f"{result.confidence:.0%} CP"
    lines = [
        f"{'fault':<11} {'level':<22} {'runs':>5} {'success':>8} {interval:>16} "
        f"{'grasp kept':>11} {interval:>16}"
    ]
    for kind, s in result.summary.items():
        level = ", ".join(f"{v:g}" for v in s.levels) + f" {UNITS[kind]}"
        lo, hi = s.success_interval
        glo, ghi = s.grasp_kept_interval
        lines.append(
            f"{kind:<11} {level:<22} {s.runs:>5} {s.success_rate:>8.1%} "
            f"[{lo:6.1%}, {hi:6.1%}] {s.grasp_kept_rate:>11.1%} [{glo:6.1%}, {ghi:6.1%}]"
        )
    for b in result.first_failure:
        unit = UNITS[b.fault.rstrip("+-")]
        first = "none" if b.first_failure is None else f"{b.first_failure:.4g} {unit}"
        last = "-" if b.last_success is None else f"{b.last_success:.4g} {unit}"
        lines.append(
            f"first failure {b.fault:<10}: {first} (last success {last}; "
            f"{b.evaluations} runs) {b.note}"
        )
    return "\n".join(lines)


@dataclass
class FaultsParams:
    """``rdex hand faults``: the closed loop under each fault, and each fault's first failure."""

    runs: int = 200  # runs per fault, and without fault
    controller: str = "delta"  # delta: C^Delta | feas | nominal
    duration: float = 4.0  # s per run
    workers: int | None = None  # processes (None: one per core)
    scheduler: str | None = None  # Dask scheduler address (e.g. tcp://host:8786)
    seed: int = 0  # campaign seed
    bisect: bool = True  # find each fault's first failure by bisection
    bisections: int = BISECTIONS  # bisection steps per fault

    def __post_init__(self) -> None:
        check_count("runs", self.runs)
        if self.controller not in FAULT_CONTROLLERS:
            raise ValueError(
                f"controller = {self.controller!r}; valid: {', '.join(FAULT_CONTROLLERS)}"
            )
        check_positive("duration", self.duration, "s")
        if self.workers is not None:
            check_count("workers", self.workers)
        check_count("seed", self.seed, minimum=0)
        check_count("bisections", self.bisections)


FAULT_CONTROLLERS = ("delta", "feas", "nominal")


def run_from_params(params: FaultsParams, gains_root, *, progress: bool = True) -> FaultsResult:
    """The campaign of ``params``, its gain from the cache under ``gains_root``: what
    ``rdex hand faults`` and the demo run."""
    gain, info = controller_gain(params.controller, gains_root, None)
    result = run_faults(
        gain,
        runs=params.runs,
        seed=params.seed,
        duration=params.duration,
        workers=params.workers,
        scheduler=params.scheduler,
        bisect=params.bisect,
        bisections=params.bisections,
        progress=progress,
    )
    result.controller = info
    return result


def _faults_study(params: FaultsParams, ctx) -> FaultsResult:
    with interrupt_once():
        return run_from_params(params, ctx.root)


def _run_command(args) -> int:
    try:
        return run_study_command(
            args, _faults_study, folder="hand", json_name="faults.json", text=format_report
        )
    except TasksInterrupted as stop:
        print(
            f"rdex hand faults: interrupted: {stop.done} of {stop.total} runs done, nothing "
            "written",
            file=sys.stderr,
        )
        return 130


def _register(parser) -> None:
    add_flag(parser, "--runs", "runs", type=int, help="runs per fault, and without fault (200)")
    add_flag(
        parser,
        "--controller",
        "controller",
        choices=FAULT_CONTROLLERS,
        help="gain (delta: C^Delta, the scenario controller over the Delta grid)",
    )
    add_flag(parser, "--duration", "duration", type=float, help="seconds (4)")
    add_campaign_flags(parser)
    add_flag(
        parser,
        "--no-bisect",
        "bisect",
        action="store_const",
        const=False,
        help="skip the first-failure bisections",
    )
    add_flag(parser, "--bisections", "bisections", type=int, help=f"bisection steps ({BISECTIONS})")


FAULTS_COMMAND = Command(
    help="the closed loop under faults: noise, delay, saturation, friction, contact offset",
    schema=FaultsParams,
    register=_register,
    run=_run_command,
    uses_gains=True,
)


def result_from_json(data: dict) -> FaultsResult:
    """A campaign read back from its JSON (``faults.json``): the rows and bisections as written,
    the summary recomputed from the rows by the same code (at the recorded confidence)."""
    if data["confidence"] != CONFIDENCE:
        raise ValueError(
            f"faults campaign at confidence {data['confidence']}; this code reports {CONFIDENCE}"
        )
    rows = [FaultRun(**row) for row in data["rows"]]
    return FaultsResult(
        runs=data["runs"],
        seed=data["seed"],
        duration_s=data["duration_s"],
        nominal_peak_torque_Nm=data["nominal_peak_torque_Nm"],
        bisections=data["bisections"],
        campaign_levels=CampaignLevels(**data["campaign_levels"]),
        confidence=data["confidence"],
        backend=data["backend"],
        workers=data.get("workers"),
        scheduler=data.get("scheduler"),
        summary=summarize(rows),
        first_failure=[FirstFailure(**b) for b in data["first_failure"]],
        rows=rows,
        controller=data.get("controller"),
    )
