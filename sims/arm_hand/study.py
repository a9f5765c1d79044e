"""The scenario neither source has: Baxter's left arm, under the robust viability filter and moving
in task space with disturbances, carries the planar two-finger hand on its wrist while the hand
moves the object (paper Sec. IV-D's move: 40 mm along x with an 11 degree turn).

One discrete MultibodyPlant (SAP, point contact) holds both: Baxter (model instance ``baxter``), the
two fingers and the object (instances ``finger_1``, ``finger_2``, ``object``) whose base frames are
welded to a ``hand_palm`` frame fixed on the left gripper, and whose object sits on a planar joint
in that palm frame (the hand's plane moves with the wrist).

* Arm: ``TaskSpaceViabilityQP`` (2.56) drives the left gripper along a closed path, its bounds
  the robust viability bounds of Alg. 3-4 (as in ``RobustViabilityFilter``); a held disturbance
  ``w`` (velocity-sign adversary, ``w_max = a_max / 3`` capped to (2.28)) is added;
  ``ArmComputedTorque`` turns ``a + w`` into the arm's torques on the combined plant.
* Hand: ``hand.controller = "scenario"``, the paper's object-level state feedback
  (``systems.object_controller.ObjectStateFeedback``, eqs. 3 and 15) plus
  ``MountedHandCompensation``: the inverse dynamics of the fingers and the object relative to the
  palm under gravity and the arm's motion (``hand.base_compensation = "commanded"``: the arm's
  acceleration a + w), on the fingers directly and on the object as a wrench the controller adds
  to u before its internal-force QP; or ``"stand_in"``, the object-level PID
  ``systems.mounted_hand.ObjectPDStandIn`` through the same torque map. :func:`run_arm_hand`
  runs every controller of ``ArmHandParams.controllers``.
* The hand plane starts level (gravity normal to it, A.3) and the task keeps the gripper's
  orientation.

The object-level model of the paper assumes a fixed hand base. Here the base accelerates at up to
~1 g; without the compensation the inertial loads on the fingers and the object are unmodelled
and the paper's controller loses the object (``base_compensation = "none"``). :func:`run_arm_hand`
measures what the moving base costs by running the same hand task with the arm still.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    ContactModel,
    DiscreteContactApproximation,
    MultibodyPlant,
)
from pydrake.multibody.tree import FixedOffsetFrame
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, LogVectorOutput, Multiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from robust_dexterity.models import baxter
from robust_dexterity.models.checks import check_finite, check_positive
from robust_dexterity.models.hand import (
    Q_EQ,
    XO_EQ,
    HandGeometry,
    HandHandles,
    add_hand_and_object,
    set_hand_state,
)
from robust_dexterity.sims.common import pyplot, save_figure, save_replay
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig, set_point_contact
from robust_dexterity.sims.hand.gains import controller_gain, controller_params
from robust_dexterity.sims.viability.arm import DisturbanceParams
from robust_dexterity.synthesis.hand_dynamics import object_level_terms
from robust_dexterity.synthesis.viability import METHODS, JointLimits, limit_excess
from robust_dexterity.systems.acceleration_plant import HeldDisturbance
from robust_dexterity.systems.contact_monitor import FIELDS_PER_CONTACT, FingertipContactMonitor
from robust_dexterity.systems.mounted_hand import (
    ArmComputedTorque,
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

HAND_CONTROLLERS = ("scenario", "stand_in")
BASE_COMPENSATIONS = ("commanded", "none")
# Gains of the scenario controller: synthesized (cached under <out>/gains) or the nominal one.
HAND_GAINS = ("feas", "opt", "delta", "nominal")

# Contact counts as "kept" while both fingertips touch; the first instants settle the squeeze.
SETTLE_TIME = 0.05  # s
# A contact force with |f_t| >= SLIDING_RATIO mu f_n counts as sliding (Coulomb: at the edge).
SLIDING_RATIO = 0.99


# ------------------------------------------------------------------------------------------------
# Parameters (each loadable from YAML with pydrake.common.yaml.yaml_load_typed)
# ------------------------------------------------------------------------------------------------


@dataclass
class ArmMotionParams:
    """The arm's task: the left gripper runs a closed path ``p0 + (a_x (1 - cos wt), a_y sin^2
    (wt), a_z (1 - cos wt) / 2)``, ``w = 2 pi / period``, orientation kept, under the task-space QP
    (2.56)/(2.57) with the Cartesian test's gains (Sec. 2.4.2)."""

    dt: float = 0.01  # s, control period (Cartesian tests, Sec. 2.4.2)
    kp: float = 10.0  # (2.57)
    kd: float = 2.0 * math.sqrt(10.0)
    postural_weight: float = 1e-3  # a of (2.56)
    amplitude: list[float] = field(default_factory=lambda: [0.15, 0.15, 0.10])  # m
    period: float = 4.0  # s
    method: str = "robust"  # bounds of the QP: naive | viability | robust
    # The velocity-sign adversary with w_max = a_max / 3 (capped to (2.28)), injected at 70 %:
    # the other 30 % is left for the real plant's gap to q'' = a + w (the hand's reaction on the
    # light wrist, the discrete plant's one-step torque delay). At 80 % a wrist joint exceeds its
    # speed limit by ~2e-3 rad/s, at 100 % left_w2 its position limit by ~5e-2 rad (docs/demo.md).
    disturbance: DisturbanceParams = field(
        default_factory=lambda: DisturbanceParams(kind="sign", injected_fraction=0.7)
    )
    # The arm's inverse-dynamics torque is recomputed at this servo period from the held
    # acceleration (as the thesis' controller runs: 1 kHz torque loop, 100 Hz QP).
    torque_period: float = 1e-3  # s

    def __post_init__(self) -> None:
        for name in ("dt", "kp", "period", "torque_period"):
            check_positive(f"arm.{name}", getattr(self, name))
        if self.method not in METHODS:
            raise ValueError(f"arm.method = {self.method!r}; valid: {', '.join(METHODS)}")
        if len(self.amplitude) != 3:
            raise ValueError(f"arm.amplitude = {self.amplitude} needs 3 entries (x, y, z in m)")


