"""The plants under the viability filter and the disturbance they feel (thesis Sec. 2.4).

* :class:`IdealAccelerationPlant`: the thesis' model, ``q'' = a + w`` per joint, as a continuous
  system. The filter and the disturbance are discrete systems with period ``dt`` whose outputs are
  their state, so ``a`` and ``w`` are piecewise constant and change exactly at the control instants;
  integrated by a fixed-step second-order Runge-Kutta whose step divides ``dt``, this is the exact
  discrete-time double integrator the bounds assume (the solution is quadratic in t). A discrete
  plant would not be: Drake runs simultaneous discrete updates on the *old* states, so a discrete
  plant would apply the command of the previous period.
* :class:`HeldDisturbance`: ``w_k`` drawn at each control instant (random, max, min or the
  velocity-sign adversary of ``synthesis.viability.disturbance``) and held for the period.
* :class:`InverseDynamicsTorque`: turns the filtered acceleration into torques for a real
  ``MultibodyPlant``: at each control instant it samples ``M(q_k)`` and the bias
  ``C(q_k, v_k) v_k - g(q_k) + D v_k`` (D: joint damping), then outputs ``tau = M_k (a + w) + bias_k`` held over the period
  (the disturbance enters as the torque ``M w``, an acceleration disturbance).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.framework import BasicVector, LeafSystem
from robust_dexterity.models.checks import check_positive
from robust_dexterity.synthesis.viability import DISTURBANCES, disturbance
from robust_dexterity.systems.plant_checks import require_one_actuator_per_velocity


class IdealAccelerationPlant(LeafSystem):
    """``n`` ideal joints: continuous state ``(q, v)``, ``q' = v``, ``v' = a + w``.

    Input ports ``acceleration`` (the command) and ``disturbance``; output ports ``state``
    (``[q, v]``) and ``total_acceleration`` (``a + w``).
    """

    def __init__(self, n_joints: int, q0=None, v0=None):
        super().__init__()
        n = int(n_joints)
        if n < 1:
            raise ValueError(f"n_joints = {n_joints} must be >= 1")
        self._n = n
        x0 = np.zeros(2 * n)
        if q0 is not None:
            x0[:n] = np.broadcast_to(np.asarray(q0, dtype=float), (n,))
        if v0 is not None:
            x0[n:] = np.broadcast_to(np.asarray(v0, dtype=float), (n,))
        self._acceleration_port = self.DeclareVectorInputPort("acceleration", n)
        self._disturbance_port = self.DeclareVectorInputPort("disturbance", n)
        self.DeclareContinuousState(BasicVector(x0), num_q=n, num_v=n, num_z=0)
        self.DeclareVectorOutputPort("state", 2 * n, self._calc_state)
        self.DeclareVectorOutputPort("total_acceleration", n, self._calc_total_acceleration)

    @property
    def n_joints(self) -> int:
        return self._n

    def _total(self, context) -> np.ndarray:
        return self._acceleration_port.Eval(context) + self._disturbance_port.Eval(context)

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        derivatives.get_mutable_vector().SetFromVector(
            np.concatenate([x[self._n :], self._total(context)])
        )

    def _calc_state(self, context, output):
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    def _calc_total_acceleration(self, context, output):
        output.SetFromVector(self._total(context))


class HeldDisturbance(LeafSystem):
    """A disturbance in ``[-w_max, w_max]`` per joint, chosen at each control instant from the
    joint state there and held for the period ``dt`` (the thesis' ``w_i``, Sec. 2.4).

    Input port ``state`` (``[q, v]`` of the ``n`` joints); output port ``disturbance``.
    """

    def __init__(self, w_max, dt: float, kind: str, seed: int = 0):
        super().__init__()
        if kind not in DISTURBANCES:
            raise ValueError(f"disturbance kind = {kind!r}; valid: {', '.join(DISTURBANCES)}")
        w_max = np.atleast_1d(np.asarray(w_max, dtype=float))
        if w_max.ndim != 1 or not np.all(np.isfinite(w_max)) or np.any(w_max < 0.0):
            raise ValueError(f"w_max = {w_max} must be a 1-D array of finite values >= 0")
        self._w_max = w_max
        self._kind = kind
        self._rng = np.random.default_rng(seed)
        n = w_max.size
        self._n = n
        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        w_state = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=check_positive("control period dt", dt, "s"),
            offset_sec=0.0,
            update=self._update,
        )
        self.DeclareStateOutputPort("disturbance", w_state)

    @property
    def w_max(self) -> np.ndarray:
        return self._w_max.copy()

    def _update(self, context, discrete_state):
        v = self._state_port.Eval(context)[self._n :]
        w = disturbance(self._kind, self._w_max, v, self._rng)
        discrete_state.set_value(0, w)


class InverseDynamicsTorque(LeafSystem):
    """Computed torque for the acceleration ``a + w`` on a ``MultibodyPlant``, sampled and held.

    At each control instant ``t_k`` it stores ``M(q_k)`` and ``bias_k = C(q_k, v_k) v_k - g(q_k)
    + D v_k`` (the thesis' (3.1) plus the plant's joint damping ``D``); between instants it outputs ``tau = M_k (a + w) + bias_k``. ``a`` and ``w``
    come from discrete systems updated at the same instants, so within each period the torque is
    exactly constant: this is the real-robot counterpart of the ideal plant's held acceleration.

    Input ports ``state`` (the plant's state), ``acceleration``, ``disturbance`` (plant velocity
    order); output port ``actuation`` (plant actuator order; identity actuation required).
    """

    def __init__(self, plant: MultibodyPlant, dt: float):
        super().__init__()
        nv = require_one_actuator_per_velocity(plant, "InverseDynamicsTorque")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._forces = MultibodyForces(plant)
        self._zero_vdot = np.zeros(nv)
        self._nv = nv
        self._state_port = self.DeclareVectorInputPort(
            "state", plant.num_positions() + plant.num_velocities()
        )
        self._acceleration_port = self.DeclareVectorInputPort("acceleration", nv)
        self._disturbance_port = self.DeclareVectorInputPort("disturbance", nv)
        # Discrete state: M_k (row-major, nv*nv) then bias_k (nv).
        self._sample = self.DeclareDiscreteState(nv * nv + nv)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=check_positive("control period dt", dt, "s"),
            offset_sec=0.0,
            update=self._update,
        )
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareVectorOutputPort("actuation", nv, self._calc_actuation)

    def _update(self, context, discrete_state):
        self._plant.SetPositionsAndVelocities(self._plant_context, self._state_port.Eval(context))
        M = self._plant.CalcMassMatrix(self._plant_context)
        # The torque for zero acceleration: C v minus every force element (gravity and the
        # URDF's joint damping, 0.7 N m s/rad on Baxter's joints; leaving the damping out makes
        # a 40 rad/s^2 error on the light wrists).
        self._plant.CalcForceElementsContribution(self._plant_context, self._forces)
        bias = self._plant.CalcInverseDynamics(self._plant_context, self._zero_vdot, self._forces)
        discrete_state.set_value(self._sample, np.concatenate([M.ravel(), bias]))

    def _calc_actuation(self, context, output):
        sample = context.get_discrete_state(self._sample).value()
        nv = self._nv
        M = sample[: nv * nv].reshape(nv, nv)
        a = self._acceleration_port.Eval(context) + self._disturbance_port.Eval(context)
        output.SetFromVector(M @ a + sample[nv * nv :])
