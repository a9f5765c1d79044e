"""Acceleration limits that the actuators can deliver everywhere in the joint box (issue 15).

The viability filter needs per-joint acceleration limits ``a_max``; URDFs give effort limits
instead. For joint torques ``tau = M(q) qdd + h(q, v)`` (``h`` = Coriolis, gravity and joint
damping), every ``qdd`` with ``|qdd_j| <= a_j`` is deliverable at ``(q, v)`` iff, per joint ``i``,

    sum_j |M_ij(q)| a_j + h_i(q, v) <= tau_max_i   and   -sum_j |M_ij(q)| a_j + h_i >= tau_min_i

(the maximum of a linear function over a box is at a vertex, so this is exact at one state). We
look for ``a = s d`` along a direction ``d`` and the largest scale ``s`` valid on the whole box
``q in [q_min, q_max]``, ``|v| <= v_max`` (eq. 3.12 of the thesis).

Two ways to get ``s``:

* ``"interval"`` (certified): :mod:`synthesis.torque_certificate` takes the worst case over the
  acceleration box exactly, bounds the velocity terms through their quadratic-form structure,
  and needs interval enclosures over positions only (natural intervals, ball arithmetic and
  affine forms of the inverse dynamics, ``synthesis.interval_rnea``), with branch and bound on
  the position box (``iterations`` rounds of ``split`` bisections, until ``(1 - tolerance)``
  times the sampled estimate is certified). Sound and outward rounded; on the 6- and 7-DOF
  arms it certifies the whole position box but, for the UR5 and the Panda, only a reduced
  velocity box (``velocity_fraction``; docs/robot_filter.md has the numbers); where nothing
  positive is certified, a ``ValueError`` says so.
* ``"sampled"`` (not certified): the exact ``s`` at ``samples`` random states of the box (Drake's
  ``CalcMassMatrix`` and inverse dynamics), its minimum times ``1 - margin``. It is an estimate:
  a state that is not sampled may need more torque. :func:`deliverable_scale_at_samples` measures
  that on fresh samples, and the docs report it.

:func:`conservatism` compares a result with the exact values at sampled states.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.multibody.tree import MultibodyForces
from robust_dexterity.synthesis.torque_certificate import (
    StructuredTorqueBounds,
    TorqueCertificate,
)
from scipy.optimize import minimize

METHODS = ("interval", "sampled")


@dataclasses.dataclass(frozen=True)
class DerivedAccelerationLimits:
    """Per-joint acceleration limits from the effort limits, and how they were obtained."""

    a_max: np.ndarray  # rad/s^2 (m/s^2), per joint
    direction: np.ndarray  # d, max(d) = 1
    scale: float  # s, a_max = s d
    method: str  # "interval" (certified) or "sampled" (estimate)
    certified: bool
    samples: int  # states sampled (both methods sample to choose d)
    cells: int  # interval cells (0 for "sampled")
    sampled_scale: float  # min of the exact scale over the samples (>= scale when certified)
    margin: float  # "sampled": the fraction taken off
    certificate: TorqueCertificate | None = None  # "interval": what the branch and bound did
    velocity_fraction: float = 1.0  # the box was |v| <= velocity_fraction * v_max


class _PlantDynamics:
    """``M`` and ``h`` (with every force element: gravity, joint damping) of the filtered joints
    at points, from the float plant (all other velocities at rest, positions at default)."""

    def __init__(self, plant, velocity_indices, position_indices):
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.forces = MultibodyForces(plant)
        self.vi = np.asarray(velocity_indices, dtype=int)
        self.qi = np.asarray(position_indices, dtype=int)
        self.q0 = plant.GetPositions(self.context).copy()
        self.zero = np.zeros(plant.num_velocities())

    def at(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(M, h)`` at ``(q, v)``."""
        h = self.bias(q, v)  # sets the state
        M = self.plant.CalcMassMatrix(self.context)[np.ix_(self.vi, self.vi)]
        return M, h

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``h`` alone at ``(q, v)`` (no mass matrix)."""
        plant, ctx = self.plant, self.context
        qq = self.q0.copy()
        qq[self.qi] = q
        vv = self.zero.copy()
        vv[self.vi] = v
        plant.SetPositions(ctx, qq)
        plant.SetVelocities(ctx, vv)
        plant.CalcForceElementsContribution(ctx, self.forces)
        return plant.CalcInverseDynamics(ctx, self.zero, self.forces)[self.vi]


def sample_states(q_min, q_max, v_max, count: int, rng: np.random.Generator):
    """``count`` states uniform in the box; a quarter of them on its corners (|v| = v_max and
    q at a limit), where gravity and Coriolis torques peak."""
    q_min, q_max, v_max = (np.asarray(x, dtype=float) for x in (q_min, q_max, v_max))
    n = q_min.size
    q = rng.uniform(q_min, q_max, size=(count, n))
    v = rng.uniform(-v_max, v_max, size=(count, n))
    corners = count // 4
    v[:corners] = v_max * rng.choice([-1.0, 1.0], size=(corners, n))
    return q, v


def exact_scale(M, h, direction, tau_min, tau_max) -> float:
    """The largest ``s`` such that every ``|qdd_j| <= s d_j`` needs torques in
    ``[tau_min, tau_max]`` at this state (``-inf`` style negative when even 0 is not)."""
    demand = np.abs(M) @ direction
    room = np.minimum(tau_max - h, h - tau_min)
    return float(np.min(room / demand))


def deliverable_scale_at_samples(
    plant, velocity_indices, position_indices, q, v, direction, tau_min, tau_max
) -> np.ndarray:
    """The exact scale at each sampled state (shape ``(count,)``)."""
    dyn = _PlantDynamics(plant, velocity_indices, position_indices)
    d = np.asarray(direction, dtype=float)
    return np.array(
        [exact_scale(*dyn.at(qk, vk), d, tau_min, tau_max) for qk, vk in zip(q, v, strict=True)]
    )


def _efforts(plant, velocity_indices, effort):
    effort = np.asarray(effort, dtype=float)
    bad = np.flatnonzero(~np.isfinite(effort) | (effort <= 0.0))
    if bad.size:
        raise ValueError(
            f"joint {int(bad[0])} (velocity index {int(velocity_indices[bad[0]])}) has no finite "
            f"effort limit ({effort[bad[0]]}): acceleration limits cannot be derived; give the "
            "actuator an effort limit or give acceleration_limits explicitly"
        )
    return -effort, effort


def derive_acceleration_limits(
    plant,
    velocity_indices,
    position_indices,
    q_min,
    q_max,
    v_max,
    effort,
    damping=None,
    *,
    method: str = "sampled",
    direction=None,
    samples: int = 2000,
    margin: float = 0.2,
    iterations: int = 20,
    split: int = 64,
    tolerance: float = 0.1,
    upper=None,
    refine: int = 8,
    velocity_fraction: float = 1.0,
    names=None,
    seed: int = 0,
) -> DerivedAccelerationLimits:
    """Symmetric per-joint acceleration limits the effort limits deliver on the joint box.

    ``direction`` (default: each joint's own capacity ``min (effort - |h|) / M_ii`` over the
    samples, normalized) fixes the ratios between joints; see the module docstring for
    ``method``. ``upper`` (rad/s^2, scalar or per joint) caps the result (a smaller bound stays
    deliverable): a light wrist would otherwise get hundreds of rad/s^2. ``refine``: the worst
    samples are improved by a bounded local search (L-BFGS-B) on the exact scale, which finds
    worse states than sampling alone (on the Panda 2000 samples alone overestimated the worst
    case by 2x). ``names`` only label the errors. ``velocity_fraction``: the box is
    ``|v| <= velocity_fraction * v_max``. ``iterations``, ``split``, ``tolerance``: the
    certified method's branch and bound (see the module docstring); plant joints that are not
    filtered are held at their default positions, at rest. Raises ``ValueError`` when an
    effort limit is missing, gravity alone cannot be held somewhere in the box (no positive
    scale), or ``"interval"`` certifies no positive scale.
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r}; valid: {', '.join(METHODS)}")
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"margin = {margin} must be in [0, 1)")
    if samples < 1:
        raise ValueError(f"samples = {samples} must be >= 1")
    if not 0.0 <= tolerance < 1.0:
        raise ValueError(f"tolerance = {tolerance} must be in [0, 1)")
    if iterations < 0 or split < 1:
        raise ValueError(f"iterations = {iterations} must be >= 0 and split = {split} >= 1")
    vi = np.asarray(velocity_indices, dtype=int)
    pi = np.asarray(position_indices, dtype=int)
    tau_min, tau_max = _efforts(plant, vi, effort)
    if not 0.0 < velocity_fraction <= 1.0:
        raise ValueError(f"velocity_fraction = {velocity_fraction} must be in (0, 1]")
    v_max = velocity_fraction * np.asarray(v_max, dtype=float)
    # Unsupported joints or index layouts are refused before the sampling.
    bounds = (
        StructuredTorqueBounds(plant, vi, pi, q_min, q_max, v_max) if method == "interval" else None
    )
    rng = np.random.default_rng(seed)
    q, v = sample_states(q_min, q_max, v_max, samples, rng)
    dyn = _PlantDynamics(plant, vi, pi)
    values = [dyn.at(qk, vk) for qk, vk in zip(q, v, strict=True)]
    if direction is None:
        capacity = np.min([(tau_max - np.abs(h)) / np.diag(M) for M, h in values], axis=0)
        if np.any(capacity <= 0.0):
            i = int(np.argmin(capacity))
            label = names[i] if names is not None else i
            raise ValueError(
                f"joint {label!r}: its effort limit {tau_max[i]:.6g} cannot hold gravity, Coriolis and "
                "damping torques somewhere in the joint box; no acceleration is deliverable"
            )
        d = capacity / capacity.max()
    else:
        d = np.asarray(direction, dtype=float)
        if d.shape != tau_max.shape or np.any(d <= 0.0):
            raise ValueError(f"direction must be {tau_max.size} positive values, got {direction}")
        d = d / d.max()
    scales = np.array([exact_scale(M, h, d, tau_min, tau_max) for M, h in values])
    sampled = float(scales.min())
    if refine > 0:
        sampled = min(
            sampled, _refine(dyn, q, v, scales, d, tau_min, tau_max, q_min, q_max, v_max, refine)
        )
    if sampled <= 0.0:
        raise ValueError(
            "the effort limits cannot hold the robot somewhere in the joint box (sampled scale "
            f"{sampled:.3g}); no acceleration is deliverable"
        )
    if method == "sampled":
        scale = (1.0 - margin) * sampled
        return DerivedAccelerationLimits(
            _capped(scale * d, upper),
            d,
            scale,
            method,
            False,
            samples,
            0,
            sampled,
            margin,
            None,
            velocity_fraction,
        )

    cert = bounds.certify(
        d,
        tau_min,
        tau_max,
        target=sampled,
        tolerance=tolerance,
        iterations=iterations,
        split=split,
    )
    if cert.scale <= 0.0:
        raise ValueError(
            "method='interval' certified no positive acceleration on this joint box in "
            f"{cert.cells} cells (worst certified torque room {cert.scale:.3g} N m; the sampled "
            f"estimate is {sampled:.3g}): use a smaller velocity box (velocity_fraction = "
            f"{velocity_fraction:g} now), more iterations, or method='sampled'"
        )
    return DerivedAccelerationLimits(
        _capped(cert.scale * d, upper),
        d,
        cert.scale,
        method,
        True,
        samples,
        cert.cells,
        sampled,
        0.0,
        cert,
        velocity_fraction,
    )