@dataclass
class HandTaskParams:
    """The hand's task: from IC1 (q_eq, x_o,eq) a smooth move by ``move`` (x, y in m, theta in rad)
    between ``start`` and ``start + move_duration``; the paper's move is 40 mm and ~11 degrees."""

    # "scenario": the paper's object-level state feedback (systems.object_controller, eqs. 3 and
    # 15) with the gain named by ``gain``, plus MountedHandCompensation (gravity, base motion);
    # "stand_in": the object-level PID of systems.mounted_hand.ObjectPDStandIn.
    controller: str = "scenario"
    # Gain of the scenario controller: "opt" | "feas" | "delta" (synthesized, cached under
    # <out>/gains) or "nominal" (sims.hand_closed_loop.nominal_gain, inside the paper's D-region).
    gain: str = "feas"  # C^Xi_opt is infeasible as the paper specifies it (docs/synthesis.md)
    move: list[float] = field(default_factory=lambda: [0.04, 0.0, math.radians(11.0)])
    start: float = 0.5  # s
    move_duration: float = 2.0  # s
    control_period: float = 1e-3  # s
    # Stand-in PID gains (our choice: 50 rad/s, critically damped, integral on the rolling
    # contacts' restoring moment), per object coordinate (x, y, theta).
    kp: list[float] = field(default_factory=lambda: [2500.0, 2500.0, 2500.0])  # 1/s^2
    kd: list[float] = field(default_factory=lambda: [100.0, 100.0, 100.0])  # 1/s
    ki: list[float] = field(default_factory=lambda: [1e4, 1e4, 5e4])  # 1/s^3
    # Stand-in's lambda of eq. (3), N: 10 N per finger, about 3.4 times the 0.3 kg object's weight,
    # so friction (0.8) holds it under gravity plus the wrist's accelerations of about 1 g.
    squeeze: float = 10.0 * math.sqrt(2.0)
    # The scenario controller's nominal normal force per contact (N), its own default
    # (systems.object_controller.ObjectControllerParams: a larger squeeze turns contact-location
    # errors into moments its D-region-limited gains resist only weakly).
    scenario_normal_force: float = 0.2
    # "Grasp kept": no stop, both contacts throughout, final position error below
    # tracking_tolerance (m); "rotation tracked": final rotation error below the second (degrees).
    tracking_tolerance: float = 0.005
    rotation_tolerance_deg: float = 2.0
    # What the scenario controller is told of the moving base (systems.mounted_hand.
    # MountedHandCompensation): "commanded" the arm's acceleration a + w as its torque loop
    # imposes it (an ideal palm accelerometer); "none" gravity and velocity terms only, the
    # fixed-base design (A.3). (The plant's measured accelerations diverge: they contain the
    # hand's own reaction on the wrist one step late, docs/demo.md.)
    base_compensation: str = "commanded"
    # Phase of the scenario controller's 1 kHz ticks, s: half a plant step after the plant and
    # the arm's QP, so its command answers an arm acceleration step in the same plant step (at 0
    # it answers one step late and the contacts slide for ~2 ms after some QP ticks).
    scenario_control_offset: float = 5e-4
    # Point contact, N/m, and SAP's relaxation time (s). Stiffer than the fixed-base closed loop's
    # 1e4 N/m (sims.hand_closed_loop.ClosedLoopConfig): the squeeze here rises to ~5 N against
    # the wrist's accelerations, and a soft fingertip sinks in (0.5 mm at 1e4 N/m) and rolls on a
    # smaller radius than the controller's rolling estimate assumes; the moment error that
    # leaves, squeeze times a fraction of a millimetre, turns the object by ~10 degrees against
    # the gain's weak rotational stiffness (1.3e-3 N m/rad). At 1e5 N/m: ~1 degree (docs/demo.md).
    contact_stiffness: float = 1e5
    contact_dissipation: float = 0.05

    def __post_init__(self) -> None:
        if any(len(v) != 3 for v in (self.move, self.kp, self.kd, self.ki)):
            raise ValueError("hand.move, hand.kp, hand.kd and hand.ki need 3 entries (x, y, theta)")
        for name in (
            "move_duration",
            "control_period",
            "squeeze",
            "scenario_normal_force",
            "tracking_tolerance",
            "rotation_tolerance_deg",
        ):
            check_positive(f"hand.{name}", getattr(self, name))
        check_positive("hand.start", self.start, "s", allow_zero=True)
        if self.gain not in HAND_GAINS:
            raise ValueError(f"hand.gain = {self.gain!r}; valid: {', '.join(HAND_GAINS)}")
        if not (0.0 <= self.scenario_control_offset < self.control_period):
            raise ValueError(
                f"hand.scenario_control_offset = {self.scenario_control_offset} s must lie in "
                f"[0, control_period = {self.control_period} s)"
            )
        if self.base_compensation not in BASE_COMPENSATIONS:
            raise ValueError(
                f"hand.base_compensation = {self.base_compensation!r}; valid: "
                f"{', '.join(BASE_COMPENSATIONS)}"
            )
        if self.controller not in HAND_CONTROLLERS:
            raise ValueError(
                f"hand.controller = {self.controller!r}; valid: {', '.join(HAND_CONTROLLERS)}"
            )


