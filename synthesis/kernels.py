"""Viability kernels under torque limits (thesis chapter 3) and certified, invariant inner sets.

Everything here is design-time math over numpy; the plant enters only through
:class:`synthesis.intervals.PlantIntervalDynamics` (Drake's symbolic ``M(q)`` and ``h(q, v)``).

* :class:`PendulumParameters`: the torque-limited pendulum of Sec. 3.3.3-3.4.
* :func:`exact_kernel_boundary`: the exact 1-DOF kernel, integrated backward from the stopping
  point under maximal braking (``solve_ivp``), and :func:`energy_boundary`, its closed form.
* :func:`extended_bravo`: the extended Bravo algorithm of Alg. 5-10 (boxes, interval braking).
* :func:`certified_pendulum_kernel`: beyond the thesis, a certified, control-invariant inner
  approximation with a gap of a few hundredths of a percent, in about a millisecond.
* :func:`gilbert_tan_kernel`: the LP-based maximal admissible set of Sec. 3.2.1 (linear joint).
* :func:`certify_invariant_set`: any plant: interval acceleration bounds (eq. 3.12; or
  direction-specific and position-dependent ones) as chapter 2's authority, plus an interval
  bound on the effective disturbance, make chapter 2's robust kernel invariant under the
  torque-aware filter (:func:`torque_aware_bounds`) *with torques inside their limits*.
* :func:`brute_force_viable`: a coarse grid, brute-force estimate of a plant's kernel.

See docs/kernels.md for the formulas, the thesis' numbers beside ours, and what is certified.
"""

from __future__ import annotations

import functools
import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np
from mpmath import iv
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models.checks import check_positive
from robust_dexterity.models.pendulums import add_simple_pendulum
from robust_dexterity.synthesis.intervals import (
    Interval,
    PlantIntervalDynamics,
    ScalarInterval,
    inner_acceleration_bounds_1dof,
    inner_acceleration_scale,
    inverse_mass_bound,
    mp_interval,
    scalar_inner_acceleration_bounds_1dof,
)
from robust_dexterity.synthesis.viability import (
    KERNEL_TOLERANCE,
    JointLimits,
    acceleration_bounds,
    discrete_time_condition,
    is_viable,
    upper_bound_terms,
)
from scipy.integrate import solve_ivp
from scipy.optimize import linprog, minimize_scalar

GRAVITY = 9.81
THESIS_LENGTH = 1.5  # Sec. 3.4 as printed
FITTED_LENGTH = 2.0  # the length that reproduces the thesis' "ground truth" 1.92 rad/s
THRESHOLD_FRACTIONS = (1 / 50, 1 / 200, 1 / 2000)  # Figs. 3.7-3.9
THESIS_BOX_COUNTS = {1 / 50: 22, 1 / 200: 77, 1 / 2000: 402}
THESIS_WORST_POINT = {1 / 200: 1.81, 1 / 2000: 1.88}  # rad/s at q = 0, against 1.92


# ---------------------------------------------------------------------------------------------
# The pendulum of Sec. 3.3.3-3.4
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PendulumParameters:
    """The torque-limited pendulum of Sec. 3.4: ``tau = m l^2 qdd + m g l sin(q)`` (3.14),
    ``q`` from the downward vertical, so gravity helps to brake a positive swing."""

    mass: float = 1.5  # kg
    length: float = THESIS_LENGTH  # m, as printed; FITTED_LENGTH reproduces the reported numbers
    torque_limit: float = 15.0  # N m, tau in [-15, 15]
    q_min: float = 0.0  # rad
    q_max: float = 0.5
    v_min: float = 0.0  # rad/s
    v_max: float = 2.0
    gravity: float = GRAVITY

    def __post_init__(self) -> None:
        for name, unit in (
            ("mass", "kg"),
            ("length", "m"),
            ("torque_limit", "N m"),
            ("gravity", "m/s^2"),
        ):
            check_positive(name, getattr(self, name), unit)
        if not self.q_min < self.q_max:
            raise ValueError(f"need q_min < q_max; got [{self.q_min}, {self.q_max}]")
        if not (self.v_min <= 0.0 < self.v_max):
            raise ValueError(f"need v_min <= 0 < v_max; got [{self.v_min}, {self.v_max}]")
        worst_gravity = (
            self.mass
            * self.gravity
            * self.length
            * max(
                abs(math.sin(self.q_min)),
                abs(math.sin(self.q_max)),
                1.0 if self.spans_horizontal else 0,
            )
        )
        if worst_gravity >= self.torque_limit:
            raise ValueError(
                f"torque_limit = {self.torque_limit} N m cannot hold the pendulum against gravity "
                f"({worst_gravity:.3f} N m) everywhere in [{self.q_min}, {self.q_max}]: the "
                "chapter-3 assumption (Sec. 3.3.4) fails"
            )

    @property
    def spans_horizontal(self) -> bool:
        return self.q_min < math.pi / 2 < self.q_max or self.q_min < -math.pi / 2 < self.q_max

    @property
    def inertia(self) -> float:
        return self.mass * self.length**2

    @property
    def gravity_torque(self) -> float:
        return self.mass * self.gravity * self.length


@functools.lru_cache(maxsize=8)
def pendulum_dynamics(params: PendulumParameters) -> PlantIntervalDynamics:
    """The pendulum as a Drake ``MultibodyPlant`` and its interval dynamics (compiled once per
    parameter set and cached)."""

    plant = MultibodyPlant(0.0)
    add_simple_pendulum(
        plant, mass=params.mass, length=params.length, torque_limit=params.torque_limit
    )
    plant.Finalize()
    return PlantIntervalDynamics(plant)


def energy_boundary(params: PendulumParameters, q) -> np.ndarray:
    """Closed form of the braking boundary towards ``q_max``: the largest ``v >= 0`` at ``q`` that
    full braking (``tau = -tau_max``) stops by ``q_max``. Energy: ``m l^2 v^2 / 2 =
    tau_max (q_max - q) + m g l (cos q - cos q_max)``; not capped by ``v_max``."""
    q = np.asarray(q, dtype=float)
    work = params.torque_limit * (params.q_max - q) + params.gravity_torque * (
        np.cos(q) - math.cos(params.q_max)
    )
    return np.sqrt(np.maximum(2.0 * work / params.inertia, 0.0))


def energy_boundary_lower(params: PendulumParameters, q) -> np.ndarray:
    """Mirror image for ``v <= 0``: the most negative viable velocity at ``q`` (braking with
    ``+tau_max`` towards ``q_min``; gravity now opposes the brake for ``q > 0``)."""
    q = np.asarray(q, dtype=float)
    work = params.torque_limit * (q - params.q_min) - params.gravity_torque * (
        math.cos(params.q_min) - np.cos(q)
    )
    return -np.sqrt(np.maximum(2.0 * work / params.inertia, 0.0))


@dataclass(frozen=True)
class ExactKernel:
    """The exact kernel ``v_lower(q) <= v <= v_upper(q)`` on a position grid."""

    q: np.ndarray
    v_upper: np.ndarray  # min(v_max, braking boundary towards q_max)
    v_lower: np.ndarray  # max(v_min, braking boundary towards q_min)
    boundary_upper: np.ndarray  # the uncapped braking boundary (integrated)
    closed_form_error: float  # max |integrated - energy closed form| (rad/s)

    def upper_at(self, q) -> np.ndarray:
        return np.interp(q, self.q, self.v_upper)