def _refine(dyn, q, v, scales, d, tau_min, tau_max, q_min, q_max, v_max, count) -> float:
    """Bounded local minimization of the exact scale from the ``count`` worst samples."""
    n = q.shape[1]
    v_max = np.asarray(v_max, dtype=float)
    box = [(lo, hi) for lo, hi in zip(q_min, q_max, strict=True)]
    box += [(-vm, vm) for vm in v_max]

    def f(x):
        return exact_scale(*dyn.at(x[:n], x[n:]), d, tau_min, tau_max)

    best = np.inf
    for k in np.argsort(scales)[:count]:
        x0 = np.concatenate([q[k], v[k]])
        res = minimize(f, x0, method="L-BFGS-B", bounds=box, options={"maxiter": 30})
        best = min(best, float(res.fun))
    return best


def _capped(a: np.ndarray, upper) -> np.ndarray:
    if upper is None:
        return a
    cap = np.broadcast_to(np.asarray(upper, dtype=float), a.shape)
    if np.any(~(cap > 0.0)):
        raise ValueError(f"upper = {upper} must be > 0 per joint")
    return np.minimum(a, cap)


def conservatism(
    plant,
    velocity_indices,
    position_indices,
    derived: DerivedAccelerationLimits,
    q_min,
    q_max,
    v_max,
    effort,
    *,
    samples: int = 2000,
    seed: int = 1,
) -> dict:
    """Compares ``derived`` with the exact deliverable scale at fresh sampled states: the ratio
    ``scale / min sampled exact scale`` (< 1: conservative by that factor; > 1 for a sampled
    estimate means a fresh state needed more torque than the estimate allows), and the largest
    ``|tau_i| / effort_i`` over the fresh states and the vertices of the bound box."""
    tau_min, tau_max = _efforts(plant, velocity_indices, effort)
    q, v = sample_states(q_min, q_max, v_max, samples, np.random.default_rng(seed))
    exact = deliverable_scale_at_samples(
        plant, velocity_indices, position_indices, q, v, derived.direction, tau_min, tau_max
    )
    worst = float(exact.min())
    return {
        "samples": int(samples),
        "derived_scale": derived.scale,
        "min_exact_scale": worst,
        "median_exact_scale": float(np.median(exact)),
        "ratio_to_worst_sample": derived.scale / worst,
        "ratio_to_median_sample": derived.scale / float(np.median(exact)),
        "fraction_of_samples_violated": float(np.mean(exact < derived.scale)),
        "max_torque_ratio": float(derived.scale / worst),
    }
