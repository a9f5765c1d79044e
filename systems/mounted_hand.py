"""Systems of the arm-carrying-the-hand scenario (``sims/arm_hand.py``): the planar two-finger hand
welded to Baxter's wrist, in one MultibodyPlant with the arm.

* :class:`ArmComputedTorque`: the arm's inverse-dynamics torque for the viability filter's
  acceleration ``a + w`` on the *combined* plant (arm, hand and object), so the hand's mass is in
  the arm's model. ``systems.acceleration_plant.InverseDynamicsTorque`` needs one actuator per plant
  velocity; here the hand's fingers and the object's planar joint are velocities too.
* :class:`ObjectPDStandIn`: a **stand-in** for the scenario controller of paper Sec. IV
  (written before ``systems.object_controller.ObjectStateFeedback`` landed; kept as a stiff
  comparison): an object-level PID in the hand frame, mapped to joint torques by the same grasp-map torque map, eq. (3),
  ``tau = J_h^T G_hat^+ u + J_h^T N_G lambda``, with a constant squeeze ``lambda`` and gravity
  compensation (the hand's plane turns with the wrist, so gravity has an in-plane component that
  changes with the arm's pose).
* :class:`MountedHandCompensation`: what the moving wrist adds to the hand's dynamics (gravity in
  a plane that turns with the wrist, the base's acceleration and velocity terms): torques on the
  fingers, and a wrench for ``ObjectStateFeedback`` to add on the object.

All controllers are discrete (periodic update, state output port), so a command is held for its
period, and each model-based system owns its plant context.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.framework import LeafSystem, ValueProducer
from robust_dexterity.models.checks import check_positive
from robust_dexterity.models.hand import HandGeometry, HandHandles
from robust_dexterity.synthesis.hand_dynamics import (
    control_torques,
    hand_jacobian_factors,
    hand_jacobian_from_factors,
    hand_kinematics_constants,
    torques_from_hand_jacobian,
)


class ArmComputedTorque(LeafSystem):
    """``tau_arm = [M_k (a_full) + bias_k]_arm`` with ``a_full`` = (``a + w`` on the arm joints, 0
    on the hand's joints), ``M_k`` and ``bias_k = C v - g - D v`` sampled every ``period`` from the
    combined plant and held in between (as ``InverseDynamicsTorque`` does).

    The hand's joint accelerations and the contact forces inside the hand are left out: the
    contact forces cancel on the arm's coordinates (both bodies of each contact ride on the
    wrist); the finger accelerations couple through ``M[arm, hand]``, which is small (the hand is
    ~0.16 kg on a 137 kg robot) and is measured as part of the acceleration gap.

    Inputs: ``state`` (the combined plant's q then v), ``acceleration`` (arm, 14),
    ``disturbance`` (arm, 14). Output: ``arm_actuation`` (arm actuator order = arm joint order).
    """

    def __init__(self, plant: MultibodyPlant, arm_velocity_indices, period: float):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("ArmComputedTorque needs a finalized MultibodyPlant")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._forces = MultibodyForces(plant)
        self._arm = np.asarray(arm_velocity_indices, dtype=int)
        n, nv = self._arm.size, plant.num_velocities()
        self._n, self._nv = n, nv
        self._arm_block = np.ix_(self._arm, self._arm)  # M[arm, arm], built once
        self._zero_vdot = np.zeros(nv)
        self._state_port = self.DeclareVectorInputPort(
            "state", plant.num_positions() + plant.num_velocities()
        )
        self._acceleration_port = self.DeclareVectorInputPort("acceleration", n)
        self._disturbance_port = self.DeclareVectorInputPort("disturbance", n)
        self._sample = self.DeclareDiscreteState(n * n + n)  # M[arm, arm] row-major, bias[arm]
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=check_positive("torque period", period, "s"),
            offset_sec=0.0,
            update=self._update,
        )
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareVectorOutputPort("arm_actuation", n, self._calc_actuation)

    def _update(self, context, discrete_state) -> None:
        plant, ctx, n2 = self._plant, self._plant_context, self._n * self._n
        plant.SetPositionsAndVelocities(ctx, self._state_port.Eval(context))
        # Written straight into the state's storage (the values of the former concatenate).
        sample = discrete_state.get_mutable_value(self._sample)
        sample[:n2] = plant.CalcMassMatrix(ctx)[self._arm_block].ravel()
        plant.CalcForceElementsContribution(ctx, self._forces)
        sample[n2:] = plant.CalcInverseDynamics(ctx, self._zero_vdot, self._forces)[self._arm]

    def _calc_actuation(self, context, output) -> None:
        sample = context.get_discrete_state(self._sample).value()
        n = self._n
        a = self._acceleration_port.Eval(context) + self._disturbance_port.Eval(context)
        output.SetFromVector(sample[: n * n].reshape(n, n) @ a + sample[n * n :])


@dataclass
class ObjectPDGains:
    """Gains of :class:`ObjectPDStandIn`. ``u = M_o,eq (kp e + kd e_dot + ki int e) - wrench_gravity``;
    ``kp`` (1/s^2), ``kd`` (1/s) per object coordinate (x, y, theta), ``squeeze`` = lambda of eq. (3)
    (N; each normal force is lambda / sqrt(2) with the unit N_G of ``synthesis.grasp``)."""

    kp: tuple[float, float, float] = (400.0, 400.0, 400.0)
    kd: tuple[float, float, float] = (40.0, 40.0, 40.0)
    # Integral action (1/s^3): the rolling fingertips and the squeeze make a restoring moment on
    # theta (A.2's fixed contact points do not hold for round fingertips) that a PD leaves as a
    # static error.
    ki: tuple[float, float, float] = (0.0, 0.0, 0.0)
    squeeze: float = 2.0 * np.sqrt(2.0)  # 2 N per finger


class ObjectPDStandIn(LeafSystem):
    """Stand-in object controller (see the module docstring), every ``period`` seconds.

    The object pose is read from the plant (the planar joint's coordinates in the hand frame);
    the paper's controller estimates it from q through the kinematics instead.

    Inputs: ``state`` (the combined plant's q then v), ``reference`` (x, y, theta in the hand
    frame, then their rates: 6). Output: ``hand_actuation`` (4: q1..q4 torques).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        hand: HandHandles,
        geometry: HandGeometry,
        object_mass_matrix: np.ndarray,
        gains: ObjectPDGains,
        period: float,
    ):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("ObjectPDStandIn needs a finalized MultibodyPlant")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._geometry = geometry
        self._M = np.asarray(object_mass_matrix, dtype=float)
        if self._M.shape != (3, 3):
            raise ValueError(f"object_mass_matrix has shape {self._M.shape}, expected (3, 3)")
        self._kp = np.asarray(gains.kp, dtype=float)
        self._kd = np.asarray(gains.kd, dtype=float)
        self._ki = np.asarray(gains.ki, dtype=float)
        if self._kp.shape != (3,) or self._kd.shape != (3,) or self._ki.shape != (3,):
            raise ValueError(f"kp, kd, ki need 3 entries each: {gains.kp}, {gains.kd}, {gains.ki}")
        self._period = float(period)
        self._squeeze = check_positive("squeeze", gains.squeeze, "N")  # it holds the object
        self._lam = np.asarray(self._squeeze, dtype=float)
        self._kinematics = hand_kinematics_constants(geometry)
        nq = plant.num_positions()
        self._nq = nq
        self._finger_q = np.array([j.position_start() for j in hand.finger_joints])
        self._finger_v = np.array([j.velocity_start() for j in hand.finger_joints])
        joint = hand.object_joint
        self._object_q = joint.position_start() + np.arange(3)
        self._object_v = joint.velocity_start() + np.arange(3)
        self._state_port = self.DeclareVectorInputPort("state", nq + plant.num_velocities())
        self._reference_port = self.DeclareVectorInputPort("reference", 6)
        self._torque = self.DeclareDiscreteState(4)
        self._integral = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=check_positive("hand control period", period, "s"),
            offset_sec=0.0,
            update=self._update,
        )
        self.DeclareStateOutputPort("hand_actuation", self._torque)

    def torques(self, x: np.ndarray, reference: np.ndarray, integral=None):
        """Returns ``(tau, e)``: the joint torques and the object pose error."""
        integral = np.zeros(3) if integral is None else integral
        plant, ctx = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(ctx, x)
        q, v = x[: self._nq], x[self._nq :]
        x_o, x_o_dot = q[self._object_q], v[self._object_v]
        gravity = plant.CalcGravityGeneralizedForces(ctx)
        e, e_dot = reference[:3] - x_o, reference[3:] - x_o_dot
        # The wrench the fingers must add: the PD's, plus the opposite of gravity on the object.
        pid = self._kp * e + self._kd * e_dot + self._ki * integral
        u = self._M @ pid - gravity[self._object_v]
        q_hand = q[self._finger_q]
        tau = self._control_torques(q_hand, x_o, u)
        return tau - gravity[self._finger_v], e

    def _control_torques(self, q_hand, x_o, u):
        """``synthesis.hand_dynamics.control_torques(q_hand, x_o, u, squeeze, geometry)``, bit for
        bit: J_h's two factors (D and J_p, elementwise arithmetic only) from Python floats, then the
        reference's own functions of them. Non-finite inputs go to the reference, which
        raises its ValueError."""
        if not (np.isfinite(q_hand).all() and np.isfinite(u).all()):
            return control_torques(q_hand, x_o, u, self._squeeze, self._geometry)
        d, jp = hand_jacobian_factors(q_hand, x_o[2], self._kinematics)
        return torques_from_hand_jacobian(hand_jacobian_from_factors(d, jp), u, self._lam)

    def _update(self, context, discrete_state) -> None:
        x = self._state_port.Eval(context)
        reference = self._reference_port.Eval(context)
        integral = context.get_discrete_state(self._integral).value()
        tau, e = self.torques(x, reference, integral)
        if not np.all(np.isfinite(tau)):
            raise RuntimeError(f"ObjectPDStandIn: non-finite torques at t = {context.get_time()}")
        discrete_state.set_value(self._torque, tau)
        discrete_state.set_value(self._integral, integral + self._period * e)


