"""The modelling gap of computed torque held over a servo period, and the w_max it needs.

The filter's guarantee holds on a real plant when its ``w_max`` covers the true disturbance plus
the gap between the acceleration the plant realizes and the one the filter's double integrator
assumes (docs/robot_filter.md, condition 2). With computed torque sampled at the start of each
servo period ``T`` and held, ``tau = M(q_k) a + h(q_k, v_k)`` with ``a = u + w`` (the disturbance
``w`` enters as the force ``M(q_k) w``), the plant realizes, at ``t`` in the period,

    M(q(t)) qdd(t) = M(q_k) a + h(q_k, v_k) - h(q(t), v(t)),

so, to first order in ``t`` (``q(t) = q_k + t v``, ``v(t) = v_k + t a``),

    qdd(t) - a = -t M^{-1} (G a + c),   G = dM/dq[v] + dh/dv,   c = dh/dq v,

the time derivative of the inverse dynamics ``M(q) a + h(q, v)`` along the motion at constant
``a``. Per joint ``i`` the worst command in the box ``|a_j| <= A_j = a_max_j + w_max_j`` gives

    |gap_i| <= T (|(M^{-1} c)_i| + sum_j |(M^{-1} G)_ij| A_j).

:func:`hold_gap_estimate` evaluates that at sampled states of the joint box (``G`` and ``c`` by
central differences of Drake's inverse dynamics, every force element included) and keeps the
largest value per joint. It is an **estimate**, not a certificate: first order in ``T``, and a
state that is not sampled may have a larger gap. It covers the hold only, not a discrete plant's
own time stepping (which applies each new torque one plant step late).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from robust_dexterity.synthesis.torque_bounds import _PlantDynamics, sample_states
from scipy.optimize import minimize


@dataclasses.dataclass(frozen=True)
class HoldGapEstimate:
    """Per-joint estimate of the held-torque gap over a servo period, and where it peaked."""

    gap: np.ndarray  # rad/s^2 per joint: T times the largest gap rate over the samples
    servo_period: float  # s
    command_box: np.ndarray  # A_j = a_max_j + w_max_j, the |a| the rate was maximized over
    samples: int
    worst_states: tuple[tuple[np.ndarray, np.ndarray], ...]  # (q, v) where each joint peaked

    def needed_w_max(self, true_disturbance) -> np.ndarray:
        """The ``w_max`` that covers ``true_disturbance`` (rad/s^2, per joint) plus this gap."""
        return np.asarray(true_disturbance, dtype=float) + self.gap


def gap_rate_matrices(dyn: _PlantDynamics, q, v, epsilon: float = 1e-6):
    """``(M^{-1} G, M^{-1} c)`` at ``(q, v)``: the gap rate is ``-(M^{-1} G a + M^{-1} c)``."""
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    n = q.size
    M, _ = dyn.at(q, v)
    M_up, h_up = dyn.at(q + epsilon * v, v)
    M_down, h_down = dyn.at(q - epsilon * v, v)
    c = (h_up - h_down) / (2.0 * epsilon)
    G = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = epsilon
        h_plus = dyn.bias(q + epsilon * v, v + e)
        h_minus = dyn.bias(q - epsilon * v, v - e)
        G[:, j] = (M_up[:, j] - M_down[:, j] + h_plus - h_minus) / (2.0 * epsilon) - c
    return np.linalg.solve(M, G), np.linalg.solve(M, c)


def hold_gap_estimate(
    plant,
    velocity_indices,
    position_indices,
    q_min,
    q_max,
    v_max,
    a_max,
    w_max,
    servo_period: float,
    *,
    samples: int = 500,
    starts: int = 2,
    seed: int = 0,
    names=None,
) -> HoldGapEstimate:
    """First-order held-torque gap per joint over the box ``q in [q_min, q_max]``,
    ``|v| <= v_max``, commands ``|u + w| <= a_max + w_max`` (module docstring). Each joint's
    ``starts`` worst samples are improved by a bounded local search (L-BFGS-B; 0: none):
    sampling alone finds the worst corners of a 12- to 28-dimensional box late (on the UR5, 200
    samples gave a third of what 500 gave). Other plant joints are held at their default
    positions, at rest. ``names`` only label the errors."""
    if not (np.isfinite(servo_period) and servo_period > 0.0):
        raise ValueError(f"servo_period = {servo_period} s must be positive")
    if samples < 1:
        raise ValueError(f"samples = {samples} must be >= 1")
    if starts < 0:
        raise ValueError(f"starts = {starts} must be >= 0")
    q_min, q_max, v_max, a_max = (np.asarray(x, dtype=float) for x in (q_min, q_max, v_max, a_max))
    n = q_min.size
    w = np.broadcast_to(np.asarray(w_max, dtype=float), (n,))
    labels = list(names) if names is not None else [str(i) for i in range(n)]
    for label, lo, hi, vm, am, wm in zip(labels, q_min, q_max, v_max, a_max, w, strict=True):
        if not (np.isfinite([lo, hi, vm, am, wm]).all() and lo < hi and vm > 0 and am > 0):
            raise ValueError(
                f"joint {label!r}: the gap needs finite limits with q_min < q_max and positive "
                f"v_max, a_max; got q in [{lo}, {hi}], v_max {vm}, a_max {am}, w_max {wm}"
            )
    box = a_max + w
    dyn = _PlantDynamics(plant, velocity_indices, position_indices)
    q, v = sample_states(q_min, q_max, v_max, samples, np.random.default_rng(seed))
    rates = np.empty((samples, n))
    for k, (qk, vk) in enumerate(zip(q, v, strict=True)):
        MG, Mc = gap_rate_matrices(dyn, qk, vk)
        rates[k] = np.abs(Mc) + np.abs(MG) @ box
    best = rates.max(axis=0)
    worst = [(q[k].copy(), v[k].copy()) for k in rates.argmax(axis=0)]
    lower, upper = np.concatenate([q_min, -v_max]), np.concatenate([q_max, v_max])
    for i in range(n):

        def negative_rate(x, i=i):
            MG, Mc = gap_rate_matrices(dyn, x[:n], x[n:])
            return -(abs(Mc[i]) + np.abs(MG[i]) @ box)

        for k in np.argsort(rates[:, i])[samples - min(starts, samples) :]:
            found = minimize(
                negative_rate,
                np.concatenate([q[k], v[k]]),
                method="L-BFGS-B",
                bounds=list(zip(lower, upper, strict=True)),
                options={"maxiter": 30},
            )
            x = np.clip(found.x, lower, upper)
            rate = -negative_rate(x)
            if rate > best[i]:
                best[i], worst[i] = rate, (x[:n].copy(), x[n:].copy())
    return HoldGapEstimate(
        gap=servo_period * best,
        servo_period=float(servo_period),
        command_box=box,
        samples=samples,
        worst_states=tuple(worst),
    )
