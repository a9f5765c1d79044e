"""A torque-aware robust viability filter (beyond the thesis' chapter 3, docs/kernels.md).

Chapter 2's filter clamps a desired acceleration into bounds that keep a double integrator with
authority ``a_max`` and disturbance ``w_max`` inside its robust viability kernel. A robot with
torque limits is not a double integrator, but :func:`synthesis.kernels.certify_invariant_set`
finds ``a_max`` (eq. 3.12 with interval enclosures of ``M`` and ``h``) such that any commanded
acceleration within it needs torques inside the limits everywhere in the state box, and
``w_max`` bounding everything that makes the realized acceleration differ from the command
(torque disturbance, ``M`` and ``h`` drifting while the torque is held). This system applies
the chapter-2 bounds with those numbers and turns the clamped acceleration into the torque
``tau = M(q_k) u + h(q_k, v_k)``, held for ``dt``; so the kernel is invariant and the torque
saturation downstream never has to act.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem
from robust_dexterity.synthesis.kernels import CertifiedInvariantSet, torque_aware_bounds
from robust_dexterity.synthesis.viability import check_discrete_time_condition
from robust_dexterity.systems.plant_checks import require_one_actuator_per_velocity


class TorqueViabilityFilter(LeafSystem):
    """Every ``dt``: chapter 2's robust bounds with the certified ``a_max``/``w_max``, the desired
    acceleration clamped into them, and the inverse-dynamics torque for the clamped command.

    Inputs: ``state`` (q then v, 2n), ``desired_acceleration`` (n).
    Outputs (held over the period): ``torque`` (n, actuator = velocity order),
    ``acceleration`` (n, the clamped command), ``bounds`` (2n: lb then ub).
    """

    def __init__(self, plant, certified: CertifiedInvariantSet, *, reference_bounds: bool = False):
        """``reference_bounds`` True evaluates :func:`torque_aware_bounds` itself every tick (the
        reference the compiled tick of :mod:`systems.torque_viability_filter_kernel` is tested
        against); otherwise an asymmetric or position-dependent set takes the compiled tick.
        The symmetric set's bounds are compiled already (:mod:`synthesis.viability_kernel`)."""
        super().__init__()
        n = require_one_actuator_per_velocity(plant, "TorqueViabilityFilter")
        if certified.limits.n_joints != n:
            raise ValueError(
                f"the certified set has {certified.limits.n_joints} joints, the plant {n}"
            )
        if certified.asymmetric:
            if not certified.condition_satisfied:
                raise ValueError(
                    "the certified set's discrete-time condition (thesis 2.28) fails: no "
                    "invariance guarantee; shorten dt or reduce the disturbance"
                )
        else:
            check_discrete_time_condition(certified.limits, certified.dt, certified.w_max)
        self._certified = certified
        self._compiled_tick = None  # (the compiled clamp, its constants), if it applies
        if certified.asymmetric and not reference_bounds:
            # Imported here, so Numba loads only with an asymmetric set (from its on-disk cache).
            from robust_dexterity.systems import torque_viability_filter_kernel as kernel

            if kernel.reference_cannot_fail(certified):  # else the reference raises its error
                self._compiled_tick = (kernel.clamp_command, kernel.pack_constants(certified))
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._n = n
        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        self._desired_port = self.DeclareVectorInputPort("desired_acceleration", n)
        self._torque_index = self.DeclareDiscreteState(n)
        self._command_index = self.DeclareDiscreteState(n)
        self._bounds_index = self.DeclareDiscreteState(2 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=certified.dt, offset_sec=0.0, update=self._update
        )
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)  # lets tests trigger one update
        self.DeclareStateOutputPort("torque", self._torque_index)
        self.DeclareStateOutputPort("acceleration", self._command_index)
        self.DeclareStateOutputPort("bounds", self._bounds_index)

    @property
    def certified(self) -> CertifiedInvariantSet:
        return self._certified

    def _update(self, context, discrete_state) -> None:
        x = self._state_port.Eval(context)
        desired = self._desired_port.Eval(context)
        if not (np.isfinite(x).all() and np.isfinite(desired).all()):
            raise ValueError(
                f"TorqueViabilityFilter: non-finite input at t = {context.get_time():.6g} s: "
                f"state {x}, desired_acceleration {desired}"
            )
        # The held outputs are written in place: the update starts from a copy of the state.
        command = discrete_state.get_mutable_value(self._command_index)
        if self._compiled_tick is not None:
            clamp, packed = self._compiled_tick
            bounds = discrete_state.get_mutable_value(self._bounds_index)
            clamp(x, desired, *packed, command, bounds)
        else:
            n = self._n
            lb, ub = torque_aware_bounds(self._certified, x[:n], x[n:])
            command[:] = np.minimum(np.maximum(desired, lb), ub)
            discrete_state.set_value(self._bounds_index, np.concatenate([lb, ub]))
        plant, plant_context = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(plant_context, x)
        mass = plant.CalcMassMatrix(plant_context)
        bias = plant.CalcBiasTerm(plant_context) - plant.CalcGravityGeneralizedForces(plant_context)
        discrete_state.set_value(self._torque_index, mass @ command + bias)
