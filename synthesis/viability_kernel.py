"""The one-state hot path of :func:`synthesis.viability.acceleration_bounds`, compiled.

A control loop asks for the bounds of one state of n joints every tick. In numpy that is a few
dozen ufunc calls of 2n values each, and at 14 joints their dispatch, not the arithmetic, is the
cost. Here the same formulation is one loop over the 2n sides (upper bounds of ``[q, -q]``, so
the lower bound is the mirrored upper one), compiled by Numba.

Bit for bit the reference: every line repeats the reference's floating-point operations
(``_effective_upper``, the clip, the kernel test of ``_BoundsEvaluator._inside``) with the same
operands in the same order; Numba compiles without fast-math, so nothing is contracted or
reassociated; ``_maximum`` / ``_minimum`` return what numpy's ufuncs return for equal operands
(the second one, which matters for signed zeros) and propagate NaN as they do. The kernel
handles the common case only, every joint inside the kernel and no crossed sides; otherwise it
says so and the caller runs the reference (Alg. 4 and the halfway rule).
tests/synthesis/test_viability_fast_path.py checks the bits on about 20000 states per method.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Row order of the per-side constants (2n columns each), built by ``side_constants``.
BOUND, V_MAX, A_MAX, MINUS_A_MAX, W, BRAKING_DT2, TWO_BRAKING = range(7)
# Order of the scalar constants, built by ``scalar_constants``.
DT, STOP, STEP_END, DT2, TWO_DT, FOUR_DT2, HALF_OVER_DT2, TINY_GAP, TOLERANCE = range(9)

OK, NOT_FINITE, NEEDS_REFERENCE = 0, 1, 2


def side_constants(bound_s, v_max_s, a_max_s, w_s, braking_s, dt: float) -> np.ndarray:
    """The per-side constants, computed by the reference's own expressions."""
    return np.ascontiguousarray(
        np.stack(
            [bound_s, v_max_s, a_max_s, -a_max_s, w_s, braking_s * (dt * dt), 2.0 * braking_s]
        ),
        dtype=float,
    )


def scalar_constants(dt: float, tiny_gap: float, tolerance: float) -> np.ndarray:
    a = dt * dt
    return np.array(
        [dt, -1.0 / dt, 2.0 / dt**2, a, 2.0 * dt, 4.0 * a, 0.5 / a, tiny_gap, tolerance]
    )


@njit(inline="always")
def _maximum(a, b):
    return a if (a > b or a != a) else b  # numpy: NaN wins, b for equal operands


@njit(inline="always")
def _minimum(a, b):
    return a if (a < b or a != a) else b


@njit(inline="always")
def effective_upper_terms(gap, v, braking_dt2, two_braking, scalar):
    """``_effective_upper``'s position and viability bounds of one side at distance ``gap`` from
    its bound, moving towards it at ``v``, with braking ``B`` given as ``B dt^2`` and ``2 B``
    (the velocity bound is the caller's), in the reference's operations and order."""
    stop = v * scalar[STOP]
    end_gap = gap - scalar[DT] * v
    vv = v * v
    at_step_end = end_gap * scalar[STEP_END]
    peak_inside = vv * -0.5 / _maximum(gap, scalar[TINY_GAP])
    position = peak_inside if (v > 0.0 and at_step_end < stop) else at_step_end
    b = v * scalar[TWO_DT] + braking_dt2
    c = vv - two_braking * end_gap
    discriminant = b * b - scalar[FOUR_DT2] * c
    root = (math.sqrt(_maximum(discriminant, 0.0)) - b) * scalar[HALF_OVER_DT2]
    return position, _maximum(stop, root)


@njit(cache=True, nogil=True)
def upper_bounds(q, v, side, scalar, upper):
    """``upper`` (2n) of the stacked sides ``[q, -q]``; returns OK, NOT_FINITE or
    NEEDS_REFERENCE (some joint outside the kernel or the two sides crossed)."""
    n = q.shape[0]
    dt = scalar[DT]
    tolerance = scalar[TOLERANCE]
    for i in range(n):
        if not (math.isfinite(q[i]) and math.isfinite(v[i])):
            return NOT_FINITE
    status = OK
    for s in range(2 * n):
        if s < n:
            q_s, v_s = q[s], v[s]
        else:
            q_s, v_s = -q[s - n], -v[s - n]
        gap = side[BOUND, s] - q_s
        position, viability = effective_upper_terms(
            gap, v_s, side[BRAKING_DT2, s], side[TWO_BRAKING, s], scalar
        )
        # effective = min(min(position, velocity), viability); the command clip
        velocity = (side[V_MAX, s] - v_s) / dt
        effective = _minimum(_minimum(position, velocity), viability)
        upper[s] = _maximum(_minimum(effective - side[W, s], side[A_MAX, s]), side[MINUS_A_MAX, s])
        # _inside: gap >= -tol and v <= min(v_max, sqrt(2 B max(gap + tol, 0))) + tol
        widened_gap = _maximum(gap + tolerance, 0.0)
        speed = _minimum(side[V_MAX, s], math.sqrt(side[TWO_BRAKING, s] * widened_gap))
        if not (gap >= -tolerance and v_s <= speed + tolerance):
            status = NEEDS_REFERENCE
    for i in range(n):
        if -upper[n + i] > upper[i]:  # lb > ub: the halfway rule of the reference
            status = NEEDS_REFERENCE
    return status
