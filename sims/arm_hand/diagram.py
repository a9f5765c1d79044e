"""Baxter carrying the hand, the diagram: one discrete MultibodyPlant (SAP, point contact) holds
Baxter (model instance ``baxter``), the two fingers and the object (instances ``finger_1``,
``finger_2``, ``object``) whose base frames are welded to a ``hand_palm`` frame fixed on the left
gripper, and whose object sits on a planar joint in that palm frame (the hand's plane moves with
the wrist). :func:`build_arm_hand_diagram` returns ``(diagram, ArmHandHandles)``,
:func:`simulate_arm_hand` an :class:`ArmHandRun`. The scenario is described in ``study.py``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, LogVectorOutput, MatrixGain, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from robust_dexterity.models import baxter
from robust_dexterity.models.hand import (
    Q_EQ,
    XO_EQ,
    ContactMaterial,
    HandGeometry,
    HandHandles,
    add_hand_and_object,
    hand_actuation_routing,
    set_hand_state,
)
from robust_dexterity.sims.arm_hand.params import ArmHandParams, ArmMotionParams, HandTaskParams
from robust_dexterity.sims.hand.gains import controller_gain, controller_params
from robust_dexterity.sims.viability.plant import add_arm_torque_loop
from robust_dexterity.synthesis.hand_dynamics import object_level_terms
from robust_dexterity.synthesis.viability import JointLimits
from robust_dexterity.systems.acceleration_plant import HeldDisturbance
from robust_dexterity.systems.contact_monitor import FingertipContactMonitor
from robust_dexterity.systems.mounted_hand import (
    MountedHandCompensation,
    ObjectPDGains,
    ObjectPDStandIn,
    PoseTrajectorySource,
)
from robust_dexterity.systems.object_controller import ObjectStateFeedback
from robust_dexterity.systems.viability_filter import (
    TaskSpaceQPParams,
    TaskSpaceViabilityQP,
    ViabilityFilterParams,
)

# ------------------------------------------------------------------------------------------------
# The plant
# ------------------------------------------------------------------------------------------------


def add_hand_on_frame(
    plant,
    parent_frame,
    X_PH: RigidTransform,
    geometry: HandGeometry | None = None,
    *,
    material: ContactMaterial | None,
) -> tuple[HandHandles, object]:
    """Adds the two fingers and the object (``models.hand``, with contact ``material``) with their
    base frames welded to a new frame ``hand_palm`` = ``parent_frame`` * ``X_PH``, and the object
    on a planar joint in that palm frame. Returns ``(handles, palm)``."""
    palm = plant.AddFrame(FixedOffsetFrame("hand_palm", parent_frame, X_PH))
    handles = add_hand_and_object(
        plant, geometry or HandGeometry(), material=material, parent_frame=palm
    )
    return handles, palm


def palm_in_gripper(offset: float, R_WG: RotationMatrix | None = None) -> RigidTransform:
    """X_GH, the palm frame H in the gripper frame G, origin ``offset`` out along G's z axis.

    With the gripper's initial world orientation ``R_WG``: the hand plane horizontal (H's z axis
    up, so gravity is normal to the plane as A.3 assumes) and H's y axis (along which the fingers
    reach) along the horizontal part of G's z axis. The task keeps the gripper's orientation, so
    the plane stays near horizontal while the arm moves. Without ``R_WG``: H's y axis along G's
    z axis (R_x(90 deg)).
    """
    if R_WG is None:
        return RigidTransform(RotationMatrix.MakeXRotation(math.pi / 2), [0.0, 0.0, offset])
    reach = R_WG.matrix()[:, 2].copy()
    reach[2] = 0.0
    if np.linalg.norm(reach) < 1e-6:
        reach = R_WG.matrix()[:, 0].copy()
        reach[2] = 0.0
    y = reach / np.linalg.norm(reach)
    z = np.array([0.0, 0.0, 1.0])
    R_WH = RotationMatrix(np.column_stack([np.cross(y, z), y, z]))
    return RigidTransform(R_WG.inverse() @ R_WH, [0.0, 0.0, offset])


def object_reference(hand: HandTaskParams) -> PiecewisePolynomial:
    """(x, y, theta) in the hand frame: at rest at x_o,eq, a cubic move, at rest again."""
    start, end = XO_EQ, XO_EQ + np.asarray(hand.move)
    t0, t1 = hand.start, hand.start + hand.move_duration
    breaks = [0.0, t0, t1, t1 + 1e4] if t0 > 0.0 else [0.0, t1, t1 + 1e4]
    samples = [start, start, end, end] if t0 > 0.0 else [start, end, end]
    zeros = [np.zeros(3)] * len(breaks)
    return PiecewisePolynomial.CubicHermite(breaks, np.array(samples).T, np.array(zeros).T)


def wrist_path(X_WE0: RigidTransform, arm: ArmMotionParams):
    """The left gripper's desired pose as a function of time (zero velocity at t = 0)."""
    a = np.asarray(arm.amplitude, dtype=float)
    w = 2.0 * math.pi / arm.period
    p0 = X_WE0.translation()

    def pose(t: float) -> RigidTransform:
        s = np.array([1.0 - math.cos(w * t), math.sin(w * t) ** 2, 0.5 * (1.0 - math.cos(w * t))])
        return RigidTransform(X_WE0.rotation(), p0 + a * s)

    return pose


