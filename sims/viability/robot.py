"""``rdex viability robot``: the robust viability filter on real arms (issue 15).

Panda, UR5, Kinova Jaco 2 and Baxter from ``example-robot-data`` (``models.robots``), or any URDF
(``--urdf PATH --frame NAME``), under a joint-space task (a PD toward a target 0.5 rad beyond every
joint's upper limit, clamped into the bounds, (2.54)-(2.55)) or a Cartesian task (the end effector
sent 1.2, 0.6, 0.4 m away, (2.56)-(2.57)), with the thesis' disturbances (random, max, sign) on
every joint. Two plants:

* ``ideal``: ``q'' = a + w`` (the filter's model): 0 violations is the guarantee.
* ``multibody``: the robot's ``MultibodyPlant`` (discrete, 1 ms) driven by
  ``systems.robot_filter.ComputedTorque`` (torque recomputed at 1 kHz from the held acceleration
  plus the disturbance), wired by the one call ``add_robust_viability_filter``; the measured
  per-step acceleration gap is what ``w_max`` would have to cover as well.
"""

from __future__ import annotations

import dataclasses
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import MeshcatVisualizer
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import ApplySimulatorConfig, ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, ConstantValueSource, LogVectorOutput
from robust_dexterity.models import make_parser, robots
from robust_dexterity.models.checks import check_positive
from robust_dexterity.models.urdf_cleanup import clean_urdf
from robust_dexterity.sims.command import Command, add_flag, run_study_command
from robust_dexterity.sims.common import write_json
from robust_dexterity.synthesis.torque_bounds import derive_acceleration_limits
from robust_dexterity.synthesis.viability import (
    DISTURBANCES,
    discrete_time_condition,
    max_position_within_step,
    min_position_within_step,
)
from robust_dexterity.systems.acceleration_plant import HeldDisturbance, IdealAccelerationPlant
from robust_dexterity.systems.robot_filter import (
    TASKS,
    add_robust_viability_filter,
    check_w_max,
    robot_joints,
)
from robust_dexterity.systems.viability_filter import (
    RobustViabilityFilter,
    TaskSpaceQPParams,
    TaskSpaceViabilityQP,
    ViabilityFilterParams,
)

PLANTS = ("ideal", "multibody")
STUDY_DISTURBANCES = ("random", "max", "sign")
VIOLATION_TOLERANCE = 1e-9  # rad, rad/s: below this an excess is rounding


@dataclasses.dataclass
class RobotStudyParams:
    """One robot, one task, one disturbance. Defaults: thesis Sec. 2.4.2 where it has one."""

    robot: str = "panda"  # panda, ur5, kinova, baxter, or "urdf" with urdf_path and frame
    urdf_path: str | None = None
    frame: str | None = None  # end effector of the Cartesian task (default: the robot's)
    task: str = "joint"
    disturbance: str = "sign"
    dt: float = 0.01  # s, control period (the Cartesian tests' 0.01 s)
    duration: float = 2.0  # s
    w_ratio: float = 1.0 / 3.0  # w_max / a_max, capped per joint to what (2.28) admits
    injected_fraction: float = 1.0  # of w_max, actually injected
    kp: float = 100.0  # joint PD (2.54)
    target_beyond: float = 0.5  # rad beyond each upper limit (joint task)
    ee_offset: tuple[float, float, float] = (1.2, 0.6, 0.4)  # m (Cartesian task)
    derived_cap: float = 30.0  # rad/s^2, cap of derived acceleration limits
    servo_period: float = 1e-3  # s, computed torque (multibody)
    plant_time_step: float = 1e-3  # s, discrete multibody plant
    seed: int = 0
    # The multibody plant's actuators saturate at the URDF efforts (False: unlimited torque, as
    # in docs/baxter.md's runs).
    effort_limits: bool = True

    def __post_init__(self) -> None:
        if self.robot not in (*robots.ROBOT_NAMES, "urdf"):
            raise ValueError(f"robot = {self.robot!r}; valid: {', '.join(robots.ROBOT_NAMES)}")
        if self.robot == "urdf" and not (self.urdf_path and self.frame):
            raise ValueError("--urdf needs --frame NAME (the end-effector frame)")
        if self.task not in TASKS:
            raise ValueError(f"task = {self.task!r}; valid: {', '.join(TASKS)}")
        if self.disturbance not in DISTURBANCES:
            raise ValueError(f"disturbance = {self.disturbance!r}; valid: {DISTURBANCES}")
        for name in ("dt", "duration", "kp", "servo_period", "plant_time_step", "derived_cap"):
            check_positive(name, getattr(self, name))
        if not 0.0 <= self.w_ratio < 1.0:
            raise ValueError(f"w_ratio = {self.w_ratio} must be in [0, 1)")
        if not 0.0 <= self.injected_fraction <= 1.0:
            raise ValueError(f"injected_fraction = {self.injected_fraction} must be in [0, 1]")
        if self.seed < 0:
            raise ValueError(f"seed = {self.seed} must be >= 0")