def _braking_boundary(
    dynamics: PlantIntervalDynamics, start: float, stop: float, torque: float, q_grid: np.ndarray
) -> np.ndarray:
    """Velocity along the maximal-braking trajectory that comes to rest at ``start``, integrated
    backward in time until ``stop``, sampled at ``q_grid`` (``solve_ivp``, rtol 1e-12)."""

    def backward(_t, x):
        q, v = x
        qdd = (torque - dynamics.bias(np.array([q]), np.array([v]))[0]) / dynamics.mass_matrix(
            np.array([q])
        )[0, 0]
        return [-v, -qdd]

    def reached(_t, x):
        return x[0] - stop

    reached.terminal = True
    solution = solve_ivp(
        backward,
        (0.0, 100.0),
        [start, 0.0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-13,
        events=reached,
        dense_output=True,
    )
    if solution.status == -1:
        raise RuntimeError(f"solve_ivp (DOP853) failed: {solution.message}")
    if not solution.t_events[0].size:
        raise RuntimeError(
            f"the braking trajectory from q = {start} never reached q = {stop} in 100 s "
            "(the torque cannot move the pendulum there)"
        )
    t_end = solution.t_events[0][0]
    times = np.linspace(0.0, t_end, 4001)
    states = solution.sol(times)
    order = np.argsort(states[0])
    return np.interp(q_grid, states[0][order], states[1][order])


def exact_kernel_boundary(params: PendulumParameters, num_points: int = 501) -> ExactKernel:
    """Exact kernel of the pendulum: maximal braking (``tau = -tau_max`` moving up,
    ``+tau_max`` moving down) integrated backward from the stopping points ``(q_max, 0)`` and
    ``(q_min, 0)``, capped by the velocity bounds; checked against :func:`energy_boundary`."""
    dynamics = pendulum_dynamics(params)
    q = np.linspace(params.q_min, params.q_max, num_points)
    upper = _braking_boundary(dynamics, params.q_max, params.q_min, -params.torque_limit, q)
    error = float(np.max(np.abs(upper - energy_boundary(params, q))))
    if params.v_min < 0.0:
        lower = _braking_boundary(dynamics, params.q_min, params.q_max, params.torque_limit, q)
        error = max(error, float(np.max(np.abs(lower - energy_boundary_lower(params, q)))))
    else:
        lower = np.zeros_like(q)
    return ExactKernel(
        q=q,
        v_upper=np.minimum(upper, params.v_max),
        v_lower=np.maximum(lower, params.v_min),
        boundary_upper=upper,
        closed_form_error=error,
    )


# ---------------------------------------------------------------------------------------------
# Extended Bravo algorithm (Alg. 5-10)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Box:
    q_min: float
    q_max: float
    v_min: float
    v_max: float


@dataclass
class BravoResult:
    boxes: list[Box]
    threshold_fraction: float
    regions_analyzed: int
    discarded: int
    seconds: float

    def coverage(self, q) -> np.ndarray:
        """Largest ``v`` with ``[v_min, v]`` covered by the boxes at each ``q`` (contiguous)."""
        q = np.atleast_1d(np.asarray(q, dtype=float))
        out = np.zeros_like(q)
        if not self.boxes:
            return out
        b = np.array([[x.q_min, x.q_max, x.v_min, x.v_max] for x in self.boxes])
        for i, qi in enumerate(q):
            rows = b[(b[:, 0] <= qi) & (qi <= b[:, 1])]
            rows = rows[np.argsort(rows[:, 2])]
            top = None
            for lo, hi in rows[:, 2:]:
                if top is None:
                    top = hi if lo <= 1e-12 + rows[0, 2] else None
                    if top is None:
                        break
                elif lo <= top + 1e-12:
                    top = max(top, hi)
            out[i] = 0.0 if top is None else top
        return out


def _largest_box(qa, qb, va, vb, target_v, decel, printed_curve=False):
    """Alg. 6 (MaximizeArea), corrected: with constant deceleration ``decel`` a state at ``q``
    reaches ``target_v`` at ``qb`` iff ``v <= sqrt(target_v^2 + 2 decel (qb - q))`` (the thesis
    prints ``sqrt(2 a (qb - q)) + v_min``, which overestimates: unsafe). Returns the corner
    ``(q*, v*)`` of the largest box ``[qa, q*] x [va, v*]`` under that curve, ``v* <= vb``."""

    def curve(q):
        if printed_curve:
            return min(vb, math.sqrt(2.0 * decel * max(qb - q, 0.0)) + target_v)
        return min(vb, math.sqrt(target_v**2 + 2.0 * decel * max(qb - q, 0.0)))

    def negative_area(q):
        return -(q - qa) * (curve(q) - va)

    result = minimize_scalar(
        negative_area, bounds=(qa, qb), method="bounded", options={"xatol": 1e-10}
    )
    q_star = float(result.x)
    # the curve at q* is where the box's top-right corner must brake from: round down
    v_star = math.nextafter(curve(q_star), -math.inf)
    return q_star, v_star


def _braking_bound(dynamics, qa: float, qb: float, va: float, vb: float) -> float:
    """The lower acceleration bound of Alg. 5 on one region (the negated certified braking).
    Bravo's regions come one at a time from a priority queue, so they take the scalar interval
    path: a 0-d numpy interval would spend far more on dispatch than on arithmetic."""
    low, _ = scalar_inner_acceleration_bounds_1dof(
        dynamics, ScalarInterval(qa, qb), ScalarInterval(va, vb)
    )
    return low


def _extended_target(boxes_by_left_edge, qa, qb, va, dynamics, chain_limit):
    """Alg. 9 (ModifyL1Area), generalized: an Area 1 region ``[qa, qb] x [va, ...]`` sits on a
    box whose top is ``va``; the boxes right of ``qb`` (Area 2's, analyzed first) are viable
    with everything below them. Walking right along them with the running minimum ``L`` of
    their tops, target ``(q_e, L)`` is valid (every state at ``v <= L`` on ``[qa, q_e]`` is
    viable) and gives the braking curve ``L^2 + 2 a (q_e - qa)`` at ``qa``, ``a`` bounded on
    ``[qa, q_e]``. Returns the best ``(q_end, base, target_v)`` (the original if none is better).
    """
    edges, levels = [qb], [va]
    edge, level = qb, va
    for _ in range(chain_limit):
        step = next(
            (b for b in reversed(boxes_by_left_edge.get(edge, ())) if b.v_min <= level), None
        )
        if step is None:
            break
        level = min(level, step.v_max)
        edge = step.q_max
        edges.append(edge)
        levels.append(level)
    if len(edges) == 1:
        return qb, va, va
    ends = np.array(edges)
    bases = np.array(levels)
    low = np.array(
        [
            _braking_bound(dynamics, qa, end, level, level)
            for end, level in zip(edges, levels, strict=True)
        ]
    )
    scores = bases**2 + 2.0 * (-low) * (ends - qa)
    best = int(np.argmax(scores))
    return float(ends[best]), float(bases[best]), float(bases[best])


def extended_bravo(
    params: PendulumParameters,
    threshold_fraction: float = 1 / 200,
    *,
    extend_targets: bool = True,
    literal_alg8: bool = True,
    printed_curve: bool = False,
    chain_limit: int = 12,
    dynamics: PlantIntervalDynamics | None = None,
    max_regions: int = 200_000,
) -> BravoResult:
    """Inner approximation of the kernel by boxes (Alg. 5-10, for ``v >= 0``).

    A region ``[qa, qb] x [va, vb]`` comes with a target: states at velocity ``<= va`` and
    position ``<= qb`` (within the region's positions) are known viable. Alg. 5: the interval
    dynamics bound the deceleration available at *every* state of the region from below. Alg. 6:
    the largest box under the braking curve towards the target is viable. Alg. 7: the rest
    splits into the region above the box (*Area 1*, target: the box's top) and the region to its
    right (*Area 2*, the parent's target). Regions with greater upper position are analyzed
    first (Sec. 3.3.4); a region narrower than the thresholds (``threshold_fraction`` of the
    position and of the velocity range, Alg. 8) is discarded; with ``literal_alg8`` (default, as
    printed) a box whose Area 1 or Area 2 falls under a threshold is discarded with both.
    Alg. 9 (``extend_targets``, default): an Area 1 region is widened over the lower boxes to its
    right and lowered to their top when that gives a longer braking curve (Fig. 3.4,
    :func:`_extended_target`). ``printed_curve`` uses the thesis' Alg. 6 curve
    ``sqrt(2 a (q_max - q)) + v_min`` instead of the exact one, to show that it is unsafe.
    """
    if not 0.0 < threshold_fraction < 1.0:
        raise ValueError(f"threshold_fraction = {threshold_fraction} must be in (0, 1)")
    if params.v_min != 0.0:
        raise ValueError(
            f"extended_bravo covers v in [0, v_max] (Figs. 3.7-3.11); got v_min = {params.v_min}"
        )
    start = time.perf_counter()
    dynamics = pendulum_dynamics(params) if dynamics is None else dynamics
    trh_pos = threshold_fraction * (params.q_max - params.q_min)
    trh_vel = threshold_fraction * (params.v_max - params.v_min)
    boxes: list[Box] = []
    by_left_edge: dict[float, list[Box]] = {}  # boxes by exact left edge, for Alg. 9
    # priority: larger q_max first; a counter keeps the order deterministic
    queue: list[tuple[float, int, tuple]] = []
    counter = 0

    def push(region):
        nonlocal counter
        heapq.heappush(queue, (-region[1], counter, region))
        counter += 1

    push((params.q_min, params.q_max, 0.0, params.v_max, 0.0, None))
    analyzed = discarded = 0

    def too_small(region) -> bool:
        return region[1] - region[0] <= trh_pos or region[3] - region[2] <= trh_vel

    def small_but_not_empty(region) -> bool:
        # extents below 1e-9 are the rounding of a box that reaches the region's side
        return region[1] - region[0] > 1e-9 and region[3] - region[2] > 1e-9 and too_small(region)

    while queue:
        region = heapq.heappop(queue)[2]
        qa, qb, va, vb, target_v, parent_box = region
        if too_small(region):
            discarded += 1
            continue
        analyzed += 1
        if analyzed > max_regions:
            raise RuntimeError(
                f"extended_bravo: more than {max_regions} regions; raise the threshold"
            )
        if extend_targets and parent_box is not None:
            qb, va, target_v = _extended_target(by_left_edge, qa, qb, va, dynamics, chain_limit)
        decel = -_braking_bound(dynamics, qa, qb, va, vb)
        if decel <= 0.0:
            discarded += 1
            continue
        q_star, v_star = _largest_box(qa, qb, va, vb, target_v, decel, printed_curve)
        if q_star - qa <= 0.0 or v_star - va <= 0.0:
            discarded += 1
            continue
        box = Box(qa, q_star, va, v_star)
        area2 = (q_star, qb, va, vb, target_v, None)  # right of the box, same target
        area1 = (qa, q_star, v_star, vb, v_star, box)  # above the box, target: its top
        if literal_alg8 and (small_but_not_empty(area1) or small_but_not_empty(area2)):
            # Alg. 8 as printed: one child under a threshold discards both and the box. A child
            # of zero extent (the box reaches the region's top or right side) is not "under a
            # threshold": it does not exist, and keeping the box is what Fig. 3.7 shows.
            discarded += 3
            continue
        boxes.append(box)
        by_left_edge.setdefault(box.q_min, []).append(box)
        push(area2)
        push(area1)
    return BravoResult(
        boxes=boxes,
        threshold_fraction=threshold_fraction,
        regions_analyzed=analyzed,
        discarded=discarded,
        seconds=time.perf_counter() - start,
    )


# ---------------------------------------------------------------------------------------------
# Certified inner approximation (beyond the thesis)
# ---------------------------------------------------------------------------------------------


@dataclass
class CertifiedPendulumKernel:
    """``{(q, v): v_lower <= v <= W(q)}`` with ``W`` piecewise: on cell ``k``
    ``W(q)^2 = w_{k+1}^2 + 2 a_k (q_{k+1} - q)``, ``a_k`` an interval lower bound of the braking
    deceleration on the cell, ``w_N = 0`` at ``q_max``, capped by ``v_max``."""

    params: PendulumParameters
    edges: np.ndarray  # cell edges q_0 = q_min < ... < q_N = q_max
    decel: np.ndarray  # a_k, certified lower bounds per cell
    knot_speed: np.ndarray  # w_k at the edges, rounded down
    hold_torque_margin: float  # tau_max - max |gravity torque| over [q_min, q_max] (> 0)
    seconds: float

    def upper(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        k = np.clip(np.searchsorted(self.edges, q, side="right") - 1, 0, self.decel.size - 1)
        squared = self.knot_speed[k + 1] ** 2 + 2.0 * self.decel[k] * (self.edges[k + 1] - q)
        return np.minimum(np.sqrt(np.maximum(squared, 0.0)), self.params.v_max)

    def contains(self, q, v) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        inside = (q >= self.params.q_min) & (q <= self.params.q_max) & (v >= self.params.v_min)
        return inside & (v <= self.upper(q))


def certified_pendulum_kernel(
    params: PendulumParameters, num_cells: int = 1000, dynamics: PlantIntervalDynamics | None = None
) -> CertifiedPendulumKernel:
    """A certified inner approximation of the kernel for ``v >= 0`` (braking towards ``q_max``).

    Certificate: on cell ``[q_k, q_{k+1}]`` every state brakes with at least ``a_k`` under
    ``tau = -tau_max`` (interval enclosure of ``(tau_min - h)/M``); along such a trajectory
    ``d(v^2)/dq <= -2 a_k = d(W^2)/dq``, so ``v <= W(q)`` is preserved until ``v = 0`` at some
    ``q <= q_max``, where ``tau = -tau_g(q)`` (within limits, certified) holds the pendulum.
    The set is therefore control invariant (continuous time). The knots are rounded downward
    (outward for an inner set) with interval arithmetic.
    """
    if num_cells < 1:
        raise ValueError(f"num_cells = {num_cells} must be >= 1")
    if params.v_min != 0.0:
        raise ValueError(f"certified_pendulum_kernel needs v_min = 0; got {params.v_min}")
    dynamics = pendulum_dynamics(params) if dynamics is None else dynamics
    start = time.perf_counter()
    edges = np.linspace(params.q_min, params.q_max, num_cells + 1)
    cells = Interval(edges[None, :-1], edges[None, 1:])
    speeds = Interval(np.full((1, num_cells), params.v_min), np.full((1, num_cells), params.v_max))
    low, _ = inner_acceleration_bounds_1dof(dynamics, cells, speeds)
    decel = -low
    if np.any(decel <= 0.0):
        k = int(np.flatnonzero(decel <= 0.0)[0])
        raise ValueError(f"no certified braking on cell {k} ({edges[k]}, {edges[k + 1]})")
    # w_k^2 = w_{k+1}^2 + 2 a_k (q_{k+1} - q_k), accumulated from q_max down, rounded down
    # with the knots themselves (not their unrounded squares), so the certificate
    # w_k^2 <= w_{k+1}^2 + 2 a_k (q_{k+1} - q_k) holds exactly for the stored numbers
    increments = (Interval(2.0 * decel) * (Interval(edges[1:]) - Interval(edges[:-1]))).lo
    knots = [0.0] * (num_cells + 1)
    for k in range(num_cells - 1, -1, -1):
        w_next = knots[k + 1]
        square = math.nextafter(
            math.nextafter(w_next * w_next, -math.inf) + increments[k], -math.inf
        )
        # sqrt is correctly rounded (IEEE 754); one step down makes it a lower bound
        knots[k] = math.nextafter(math.sqrt(max(square, 0.0)), -math.inf) if square > 0 else 0.0
    knot_speed = np.array(knots)
    gravity = dynamics.bias_enclosure(
        Interval([[params.q_min]], [[params.q_max]]), Interval([[0.0]])
    )
    margin = float(params.torque_limit - gravity.mag()[0, 0])
    if margin <= 0.0:
        raise ValueError(
            f"gravity ({gravity.mag()[0, 0]} N m) cannot be held within the torque limit"
        )
    return CertifiedPendulumKernel(
        params=params,
        edges=edges,
        decel=decel,
        knot_speed=knot_speed,
        hold_torque_margin=margin,
        seconds=time.perf_counter() - start,
    )


def verify_certified_kernel_mpmath(kernel: CertifiedPendulumKernel, stride: int = 1) -> bool:
    """Re-checks the certificate with mpmath's directed-rounding intervals (independent of the
    numpy engine): every ``a_k`` is below mpmath's enclosure of ``(tau_max + m g l sin q)/(m l^2)``
    on its cell, and the knots satisfy ``w_k^2 <= w_{k+1}^2 + 2 a_k (q_{k+1} - q_k)``.
    ``stride`` checks every stride-th cell (all by default)."""

    p = kernel.params
    mgl = iv.mpf(p.mass) * iv.mpf(p.gravity) * iv.mpf(p.length)
    inertia = iv.mpf(p.mass) * iv.mpf(p.length) ** 2
    for k in range(0, kernel.decel.size, stride):
        cell = mp_interval(kernel.edges[k], kernel.edges[k + 1])
        true_decel = (iv.mpf(p.torque_limit) + mgl * iv.sin(cell)) / inertia
        if not iv.mpf(kernel.decel[k]).b <= true_decel.a:
            return False
        rhs = iv.mpf(kernel.knot_speed[k + 1]) ** 2 + 2 * iv.mpf(kernel.decel[k]) * (
            iv.mpf(kernel.edges[k + 1]) - iv.mpf(kernel.edges[k])
        )
        if not (iv.mpf(kernel.knot_speed[k]) ** 2).b <= rhs.a:
            return False
    return True


def worst_case_gap(exact: ExactKernel, inner_upper) -> dict:
    """Underestimation of an inner boundary against the exact one: at ``q = q_min`` (the thesis'
    "worst point", Figs. 3.10-3.11) and the worst relative gap over the position grid (the last
    point, where both are 0, excluded), in percent."""
    q = exact.q[:-1]
    truth = exact.v_upper[:-1]
    approx = np.asarray(inner_upper(q), dtype=float)
    relative = (truth - approx) / truth
    return {
        "exact_at_q_min": float(exact.v_upper[0]),
        "approx_at_q_min": float(approx[0]),
        "gap_at_q_min_percent": float(100.0 * relative[0]),
        "worst_gap_percent": float(100.0 * relative.max()),
        "worst_gap_at_q": float(q[int(np.argmax(relative))]),
        "inside_exact": bool(np.all(approx <= truth + 1e-9)),
    }


# ---------------------------------------------------------------------------------------------
# Gilbert-Tan (Sec. 3.2.1): the linear joint, LPs
# ---------------------------------------------------------------------------------------------


@dataclass
class GilbertTanResult:
    q: np.ndarray
    v_max_viable: np.ndarray  # largest admissible velocity per q
    horizon: int  # t* at which O_t stopped changing
    num_lps: int
    seconds: float


def gilbert_tan_kernel(
    limits=(2.0, 5.0, 10.0), dt: float = 0.05, num_points: int = 41, max_horizon: int = 200
) -> GilbertTanResult:
    """Maximal admissible set of the linear joint (3.5), ``x = (q, v, a)`` with ``|q| <= 2``,
    ``|v| <= 5``, ``|a| <= 10`` (the [2, 5, 10] example), by LPs (``scipy.optimize.linprog``).

    With the acceleration as a state, (3.5) alone keeps ``a`` constant; the admissible set the
    text compares with chapter 2 is the one where ``a`` may be chosen at every step, i.e.
    ``O_t = {x_0 : exists a_0..a_{t-1} in bounds with x_1..x_t in bounds}``. Its section at
    position ``q`` is computed by maximizing ``v_0`` (3.4); ``t`` grows until ``O_{t+1} = O_t``
    on the sampled positions (finite determination), with the last state required at rest so
    every ``O_t`` is viable (stopping sets grow monotonically to the kernel).
    """
    q_lim, v_lim, a_lim = (
        check_positive(f"{name} limit", x) for name, x in zip("qva", limits, strict=True)
    )
    check_positive("dt", dt, "s")
    start = time.perf_counter()
    q_grid = np.linspace(-q_lim, q_lim, num_points)
    previous = None
    lps = 0
    for horizon in range(1, max_horizon + 1):
        speeds = np.array([_max_speed_lp(q0, horizon, q_lim, v_lim, a_lim, dt) for q0 in q_grid])
        lps += num_points
        if previous is not None and np.allclose(speeds, previous, atol=1e-9):
            return GilbertTanResult(q_grid, speeds, horizon - 1, lps, time.perf_counter() - start)
        previous = speeds
    raise RuntimeError(f"Gilbert-Tan did not converge within {max_horizon} steps (dt = {dt})")


def _max_speed_lp(q0, horizon, q_lim, v_lim, a_lim, dt) -> float:
    """max v_0 s.t. the double integrator from (q0, v_0) stays in bounds for ``horizon`` steps
    with ``|a_k| <= a_lim`` and ends at rest. Variables: ``v_0, a_0..a_{N-1}``."""
    n = horizon
    # v_k = v_0 + dt sum_{j<k} a_j ; q_k = q0 + k dt v_0 + dt^2 sum_{j<k} (k - j - 1/2) a_j
    rows, rhs = [], []
    for k in range(1, n + 1):
        v_row = np.zeros(n + 1)
        v_row[0] = 1.0
        v_row[1 : k + 1] = dt
        q_row = np.zeros(n + 1)
        q_row[0] = k * dt
        q_row[1 : k + 1] = dt**2 * (k - np.arange(k) - 0.5)
        rows += [v_row, -v_row, q_row, -q_row]
        rhs += [v_lim, v_lim, q_lim - q0, q_lim + q0]
    final = np.zeros(n + 1)
    final[0] = 1.0
    final[1:] = dt
    cost = np.zeros(n + 1)
    cost[0] = -1.0
    bounds = [(-v_lim, v_lim)] + [(-a_lim, a_lim)] * n
    result = linprog(
        cost,
        A_ub=np.array(rows),
        b_ub=np.array(rhs),
        A_eq=final[None, :],
        b_eq=[0.0],
        bounds=bounds,
        method="highs",
    )
    if result.status != 0:
        raise RuntimeError(
            f"linprog (HiGHS) failed at q0 = {q0}: status {result.status}, {result.message}"
        )
    return float(result.x[0])


# ---------------------------------------------------------------------------------------------
# Any plant: a certified invariant set for the torque-aware robust filter
# ---------------------------------------------------------------------------------------------


@dataclass
class CertifiedInvariantSet:
    """Chapter 2's robust kernel with authorities certified by intervals over the state box and
    ``w_max`` bounding the effective acceleration disturbance (torque disturbance plus the drift
    of ``M`` and ``h`` while a torque is held for ``dt``).

    * Symmetric (chapter 2 as is, eq. 3.12): commands in ``[-a_max, a_max]``.
    * Asymmetric: commands in ``[-accel_down, accel_up]`` per joint; the upper kernel boundary
      brakes with ``accel_down``, the lower one with ``accel_up`` (gravity makes them differ).
    * Position dependent (``authority_edges`` set): per joint and position cell, ``down_cells``
      is the authority certified on that cell *and every cell above it* (a suffix minimum, so it
      never decreases towards ``q_max``), ``up_cells`` the same towards ``q_min``; at ``q`` the
      kernel uses the values of ``q``'s cell (see :func:`certify_invariant_set`).
    """

    limits: JointLimits  # a_max: the smallest authority anywhere (the symmetric fallback)
    w_max: np.ndarray
    dt: float
    torque_disturbance: np.ndarray
    alpha: float
    direction: np.ndarray
    num_cells: int
    condition_satisfied: bool
    seconds: float
    accel_down: np.ndarray | None = None  # negative authority (brakes upward motion)
    accel_up: np.ndarray | None = None  # positive authority (brakes downward motion)
    authority_edges: list[np.ndarray] | None = None
    down_cells: list[np.ndarray] | None = None
    up_cells: list[np.ndarray] | None = None
    # The chapter-2 limits braking with each (down, up) authority met so far (few: one per cell).
    _braking: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.accel_down is None:
            self.accel_down = self.limits.a_max.copy()
        if self.accel_up is None:
            self.accel_up = self.limits.a_max.copy()

    @property
    def asymmetric(self) -> bool:
        """True unless this is chapter 2's symmetric, constant authority."""
        return self.authority_edges is not None or not (
            np.array_equal(self.accel_down, self.limits.a_max)
            and np.array_equal(self.accel_up, self.limits.a_max)
        )

    def authority(self, q) -> tuple[np.ndarray, np.ndarray]:
        """``(down, up)`` braking authorities at positions ``q`` (shape ``(..., n)``)."""
        q = np.asarray(q, dtype=float)
        if self.authority_edges is None:
            shape = np.broadcast_shapes(q.shape, self.accel_down.shape)
            return (
                np.broadcast_to(self.accel_down, shape).copy(),
                np.broadcast_to(self.accel_up, shape).copy(),
            )
        down = np.empty(np.broadcast_shapes(q.shape, (self.limits.n_joints,)))
        up = np.empty_like(down)
        q = np.broadcast_to(q, down.shape)
        for i, edges in enumerate(self.authority_edges):
            cell = np.clip(np.searchsorted(edges, q[..., i], side="right") - 1, 0, edges.size - 2)
            down[..., i] = self.down_cells[i][cell]
            up[..., i] = self.up_cells[i][cell]
        return down, up

    def braking_limits(self, down, up) -> tuple[JointLimits, JointLimits]:
        """Chapter 2's limits braking with ``down`` towards ``q_max``, and the mirrored ones
        braking with ``up`` towards ``q_min`` (authorities of shape ``(n,)``); validated once per
        authority, since a control tick asks for them every time."""
        key = (np.asarray(down, dtype=float).tobytes(), np.asarray(up, dtype=float).tobytes())
        if key not in self._braking:
            lim = self.limits
            self._braking[key] = (
                JointLimits(lim.q_min, lim.q_max, lim.v_max, down),
                JointLimits(lim.q_min, lim.q_max, lim.v_max, up).mirrored(),
            )
        return self._braking[key]

    def velocity_range(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The set's ``[v_low(q), v_high(q)]`` per joint (``q`` of shape ``(..., n)``): chapter 2's
        (2.5) with the authority at ``q``, capped by ``v_max``."""
        lim = self.limits
        q = np.clip(np.asarray(q, dtype=float), lim.q_min, lim.q_max)
        down, up = self.authority(q)
        high = np.sqrt(2.0 * np.maximum(down - self.w_max, 0.0) * (lim.q_max - q))
        low = -np.sqrt(2.0 * np.maximum(up - self.w_max, 0.0) * (q - lim.q_min))
        return np.maximum(low, -lim.v_max), np.minimum(high, lim.v_max)

    def contains(self, q, v, tol: float = 0.0) -> np.ndarray:
        """Membership per state (``q``, ``v`` of shape ``(..., n)``): all joints viable."""
        if not self.asymmetric:
            return np.all(is_viable(q, v, self.limits, self.w_max, tol=tol), axis=-1)
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        lim = self.limits
        inside = (q >= lim.q_min - tol) & (q <= lim.q_max + tol)
        low, high = self.velocity_range(q)
        return np.all(inside & (v <= high + tol) & (v >= low - tol), axis=-1)


def torque_aware_bounds(certified: CertifiedInvariantSet, q, v) -> tuple[np.ndarray, np.ndarray]:
    """Command bounds ``(lb, ub)`` of the torque-aware filter at ``(q, v)`` (shape ``(n,)`` or
    ``(N, n)``).

    Symmetric: chapter 2's :func:`synthesis.viability.acceleration_bounds` (robust). Otherwise
    the same chapter-2 inequalities (``upper_bound_terms``, mirrored for the lower side) with
    the authorities at ``q``: the upper side brakes with ``down``, the lower side with ``up``,
    commands clipped to ``[-down, up]``; outside the set, Alg. 4's brake with the authority of
    the direction of travel.
    """
    c = certified
    if not c.asymmetric:
        return acceleration_bounds(q, v, c.limits, c.dt, c.w_max, "robust", check_condition=False)
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    if q.ndim == 2:
        # states sharing authorities share one vectorized evaluation
        down, up = c.authority(np.clip(q, c.limits.q_min, c.limits.q_max))
        keys, groups = np.unique(np.concatenate([down, up], axis=1), axis=0, return_inverse=True)
        lb = np.empty_like(q)
        ub = np.empty_like(q)
        for g in range(len(keys)):
            rows = groups.ravel() == g
            lb[rows], ub[rows] = _bounds_with_authority(
                c, q[rows], v[rows], down[rows][0], up[rows][0]
            )
        return lb, ub
    down, up = c.authority(np.clip(q, c.limits.q_min, c.limits.q_max))
    return _bounds_with_authority(c, q, v, down, up)


def _bounds_with_authority(c: CertifiedInvariantSet, q, v, down, up):
    lim = c.limits
    towards_max, towards_min = c.braking_limits(down, up)
    upper = upper_bound_terms(q, v, towards_max, c.dt, c.w_max)
    lower = upper_bound_terms(-q, -v, towards_min, c.dt, c.w_max)
    ub = np.minimum(np.minimum(upper.position, upper.velocity), np.minimum(upper.viability, up))
    lb = np.maximum(
        np.maximum(-lower.position, -lower.velocity), np.maximum(-lower.viability, -down)
    )
    ub = np.clip(ub, -down, up)
    lb = np.clip(lb, -down, up)
    crossed = lb > ub
    middle = 0.5 * (lb + ub)
    lb = np.where(crossed, middle, lb)
    ub = np.where(crossed, middle, ub)
    outside = ~np.asarray(c.contains(q, v, tol=KERNEL_TOLERANCE))[..., None]
    if np.any(outside):
        moving_up = (q > lim.q_max) | ((q >= lim.q_min) & (v > 0.0))
        moving_down = (q < lim.q_min) | ((q <= lim.q_max) & (v < 0.0))
        brake = np.where(moving_up, -down, np.where(moving_down, up, 0.0))
        lb = np.where(outside, brake, lb)
        ub = np.where(outside, brake, ub)
    return lb, ub


def _cell_boxes(q_min, q_max, v_max, cells_per_dim: int) -> tuple[Interval, Interval]:
    n = q_min.size
    q_edges = [np.linspace(q_min[i], q_max[i], cells_per_dim + 1) for i in range(n)]
    v_edges = [np.linspace(-v_max[i], v_max[i], cells_per_dim + 1) for i in range(n)]
    grids = np.meshgrid(*([np.arange(cells_per_dim)] * (2 * n)), indexing="ij")
    idx = [g.ravel() for g in grids]
    q_lo = np.stack([q_edges[i][idx[i]] for i in range(n)])
    q_hi = np.stack([q_edges[i][idx[i] + 1] for i in range(n)])
    v_lo = np.stack([v_edges[i][idx[n + i]] for i in range(n)])
    v_hi = np.stack([v_edges[i][idx[n + i] + 1] for i in range(n)])
    return Interval(q_lo, q_hi), Interval(v_lo, v_hi)


def certify_invariant_set(
    dynamics: PlantIntervalDynamics,
    q_min,
    q_max,
    v_max,
    dt: float,
    torque_disturbance=0.0,
    *,
    direction=None,
    cells_per_dim: int = 6,
    mass_cells_per_dim: int = 40,
    asymmetric: bool = False,
    position_cells: int | None = None,
) -> CertifiedInvariantSet:
    """A certified control-invariant inner set and the filter it is invariant under.

    1. **Authority.** Symmetric (default): eq. (3.12) on ``cells_per_dim^(2n)`` cells covering
       the state box ``X = [q_min, q_max] x [-v_max, v_max]`` (``|M_ij|`` bounded on the finer
       ``mass_cells_per_dim^n`` position cells, since ``M`` depends on ``q`` only) gives
       ``alpha`` such that every acceleration in ``[-alpha a, alpha a]`` needs torques within the
       effort limits at every state of ``X``; ``a_max = alpha a`` (``a`` defaults to
       ``tau_max / max M_ii``, scaled to ``max a = 1``). ``asymmetric``: the box
       ``prod_j [-accel_down_j, accel_up_j]`` instead (:func:`_authority_scales`).
       ``position_cells``: the asymmetric box certified per state cell (``position_cells`` per
       joint position, ``cells_per_dim`` per velocity); per joint and position cell the smallest
       value over the other coordinates, then the suffix minimum towards ``q_max`` (``down``)
       and the prefix minimum towards ``q_min`` (``up``).
    2. **The filter** commands ``tau = M(q_k) u + h(q_k, v_k)`` with ``u`` within chapter 2's
       robust bounds, which lie inside the certified authority at ``q_k``, so the torque is
       within limits and the saturation downstream never acts; the torque is held for ``dt``.
    3. **Disturbance.** The realized acceleration is ``u + w(t)``, ``w = M(q)^-1 [(M(q_k) -
       M(q)) u + h(q_k, v_k) - h(q, v) + d]``; ``w_max`` bounds it with interval enclosures of
       ``dM/dq``, ``dh/dq``, ``dh/dv`` (symbolic derivatives of the same Drake expressions), the
       motion within one step, and an elementwise bound of ``|M^-1|``.
    4. **Invariance.** Chapter 2: under its discrete-time condition the robust kernel of
       ``JointLimits(q_min, q_max, v_max, a)`` with ``w_max`` is invariant under the robust
       filter for every disturbance within ``w_max`` (constant or not over the step: every
       constraint is monotone in the realized acceleration). With position-dependent authority
       the filter uses the authority at ``q_k``; the next state lies in chapter 2's kernel for
       it, hence in the set, because the upper boundary's authority never decreases towards
       ``q_max`` (moving up), and a step that moves down but ends with ``v > 0`` has
       ``v <= dt (a + w)``, which the boundary admits farther than ``eps = (dt (a + w))^2 /
       (2 (a_min - w))`` from ``q_max``; closer, the state stays in the last cell, which is
       checked to be wider than ``eps`` plus one step's motion (mirrored for the lower side).
    """
    start = time.perf_counter()
    n = dynamics.num_dofs
    q_min = np.broadcast_to(np.asarray(q_min, dtype=float), (n,)).copy()
    q_max = np.broadcast_to(np.asarray(q_max, dtype=float), (n,)).copy()
    v_max = np.broadcast_to(np.asarray(v_max, dtype=float), (n,)).copy()
    d_max = np.broadcast_to(np.asarray(torque_disturbance, dtype=float), (n,)).copy()
    if np.any(d_max < 0.0):
        raise ValueError(f"torque_disturbance must be >= 0; got {torque_disturbance}")
    if min(cells_per_dim, mass_cells_per_dim, position_cells or 1) < 1:
        raise ValueError(
            f"cells_per_dim = {cells_per_dim}, mass_cells_per_dim = {mass_cells_per_dim} and "
            f"position_cells = {position_cells} must be >= 1"
        )
    mass_cells = _position_cells(q_min, q_max, mass_cells_per_dim)
    mass = dynamics.mass_matrix_enclosure(mass_cells)
    mass_bound = mass.mag().max(axis=-1)
    inverse_bound = inverse_mass_bound(mass).max(axis=-1)
    if not np.all(np.isfinite(inverse_bound)):
        raise ValueError(
            "M(q)^-1 cannot be bounded on the position cells (enclosures too wide): raise "
            f"mass_cells_per_dim ({mass_cells_per_dim})"
        )
    if direction is None:
        direction = dynamics.effort_upper / np.diag(mass_bound)
        direction = direction / direction.max()
    direction = np.asarray(direction, dtype=float)
    q_box, v_box = _cell_boxes(q_min, q_max, v_max, cells_per_dim)
    alpha = float(
        inner_acceleration_scale(dynamics, q_box, v_box, direction, mass_bound=mass_bound).min()
    )
    if alpha <= 0.0:
        raise ValueError(
            "eq. (3.12) certifies no acceleration on the state box: the torque limits cannot "
            "hold the plant against gravity and Coriolis forces everywhere; shrink the box"
        )
    a_max = alpha * direction
    accel_down = accel_up = a_max
    edges = down_cells = up_cells = None
    num_cells = int(q_box.shape[1])
    if position_cells is not None:
        q_box, v_box, cell_index = _state_cells(q_min, q_max, v_max, position_cells, cells_per_dim)
        beta, phi, scale = _authority_scales(dynamics, mass, q_box, v_box)
        scale_down, scale_up = _directional_scales(dynamics, mass, q_box, v_box, beta, phi, scale)
        edges = [np.linspace(q_min[i], q_max[i], position_cells + 1) for i in range(n)]
        down_cells, up_cells = [], []
        for i in range(n):
            cells = [cell_index[i] == c for c in range(position_cells)]
            down = np.nextafter(np.array([scale_down[m].min() for m in cells]) * beta[i], -np.inf)
            up = np.nextafter(np.array([scale_up[m].min() for m in cells]) * phi[i], -np.inf)
            down_cells.append(np.minimum.accumulate(down[::-1])[::-1])  # suffix minimum
            up_cells.append(np.minimum.accumulate(up))  # prefix minimum
        accel_down = np.array([d.max() for d in down_cells])
        accel_up = np.array([u.max() for u in up_cells])
        a_max = np.minimum(
            np.array([d.min() for d in down_cells]), np.array([u.min() for u in up_cells])
        )
        num_cells = int(q_box.shape[1])
    elif asymmetric:
        beta, phi, scale = _authority_scales(dynamics, mass, q_box, v_box)
        s = float(np.nextafter(scale.min(), -np.inf))
        accel_down = np.nextafter(s * beta, -np.inf)
        accel_up = np.nextafter(s * phi, -np.inf)
        a_max = np.minimum(accel_down, accel_up)
    largest = np.maximum(accel_down, accel_up)
    w_max = _effective_disturbance_bound(
        dynamics, mass_cells, q_box, v_box, inverse_bound, largest, v_max, d_max, dt
    )
    if np.any(w_max >= a_max):
        raise ValueError(
            f"the effective disturbance bound {w_max} reaches the authority {a_max}: reduce dt "
            f"({dt}) or the torque disturbance ({d_max})"
        )
    limits = JointLimits(q_min, q_max, v_max, a_max)
    # chapter 2's condition holds on an interval of authorities: check the extreme ones
    satisfied = all(
        np.all(discrete_time_condition(JointLimits(q_min, q_max, v_max, a), dt, w_max).satisfied)
        for a in (a_max, largest)
    )
    if edges is not None:
        _check_end_cells(edges, a_max, largest, w_max, v_max, dt)
    return CertifiedInvariantSet(
        limits=limits,
        w_max=w_max,
        dt=dt,
        torque_disturbance=d_max,
        alpha=alpha,
        direction=direction,
        num_cells=num_cells,
        condition_satisfied=bool(satisfied),
        seconds=time.perf_counter() - start,
        accel_down=np.array(accel_down, dtype=float),
        accel_up=np.array(accel_up, dtype=float),
        authority_edges=edges,
        down_cells=down_cells,
        up_cells=up_cells,
    )


def _check_end_cells(edges, a_min, a_largest, w_max, v_max, dt) -> None:
    """Step 4 of :func:`certify_invariant_set`: the first and last position cells must be wider
    than ``eps`` plus one step's motion."""
    reach = a_largest + w_max
    eps = (dt * reach) ** 2 / (2.0 * (a_min - w_max))
    motion = dt * v_max + 0.5 * dt**2 * reach
    for i, e in enumerate(edges):
        needed = eps[i] + motion[i]
        if min(e[1] - e[0], e[-1] - e[-2]) <= needed:
            raise ValueError(
                f"joint {i}: position cells of width {e[1] - e[0]:.3g} rad are too narrow for "
                f"the position-dependent certificate (need > {needed:.3g} rad): use fewer "
                "position_cells or a shorter dt"
            )


def _state_cells(q_min, q_max, v_max, q_cells: int, v_cells: int):
    """State cells with ``q_cells`` per joint position and ``v_cells`` per velocity, and each
    cell's position index per joint (shape ``(n, cells)``)."""
    n = q_min.size
    q_edges = [np.linspace(q_min[i], q_max[i], q_cells + 1) for i in range(n)]
    v_edges = [np.linspace(-v_max[i], v_max[i], v_cells + 1) for i in range(n)]
    axes = [np.arange(q_cells)] * n + [np.arange(v_cells)] * n
    idx = [g.ravel() for g in np.meshgrid(*axes, indexing="ij")]
    q_lo = np.stack([q_edges[i][idx[i]] for i in range(n)])
    q_hi = np.stack([q_edges[i][idx[i] + 1] for i in range(n)])
    v_lo = np.stack([v_edges[i][idx[n + i]] for i in range(n)])
    v_hi = np.stack([v_edges[i][idx[n + i] + 1] for i in range(n)])
    return Interval(q_lo, q_hi), Interval(v_lo, v_hi), np.stack(idx[:n])


def _box_feasible(m_lo, m_hi, h: Interval, tau_min, tau_max, down, up) -> np.ndarray:
    """Per cell: do all commands in ``prod_j [-down_j, up_j]`` (shape ``(n, cells)``) need
    torques within the limits for every ``M`` in ``[m_lo, m_hi]`` and ``h`` in the enclosure?"""
    lo, hi = m_lo[:, :, None], m_hi[:, :, None]
    d, u = down[None, :, :], up[None, :, :]
    corners = np.stack([lo * u, hi * u, -lo * d, -hi * d])  # [corner, row i, col j, cell]
    highest = corners.max(axis=0).sum(axis=1)
    lowest = corners.min(axis=0).sum(axis=1)
    return np.all((highest + h.hi <= tau_max) & (lowest + h.lo >= tau_min), axis=0)


def _directional_scales(dynamics, mass, q_box, v_box, beta, phi, scale, iterations: int = 40):
    """Per cell, ``(s_down, s_up) >= scale``: the box ``prod_j [-s_down beta_j, s_up phi_j]``
    stays torque-feasible on the cell. Coordinate ascent by bisection (``s_down`` first, since
    it brakes the approach to ``q_max``; then ``s_up``); every accepted value is feasible."""
    m_lo = mass.lo.min(axis=-1)
    m_hi = mass.hi.max(axis=-1)
    h = dynamics.bias_enclosure(q_box, v_box)
    tau_min = dynamics.effort_lower[:, None]
    tau_max = dynamics.effort_upper[:, None]
    # the closed-form scale sits on the constraint; back off so rounding keeps it feasible
    s_down = scale * (1.0 - 1e-9)
    s_up = s_down.copy()

    def feasible(sd, su):
        return _box_feasible(m_lo, m_hi, h, tau_min, tau_max, sd * beta[:, None], su * phi[:, None])

    for which in ("down", "up"):
        low = (s_down if which == "down" else s_up).copy()
        high = low * 1e3 + 1.0
        for _ in range(iterations):
            mid = 0.5 * (low + high)
            ok = feasible(mid, s_up) if which == "down" else feasible(s_down, mid)
            low = np.where(ok, mid, low)
            high = np.where(ok, high, mid)
        if which == "down":
            s_down = low
        else:
            s_up = low
    if not np.all(feasible(s_down, s_up)):
        raise RuntimeError("directional authority scales lost feasibility: an interval bug")
    return s_down, s_up


def _authority_scales(dynamics, mass: Interval, q_box: Interval, v_box: Interval):
    """``(beta, phi, scale)``: every command in ``prod_j [-s beta_j, s phi_j]`` needs torques
    within the limits at every state of cell ``c`` when ``s <= scale[c]``.

    Shape: ``beta_i = min (h_lo_i - tau_min_i) / M_hi_ii``, ``phi_i = min (tau_max_i - h_hi_i) /
    M_hi_ii`` over all cells (one joint alone). On a cell, ``s P_i + h_hi_i <= tau_max_i`` and
    ``h_lo_i - s N_i >= tau_min_i`` with ``P_i`` (``N_i``) the largest (most negative)
    ``sum_j M_ij u_j`` over the interval ``M`` and the box ``u_j in [-beta_j, phi_j]``.
    """
    m_lo = mass.lo.min(axis=-1)
    m_hi = mass.hi.max(axis=-1)
    h = dynamics.bias_enclosure(q_box, v_box)
    tau_min = dynamics.effort_lower[:, None]
    tau_max = dynamics.effort_upper[:, None]
    diag = np.diag(m_hi)[:, None]
    beta = np.min((h.lo - tau_min) / diag, axis=1)
    phi = np.min((tau_max - h.hi) / diag, axis=1)
    if np.any(beta <= 0.0) or np.any(phi <= 0.0):
        raise ValueError(
            "the torque limits cannot hold the plant against gravity on the whole state box "
            f"(per-joint authorities down {beta}, up {phi}); shrink the box"
        )
    corners_up = np.stack([m_lo * phi, m_hi * phi, -m_lo * beta, -m_hi * beta])
    corners_down = np.stack([m_lo * beta, m_hi * beta, -m_lo * phi, -m_hi * phi])
    push_up = corners_up.max(axis=0).sum(axis=1)[:, None]  # P_i per unit s
    push_down = corners_down.max(axis=0).sum(axis=1)[:, None]  # N_i per unit s
    scale = np.minimum(
        ((tau_max - h.hi) / push_up).min(axis=0), ((h.lo - tau_min) / push_down).min(axis=0)
    )
    return beta, phi, np.nextafter(scale, -np.inf)


def _position_cells(q_min, q_max, cells_per_dim: int) -> Interval:
    n = q_min.size
    edges = [np.linspace(q_min[i], q_max[i], cells_per_dim + 1) for i in range(n)]
    idx = [g.ravel() for g in np.meshgrid(*([np.arange(cells_per_dim)] * n), indexing="ij")]
    lo = np.stack([edges[i][idx[i]] for i in range(n)])
    hi = np.stack([edges[i][idx[i] + 1] for i in range(n)])
    return Interval(lo, hi)


def _effective_disturbance_bound(
    dynamics, mass_cells, q_box, v_box, inverse_bound, a_max, v_max, d_max, dt
) -> np.ndarray:
    """Bound of ``|w|`` (same for every joint) from step 2 of :func:`certify_invariant_set`.

    ``|M^-1|`` is bounded elementwise (``inverse_bound``, :func:`inverse_mass_bound`), so
    ``|w| <= |M^-1| m`` with ``m`` the elementwise bound of the bracket. The motion within one
    step needs a bound ``A`` of the realized acceleration. Start from the crude
    ``A_0 = max(|M^-1| (|tau_max| + |h| + d))`` and tighten it to ``A = max(a_max + w(A))``
    while that is smaller: if ``max(a_max + w(A)) < A`` then ``|qdd| < A`` through the whole step
    (at a first time ``|qdd|`` reached ``A`` the bound derived from ``|qdd| <= A`` would give
    ``< A``: continuity), so ``w(A)`` is valid.
    """
    n = dynamics.num_dofs
    bias = dynamics.bias_enclosure(q_box, v_box)
    zero_v = Interval(np.zeros_like(mass_cells.lo))
    dmass = dynamics.derivative_enclosures(mass_cells, zero_v)[0].mag().max(axis=-1)
    _, dh_dq_box, dh_dv_box = dynamics.derivative_enclosures(q_box, v_box)
    dh_dq = dh_dq_box.mag().max(axis=-1)  # [j, row]
    dh_dv = dh_dv_box.mag().max(axis=-1)

    def bound(accel: float) -> np.ndarray:
        dq = dt * v_max + 0.5 * dt**2 * accel
        dv = np.full(n, dt * accel)
        mismatch = (
            np.einsum("jrc,j,c->r", dmass, dq, a_max)  # |M(q_k) - M(q)| |u|
            + np.einsum("jr,j->r", dh_dq, dq)
            + np.einsum("jr,j->r", dh_dv, dv)
            + d_max
        )
        return np.nextafter(inverse_bound @ mismatch, np.inf)

    tau_room = np.abs(dynamics.effort_upper)[:, None] + bias.mag() + d_max[:, None]
    accel = float(np.max(inverse_bound @ tau_room))
    w = bound(accel)
    for _ in range(20):
        candidate = float(np.max(a_max + w)) * (1.0 + 1e-6)
        if candidate >= accel:
            break
        w_candidate = bound(candidate)
        if np.max(a_max + w_candidate) >= candidate:
            break
        accel, w = candidate, w_candidate
    return w


# ---------------------------------------------------------------------------------------------
# Brute force on a coarse grid
# ---------------------------------------------------------------------------------------------


def brute_force_viable(
    dynamics: PlantIntervalDynamics,
    q_min,
    q_max,
    v_max,
    points_per_dim: int = 7,
    dt: float = 2e-3,
    horizon: float = 3.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid states (``points_per_dim^(2n)``) and whether each is viable by brute force: full
    braking with saturated torques (three strategies: every joint braked as hard as the
    torques allow, proportional braking, and per joint the deceleration that just stops at the
    limit ahead, each through inverse dynamics and saturation) simulated with semi-implicit Euler; a state counts as
    viable if some strategy stops it (``|v| < 1e-3``) within the limits and can then hold it.
    This is an inner estimate of the true kernel (other strategies might save more states).
    Returns ``(q, v, viable)`` with ``q, v`` of shape ``(N, n)``."""
    n = dynamics.num_dofs
    q_min = np.broadcast_to(np.asarray(q_min, dtype=float), (n,))
    q_max = np.broadcast_to(np.asarray(q_max, dtype=float), (n,))
    v_max = np.broadcast_to(np.asarray(v_max, dtype=float), (n,))
    axes = [np.linspace(q_min[i], q_max[i], points_per_dim) for i in range(n)]
    axes += [np.linspace(-v_max[i], v_max[i], points_per_dim) for i in range(n)]
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    q0, v0 = grid[:, :n], grid[:, n:]
    tau_max = dynamics.effort_upper[:, None]
    viable = np.zeros(len(grid), dtype=bool)
    for strategy in ("full", "proportional", "just_enough"):
        q, v = q0.T.copy(), v0.T.copy()
        ok = np.ones(len(grid), dtype=bool)
        stopped = np.zeros(len(grid), dtype=bool)
        for _ in range(int(horizon / dt)):
            mass = np.moveaxis(dynamics.mass_matrix(q), -1, 0)
            h = dynamics.bias(q, v)
            if strategy == "just_enough":
                # per joint, the constant deceleration that stops exactly at the limit ahead
                gap = np.where(v > 0.0, q_max[:, None] - q, q - q_min[:, None])
                desired = -v * np.abs(v) / (2.0 * np.maximum(gap, 1e-6)) - 5.0 * v
            else:
                desired = -(1e3 if strategy == "full" else 20.0) * v
            tau = np.clip(np.einsum("bij,jb->ib", mass, desired) + h, -tau_max, tau_max)
            qdd = np.linalg.solve(mass, (tau - h).T[..., None])[..., 0].T
            v = v + dt * qdd
            q = q + dt * v
            ok &= np.all((q >= q_min[:, None] - 1e-9) & (q <= q_max[:, None] + 1e-9), axis=0)
            ok &= np.all(np.abs(v) <= v_max[:, None] + 1e-9, axis=0)
            stopped |= ok & np.all(np.abs(v) < 1e-3, axis=0)
            if np.all(stopped | ~ok):
                break
        # holding at rest needs |h(q, 0)| <= tau_max
        hold = np.all(np.abs(dynamics.bias(q, np.zeros_like(q))) <= tau_max, axis=0)
        viable |= ok & stopped & hold
    return q0, v0, viable
