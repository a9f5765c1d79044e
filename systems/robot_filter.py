"""One call that puts the robust viability filter on any Drake ``MultibodyPlant``.

:func:`add_robust_viability_filter` reads the position and velocity limits of a model instance's
joints from the plant, takes acceleration limits from the caller (or derives them from the
actuators' effort limits, ``synthesis.torque_bounds``), checks the discrete-time condition (2.28)
per joint, adds ``RobustViabilityFilter`` (joint space) or ``TaskSpaceViabilityQP`` (an
end-effector frame), connects the plant's state to it and returns its ports
(:class:`RobotFilterHandles`). With ``actuation="computed_torque"`` it also adds
:class:`ComputedTorque` between the filter and the plant's actuation input, so a user's
controller only has to provide the desired acceleration (or pose).

Every bad input is a ``ValueError`` naming the joint (or frame) and what would be valid, raised
before anything is added to the builder.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, JointIndex, ModelInstanceIndex, MultibodyForces
from pydrake.systems.framework import DiagramBuilder, InputPort, LeafSystem, OutputPort
from pydrake.systems.primitives import MatrixGain
from robust_dexterity.models.checks import check_positive
from robust_dexterity.synthesis.torque_bounds import derive_acceleration_limits
from robust_dexterity.synthesis.viability import JointLimits, discrete_time_condition
from robust_dexterity.systems.viability_filter import (
    RobustViabilityFilter,
    TaskSpaceQPParams,
    TaskSpaceViabilityQP,
    ViabilityFilterParams,
)

TASKS = ("joint", "cartesian")
ACTUATION = (None, "computed_torque")
_SUPPORTED_JOINTS = ("revolute", "prismatic")


@dataclasses.dataclass(frozen=True)
class RobotJoints:
    """The filtered joints of one model instance, their limits and where they sit in the plant."""

    names: tuple[str, ...]
    limits: JointLimits  # position [rad or m], velocity, acceleration
    position_indices: np.ndarray  # into the plant's q
    velocity_indices: np.ndarray  # into the plant's v
    effort: np.ndarray  # actuator effort limit per joint (inf: none)
    damping: np.ndarray  # joint damping [N m s/rad]


def _per_joint(name: str, value, names: Sequence[str]) -> np.ndarray:
    """A scalar, one value per joint, or a {joint: value} mapping covering every joint."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise ValueError(f"{name} names unknown joints {unknown}; the joints are {list(names)}")
        missing = [n for n in names if n not in value]
        if missing:
            raise ValueError(f"{name} gives no value for joints {missing}")
        return np.array([float(value[n]) for n in names])
    array = np.atleast_1d(np.asarray(value, dtype=float))
    if array.size == 1:
        return np.full(len(names), float(array[0]))
    if array.shape != (len(names),):
        raise ValueError(
            f"{name} has {array.size} values but there are {len(names)} joints {list(names)}"
        )
    return array