def _add_urdf(plant: MultibodyPlant, path: str):
    """A user's URDF: moving joints kept, DAE collisions dropped, root welded, actuators added."""
    file = Path(path)
    if not file.is_file():
        raise ValueError(f"--urdf {path}: no such file")
    root = ET.parse(file).getroot()
    moving = [
        j.get("name")
        for j in root.findall("joint")
        if j.get("type") not in ("fixed", None) and j.find("mimic") is None
    ]
    if not moving:
        raise ValueError(f"--urdf {path}: no moving joints")
    no_limit = [
        j.get("name")
        for j in root.findall("joint")
        if j.get("name") in moving and j.find("limit") is None
    ]
    if no_limit:
        raise ValueError(
            f"--urdf {path}: joint {no_limit[0]!r} has no <limit> (position, velocity)"
        )
    clean_urdf(root, moving)
    (instance,) = make_parser(plant).AddModelsFromString(ET.tostring(root, "unicode"), "urdf")
    children = {j.find("child").get("link") for j in root.findall("joint")}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in children]
    if roots and roots[0] != "world":
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(roots[0], instance))
    efforts = {
        j.get("name"): float(j.find("limit").get("effort", "inf"))
        for j in root.findall("joint")
        if j.get("name") in moving
    }
    for name in moving:
        plant.AddJointActuator(f"{name}_motor", plant.GetJointByName(name, instance), efforts[name])
    plant.Finalize()
    return instance


@dataclasses.dataclass
class _Robot:
    plant: MultibodyPlant
    instance: object
    position_limits: dict | None
    frame: str
    q0: np.ndarray
    acceleration_limits: object  # array or "derive"


def _load(
    params: RobotStudyParams, plant: MultibodyPlant, enforce_limits: bool, efforts: bool = True
) -> _Robot:
    if params.robot == "urdf":
        instance = _add_urdf(plant, params.urdf_path)
        lo = plant.GetPositionLowerLimits()
        hi = plant.GetPositionUpperLimits()
        q0 = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        return _Robot(plant, instance, None, params.frame, q0, "derive")
    handles = robots.add_robot(
        plant, params.robot, enforce_position_limits=enforce_limits, effort_limits=efforts
    )
    a = robots.acceleration_limits(params.robot)
    return _Robot(
        plant,
        handles.model_instance,
        handles.position_limits,
        params.frame or robots.end_effector_frame_name(params.robot),
        robots.home_configuration(params.robot),
        "derive" if a is None else a,
    )


# Derived limits depend on the robot only (a few seconds each): computed once per process.
_DERIVED: dict = {}


def _limits_and_w(params: RobotStudyParams, robot: _Robot):
    """The filtered joints, their acceleration limits (given or derived), and w_max capped to
    what (2.28) admits per joint (the capped joints are reported)."""
    derived = None
    a = robot.acceleration_limits
    if isinstance(a, str):
        key = (params.robot, params.urdf_path, params.derived_cap)
        derived = _DERIVED.get(key)
        if derived is None:
            probe = robot_joints(
                robot.plant, robot.instance, 1.0, position_limits=robot.position_limits
            )
            derived = derive_acceleration_limits(
                robot.plant,
                probe.velocity_indices,
                probe.position_indices,
                probe.limits.q_min,
                probe.limits.q_max,
                probe.limits.v_max,
                probe.effort,
                probe.damping,
                upper=params.derived_cap,
                names=probe.names,
            )
            _DERIVED[key] = derived
        a = derived.a_max
    rj = robot_joints(robot.plant, robot.instance, a, position_limits=robot.position_limits)
    admissible = np.maximum(discrete_time_condition(rj.limits, params.dt).admissible_ratio, 0.0)
    ratio = np.minimum(params.w_ratio, admissible)
    capped = [n for n, r in zip(rj.names, ratio, strict=True) if r < params.w_ratio]
    w = check_w_max(rj, params.dt, ratio * rj.limits.a_max)
    return rj, w, capped, derived


