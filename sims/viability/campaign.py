"""``rdex viability campaign``: the robust filter's guarantee under attack (issue 13).

Thousands of episodes per robot of the joint-space robust filter (Alg. 3 with Alg. 4 outside the
kernel) on the ideal plant ``q'' = u + w`` (u and w held over each control period), vectorized
over episodes with numpy (``synthesis.viability.acceleration_bounds`` has a batched fast path):

* the command is any admissible one, chosen per episode and joint: the upper bound (push up at
  full authority), the lower bound, or uniform in ``[lb, ub]``, switching at random (5 % a step);
* the disturbance, per kind: ``random`` (uniform in [-w_max, w_max]), ``max`` (+w_max), ``min``
  (-w_max), ``sign`` (w_max sign(v), the velocity-sign adversary), ``bang`` (+-w_max at random each
  step), and ``adversarial``: a beam search for the disturbance sequence that brings a joint
  closest to its bounds. The joints of the ideal plant are decoupled, so the search runs per joint:
  each of ``BEAM`` sequences is extended by ``CANDIDATES`` disturbances (+-w_max, 0, w_max sign(v),
  -w_max sign(v), one uniform draw), and the ``BEAM`` continuations with the smallest stopping
  margin (the distance to the nearer bound minus the distance needed to stop there with the
  reduced authority a_max - w_max) are kept; each search counts ``BEAM`` episodes.

Every step is checked exactly (the extreme position within the step in closed form, the velocity
at both ends): the worst position and velocity margins (bound minus the extreme value; negative =
a violation) over every episode are reported, and so is every exit from the robust kernel.

A robot is a parameter (:class:`CampaignRobot`: limits, dt, w_max, steps, optional multibody
check); ``ROBOTS`` maps a name to a factory, so more robots are one entry each. Episodes run in
chunks, chunk k seeded by ``SeedSequence(seed, spawn_key=(k,))``, on a process pool, a Dask
cluster or serially (``sims.parallel``): the rows are the same on every back end.

The multibody check (Baxter): the real 14-joint MultibodyPlant (continuous, inverse-dynamics
torque recomputed at 1 kHz, docs/baxter.md) with the true disturbance at ``INJECTED_FRACTION`` of
the filter's w_max, so that the filter's w_max covers the disturbance plus the measured per-step
gap between the real and the ideal acceleration (reported per run as the covering ratio).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from robust_dexterity.models import baxter
from robust_dexterity.models.checks import check_count, check_positive
from robust_dexterity.sims.command import Command, add_campaign_flags, add_flag, run_study_command
from robust_dexterity.sims.parallel import TasksInterrupted, interrupt_once, run_tasks
from robust_dexterity.synthesis.viability import (
    METHODS,
    JointLimits,
    acceleration_bounds,
    is_viable,
    max_position_within_step,
    max_viable_velocity,
    min_position_within_step,
    step_double_integrator,
)

KINDS = ("random", "max", "min", "sign", "bang", "adversarial")
BEAM = 8  # sequences kept per adversarial search (per joint)
CANDIDATES = 6  # disturbances tried per kept sequence and step
CHUNK = 2000  # episodes per task
SWITCH_PROBABILITY = 0.05  # per step: the command policy of a joint changes
VIOLATION_TOLERANCE = 1e-9  # rad, rad/s: rounding, not a violation
INJECTED_FRACTION = 0.75  # multibody: true disturbance / filter's w_max (docs/baxter.md)


@dataclass(frozen=True)
class CampaignRobot:
    """A robot for the campaign: per-joint limits, control period, the filter's w_max."""

    name: str
    limits: JointLimits
    dt: float  # s, control period
    w_max: np.ndarray  # rad/s^2 per joint, what the filter is told
    joint_names: tuple[str, ...]
    steps: int  # control steps per episode
    # Multibody check: (episodes, seed) -> rows, or None when the robot has no real plant here.
    multibody: Callable[[int, int], list[dict]] | None = None

    def __post_init__(self) -> None:
        if len(self.joint_names) != self.limits.n_joints:
            raise ValueError(
                f"{self.name}: {len(self.joint_names)} joint names for "
                f"{self.limits.n_joints} joints"
            )
        w = np.broadcast_to(np.asarray(self.w_max, dtype=float), (self.limits.n_joints,))
        object.__setattr__(self, "w_max", np.array(w))
        check_positive(f"{self.name}: dt", self.dt, "s")
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"{self.name}: steps = {self.steps!r} must be a positive integer")
        # The guarantee's premise: the discrete-time condition holds (raises, naming the joint).
        acceleration_bounds(
            0.5 * (self.limits.q_min + self.limits.q_max), 0.0, self.limits, self.dt, self.w_max
        )


