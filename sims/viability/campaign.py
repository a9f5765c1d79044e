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
check); ``ROBOTS`` maps a name to a factory: the single joint of Sec. 2.4.1, Baxter's 14 joints,
and the Panda, UR5 and Kinova of ``models.robots`` with the limits, dt and w_max that
``rdex viability robot`` uses by default. Episodes run in chunks, chunk k seeded by
``SeedSequence(seed, spawn_key=(k,))``, on a process pool, a Dask cluster or serially
(``sims.parallel``): the rows are the same on every back end.

The multibody check (UR5, Kinova, Baxter; :class:`MultibodyCheck`): the robot's own
MultibodyPlant (continuous, computed torque recomputed at 1 kHz, ``add_robust_viability_filter``)
from random rest configurations, every joint sent past a random one of its limits, with the true
disturbance at ``injected_fraction`` of the filter's w_max at a dt where every joint admits
w_max > 0. The guarantee's premise is that the filter's w_max covers the true disturbance plus
the gap between the real and the ideal acceleration; each run measures that gap per joint and
reports the covering ratio (injected + gap) / w_max per joint (> 1: flagged, not covered) and
the torque the actuators were asked for against the URDF efforts (> 1: flagged).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, partial

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, LogVectorOutput
from robust_dexterity.models import baxter, robots
from robust_dexterity.models.checks import check_count, check_positive
from robust_dexterity.sims.command import Command, add_campaign_flags, add_flag, run_study_command
from robust_dexterity.sims.parallel import TasksInterrupted, interrupt_once, run_tasks
from robust_dexterity.sims.viability.robot import (
    RobotDiagramHandles,
    RobotStudyParams,
    build_robot_diagram,
    simulate,
)
from robust_dexterity.synthesis.modelling_gap import HoldGapEstimate, hold_gap_estimate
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
from robust_dexterity.systems.acceleration_plant import HeldDisturbance
from robust_dexterity.systems.robot_filter import add_robust_viability_filter

KINDS = ("random", "max", "min", "sign", "bang", "adversarial")
BEAM = 8  # sequences kept per adversarial search (per joint)
CANDIDATES = 6  # disturbances tried per kept sequence and step
CHUNK = 2000  # episodes per task
SWITCH_PROBABILITY = 0.05  # per step: the command policy of a joint changes
VIOLATION_TOLERANCE = 1e-9  # rad, rad/s: rounding, not a violation


@dataclass(frozen=True)
class MultibodyCheck:
    """The real-plant check of a robot: its own MultibodyPlant (models.robots), the joint-space
    filter wired by ``add_robust_viability_filter`` with computed torque recomputed every 1 ms,
    the true disturbance at ``injected_fraction`` of the filter's w_max so that the rest of w_max
    is left for the measured gap between the real and the ideal acceleration."""

    dt: float  # s, control period (every joint must admit a w_max > 0 by (2.28))
    injected_fraction: float  # true disturbance / the filter's w_max
    effort_limits: bool  # actuators clamp at the URDF efforts (Baxter: off, docs/baxter.md)
    duration: float = 2.0  # s per episode
    plant_time_step: float = 0.0  # s; 0: continuous (no plant-step latency, docs/baxter.md)
    servo_period: float = 1e-3  # s, computed torque
    kp: float = 100.0  # joint PD (2.54), as rdex viability robot
    target_beyond: float = 0.5  # rad beyond the limit each joint is sent to


# dt = 0.01 s: every joint of the three admits w_max = a_max / 3 by (2.28) (Baxter's elbows admit
# none at 0.05 s). Injected 1/2: in pilot runs at 3/4 the measured gap overflowed the quarter left
# for it on Baxter's right wrist and reached it on two Kinova wrists (docs/viability.md).
MULTIBODY_CHECKS = {
    "ur5": MultibodyCheck(dt=0.01, injected_fraction=0.5, effort_limits=True),
    "kinova": MultibodyCheck(dt=0.01, injected_fraction=0.5, effort_limits=True),
    "baxter": MultibodyCheck(dt=0.01, injected_fraction=0.5, effort_limits=False),
}


@dataclass(frozen=True)
class CampaignRobot:
    """A robot for the campaign: per-joint limits, control period, the filter's w_max."""

    name: str
    limits: JointLimits
    dt: float  # s, control period
    w_max: np.ndarray  # rad/s^2 per joint, what the filter is told
    joint_names: tuple[str, ...]
    steps: int  # control steps per episode
    multibody: MultibodyCheck | None = None  # None: no real-plant check here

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
        "baxter", limits, 0.05, w_max, baxter.ARM_JOINT_NAMES, 80, MULTIBODY_CHECKS["baxter"]
    )