@dataclass
class ArmHandParams:
    """The whole scenario."""

    duration: float = 6.0  # s
    time_step: float = 1e-3  # s, discrete plant (SAP)
    log_period: float = 2e-3  # s
    # The palm frame H sits this far out along the left gripper frame's z axis.
    palm_offset: float = 0.02  # m
    # True: the hand plane starts horizontal (gravity normal to it, A.3); False: the plane is
    # fixed in the gripper frame (H's y along G's z), so gravity acts in the plane.
    hand_plane_level: bool = True
    arm: ArmMotionParams = field(default_factory=ArmMotionParams)
    hand: HandTaskParams = field(default_factory=HandTaskParams)
    # The hand controllers :func:`run_arm_hand` compares (each with the arm moving and still);
    # the first one's moving run is the one shown in Meshcat and in the joint-bounds figure.
    controllers: list[str] = field(default_factory=lambda: ["scenario", "stand_in"])

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in HAND_CONTROLLERS]
        if bad or not self.controllers:
            raise ValueError(
                f"controllers = {self.controllers}; give one or more of {', '.join(HAND_CONTROLLERS)}"
            )
        for name in ("duration", "time_step", "log_period"):
            check_positive(name, getattr(self, name), "s")
        check_finite("palm_offset", self.palm_offset, "m")


