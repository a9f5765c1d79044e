"""The viability filters as Drake systems: ports, the clamp (2.55), the held command, the
task-space QP (2.56), and the single-joint diagram closed loop."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from robust_dexterity.models.single_joint import TIP_FRAME, add_single_joint
from robust_dexterity.synthesis.viability import JointLimits, acceleration_bounds
from robust_dexterity.systems.viability_filter import (
    RobustViabilityFilter,
    TaskSpaceQPParams,
    TaskSpaceViabilityQP,
    ViabilityFilterParams,
    se3_log,
)

LIMITS = JointLimits([-2.0, -1.0, -0.5], [2.0, 1.5, 0.5], [5.0, 3.0, 2.0], [10.0, 20.0, 15.0])
W_MAX = LIMITS.a_max / 4.0
DT = 0.05


def _filter(method="robust"):
    return RobustViabilityFilter(ViabilityFilterParams(LIMITS, DT, W_MAX, method))


def test_ports_and_names():
    f = _filter()
    assert f.GetInputPort("state").size() == 6
    assert f.GetInputPort("desired_acceleration").size() == 3
    assert f.GetOutputPort("acceleration").size() == 3
    assert f.GetOutputPort("bounds").size() == 6


@pytest.mark.parametrize("method", ["naive", "viability", "robust"])
def test_outputs_equal_the_clamp_of_the_desired_acceleration(method):
    f = _filter(method)
    context = f.CreateDefaultContext()
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(LIMITS.q_min, LIMITS.q_max)
        v = rng.uniform(-LIMITS.v_max, LIMITS.v_max)
        desired = rng.uniform(-30.0, 30.0, 3)
        f.GetInputPort("state").FixValue(context, np.concatenate([q, v]))
        f.GetInputPort("desired_acceleration").FixValue(context, desired)
        update = f.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(update)
        lb, ub = acceleration_bounds(q, v, LIMITS, DT, W_MAX, method)
        command = f.GetOutputPort("acceleration").Eval(context)
        np.testing.assert_allclose(command, np.clip(desired, lb, ub), rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            f.GetOutputPort("bounds").Eval(context), np.concatenate([lb, ub]), atol=1e-12
        )
        assert np.all(lb <= command) and np.all(command <= ub)


def test_command_is_held_over_the_control_period():
    """Inside a period the output does not follow the inputs; at the next tick it does."""
    builder = DiagramBuilder()
    f = builder.AddSystem(_filter())
    state = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    builder.Connect(state.get_output_port(), f.GetInputPort("state"))
    builder.ExportInput(f.GetInputPort("desired_acceleration"), "desired")
    builder.ExportOutput(f.GetOutputPort("acceleration"), "acceleration")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.get_input_port(0).FixValue(context, [1.0, 2.0, 3.0])
    simulator.AdvanceTo(0.5 * DT)  # the tick at t = 0 has stored the clamp of (1, 2, 3)
    first = diagram.get_output_port(0).Eval(context).copy()
    np.testing.assert_allclose(first, [1.0, 2.0, 3.0])
    diagram.get_input_port(0).FixValue(context, [-4.0, -5.0, -6.0])
    simulator.AdvanceTo(0.99 * DT)
    np.testing.assert_array_equal(diagram.get_output_port(0).Eval(context), first)
    simulator.AdvanceTo(1.01 * DT)
    np.testing.assert_allclose(diagram.get_output_port(0).Eval(context), [-4.0, -5.0, -6.0])


def test_nan_state_is_a_clear_error():
    f = _filter()
    context = f.CreateDefaultContext()
    f.GetInputPort("state").FixValue(context, [np.nan, 0, 0, 0, 0, 0])
    f.GetInputPort("desired_acceleration").FixValue(context, np.zeros(3))
    with pytest.raises(ValueError, match="'state' input is not finite"):
        f.EvalUniquePeriodicDiscreteUpdate(context)


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="method = 'best'"):
        ViabilityFilterParams(LIMITS, DT, W_MAX, "best")
    with pytest.raises(ValueError, match="dt = 0"):
        ViabilityFilterParams(LIMITS, 0.0, W_MAX)
    with pytest.raises(ValueError, match="discrete-time condition"):
        ViabilityFilterParams(LIMITS, DT, LIMITS.a_max / 2.0)


# ------------------------------------------------------------------------------------------------
# Single-joint closed loop
# ------------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------------
# Task space
# ------------------------------------------------------------------------------------------------


def _one_link_plant():
    plant = MultibodyPlant(0.0)
    add_single_joint(plant)
    plant.Finalize()
    return plant


def _se3_exp(twist):
    """Closed-form exponential of a body twist [omega; v] (independent of se3_log's V^-1)."""
    omega, v = twist[:3], twist[3:]
    theta = np.linalg.norm(omega)
    W = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    R = np.eye(3) + np.sin(theta) / theta * W + (1 - np.cos(theta)) / theta**2 * (W @ W)
    V = (
        np.eye(3)
        + (1 - np.cos(theta)) / theta**2 * W
        + (theta - np.sin(theta)) / theta**3 * (W @ W)
    )
    return R, V @ v


def test_se3_log_inverts_the_exponential():
    rng = np.random.default_rng(0)
    for _ in range(50):
        omega = rng.normal(size=3)
        omega *= rng.uniform(0.01, 3.0) / np.linalg.norm(omega)
        twist = np.concatenate([omega, rng.normal(size=3)])
        R, p = _se3_exp(twist)
        np.testing.assert_allclose(se3_log(RigidTransform(RotationMatrix(R), p)), twist, atol=1e-9)
    pure = RigidTransform([0.3, -0.2, 0.1])
    np.testing.assert_allclose(se3_log(pure), [0, 0, 0, 0.3, -0.2, 0.1], atol=1e-15)


def test_task_space_qp_respects_the_bounds():
    plant = _one_link_plant()
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    target = RigidTransform([0.0, 0.5, 0.0])  # tip is at (0.5, 0, 0); target 90 degrees away
    params = TaskSpaceQPParams(ViabilityFilterParams(limits, 0.01, 2.0), ee_pose_desired=target)
    qp = TaskSpaceViabilityQP(plant, plant.GetFrameByName(TIP_FRAME), params)
    context = qp.CreateDefaultContext()
    for q, v in [(0.0, 0.0), (1.9, 1.5), (-1.0, -3.0), (1.99, 0.0)]:
        qp.GetInputPort("state").FixValue(context, [q, v])
        update = qp.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(update)
        qdd = qp.GetOutputPort("acceleration").Eval(context)
        lb, ub = acceleration_bounds(q, v, limits, 0.01, 2.0)
        assert lb[0] - 1e-12 <= qdd[0] <= ub[0] + 1e-12
        bounds = qp.GetOutputPort("bounds").Eval(context)
        np.testing.assert_allclose(bounds, [lb[0], ub[0]])
    # At rest at q = 0 the target pulls toward +q: the unconstrained optimum is positive.
    qdd, lb, ub, vdot_desired, _ = qp.solve(np.zeros(1), np.zeros(1), target)
    assert qdd[0] > 0.0
    assert vdot_desired[5] == pytest.approx(0.0, abs=1e-12)


def test_task_space_qp_solution_matches_the_closed_form():
    """One joint: the QP min ||e - J x||^2 + a ||x_p - x||^2 on an interval is the clamp of the
    unconstrained minimizer (J'e + a x_p) / (J'J + a)."""
    plant = _one_link_plant()
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    target = RigidTransform(RotationMatrix.MakeZRotation(0.7), [0.1, 0.4, 0.0])
    params = TaskSpaceQPParams(ViabilityFilterParams(limits, 0.01, 1.0), ee_pose_desired=target)
    qp = TaskSpaceViabilityQP(plant, plant.GetFrameByName(TIP_FRAME), params)
    context = plant.CreateDefaultContext()
    for q, v in [(0.3, 0.2), (1.8, 2.0), (-0.5, -1.0)]:
        qdd, lb, ub, vdot_d, _ = qp.solve(np.array([q]), np.array([v]), target)
        plant.SetPositions(context, [q])
        plant.SetVelocities(context, [v])
        from pydrake.multibody.tree import JacobianWrtVariable

        frame = plant.GetFrameByName(TIP_FRAME)
        world = plant.world_frame()
        J = plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
        )
        bias = plant.CalcBiasSpatialAcceleration(
            context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
        ).get_coeffs()
        posture = params.kp * (0.0 - q) - params.kd * v
        a = params.postural_weight
        x_star = (J[:, 0] @ (vdot_d - bias) + a * posture) / (J[:, 0] @ J[:, 0] + a)
        assert qdd[0] == pytest.approx(np.clip(x_star, lb[0], ub[0]), abs=1e-6)


