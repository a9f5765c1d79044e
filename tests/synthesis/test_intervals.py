"""Interval arithmetic encloses what it claims to, and plant enclosures contain the plant's values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models.pendulums import add_simple_pendulum
from robust_dexterity.synthesis.intervals import (
    Interval,
    PlantIntervalDynamics,
    icos,
    inner_acceleration_bounds_1dof,
    inner_acceleration_scale,
    ipow,
    isin,
    isqrt,
    mp_interval,
)

finite = st.floats(-50.0, 50.0, allow_nan=False)


def _box(a: float, b: float) -> tuple[float, float]:
    return (min(a, b), max(a, b))


@settings(max_examples=300, deadline=None)
@given(finite, finite, finite, finite, st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_arithmetic_encloses_pointwise_results(a, b, c, d, s, t):
    x_lo, x_hi = _box(a, b)
    y_lo, y_hi = _box(c, d)
    # the sampled points, kept inside their boxes despite rounding of the convex combination
    x = min(max(x_lo + s * (x_hi - x_lo), x_lo), x_hi)
    y = min(max(y_lo + t * (y_hi - y_lo), y_lo), y_hi)
    X, Y = Interval(x_lo, x_hi), Interval(y_lo, y_hi)
    for box, value in [
        (X + Y, x + y),
        (X - Y, x - y),
        (X * Y, x * y),
        (X * X, x * x),
        (ipow(X, 2), x**2),
        (ipow(X, 3), x**3),
        (isin(X), math.sin(x)),
        (icos(X), math.cos(x)),
        (3.0 * X - Y * 0.5, 3.0 * x - y * 0.5),
    ]:
        assert box.contains(value), (box, value)
    if y_lo > 0.0:
        assert (X / Y).contains(x / y)
    assert isqrt(Interval(abs(x_lo), abs(x_lo) + abs(x_hi))).contains(
        math.sqrt(abs(x_lo) + s * abs(x_hi))
    )


def test_sin_cos_find_interior_extrema_and_round_outward():
    assert isin(Interval(1.0, 2.0)).hi == 1.0  # pi/2 inside
    assert icos(Interval(3.0, 3.5)).lo == -1.0  # pi inside
    assert isin(Interval(-0.1, 0.1)).hi > math.sin(0.1)  # strictly outward
    wide = isin(Interval(0.0, 7.0))
    assert wide.lo == -1.0 and wide.hi == 1.0


def test_division_by_interval_containing_zero_is_unbounded():
    q = Interval(1.0, 2.0) / Interval(-1.0, 1.0)
    assert q.lo == -np.inf and q.hi == np.inf


def test_bad_interval_is_rejected():
    with pytest.raises(ValueError, match="exceeds upper bound"):
        Interval(1.0, 0.0)


def test_numpy_intervals_agree_with_mpmath_directed_rounding():
    """The numpy enclosure of a pendulum's braking acceleration contains mpmath's (tighter)."""
    from mpmath import iv

    lo, hi = 0.1, 0.35
    ours = (15.0 + 29.43 * isin(Interval(lo, hi))) / 6.0
    theirs = (15.0 + iv.mpf("29.43") * iv.sin(mp_interval(lo, hi))) / 6
    assert ours.lo <= float(theirs.a) and float(theirs.b) <= ours.hi
    assert ours.hi - ours.lo < float(theirs.b - theirs.a) + 1e-12


def test_double_pendulum_enclosures_contain_sampled_plant_values(double_pendulum):
    """Thousands of sampled states inside random boxes: the float plant's M(q) and
    C(q, v) v - tau_g(q) lie inside the interval enclosures of their box."""
    plant, dynamics = double_pendulum
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    num_boxes, per_box = 200, 15
    q_lo = rng.uniform(-1.5, 1.2, (2, num_boxes))
    q_hi = q_lo + rng.uniform(0.0, 0.3, (2, num_boxes))
    v_lo = rng.uniform(-3.0, 2.0, (2, num_boxes))
    v_hi = v_lo + rng.uniform(0.0, 1.0, (2, num_boxes))
    q_box, v_box = Interval(q_lo, q_hi), Interval(v_lo, v_hi)
    mass = dynamics.mass_matrix_enclosure(q_box)
    bias = dynamics.bias_enclosure(q_box, v_box)
    checked = 0
    for k in range(num_boxes):
        for _ in range(per_box):
            q = q_lo[:, k] + rng.uniform(0, 1, 2) * (q_hi[:, k] - q_lo[:, k])
            v = v_lo[:, k] + rng.uniform(0, 1, 2) * (v_hi[:, k] - v_lo[:, k])
            plant.SetPositions(context, q)
            plant.SetVelocities(context, v)
            m_true = plant.CalcMassMatrix(context)
            h_true = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
            assert np.all(mass[:, :, k].contains(m_true, atol=1e-12)), (q, m_true)
            assert np.all(bias[:, k].contains(h_true, atol=1e-12)), (q, v, h_true)
            checked += 1
    assert checked == num_boxes * per_box
    # enclosures are informative, not [-inf, inf]: boxes of width <= 0.3 give widths of O(1)
    assert np.max(mass.width) < 2.0 and np.max(bias.width) < 20.0


def test_point_evaluation_matches_plant(double_pendulum):
    plant, dynamics = double_pendulum
    context = plant.CreateDefaultContext()
    q, v = np.array([0.3, -0.7]), np.array([1.1, -0.4])
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    np.testing.assert_allclose(dynamics.mass_matrix(q), plant.CalcMassMatrix(context), atol=1e-12)
    h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    np.testing.assert_allclose(dynamics.bias(q, v), h, atol=1e-12)


def test_eq_3_12_scale_is_feasible_at_sampled_states(double_pendulum):
    """Every acceleration in [-alpha a, alpha a] needs torques within the effort limits."""
    _plant, dynamics = double_pendulum
    q_box = Interval(np.full((2, 1), -0.6), np.full((2, 1), 0.6))
    v_box = Interval(np.full((2, 1), -2.0), np.full((2, 1), 2.0))
    a = np.array([1.0, 2.0])
    alpha = float(inner_acceleration_scale(dynamics, q_box, v_box, a)[0])
    assert alpha > 0.1
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.6, 0.6, (2, 4000))
    v = rng.uniform(-2.0, 2.0, (2, 4000))
    qdd = rng.choice([-1.0, 1.0], (2, 4000)) * (alpha * a)[:, None]
    tau = np.einsum("ijk,jk->ik", dynamics.mass_matrix(q), qdd) + dynamics.bias(q, v)
    assert np.all(np.abs(tau) <= dynamics.effort_upper[:, None])
    # and it is informative (one box, so wrapping costs a factor ~6): 8x breaks a limit
    tau_more = np.einsum("ijk,jk->ik", dynamics.mass_matrix(q), 8.0 * qdd) + dynamics.bias(q, v)
    assert np.any(np.abs(tau_more) > dynamics.effort_upper[:, None])


def test_pendulum_inner_bounds_match_closed_form():
    plant = MultibodyPlant(0.0)
    add_simple_pendulum(plant, mass=1.5, length=2.0, torque_limit=15.0)
    plant.Finalize()
    dynamics = PlantIntervalDynamics(plant)
    q = Interval(np.array([[0.0, 0.2]]), np.array([[0.1, 0.5]]))
    low, high = inner_acceleration_bounds_1dof(dynamics, q, Interval(np.zeros((1, 2))))
    mgl, ml2 = 1.5 * 9.81 * 2.0, 1.5 * 4.0
    # braking: the weakest deceleration is at the box's smallest angle (gravity helps braking)
    np.testing.assert_allclose(low, -(15.0 + mgl * np.sin([0.0, 0.2])) / ml2, rtol=1e-12)
    np.testing.assert_allclose(high, (15.0 - mgl * np.sin([0.1, 0.5])) / ml2, rtol=1e-12)
    assert np.all(low >= -(15.0 + mgl * np.sin([0.0, 0.2])) / ml2)