def _joint_pd(q_target: np.ndarray, kp: float) -> AffineSystem:
    n = q_target.size
    kd = 2.0 * math.sqrt(kp)
    D = np.hstack([-kp * np.eye(n), -kd * np.eye(n)])
    return AffineSystem(
        np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros(0), np.zeros((n, 0)), D, kp * q_target
    )


def _target_pose(params, plant: MultibodyPlant, frame: str, q0: np.ndarray) -> RigidTransform:
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q0)
    X = plant.GetFrameByName(frame).CalcPoseInWorld(ctx)
    return RigidTransform(X.rotation(), X.translation() + np.asarray(params.ee_offset))


@dataclasses.dataclass
class RobotDiagramHandles:
    plant_kind: str
    names: tuple[str, ...]
    limits: object
    w_max: np.ndarray
    injected_w_max: np.ndarray
    capped: list[str]
    derived: object
    dt: float
    state_log: object
    command_log: object
    bounds_log: object
    disturbance_log: object
    log_period: float
    plant: MultibodyPlant | None
    q0: np.ndarray


def build_robot_diagram(params: RobotStudyParams, plant_kind: str = "ideal", meshcat=None):
    """The study's diagram and its handles (``plant_kind``: ideal or multibody)."""
    if plant_kind not in PLANTS:
        raise ValueError(f"plant = {plant_kind!r}; valid: {', '.join(PLANTS)}")
    builder = DiagramBuilder()
    dt = params.dt
    if plant_kind == "multibody":
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, params.plant_time_step)
        robot = _load(params, plant, enforce_limits=False, efforts=params.effort_limits)
        rj, w, capped, derived = _limits_and_w(params, robot)
        plant.SetDefaultPositions(robot.q0)
        handles = add_robust_viability_filter(
            builder,
            plant,
            robot.instance,
            dt=dt,
            w_max=w,
            acceleration_limits=rj.limits.a_max,
            task=params.task,
            frame=robot.frame if params.task == "cartesian" else None,
            position_limits=robot.position_limits,
            actuation="computed_torque",
            servo_period=params.servo_period,
            q_posture=robot.q0,
            inject_disturbance=True,
        )
        state_port = plant.get_state_output_port()
        disturbance_input = handles.disturbance
        controller = handles.filter
        if meshcat is not None:
            MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
        log_period = params.plant_time_step
        model = plant
    else:
        model = MultibodyPlant(0.0)
        robot = _load(params, model, enforce_limits=False)
        rj, w, capped, derived = _limits_and_w(params, robot)
        n = len(rj.names)
        ideal = builder.AddSystem(IdealAccelerationPlant(n, q0=robot.q0))
        state_port = ideal.GetOutputPort("state")
        fparams = ViabilityFilterParams(rj.limits, dt, w)
        if params.task == "joint":
            controller = builder.AddSystem(RobustViabilityFilter(fparams))
        else:
            qp = TaskSpaceQPParams(filter=fparams, q_posture=robot.q0)
            controller = builder.AddSystem(
                TaskSpaceViabilityQP(model, model.GetFrameByName(robot.frame), qp)
            )
        builder.Connect(state_port, controller.GetInputPort("state"))
        builder.Connect(
            controller.GetOutputPort("acceleration"), ideal.GetInputPort("acceleration")
        )
        disturbance_input = ideal.GetInputPort("disturbance")
        log_period = dt
        plant = None
    injected = params.injected_fraction * w
    source = builder.AddSystem(HeldDisturbance(injected, dt, params.disturbance, params.seed))
    builder.Connect(state_port, source.GetInputPort("state"))
    builder.Connect(source.GetOutputPort("disturbance"), disturbance_input)
    if params.task == "joint":
        pd = builder.AddSystem(_joint_pd(rj.limits.q_max + params.target_beyond, params.kp))
        builder.Connect(state_port, pd.get_input_port())
        builder.Connect(pd.get_output_port(), controller.GetInputPort("desired_acceleration"))
    else:
        target = _target_pose(params, model, robot.frame, robot.q0)
        pose = builder.AddSystem(ConstantValueSource(Value(target)))
        builder.Connect(pose.get_output_port(), controller.GetInputPort("ee_pose_desired"))
    handles = RobotDiagramHandles(
        plant_kind=plant_kind,
        names=rj.names,
        limits=rj.limits,
        w_max=w,
        injected_w_max=injected,
        capped=capped,
        derived=derived,
        dt=dt,
        state_log=LogVectorOutput(state_port, builder, log_period),
        command_log=LogVectorOutput(controller.GetOutputPort("acceleration"), builder, dt),
        bounds_log=LogVectorOutput(controller.GetOutputPort("bounds"), builder, dt),
        disturbance_log=LogVectorOutput(source.GetOutputPort("disturbance"), builder, dt),
        log_period=log_period,
        plant=plant,
        q0=robot.q0,
    )
    diagram = builder.Build()
    diagram.set_name(f"{params.robot}_{params.task}_{plant_kind}")
    return diagram, handles