@dataclass
class ArmHandHandles:
    plant: object
    baxter: baxter.BaxterHandles
    hand: HandHandles
    palm: object
    limits: object  # JointLimits of the 14 arm joints
    w_max: np.ndarray
    capped_joints: list[str]
    qp: TaskSpaceViabilityQP
    hand_controller: ObjectPDStandIn | ObjectStateFeedback
    state_log: object
    contact_log: object
    reference_log: object
    bounds_log: object
    command_log: object
    wrist_target: object  # callable t -> RigidTransform
    params: ArmHandParams
    visualizer: object = None


def _add_hand_controller(
    builder,
    plant,
    hand_handles,
    geometry,
    hand,
    reference,
    gain_dir,
    arm_velocity_indices,
    arm_acceleration_port,
    gain=None,
):
    """The hand's object controller; returns ``(controller, port of the 4 joint torques)``.
    ``arm_acceleration_port`` (the arm's a + w) feeds the scenario controller's
    MountedHandCompensation when ``hand.base_compensation`` is "commanded". ``gain``: the
    scenario controller's ``controller_gain(hand.gain, gain_dir)`` when already loaded."""
    if hand.controller == "stand_in":
        m_eq = object_level_terms(XO_EQ, geometry=geometry).M
        controller = builder.AddSystem(
            ObjectPDStandIn(
                plant,
                hand_handles,
                geometry,
                m_eq,
                ObjectPDGains(tuple(hand.kp), tuple(hand.kd), tuple(hand.ki), hand.squeeze),
                hand.control_period,
            )
        )
        controller.set_name("object_pd_stand_in")
        builder.Connect(plant.get_state_output_port(), controller.GetInputPort("state"))
        builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
        return controller, controller.GetOutputPort("hand_actuation")

    gain, _ = controller_gain(hand.gain, gain_dir) if gain is None else gain
    # Gravity in the turning hand plane is compensated outside the controller (its own
    # feed-forward assumes a fixed in-plane gravity, A.3).
    params = controller_params(
        gain,
        control_period=hand.control_period,
        control_offset=hand.scenario_control_offset,
        gravity_feedforward=False,
        normal_force=hand.scenario_normal_force,
        wrench_feedforward=True,
    )
    controller = builder.AddSystem(ObjectStateFeedback(params))
    controller.set_name(f"object_state_feedback_{hand.gain}")
    nq = plant.num_positions()
    rows = [j.position_start() for j in hand_handles.finger_joints] + [
        nq + j.velocity_start() for j in hand_handles.finger_joints
    ]
    # The hand's 8 state rows lie across two finger instances: a MatrixGain picks them.
    pick = np.zeros((len(rows), plant.num_multibody_states()))
    pick[np.arange(len(rows)), rows] = 1.0
    hand_state = builder.AddNamedSystem("hand_state", MatrixGain(pick))
    builder.Connect(plant.get_state_output_port(), hand_state.get_input_port())
    builder.Connect(hand_state.get_output_port(), controller.GetInputPort("hand_state"))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    compensation = builder.AddSystem(
        MountedHandCompensation(
            plant,
            hand_handles,
            arm_velocity_indices,
            base_acceleration=hand.base_compensation != "none",
        )
    )
    compensation.set_name("mounted_hand_compensation")
    builder.Connect(plant.get_state_output_port(), compensation.GetInputPort("state"))
    builder.Connect(
        controller.GetOutputPort("object_estimate"), compensation.GetInputPort("object_estimate")
    )
    builder.Connect(
        compensation.GetOutputPort("object_wrench"), controller.GetInputPort("wrench_feedforward")
    )
    total = builder.AddSystem(Adder(2, 4))
    total.set_name("hand_torque")
    builder.Connect(controller.GetOutputPort("joint_torque"), total.get_input_port(0))
    builder.Connect(compensation.GetOutputPort("finger_torque"), total.get_input_port(1))
    if hand.base_compensation == "commanded":
        builder.Connect(arm_acceleration_port, compensation.GetInputPort("base_acceleration"))
    return controller, total.get_output_port()