class PoseTrajectorySource(LeafSystem):
    """``pose`` (abstract RigidTransform) = ``trajectory(t)``; ``trajectory`` is a callable."""

    def __init__(self, trajectory):
        super().__init__()
        self._trajectory = trajectory
        self.DeclareAbstractOutputPort(
            "pose", lambda: Value(RigidTransform()), self._calc, {self.time_ticket()}
        )

    def _calc(self, context, output) -> None:
        output.set_value(self._trajectory(context.get_time()))


class MountedHandCompensation(LeafSystem):
    """What a hand on a moving wrist needs beyond the fixed-base object-level model (A.3): the
    generalized forces that keep the fingers and the object at rest relative to the palm while
    the arm moves, from the combined plant's inverse dynamics

        tau_id = M(q) [a_arm; 0; 0] + C(q, v) v - g(q)     (rows: arm, fingers, object),

    evaluated with the object's coordinates taken from the controller's estimate (the hand has
    no object sensor) and ``a_arm`` the arm's acceleration (``base_acceleration``; zero when the
    port is not declared: gravity and velocity terms only). The finger rows are torques the
    fingers add directly (``finger_torque``); the object rows are the wrench (hand frame: f_x,
    f_y, m_z, the object's planar-joint coordinates) the contacts must add (``object_wrench``),
    which ``ObjectStateFeedback`` adds to its u before the internal-force QP, so the squeeze is
    raised against the base's inertial load instead of bypassing the cones.

    Both outputs are computed from the inputs when evaluated (no state, like Drake's
    ``InverseDynamics``): the plant samples them once per step.

    Inputs: ``state`` (the combined plant's q then v), ``object_estimate`` (x, y, theta and rates
    in the hand frame: 6), ``base_acceleration`` (the arm's generalized accelerations, in
    ``arm_velocity_indices`` order; with ``base_acceleration=True``). Outputs: ``finger_torque``
    (4), ``object_wrench`` (3).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        hand: HandHandles,
        arm_velocity_indices,
        *,
        base_acceleration: bool = True,
    ):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("MountedHandCompensation needs a finalized MultibodyPlant")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._forces = MultibodyForces(plant)
        self._nq, self._nv = plant.num_positions(), plant.num_velocities()
        self._arm_v = np.asarray(arm_velocity_indices, dtype=int)
        self._finger_v = np.array([j.velocity_start() for j in hand.finger_joints])
        self._object_q = hand.object_joint.position_start() + np.arange(3)
        self._object_v = hand.object_joint.velocity_start() + np.arange(3)
        self._object_v_in_x = self._nq + self._object_v
        self._zero_vdot = np.zeros(self._nv)
        self._vdot = np.zeros(self._nv)
        self._state_port = self.DeclareVectorInputPort("state", self._nq + self._nv)
        self._estimate_port = self.DeclareVectorInputPort("object_estimate", 6)
        self._acceleration_port = None
        if base_acceleration:
            self._acceleration_port = self.DeclareVectorInputPort(
                "base_acceleration", self._arm_v.size
            )
        cache = self.DeclareCacheEntry(
            "inverse_dynamics",
            ValueProducer(
                allocate=lambda: Value(np.zeros(self._nv)), calc=self._calc_inverse_dynamics
            ),
            {self.all_input_ports_ticket()},
        )
        self.DeclareVectorOutputPort(
            "finger_torque",
            4,
            lambda context, out: out.SetFromVector(cache.Eval(context)[self._finger_v]),
            {cache.ticket()},
        )
        self.DeclareVectorOutputPort(
            "object_wrench",
            3,
            lambda context, out: out.SetFromVector(cache.Eval(context)[self._object_v]),
            {cache.ticket()},
        )

    def generalized_forces(self, x, object_estimate, base_acceleration=None) -> np.ndarray:
        """tau_id (all plant velocities) at plant state ``x`` with the object's coordinates
        replaced by ``object_estimate``."""
        x = np.array(x, dtype=float)
        estimate = np.asarray(object_estimate, dtype=float)
        if not (np.isfinite(x).all() and np.isfinite(estimate).all()):
            raise RuntimeError(
                f"MountedHandCompensation: non-finite state or object estimate {estimate}"
            )
        x[self._object_q] = estimate[:3]
        x[self._object_v_in_x] = estimate[3:]
        plant, ctx = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(ctx, x)
        if base_acceleration is None:
            vdot = self._zero_vdot
        else:
            vdot = self._vdot  # zero off the arm's rows, which are overwritten on every call
            vdot[self._arm_v] = base_acceleration
        plant.CalcForceElementsContribution(ctx, self._forces)
        return plant.CalcInverseDynamics(ctx, vdot, self._forces)

    def _calc_inverse_dynamics(self, context, cache_value) -> None:
        acceleration = None
        if self._acceleration_port is not None:
            acceleration = self._acceleration_port.Eval(context)
        cache_value.set_value(
            self.generalized_forces(
                self._state_port.Eval(context), self._estimate_port.Eval(context), acceleration
            )
        )