ARM_DT = 0.01  # s: rdex viability robot's default control period
ARM_STEPS = 200  # its default 2 s


@cache
def arm_filter(name: str, dt: float):
    """Joint names, limits and the filter's w_max of an example-robot-data arm exactly as
    ``rdex viability robot`` sets them by default (a_max published or derived from the efforts,
    w_max = a_max / 3 capped per joint to what (2.28) admits): read from its ideal-plant diagram.
    Cached: deriving the UR5's or Kinova's limits takes seconds, once per process."""
    _, h = build_robot_diagram(RobotStudyParams(robot=name, dt=dt), "ideal")
    return h.names, h.limits, h.w_max


def arm_robot(name: str) -> CampaignRobot:
    """Panda, UR5 or Kinova (models.robots) at rdex viability robot's defaults: dt = 0.01 s,
    2 s episodes, w_max = min(1/3, admissible) a_max."""
    names, limits, w_max = arm_filter(name, ARM_DT)
    return CampaignRobot(
        name, limits, ARM_DT, w_max, names, ARM_STEPS, multibody=MULTIBODY_CHECKS.get(name)
    )


ROBOTS: dict[str, Callable[[], CampaignRobot]] = {
    "single-joint": single_joint_robot,
    "baxter": baxter_robot,
    "panda": partial(arm_robot, "panda"),
    "ur5": partial(arm_robot, "ur5"),
    "kinova": partial(arm_robot, "kinova"),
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
    tasks = [
        MultibodyEpisode(name, k, seed)
        for name in robots
        if name in MULTIBODY_CHECKS
        for k in range(multibody_episodes)
    ]
    if tasks:
        result["multibody"], _ = run_tasks(
            run_multibody_episode,
            tasks,
            workers=workers,
            scheduler=scheduler,
            client=client,
            progress="multibody" if progress else None,
        )
    checked = dict.fromkeys(t.robot for t in tasks)
    estimates = {name: hold_gap(name, multibody_check(name)) for name in checked}
    result["multibody_table"] = summarize_multibody(result["multibody"], estimates)
    return result


# ---- the multibody check -------------------------------------------------------------------------


MULTIBODY_KINDS = ("sign", "max", "min", "random")
COVER_TOLERANCE = 1e-9  # covering ratio above 1 + this: the run is not covered


@dataclass(frozen=True)
class MultibodyEpisode:
    """One real-plant run: robot, episode number k (its seed: SeedSequence(seed, (10^6 + k,)))."""

    robot: str
    episode: int
    seed: int
    check: MultibodyCheck | None = None  # None: the robot's (MULTIBODY_CHECKS)


def _multibody_diagram(name: str, check: MultibodyCheck, q0, target, kind: str, seed: int):
    names, limits, w_max = arm_filter(name, check.dt)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, check.plant_time_step)
    robot = robots.add_robot(plant, name, effort_limits=check.effort_limits)
    plant.SetDefaultPositions(robot.model_instance, q0)
    f = add_robust_viability_filter(
        builder,
        plant,
        robot.model_instance,
        dt=check.dt,
        w_max=w_max,
        acceleration_limits=limits.a_max,
        position_limits=robot.position_limits,
        actuation="computed_torque",
        servo_period=check.servo_period,
        inject_disturbance=True,
    )
    if f.joints.names != tuple(names):
        raise RuntimeError(f"{name}: filter joints {f.joints.names} differ from {names}")
    state = plant.get_state_output_port()
    injected = check.injected_fraction * f.w_max
    source = builder.AddSystem(HeldDisturbance(injected, check.dt, kind, seed))
    builder.Connect(state, source.GetInputPort("state"))
    builder.Connect(source.GetOutputPort("disturbance"), f.disturbance)
    n = len(names)
    kd = 2.0 * np.sqrt(check.kp)
    pd = builder.AddSystem(
        AffineSystem(
            np.zeros((0, 0)),
            np.zeros((0, 2 * n)),
            np.zeros(0),
            np.zeros((n, 0)),
            np.hstack([-check.kp * np.eye(n), -kd * np.eye(n)]),
            check.kp * target,
        )
    )
    builder.Connect(state, pd.get_input_port())
    builder.Connect(pd.get_output_port(), f.desired_acceleration)
    log_period = check.plant_time_step or check.servo_period
    handles = RobotDiagramHandles(
        plant_kind="multibody",
        names=tuple(names),
        limits=limits,
        w_max=f.w_max,
        injected_w_max=injected,
        capped=[],
        derived=None,
        dt=check.dt,
        state_log=LogVectorOutput(state, builder, log_period),
        command_log=LogVectorOutput(f.acceleration, builder, check.dt),
        bounds_log=LogVectorOutput(f.bounds, builder, check.dt),
        disturbance_log=LogVectorOutput(source.GetOutputPort("disturbance"), builder, check.dt),
        log_period=log_period,
        plant=plant,
        q0=q0,
    )
    # What the computed torque asks of each actuator (before any clamp), at the servo rate.
    torque_log = LogVectorOutput(
        f.computed_torque.GetOutputPort("actuation"), builder, check.servo_period
    )
    # Demand against the URDF efforts even when the plant's actuators are unlimited (Baxter).
    effort = robots.urdf_limits(name).effort
    actuator_rows = np.array([a.input_start() for a in robot.actuators])
    return builder.Build(), handles, torque_log, actuator_rows, effort