def test_task_space_qp_validation():
    plant = _one_link_plant()
    two = JointLimits([-1, -1], [1, 1], 1, 10)
    with pytest.raises(ValueError, match="2 joints but the plant has 1"):
        TaskSpaceViabilityQP(
            plant,
            plant.GetFrameByName(TIP_FRAME),
            TaskSpaceQPParams(ViabilityFilterParams(two, 0.01)),
        )
    qp = TaskSpaceViabilityQP(
        plant,
        plant.GetFrameByName(TIP_FRAME),
        TaskSpaceQPParams(ViabilityFilterParams(JointLimits(-2, 2, 5, 10), 0.01)),
    )
    context = qp.CreateDefaultContext()
    qp.GetInputPort("state").FixValue(context, [0.0, 0.0])
    with pytest.raises(ValueError, match="connect 'ee_pose_desired'"):
        qp.EvalUniquePeriodicDiscreteUpdate(context)


def test_task_space_qp_solver_failure_is_an_error_with_name_and_status():
    plant = _one_link_plant()
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    params = TaskSpaceQPParams(
        ViabilityFilterParams(limits, 0.01, 1.0),
        ee_pose_desired=RigidTransform([0.0, 0.5, 0.0]),
        solver_options={"max_iter": 1, "eps_abs": 1e-12, "eps_rel": 1e-12, "polishing": 0},
    )
    qp = TaskSpaceViabilityQP(plant, plant.GetFrameByName(TIP_FRAME), params)
    with pytest.raises(RuntimeError, match=r"OSQP failed with status"):
        qp.solve(np.array([0.3]), np.array([1.0]), params.ee_pose_desired)