def robot_joints(
    plant: MultibodyPlant,
    model_instance: ModelInstanceIndex,
    acceleration_limits,
    *,
    joints: Sequence[str] | None = None,
    position_limits: Mapping[str, tuple[float, float]] | None = None,
    velocity_limits: Mapping[str, float] | None = None,
) -> RobotJoints:
    """The joints of ``model_instance`` that move (or ``joints``), with limits read from the
    plant; ``position_limits``/``velocity_limits`` override the plant's per joint (needed for
    continuous or limitless joints). Floating, ball and planar joints are refused by name.
    """
    if not plant.is_finalized():
        raise ValueError("the plant must be finalized before the filter is added")
    if plant.num_constraints() > 0:
        raise ValueError(
            f"the plant has {plant.num_constraints()} constraint(s) (a URDF <mimic> becomes a "
            "coupler constraint): the filter assumes independent joints; weld mimic joints "
            "(models.urdf_cleanup.clean_urdf does) or remove the constraints"
        )
    overrides_q = dict(position_limits or {})
    overrides_v = dict(velocity_limits or {})
    moving = []
    for index in plant.GetJointIndices(model_instance):
        joint = plant.get_joint(JointIndex(int(index)))
        if joint.num_velocities() == 0:
            continue
        moving.append(joint)
    by_name = {j.name(): j for j in moving}
    if joints is not None:
        unknown = [n for n in joints if n not in by_name]
        if unknown:
            raise ValueError(f"unknown joints {unknown}; the moving joints are {list(by_name)}")
        moving = [by_name[n] for n in joints]
    if not moving:
        raise ValueError(
            f"model instance {plant.GetModelInstanceName(model_instance)!r} has no moving joints"
        )
    names = tuple(j.name() for j in moving)
    for unknown in sorted((set(overrides_q) | set(overrides_v)) - set(names)):
        raise ValueError(
            f"limit override for unknown joint {unknown!r}; the joints are {list(names)}"
        )

    q_min, q_max, v_max = [], [], []
    for joint in moving:
        kind = joint.type_name()
        if "floating" in kind:
            raise ValueError(
                f"joint {joint.name()!r} is a floating base ({kind}): weld the robot's base to the "
                "world (plant.WeldFrames) before Finalize(); a floating base has no joint limits"
            )
        if kind not in _SUPPORTED_JOINTS or joint.num_positions() != 1:
            raise ValueError(
                f"joint {joint.name()!r} is a {kind} joint ({joint.num_velocities()} velocities): "
                f"the filter supports {', '.join(_SUPPORTED_JOINTS)} joints only"
            )
        if joint.name() in overrides_q:
            lo, hi = (float(x) for x in overrides_q[joint.name()])
        else:
            lo = float(joint.position_lower_limits()[0])
            hi = float(joint.position_upper_limits()[0])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(
                f"joint {joint.name()!r} has no finite position limits ([{lo}, {hi}]: a "
                "continuous joint or a URDF without <limit>); give them as "
                f"position_limits={{{joint.name()!r}: (lower, upper)}}"
            )
        if not lo < hi:
            raise ValueError(
                f"joint {joint.name()!r}: lower position limit {lo} must be < upper limit {hi}"
            )
        if joint.name() in overrides_v:
            vel = float(overrides_v[joint.name()])
        else:
            vel = min(
                float(joint.velocity_upper_limits()[0]), -float(joint.velocity_lower_limits()[0])
            )
        check_positive(
            f"joint {joint.name()!r}: velocity limit",
            vel,
            hint=f"give one as velocity_limits={{{joint.name()!r}: v_max}} (rad/s or m/s)",
        )
        q_min.append(lo)
        q_max.append(hi)
        v_max.append(vel)

    effort = np.full(len(names), np.inf)
    for actuator_index in plant.GetJointActuatorIndices(model_instance):
        actuator = plant.get_joint_actuator(actuator_index)
        if actuator.joint().name() in names:
            effort[names.index(actuator.joint().name())] = actuator.effort_limit()
    damping = np.array([float(j.default_damping_vector()[0]) for j in moving])

    if isinstance(acceleration_limits, str):
        raise ValueError(
            f"acceleration_limits = {acceleration_limits!r} here; 'derive' is handled by "
            "add_robust_viability_filter"
        )
    if acceleration_limits is None:
        raise ValueError(
            "acceleration_limits is required (URDF and SDF files carry none): give one value per "
            "joint (rad/s^2), a {joint: value} mapping, or 'derive' (from effort limits)"
        )
    a_max = _per_joint("acceleration_limits", acceleration_limits, names)
    bad = [(n, a) for n, a in zip(names, a_max, strict=True) if not (math.isfinite(a) and a > 0)]
    if bad:
        raise ValueError(f"joint {bad[0][0]!r}: acceleration limit {bad[0][1]} must be finite > 0")
    return RobotJoints(
        names=names,
        limits=JointLimits(np.array(q_min), np.array(q_max), np.array(v_max), a_max),
        position_indices=np.array([j.position_start() for j in moving]),
        velocity_indices=np.array([j.velocity_start() for j in moving]),
        effort=effort,
        damping=damping,
    )