def run_multibody_episode(task: MultibodyEpisode) -> dict:
    """One real-plant run from a random rest configuration (middle 60 % of every range), every
    joint sent ``target_beyond`` past its upper or lower limit (at random), disturbance kinds in
    turn. Reports, per joint, the covering ratio (injected w_max + measured per-step gap) / the
    filter's w_max (<= 1: the run is inside the guarantee's premise) and the largest
    |computed torque| / effort limit (> 1: the actuator could not deliver a; the disturbance
    acts as an external force, not through the actuators)."""
    check = multibody_check(task.robot) if task.check is None else task.check
    names, limits, _ = arm_filter(task.robot, check.dt)
    rng = np.random.default_rng(
        np.random.SeedSequence(task.seed, spawn_key=(10**6 + task.episode,))
    )
    span = limits.q_max - limits.q_min
    q0 = limits.q_min + (0.2 + 0.6 * rng.random(limits.n_joints)) * span
    up = rng.random(limits.n_joints) < 0.5
    target = np.where(up, limits.q_max + check.target_beyond, limits.q_min - check.target_beyond)
    kind = MULTIBODY_KINDS[task.episode % len(MULTIBODY_KINDS)]
    diagram, h, torque_log, rows, effort = _multibody_diagram(
        task.robot, check, q0, target, kind, task.episode
    )
    config = SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=1e-3, accuracy=1e-6)
    run = simulate(
        diagram,
        h,
        check.duration,
        config=None if check.plant_time_step else config,
        extra_logs={"torque": torque_log},
    )
    gap = np.asarray(run["gap"]["per_step"])
    with np.errstate(divide="ignore", invalid="ignore"):
        cover = np.where(h.w_max > 0.0, (h.injected_w_max + gap) / h.w_max, np.inf)
    demand = np.abs(run["logs"]["torque"][rows]).max(axis=1)
    effort_ratio = demand / effort
    m = run["metrics"]
    return {
        "robot": task.robot,
        "episode": task.episode,
        "kind": kind,
        "dt": check.dt,
        "injected_fraction": check.injected_fraction,
        "duration_s": check.duration,
        "max_position_violation": m["max_position_violation"],
        "max_velocity_violation": m["max_velocity_violation"],
        "steps_in_violation": m["steps_in_violation"],
        "worst_joint": m["worst_joint"],
        "gap": dict(zip(names, gap.tolist(), strict=True)),
        "covering_ratio": dict(zip(names, cover.tolist(), strict=True)),
        "max_covering_ratio": float(cover.max()),
        "uncovered_joints": [
            n for n, c in zip(names, cover, strict=True) if c > 1 + COVER_TOLERANCE
        ],
        "max_torque_nm": dict(zip(names, demand.tolist(), strict=True)),
        "effort_ratio": dict(zip(names, effort_ratio.tolist(), strict=True)),
        # Asked beyond the URDF effort: clamped by the plant (effort limits on), or delivered
        # by an actuator stronger than the real one (off): either way outside the premise.
        "effort_limits": check.effort_limits,
        "saturated_joints": [n for n, r in zip(names, effort_ratio, strict=True) if r > 1.0],
    }


