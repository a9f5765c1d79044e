"""Baxter under the robust viability filter: joint-space (Figs. 2.12-2.23) and Cartesian
(Figs. 2.24-2.32) tests of thesis Sec. 2.4.2, on two plants.

* ``ideal``: the thesis setting, ``q'' = a + w`` per joint with ``a`` and ``w`` held over each
  control period (:class:`systems.acceleration_plant.IdealAccelerationPlant`). The robust filter
  must show zero violations here.
* ``multibody``: the real Baxter ``MultibodyPlant`` (14 arm joints) driven by the inverse-dynamics
  torques ``tau = M(q_k)(a + w) + C v - g + D v`` (D: the URDF's joint damping) sampled at each
  control instant and held over the period (or recomputed at ``MultibodyParams.torque_period``) (:class:`systems.acceleration_plant.InverseDynamicsTorque`). Within a period ``M``, ``C``
  and ``g`` change while the torque does not, so the real acceleration drifts from ``a + w``; the
  run measures that gap and the ``w_max`` that would cover it.

Every run compares the naive, viability and robust bounds and reports, per method: the largest
position violation (rad, at any instant), the largest velocity violation (rad/s) and the number of
control steps in violation.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import MeshcatVisualizer
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, LogVectorOutput
from robust_dexterity.models import baxter
from robust_dexterity.models.checks import check_count, check_positive, check_range
from robust_dexterity.sims.common import pyplot, save_figure, save_replay
from robust_dexterity.sims.viability.tables import format_table
from robust_dexterity.synthesis.viability import (
    DISTURBANCES,
    METHODS,
    JointLimits,
    discrete_time_condition,
    is_viable,
    sampled_step_violations,
    step_violations,
    violation_summary,
)
from robust_dexterity.systems.acceleration_plant import (
    HeldDisturbance,
    IdealAccelerationPlant,
    InverseDynamicsTorque,
)
from robust_dexterity.systems.viability_filter import (
    RobustViabilityFilter,
    TaskSpaceQPParams,
    TaskSpaceViabilityQP,
    ViabilityFilterParams,
)

PLANTS = ("ideal", "multibody")
# Position/velocity excesses below this are rounding, not violations (rad, rad/s).


# ------------------------------------------------------------------------------------------------
# Parameters
# ------------------------------------------------------------------------------------------------


@dataclass
class DisturbanceParams:
    """The disturbance on every arm joint: ``w_max = ratio * a_max`` (Sec. 2.4: alpha = 1/3).

    ``cap_to_admissible``: joints whose discrete-time condition (2.28) admits less than ``ratio``
    get their admissible ratio instead (reported in the results). At ``dt = 0.05 s`` the elbow
    joints e0, e1 (``v_max = 1.5``, ``a_max = 30``) admit no disturbance at all
    (``v_max = dt a_max`` exactly), contrary to the thesis' "conditions verified". Without the cap
    the robust filter refuses the scenario with a ``ValueError``.
    """

    kind: str = "sign"  # random | max | min | sign (velocity-sign adversary, Figs. 2.18-2.23)
    ratio: float = 1.0 / 3.0  # alpha of (2.28)
    cap_to_admissible: bool = True
    seed: int = 0  # for kind = "random"
    # The disturbance actually injected is this fraction of the w_max the filter is told about:
    # < 1 leaves the filter a margin for model error (the multibody gap), 1 is the thesis test.
    injected_fraction: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCES:
            raise ValueError(f"disturbance = {self.kind!r}; valid: {', '.join(DISTURBANCES)}")
        check_range("disturbance ratio", self.ratio, 0.0, 1.0, open_high=True)
        check_range("injected_fraction", self.injected_fraction, 0.0, 1.0)
        check_count("disturbance seed", self.seed, minimum=0)

    def w_max(self, limits: JointLimits, dt: float) -> tuple[np.ndarray, list[str]]:
        """Per-joint ``w_max`` and the names of the joints whose ratio was capped."""
        ratio = np.full(limits.n_joints, self.ratio)
        capped: list[str] = []
        if self.cap_to_admissible:
            admissible = np.maximum(discrete_time_condition(limits, dt).admissible_ratio, 0.0)
            low = admissible < ratio
            ratio = np.where(low, admissible, ratio)
            capped = [baxter.ARM_JOINT_NAMES[i] for i in np.flatnonzero(low)]
        return ratio * limits.a_max, capped


@dataclass
class MultibodyParams:
    """The real-plant run. ``time_step = 0`` is a continuous plant (error-controlled RK3 with
    ``max_step``); ``time_step > 0`` a discrete (SAP) plant. A discrete plant samples its input at
    the same instant the filter updates, and Drake's simultaneous discrete updates read the old
    command: the first plant step of each period still applies the previous torque (measured in
    docs/baxter.md)."""

    time_step: float = 1e-3  # s, discrete plant as on a real controller loop
    max_step: float = 1e-3  # s, integrator step bound when time_step = 0
    log_period: float = 1e-3  # s, violations on the real plant are measured on these samples
    # Period at which the inverse-dynamics torque is recomputed from the held acceleration.
    # None: once per control period (the torque is held, as the thesis' controller would); a
    # servo rate such as 1e-3 keeps the real acceleration close to a + w throughout the period.
    torque_period: float | None = None

    def __post_init__(self) -> None:
        check_positive("time_step (0: continuous plant)", self.time_step, "s", allow_zero=True)
        for name in ("max_step", "log_period"):
            check_positive(name, getattr(self, name), "s")
        if self.torque_period is not None:
            check_positive("torque_period (or None)", self.torque_period, "s")


@dataclass
class ArmJointParams:
    """Joint-space test, Sec. 2.4.2: PD (2.54) toward a target 0.5 rad beyond joint 0's upper
    limit, clamped into the bounds (2.55)."""

    duration: float = 4.0  # s
    dt: float = 0.05  # s, control period
    kp: float = 1000.0  # (2.54)
    kd: float = 2.0 * math.sqrt(1000.0)
    target_joint: int = 0  # "joint 0" = left_s0
    target_beyond_limit: float = 0.5  # rad above the joint's upper limit
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    multibody: MultibodyParams = field(default_factory=MultibodyParams)
    q0: np.ndarray | None = None  # None: the middle of every joint's range

    def __post_init__(self) -> None:
        for name in ("duration", "dt", "kp"):
            check_positive(name, getattr(self, name))
        check_count("target_joint", self.target_joint, minimum=0)
        if not 0 <= self.target_joint < baxter.NUM_ARM_JOINTS:
            raise ValueError(
                f"target_joint = {self.target_joint}; valid: 0..{baxter.NUM_ARM_JOINTS - 1}"
            )


@dataclass
class ArmCartesianParams:
    """Cartesian test, Sec. 2.4.2: task-space inverse dynamics QP (2.56)/(2.57) toward an
    end-effector target outside the workspace, with a postural task."""

    duration: float = 4.0  # s
    dt: float = 0.01  # s, control period
    kp: float = 10.0  # (2.57)
    kd: float = 2.0 * math.sqrt(10.0)
    postural_weight: float = 1e-3  # a of (2.56)
    side: str = "left"  # which arm's end effector is driven
    # Target: the initial gripper position moved by this offset (m, world frame), orientation
    # kept. Without disturbance the gripper stops 1.11 m short of it: outside the workspace.
    target_offset: tuple[float, float, float] = (1.2, 0.6, 0.4)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)
    multibody: MultibodyParams = field(default_factory=MultibodyParams)
    q0: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("duration", "dt", "kp"):
            check_positive(name, getattr(self, name))
        if self.side not in baxter.END_EFFECTOR_FRAME_NAMES:
            raise ValueError(
                f"side = {self.side!r}; valid: {', '.join(baxter.END_EFFECTOR_FRAME_NAMES)}"
            )


def _initial_configuration(q0) -> np.ndarray:
    if q0 is None:
        return baxter.default_arm_configuration()
    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (baxter.NUM_ARM_JOINTS,):
        raise ValueError(f"q0 has shape {q0.shape}, expected ({baxter.NUM_ARM_JOINTS},)")
    return q0


# ------------------------------------------------------------------------------------------------
# Diagrams
# ------------------------------------------------------------------------------------------------


@dataclass
class ArmDiagramHandles:
    """What a caller needs from a built arm diagram (all vectors in ``ARM_JOINT_NAMES`` order)."""

    plant_kind: str
    method: str
    dt: float
    limits: JointLimits
    w_max: np.ndarray  # disturbance bound the filter is given, per joint
    injected_w_max: np.ndarray  # disturbance bound actually injected (fraction of w_max)
    capped_joints: list[str]
    controller: object  # RobustViabilityFilter or TaskSpaceViabilityQP
    state_log: object  # [q, v]: control rate (ideal) or MultibodyParams.log_period (multibody)
    command_log: object  # filtered acceleration, control rate
    bounds_log: object  # [lb, ub], control rate
    disturbance_log: object  # w, control rate
    plant: MultibodyPlant | None = None  # the simulated MultibodyPlant (multibody runs)
    acceleration_log: object | None = None  # multibody: the plant's real accelerations
    log_period: float = 0.0  # of state_log
    max_step: float = 1e-3  # integrator step bound of a continuous multibody plant
    ee_frame: object = None  # Cartesian: the driven end-effector frame (of model_plant)
    model_plant: MultibodyPlant | None = None  # Cartesian: the kinematic model of the QP
    ee_target: RigidTransform | None = None
    ee_desired_log: object | None = None  # Cartesian: vdot_d of (2.57)
    ee_commanded_log: object | None = None  # Cartesian: J qdd + Jdot v


def joint_pd(q_target: np.ndarray, kp: float, kd: float) -> AffineSystem:
    """(2.54) ``qdd_d = kp (q_d - q) - kd v`` as a stateless affine system (``[q, v]`` -> qdd_d)."""
    n = q_target.size
    feedback = np.hstack([-kp * np.eye(n), -kd * np.eye(n)])
    return AffineSystem(
        np.zeros((0, 0)),
        np.zeros((0, 2 * n)),
        np.zeros(0),
        np.zeros((n, 0)),
        feedback,
        kp * q_target,
        0.0,
    )


def _add_plant(builder, plant_kind: str, q0: np.ndarray, mb: MultibodyParams, meshcat):
    """The simulated plant; returns ``(system, state_port)`` (``[q, v]`` of the 14 arm joints)."""
    n = baxter.NUM_ARM_JOINTS
    if plant_kind == "ideal":
        plant = builder.AddSystem(IdealAccelerationPlant(n, q0=q0))
        plant.set_name("ideal_acceleration_plant")
        return plant, plant.GetOutputPort("state")
    if plant_kind != "multibody":
        raise ValueError(f"plant = {plant_kind!r}; valid: {', '.join(PLANTS)}")
    mbp, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=mb.time_step)
    handles = baxter.add_baxter(mbp, simplified_visuals=meshcat is not None)
    if not np.array_equal(handles.velocity_indices, np.arange(n)):
        raise RuntimeError("the Baxter plant's velocities are not in ARM_JOINT_NAMES order")
    mbp.SetDefaultPositions(q0)
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    return mbp, mbp.get_state_output_port()


def _connect_plant_and_logs(
    builder,
    plant_kind,
    system,
    state_port,
    command_port,
    controller,
    disturbance,
    limits,
    w_max,
    capped,
    method,
    dt,
    mb,
) -> ArmDiagramHandles:
    w_port = disturbance.GetOutputPort("disturbance")
    if plant_kind == "ideal":
        builder.Connect(command_port, system.GetInputPort("acceleration"))
        builder.Connect(w_port, system.GetInputPort("disturbance"))
        log_period, acceleration_log = dt, None
    else:
        torque_period = dt if mb.torque_period is None else mb.torque_period
        for name, period in (("torque_period", torque_period), ("log_period", mb.log_period)):
            if not math.isclose(dt / period, round(dt / period), rel_tol=1e-9):
                raise ValueError(f"{name} = {period} must divide the control period dt = {dt}")
        torque = builder.AddSystem(InverseDynamicsTorque(system, torque_period))
        torque.set_name("inverse_dynamics_torque")
        builder.Connect(state_port, torque.GetInputPort("state"))
        builder.Connect(command_port, torque.GetInputPort("acceleration"))
        builder.Connect(w_port, torque.GetInputPort("disturbance"))
        builder.Connect(torque.GetOutputPort("actuation"), system.get_actuation_input_port())
        log_period = mb.log_period
        acceleration_log = LogVectorOutput(
            system.get_generalized_acceleration_output_port(), builder, log_period
        )
    return ArmDiagramHandles(
        plant_kind=plant_kind,
        method=method,
        dt=dt,
        limits=limits,
        w_max=w_max,
        injected_w_max=disturbance.w_max,
        capped_joints=capped,
        controller=controller,
        state_log=LogVectorOutput(state_port, builder, log_period),
        command_log=LogVectorOutput(command_port, builder, dt),
        bounds_log=LogVectorOutput(controller.GetOutputPort("bounds"), builder, dt),
        disturbance_log=LogVectorOutput(w_port, builder, dt),
        plant=system if plant_kind == "multibody" else None,
        acceleration_log=acceleration_log,
        log_period=log_period,
        max_step=mb.max_step,
    )


def _add_disturbance(builder, state_port, w_max, dt, dist: DisturbanceParams):
    injected = dist.injected_fraction * w_max
    source = builder.AddSystem(HeldDisturbance(injected, dt, dist.kind, dist.seed))
    source.set_name(f"disturbance_{dist.kind}")
    builder.Connect(state_port, source.GetInputPort("state"))
    return source


def build_arm_joint_diagram(
    params: ArmJointParams, method: str = "robust", plant: str = "ideal", meshcat=None
):
    """Joint space: PD (2.54) -> ``RobustViabilityFilter`` (2.55) -> plant, plus the held
    disturbance. Returns ``(diagram, ArmDiagramHandles)``."""
    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    w_max, capped = params.disturbance.w_max(limits, params.dt)
    q0 = _initial_configuration(params.q0)
    builder = DiagramBuilder()
    system, state_port = _add_plant(builder, plant, q0, params.multibody, meshcat)

    q_target = q0.copy()
    j = params.target_joint
    q_target[j] = limits.q_max[j] + params.target_beyond_limit
    pd = builder.AddSystem(joint_pd(q_target, params.kp, params.kd))
    pd.set_name("joint_pd")
    filt = builder.AddSystem(
        RobustViabilityFilter(ViabilityFilterParams(limits, params.dt, w_max, method))
    )
    filt.set_name(f"viability_filter_{method}")
    builder.Connect(state_port, pd.get_input_port())
    builder.Connect(pd.get_output_port(), filt.GetInputPort("desired_acceleration"))
    builder.Connect(state_port, filt.GetInputPort("state"))
    disturbance = _add_disturbance(builder, state_port, w_max, params.dt, params.disturbance)
    handles = _connect_plant_and_logs(
        builder,
        plant,
        system,
        state_port,
        filt.GetOutputPort("acceleration"),
        filt,
        disturbance,
        limits,
        w_max,
        capped,
        method,
        params.dt,
        params.multibody,
    )
    diagram = builder.Build()
    diagram.set_name(f"baxter_joint_space_{method}_{plant}")
    return diagram, handles


def _kinematic_model() -> tuple[MultibodyPlant, baxter.BaxterHandles]:
    model = MultibodyPlant(time_step=0.0)
    return model, baxter.add_baxter(model)


def cartesian_target(params: ArmCartesianParams, q0: np.ndarray | None = None) -> RigidTransform:
    """The end-effector target: the initial gripper pose shifted by ``params.target_offset``."""
    model, handles = _kinematic_model()
    context = model.CreateDefaultContext()
    model.SetPositions(context, _initial_configuration(q0 if q0 is not None else params.q0))
    X_WE = handles.end_effector_frames[params.side].CalcPoseInWorld(context)
    return RigidTransform(X_WE.rotation(), X_WE.translation() + np.asarray(params.target_offset))


def build_arm_cartesian_diagram(
    params: ArmCartesianParams, method: str = "robust", plant: str = "ideal", meshcat=None
):
    """Cartesian: ``TaskSpaceViabilityQP`` (2.56)/(2.57) -> plant, plus the held disturbance.

    The QP gets its own kinematic Baxter model (it never reads the simulated plant's context).
    Returns ``(diagram, ArmDiagramHandles)``.
    """
    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    w_max, capped = params.disturbance.w_max(limits, params.dt)
    q0 = _initial_configuration(params.q0)
    builder = DiagramBuilder()
    system, state_port = _add_plant(builder, plant, q0, params.multibody, meshcat)

    model, model_handles = _kinematic_model()
    ee_frame = model_handles.end_effector_frames[params.side]
    target = cartesian_target(params, q0)
    qp_params = TaskSpaceQPParams(
        filter=ViabilityFilterParams(limits, params.dt, w_max, method),
        kp=params.kp,
        kd=params.kd,
        postural_weight=params.postural_weight,
        q_posture=q0,
        ee_pose_desired=target,
    )
    qp = builder.AddSystem(TaskSpaceViabilityQP(model, ee_frame, qp_params))
    qp.set_name(f"task_space_viability_qp_{method}")
    builder.Connect(state_port, qp.GetInputPort("state"))
    disturbance = _add_disturbance(builder, state_port, w_max, params.dt, params.disturbance)
    handles = _connect_plant_and_logs(
        builder,
        plant,
        system,
        state_port,
        qp.GetOutputPort("acceleration"),
        qp,
        disturbance,
        limits,
        w_max,
        capped,
        method,
        params.dt,
        params.multibody,
    )
    handles.ee_frame = ee_frame
    handles.model_plant = model
    handles.ee_target = target
    handles.ee_desired_log = LogVectorOutput(
        qp.GetOutputPort("ee_acceleration_desired"), builder, params.dt
    )
    handles.ee_commanded_log = LogVectorOutput(
        qp.GetOutputPort("ee_acceleration_commanded"), builder, params.dt
    )
    diagram = builder.Build()
    diagram.set_name(f"baxter_cartesian_{method}_{plant}")
    return diagram, handles


# ------------------------------------------------------------------------------------------------
# Simulation and metrics
# ------------------------------------------------------------------------------------------------


@dataclass
class ArmRun:
    """One simulated run, as per-control-step arrays (joints x steps).

    Step ``k`` starts at ``t[k]`` in state ``(q[:, k], v[:, k])`` and holds the command
    ``a[:, k]`` (bounds ``lb``, ``ub``) and the disturbance ``w[:, k]`` until ``t[k + 1]``.
    Multibody runs also keep the fine samples (``fine_t``, ``fine_x``, ``fine_vdot``).
    """

    handles: ArmDiagramHandles
    t: np.ndarray  # K + 1 control instants
    q: np.ndarray  # n x (K + 1)
    v: np.ndarray
    a: np.ndarray  # n x K
    lb: np.ndarray
    ub: np.ndarray
    w: np.ndarray
    wall_time: float
    fine_t: np.ndarray | None = None
    fine_x: np.ndarray | None = None
    fine_vdot: np.ndarray | None = None
    ee_desired: np.ndarray | None = None  # 6 x K
    ee_commanded: np.ndarray | None = None

    @property
    def simulated_time(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def realtime_factor(self) -> float:
        return self.simulated_time / self.wall_time if self.wall_time > 0 else math.inf


def simulate(diagram, handles: ArmDiagramHandles, duration: float, meshcat=None) -> ArmRun:
    """Runs ``diagram`` for ``duration`` seconds and slices the logs into control steps.

    The ideal plant is integrated by fixed-step RK2 with the control period as step (exact for
    the piecewise-constant acceleration); a continuous multibody plant by RK3 with
    ``max_step``; a discrete one by its own time step.
    """
    dt = handles.dt
    steps = round(duration / dt)
    if steps < 1:
        raise ValueError(f"duration = {duration} is shorter than one control period {dt}")
    simulator = Simulator(diagram)
    if handles.plant_kind == "ideal":
        ResetIntegratorFromFlags(simulator, "runge_kutta2", dt)
        simulator.get_mutable_integrator().set_fixed_step_mode(True)
    elif handles.plant is not None and handles.plant.time_step() == 0.0:
        ResetIntegratorFromFlags(simulator, "runge_kutta3", handles.max_step)
    simulator.Initialize()
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=True)
    start = time.perf_counter()
    simulator.AdvanceTo(steps * dt)
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    context = simulator.get_context()

    def log(logger):
        found = logger.FindLog(context)
        return found.sample_times(), found.data()

    # A timed log at t_k is written before the discrete updates at t_k: column k + 1 of the
    # command, bounds and disturbance logs is what was held over step k.
    t_cmd, a = log(handles.command_log)
    _, bounds = log(handles.bounds_log)
    _, w = log(handles.disturbance_log)
    n = handles.limits.n_joints
    t_x, x = log(handles.state_log)
    control_columns = np.rint(t_cmd / handles.log_period).astype(int)
    if handles.plant_kind == "ideal":
        control_columns = np.arange(t_cmd.size)
    xk = x[:, control_columns]
    run = ArmRun(
        handles=handles,
        t=t_cmd,
        q=xk[:n],
        v=xk[n:],
        a=a[:, 1:],
        lb=bounds[:n, 1:],
        ub=bounds[n:, 1:],
        w=w[:, 1:],
        wall_time=wall,
    )
    if handles.plant_kind == "multibody":
        run.fine_t, run.fine_x = t_x, x
        run.fine_vdot = log(handles.acceleration_log)[1]
    if handles.ee_desired_log is not None:
        run.ee_desired = log(handles.ee_desired_log)[1][:, 1:]
        run.ee_commanded = log(handles.ee_commanded_log)[1][:, 1:]
    return run


def violation_metrics(run: ArmRun) -> dict:
    """Max position violation (rad, at any instant), max velocity violation (rad/s), steps in
    violation, and which joint violated most.

    Ideal plant: exact, from the closed-form trajectory within each step. Multibody plant: on the
    fine samples, grouped by control step.
    """
    limits = run.handles.limits
    dt = run.handles.dt
    steps = run.a.shape[1]
    if run.fine_t is None:
        position, velocity = step_violations(run.q, run.v, run.a + run.w, limits, dt)
    else:
        n = limits.n_joints
        position, velocity = sampled_step_violations(
            run.fine_t, run.fine_x[:n], run.fine_x[n:], limits, dt, steps
        )
    summary = violation_summary(position, velocity)
    worst_joint = int(np.argmax(np.maximum(position.max(axis=1), velocity.max(axis=1))))
    return {
        **summary,
        "worst_joint": baxter.ARM_JOINT_NAMES[worst_joint]
        if summary["steps_in_violation"]
        else None,
        "per_joint_max_position_violation": position.max(axis=1),
        "per_joint_max_velocity_violation": velocity.max(axis=1),
    }


def acceleration_gap(run: ArmRun) -> dict:
    """How far the real plant's motion is from the ideal ``q'' = a + w`` (multibody runs only).

    * ``instantaneous``: ``max |vdot(t) - (a_k + w_k)|`` over the fine samples, per joint.
    * ``per_step``: the acceleration error that, added to ``a_k + w_k`` for a whole step, would
      reproduce the real velocity change and the real position change of that step (the
      larger of the two), per joint. This is the extra disturbance the bounds must cover.
    * ``covering_w_max``: injected ``w_max`` + ``per_step``; ``covering_ratio`` its ratio to
      ``a_max``, next to the ratio the discrete-time condition admits.
    """
    if run.fine_t is None:
        raise ValueError("acceleration_gap needs a multibody run (fine samples)")
    h = run.handles
    dt = h.dt
    steps = run.a.shape[1]
    c = run.a + run.w
    step_of = np.clip((run.fine_t / dt - 1e-9).astype(int), 0, steps - 1)
    inside = run.fine_t > 1e-12  # the t = 0 sample precedes the first update
    instantaneous = np.abs(run.fine_vdot[:, inside] - c[:, step_of[inside]]).max(axis=1)
    dv = (run.v[:, 1:] - run.v[:, :-1]) / dt - c
    dq = 2.0 * (run.q[:, 1:] - run.q[:, :-1] - dt * run.v[:, :-1]) / dt**2 - c
    per_step = np.maximum(np.abs(dv), np.abs(dq)).max(axis=1)
    covering = h.injected_w_max + per_step
    admissible = discrete_time_condition(h.limits, dt).admissible_ratio
    return {
        "instantaneous": instantaneous,
        "per_step": per_step,
        "covering_w_max": covering,
        "covering_ratio": covering / h.limits.a_max,
        "admissible_ratio": admissible,
        "max_instantaneous": float(instantaneous.max()),
        "max_per_step": float(per_step.max()),
        "max_per_step_joint": baxter.ARM_JOINT_NAMES[int(np.argmax(per_step))],
        "worst_joint": baxter.ARM_JOINT_NAMES[int(np.argmax(per_step / h.limits.a_max))],
        "max_per_step_over_a_max": float((per_step / h.limits.a_max).max()),
    }


# ------------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------------


def _series(run: ArmRun, joint: int):
    """Time, position and velocity samples of one joint (fine samples for multibody runs)."""
    if run.fine_t is not None:
        n = run.handles.limits.n_joints
        return run.fine_t, run.fine_x[joint], run.fine_x[n + joint]
    return run.t, run.q[joint], run.v[joint]


def plot_joint_time(runs: dict[str, ArmRun], joint: int, path: Path, title: str) -> Path:
    """Figs. 2.12/2.14/2.16 style: q, v and the command with its bounds, one column per method."""
    plt = pyplot()
    methods = list(runs)
    fig, axes = plt.subplots(
        3, len(methods), figsize=(4.2 * len(methods), 7.5), squeeze=False, sharex=True
    )
    for col, method in enumerate(methods):
        run = runs[method]
        limits = run.handles.limits
        t, q, v = _series(run, joint)
        ax = axes[0, col]
        ax.plot(t, q, color="C0", label="q")
        for bound in (limits.q_min[joint], limits.q_max[joint]):
            ax.axhline(bound, color="k", ls="--", lw=0.8)
        ax.set_title(f"{method}")
        ax.set_ylabel("q [rad]")
        ax = axes[1, col]
        ax.plot(t, v, color="C1")
        for bound in (-limits.v_max[joint], limits.v_max[joint]):
            ax.axhline(bound, color="k", ls="--", lw=0.8)
        ax.set_ylabel("v [rad/s]")
        ax = axes[2, col]
        ts = run.t[:-1]
        ax.step(ts, run.a[joint], where="post", color="C2", label="command a")
        ax.step(
            ts, run.a[joint] + run.w[joint], where="post", color="C2", alpha=0.35, label="a + w"
        )
        ax.step(ts, run.lb[joint], where="post", color="C3", lw=0.8, label="lb")
        ax.step(ts, run.ub[joint], where="post", color="C4", lw=0.8, label="ub")
        ax.set_ylabel("a [rad/s^2]")
        ax.set_xlabel("t [s]")
        if col == 0:
            ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{title}: joint {baxter.ARM_JOINT_NAMES[joint]}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    return path


def plot_state_space(runs: dict[str, ArmRun], joint: int, path: Path, title: str) -> Path:
    """Figs. 2.13/2.15/2.17 style: the (q, v) trajectory of one joint with the box of limits and
    the boundaries of the nominal (w = 0) and robust viability kernels."""
    plt = pyplot()
    methods = list(runs)
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 4.0), squeeze=False)
    any_run = next(iter(runs.values()))
    limits = any_run.handles.limits.select(joint)
    w = any_run.handles.w_max[joint]
    span_q = limits.q_max[0] - limits.q_min[0]
    qs = np.linspace(limits.q_min[0] - 0.15 * span_q, limits.q_max[0] + 0.15 * span_q, 301)
    vs = np.linspace(-1.4 * limits.v_max[0], 1.4 * limits.v_max[0], 241)
    Q, V = np.meshgrid(qs, vs)
    nominal = is_viable(Q.ravel(), V.ravel(), limits, 0.0).reshape(Q.shape)
    robust = is_viable(Q.ravel(), V.ravel(), limits, w).reshape(Q.shape)
    for col, method in enumerate(methods):
        ax = axes[0, col]
        ax.contour(Q, V, nominal.astype(float), levels=[0.5], colors="C7", linewidths=1.0)
        ax.contour(Q, V, robust.astype(float), levels=[0.5], colors="C3", linewidths=1.2)
        ax.plot([], [], color="C7", label="kernel, w = 0")
        ax.plot([], [], color="C3", label=f"robust kernel, w = {w:.3g}")
        ax.add_patch(
            plt.Rectangle(
                (limits.q_min[0], -limits.v_max[0]),
                span_q,
                2 * limits.v_max[0],
                fill=False,
                ls="--",
                color="k",
                lw=0.8,
            )
        )
        _, q, v = _series(runs[method], joint)
        ax.plot(q, v, color="C0", lw=1.0, label="trajectory")
        ax.plot(q[:1], v[:1], "o", color="C0", ms=4)
        ax.set_title(method)
        ax.set_xlabel("q [rad]")
        ax.set_ylabel("v [rad/s]")
        if col == 0:
            ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"{title}: joint {baxter.ARM_JOINT_NAMES[joint]} state space")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def end_effector_positions(run: ArmRun) -> np.ndarray:
    """World positions (3 x (K + 1)) of the driven end effector at the control instants."""
    model = run.handles.model_plant
    context = model.CreateDefaultContext()
    positions = []
    for k in range(run.t.size):
        model.SetPositions(context, run.q[:, k])
        positions.append(run.handles.ee_frame.CalcPoseInWorld(context).translation())
    return np.array(positions).T


def plot_cartesian(runs: dict[str, ArmRun], path: Path, title: str) -> Path:
    """Figs. 2.24/2.25 style: end-effector position against the target and the desired vs the
    realized (bounded) end-effector linear acceleration, one column per method."""
    plt = pyplot()
    methods = list(runs)
    fig, axes = plt.subplots(
        2, len(methods), figsize=(4.2 * len(methods), 6.0), squeeze=False, sharex=True
    )
    for col, method in enumerate(methods):
        run = runs[method]
        p = end_effector_positions(run)
        target = run.handles.ee_target.translation()
        ax = axes[0, col]
        for i, axis in enumerate("xyz"):
            ax.plot(run.t, p[i], color=f"C{i}", label=axis)
            ax.axhline(target[i], color=f"C{i}", ls=":", lw=0.8)
        ax.set_title(method)
        ax.set_ylabel("EE position [m] (dotted: target)")
        if col == 0:
            ax.legend(fontsize=7)
        ax = axes[1, col]
        ts = run.t[:-1]
        for i, axis in enumerate("xyz"):
            ax.plot(ts, run.ee_desired[3 + i], color=f"C{i}", alpha=0.35)
            ax.plot(ts, run.ee_commanded[3 + i], color=f"C{i}", label=axis)
        ax.set_ylabel("EE accel. [m/s^2] (faint: desired)")
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


# ------------------------------------------------------------------------------------------------
# Runs, tables, entry points
# ------------------------------------------------------------------------------------------------


def _table_row(metrics: dict) -> dict:
    return {
        "max_position_violation": metrics["max_position_violation"],
        "max_velocity_violation": metrics["max_velocity_violation"],
        "steps_in_violation": metrics["steps_in_violation"],
        "steps": metrics["steps"],
        "worst_joint": metrics["worst_joint"],
    }


def _gap_summary(gap: dict) -> dict:
    return {
        "max_instantaneous": gap["max_instantaneous"],
        "max_per_step": gap["max_per_step"],
        "max_per_step_joint": gap["max_per_step_joint"],
        "max_per_step_over_a_max": gap["max_per_step_over_a_max"],
        "worst_joint": gap["worst_joint"],
        "per_step": dict(zip(baxter.ARM_JOINT_NAMES, gap["per_step"], strict=True)),
        "covering_ratio": dict(zip(baxter.ARM_JOINT_NAMES, gap["covering_ratio"], strict=True)),
        "covered_by_admissible_w_max": bool(
            np.all(gap["covering_ratio"] <= gap["admissible_ratio"] + 1e-12)
        ),
    }


def _check_choice(name: str, value: str, valid) -> None:
    if value not in valid:
        raise ValueError(f"{name} = {value!r}; valid: {', '.join(valid)}")


def _run_scenario(kind: str, params, methods, plants, out_dir: Path, meshcat, progress: bool):
    build = build_arm_joint_diagram if kind == "joint" else build_arm_cartesian_diagram
    label = "arm_joint" if kind == "joint" else "arm_cartesian"
    for method in methods:
        _check_choice("method", method, METHODS)
    for plant in plants:
        _check_choice("plant", plant, PLANTS)
    from tqdm import tqdm

    jobs = [(plant, method) for plant in plants for method in methods]
    runs: dict[str, dict[str, ArmRun]] = {plant: {} for plant in plants}
    # File names carry the disturbance kind: the thesis shows both max (Figs. 2.12-2.17) and
    # velocity-sign (Figs. 2.18-2.32) runs.
    stem = f"{label}_{params.disturbance.kind}"
    result: dict = {
        "scenario": label,
        "disturbance": params.disturbance.kind,
        "name": stem,
        "params": _params_summary(params),
        "plants": {},
    }
    for plant, method in tqdm(jobs, desc=label, file=sys.stderr, disable=not progress):
        live = meshcat if plant == "multibody" else None
        diagram, handles = build(params, method, plant, live)
        run = simulate(diagram, handles, params.duration, meshcat=live)
        runs[plant][method] = run
        entry = result["plants"].setdefault(plant, {"table": {}, "realtime_factor": {}})
        entry["table"][method] = _table_row(violation_metrics(run))
        entry["realtime_factor"][method] = run.realtime_factor
        if plant == "multibody":
            entry.setdefault("acceleration_gap", {})[method] = _gap_summary(acceleration_gap(run))
            if live is not None:
                replay = save_replay(live, out_dir / f"{stem}_{method}_replay.html")
                entry.setdefault("replays", {})[method] = replay
                live.DeleteRecording()
        result["w_max"] = dict(zip(baxter.ARM_JOINT_NAMES, handles.w_max, strict=True))
        result["injected_w_max"] = dict(
            zip(baxter.ARM_JOINT_NAMES, handles.injected_w_max, strict=True)
        )
        result["w_max_capped_joints"] = handles.capped_joints
    figures = []
    for plant, by_method in runs.items():
        if kind == "joint":
            joint = params.target_joint
        else:
            joint = _most_violated_joint(by_method)
            result["plants"][plant]["plotted_joint"] = baxter.ARM_JOINT_NAMES[joint]
        title = f"Baxter {label.replace('_', ' ')}, {plant} plant, {params.disturbance.kind} w"
        figures.append(
            plot_joint_time(by_method, joint, out_dir / f"{stem}_{plant}_time.png", title)
        )
        figures.append(
            plot_state_space(by_method, joint, out_dir / f"{stem}_{plant}_state_space.png", title)
        )
        if kind == "cartesian":
            figures.append(plot_cartesian(by_method, out_dir / f"{stem}_{plant}_ee.png", title))
    result["figures"] = figures
    return result


def _most_violated_joint(by_method: dict[str, ArmRun]) -> int:
    """The joint whose limits the first method (naive, if run) exceeds most, else joint 0."""
    run = next(iter(by_method.values()))
    metrics = violation_metrics(run)
    score = np.maximum(
        metrics["per_joint_max_position_violation"], metrics["per_joint_max_velocity_violation"]
    )
    return int(np.argmax(score)) if score.max() > 0 else 0


def _params_summary(params) -> dict:
    summary = dataclasses.asdict(params)
    if summary.get("q0") is None:
        summary["q0"] = "middle of every joint's range"
    return summary


def run_arm_joint(
    params: ArmJointParams | None = None,
    methods=METHODS,
    plants=PLANTS,
    out_dir: Path = Path("out"),
    meshcat=None,
    progress: bool = True,
) -> dict:
    """Joint-space test on the chosen plants; returns tables, gaps and figure paths."""
    params = params or ArmJointParams()
    return _run_scenario(
        "joint", params, list(methods), list(plants), Path(out_dir), meshcat, progress
    )


def run_arm_cartesian(
    params: ArmCartesianParams | None = None,
    methods=METHODS,
    plants=PLANTS,
    out_dir: Path = Path("out"),
    meshcat=None,
    progress: bool = True,
) -> dict:
    """Cartesian test on the chosen plants; returns tables, gaps and figure paths."""
    params = params or ArmCartesianParams()
    return _run_scenario(
        "cartesian", params, list(methods), list(plants), Path(out_dir), meshcat, progress
    )


def print_tables(result: dict, file=None) -> None:
    file = file or sys.stdout
    for plant, entry in result["plants"].items():
        print(
            format_table(
                f"{result.get('name', result['scenario'])} on the {plant} plant", entry["table"]
            ),
            file=file,
        )
        for method, gap in entry.get("acceleration_gap", {}).items():
            print(
                f"  {method}: real vs ideal acceleration: max gap {gap['max_instantaneous']:.3g} "
                f"rad/s^2 (instantaneous), {gap['max_per_step']:.3g} rad/s^2 per step on "
                f"{gap['max_per_step_joint']}; relative to a_max, worst on {gap['worst_joint']} "
                f"({gap['max_per_step_over_a_max']:.2f} a_max); an admissible w_max covers it: "
                f"{'yes' if gap['covered_by_admissible_w_max'] else 'no'}",
                file=file,
            )
    if result.get("w_max_capped_joints"):
        print(
            f"  w_max capped to the admissible ratio (2.28) on {result['w_max_capped_joints']}",
            file=file,
        )


# ------------------------------------------------------------------------------------------------
# Command line: `rdex viability arm-joint | arm-cartesian`
# ------------------------------------------------------------------------------------------------
