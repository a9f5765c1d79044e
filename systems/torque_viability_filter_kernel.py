"""The bounds and the clamp of one :class:`systems.torque_viability_filter.TorqueViabilityFilter`
tick for an asymmetric or position-dependent certified set, compiled.

In numpy, :func:`synthesis.kernels.torque_aware_bounds` of one state is some hundred ufunc calls
on n-vectors (the authority lookup, two ``upper_bound_terms``, the clips, the set membership),
about 250 us of dispatch per tick for a handful of floating-point operations. Here the same
formulation is one loop over the joints, compiled by Numba, that writes the clamped command and
the bounds straight into the filter's discrete state.

Bit for bit the reference: every line repeats the floating-point operations of
``torque_aware_bounds`` (``_bounds_with_authority``, ``upper_bound_terms`` and
``_effective_upper`` for each side, ``CertifiedInvariantSet.velocity_range`` and ``contains``,
Alg. 4's brake) and of the filter's clamp, with the same operands in the same order, compiled
without fast-math; the scalar constants are :mod:`synthesis.viability_kernel`'s, and so are
``_maximum`` / ``_minimum`` (numpy's ``maximum`` / ``minimum`` / ``clip`` for equal operands and
NaN). The reference validates the authorities every tick (each must be finite and above
``w_max``); :func:`reference_cannot_fail` checks that once for all cells, and the filter takes
this path only then. tests/systems/test_torque_viability_filter.py compares the bits on random
states and whole simulations with the reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from robust_dexterity.synthesis.kernels import CertifiedInvariantSet

# _TINY_GAP: the reference's floor of q_max - q (private there; the kernel must use its value)
from robust_dexterity.synthesis.viability import _TINY_GAP, KERNEL_TOLERANCE
from robust_dexterity.synthesis.viability_kernel import (
    DT,
    DT2,
    TOLERANCE,
    _maximum,
    _minimum,
    effective_upper_terms,
    scalar_constants,
)

# Rows of the per-joint constants (n columns), built by ``pack_constants``.
Q_MIN, Q_MAX, V_MAX, W_MAX = range(4)


def reference_cannot_fail(certified: CertifiedInvariantSet) -> bool:
    """True when no tick of the reference can raise for these constants: ``dt`` finite and
    positive, ``w_max`` finite, ``>= 0`` and below every cell's (finite) authorities."""
    c = certified
    if not (math.isfinite(c.dt) and c.dt > 0.0):
        return False
    w = np.broadcast_to(np.asarray(c.w_max, dtype=float), (c.limits.n_joints,))
    if not (np.all(np.isfinite(w)) and np.all(w >= 0.0)):
        return False
    _, downs, ups = _authority_tables(c)
    return all(
        np.all(np.isfinite(cells)) and np.all(cells > w[i])
        for table in (downs, ups)
        for i, cells in enumerate(table)
    )


def _authority_tables(c: CertifiedInvariantSet):
    """Per joint: the position-cell edges and the down and up authorities of each cell. A
    constant authority is one cell (``CertifiedInvariantSet.authority`` then ignores ``q``)."""
    if c.authority_edges is None:
        lim = c.limits
        edges = [np.array([lim.q_min[i], lim.q_max[i]]) for i in range(lim.n_joints)]
        return (
            edges,
            [c.accel_down[i : i + 1] for i in range(lim.n_joints)],
            [c.accel_up[i : i + 1] for i in range(lim.n_joints)],
        )
    return c.authority_edges, c.down_cells, c.up_cells


def pack_constants(certified: CertifiedInvariantSet):
    """``(joints, edges, edge_counts, down_cells, up_cells, scalar)`` for :func:`clamp_command`:
    the per-joint rows above, the cell tables padded to a common width (``edge_counts`` says how
    many edges each joint has), and the scalar constants of :mod:`synthesis.viability_kernel`."""
    c = certified
    lim = c.limits
    n = lim.n_joints
    joints = np.ascontiguousarray(
        np.stack([lim.q_min, lim.q_max, lim.v_max, np.broadcast_to(c.w_max, (n,))]), dtype=float
    )
    edge_list, down_list, up_list = _authority_tables(c)
    width = max(e.size for e in edge_list)
    edges = np.full((n, width), np.inf)
    down_cells = np.full((n, width - 1), np.nan)
    up_cells = np.full((n, width - 1), np.nan)
    edge_counts = np.empty(n, dtype=np.int64)
    for i in range(n):
        count = edge_list[i].size
        edge_counts[i] = count
        edges[i, :count] = edge_list[i]
        down_cells[i, : count - 1] = down_list[i]
        up_cells[i, : count - 1] = up_list[i]
    scalar = scalar_constants(c.dt, _TINY_GAP, KERNEL_TOLERANCE)
    return joints, edges, edge_counts, down_cells, up_cells, scalar