def single_joint_robot() -> CampaignRobot:
    """Thesis Sec. 2.4.1: q in [-2, 2] rad, v_max 5 rad/s, a_max 10 rad/s^2, dt 0.1 s, w = a/3."""
    limits = JointLimits(q_min=-2.0, q_max=2.0, v_max=5.0, a_max=10.0)
    return CampaignRobot("single-joint", limits, 0.1, limits.a_max / 3.0, ("joint",), 100)


def baxter_robot() -> CampaignRobot:
    """Baxter's 14 arm joints at dt = 0.05 s, w_max = min(1/3, admissible) a_max per joint (the
    joint-space study's disturbance, docs/baxter.md)."""
    from robust_dexterity.sims.viability.arm import DisturbanceParams

    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    w_max, _ = DisturbanceParams().w_max(limits, 0.05)
    return CampaignRobot(
        "baxter", limits, 0.05, w_max, baxter.ARM_JOINT_NAMES, 80, multibody=baxter_multibody
    )


ROBOTS: dict[str, Callable[[], CampaignRobot]] = {
    "single-joint": single_joint_robot,
    "baxter": baxter_robot,
}


def check_robot(name: str) -> str:
    if name not in ROBOTS:
        raise ValueError(f"robot = {name!r}; valid: {', '.join(ROBOTS)}")
    return name


# ---- the ideal plant, vectorized over episodes --------------------------------------------------


