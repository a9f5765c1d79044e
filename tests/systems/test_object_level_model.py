"""The object-level TemplateSystem: scalar conversion, Drake linearization against the batched
closed form and against central differences of its own dynamics, and a small simulation."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize
from robust_dexterity.models.hand import Q_IC2, XO_EQ, XO_IC2, HandGeometry
from robust_dexterity.synthesis.hand_dynamics import (
    OperatingPoints,
    inverse_kinematics,
    linearize,
    object_acceleration,
)
from robust_dexterity.systems.object_level_model import (
    ObjectLevelModel,
    linearize_object_level_model,
)

X_EQ = np.concatenate([XO_EQ, np.zeros(3)])
CASES = [
    (0.0, XO_EQ, HandGeometry()),
    (0.005, XO_IC2, HandGeometry()),
    (-0.004, np.array([-0.025, 0.05, 0.2]), HandGeometry(gravity_in_plane=9.81)),
]


def _derivatives(system, x, u):
    context = system.CreateDefaultContext()
    context.SetContinuousState(x)
    system.get_u_input_port().FixValue(context, u)
    return system.EvalTimeDerivatives(context).CopyToVector()


def test_scalar_conversion_keeps_the_parameters():
    system = ObjectLevelModel(delta=0.002, x_o_star=XO_IC2, normal_force=1.5)
    ad = system.ToAutoDiffXd()
    assert ad.delta == system.delta
    np.testing.assert_array_equal(ad.tau_star, system.tau_star)
    np.testing.assert_array_equal(ad.x_o_star, system.x_o_star)
    assert system.get_u_input_port().size() == 3
    assert system.get_state_output_port().size() == 6
    assert system.get_input_port(0).get_name() == "u"
    context = system.CreateDefaultContext()
    context.SetContinuousState(np.concatenate([XO_IC2, np.zeros(3)]))
    q = system.get_q_output_port().Eval(context)
    # delta = 2 mm moves contact 2 only: finger 1 keeps IC2's angles, finger 2 follows the contact.
    np.testing.assert_allclose(q[:2], Q_IC2[:2], atol=1e-8)
    np.testing.assert_allclose(q, inverse_kinematics(XO_IC2, 0.002), atol=1e-14)


@pytest.mark.parametrize(("delta", "x_o", "geometry"), CASES)
def test_derivatives_equal_the_closed_form(delta, x_o, geometry):
    system = ObjectLevelModel(delta=delta, x_o_star=x_o, geometry=geometry)
    rng = np.random.default_rng(10)
    for _ in range(3):
        x = np.concatenate(
            [
                x_o + rng.normal(size=3) * [0.002, 0.002, 0.02],
                rng.normal(size=3) * [0.05, 0.05, 0.5],
            ]
        )
        u = rng.normal(size=3) * [0.3, 0.3, 0.005]
        tau = system.tau_star + system.input_map @ u
        expected = object_acceleration(x[:3], x[3:], tau, delta, geometry)
        np.testing.assert_allclose(_derivatives(system, x, u)[3:], expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize(("delta", "x_o", "geometry"), CASES)
def test_drake_linearize_equals_the_batched_linearization(delta, x_o, geometry):
    system = ObjectLevelModel(delta=delta, x_o_star=x_o, geometry=geometry)
    a, b, f0 = linearize_object_level_model(system)
    a_ref, b_ref, v_ref = linearize(OperatingPoints(x_o, system.tau_star, delta), geometry)
    np.testing.assert_allclose(a, a_ref[0], rtol=1e-10, atol=1e-10 * np.abs(a).max())
    np.testing.assert_allclose(b, b_ref[0], rtol=1e-10, atol=1e-10 * np.abs(b).max())
    # V_eq,* of eq. (9) about x_eq: f0 + A x_eq.
    np.testing.assert_allclose(f0 + a @ X_EQ, v_ref[0], atol=1e-9)
    # The same through pydrake's Linearize.
    context = system.CreateDefaultContext()
    context.SetContinuousState(np.concatenate([x_o, np.zeros(3)]))
    system.get_u_input_port().FixValue(context, np.zeros(3))
    linear = Linearize(system, context, equilibrium_check_tolerance=1e-6)
    np.testing.assert_allclose(linear.A(), a, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def test_autodiff_linearization_matches_central_differences_while_moving():
    """Away from rest (velocity terms of eq. 10 active) AutoDiff and central differences agree."""
    system = ObjectLevelModel(delta=0.003, x_o_star=XO_EQ)
    x_star = np.concatenate([XO_EQ + np.array([0.001, -0.002, 0.05]), [0.02, -0.01, 0.4]])
    a, b, _ = linearize_object_level_model(system, x_star[:3], x_star[3:])
    steps = np.array([1e-6, 1e-6, 1e-5, 1e-4, 1e-4, 1e-3])
    a_fd = np.column_stack(
        [
            (
                _derivatives(system, x_star + e, np.zeros(3))
                - _derivatives(system, x_star - e, np.zeros(3))
            )
            / (2 * h)
            for e, h in zip(np.diag(steps), steps, strict=True)
        ]
    )
    b_fd = np.column_stack(
        [
            (_derivatives(system, x_star, e) - _derivatives(system, x_star, -e)) / 2e-3
            for e in np.eye(3) * 1e-3
        ]
    )
    np.testing.assert_allclose(a, a_fd, rtol=1e-5, atol=1e-6 * np.abs(a).max())
    np.testing.assert_allclose(b, b_fd, rtol=1e-7, atol=1e-9 * np.abs(b).max())
    assert np.abs(a[3:, 3:]).max() > 1e-3  # the velocity block is exercised


def test_the_equilibrium_stays_at_rest_in_a_diagram():
    builder = DiagramBuilder()
    model = builder.AddSystem(ObjectLevelModel(delta=0.004, x_o_star=XO_IC2))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(zero.get_output_port(), model.get_u_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = model.GetMyContextFromRoot(simulator.get_mutable_context())
    context.SetContinuousState(np.concatenate([XO_IC2, np.zeros(3)]))
    simulator.AdvanceTo(0.05)
    state = model.get_state_output_port().Eval(context)
    np.testing.assert_allclose(state, np.concatenate([XO_IC2, np.zeros(3)]), atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"delta": 0.01}, "Delta"),
        ({"delta": float("nan")}, "NaN"),
        ({"x_o_star": [0.0, 0.3, 0.0]}, "no grasp"),
        ({"tau_star": [0.0, 1.0]}, "tau_star"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ObjectLevelModel(**kwargs)