def build_arm_hand_diagram(
    params: ArmHandParams,
    meshcat=None,
    *,
    arm_still: bool = False,
    gain_dir: Path = Path("out"),
    gain=None,
):
    """Baxter with the hand on its left wrist, the task-space viability QP on the arm, the stand-in
    object controller on the hand. ``arm_still``: the arm holds its initial pose undisturbed (the
    baseline that isolates the cost of a moving hand base). ``gain``: the scenario controller's
    ``controller_gain(params.hand.gain, gain_dir)`` when the caller has loaded it (else loaded
    here). Returns ``(diagram, ArmHandHandles)``.
    """
    arm, hand = params.arm, params.hand
    builder = DiagramBuilder()
    # Discrete SAP plant with point contact (ArmHandParams.plant): the fingertip spheres and the
    # object box declare no compliant hydroelastic geometry, and point-contact results give one
    # force per fingertip for the cone check.
    plant, scene_graph = AddMultibodyPlant(params.plant, builder)
    plant.set_name("arm_hand_plant")
    # The QP's own kinematic Baxter (14 velocities, one limit each); it never reads the plant.
    q0 = baxter.default_arm_configuration()
    model = MultibodyPlant(time_step=0.0)
    model_handles = baxter.add_baxter(model)
    model_context = model.CreateDefaultContext()
    model.SetPositions(model_context, q0)
    X_WE0 = model_handles.end_effector_frames["left"].CalcPoseInWorld(model_context)

    bax = baxter.add_baxter(plant, finalize=False, simplified_visuals=meshcat is not None)
    geometry = HandGeometry()
    hand_handles, palm = add_hand_on_frame(
        plant,
        bax.end_effector_frames["left"],
        palm_in_gripper(params.palm_offset, X_WE0.rotation() if params.hand_plane_level else None),
        geometry,
        material=hand.contact,  # point-contact stiffness, SAP relaxation time
    )
    plant.Finalize()
    bax = baxter.baxter_handles(plant, bax.model_instance)

    context = plant.CreateDefaultContext()
    plant.SetPositions(context, bax.model_instance, q0)
    set_hand_state(plant, context, hand_handles, Q_EQ, XO_EQ)
    plant.SetDefaultPositions(plant.GetPositions(context))

    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    disturbance = arm.disturbance
    if arm_still:
        disturbance = dataclasses.replace(disturbance, injected_fraction=0.0)
    w_max, capped = disturbance.w_max(limits, arm.dt)

    target = (lambda t: X_WE0) if arm_still else wrist_path(X_WE0, arm)
    qp = builder.AddSystem(
        TaskSpaceViabilityQP(
            model,
            model_handles.end_effector_frames["left"],
            TaskSpaceQPParams(
                filter=ViabilityFilterParams(limits, arm.dt, w_max, arm.method),
                kp=arm.kp,
                kd=arm.kd,
                postural_weight=arm.postural_weight,
                q_posture=q0,
            ),
        )
    )
    qp.set_name(f"task_space_viability_qp_{arm.method}")
    pose_source = builder.AddSystem(PoseTrajectorySource(target))
    pose_source.set_name("wrist_path")
    builder.Connect(pose_source.get_output_port(), qp.GetInputPort("ee_pose_desired"))

    # The arm's station (sims/viability/plant.py): its [q, v] from Baxter's instance port, its
    # a + w turned into the arm's torques on the combined plant.
    station = add_arm_torque_loop(builder, plant, bax, arm.torque_period)
    builder.Connect(station.state, qp.GetInputPort("state"))
    held = builder.AddSystem(
        HeldDisturbance(
            disturbance.injected_fraction * w_max, arm.dt, disturbance.kind, disturbance.seed
        )
    )
    held.set_name(f"disturbance_{disturbance.kind}")
    builder.Connect(station.state, held.GetInputPort("state"))
    builder.Connect(qp.GetOutputPort("acceleration"), station.acceleration)
    builder.Connect(held.GetOutputPort("disturbance"), station.disturbance)

    reference = builder.AddSystem(TrajectorySource(object_reference(hand), 1))
    reference.set_name("object_reference")
    # The palm's acceleration as the arm's torque loop imposes it, a + w (an ideal palm
    # accelerometer without the multibody gap; it is what ArmComputedTorque realizes).
    arm_acceleration = builder.AddSystem(Adder(2, baxter.NUM_ARM_JOINTS))
    arm_acceleration.set_name("arm_acceleration")
    builder.Connect(qp.GetOutputPort("acceleration"), arm_acceleration.get_input_port(0))
    builder.Connect(held.GetOutputPort("disturbance"), arm_acceleration.get_input_port(1))
    controller, hand_torque_port = _add_hand_controller(
        builder,
        plant,
        hand_handles,
        geometry,
        hand,
        reference,
        gain_dir,
        bax.velocity_indices,
        arm_acceleration.get_output_port(),
        gain,
    )

    # The hand's 4 torques (q order) routed to their actuators on the full actuation port.
    route = hand_actuation_routing(plant, hand_handles)
    hand_actuation = builder.AddNamedSystem("hand_actuation", MatrixGain(route))
    builder.Connect(hand_torque_port, hand_actuation.get_input_port())
    builder.Connect(hand_actuation.get_output_port(), plant.get_actuation_input_port())

    monitor = builder.AddSystem(
        FingertipContactMonitor(hand_handles.fingertip_bodies, hand_handles.object_body)
    )
    builder.Connect(plant.get_contact_results_output_port(), monitor.get_input_port())

    visualizer = None
    if meshcat is not None:
        # 30 frames/s is smooth to the eye and halves the recorded frames of the 64/s default;
        # with the simplified Baxter meshes this keeps the replay under 10 MB (docs/play.md).
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(publish_period=1.0 / 30.0)
        )

    handles = ArmHandHandles(
        plant=plant,
        baxter=bax,
        hand=hand_handles,
        palm=palm,
        limits=limits,
        w_max=disturbance.injected_fraction * w_max,
        capped_joints=capped,
        qp=qp,
        hand_controller=controller,
        state_log=LogVectorOutput(plant.get_state_output_port(), builder, params.log_period),
        contact_log=LogVectorOutput(monitor.get_output_port(), builder, params.log_period),
        reference_log=LogVectorOutput(reference.get_output_port(), builder, params.log_period),
        bounds_log=LogVectorOutput(qp.GetOutputPort("bounds"), builder, arm.dt),
        command_log=LogVectorOutput(qp.GetOutputPort("acceleration"), builder, arm.dt),
        wrist_target=target,
        params=params,
        visualizer=visualizer,
    )
    diagram = builder.Build()
    diagram.set_name("baxter_carrying_the_hand" + ("_arm_still" if arm_still else ""))
    return diagram, handles


