"""The design model of the loop as implemented: law (3) of systems.object_controller, linearized."""

import numpy as np
import pytest
from robust_dexterity.models.hand import XO_EQ, XO_IC2, HandGeometry
from robust_dexterity.synthesis.hand_dynamics import (
    estimated_pose,
    implemented_law_forces,
    inverse_kinematics,
    linearize_implemented,
    object_acceleration,
    object_level_terms,
)
from robust_dexterity.systems.object_controller import ObjectControllerParams, control_law

POINTS = [
    (XO_EQ, 0.0),
    (XO_IC2, 0.004),
    (XO_EQ + np.array([0.008, -0.012, 0.25]), -0.003),
    (XO_EQ + np.array([-0.01, -0.02, -0.3]), 0.005),
]


def _params(gain, x_o_eq, geometry, normal_force=0.2):
    return ObjectControllerParams(
        gain=gain,
        x_o_eq=x_o_eq,
        normal_force=normal_force,
        prefilter=False,
        wrench_feedforward=True,
        rolling_contacts=False,
        geometry=geometry,
    )


def test_law_torques_equal_the_controllers():
    geometry = HandGeometry()
    rng = np.random.default_rng(3)
    for x_o, delta in POINTS:
        q = inverse_kinematics(x_o, delta, geometry)
        # Small enough that the cone QP keeps the nominal squeeze (its constraints inactive).
        wrench = rng.normal(size=3) * [0.03, 0.03, 0.001]
        params = _params(np.zeros((3, 6)), XO_EQ, geometry)
        tau_loop, _, _, lam = control_law(q, np.zeros(4), np.zeros(6), params, None, None, wrench)
        assert lam == pytest.approx(params.nominal_lambda, rel=1e-12)
        tau, _ = implemented_law_forces(q, wrench, 0.2, geometry)
        np.testing.assert_allclose(tau, tau_loop, rtol=1e-12, atol=1e-15)


def _loop_jacobian(x_o, delta, gain, geometry, u_star, x_hat_star, h=1e-6):
    """Central-difference Jacobian of the nonlinear closed chain: true state (x_o, x_o_dot),
    q and q_dot from the grasp closure, tau from control_law, x_o_ddot from eq. (1)."""
    params = _params(gain, x_hat_star, geometry)

    def f(state):
        x, xd = state[:3], state[3:]
        terms = object_level_terms(x, xd, delta, geometry)
        tau = control_law(terms.q, terms.q_dot, np.zeros(6), params, None, None, u_star)[0]
        return np.concatenate([xd, object_acceleration(x, xd, tau, delta, geometry)])

    x0 = np.concatenate([x_o, np.zeros(3)])
    cols = []
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * h))
    return np.array(cols).T, f(x0)


def test_closed_loop_poles_are_those_of_the_nonlinear_loop():
    """A - B L_c of the design model has the eigenvalues of the linearized nonlinear loop (plant
    eq. (1) + control_law), and u* holds the object at rest."""
    gain = np.array(
        [[20.0, 0, 0, 4.0, 0, 0], [0, 20.0, 0, 0, 4.0, 0], [0, 0, 0.05, 0, 0, 0.01]]
    )  # N/m, N s/m, N m/rad, N m s/rad: a stiff PD in each direction
    geometry = HandGeometry()
    for x_o, delta in POINTS:
        a, b, _, u_star = linearize_implemented(x_o, delta, 0.2, geometry)
        q = inverse_kinematics(x_o, delta, geometry)
        x_hat_star = estimated_pose(q, geometry)
        jac, f0 = _loop_jacobian(x_o, delta, gain, geometry, u_star[0], x_hat_star)
        np.testing.assert_allclose(f0, 0.0, atol=1e-9)  # at rest with u*
        design = np.sort_complex(np.linalg.eigvals(a[0] - b[0] @ gain))
        loop = np.sort_complex(np.linalg.eigvals(jac))
        np.testing.assert_allclose(design, loop, rtol=2e-5, atol=2e-5)


def test_the_paper_model_would_fail_the_same_check():
    """The check discriminates: the torques-held model's poles differ from the loop's."""
    from robust_dexterity.synthesis.hand_dynamics import (
        OperatingPoints,
        equilibrium_torques,
        linearize,
    )

    x_o, delta = POINTS[1]
    tau = equilibrium_torques(x_o, delta, 0.2)
    a, _, _ = linearize(OperatingPoints(x_o, tau, delta))
    a_impl, _, _, _ = linearize_implemented(x_o, delta, 0.2)
    assert np.abs(a - a_impl).max() > 1.0


def test_in_plane_gravity_is_rejected():
    # With gravity in the hand plane the loop's cone QP raises the squeeze with the load, a
    # policy this model does not linearize: refused rather than silently wrong.
    with pytest.raises(ValueError, match="gravity_in_plane"):
        linearize_implemented(XO_EQ, 0.0, 0.2, HandGeometry(gravity_in_plane=9.81))


def test_squeeze_outside_the_cone_is_an_error_naming_it():
    with pytest.raises(ValueError, match="friction cone"):
        linearize_implemented(XO_EQ, 0.0, 0.01)  # below the loop's 0.05 N minimum
    with pytest.raises(ValueError, match="normal_force"):
        linearize_implemented(XO_EQ, 0.0, -0.2)
