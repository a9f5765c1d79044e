"""The reduced object-level model of the hand-object system (paper eqs. 1-3) as a Drake system.

Continuous state x = [x_o, x_o_dot] (x_o = object pose (x, y, theta) in the world, SI), input port
``u`` (the object-level motion command of eq. 3), output ports ``state`` and ``q`` (the joint
angles of the grasp closure). The joint torques are

    tau = tau* + J_h(q*)^T G_hat^+ u,     G_hat = G(0), q* = IK(x_o*, delta)

with the hand Jacobian estimated at the operating point (A.4), so ``Linearize`` at (x*, u = 0)
gives A_* and B_* of eq. (10) and ``FirstOrderTaylorApproximation`` the offset (f0 = f(x*) - A x*;
V of eq. 9 is f0 + A x_eq). The internal forces of eq. (3) are part of tau* (equilibrium squeeze).

The dynamics come from the system's own MultibodyPlant (mass matrix, bias terms, gravity, contact
point Jacobians and bias accelerations) by eliminating the contact forces of the closed chain, the
same reduction as ``synthesis.hand_dynamics`` (whose closed forms it therefore checks); the joint
angles follow x_o through the grasp closure q = IK(x_o, delta). It is a ``TemplateSystem`` so that
Drake can convert it to AutoDiffXd.
"""

from __future__ import annotations

import numpy as np
import pydrake.math as drake_math
from pydrake.autodiffutils import AutoDiffXd
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.primitives import FirstOrderTaylorApproximation
from pydrake.systems.scalar_conversion import TemplateSystem
from robust_dexterity.models.hand import OUTWARD_NORMALS, XO_EQ, HandGeometry, add_hand_and_object
from robust_dexterity.synthesis.grasp import G_HAT_PINV, check_delta
from robust_dexterity.synthesis.hand_dynamics import (
    contact_points,
    equilibrium_torques,
    hand_jacobian,
    inverse_kinematics,
)


def _as_scalar(T, values) -> np.ndarray:
    """``values`` as an array of scalar type T (Drake's AutoDiffXd bindings need every entry to be
    an AutoDiffXd, not a Python float)."""
    values = np.asarray(values)
    if T is float:
        return values.astype(float)
    flat = [v if isinstance(v, AutoDiffXd) else AutoDiffXd(float(v)) for v in values.ravel()]
    return np.array(flat, dtype=object).reshape(values.shape)


def _inv(matrix):
    if matrix.dtype == object:
        return drake_math.inv(matrix)
    return np.linalg.inv(matrix)