def simulate(
    diagram, h: RobotDiagramHandles, duration: float, meshcat=None, config=None, extra_logs=None
) -> dict:
    """Runs the diagram; returns the per-step arrays, the violations and (multibody) the gap.
    ``config``: a ``SimulatorConfig`` for a multibody run (a continuous plant's integrator);
    ``extra_logs``: {name: VectorLogSink} of the diagram, returned as ``logs[name]`` (data)."""
    dt = h.dt
    steps = round(duration / dt)
    if steps < 1:
        raise ValueError(f"duration = {duration} is shorter than one control period {dt}")
    simulator = Simulator(diagram)
    if h.plant is None:
        ResetIntegratorFromFlags(simulator, "runge_kutta2", dt)
        simulator.get_mutable_integrator().set_fixed_step_mode(True)
    elif config is not None:
        ApplySimulatorConfig(config, simulator)
    simulator.Initialize()
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=True)
    start = time.perf_counter()
    simulator.AdvanceTo(steps * dt)
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    ctx = simulator.get_context()
    n = h.limits.n_joints

    def log(logger):
        found = logger.FindLog(ctx)
        return found.sample_times(), found.data()

    t_cmd, a = log(h.command_log)
    bounds = log(h.bounds_log)[1]
    w = log(h.disturbance_log)[1]
    t_x, x = log(h.state_log)
    columns = np.rint(t_cmd / h.log_period).astype(int)
    xk = x[:, columns]
    a, lb, ub, w = a[:, 1:], bounds[:n, 1:], bounds[n:, 1:], w[:, 1:]
    q, v = xk[:n], xk[n:]
    lim = h.limits
    lo, hi, vmax = lim.q_min[:, None], lim.q_max[:, None], lim.v_max[:, None]
    if h.plant is None:
        c = a + w
        top = max_position_within_step(q[:, :-1], v[:, :-1], c, dt)
        bottom = min_position_within_step(q[:, :-1], v[:, :-1], c, dt)
        pos = np.maximum(np.maximum(top - hi, lo - bottom), 0.0)
        vel = np.maximum(np.abs(v) - vmax, 0.0)
        vel = np.maximum(vel[:, :-1], vel[:, 1:])
        gap = None
    else:
        step_of = np.clip((t_x / dt - 1e-9).astype(int), 0, steps - 1)
        fine_pos = np.maximum(np.maximum(x[:n] - hi, lo - x[:n]), 0.0)
        fine_vel = np.maximum(np.abs(x[n:]) - vmax, 0.0)
        pos = np.zeros((n, steps))
        vel = np.zeros((n, steps))
        np.maximum.at(pos.T, step_of, fine_pos.T)
        np.maximum.at(vel.T, step_of, fine_vel.T)
        c = a + w
        dv = (v[:, 1:] - v[:, :-1]) / dt - c
        dq = 2.0 * (q[:, 1:] - q[:, :-1] - dt * v[:, :-1]) / dt**2 - c
        per_step = np.maximum(np.abs(dv), np.abs(dq)).max(axis=1)
        admissible = discrete_time_condition(lim, dt).admissible_ratio
        gap = {
            "per_step": per_step.tolist(),
            "max_per_step": float(per_step.max()),
            "worst_joint": h.names[int(np.argmax(per_step / lim.a_max))],
            "covering_ratio": float(((h.injected_w_max + per_step) / lim.a_max).max()),
            "admissible_ratio": float(admissible.min()),
        }
    violating = (pos > VIOLATION_TOLERANCE) | (vel > VIOLATION_TOLERANCE)
    worst = int(np.argmax(np.maximum(pos.max(axis=1), vel.max(axis=1))))
    metrics = {
        "max_position_violation": float(pos.max()),
        "max_velocity_violation": float(vel.max()),
        "steps_in_violation": int(np.any(violating, axis=0).sum()),
        "steps": int(steps),
        "worst_joint": h.names[worst] if violating.any() else None,
        "realtime_factor": float(steps * dt / wall) if wall > 0 else math.inf,
    }
    return {
        "t": t_cmd,
        "q": q,
        "v": v,
        "a": a,
        "lb": lb,
        "ub": ub,
        "w": w,
        "metrics": metrics,
        "gap": gap,
        "logs": {name: sink.FindLog(ctx).data() for name, sink in (extra_logs or {}).items()},
    }