@njit(inline="always")
def _authority(edges, edge_counts, down_cells, up_cells, i, q):
    """``CertifiedInvariantSet.authority`` of joint ``i`` at the (clipped) position ``q``."""
    count = edge_counts[i]
    cell = np.searchsorted(edges[i, :count], q, side="right") - 1
    cell = min(max(cell, 0), count - 2)
    return down_cells[i, cell], up_cells[i, cell]


@njit(inline="always")
def _upper_terms(gap, v, braking, v_max, w, scalar):
    """``upper_bound_terms`` of one side: the position,
    velocity and viability bounds, each minus the worst disturbance ``w``."""
    position, viability = effective_upper_terms(
        gap, v, braking * scalar[DT2], 2.0 * braking, scalar
    )
    return position - w, (v_max - v) / scalar[DT] - w, viability - w


@njit(cache=True, nogil=True)
def clamp_command(
    x, desired, joints, edges, edge_counts, down_cells, up_cells, scalar, command, bounds
):
    """Writes the bounds ``[lb, ub]`` (2n) of ``torque_aware_bounds`` at ``x = [q, v]`` and the
    command ``min(max(desired, lb), ub)`` (n). ``x`` and ``desired`` must be finite."""
    n = desired.shape[0]
    tolerance = scalar[TOLERANCE]
    outside = False
    for i in range(n):
        q, v = x[i], x[n + i]
        q_min, q_max = joints[Q_MIN, i], joints[Q_MAX, i]
        v_max, w = joints[V_MAX, i], joints[W_MAX, i]
        clipped = _minimum(_maximum(q, q_min), q_max)
        down, up = _authority(edges, edge_counts, down_cells, up_cells, i, clipped)
        # _bounds_with_authority: braking with down towards q_max, with up towards q_min (mirrored)
        above_position, above_velocity, above_viability = _upper_terms(
            q_max - q, v, down - w, v_max, w, scalar
        )
        below_position, below_velocity, below_viability = _upper_terms(
            -q_min - -q, -v, up - w, v_max, w, scalar
        )
        ub = _minimum(_minimum(above_position, above_velocity), _minimum(above_viability, up))
        lb = _maximum(_maximum(-below_position, -below_velocity), _maximum(-below_viability, -down))
        ub = _minimum(_maximum(ub, -down), up)
        lb = _minimum(_maximum(lb, -down), up)
        if lb > ub:
            lb = ub = 0.5 * (lb + ub)
        bounds[i] = lb
        bounds[n + i] = ub
        # contains(q, v, tol=KERNEL_TOLERANCE), through velocity_range at the clipped q
        high = math.sqrt(2.0 * _maximum(down - w, 0.0) * (q_max - clipped))
        low = -math.sqrt(2.0 * _maximum(up - w, 0.0) * (clipped - q_min))
        low = _maximum(low, -v_max)
        high = _minimum(high, v_max)
        if not (
            q >= q_min - tolerance
            and q <= q_max + tolerance
            and v <= high + tolerance
            and v >= low - tolerance
        ):
            outside = True
    if outside:
        # Alg. 4 on every joint: full brake with the authority of the direction of travel.
        for i in range(n):
            q, v = x[i], x[n + i]
            q_min, q_max = joints[Q_MIN, i], joints[Q_MAX, i]
            clipped = _minimum(_maximum(q, q_min), q_max)
            down, up = _authority(edges, edge_counts, down_cells, up_cells, i, clipped)
            moving_up = q > q_max or (q >= q_min and v > 0.0)
            moving_down = q < q_min or (q <= q_max and v < 0.0)
            brake = -down if moving_up else (up if moving_down else 0.0)
            bounds[i] = brake
            bounds[n + i] = brake
    for i in range(n):
        command[i] = _minimum(_maximum(desired[i], bounds[i]), bounds[n + i])
