"""The held-torque gap estimate: its first-order rate against a real simulation of one servo
period, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from robust_dexterity.models import robots
from robust_dexterity.synthesis.modelling_gap import gap_rate_matrices, hold_gap_estimate
from robust_dexterity.synthesis.torque_bounds import _PlantDynamics


def _ur5(time_step=0.0):
    plant = MultibodyPlant(time_step)
    h = robots.add_robot(plant, "ur5", effort_limits=False)
    vi = np.array([j.velocity_start() for j in h.joints])
    qi = np.array([j.position_start() for j in h.joints])
    return plant, h, vi, qi


@pytest.mark.parametrize("seed", range(6))
def test_gap_rate_is_the_first_order_term_of_a_held_torque_period(seed):
    """Hold ``tau = M(q_k) a + h(q_k, v_k)`` for T on the continuous plant: the acceleration
    error at T is ``-T (M^{-1} G a + M^{-1} c)`` up to O(T^2)."""
    plant, _, vi, qi = _ur5()
    rng = np.random.default_rng(seed)
    limits = robots.urdf_limits("ur5")
    q = rng.uniform(-2.0, 2.0, 6)
    v = rng.uniform(-0.8, 0.8, 6) * limits.v_max
    a = rng.uniform(-15.0, 15.0, 6)
    dyn = _PlantDynamics(plant, vi, qi)
    M, bias = dyn.at(q, v)
    MG, Mc = gap_rate_matrices(dyn, q, v)
    predicted_rate = -(MG @ a + Mc)

    context = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(context, M @ a + bias)
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    simulator = Simulator(plant, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-10)
    errors = {}
    for T in (1e-3, 2e-3):
        simulator.AdvanceTo(T)
        qdd = plant.get_generalized_acceleration_output_port().Eval(context)
        errors[T] = qdd - a
    scale = np.abs(predicted_rate).max()
    assert scale > 1.0  # a real effect, not rounding
    for T, error in errors.items():
        # First order: the residual shrinks like T^2 (4x from 1 ms to 2 ms, checked below).
        np.testing.assert_allclose(error, T * predicted_rate, atol=0.05 * T * scale)
    residual = [np.abs(errors[T] - T * predicted_rate).max() for T in (1e-3, 2e-3)]
    assert residual[1] > 2.5 * residual[0]  # second order, not a missed first-order term


def test_estimate_covers_every_sampled_rate_and_scales_with_the_period():
    plant, _, vi, qi = _ur5()
    limits = robots.urdf_limits("ur5")
    a_max, w = np.full(6, 5.0), np.full(6, 1.0)
    args = (plant, vi, qi, limits.q_min, limits.q_max, limits.v_max, a_max, w)
    estimate = hold_gap_estimate(*args, 1e-3, samples=60, starts=1)
    twice = hold_gap_estimate(*args, 2e-3, samples=60, starts=1)
    np.testing.assert_allclose(twice.gap, 2.0 * estimate.gap, rtol=1e-12)
    assert np.all(estimate.gap > 0) and estimate.samples == 60
    np.testing.assert_array_equal(estimate.needed_w_max(w), w + estimate.gap)
    dyn = _PlantDynamics(plant, vi, qi)
    for i, (q, v) in enumerate(estimate.worst_states):  # the reported worst state gives it
        MG, Mc = gap_rate_matrices(dyn, q, v)
        rate = np.abs(Mc) + np.abs(MG) @ (a_max + w)
        assert 1e-3 * rate[i] == pytest.approx(estimate.gap[i], rel=1e-12)


def test_bad_input_names_the_value():
    plant, _, vi, qi = _ur5()
    limits = robots.urdf_limits("ur5")
    args = (plant, vi, qi, limits.q_min, limits.q_max, limits.v_max, np.full(6, 5.0), 1.0)
    with pytest.raises(ValueError, match="servo_period = 0"):
        hold_gap_estimate(*args, 0.0)
    with pytest.raises(ValueError, match="samples = 0"):
        hold_gap_estimate(*args, 1e-3, samples=0)
    with pytest.raises(ValueError, match="starts = -1"):
        hold_gap_estimate(*args, 1e-3, starts=-1)
    bad = (plant, vi, qi, limits.q_max, limits.q_min, limits.v_max, np.full(6, 5.0), 1.0)
    with pytest.raises(ValueError, match=r"joint 'shoulder_pan_joint'.*q_min < q_max"):
        hold_gap_estimate(*bad, 1e-3, names=robots.robot_spec("ur5").joints)
