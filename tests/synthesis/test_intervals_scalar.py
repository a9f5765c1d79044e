"""The one-box ScalarInterval path against the vectorized Interval it mirrors: thousands of random
boxes give the same bounds (IEEE ``+ - * /`` bit for bit; libm functions within their two-ulp
widening, bit for bit where numpy rounds as the C library does, which numpy 2's own SIMD loops on
AVX-512 CPUs do not) and enclose point values."""

from __future__ import annotations

import math

import numpy as np
import pydrake.symbolic as sym
import pytest
from robust_dexterity.synthesis import kernels as K
from robust_dexterity.synthesis.intervals import (
    INTERVAL_OPS,
    NUMERIC_OPS,
    SCALAR_INTERVAL_OPS,
    ExpressionCompiler,
    Interval,
    ScalarInterval,
    iabs,
    icos,
    iexp,
    ilog,
    inner_acceleration_bounds_1dof,
    ipow,
    isin,
    isqrt,
    scalar_inner_acceleration_bounds_1dof,
)

NUM_BOXES = 3000
LIBM_ULPS = 2  # the widening synthesis.intervals applies to libm results


def _random_boxes(rng, count: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of all kinds: wide and narrow, some of zero width, some with a bound at 0."""
    lo = rng.uniform(-scale, scale, count)
    hi = lo + rng.choice([0.0, 1e-9, 0.1, 1.0, 3.0, 8.0], count) * rng.uniform(0.0, 1.0, count)
    touching = rng.random(count) < 0.1
    lo[touching] = 0.0
    hi[touching] = np.abs(hi[touching])
    return lo, hi


def _scalars(lo: np.ndarray, hi: np.ndarray) -> list[ScalarInterval]:
    return [ScalarInterval(a, b) for a, b in zip(lo.tolist(), hi.tolist(), strict=True)]


def _bounds(values: list[ScalarInterval]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([x.lo for x in values]), np.array([x.hi for x in values])


def _outward(x: np.ndarray, ulps: int) -> tuple[np.ndarray, np.ndarray]:
    down, up = x, x
    for _ in range(ulps):
        down, up = np.nextafter(down, -np.inf), np.nextafter(up, np.inf)
    return down, up


def _assert_matches(scalar: list[ScalarInterval], vector: Interval, ulps: int = 0) -> None:
    """Each scalar bound equals the vectorized one, or lies within ``ulps`` of it."""
    lo, hi = _bounds(scalar)
    for ours, theirs in ((lo, vector.lo), (hi, vector.hi)):
        down, up = _outward(theirs, ulps)
        assert np.all((down <= ours) & (ours <= up)), np.flatnonzero(
            ~((down <= ours) & (ours <= up))
        )


def _points(rng, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    # kept inside the box despite the rounding of the convex combination
    return np.clip(lo + rng.uniform(0.0, 1.0, lo.shape) * (hi - lo), lo, hi)


def _assert_encloses(scalar: list[ScalarInterval], values) -> None:
    for box, value in zip(scalar, values, strict=True):
        assert box.contains(value), (box, value)


def test_arithmetic_matches_interval_bit_for_bit():
    rng = np.random.default_rng(11)
    x_lo, x_hi = _random_boxes(rng, NUM_BOXES, 20.0)
    y_lo, y_hi = _random_boxes(rng, NUM_BOXES, 20.0)
    xs, ys = _scalars(x_lo, x_hi), _scalars(y_lo, y_hi)
    X, Y = Interval(x_lo, x_hi), Interval(y_lo, y_hi)
    x, y = _points(rng, x_lo, x_hi), _points(rng, y_lo, y_hi)
    constant = 29.43
    cases = [
        ([a + b for a, b in zip(xs, ys, strict=True)], X + Y, x + y),
        ([a - b for a, b in zip(xs, ys, strict=True)], X - Y, x - y),
        ([a * b for a, b in zip(xs, ys, strict=True)], X * Y, x * y),
        ([a * a for a in xs], X * X, x * x),
        ([-a for a in xs], -X, -x),
        ([constant * a for a in xs], constant * X, constant * x),
        ([constant - a for a in xs], constant - X, constant - x),
        ([a.abs() for a in xs], iabs(X), np.abs(x)),
    ]
    # 1 / 0 at a point of a box touching 0; 1 / (tiny cube) overflows to the outward bound inf
    with np.errstate(divide="ignore", over="ignore"):
        cases += [
            ([a / b for a, b in zip(xs, ys, strict=True)], X / Y, x / y),
            ([constant / a for a in xs], constant / X, constant / x),
            ([a.reciprocal() for a in xs], X.reciprocal(), 1.0 / x),
        ]
        # Powers by products or the reciprocal (|n| = 3 goes through libm's pow: below).
        for n in (-2, -1, 0, 1, 2):
            cases.append(([a**n for a in xs], ipow(X, n), x.astype(float) ** n))
    for scalar, vector, values in cases:
        _assert_matches(scalar, vector)
        finite = np.isfinite(values)
        _assert_encloses(
            [s for s, keep in zip(scalar, finite, strict=True) if keep], values[finite]
        )


def test_libm_functions_match_interval_within_their_widening():
    rng = np.random.default_rng(12)
    x_lo, x_hi = _random_boxes(rng, NUM_BOXES, 12.0)
    xs, X = _scalars(x_lo, x_hi), Interval(x_lo, x_hi)
    x = _points(rng, x_lo, x_hi)
    far_lo, far_hi = _random_boxes(rng, NUM_BOXES, 1e4)  # sin/cos far from 0 (mod 2 pi)
    fars, FAR = _scalars(far_lo, far_hi), Interval(far_lo, far_hi)
    far = _points(rng, far_lo, far_hi)
    pos_lo, pos_hi = np.abs(x_lo) + 1e-3, np.abs(x_lo) + 1e-3 + (x_hi - x_lo)
    positive, POS = _scalars(pos_lo, pos_hi), Interval(pos_lo, pos_hi)
    p = _points(rng, pos_lo, pos_hi)
    cases = [
        ([a.sin() for a in xs], isin(X), np.sin(x)),
        ([a.cos() for a in xs], icos(X), np.cos(x)),
        ([a.sin() for a in fars], isin(FAR), np.sin(far)),
        ([a.cos() for a in fars], icos(FAR), np.cos(far)),
        ([a.sqrt() for a in positive], isqrt(POS), np.sqrt(p)),
        ([a.exp() for a in xs], iexp(X), np.exp(x)),
        ([a.log() for a in positive], ilog(POS), np.log(p)),
        ([a**3 for a in xs], ipow(X, 3), x**3),
        ([a**-3 for a in positive], ipow(POS, -3), p**-3.0),
        ([a**0.5 for a in positive], ipow(POS, 0.5), np.sqrt(p)),
    ]
    for scalar, vector, values in cases:
        _assert_matches(scalar, vector, ulps=LIBM_ULPS)
        _assert_encloses(scalar, values)
    # A real power is exp(p log x): where numpy's exp and log round otherwise than libm's (its own
    # SIMD loops on AVX-512 CPUs, one ulp apart), log's ulp moves exp's argument, which moves the
    # result by |p log x| ulps, on top of both widenings.
    scalar = [a**1.5 for a in positive]
    ulps = 2 * LIBM_ULPS + math.ceil(1.5 * np.abs(np.log(pos_hi)).max())
    _assert_matches(scalar, ipow(POS, 1.5), ulps=ulps)
    _assert_encloses(scalar, p**1.5)
    # math's libm agrees with numpy's here, so the scalar path reproduces today's numbers exactly
    if np.array_equal(np.sin(x), [math.sin(t) for t in x.tolist()]):
        _assert_matches([a.sin() for a in xs], isin(X))


def test_compiled_expressions_evaluate_alike_on_both_interval_types():
    """Every operation the expression compiler emits, through the ops tables."""
    x, y = sym.Variable("x"), sym.Variable("y")
    expression = (
        sym.sin(x) * sym.cos(y)
        + sym.sqrt(x * x + 1) / sym.exp(y)
        + sym.log(2 + sym.abs(x))
        + sym.pow(x, 3)
        + sym.pow(y * y + 1, 0.5)
        - 3 * y / (x * x + 2)
    )
    fn = ExpressionCompiler([x, y]).compile([expression])
    rng = np.random.default_rng(15)
    lo = rng.uniform(-3.0, 3.0, (2, NUM_BOXES))
    hi = lo + rng.uniform(0.0, 0.5, (2, NUM_BOXES))
    (vector,) = fn([Interval(lo[0], hi[0]), Interval(lo[1], hi[1])], INTERVAL_OPS)
    scalar = [
        fn([ScalarInterval(a, b), ScalarInterval(c, d)], SCALAR_INTERVAL_OPS)[0]
        for a, b, c, d in zip(lo[0], hi[0], lo[1], hi[1], strict=True)
    ]
    s_lo, s_hi = _bounds(scalar)
    np.testing.assert_allclose(s_lo, vector.lo, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(s_hi, vector.hi, rtol=1e-13, atol=1e-13)
    (values,) = fn(list(_points(rng, lo, hi)), NUMERIC_OPS)
    _assert_encloses(scalar, values)


def test_plant_enclosures_match_the_vectorized_ones(double_pendulum):
    """On a thousand random boxes, the one-box enclosures of M(q) and h(q, v) equal the batched
    ones (up to libm differences) and contain the plant's values at sampled states."""
    plant, dynamics = double_pendulum
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(13)
    num_boxes = 1000
    q_lo = rng.uniform(-3.0, 3.0, (2, num_boxes))
    q_hi = q_lo + rng.uniform(0.0, 0.5, (2, num_boxes))
    v_lo = rng.uniform(-3.0, 3.0, (2, num_boxes))
    v_hi = v_lo + rng.uniform(0.0, 1.0, (2, num_boxes))
    mass = dynamics.mass_matrix_enclosure(Interval(q_lo, q_hi))
    bias = dynamics.bias_enclosure(Interval(q_lo, q_hi), Interval(v_lo, v_hi))
    for k in range(num_boxes):
        q_box = _scalars(q_lo[:, k], q_hi[:, k])
        v_box = _scalars(v_lo[:, k], v_hi[:, k])
        scalar_mass = dynamics.scalar_mass_matrix_enclosure(q_box)
        scalar_bias = dynamics.scalar_bias_enclosure(q_box, v_box)
        for ours, theirs in ((scalar_mass, mass[:, :, k]), (scalar_bias, bias[:, k])):
            lo, hi = _bounds(ours)
            np.testing.assert_allclose(lo, theirs.lo.ravel(), rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(hi, theirs.hi.ravel(), rtol=1e-13, atol=1e-13)
        q = _points(rng, q_lo[:, k], q_hi[:, k])
        v = _points(rng, v_lo[:, k], v_hi[:, k])
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        m_true = plant.CalcMassMatrix(context).ravel()
        h_true = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
        for box, value in zip(scalar_mass + scalar_bias, [*m_true, *h_true], strict=True):
            assert box.contains(value, atol=1e-12), (q, v, box, value)


def test_pendulum_bounds_match_the_vectorized_ones():
    params = K.PendulumParameters(length=K.FITTED_LENGTH)
    dynamics = K.pendulum_dynamics(params)
    rng = np.random.default_rng(14)
    q_lo = rng.uniform(params.q_min, params.q_max, NUM_BOXES)
    q_hi = np.minimum(q_lo + rng.uniform(0.0, 0.3, NUM_BOXES), params.q_max)
    v_lo = rng.uniform(0.0, params.v_max, NUM_BOXES)
    v_hi = v_lo + rng.choice([0.0, 0.5], NUM_BOXES)
    low, high = inner_acceleration_bounds_1dof(
        dynamics, Interval(q_lo[None], q_hi[None]), Interval(v_lo[None], v_hi[None])
    )
    scalar = np.array(
        [
            scalar_inner_acceleration_bounds_1dof(
                dynamics, ScalarInterval(a, b), ScalarInterval(c, d)
            )
            for a, b, c, d in zip(q_lo, q_hi, v_lo, v_hi, strict=True)
        ]
    )
    np.testing.assert_allclose(scalar[:, 0], low, rtol=1e-13)
    np.testing.assert_allclose(scalar[:, 1], high, rtol=1e-13)
    # every state of the box can accelerate within [low, high] with torques in the limits
    q = _points(rng, q_lo, q_hi)
    gravity = params.gravity_torque * np.sin(q)
    assert np.all(scalar[:, 0] >= (-params.torque_limit - gravity) / params.inertia)
    assert np.all(scalar[:, 1] <= (params.torque_limit - gravity) / params.inertia)


def _vectorized_braking_bound(dynamics, qa, qb, va, vb) -> float:
    low, _ = inner_acceleration_bounds_1dof(
        dynamics, Interval([[qa]], [[qb]]), Interval([[va]], [[vb]])
    )
    return float(low[0])


@pytest.mark.parametrize("fraction", [1 / 50, 1 / 200])
def test_bravo_boxes_are_those_of_the_vectorized_engine(monkeypatch, fraction):
    params = K.PendulumParameters(length=K.FITTED_LENGTH)
    dynamics = K.pendulum_dynamics(params)
    scalar = K.extended_bravo(params, fraction, dynamics=dynamics)
    monkeypatch.setattr(K, "_braking_bound", _vectorized_braking_bound)
    vector = K.extended_bravo(params, fraction, dynamics=dynamics)
    assert len(scalar.boxes) == len(vector.boxes)
    assert scalar.regions_analyzed == vector.regions_analyzed
    coordinates = [
        [[b.q_min, b.q_max, b.v_min, b.v_max] for b in r.boxes] for r in (scalar, vector)
    ]
    np.testing.assert_allclose(*coordinates, rtol=0.0, atol=1e-12)


def test_scalar_interval_edge_cases():
    with pytest.raises(ValueError, match="exceeds upper bound"):
        ScalarInterval(1.0, 0.0)
    whole = ScalarInterval(1.0, 2.0) / ScalarInterval(-1.0, 1.0)
    assert (whole.lo, whole.hi) == (-math.inf, math.inf)
    period = ScalarInterval(0.0, 7.0).sin()
    assert (period.lo, period.hi) == (-1.0, 1.0)
    assert ScalarInterval(1.0, 2.0).sin().hi == 1.0  # pi/2 inside
    assert ScalarInterval(-0.1, 0.1).sin().hi > math.sin(0.1)  # strictly outward
    assert ScalarInterval(700.0, 800.0).exp().hi == math.inf  # overflow is an outward bound
    assert (ScalarInterval(1e200, 1e201) ** 3).hi == math.inf
    scaled = np.float64(2.0) * ScalarInterval(1.0, 2.0)  # numpy scalars defer to us
    assert isinstance(scaled, ScalarInterval) and scaled.contains(4.0)
    with pytest.raises(ValueError, match="below 0"):
        ScalarInterval(-1.0, 1.0).sqrt()
    with pytest.raises(RuntimeError, match="disjoint"):
        ScalarInterval(0.0, 1.0).intersect(ScalarInterval(2.0, 3.0))