# ------------------------------------------------------------------------------------------------
# Simulation and metrics
# ------------------------------------------------------------------------------------------------


@dataclass
class ArmHandRun:
    handles: ArmHandHandles | None  # None once detached (sent back from a pool worker)
    t: np.ndarray
    q_arm: np.ndarray  # 14 x T
    v_arm: np.ndarray
    q_hand: np.ndarray  # 4 x T
    x_o: np.ndarray  # 3 x T, in the hand frame
    reference: np.ndarray  # 3 x T
    contact: np.ndarray  # 5 x T: fn1, ft1, fn2, ft2, count
    wall_time: float
    failure: str | None = None  # a controller's error, when the run stopped early
    # The scenario controller's commanded cone (cone_margin * mu); None for the stand-in.
    cone_margin: float | None = None

    @property
    def realtime_factor(self) -> float:
        return float(self.t[-1] / self.wall_time) if self.wall_time > 0 else math.inf

    def detached(self) -> ArmHandRun:
        """The logs without the diagram's handles (which do not pickle)."""
        return dataclasses.replace(self, handles=None)


def simulate_arm_hand(diagram, handles: ArmHandHandles, duration: float, meshcat=None):
    simulator = Simulator(diagram)
    simulator.Initialize()
    if handles.visualizer is not None:
        handles.visualizer.StartRecording(set_transforms_while_recording=True)
    start = time.perf_counter()
    failure = None
    try:
        simulator.AdvanceTo(duration)
    except RuntimeError as err:  # a controller gave up (e.g. no squeeze keeps the cones)
        failure = f"t = {simulator.get_context().get_time():.3f} s: {err}"
    wall = time.perf_counter() - start
    if handles.visualizer is not None:
        handles.visualizer.StopRecording()
        handles.visualizer.PublishRecording()
    context = simulator.get_context()
    plant = handles.plant
    nq = plant.num_positions()
    state = handles.state_log.FindLog(context)
    x = state.data()
    bax, hand = handles.baxter, handles.hand
    obj = hand.object_joint.position_start() + np.arange(3)
    fingers = np.array([j.position_start() for j in hand.finger_joints])
    return ArmHandRun(
        handles=handles,
        t=state.sample_times(),
        q_arm=x[bax.position_indices],
        v_arm=x[nq + bax.velocity_indices],
        q_hand=x[fingers],
        x_o=x[obj],
        reference=handles.reference_log.FindLog(context).data()[:3],
        contact=handles.contact_log.FindLog(context).data(),
        wall_time=wall,
        failure=failure,
        cone_margin=handles.hand_controller.params.cone_margin
        if isinstance(handles.hand_controller, ObjectStateFeedback)
        else None,
    )