# ------------------------------------------------------------------------------------------------
# The plant
# ------------------------------------------------------------------------------------------------


def add_hand_on_frame(
    plant, parent_frame, X_PH: RigidTransform, geometry: HandGeometry | None = None
) -> tuple[HandHandles, object]:
    """Adds the two fingers and the object (``models.hand``) with their base frames welded to a
    new frame ``hand_palm`` = ``parent_frame`` * ``X_PH``, and the object on a planar joint in that
    palm frame. Returns ``(handles, palm)``."""
    palm = plant.AddFrame(FixedOffsetFrame("hand_palm", parent_frame, X_PH))
    handles = add_hand_and_object(plant, geometry or HandGeometry(), parent_frame=palm)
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
):
    """The hand's object controller; returns ``(controller, port of the 4 joint torques)``.
    ``arm_acceleration_port`` (the arm's a + w) feeds the scenario controller's
    MountedHandCompensation when ``hand.base_compensation`` is "commanded"."""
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

    gain, _ = controller_gain(hand.gain, gain_dir)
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
    hand_state = builder.AddSystem(_Selector(plant, rows, "hand_state"))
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
    params: ArmHandParams, meshcat=None, *, arm_still: bool = False, gain_dir: Path = Path("out")
):
    """Baxter with the hand on its left wrist, the task-space viability QP on the arm, the stand-in
    object controller on the hand. ``arm_still``: the arm holds its initial pose undisturbed (the
    baseline that isolates the cost of a moving hand base). Returns ``(diagram, ArmHandHandles)``.
    """
    arm, hand = params.arm, params.hand
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=params.time_step)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    # Point contact: the fingertip spheres and the object box declare no compliant hydroelastic
    # geometry, and point-contact results give one force per fingertip for the cone check.
    plant.set_contact_model(ContactModel.kPoint)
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
    )
    plant.Finalize()
    bax = baxter.baxter_handles(plant, bax.model_instance)
    # The same point-contact stiffness and SAP dissipation as the fixed-base closed loop (issue 6).

    set_point_contact(
        plant,
        scene_graph,
        ClosedLoopConfig(
            contact_stiffness=hand.contact_stiffness, contact_dissipation=hand.contact_dissipation
        ),
    )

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

    # The arm's state (14 + 14) out of the combined plant's state.
    nq = plant.num_positions()
    arm_rows = np.concatenate([bax.position_indices, nq + bax.velocity_indices])
    arm_state = builder.AddSystem(_Selector(plant, arm_rows, "arm_state"))
    arm_state.set_name("arm_state")
    builder.Connect(plant.get_state_output_port(), arm_state.get_input_port())
    builder.Connect(arm_state.get_output_port(), qp.GetInputPort("state"))

    held = builder.AddSystem(
        HeldDisturbance(
            disturbance.injected_fraction * w_max, arm.dt, disturbance.kind, disturbance.seed
        )
    )
    held.set_name(f"disturbance_{disturbance.kind}")
    builder.Connect(arm_state.get_output_port(), held.GetInputPort("state"))
    torque = builder.AddSystem(ArmComputedTorque(plant, bax.velocity_indices, arm.torque_period))
    torque.set_name("arm_computed_torque")
    builder.Connect(plant.get_state_output_port(), torque.GetInputPort("state"))
    builder.Connect(qp.GetOutputPort("acceleration"), torque.GetInputPort("acceleration"))
    builder.Connect(held.GetOutputPort("disturbance"), torque.GetInputPort("disturbance"))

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
    )

    _check_actuator_order(plant, bax, hand_handles)
    mux = builder.AddSystem(Multiplexer([baxter.NUM_ARM_JOINTS, 4]))
    builder.Connect(torque.GetOutputPort("arm_actuation"), mux.get_input_port(0))
    builder.Connect(hand_torque_port, mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), plant.get_actuation_input_port())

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