def check_w_max(joints: RobotJoints, dt: float, w_max) -> np.ndarray:
    """``w_max`` per joint, checked against (2.28): the error names the joint and the largest
    admissible ``w_max`` for it at this ``dt``."""
    check_positive("dt", dt, "s")  # the control period
    w = _per_joint("w_max", w_max, joints.names)
    limits = joints.limits
    for i, name in enumerate(joints.names):
        check_positive(f"joint {name!r}: w_max", w[i], allow_zero=True)
    condition = discrete_time_condition(limits, dt, 0.0)
    admissible = condition.admissible_ratio * limits.a_max
    for i, name in enumerate(joints.names):
        if admissible[i] < 0.0:
            raise ValueError(
                f"joint {name!r}: even w_max = 0 breaks the discrete-time condition (2.28) "
                f"({condition.binding[i]}): v_max = {limits.v_max[i]:.6g} < dt a_max = "
                f"{dt * limits.a_max[i]:.6g}; use a shorter dt (<= "
                f"{limits.v_max[i] / limits.a_max[i]:.6g} s) or a smaller acceleration limit"
            )
        # 1e-12 relative slack: admissible values printed and typed back must pass.
        if w[i] > admissible[i] * (1.0 + 1e-12):
            raise ValueError(
                f"joint {name!r}: w_max = {w[i]:.6g} violates the discrete-time condition (2.28) "
                f"({condition.binding[i]} binds); the largest admissible w_max for this joint is "
                f"{admissible[i]:.6g} rad/s^2 (a_max = {limits.a_max[i]:.6g}, dt = {dt:.6g})"
            )
    return np.minimum(w, admissible)