@cache
def hold_gap(
    robot: str, check: MultibodyCheck, samples: int = 500, starts: int = 2
) -> HoldGapEstimate:
    """The held-torque gap estimate (``synthesis.modelling_gap``, first order in the servo
    period, sampled) over the filter's box, commands ``|u + w| <= a_max + injected w``: what
    the check's runs should measure at most, known before any run."""
    names, limits, w_max = arm_filter(robot, check.dt)
    plant = MultibodyPlant(0.0)
    robots.add_robot(plant, robot, effort_limits=check.effort_limits)
    joints = [plant.GetJointByName(n) for n in names]
    return hold_gap_estimate(
        plant,
        [j.velocity_start() for j in joints],
        [j.position_start() for j in joints],
        limits.q_min,
        limits.q_max,
        limits.v_max,
        limits.a_max,
        check.injected_fraction * w_max,
        check.servo_period,
        samples=samples,
        starts=starts,
        names=names,
    )


def multibody_check(robot: str) -> MultibodyCheck:
    if robot not in MULTIBODY_CHECKS:
        raise ValueError(
            f"robot = {robot!r} has no multibody check; robots with one: {', '.join(MULTIBODY_CHECKS)}"
        )
    return MULTIBODY_CHECKS[robot]


def summarize_multibody(
    rows: list[dict], estimates: dict[str, HoldGapEstimate] | None = None
) -> list[dict]:
    """Per robot: runs, runs with violations, runs whose gap is not covered (a joint's covering
    ratio > 1), runs that asked an actuator for more than its URDF effort, and the worst
    covering ratio per joint over the runs. With ``estimates`` (robot -> :func:`hold_gap`):
    the measured gap against the estimate per joint, and the covering ratio the estimate
    predicts before any run."""
    table = []
    for robot in dict.fromkeys(r["robot"] for r in rows):
        mine = [r for r in rows if r["robot"] == robot]
        joints = list(mine[0]["covering_ratio"])
        measured = {j: max(r["gap"][j] for r in mine) for j in joints}
        predicted = {}
        if estimates and robot in estimates:
            e = estimates[robot]
            _, _, w_max = arm_filter(robot, mine[0]["dt"])
            injected = mine[0]["injected_fraction"] * w_max
            cover = (injected + e.gap) / w_max
            ratio = np.array([measured[j] for j in joints]) / e.gap
            predicted = {
                "estimated_gap_per_joint": dict(zip(joints, e.gap.tolist(), strict=True)),
                "estimate_samples": e.samples,
                "servo_period": e.servo_period,
                "max_measured_over_estimated": float(ratio.max()),
                "measured_over_estimated_joint": joints[int(np.argmax(ratio))],
                "joints_above_estimate": [j for j, x in zip(joints, ratio, strict=True) if x > 1],
                "predicted_covering_ratio": float(cover.max()),
                "predicted_covering_joint": joints[int(np.argmax(cover))],
            }
        worst = {j: max(r["covering_ratio"][j] for r in mine) for j in joints}
        effort = {j: max(r["effort_ratio"][j] for r in mine) for j in joints}
        beyond = {j: sum(j in r["saturated_joints"] for r in mine) for j in joints}
        table.append(
            {
                "robot": robot,
                "dt": mine[0]["dt"],
                "injected_fraction": mine[0]["injected_fraction"],
                "effort_limits": mine[0]["effort_limits"],
                "runs": len(mine),
                "runs_with_violations": sum(r["steps_in_violation"] > 0 for r in mine),
                "max_position_violation": max(r["max_position_violation"] for r in mine),
                "max_velocity_violation": max(r["max_velocity_violation"] for r in mine),
                "runs_not_covered": sum(bool(r["uncovered_joints"]) for r in mine),
                "runs_beyond_effort": sum(bool(r["saturated_joints"]) for r in mine),
                "uncovered": sorted(
                    {(r["episode"], j) for r in mine for j in r["uncovered_joints"]}
                ),
                "beyond_effort_runs_per_joint": {j: n for j, n in beyond.items() if n},
                "max_covering_ratio": max(worst.values()),
                "worst_covering_joint": max(worst, key=worst.get),
                "covering_ratio_per_joint": worst,
                "effort_ratio_per_joint": effort,
                "max_effort_ratio": max(effort.values()),
                "measured_gap_per_joint": measured,
                **predicted,
            }
        )
    return table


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
    if result.get("multibody_table"):
        lines.append(
            "multibody (the robot's MultibodyPlant, continuous, computed torque at 1 kHz); "
            "cover = (injected w_max + measured per-step gap) / the filter's w_max, <= 1 needed; "
            "tau/effort = computed torque / URDF effort, <= 1 needed:"
        )
        lines.append(
            f"{'robot':<8} {'dt [s]':>6} {'injected':>8} {'runs':>5} {'violating':>9} "
            f"{'gap not covered':>15} {'max cover':>9}  {'worst joint':<20} "
            f"{'beyond effort':>13} {'max tau/effort':>14}"
        )
        for r in result["multibody_table"]:
            lines.append(
                f"{r['robot']:<8} {r['dt']:>6g} {r['injected_fraction']:>8g} {r['runs']:>5} "
                f"{r['runs_with_violations']:>9} {r['runs_not_covered']:>15} "
                f"{r['max_covering_ratio']:>9.3f}  {r['worst_covering_joint']:<20} "
                f"{r['runs_beyond_effort']:>13} {r['max_effort_ratio']:>14.3f}"
            )
            for episode, joint in r["uncovered"]:
                lines.append(f"  GAP NOT COVERED: {r['robot']} run {episode}, {joint}")
            if "estimated_gap_per_joint" in r:
                lines.append(
                    f"  hold-gap estimate ({r['estimate_samples']} states, first order in the "
                    f"{r['servo_period'] * 1e3:g} ms servo period): measured / estimated gap "
                    f"<= {r['max_measured_over_estimated']:.3f} "
                    f"({r['measured_over_estimated_joint']}); predicted cover "
                    f"{r['predicted_covering_ratio']:.3f} ({r['predicted_covering_joint']})"
                )
                for joint in r["joints_above_estimate"]:
                    lines.append(f"  GAP ABOVE ITS ESTIMATE: {r['robot']}, {joint}")
            if r["beyond_effort_runs_per_joint"]:
                clamp = "clamped by" if r["effort_limits"] else "unlimited actuators, beyond"
                joints = ", ".join(
                    f"{j} in {n} of {r['runs']} runs, up to {r['effort_ratio_per_joint'][j]:.2f}x"
                    for j, n in r["beyond_effort_runs_per_joint"].items()
                )
                lines.append(f"  TORQUE BEYOND THE URDF EFFORT ({clamp} it): {joints}")
    return "\n".join(lines)