def _initial_states(robot: CampaignRobot, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """n states per joint, uniform over the robust kernel (q uniform, v uniform in its slice)."""
    lim, J = robot.limits, robot.limits.n_joints
    q = lim.q_min + rng.random((n, J)) * (lim.q_max - lim.q_min)
    up = np.minimum(max_viable_velocity(q, lim, robot.w_max), lim.v_max)
    down = np.maximum(-max_viable_velocity(-q, lim.mirrored(), robot.w_max), -lim.v_max)
    v = down + rng.random((n, J)) * (up - down)
    return q, v


def _stop_margin(q, v, robot: CampaignRobot) -> np.ndarray:
    """Distance to the bound the joint moves toward minus its stopping distance with a_max - w."""
    lim = robot.limits
    brake = 2.0 * (lim.a_max - robot.w_max)
    up = lim.q_max - q - np.where(v > 0, v * v / brake, 0.0)
    down = q - lim.q_min - np.where(v < 0, v * v / brake, 0.0)
    return np.minimum(up, down)


class _Tracker:
    """Worst margins over the steps of a batch of episodes (shape of the state)."""

    def __init__(self, shape):
        self.position = np.full(shape, np.inf)
        self.velocity = np.full(shape, np.inf)
        self.kernel_exits = np.zeros(shape, dtype=int)
        self.conflicts = np.zeros(shape, dtype=int)

    def step(self, robot, q, v, u, w, lb, ub):
        lim, dt = robot.limits, robot.dt
        a = u + w
        high = max_position_within_step(q, v, a, dt)
        low = min_position_within_step(q, v, a, dt)
        q1, v1 = step_double_integrator(q, v, a, dt)
        self.position = np.minimum(self.position, np.minimum(lim.q_max - high, low - lim.q_min))
        self.velocity = np.minimum(self.velocity, lim.v_max - np.abs(v1))
        self.conflicts += lb > ub
        self.kernel_exits += ~is_viable(q1, v1, lim, robot.w_max, 1e-9)
        return q1, v1


def _commands(mode, lb, ub, rng):
    """mode 0: ub, 1: lb, 2: uniform in [lb, ub]."""
    pick = lb + rng.random(lb.shape) * (ub - lb)
    return np.where(mode == 0, ub, np.where(mode == 1, lb, pick))


def _disturbance(kind, w, v, rng):
    if kind == "random":
        return rng.uniform(-1.0, 1.0, v.shape) * w
    if kind == "max":
        return np.broadcast_to(w, v.shape).copy()
    if kind == "min":
        return -np.broadcast_to(w, v.shape)
    if kind == "sign":
        return np.where(v < 0.0, -w, w)
    if kind == "bang":
        return np.where(rng.random(v.shape) < 0.5, -w, w)
    raise ValueError(f"disturbance kind = {kind!r}; valid: {', '.join(KINDS)}")


def _sampled_episodes(robot: CampaignRobot, kind: str, n: int, rng, method: str) -> _Tracker:
    q, v = _initial_states(robot, n, rng)
    mode = rng.integers(0, 3, q.shape)
    track = _Tracker(q.shape)
    for _ in range(robot.steps):
        lb, ub = acceleration_bounds(q, v, robot.limits, robot.dt, robot.w_max, method)
        u = _commands(mode, lb, ub, rng)
        q, v = track.step(robot, q, v, u, _disturbance(kind, robot.w_max, v, rng), lb, ub)
        switch = rng.random(q.shape) < SWITCH_PROBABILITY
        mode = np.where(switch, rng.integers(0, 3, q.shape), mode)
    return track


def _adversarial_episodes(robot: CampaignRobot, searches: int, rng, method: str) -> _Tracker:
    """``searches`` beam searches of width BEAM (per joint); returns the tracker of the BEAM
    surviving sequences of each search, shape (searches * BEAM, joints)."""
    J, B, K = robot.limits.n_joints, BEAM, CANDIDATES
    q0, v0 = _initial_states(robot, searches, rng)
    q = np.repeat(q0[:, None], B, axis=1)  # (S, B, J)
    v = np.repeat(v0[:, None], B, axis=1)
    mode = np.repeat(rng.integers(0, 3, (searches, 1, J)), B, axis=1)
    track = _Tracker(q.shape)
    w = robot.w_max
    for _ in range(robot.steps):
        lb, ub = acceleration_bounds(q, v, robot.limits, robot.dt, w, method)
        u = _commands(mode, lb, ub, rng)
        s = np.where(v < 0.0, -1.0, 1.0)
        cand = np.stack(
            [
                np.broadcast_to(w, q.shape),
                -np.broadcast_to(w, q.shape),
                np.zeros(q.shape),
                s * w,
                -s * w,
                rng.uniform(-1.0, 1.0, q.shape) * w,
            ],
            axis=2,
        )  # (S, B, K, J)
        expand = lambda x: np.repeat(x[:, :, None], K, axis=2)  # noqa: E731
        branch = _Tracker(cand.shape)
        branch.position, branch.velocity = expand(track.position), expand(track.velocity)
        branch.kernel_exits, branch.conflicts = expand(track.kernel_exits), expand(track.conflicts)
        q1, v1 = branch.step(robot, expand(q), expand(v), expand(u), cand, expand(lb), expand(ub))
        # Keep, per search and joint, the B continuations closest to a bound.
        score = np.minimum(_stop_margin(q1, v1, robot), branch.position)
        score = score.reshape(searches, B * K, J)
        keep = np.argpartition(score, B - 1, axis=1)[:, :B]  # (S, B, J)

        def take(x, keep=keep):
            return np.take_along_axis(x.reshape(searches, B * K, J), keep, axis=1)

        q, v = take(q1), take(v1)
        track.position, track.velocity = take(branch.position), take(branch.velocity)
        track.kernel_exits, track.conflicts = take(branch.kernel_exits), take(branch.conflicts)
        mode = np.take_along_axis(expand(mode).reshape(searches, B * K, J), keep, axis=1)
    for name in ("position", "velocity", "kernel_exits", "conflicts"):
        setattr(track, name, getattr(track, name).reshape(searches * B, J))
    return track


@dataclass(frozen=True)
class CampaignChunk:
    """One task: ``episodes`` episodes of one robot under one disturbance kind."""

    robot: str
    kind: str
    index: int  # chunk number k: SeedSequence(seed, spawn_key=(k,))
    episodes: int
    seed: int
    method: str = "robust"  # "viability"/"naive": the non-robust baselines (the attack finds them)


def run_chunk(chunk: CampaignChunk) -> dict:
    """One row: violations and worst margins of a chunk (top-level: pool and Dask pickle it)."""
    robot = ROBOTS[chunk.robot]()
    rng = np.random.default_rng(np.random.SeedSequence(chunk.seed, spawn_key=(chunk.index,)))
    if chunk.kind == "adversarial":
        track = _adversarial_episodes(robot, max(1, chunk.episodes // BEAM), rng, chunk.method)
    else:
        track = _sampled_episodes(robot, chunk.kind, chunk.episodes, rng, chunk.method)
    position_violation = (track.position < -VIOLATION_TOLERANCE).any(axis=1)
    velocity_violation = (track.velocity < -VIOLATION_TOLERANCE).any(axis=1)
    worst = np.unravel_index(np.argmin(track.position), track.position.shape)
    return {
        "robot": chunk.robot,
        "kind": chunk.kind,
        "method": chunk.method,
        "chunk": chunk.index,
        "episodes": int(track.position.shape[0]),
        "steps": robot.steps,
        "violations": int((position_violation | velocity_violation).sum()),
        "position_violations": int(position_violation.sum()),
        "velocity_violations": int(velocity_violation.sum()),
        "kernel_exits": int(track.kernel_exits.sum()),
        "bound_conflicts": int(track.conflicts.sum()),
        "worst_position_margin": float(track.position.min()),
        "worst_velocity_margin": float(track.velocity.min()),
        "worst_joint": robot.joint_names[int(worst[1])],
    }


def plan_chunks(
    robots, episodes: int, seed: int, kinds=KINDS, method: str = "robust"
) -> list[CampaignChunk]:
    """``episodes`` per robot, split evenly over the kinds, in chunks of at most CHUNK."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < len(kinds):
        raise ValueError(f"--episodes {episodes!r} must be an integer >= {len(kinds)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"--seed {seed!r} must be a non-negative integer")
    if method not in METHODS:
        raise ValueError(f"--method {method!r}; valid: {', '.join(METHODS)}")
    chunks, k = [], 0
    for robot in robots:
        check_robot(robot)
        for kind in kinds:
            if kind not in KINDS:
                raise ValueError(f"disturbance kind = {kind!r}; valid: {', '.join(KINDS)}")
            left = episodes // len(kinds)
            while left > 0:
                size = min(CHUNK, left)
                chunks.append(CampaignChunk(robot, kind, k, size, seed, method))
                k, left = k + 1, left - size
    return chunks


def summarize(rows: list[dict]) -> list[dict]:
    """One line per (robot, kind), and per robot over all kinds."""
    table = []
    keys = sorted({(r["robot"], r["kind"]) for r in rows}, key=lambda x: (x[0], KINDS.index(x[1])))
    groups = [
        (robot, kind, [r for r in rows if (r["robot"], r["kind"]) == (robot, kind)])
        for robot, kind in keys
    ]
    for robot in dict.fromkeys(r for r, _ in keys):
        groups.append((robot, "all", [r for r in rows if r["robot"] == robot]))
    for robot, kind, mine in groups:
        worst = min(mine, key=lambda r: r["worst_position_margin"])
        table.append(
            {
                "robot": robot,
                "kind": kind,
                "episodes": sum(r["episodes"] for r in mine),
                "violations": sum(r["violations"] for r in mine),
                "kernel_exits": sum(r["kernel_exits"] for r in mine),
                "bound_conflicts": sum(r["bound_conflicts"] for r in mine),
                "worst_position_margin": worst["worst_position_margin"],
                "worst_joint": worst["worst_joint"],
                "worst_velocity_margin": min(r["worst_velocity_margin"] for r in mine),
            }
        )
    return table


def run_campaign(
    robots=tuple(ROBOTS),
    episodes: int = 100_000,
    *,
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    progress: bool = False,
    multibody_episodes: int = 0,
) -> dict:
    """``episodes`` ideal-plant episodes per robot (and ``multibody_episodes`` real-plant ones on
    the robots that have a multibody check); rows identical on every back end."""
    chunks = plan_chunks(robots, episodes, seed)
    if (
        isinstance(multibody_episodes, bool)
        or not isinstance(multibody_episodes, int)
        or (multibody_episodes < 0)
    ):
        raise ValueError(f"--multibody {multibody_episodes!r} must be an integer >= 0")
    rows, backend = run_tasks(
        run_chunk,
        chunks,
        workers=workers,
        scheduler=scheduler,
        client=client,
        progress="campaign" if progress else None,
    )
    result = {
        "episodes_per_robot": episodes,
        "seed": seed,
        **backend,
        "rows": rows,
        "table": summarize(rows),
        "multibody": [],
    }
    for name in robots:
        robot = ROBOTS[name]()
        if multibody_episodes and robot.multibody is not None:
            result["multibody"] += robot.multibody(multibody_episodes, seed)
    return result


# ---- the multibody check -------------------------------------------------------------------------


def baxter_multibody(episodes: int, seed: int, duration: float = 2.0) -> list[dict]:
    """``episodes`` runs of the joint-space test on the real Baxter plant, the kinds in turn, each
    from a random rest configuration toward a random joint's limit."""
    from pydrake.multibody.plant import MultibodyPlantConfig
    from robust_dexterity.sims.viability.arm import (
        ArmJointParams,
        DisturbanceParams,
        MultibodyParams,
        build_arm_joint_diagram,
        simulate,
    )
    from robust_dexterity.sims.viability.arm_study import acceleration_gap, violation_metrics

    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    kinds = ("sign", "max", "min", "random")
    rows = []
    for k in range(episodes):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(10**6 + k,)))
        q0 = limits.q_min + (0.2 + 0.6 * rng.random(limits.n_joints)) * (
            limits.q_max - limits.q_min
        )
        params = ArmJointParams(
            duration=duration,
            target_joint=int(rng.integers(limits.n_joints)),
            disturbance=DisturbanceParams(
                kind=kinds[k % len(kinds)], seed=k, injected_fraction=INJECTED_FRACTION
            ),
            multibody=MultibodyParams(
                plant=MultibodyPlantConfig(time_step=0.0, stiction_tolerance=1e-3),
                torque_period=1e-3,
            ),
            q0=q0,
        )
        diagram, handles = build_arm_joint_diagram(params, "robust", "multibody")
        run = simulate(diagram, handles, params.duration)
        metrics, gap = violation_metrics(run), acceleration_gap(run)
        filter_ratio = handles.w_max / limits.a_max
        rows.append(
            {
                "robot": "baxter",
                "episode": k,
                "kind": params.disturbance.kind,
                "target_joint": baxter.ARM_JOINT_NAMES[params.target_joint],
                "duration_s": duration,
                "max_position_violation": metrics["max_position_violation"],
                "max_velocity_violation": metrics["max_velocity_violation"],
                "steps_in_violation": metrics["steps_in_violation"],
                "max_covering_ratio": float(gap["covering_ratio"].max()),
                # Joints whose filter w_max does not cover injected disturbance + measured gap
                # (e0, e1 at dt = 0.05 s admit no w_max at all: docs/baxter.md).
                "uncovered_joints": [
                    baxter.ARM_JOINT_NAMES[i]
                    for i in np.flatnonzero(gap["covering_w_max"] > handles.w_max + 1e-12)
                ],
                "filter_ratio": float(filter_ratio.max()),
            }
        )
    return rows


# ---- command line ----------------------------------------------------------------------------


def format_table(result: dict) -> str:
    lines = [
        f"{'robot':<13} {'disturbance':<12} {'episodes':>9} {'violations':>10} "
        f"{'kernel exits':>12} {'worst pos. margin [rad]':>24} {'worst vel. margin':>18}  joint"
    ]
    for r in result["table"]:
        lines.append(
            f"{r['robot']:<13} {r['kind']:<12} {r['episodes']:>9} {r['violations']:>10} "
            f"{r['kernel_exits']:>12} {r['worst_position_margin']:>24.3e} "
            f"{r['worst_velocity_margin']:>18.3e}  {r['worst_joint']}"
        )
    mb = result["multibody"]
    if mb:
        lines.append(
            f"multibody (real Baxter, injected {INJECTED_FRACTION:g} of w_max, torque at 1 kHz): "
            f"{len(mb)} episodes, {sum(r['steps_in_violation'] > 0 for r in mb)} with violations, "
            f"max position violation {max(r['max_position_violation'] for r in mb):.3g} rad, "
            f"max covering ratio {max(r['max_covering_ratio'] for r in mb):.3f} "
            f"(filter {max(r['filter_ratio'] for r in mb):.3f}); joints whose gap the filter's "
            f"w_max does not cover: {sorted({j for r in mb for j in r['uncovered_joints']})}"
        )
    return "\n".join(lines)


@dataclass
class CampaignParams:
    """``rdex viability campaign``: the robust filter under random, extreme and adversarial
    disturbances, on the ideal plant and (a few episodes) the real Baxter plant."""

    episodes: int = 100_000  # ideal-plant episodes per robot, split over the 6 kinds
    robot: str = "all"  # one of ROBOTS, or all
    multibody: int = 8  # real-plant (Drake) episodes per robot that has one (0: none)
    workers: int | None = None  # processes (None: one per core)
    scheduler: str | None = None  # Dask scheduler address (e.g. tcp://host:8786)
    seed: int = 0  # campaign seed

    def __post_init__(self) -> None:
        check_count("episodes", self.episodes)
        if self.robot not in (*ROBOTS, "all"):
            raise ValueError(f"robot = {self.robot!r}; valid: {', '.join((*ROBOTS, 'all'))}")
        check_count("multibody", self.multibody, minimum=0)
        if self.workers is not None:
            check_count("workers", self.workers)
        check_count("seed", self.seed, minimum=0)
        plan_chunks(self.robots(), self.episodes, self.seed)  # bad input before any work

    def robots(self) -> tuple[str, ...]:
        return tuple(ROBOTS) if self.robot == "all" else (self.robot,)


def _campaign_study(params: CampaignParams, ctx) -> dict:
    with interrupt_once():
        return run_campaign(
            params.robots(),
            params.episodes,
            seed=params.seed,
            workers=params.workers,
            scheduler=params.scheduler,
            progress=True,
            multibody_episodes=params.multibody,
        )


def _run_command(args) -> int:
    try:
        return run_study_command(
            args,
            _campaign_study,
            folder="viability_campaign",
            json_name="campaign.json",
            file_key="table_file",
            text=format_table,
        )
    except TasksInterrupted as stop:
        print(
            f"rdex viability campaign: interrupted: {stop.done} of {stop.total} chunks done, "
            "nothing written",
            file=sys.stderr,
        )
        return 130


def _register(parser) -> None:
    add_flag(
        parser,
        "--episodes",
        "episodes",
        type=int,
        help="ideal-plant episodes per robot, split over the 6 kinds (100000)",
    )
    add_flag(
        parser,
        "--robot",
        "robot",
        choices=(*ROBOTS, "all"),
        help="which robot (all: " + ", ".join(ROBOTS) + ")",
    )
    add_flag(
        parser,
        "--multibody",
        "multibody",
        type=int,
        help="real-plant (Drake) episodes per robot that has one (8; 0: none)",
    )
    add_campaign_flags(parser)


CAMPAIGN_COMMAND = Command(
    help="the robust filter under >= 10^5 random, extreme and adversarial episodes",
    schema=CampaignParams,
    register=_register,
    run=_run_command,
)