def plot_joints(run: dict, h: RobotDiagramHandles, path: Path, title: str) -> Path:
    """Every joint's position, velocity and commanded acceleration against its bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = h.limits.n_joints
    fig, axes = plt.subplots(n, 3, figsize=(13, 1.9 * n + 0.8), sharex=True, squeeze=False)
    t = run["t"]
    lim = h.limits
    for i in range(n):
        ax_q, ax_v, ax_a = axes[i]
        ax_q.plot(t, run["q"][i], "C0")
        for bound in (lim.q_min[i], lim.q_max[i]):
            ax_q.axhline(bound, color="k", ls="--", lw=0.8)
        ax_q.set_ylabel(h.names[i], fontsize=7)
        ax_v.plot(t, run["v"][i], "C1")
        for bound in (-lim.v_max[i], lim.v_max[i]):
            ax_v.axhline(bound, color="k", ls="--", lw=0.8)
        ts = t[:-1]
        ax_a.step(ts, run["a"][i], "C2", where="post", label="command")
        ax_a.step(ts, run["lb"][i], "C3", where="post", lw=0.7, label="lb")
        ax_a.step(ts, run["ub"][i], "C4", where="post", lw=0.7, label="ub")
        for bound in (-lim.a_max[i], lim.a_max[i]):
            ax_a.axhline(bound, color="k", ls=":", lw=0.8)
    axes[0, 0].set_title("q [rad] and limits")
    axes[0, 1].set_title("v [rad/s] and v_max")
    axes[0, 2].set_title("commanded a [rad/s^2], bounds, a_max")
    axes[0, 2].legend(fontsize=6, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run_study(
    params: RobotStudyParams,
    plants=PLANTS,
    out_dir: Path | None = None,
    meshcat=None,
    figures: bool = True,
) -> dict:
    """Params -> result: per plant the violations (and the gap), figures written to out_dir."""
    result = {"params": dataclasses.asdict(params), "plants": {}, "figures": []}
    for kind in plants:
        diagram, h = build_robot_diagram(params, kind, meshcat if kind == "multibody" else None)
        run = simulate(diagram, h, params.duration, meshcat if kind == "multibody" else None)
        entry = {
            "joints": list(h.names),
            "a_max": h.limits.a_max.tolist(),
            "w_max": h.w_max.tolist(),
            "capped_joints": h.capped,
            "metrics": run["metrics"],
            "gap": run["gap"],
        }
        if h.derived is not None:
            entry["derived_acceleration_limits"] = {
                "method": h.derived.method,
                "certified": h.derived.certified,
                "scale": h.derived.scale,
                "sampled_scale": h.derived.sampled_scale,
            }
        result["plants"][kind] = entry
        if figures and out_dir is not None:
            name = f"robot_{params.robot}_{params.task}_{params.disturbance}_{kind}.png"
            title = (
                f"{params.robot}, {params.task} task, {params.disturbance} disturbance, "
                f"{kind} plant (dt {params.dt} s)"
            )
            result["figures"].append(str(plot_joints(run, h, Path(out_dir) / name, title)))
    return result


def format_result(result: dict) -> str:
    p = result["params"]
    lines = [
        f"{p['robot']}, {p['task']} task, disturbance {p['disturbance']}, "
        f"dt {p['dt']} s, {p['duration']} s"
    ]
    lines.append(
        f"  {'plant':10s} {'max pos viol [rad]':>19s} {'max vel viol [rad/s]':>21s} "
        f"{'steps in viol':>14s}  worst joint   RTF"
    )
    for kind, entry in result["plants"].items():
        m = entry["metrics"]
        lines.append(
            f"  {kind:10s} {m['max_position_violation']:19.3e} {m['max_velocity_violation']:21.3e} "
            f"{m['steps_in_violation']:>6d} / {m['steps']:<5d}  {m['worst_joint'] or '-':12s}"
            f"{m['realtime_factor']:6.1f}"
        )
        if entry["gap"]:
            g = entry["gap"]
            lines.append(
                f"    measured gap: max per-step {g['max_per_step']:.3g} rad/s^2 (worst "
                f"{g['worst_joint']}), covering ratio {g['covering_ratio']:.3f} vs admissible "
                f"{g['admissible_ratio']:.3f}"
            )
        if entry["capped_joints"]:
            lines.append(f"    w_max capped by (2.28): {', '.join(entry['capped_joints'])}")
    for f in result["figures"]:
        lines.append(f"figure: {f}")
    return "\n".join(lines)


def _register_robot(parser) -> None:
    add_flag(parser, "--robot", "robot", choices=robots.ROBOT_NAMES, help="robot (panda)")
    add_flag(parser, "--urdf", "urdf_path", help="a URDF file instead of --robot (with --frame)")
    add_flag(parser, "--frame", "frame", help="end-effector frame (Cartesian task)")
    add_flag(parser, "--task", "task", choices=TASKS, help="joint or cartesian (joint)")
    parser.add_argument(
        "--disturbance",
        choices=(*DISTURBANCES, "all"),
        default=None,
        help="disturbance (the params' one, sign by default); all: random, max, sign",
    )
    parser.add_argument("--plant", choices=(*PLANTS, "both"), default="both", help="(both)")
    add_flag(parser, "--duration", "duration", type=float, help="s (2)")
    add_flag(parser, "--dt", "dt", type=float, help="control period, s (0.01)")
    add_flag(parser, "--w-ratio", "w_ratio", type=float, help="w_max / a_max (1/3)")
    add_flag(parser, "--seed", "seed", type=int, help="seed of the random disturbance (0)")
    parser.add_argument("--no-figures", action="store_true", help="only the tables")
    add_flag(
        parser,
        "--no-effort-limits",
        "effort_limits",
        action="store_const",
        const=False,
        help="multibody: actuators without the URDF effort limits (unlimited torque)",
    )


def _run_robot(args) -> int:
    base = args.params
    if base.robot != "urdf" and base.urdf_path:
        base = dataclasses.replace(base, robot="urdf")
    if args.disturbance == "all":
        kinds = STUDY_DISTURBANCES
    else:
        kinds = (args.disturbance or base.disturbance,)
    plants = PLANTS if args.plant == "both" else (args.plant,)

    def study(params, ctx):
        results = []
        for kind in kinds:
            one = dataclasses.replace(base, disturbance=kind)
            result = run_study(one, plants, ctx.out, ctx.meshcat, figures=not args.no_figures)
            name = f"robot_{one.robot}_{one.task}_{one.disturbance}.json"
            result["table"] = str(write_json(ctx.out / name, result))
            results.append(result)
        return {"runs": results} if len(results) > 1 else results[0]

    def text(result: dict) -> str:
        return "\n".join(format_result(r) for r in result.get("runs", [result]))

    return run_study_command(args, study, folder="viability_robot", text=text)


ROBOT_COMMAND = Command(
    help="the robust filter on a real arm (Panda, UR5, Kinova, Baxter or a URDF)",
    description="A real arm pushed beyond its limits under disturbance, on the ideal "
    "plant q''=a+w and on its MultibodyPlant; prints the violations per plant.",
    schema=RobotStudyParams,
    register=_register_robot,
    run=_run_robot,
    meshcat="show the multibody runs live",
)
