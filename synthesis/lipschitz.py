r"""Lipschitz constants of xi -> A(xi), B(xi) over Xi, and Lemma 1 of the paper.

Lemma 1: the scenario constraints (17)-(19) are Lipschitz in xi, uniformly over |P|, |Y| <= mu, with

    L = 2 mu (L_A + L_B) max(1, |sin theta| + |cos theta|)          (``lemma1_lipschitz``)

(the appendix gives L_1 = 2 mu (L_A + L_B) for (17), L_2 = mu (L_A + L_B) for (18) and
L_3 = 2 mu (L_A + L_B)(|sin theta| + |cos theta|) for (19); L is their maximum).

Method for L_A, L_B (sampled Jacobian norms with a safety factor)
-----------------------------------------------------------------
xi is parameterized as the sampler draws it (``synthesis.scenarios``): xi = (x, y, theta, delta, f_n)
(object pose, contact offset, squeeze normal force; q* and tau* are functions of these). At each of
``n`` sampled points of Xi the partial derivatives D_k = dA/dxi_k are taken by central differences
of the batched closed-form ``linearize`` (step 1e-6 of each coordinate's range), and

    |A(xi_1) - A(xi_2)| <= sup_xi sqrt(sum_k |D_k(xi)|_2^2) |xi_1 - xi_2|_2

(mean-value theorem along a segment inside Xi, then Cauchy-Schwarz over the coordinates). The sampled
maximum of the right-hand factor times ``SAFETY_FACTOR`` is reported. It is an estimate, not a
certificate: a sampled maximum can miss the true supremum (the factor covers the observed growth
of the maximum from 10^3 to 10^4 samples, documented in docs/hand.md), and Xi is not convex, so
segments may leave it. Units: "SI" (m, rad, N; u in N, N, N m) or "paper" (mm for lengths and
delta, rad, N; the moment input in N mm, the state's translations in mm), which rescales
A -> T A T^-1, B -> T B S^-1 and xi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from robust_dexterity.models.checks import check_finite, check_positive, check_range
from robust_dexterity.models.hand import HandGeometry
from robust_dexterity.synthesis.grasp import DELTA_RANGE
from robust_dexterity.synthesis.hand_dynamics import (
    DEFAULT_GEOMETRY,
    OperatingPoints,
    equilibrium_torques,
    linearize,
)
from robust_dexterity.synthesis.scenarios import (
    NORMAL_FORCE_RANGE,
    PAPER_INPUT_SCALE,
    PAPER_STATE_SCALE,
    POSE_BOX,
    sample_scenarios,
)

SAFETY_FACTOR = 1.5
PAPER_L_XI = (7.4713, 8.0188, 2.7833)  # Sec. IV-C, L_xi1, L_xi2, L_xi3
XI_NAMES = ("x", "y", "theta", "delta", "f_n")
UNITS = ("SI", "paper")


def lemma1_lipschitz(L_A: float, L_B: float, mu: float, theta: float) -> float:
    """L = 2 mu (L_A + L_B) max(1, |sin theta| + |cos theta|) (Lemma 1; theta in rad)."""
    check_positive("L_A", L_A, allow_zero=True)  # Lipschitz constants
    check_positive("L_B", L_B, allow_zero=True)
    check_positive("mu", mu)  # the bound |P|, |Y| <= mu of eq. 27
    check_finite("theta", theta, "rad")
    return 2.0 * mu * (L_A + L_B) * max(1.0, abs(math.sin(theta)) + abs(math.cos(theta)))


def lemma1_constraint_constants(L_A: float, L_B: float, mu: float, theta: float):
    """(L_1, L_2, L_3) of the appendix for constraints (17), (18), (19)."""
    base = lemma1_lipschitz(L_A, L_B, mu, 0.0) / 2.0  # mu (L_A + L_B)
    return 2.0 * base, base, 2.0 * base * (abs(math.sin(theta)) + abs(math.cos(theta)))


@dataclass(frozen=True)
class LipschitzEstimate:
    L_A: float  # of xi -> A_* (6-state design model)
    L_A_tilde: float  # of xi -> [[A_*, V], [0, 0]] (eq. 14)
    L_B: float
    units: str
    n_samples: int
    safety_factor: float
    max_partials_A: dict  # per-coordinate sampled max |dA/dxi_k|_2 (no safety factor)
    max_partials_B: dict


def _scales(units: str):
    if units not in UNITS:
        raise ValueError(f"units={units!r}; valid: {UNITS}")
    if units == "SI":
        return np.ones(6), np.ones(3), np.ones(5)
    xi = np.array([1e3, 1e3, 1.0, 1e3, 1.0])  # (x mm, y mm, theta rad, delta mm, f_n N)
    return PAPER_STATE_SCALE, PAPER_INPUT_SCALE, xi


def _models(xi: np.ndarray, geometry: HandGeometry):
    x_o, delta, f_n = xi[:, :3], xi[:, 3], xi[:, 4]
    tau = equilibrium_torques(x_o, delta, f_n, geometry)
    return linearize(OperatingPoints(x_o, tau, delta), geometry)


def estimate_lipschitz(
    n: int = 2000,
    seed: int = 0,
    units: str = "paper",
    geometry: HandGeometry = DEFAULT_GEOMETRY,
    *,
    safety_factor: float = SAFETY_FACTOR,
) -> LipschitzEstimate:
    """Sampled-Jacobian estimate of L_A, L_A_tilde and L_B over Xi (see the module docstring)."""
    state_scale, input_scale, xi_scale = _scales(units)
    check_range("safety_factor", safety_factor, 1.0, math.inf)
    # The constants are of the paper's torques-held model (Theorem 2's setting; the squeeze range is
    # that model's): the Xi points are drawn with its squeeze.
    batch = sample_scenarios("xi", n, seed, geometry, design_model="paper")
    xi = np.column_stack([batch.x_o, batch.delta, batch.normal_force])
    ranges = np.array(
        [
            *(POSE_BOX[1] - POSE_BOX[0]),
            DELTA_RANGE[1] - DELTA_RANGE[0],
            NORMAL_FORCE_RANGE[1] - NORMAL_FORCE_RANGE[0],
        ]
    )
    steps = 1e-6 * ranges
    # Central differences; delta stays inside Delta by stepping inwards at its bounds.
    partial_a, partial_at, partial_b = [], [], []
    for k in range(5):
        plus, minus = xi.copy(), xi.copy()
        plus[:, k] += steps[k]
        minus[:, k] -= steps[k]
        if k == 3:
            plus[:, 3] = np.minimum(plus[:, 3], DELTA_RANGE[1])
            minus[:, 3] = np.maximum(minus[:, 3], DELTA_RANGE[0])
        width = (plus[:, k] - minus[:, k])[:, None, None]
        a_p, b_p, v_p = _models(plus, geometry)
        a_m, b_m, v_m = _models(minus, geometry)
        t, s, xs = state_scale, input_scale, xi_scale[k]
        d_a = (a_p - a_m) / width * (t[:, None] / t[None, :]) / xs
        d_v = (v_p - v_m) / width[..., 0] * t / xs
        d_b = (b_p - b_m) / width * (t[:, None] / s[None, :]) / xs
        d_at = np.zeros((n, 7, 7))
        d_at[:, :6, :6], d_at[:, :6, 6] = d_a, d_v
        partial_a.append(np.linalg.norm(d_a, ord=2, axis=(1, 2)))
        partial_at.append(np.linalg.norm(d_at, ord=2, axis=(1, 2)))
        partial_b.append(np.linalg.norm(d_b, ord=2, axis=(1, 2)))
    partial_a, partial_at, partial_b = map(np.array, (partial_a, partial_at, partial_b))

    def bound(partials):
        return float(safety_factor * np.sqrt((partials**2).sum(axis=0)).max())

    return LipschitzEstimate(
        L_A=bound(partial_a),
        L_A_tilde=bound(partial_at),
        L_B=bound(partial_b),
        units=units,
        n_samples=n,
        safety_factor=safety_factor,
        max_partials_A=dict(zip(XI_NAMES, partial_a.max(axis=1).tolist(), strict=True)),
        max_partials_B=dict(zip(XI_NAMES, partial_b.max(axis=1).tolist(), strict=True)),
    )