def _check_actuator_order(plant, bax, hand) -> None:
    arm_starts = [a.input_start() for a in bax.arm_actuators]
    if arm_starts != list(range(baxter.NUM_ARM_JOINTS)):
        raise RuntimeError(f"Baxter's actuators are not first in the plant: {arm_starts}")
    if plant.num_actuated_dofs() != baxter.NUM_ARM_JOINTS + 4:
        raise RuntimeError(f"expected 18 actuators, the plant has {plant.num_actuated_dofs()}")


class _Selector(LeafSystem):
    """Rows of the combined plant's state (the arm's or the hand's ``[q, v]``)."""

    def __init__(self, plant, rows, name: str):
        super().__init__()
        self._rows = np.asarray(rows, dtype=int)
        self.DeclareVectorInputPort("plant_state", plant.num_positions() + plant.num_velocities())
        self.DeclareVectorOutputPort(name, self._rows.size, self._calc)

    def _calc(self, context, output) -> None:
        output.SetFromVector(self.get_input_port().Eval(context)[self._rows])


# ------------------------------------------------------------------------------------------------
# Simulation and metrics
# ------------------------------------------------------------------------------------------------


@dataclass
class ArmHandRun:
    handles: ArmHandHandles
    t: np.ndarray
    q_arm: np.ndarray  # 14 x T
    v_arm: np.ndarray
    q_hand: np.ndarray  # 4 x T
    x_o: np.ndarray  # 3 x T, in the hand frame
    reference: np.ndarray  # 3 x T
    contact: np.ndarray  # 5 x T: fn1, ft1, fn2, ft2, count
    wall_time: float
    failure: str | None = None  # a controller's error, when the run stopped early

    @property
    def realtime_factor(self) -> float:
        return float(self.t[-1] / self.wall_time) if self.wall_time > 0 else math.inf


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
    )


def arm_metrics(run: ArmHandRun) -> dict:
    """The first guarantee: every arm joint inside its position and velocity limits."""
    lim = run.handles.limits
    lo, hi, vmax = lim.q_min[:, None], lim.q_max[:, None], lim.v_max[:, None]
    position, velocity = limit_excess(run.q_arm, run.v_arm, lim)  # on the plant's samples
    margin = np.minimum(run.q_arm - lo, hi - run.q_arm)
    return {
        "max_position_violation": float(position.max()),
        "max_velocity_violation": float(velocity.max()),
        "min_position_margin": float(margin.min()),
        "max_speed_fraction_of_v_max": float((np.abs(run.v_arm) / vmax).max()),
        "joint_closest_to_its_limit": baxter.ARM_JOINT_NAMES[int(np.argmin(margin.min(axis=1)))],
    }


