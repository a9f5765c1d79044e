"""Baxter under the robust viability filter, the diagrams: joint-space (Figs. 2.12-2.23) and
Cartesian (Figs. 2.24-2.32) tests of thesis Sec. 2.4.2, on two plants (``plant.py``).

* ``ideal``: the thesis setting, ``q'' = a + w`` per joint with ``a`` and ``w`` held over each
  control period (:class:`systems.acceleration_plant.IdealAccelerationPlant`). The robust filter
  must show zero violations here.
* ``multibody``: the real Baxter ``MultibodyPlant`` (14 arm joints) driven by the inverse-dynamics
  torques ``tau = M(q_k)(a + w) + C v - g + D v`` (D: the URDF's joint damping) sampled at each
  control instant and held over the period (or recomputed at ``MultibodyParams.torque_period``)
  (:class:`systems.acceleration_plant.InverseDynamicsTorque`). Within a period ``M``, ``C`` and
  ``g`` change while the torque does not, so the real acceleration drifts from ``a + w``; the run
  measures that gap and the ``w_max`` that would cover it.

This module holds the studies' params, the diagrams and :func:`simulate`; the metrics and the
runs are in ``arm_study.py``, the figures in ``arm_figures.py``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, LogVectorOutput
from robust_dexterity.models import baxter
from robust_dexterity.models.checks import check_count, check_positive
from robust_dexterity.sims.viability.plant import (
    PLANTS,
    AccelerationPlant,
    DisturbanceParams,
    MultibodyParams,
    add_acceleration_plant,
    baxter_arm_model,
    check_divides,
    check_plant_kind,
    fixed_step_rk2,
)
from robust_dexterity.synthesis.viability import JointLimits
from robust_dexterity.systems.acceleration_plant import HeldDisturbance
from robust_dexterity.systems.viability_filter import (
    RobustViabilityFilter,
    TaskSpaceQPParams,
    TaskSpaceViabilityQP,
    ViabilityFilterParams,
)

# Re-exported: the Baxter studies' callers (benchmarks, play) import them from here.
__all__ = ["PLANTS", "DisturbanceParams", "MultibodyParams"]


# ------------------------------------------------------------------------------------------------
# Parameters
# ------------------------------------------------------------------------------------------------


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
    simulator: SimulatorConfig | None = None  # integrator of a continuous multibody plant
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


def _add_arm_plant(
    builder, plant_kind: str, q0: np.ndarray, mb: MultibodyParams, dt: float, meshcat
) -> AccelerationPlant:
    """The station of ``plant.py`` with Baxter's 14 arm joints."""
    check_plant_kind(plant_kind)
    torque_period = dt if mb.torque_period is None else mb.torque_period
    if plant_kind == "multibody":
        for name, period in (("torque_period", torque_period), ("log_period", mb.log_period)):
            check_divides(name, period, dt)
    return add_acceleration_plant(
        builder,
        plant_kind,
        q0=q0,
        model=baxter_arm_model(simplified_visuals=meshcat is not None),
        plant_config=mb.plant,
        torque_period=torque_period,
        meshcat=meshcat,
        name="ideal_acceleration_plant",
    )


def _connect_and_log(
    builder,
    station: AccelerationPlant,
    command_port,
    controller,
    disturbance,
    limits: JointLimits,
    w_max: np.ndarray,
    capped: list[str],
    method: str,
    dt: float,
    mb: MultibodyParams,
) -> ArmDiagramHandles:
    w_port = disturbance.GetOutputPort("disturbance")
    builder.Connect(command_port, station.acceleration)
    builder.Connect(w_port, station.disturbance)
    multibody = station.kind == "multibody"
    log_period = mb.log_period if multibody else dt
    return ArmDiagramHandles(
        plant_kind=station.kind,
        method=method,
        dt=dt,
        limits=limits,
        w_max=w_max,
        injected_w_max=disturbance.w_max,
        capped_joints=capped,
        controller=controller,
        state_log=LogVectorOutput(station.state, builder, log_period),
        command_log=LogVectorOutput(command_port, builder, dt),
        bounds_log=LogVectorOutput(controller.GetOutputPort("bounds"), builder, dt),
        disturbance_log=LogVectorOutput(w_port, builder, dt),
        plant=station.plant if multibody else None,
        acceleration_log=(
            LogVectorOutput(station.real_acceleration, builder, log_period) if multibody else None
        ),
        log_period=log_period,
        simulator=mb.simulator,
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
    station = _add_arm_plant(builder, plant, q0, params.multibody, params.dt, meshcat)
    state_port = station.state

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
    handles = _connect_and_log(
        builder,
        station,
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
    station = _add_arm_plant(builder, plant, q0, params.multibody, params.dt, meshcat)
    state_port = station.state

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
    handles = _connect_and_log(
        builder,
        station,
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
    ``MultibodyParams.simulator``; a discrete one by its own time step.
    """
    dt = handles.dt
    steps = round(duration / dt)
    if steps < 1:
        raise ValueError(f"duration = {duration} is shorter than one control period {dt}")
    simulator = Simulator(diagram)
    if handles.plant_kind == "ideal":
        ApplySimulatorConfig(fixed_step_rk2(dt), simulator)
    elif handles.plant is not None and handles.plant.time_step() == 0.0:
        ApplySimulatorConfig(handles.simulator, simulator)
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
