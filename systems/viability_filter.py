"""The robust viability filter as Drake systems (thesis Section 2.4).

* :class:`RobustViabilityFilter`: joint space, the QP (2.55), i.e. the desired acceleration
  clamped per joint into the bounds of :func:`synthesis.viability.acceleration_bounds`.
* :class:`TaskSpaceViabilityQP`: task-space inverse dynamics (2.56)/(2.57) with the same bounds as
  constraints, solved by OSQP through ``MathematicalProgram`` every period.

Both are discrete: a periodic update at ``dt`` stores the command and the bounds, and state output
ports publish them, so the command is held over the control period exactly as the bounds assume.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.solvers import MathematicalProgram, OsqpSolver, SolverOptions
from pydrake.systems.framework import LeafSystem
from robust_dexterity.models.checks import check_positive
from robust_dexterity.synthesis.viability import (
    METHODS,
    JointLimits,
    _disturbance_bound,
    acceleration_bounds,
    check_discrete_time_condition,
)


@dataclass
class ViabilityFilterParams:
    """Joint-space filter parameters; ``dt`` is the control period (s) the command is held for."""

    limits: JointLimits
    dt: float
    w_max: float | np.ndarray = 0.0  # disturbance bound per joint, w_max = alpha a_max (2.20)
    method: str = "robust"  # "naive" (1.2), "viability" (Del Prete 2018) or "robust" (Alg. 3-4)

    def __post_init__(self) -> None:
        if not isinstance(self.limits, JointLimits):
            raise ValueError(f"limits must be a JointLimits, got {type(self.limits).__name__}")
        if self.method not in METHODS:
            raise ValueError(f"method = {self.method!r}; valid: {', '.join(METHODS)}")
        check_positive("dt", self.dt, "s")  # the control period
        self.w_max = np.array(_disturbance_bound(self.limits, self.w_max))
        if self.method == "robust":
            check_discrete_time_condition(self.limits, self.dt, self.w_max)

    @property
    def n_joints(self) -> int:
        return self.limits.n_joints


def _check_finite_state(system_name: str, x: np.ndarray, time: float) -> None:
    if not np.all(np.isfinite(x)):
        raise ValueError(
            f"{system_name}: the 'state' input is not finite at t = {time:.6g} s: {x}; "
            "connect a valid plant state (positions then velocities)"
        )


class RobustViabilityFilter(LeafSystem):
    """Clamps ``desired_acceleration`` into the viability bounds every ``dt``.

    Inputs: ``state`` (q then v, 2n), ``desired_acceleration`` (n).
    Outputs: ``acceleration`` (n, held over the period), ``bounds`` (2n: lb then ub).
    """

    def __init__(self, params: ViabilityFilterParams):
        super().__init__()
        self._params = params
        n = params.n_joints
        self._n = n
        self._state_port = self.DeclareVectorInputPort("state", 2 * n)
        self._desired_port = self.DeclareVectorInputPort("desired_acceleration", n)
        self._command_index = self.DeclareDiscreteState(n)
        self._bounds_index = self.DeclareDiscreteState(2 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=params.dt, offset_sec=0.0, update=self._update
        )
        self._acceleration_port = self.DeclareStateOutputPort("acceleration", self._command_index)
        self._bounds_port = self.DeclareStateOutputPort("bounds", self._bounds_index)

    @property
    def params(self) -> ViabilityFilterParams:
        return self._params

    def _update(self, context, discrete_state) -> None:
        x = self._state_port.Eval(context)
        _check_finite_state("RobustViabilityFilter", x, context.get_time())
        desired = self._desired_port.Eval(context)
        if not np.all(np.isfinite(desired)):
            raise ValueError(
                f"RobustViabilityFilter: 'desired_acceleration' is not finite at "
                f"t = {context.get_time():.6g} s: {desired}"
            )
        p = self._params
        lb, ub = acceleration_bounds(
            x[: self._n], x[self._n :], p.limits, p.dt, p.w_max, p.method, check_condition=False
        )
        # The QP (2.55) with a diagonal cost is separable: its solution is the per-joint clamp.
        discrete_state.get_mutable_vector(self._command_index).SetFromVector(
            np.minimum(np.maximum(desired, lb), ub)
        )
        discrete_state.get_mutable_vector(self._bounds_index).SetFromVector(
            np.concatenate([lb, ub])
        )


# ------------------------------------------------------------------------------------------------
# Task space
# ------------------------------------------------------------------------------------------------


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def se3_log(transform: RigidTransform) -> np.ndarray:
    """The twist ``[omega; v]`` (6) whose exponential is ``transform`` (both in its own frame)."""
    angle_axis = transform.rotation().ToAngleAxis()
    theta = angle_axis.angle()
    omega = angle_axis.axis() * theta
    p = transform.translation()
    if theta < 1e-9:
        return np.concatenate([omega, p])
    W = _skew(omega)
    # V^-1 of the SE(3) exponential's left Jacobian.
    half = 0.5 * theta
    coef = (1.0 - half * math.cos(half) / math.sin(half)) / theta**2
    V_inv = np.eye(3) - 0.5 * W + coef * (W @ W)
    return np.concatenate([omega, V_inv @ p])


@dataclass
class TaskSpaceQPParams:
    """Task-space inverse dynamics QP (2.56)/(2.57); defaults from Section 2.4.2 (Cartesian tests)."""

    filter: ViabilityFilterParams  # limits, dt (0.01 s in the thesis), w_max, method
    kp: float = 10.0  # (2.57)
    kd: float = 2.0 * math.sqrt(10.0)  # critically damped, kd = 2 sqrt(kp)
    postural_weight: float = 1e-3  # a in (2.56)
    q_posture: np.ndarray | None = None  # q^r of the postural task; None: the plant's default q
    ee_pose_desired: RigidTransform | None = None  # used when the input port is not connected
    solver_options: dict = field(
        default_factory=lambda: {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": 0}
    )

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "postural_weight"):
            check_positive(name, getattr(self, name), allow_zero=True)


class TaskSpaceViabilityQP(LeafSystem):
    """Every ``dt``: ``min ||vdot_d - J qdd - Jdot v||^2 + a ||qdd_p - qdd||^2`` subject to the
    viability bounds ``lb <= qdd <= ub`` (2.56), with (2.57) for ``vdot_d`` and ``qdd_p``.

    The end-effector error is the SE(3) logarithm of ``H^-1 H_d`` (in the end-effector frame),
    re-expressed in the world frame so it matches Drake's world-frame Jacobian and bias
    acceleration of the end-effector frame's origin. All plant velocities are controlled; the
    limits must have one entry per velocity.

    Inputs: ``state`` (plant positions then velocities), ``ee_pose_desired`` (abstract
    RigidTransform, optional when ``params.ee_pose_desired`` is set).
    Outputs: ``acceleration`` (nv), ``bounds`` (2 nv), ``ee_acceleration_desired`` (6, vdot_d),
    ``ee_acceleration_commanded`` (6, ``J qdd + Jdot v``), all held over the period.
    """

    def __init__(self, plant, ee_frame: Frame, params: TaskSpaceQPParams):
        super().__init__()
        nq, nv = plant.num_positions(), plant.num_velocities()
        if params.filter.n_joints != nv:
            raise ValueError(
                f"the limits have {params.filter.n_joints} joints but the plant has {nv} "
                "velocities; give one limit per velocity"
            )
        if nq != nv:
            raise ValueError(f"the plant has nq = {nq} != nv = {nv}; only revolute/prismatic")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()  # our own, never the diagram's
        self._ee_frame = ee_frame
        self._params = params
        self._nv = nv
        self._q_posture = (
            np.asarray(params.q_posture, dtype=float)
            if params.q_posture is not None
            else plant.GetPositions(self._plant_context).copy()
        )
        if self._q_posture.shape != (nq,):
            raise ValueError(f"q_posture has shape {self._q_posture.shape}, expected ({nq},)")
        self._solver = OsqpSolver()
        if not self._solver.available():
            raise RuntimeError("OSQP is not available in this Drake build")
        self._solver_options = SolverOptions()
        for key, value in params.solver_options.items():
            self._solver_options.SetOption(self._solver.solver_id(), key, value)
        # One program, built once; each period only its cost and box change.
        self._prog = MathematicalProgram()
        self._qdd = self._prog.NewContinuousVariables(nv, "qdd")
        self._cost = self._prog.AddQuadraticCost(
            np.eye(nv), np.zeros(nv), self._qdd, is_convex=True
        ).evaluator()
        self._box = self._prog.AddBoundingBoxConstraint(
            -np.ones(nv), np.ones(nv), self._qdd
        ).evaluator()

        self._state_port = self.DeclareVectorInputPort("state", nq + nv)
        self._pose_port = self.DeclareAbstractInputPort("ee_pose_desired", Value(RigidTransform()))
        self._command_index = self.DeclareDiscreteState(nv)
        self._bounds_index = self.DeclareDiscreteState(2 * nv)
        self._desired_ee_index = self.DeclareDiscreteState(6)
        self._commanded_ee_index = self.DeclareDiscreteState(6)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=params.filter.dt, offset_sec=0.0, update=self._update
        )
        self.DeclareStateOutputPort("acceleration", self._command_index)
        self.DeclareStateOutputPort("bounds", self._bounds_index)
        self.DeclareStateOutputPort("ee_acceleration_desired", self._desired_ee_index)
        self.DeclareStateOutputPort("ee_acceleration_commanded", self._commanded_ee_index)

    @property
    def params(self) -> TaskSpaceQPParams:
        return self._params

    def _desired_pose(self, context) -> RigidTransform:
        if self._pose_port.HasValue(context):
            return self._pose_port.Eval(context)
        if self._params.ee_pose_desired is None:
            raise ValueError(
                "TaskSpaceViabilityQP: connect 'ee_pose_desired' or set params.ee_pose_desired"
            )
        return self._params.ee_pose_desired

    def solve(self, q: np.ndarray, v: np.ndarray, pose_desired: RigidTransform):
        """One control step: returns ``(qdd, lb, ub, vdot_desired, vdot_commanded)``."""
        plant, ctx, frame = self._plant, self._plant_context, self._ee_frame
        p = self._params
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        world = plant.world_frame()
        X_WE = frame.CalcPoseInWorld(ctx)
        J = plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
        )
        bias = plant.CalcBiasSpatialAcceleration(
            ctx, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
        ).get_coeffs()
        # (2.57): log(H^-1 H_d) is a twist in the end-effector frame; rotate it to the world.
        twist_E = se3_log(X_WE.inverse() @ pose_desired)
        R_WE = X_WE.rotation().matrix()
        error_W = np.concatenate([R_WE @ twist_E[:3], R_WE @ twist_E[3:]])
        vdot_desired = p.kp * error_W - p.kd * (J @ v)
        qdd_posture = p.kp * (self._q_posture - q) - p.kd * v

        f = p.filter
        lb, ub = acceleration_bounds(q, v, f.limits, f.dt, f.w_max, f.method, check_condition=False)
        # ||vdot_d - J x - b||^2 + a ||x_p - x||^2 = x'(J'J + a I)x - 2 (J'(vdot_d - b) + a x_p)'x
        n = self._nv
        hessian = 2.0 * (J.T @ J + p.postural_weight * np.eye(n))
        gradient = -2.0 * (J.T @ (vdot_desired - bias) + p.postural_weight * qdd_posture)
        self._cost.UpdateCoefficients(hessian, gradient, 0.0, is_convex=True)
        self._box.set_bounds(lb, ub)
        result = self._solver.Solve(self._prog, None, self._solver_options)
        if not result.is_success():
            raise RuntimeError(
                f"TaskSpaceViabilityQP: {result.get_solver_id().name()} failed with status "
                f"{result.get_solution_result()} at q = {q}"
            )
        # OSQP meets the box only to its tolerance (1e-9 here); the bounds are the guarantee,
        # so the solution is projected onto them (a change of at most that tolerance).
        qdd = np.clip(result.GetSolution(self._qdd), lb, ub)
        return qdd, lb, ub, vdot_desired, J @ qdd + bias

    def _update(self, context, discrete_state) -> None:
        x = self._state_port.Eval(context)
        _check_finite_state("TaskSpaceViabilityQP", x, context.get_time())
        n = self._nv
        qdd, lb, ub, vdot_desired, vdot_commanded = self.solve(
            x[:n], x[n:], self._desired_pose(context)
        )
        discrete_state.get_mutable_vector(self._command_index).SetFromVector(qdd)
        discrete_state.get_mutable_vector(self._bounds_index).SetFromVector(
            np.concatenate([lb, ub])
        )
        discrete_state.get_mutable_vector(self._desired_ee_index).SetFromVector(vdot_desired)
        discrete_state.get_mutable_vector(self._commanded_ee_index).SetFromVector(vdot_commanded)


__all__ = [
    "RigidTransform",
    "RobustViabilityFilter",
    "RotationMatrix",
    "TaskSpaceQPParams",
    "TaskSpaceViabilityQP",
    "ViabilityFilterParams",
    "se3_log",
]