def hand_metrics(run: ArmHandRun) -> dict:
    """The second guarantee: object tracking, both contacts kept, forces inside the cones."""
    params = run.handles.params.hand
    mu = HandGeometry().friction
    error = run.x_o - run.reference
    after = run.t >= SETTLE_TIME
    position_error = np.linalg.norm(error[:2], axis=0)
    fn = run.contact[0::FIELDS_PER_CONTACT]  # normal force per fingertip
    ft = run.contact[1::FIELDS_PER_CONTACT]  # tangential magnitude
    touching = fn > 1e-6
    both = touching.all(axis=0)
    ratio = np.where(touching, ft / (mu * np.maximum(fn, 1e-12)), 0.0)
    final_error = float(position_error[-1])
    return {
        "rms_position_error_mm": float(1e3 * np.sqrt(np.mean(position_error[after] ** 2))),
        "max_position_error_mm": float(1e3 * position_error[after].max()),
        "final_position_error_mm": 1e3 * final_error,
        "rms_rotation_error_deg": float(np.degrees(np.sqrt(np.mean(error[2, after] ** 2)))),
        "final_rotation_error_deg": float(np.degrees(error[2, -1])),
        "both_contacts_fraction": float(both[after].mean()),
        "max_cone_ratio": float(ratio[:, after].max()),  # |f_t| / (mu f_n); <= 1 inside the cone
        # Samples at which a contact slides (its force on the cone's edge, within 1 %).
        "sliding_fraction": float((ratio[:, after] >= SLIDING_RATIO).any(axis=0).mean()),
        "max_normal_force": float(fn.max()),
        "grasp_kept": bool(
            run.failure is None and both[after].all() and final_error < params.tracking_tolerance
        ),
        "rotation_tracked": bool(
            run.failure is None and abs(math.degrees(error[2, -1])) < params.rotation_tolerance_deg
        ),
        "simulated_time_s": float(run.t[-1]),
    }


def palm_acceleration(run: ArmHandRun, stride: int = 5) -> dict:
    """The hand base's acceleration in the hand plane (finite differences of the palm origin's
    world velocity): what the fixed-base object-level model leaves out, as a force on the object
    relative to its weight."""
    plant = run.handles.plant
    context = plant.CreateDefaultContext()
    palm = run.handles.palm
    bax = run.handles.baxter
    t = run.t[::stride]
    velocities, rotations = [], []
    for k in range(0, run.t.size, stride):
        plant.SetPositions(context, bax.model_instance, run.q_arm[:, k])
        plant.SetVelocities(context, bax.model_instance, run.v_arm[:, k])
        velocities.append(palm.CalcSpatialVelocityInWorld(context).translational())
        rotations.append(palm.CalcPoseInWorld(context).rotation().matrix())
    v = np.array(velocities)
    if len(t) < 3:
        return {"max_in_plane_acceleration": 0.0, "max_inertial_force_over_weight": 0.0}
    a_world = np.gradient(v, t, axis=0)
    a_hand = np.einsum("kji,kj->ki", np.array(rotations), a_world)  # R^T a
    in_plane = np.linalg.norm(a_hand[:, :2], axis=1)
    return {
        "max_in_plane_acceleration": float(in_plane.max()),
        "max_inertial_force_over_weight": float(in_plane.max() / 9.81),
    }