@dataclass
class CampaignParams:
    """``rdex viability campaign``: the robust filter under random, extreme and adversarial
    disturbances, on the ideal plant, and real-plant runs of UR5, Kinova and Baxter."""

    episodes: int = 100_000  # ideal-plant episodes per robot, split over the 6 kinds
    robot: str = "all"  # one of ROBOTS, a comma-separated list of them, or all
    multibody: int = 8  # real-plant (Drake) episodes per robot that has a check (0: none)
    workers: int | None = None  # processes (None: one per core)
    scheduler: str | None = None  # Dask scheduler address (e.g. tcp://host:8786)
    seed: int = 0  # campaign seed

    def __post_init__(self) -> None:
        check_count("episodes", self.episodes)
        bad = [r for r in self.robots() if r not in ROBOTS]
        if not isinstance(self.robot, str) or not self.robot or bad:
            raise ValueError(
                f"robot = {self.robot!r}; valid: all or a comma-separated list of "
                + ", ".join(ROBOTS)
            )
        check_count("multibody", self.multibody, minimum=0)
        if self.workers is not None:
            check_count("workers", self.workers)
        check_count("seed", self.seed, minimum=0)
        plan_chunks(self.robots(), self.episodes, self.seed)  # bad input before any work

    def robots(self) -> tuple[str, ...]:
        if self.robot == "all":
            return tuple(ROBOTS)
        return tuple(dict.fromkeys(r.strip() for r in str(self.robot).split(",")))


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
        "--robots",
        "robot",
        metavar="NAME[,NAME...]",
        help="robots, comma-separated, or all (all: " + ", ".join(ROBOTS) + ")",
    )
    add_flag(
        parser,
        "--multibody",
        "multibody",
        type=int,
        help="real-plant (Drake) episodes per robot that has a check: "
        + ", ".join(MULTIBODY_CHECKS)
        + " (8; 0: none)",
    )
    add_campaign_flags(parser)


CAMPAIGN_COMMAND = Command(
    help="the robust filter under >= 10^5 random, extreme and adversarial episodes",
    schema=CampaignParams,
    register=_register,
    run=_run_command,
)