@TemplateSystem.define("ObjectLevelModel_", T_list=[float, AutoDiffXd])
def ObjectLevelModel_(T):
    class Impl(LeafSystem_[T]):
        """See the module docstring. Parameters: ``delta`` (m, in Delta), the operating point
        ``x_o_star`` (default XO_EQ) and ``tau_star`` (default: the equilibrium torques of that
        grasp for ``normal_force`` N of squeeze), and the hand ``geometry``."""

        def _construct(
            self,
            delta: float = 0.0,
            x_o_star=XO_EQ,
            tau_star=None,
            geometry: HandGeometry | None = None,
            normal_force: float = 1.0,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.geometry = HandGeometry() if geometry is None else geometry
            self.delta = float(check_delta(delta))
            self.x_o_star = np.array(x_o_star, dtype=float)
            if self.x_o_star.shape != (3,) or not np.isfinite(self.x_o_star).all():
                raise ValueError(f"x_o_star={x_o_star!r} must be 3 finite numbers (m, m, rad)")
            self.q_star = inverse_kinematics(self.x_o_star, self.delta, self.geometry)
            if tau_star is None:
                tau_star = equilibrium_torques(
                    self.x_o_star, self.delta, normal_force, self.geometry
                )
            self.tau_star = np.array(tau_star, dtype=float)
            if self.tau_star.shape != (4,) or not np.isfinite(self.tau_star).all():
                raise ValueError(f"tau_star={tau_star!r} must be 4 finite joint torques (N m)")
            self.normal_force = normal_force
            # Object-level input -> joint torques, with J_h estimated at the operating point.
            j_h_star = hand_jacobian(self.q_star, self.x_o_star, self.geometry)
            self.input_map = j_h_star.T @ G_HAT_PINV

            plant = MultibodyPlant(0.0)
            self._handles = add_hand_and_object(plant, self.geometry)
            plant.Finalize()
            self._float_plant = plant  # owns the joints and bodies in self._handles
            self._plant = plant if T is float else plant.ToAutoDiffXd()
            self._plant_context = self._plant.CreateDefaultContext()
            h = self._handles
            self._finger_v = np.array([j.velocity_start() for j in h.finger_joints])
            self._finger_q = np.array([j.position_start() for j in h.finger_joints])
            start_v, start_q = h.object_joint.velocity_start(), h.object_joint.position_start()
            self._object_v = np.arange(start_v, start_v + 3)
            self._object_q = np.arange(start_q, start_q + 3)
            self._distal = [
                self._plant.get_body(b.index()).body_frame() for b in h.fingertip_bodies
            ]
            self._object_frame = self._plant.get_body(h.object_body.index()).body_frame()
            self._contacts = contact_points(self.delta, self.geometry)

            state_index = self.DeclareContinuousState(6)
            self._u_port = self.DeclareVectorInputPort("u", 3)
            self._state_port = self.DeclareStateOutputPort("state", state_index)
            self._q_port = self.DeclareVectorOutputPort(
                "q", 4, self._calc_joint_angles, prerequisites_of_calc={self.xc_ticket()}
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other.delta,
                other.x_o_star,
                other.tau_star,
                other.geometry,
                other.normal_force,
                converter=converter,
            )

        def get_u_input_port(self):
            return self._u_port

        def get_state_output_port(self):
            return self._state_port

        def get_q_output_port(self):
            """Joint angles of the grasp closure, q = IK(x_o, delta) (for visualization)."""
            return self._q_port

        def _calc_joint_angles(self, context, output):
            x_o = context.get_continuous_state_vector().CopyToVector()[:3]
            output.SetFromVector(self.joint_angles(x_o))

        def DoCalcTimeDerivatives(self, context, derivatives):
            x = context.get_continuous_state_vector().CopyToVector()
            u = self._u_port.Eval(context)
            tau = _as_scalar(T, self.tau_star + self.input_map @ u)
            acceleration = self._object_acceleration(x[:3], x[3:], tau)
            derivatives.get_mutable_vector().SetFromVector(np.concatenate([x[3:], acceleration]))

        def joint_angles(self, x_o):
            """q = IK(x_o, delta) (float or AutoDiffXd)."""
            return inverse_kinematics(x_o, self.delta, self.geometry, check=T is float)

        def _object_acceleration(self, x_o, x_o_dot, tau):
            plant, ctx = self._plant, self._plant_context
            world = plant.world_frame()
            kv = JacobianWrtVariable.kV
            q = self.joint_angles(x_o)
            positions = np.zeros(plant.num_positions(), dtype=x_o.dtype)
            positions[self._finger_q], positions[self._object_q] = q, x_o
            plant.SetPositions(ctx, _as_scalar(T, positions))
            cos, sin = np.cos(x_o[2]), np.sin(x_o[2])
            rot = np.array([[cos, -sin], [sin, cos]])
            rho = self.geometry.fingertip_radius
            # Contact points: on the distal links (fingertip centre - rho * normal) and on the object.
            finger_points, object_points = [], []
            for i, frame in enumerate(self._distal):
                offset_w = _as_scalar(T, [*(-rho * rot @ OUTWARD_NORMALS[i]), 0.0])
                r_bw = frame.CalcRotationMatrixInWorld(ctx).inverse()
                tip = np.array([self.geometry.links[i][1], 0.0, 0.0])
                finger_points.append(_as_scalar(T, tip + r_bw.multiply(offset_w)))
                object_points.append(_as_scalar(T, [*self._contacts[i], 0.0]))
            rows_f, rows_o = [], []
            for i, frame in enumerate(self._distal):
                j_f = plant.CalcJacobianTranslationalVelocity(
                    ctx, kv, frame, finger_points[i], world, world
                )
                j_o = plant.CalcJacobianTranslationalVelocity(
                    ctx, kv, self._object_frame, object_points[i], world, world
                )
                rows_f.append(j_f[:2][:, self._finger_v])
                rows_o.append(j_o[:2][:, self._object_v])
            j_p, w = np.vstack(rows_f), np.vstack(rows_o)
            gamma = _inv(j_p) @ w
            velocities = np.zeros(plant.num_velocities(), dtype=x_o.dtype)
            velocities[self._finger_v], velocities[self._object_v] = gamma @ x_o_dot, x_o_dot
            plant.SetVelocities(ctx, _as_scalar(T, velocities))
            bias_gap = []
            for i, frame in enumerate(self._distal):
                a_f = plant.CalcBiasTranslationalAcceleration(
                    ctx, kv, frame, finger_points[i], world, world
                )
                a_o = plant.CalcBiasTranslationalAcceleration(
                    ctx, kv, self._object_frame, object_points[i], world, world
                )
                bias_gap.append(a_o[:2, 0] - a_f[:2, 0])
            q_ddot_bias = _inv(j_p) @ np.concatenate(bias_gap)
            mass = plant.CalcMassMatrix(ctx)
            generalized = plant.CalcGravityGeneralizedForces(ctx) - plant.CalcBiasTerm(ctx)
            m_h = mass[np.ix_(self._finger_v, self._finger_v)]
            m_o = mass[np.ix_(self._object_v, self._object_v)]
            finger_force = tau + generalized[self._finger_v] - m_h @ q_ddot_bias
            m = m_o + gamma.T @ m_h @ gamma
            rhs = generalized[self._object_v] + gamma.T @ finger_force
            return _inv(m) @ rhs

    return Impl


ObjectLevelModel = ObjectLevelModel_[None]


def linearize_object_level_model(system, x_o_star=None, x_o_dot_star=None):
    """(A, B, f0) of Drake's FirstOrderTaylorApproximation at (x*, u = 0) (default x* = the
    system's operating point at rest)."""

    x_o = system.x_o_star if x_o_star is None else np.asarray(x_o_star, dtype=float)
    x_o_dot = np.zeros(3) if x_o_dot_star is None else np.asarray(x_o_dot_star, dtype=float)
    context = system.CreateDefaultContext()
    context.SetContinuousState(np.concatenate([x_o, x_o_dot]))
    system.get_u_input_port().FixValue(context, np.zeros(3))
    affine = FirstOrderTaylorApproximation(system, context)
    return affine.A(), affine.B(), affine.f0()


__all__ = ["ObjectLevelModel", "ObjectLevelModel_", "linearize_object_level_model"]