def plot_joint_bounds(run: ArmHandRun, path: Path) -> Path:
    """Arm joints against their limits: (q - q_min) / (q_max - q_min) in [0, 1], |v| / v_max <= 1."""
    plt = pyplot()
    lim = run.handles.limits
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    span = (lim.q_max - lim.q_min)[:, None]
    for i, name in enumerate(baxter.ARM_JOINT_NAMES):
        style = "-" if i < 7 else ":"
        axes[0].plot(run.t, (run.q_arm[i] - lim.q_min[i]) / span[i], style, lw=1, label=name)
        axes[1].plot(run.t, np.abs(run.v_arm[i]) / lim.v_max[i], style, lw=1)
    for ax, (lo, hi) in zip(axes, [(0.0, 1.0), (None, 1.0)], strict=True):
        for bound in (lo, hi):
            if bound is not None:
                ax.axhline(bound, color="k", ls="--", lw=0.8)
    axes[0].set_ylabel("(q - q_min) / (q_max - q_min)")
    axes[1].set_ylabel("|v| / v_max")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=6, ncol=7, loc="upper center")
    axes[0].set_title("Baxter carrying the hand: arm joints inside their limits (dashed)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    return path


def plot_object(runs: dict[str, ArmHandRun], path: Path) -> Path:
    """Object tracking in the hand frame and the contact forces against the friction cones, for
    every run (controller x arm moving / still)."""
    plt = pyplot()
    mu = HandGeometry().friction
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ref = max(runs.values(), key=lambda r: r.t.size)
    styles = ("-", "--", ":", "-.")
    for k, unit, scale in (
        (0, "x [mm]", 1e3),
        (1, "y [mm]", 1e3),
        (2, "theta [deg]", 180 / math.pi),
    ):
        ax = axes[k]
        ax.plot(ref.t, scale * ref.reference[k], "k", lw=2.0, alpha=0.25, label="reference")
        for n, (name, run) in enumerate(runs.items()):
            ax.plot(run.t, scale * run.x_o[k], styles[n % 4], color=f"C{n}", lw=1, label=name)
        ax.set_ylabel(f"object {unit}")
    axes[0].legend(fontsize=7, ncol=2)
    ax = axes[3]
    for n, (name, run) in enumerate(runs.items()):
        fn = run.contact[0::FIELDS_PER_CONTACT]
        ft = run.contact[1::FIELDS_PER_CONTACT]
        ratio = np.where(fn > 1e-6, ft / (mu * np.maximum(fn, 1e-12)), np.nan)
        ax.plot(run.t, np.fmax(ratio[0], ratio[1]), styles[n % 4], color=f"C{n}", lw=1, label=name)
    ax.axhline(1.0, color="k", ls="--", lw=0.8)
    margins = {
        run.handles.hand_controller.params.cone_margin
        for run in runs.values()
        if isinstance(run.handles.hand_controller, ObjectStateFeedback)
    }
    for margin in margins:
        # The scenario controller's internal-force QP keeps its commanded forces inside
        # cone_margin * mu: a ratio at this line is the squeeze raised just enough.
        ax.axhline(margin, color="C0", ls=":", lw=0.8)
        ax.text(0.0, margin + 0.02, "scenario's commanded cone", color="C0", fontsize=7)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.set_xlabel("t [s]")
    axes[0].set_title("Object in the hand frame; contact forces against the friction cones")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def _run_label(controller: str, still: bool) -> str:
    return f"{controller}, arm {'still' if still else 'moving'}"


def resolve_gain(params: ArmHandParams, gain_dir: Path) -> tuple[ArmHandParams, str]:
    """``params`` with a gain the scenario controller can load, and a note saying which: the
    configured one, or the nominal gain (labelled as such) when the synthesis cannot provide it."""
    hand = params.hand
    if hand.gain == "nominal":
        return params, "nominal (sims.hand_closed_loop.nominal_gain)"

    try:
        controller_gain(hand.gain, gain_dir)
    except (RuntimeError, ValueError) as err:
        note = f"nominal: the synthesized gain '{hand.gain}' is not available ({err})"
        return dataclasses.replace(params, hand=dataclasses.replace(hand, gain="nominal")), note
    return params, f"{hand.gain} (synthesized, cached under {Path(gain_dir) / 'gains'})"


def run_arm_hand(
    params: ArmHandParams | None = None,
    out_dir: Path = Path("out"),
    meshcat=None,
    *,
    baseline: bool = True,
    progress: bool = True,
    gain_dir: Path = Path("out"),
) -> dict:
    """For each of ``params.controllers``: the moving-arm run and, with ``baseline``, the same hand
    task with the arm still. The first controller's moving run is shown in Meshcat when given.
    Metrics, figures and the replay path. ``gain_dir``: where the synthesized gains are cached
    (``<gain_dir>/gains``), for the scenario controller. A run in which a controller raises (the
    internal-force QP finds no squeeze, say) is kept up to that instant and reported as failed."""
    from tqdm import tqdm

    params = params or ArmHandParams()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result: dict = {"params": dataclasses.asdict(params), "runs": {}}
    if "scenario" in params.controllers:
        params, result["scenario_gain"] = resolve_gain(params, gain_dir)
    cases = [(c, s) for c in params.controllers for s in ((False, True) if baseline else (False,))]
    if meshcat is not None:
        # Baxter's left side and the hand, from the front-left (the view a previous scene set is
        # replaced).
        meshcat.SetCameraPose(camera_in_world=[1.5, 1.6, 0.45], target_in_world=[0.7, 0.85, -0.1])
    runs: dict[str, ArmHandRun] = {}
    for index, (controller, still) in enumerate(
        tqdm(cases, desc="arm-hand", file=sys.stderr, disable=not progress)
    ):
        name = _run_label(controller, still)
        live = meshcat if index == 0 else None
        case = dataclasses.replace(
            params, hand=dataclasses.replace(params.hand, controller=controller)
        )
        diagram, handles = build_arm_hand_diagram(case, live, arm_still=still, gain_dir=gain_dir)
        run = simulate_arm_hand(diagram, handles, params.duration)
        runs[name] = run
        result["runs"][name] = {
            "controller": controller,
            "arm_still": still,
            "completed": run.failure is None,
            "failure": run.failure,
            "arm": arm_metrics(run),
            "hand": hand_metrics(run),
            "palm": palm_acceleration(run),
            "realtime_factor": run.realtime_factor,
            "wall_time_s": run.wall_time,
        }
        if not still and "w_max" not in result:
            result["w_max"] = dict(zip(baxter.ARM_JOINT_NAMES, handles.w_max, strict=True))
            result["w_max_capped_joints"] = handles.capped_joints
        if live is not None:
            result["replay"] = save_replay(live, out_dir / "arm_hand_replay.html")
    if baseline:
        result["fixed_base_cost"] = {}
        for controller in params.controllers:
            moving = result["runs"][_run_label(controller, False)]["hand"]
            still = result["runs"][_run_label(controller, True)]["hand"]
            result["fixed_base_cost"][controller] = {
                "rms_position_error_increase_mm": moving["rms_position_error_mm"]
                - still["rms_position_error_mm"],
                "rms_rotation_error_increase_deg": moving["rms_rotation_error_deg"]
                - still["rms_rotation_error_deg"],
                "max_cone_ratio_increase": moving["max_cone_ratio"] - still["max_cone_ratio"],
            }
    first = _run_label(params.controllers[0], False)
    result["figures"] = [
        plot_joint_bounds(runs[first], out_dir / "arm_hand_joint_bounds.png"),
        plot_object(runs, out_dir / "arm_hand_object.png"),
    ]
    return result


def format_summary(result: dict) -> str:
    lines = [
        "Baxter carrying the hand (robust viability QP on the arm; hand controllers: "
        + ", ".join(result["params"]["controllers"])
        + (f"; scenario gain: {result['scenario_gain']}" if "scenario_gain" in result else "")
        + ")"
    ]
    for name, entry in result["runs"].items():
        a, h, p = entry["arm"], entry["hand"], entry["palm"]
        lines.append(
            f"  {name}: arm max pos viol {a['max_position_violation']:.2e} rad, max vel viol "
            f"{a['max_velocity_violation']:.2e} rad/s, closest margin {a['min_position_margin']:.3f}"
            f" rad ({a['joint_closest_to_its_limit']}), max |v|/v_max "
            f"{a['max_speed_fraction_of_v_max']:.2f}"
        )
        lines.append(
            f"    hand: RMS err {h['rms_position_error_mm']:.2f} mm / "
            f"{h['rms_rotation_error_deg']:.2f} deg, final {h['final_position_error_mm']:.2f} mm, "
            f"both contacts {100 * h['both_contacts_fraction']:.1f} %, max |f_t|/(mu f_n) "
            f"{h['max_cone_ratio']:.2f} (sliding at {100 * h['sliding_fraction']:.2f} % of the "
            f"samples), grasp kept: {h['grasp_kept']}, rotation tracked: "
            f"{h['rotation_tracked']}; palm in-plane accel. "
            f"{p['max_in_plane_acceleration']:.2f} m/s^2; real-time factor "
            f"{entry['realtime_factor']:.2f}"
        )
        if entry["failure"]:
            lines.append(f"    STOPPED: {entry['failure']}")
    for controller, c in result.get("fixed_base_cost", {}).items():
        lines.append(
            f"  {controller}: the moving base costs {c['rms_position_error_increase_mm']:+.2f} mm "
            f"RMS, {c['rms_rotation_error_increase_deg']:+.2f} deg RMS, cone ratio "
            f"{c['max_cone_ratio_increase']:+.2f}"
        )
    return "\n".join(lines)