class ComputedTorque(LeafSystem):
    """Computed torque for the filtered joints: every ``servo_period`` it samples ``M(q)`` (the
    filtered columns) and ``bias = C(q, v) v - tau_g(q) + D v`` (every force element, joint
    damping included); between samples it outputs ``tau = M a + bias`` with the *current*
    filtered acceleration ``a`` (direct feedthrough, so a new command acts at once), mapped to
    the plant's actuators. Every other velocity gets zero acceleration.

    The acceleration disturbance ``w`` of the filter's model is not the motors' doing (it stands
    for model errors and external pushes), so it leaves as the generalized force ``M w`` for the
    plant's ``applied_generalized_force`` input, not through the actuators, whose effort limits
    would clamp it.

    Inputs: ``state`` (the plant's), ``acceleration`` (filtered joints), ``disturbance``
    (optional, filtered joints, rad/s^2).
    Outputs: ``actuation`` (the plant's actuation vector), ``disturbance_force`` (nv; zero while
    ``disturbance`` is not connected).
    """

    def __init__(self, plant: MultibodyPlant, velocity_indices: np.ndarray, servo_period: float):
        super().__init__()
        check_positive("servo_period", servo_period, "s")
        B = plant.MakeActuationMatrix()
        n = len(velocity_indices)
        self._rows = np.asarray(velocity_indices, dtype=int)
        if plant.num_actuators() == 0 or np.linalg.matrix_rank(B[self._rows]) < n:
            raise ValueError(
                "computed torque needs one actuator per filtered joint; the plant has "
                f"{plant.num_actuators()} actuators (add them with plant.AddJointActuator)"
            )
        self._B_pinv = np.linalg.pinv(B)  # actuation u with B u = tau
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._forces = MultibodyForces(plant)
        nv = plant.num_velocities()
        self._zero = np.zeros(nv)
        self._n, self._nv = n, nv
        self._state_port = self.DeclareVectorInputPort(
            "state", plant.num_positions() + plant.num_velocities()
        )
        self._acceleration_port = self.DeclareVectorInputPort("acceleration", n)
        self._disturbance_port = self.DeclareVectorInputPort("disturbance", n)
        self._sample = self.DeclareDiscreteState(nv * n + nv)  # M[:, rows] then bias
        self.DeclarePeriodicDiscreteUpdateEvent(servo_period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareVectorOutputPort("actuation", plant.num_actuators(), self._calc_actuation)
        self.DeclareVectorOutputPort("disturbance_force", nv, self._calc_disturbance_force)

    def _update(self, context, discrete_state) -> None:
        plant, ctx = self._plant, self._context
        plant.SetPositionsAndVelocities(ctx, self._state_port.Eval(context))
        M = plant.CalcMassMatrix(ctx)[:, self._rows]
        plant.CalcForceElementsContribution(ctx, self._forces)  # gravity and joint damping
        bias = plant.CalcInverseDynamics(ctx, self._zero, self._forces)
        discrete_state.set_value(self._sample, np.concatenate([M.ravel(), bias]))

    def _calc_actuation(self, context, output) -> None:
        sample = context.get_discrete_state(self._sample).value()
        k = self._nv * self._n
        a = self._acceleration_port.Eval(context)
        tau = sample[:k].reshape(self._nv, self._n) @ a + sample[k:]
        output.SetFromVector(self._B_pinv @ tau)

    def _calc_disturbance_force(self, context, output) -> None:
        if not self._disturbance_port.HasValue(context):
            output.SetFromVector(self._zero)
            return
        sample = context.get_discrete_state(self._sample).value()
        mass_columns = sample[: self._nv * self._n].reshape(self._nv, self._n)
        output.SetFromVector(mass_columns @ self._disturbance_port.Eval(context))


@dataclasses.dataclass(frozen=True)
class RobotFilterHandles:
    """What :func:`add_robust_viability_filter` added and the ports a user connects."""

    task: str
    joints: RobotJoints
    dt: float
    w_max: np.ndarray  # per joint, rad/s^2
    filter: LeafSystem  # RobustViabilityFilter or TaskSpaceViabilityQP
    acceleration: OutputPort  # filtered acceleration (joint order of ``joints.names``)
    bounds: OutputPort  # lb then ub
    desired_acceleration: InputPort | None  # joint task: the user's controller goes here
    ee_pose_desired: InputPort | None  # cartesian task: an abstract RigidTransform
    frame: Frame | None
    computed_torque: ComputedTorque | None
    disturbance: InputPort | None  # rad/s^2 on the filtered joints (``inject_disturbance``)
    derived: object | None  # the torque-aware bounds, when acceleration_limits="derive"


def add_robust_viability_filter(
    builder: DiagramBuilder,
    plant: MultibodyPlant,
    model_instance: ModelInstanceIndex,
    *,
    dt: float,
    w_max=0.0,
    acceleration_limits=None,
    task: str = "joint",
    frame: str | None = None,
    method: str = "robust",
    joints: Sequence[str] | None = None,
    position_limits: Mapping[str, tuple[float, float]] | None = None,
    velocity_limits: Mapping[str, float] | None = None,
    actuation: str | None = None,
    servo_period: float = 1e-3,
    kp: float = 10.0,
    kd: float | None = None,
    postural_weight: float = 1e-3,
    q_posture=None,
    derive_options: Mapping | None = None,
    inject_disturbance: bool = False,
) -> RobotFilterHandles:
    """Adds the robust viability filter for ``model_instance`` of ``plant`` to ``builder``.

    ``dt``: control period (s), the command is held for it. ``w_max``: disturbance bound
    (rad/s^2; scalar, per joint or {joint: value}); it must satisfy (2.28) per joint.
    ``acceleration_limits``: rad/s^2 (scalar, per joint, mapping) or ``"derive"`` (the largest
    symmetric bounds the actuators' effort limits deliver over the whole joint box:
    ``synthesis.torque_bounds.derive_acceleration_limits``, by default a sampled estimate;
    ``derive_options={"method": "interval"}`` certifies them, docs/robot_filter.md). ``task``: ``"joint"`` (the desired acceleration is clamped into the
    bounds) or ``"cartesian"`` (``frame``: the end-effector frame's name; all plant velocities
    must belong to the filtered joints). ``actuation="computed_torque"`` also connects
    :class:`ComputedTorque` (every ``servo_period``) to the plant's actuation input;
    ``inject_disturbance`` (with it) connects its ``disturbance_force`` to the plant's
    ``applied_generalized_force`` input and returns its ``disturbance`` input (a test
    disturbance, rad/s^2 per filtered joint).
    """
    if task not in TASKS:
        raise ValueError(f"task = {task!r}; valid: {', '.join(TASKS)}")
    if actuation not in ACTUATION:
        raise ValueError(f"actuation = {actuation!r}; valid: None, 'computed_torque'")
    if inject_disturbance and actuation != "computed_torque":
        raise ValueError(
            "inject_disturbance=True needs actuation='computed_torque' (the disturbance is "
            "applied as M w through the computed-torque stage)"
        )
    derived = None
    if isinstance(acceleration_limits, str):
        if acceleration_limits != "derive":
            raise ValueError(
                f"acceleration_limits = {acceleration_limits!r}; valid: numbers or 'derive'"
            )
        probe = robot_joints(
            plant,
            model_instance,
            1.0,
            joints=joints,
            position_limits=position_limits,
            velocity_limits=velocity_limits,
        )
        derived = derive_acceleration_limits(
            plant,
            probe.velocity_indices,
            probe.position_indices,
            probe.limits.q_min,
            probe.limits.q_max,
            probe.limits.v_max,
            probe.effort,
            probe.damping,
            names=probe.names,
            **dict(derive_options or {}),
        )
        acceleration_limits = derived.a_max
    rj = robot_joints(
        plant,
        model_instance,
        acceleration_limits,
        joints=joints,
        position_limits=position_limits,
        velocity_limits=velocity_limits,
    )
    w = check_w_max(rj, dt, w_max)
    ee_frame = None
    if task == "cartesian":
        if frame is None:
            raise ValueError("task='cartesian' needs frame=<end-effector frame name>")
        if not plant.HasFrameNamed(frame, model_instance):
            names = sorted(
                plant.get_frame(i).name()
                for i in plant.GetFrameIndices(model_instance)
                if not plant.get_frame(i).name().startswith("_")
            )
            raise ValueError(f"unknown frame {frame!r}; frames of this model: {', '.join(names)}")
        ee_frame = plant.GetFrameByName(frame, model_instance)
        nv = plant.num_velocities()
        if not np.array_equal(rj.velocity_indices, np.arange(nv)):
            raise ValueError(
                f"task='cartesian' controls every plant velocity ({nv}); the filtered joints "
                f"{list(rj.names)} are not all of them in plant order: weld the others or use "
                "task='joint'"
            )
    elif frame is not None:
        raise ValueError("frame is only used with task='cartesian'")

    params = ViabilityFilterParams(rj.limits, dt, w, method)
    state_port = plant.get_state_output_port()
    nq, nv = plant.num_positions(), plant.num_velocities()
    if task == "joint":
        filt = builder.AddSystem(RobustViabilityFilter(params))
        filt.set_name(f"viability_filter_{plant.GetModelInstanceName(model_instance)}")
        n = len(rj.names)
        select = np.zeros((2 * n, nq + nv))
        select[np.arange(n), rj.position_indices] = 1.0
        select[n + np.arange(n), nq + rj.velocity_indices] = 1.0
        selector = builder.AddSystem(MatrixGain(select))
        selector.set_name(f"{filt.get_name()}_joint_state")
        builder.Connect(state_port, selector.get_input_port())
        builder.Connect(selector.get_output_port(), filt.GetInputPort("state"))
        desired, pose = filt.GetInputPort("desired_acceleration"), None
    else:
        qp_params = TaskSpaceQPParams(
            filter=params,
            kp=kp,
            kd=2.0 * math.sqrt(kp) if kd is None else kd,
            postural_weight=postural_weight,
            q_posture=q_posture,
        )
        filt = builder.AddSystem(TaskSpaceViabilityQP(plant, ee_frame, qp_params))
        filt.set_name(f"task_space_viability_qp_{frame}")
        builder.Connect(state_port, filt.GetInputPort("state"))
        desired, pose = None, filt.GetInputPort("ee_pose_desired")
    torque, disturbance = None, None
    if actuation == "computed_torque":
        torque = builder.AddSystem(ComputedTorque(plant, rj.velocity_indices, servo_period))
        torque.set_name(f"{filt.get_name()}_computed_torque")
        builder.Connect(state_port, torque.GetInputPort("state"))
        builder.Connect(filt.GetOutputPort("acceleration"), torque.GetInputPort("acceleration"))
        builder.Connect(torque.GetOutputPort("actuation"), plant.get_actuation_input_port())
        if inject_disturbance:
            builder.Connect(
                torque.GetOutputPort("disturbance_force"),
                plant.get_applied_generalized_force_input_port(),
            )
            disturbance = torque.GetInputPort("disturbance")
    return RobotFilterHandles(
        task=task,
        joints=rj,
        dt=float(dt),
        w_max=w,
        filter=filt,
        acceleration=filt.GetOutputPort("acceleration"),
        bounds=filt.GetOutputPort("bounds"),
        desired_acceleration=desired,
        ee_pose_desired=pose,
        frame=ee_frame,
        computed_torque=torque,
        disturbance=disturbance,
        derived=derived,
    )
