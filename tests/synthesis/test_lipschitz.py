"""Lemma 1 and the sampled Lipschitz constants of xi -> A(xi), B(xi)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robust_dexterity.synthesis.lipschitz import (
    estimate_lipschitz,
    lemma1_constraint_constants,
    lemma1_lipschitz,
)
from robust_dexterity.synthesis.scenarios import NORMAL_FORCE_RANGE, sample_scenarios


def test_lemma1_formula():
    theta = math.radians(30.0)
    assert lemma1_lipschitz(1.0, 2.0, 0.5, theta) == pytest.approx(3.0 * (0.5 + math.sqrt(3) / 2))
    assert lemma1_lipschitz(1.0, 2.0, 0.5, 0.0) == pytest.approx(3.0)
    l1, l2, l3 = lemma1_constraint_constants(1.0, 2.0, 0.5, theta)
    assert (l1, l2) == pytest.approx((3.0, 1.5))
    assert max(l1, l2, l3) == pytest.approx(lemma1_lipschitz(1.0, 2.0, 0.5, theta))


@pytest.mark.parametrize(
    ("args", "match"),
    [((-1, 1, 1, 0), "L_A"), ((1, 1, 0, 0), "mu"), ((1, float("nan"), 1, 0), "L_B")],
)
def test_lemma1_rejects_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        lemma1_lipschitz(*args)


def _constraints(a, b, p, y, theta, alpha=0.5, r=7.0):
    x = a @ p - b @ y
    f1 = x + x.T + 2 * alpha * p
    f2 = np.block([[-r * p, x], [x.T, -r * p]])
    s, c = math.sin(theta), math.cos(theta)
    f3 = np.block([[s * (x + x.T), c * (x - x.T)], [c * (x.T - x), s * (x + x.T)]])
    return f1, f2, f3


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mu=st.floats(0.1, 10.0), theta=st.floats(-3.1, 3.1))
def test_lemma1_bounds_the_constraint_variation(seed, mu, theta):
    """|f_i(xi_1) - f_i(xi_2)| <= L_i |xi_1 - xi_2| with L_A, L_B replaced by |dA|, |dB|."""
    rng = np.random.default_rng(seed)
    a1, a2 = rng.normal(size=(2, 6, 6))
    b1, b2 = rng.normal(size=(2, 6, 3))
    p = rng.normal(size=(6, 6))
    p = p @ p.T
    p *= mu / np.linalg.norm(p, 2)
    y = rng.normal(size=(3, 6))
    y *= mu / np.linalg.norm(y, 2)
    d_a, d_b = np.linalg.norm(a1 - a2, 2), np.linalg.norm(b1 - b2, 2)
    bounds = lemma1_constraint_constants(d_a, d_b, mu, theta)
    for f_1, f_2, bound in zip(
        _constraints(a1, b1, p, y, theta=theta),
        _constraints(a2, b2, p, y, theta=theta),
        bounds,
        strict=True,
    ):
        assert np.linalg.norm(f_1 - f_2, 2) <= bound * (1 + 1e-12) + 1e-12
    assert max(bounds) <= lemma1_lipschitz(d_a, d_b, mu, theta) * (1 + 1e-12)


@pytest.fixture(scope="module")
def estimate():
    return estimate_lipschitz(n=600, seed=1, units="SI")


def test_estimated_constants_bound_nearby_pairs(estimate):
    """Pairs of Xi samples a small step apart obey |A1 - A2| <= L_A |xi1 - xi2| (SI units)."""
    from robust_dexterity.synthesis.hand_dynamics import (
        OperatingPoints,
        equilibrium_torques,
        linearize,
    )

    batch = sample_scenarios("xi", 2000, seed=11, design_model="paper")
    rng = np.random.default_rng(12)
    xi = np.column_stack([batch.x_o, batch.delta, batch.normal_force])
    # The squeeze step is 1/75 of its range (2e-2 N for the earlier (0.5, 2) N range).
    f_n_step = (NORMAL_FORCE_RANGE[1] - NORMAL_FORCE_RANGE[0]) / 75.0
    step = rng.normal(size=xi.shape) * [2e-4, 2e-4, 5e-3, 1e-4, f_n_step]
    other = xi + step
    other[:, 3] = np.clip(other[:, 3], -0.004, 0.005)
    tau = equilibrium_torques(other[:, :3], other[:, 3], other[:, 4])
    a2, b2, _ = linearize(OperatingPoints(other[:, :3], tau, other[:, 3]))
    distance = np.linalg.norm(other - xi, axis=1)
    assert (np.linalg.norm(a2 - batch.A, 2, axis=(1, 2)) <= estimate.L_A * distance).all()
    assert (np.linalg.norm(b2 - batch.B, 2, axis=(1, 2)) <= estimate.L_B * distance).all()


def test_estimate_fields(estimate):
    assert estimate.L_A_tilde >= estimate.L_A > 0 and estimate.L_B > 0
    assert estimate.max_partials_B["f_n"] == 0.0  # B does not depend on the squeeze
    assert estimate.max_partials_A["f_n"] > 0.0  # A does (tau* enters A)
    with pytest.raises(ValueError, match="units"):
        estimate_lipschitz(n=10, units="cgs")
