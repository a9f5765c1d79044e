"""Robust viability bounds on joint accelerations (thesis chapter 2, Alg. 1-4).

A joint is an ideal discrete-time double integrator: the command ``u`` is held for one control
period ``dt`` and an unknown disturbance ``w`` in ``[-w_max, w_max]``, also constant over the
period, is added to it::

    q(t) = q + t v + t^2 / 2 (u + w),   v(t) = v + t (u + w),   t in [0, dt].

:func:`acceleration_bounds` returns ``[lb, ub]`` such that every ``u`` in it keeps, for every
disturbance, the position inside ``[q_min, q_max]`` at every instant of the step, the velocity
inside ``[-v_max, v_max]``, and the next state inside the robust viability kernel (2.7): the states
from which braking with the reduced authority ``a_max - w_max`` stops the joint before a bound.
Everything is vectorized over joints (and over any leading batch dimensions).

Design choices (see docs/viability.md for the derivations and the seed's errors):

* Every lower bound is the mirror image of an upper bound, ``lb(q, v) = -ub(-q, -v)`` with the
  limits mirrored, so the bounds are exactly mirror-symmetric and conflict handling never favours
  one side.
* The command range stays ``[-a_max, a_max]`` (untightened, as in the thesis): ``a_max`` is the
  actuator's authority for the command; the disturbance acts on top of it, so ``u + w`` may exceed
  ``a_max``. The kernel and the bounds account for the disturbance, not the actuator clamp.
* The discrete-time condition (2.28) is checked in its corrected form: the thesis' (2.16)-(2.18)
  drop a factor 2 on the ``w^2 / (a_max - w)`` term (and print the inequality reversed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from robust_dexterity.models.checks import check_positive

METHODS = ("naive", "viability", "robust")
DISTURBANCES = ("random", "max", "min", "sign")

# States within this distance (rad or rad/s) of the kernel count as inside it, so one rounding
# error on an active bound does not switch a safe trajectory to the emergency brake of Alg. 4.
KERNEL_TOLERANCE = 1e-9
# Floor for q_max - q in -v^2 / (2 (q_max - q)): far below any meaningful gap, large enough that
# the quotient cannot overflow for any physical velocity.
_TINY_GAP = 1e-150


def _as_float_array(name: str, value) -> np.ndarray:
    array = np.atleast_1d(np.asarray(value, dtype=float))
    if array.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {array.shape}")
    return array


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Per-joint limits: position ``[q_min, q_max]`` (rad), speed ``v_max`` (rad/s), acceleration
    ``a_max`` (rad/s^2), the symmetric velocity and acceleration bounds of the thesis (2.1).

    Scalars and arrays broadcast to 1-D float arrays of one common length.
    """

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray

    @classmethod
    def from_limits(cls, limits) -> JointLimits:
        """The validated limits of any object with ``q_min``, ``q_max``, ``v_max``, ``a_max``
        (for example ``models.baxter.ArmLimits``)."""
        return cls(limits.q_min, limits.q_max, limits.v_max, limits.a_max)

    def __post_init__(self) -> None:
        names = ("q_min", "q_max", "v_max", "a_max")
        arrays = [_as_float_array(n, getattr(self, n)) for n in names]
        try:
            arrays = np.broadcast_arrays(*arrays)
        except ValueError as err:
            shapes = ", ".join(f"{n} {a.shape}" for n, a in zip(names, arrays, strict=True))
            raise ValueError(f"joint limits have incompatible lengths: {shapes}") from err
        for name, array in zip(names, arrays, strict=True):
            array = np.array(array, dtype=float)  # own, contiguous copy
            bad = np.flatnonzero(~np.isfinite(array))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"joint {i}: {name} = {array[i]} must be finite")
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        for name in ("v_max", "a_max"):
            array = getattr(self, name)
            bad = np.flatnonzero(array <= 0.0)
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"joint {i}: {name} = {array[i]} must be > 0")
        bad = np.flatnonzero(self.q_min >= self.q_max)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"joint {i}: q_min = {self.q_min[i]} must be < q_max = {self.q_max[i]}"
            )

    @property
    def n_joints(self) -> int:
        return int(self.q_min.size)

    def mirrored(self) -> JointLimits:
        """The limits seen by the joint ``-q``: ``[-q_max, -q_min]``, same speeds and accelerations."""
        return JointLimits(-self.q_max, -self.q_min, self.v_max, self.a_max)

    def select(self, index) -> JointLimits:
        """Limits of a subset of joints (an index, slice or index array)."""
        idx = np.atleast_1d(np.arange(self.n_joints)[index])
        return JointLimits(self.q_min[idx], self.q_max[idx], self.v_max[idx], self.a_max[idx])


def _disturbance_bound(limits: JointLimits, w_max) -> np.ndarray:
    w = _as_float_array("w_max", w_max)
    try:
        w = np.broadcast_to(w, limits.a_max.shape)
    except ValueError as err:
        raise ValueError(
            f"w_max has {w.size} entries but there are {limits.n_joints} joints"
        ) from err
    bad = np.flatnonzero(~np.isfinite(w) | (w < 0.0) | (w >= limits.a_max))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"joint {i}: w_max = {w[i]} must be finite and in [0, a_max) = [0, {limits.a_max[i]})"
        )
    return w


def _check_dt(dt: float) -> float:
    return check_positive("dt", dt, "s")  # the control period


# --------------------------------------------------------------------------------------------
# Membership in the robust viability kernel (2.5)-(2.7)
# --------------------------------------------------------------------------------------------


def max_viable_velocity(q, limits: JointLimits, w_max=0.0) -> np.ndarray:
    """(2.5): the largest velocity from which braking with ``a_max - w_max`` stops before
    ``q_max``; ``nan`` above ``q_max``."""
    w = _disturbance_bound(limits, w_max)
    gap = limits.q_max - np.asarray(q, dtype=float)
    root = np.sqrt(2.0 * (limits.a_max - w) * np.maximum(gap, 0.0))
    return np.where(gap >= 0.0, root, np.nan)


def is_viable(q, v, limits: JointLimits, w_max=0.0, tol: float = 0.0) -> np.ndarray:
    """Membership in the robust kernel (2.7), braking authority ``a_max - w_max``.

    ``tol`` widens every inequality by that amount (rad and rad/s; the position gaps inside the
    square roots too); 0 is the exact kernel.
    """
    w = _disturbance_bound(limits, w_max)
    return _is_viable(np.asarray(q, dtype=float), np.asarray(v, dtype=float), limits, w, tol)


def _is_viable(q, v, limits: JointLimits, w: np.ndarray, tol: float) -> np.ndarray:
    braking = 2.0 * (limits.a_max - w)
    # The tolerance widens the position gaps as well: near the corners sqrt(2 B gap) turns the
    # rounding of q into a much larger velocity error.
    v_up = np.sqrt(braking * np.maximum(limits.q_max - q + tol, 0.0))
    v_down = np.sqrt(braking * np.maximum(q - limits.q_min + tol, 0.0))
    return (
        (q >= limits.q_min - tol)
        & (q <= limits.q_max + tol)
        & (np.abs(v) <= limits.v_max + tol)
        & (v <= v_up + tol)
        & (v >= -v_down - tol)
    )


# --------------------------------------------------------------------------------------------
# Upper bounds of each inequality; the lower bounds are their mirror images
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class UpperBoundTerms:
    """The upper acceleration bound of each inequality of Alg. 3 (commands, disturbance included)."""

    position: np.ndarray  # Alg. 1 with the worst disturbance (2.37)-(2.40)
    velocity: np.ndarray  # (2.45)
    viability: np.ndarray  # Alg. 2, the next state in the robust kernel (2.46)-(2.52)
    actuator: np.ndarray  # a_max, untightened

    def combined(self) -> np.ndarray:
        return np.minimum(
            np.minimum(self.position, self.velocity), np.minimum(self.viability, self.actuator)
        )


def _effective_upper(gap, v, braking, dt):
    """Upper bounds on the effective acceleration ``a = u + w`` from the position inequality
    (Alg. 1, upper half) and the viability inequality (Alg. 2, upper half), sharing their terms;
    ``gap = q_max - q``, ``braking`` the kernel's braking authority ``a_max - w_max``.

    Returns ``(position, viability)``.
    """
    stop = v * (-1.0 / dt)  # (2.37), (2.48): below it the velocity changes sign in the step
    end_gap = gap - dt * v  # q_max - (q + dt v)
    vv = v * v
    # Position, all t in [0, dt]. At the step's end (2.40):
    at_step_end = end_gap * (2.0 / dt**2)
    # (2.39): the peak inside the step stays below q_max. At q >= q_max with v > 0 no
    # acceleration avoids leaving the bound: the floored gap makes the term hugely negative
    # (clipped to -a_max later; such states are outside the kernel). v == 0 never uses it.
    peak_inside = vv * -0.5 / np.maximum(gap, _TINY_GAP)
    # For v > 0 the feasible set is {a <= min(a1, a2)} U {a1 <= a <= a3}, and a3 >= a1 <=>
    # a2 >= a1 <=> 2 gap >= dt v: the half-line up to a3 when a3 >= a1 (">=" so q == q_max,
    # v == 0 gives 0), else up to a2 (then a2 < a1, so min(a1, a2) = a2).
    must_turn = (v > 0.0) & (at_step_end < stop)
    position = np.where(must_turn, peak_inside, at_step_end)
    # Viability (2.46)-(2.52): v+ <= sqrt(2 braking (q_max - q+)). The left side increases and
    # the right side decreases with a, so the feasible set is a half-line ending at -v/dt (next
    # velocity <= 0) or at the larger root of a a^2 + b a + c = 0 (Alg. 2).
    a = dt * dt
    b = v * (2.0 * dt) + braking * a
    c = vv - 2.0 * braking * end_gap
    discriminant = b * b - (4.0 * a) * c
    # Without real roots (discriminant < 0) the clamped "root" is -b / 2a = -v/dt - braking/2,
    # below -v/dt, so the maximum falls back to -v/dt as Alg. 2 does.
    root = (np.sqrt(np.maximum(discriminant, 0.0)) - b) * (0.5 / a)
    return position, np.maximum(stop, root)


def _naive_upper(gap, v, v_max, a_max, dt):
    """(1.2) upper half, corrected: ``min(a_max, (v_max - v)/dt, 2 (q_max - q - dt v)/dt^2)``.
    The text prints ``v_max`` for ``a_max`` and ``-v_max - v`` for ``v_max - v``."""
    return np.minimum(np.minimum(a_max, (v_max - v) / dt), (2.0 / dt**2) * (gap - dt * v))


def upper_bound_terms(q, v, limits: JointLimits, dt: float, w_max=0.0) -> UpperBoundTerms:
    """Each inequality's upper bound (the region maps of Figs. 2.4 and 2.5 show which one binds).

    Worst disturbance for every upper inequality is ``+w_max`` (all are monotone in ``u + w``),
    so each bound on ``u + w`` becomes a bound on ``u`` by subtracting it (2.39), (2.40), (2.44).
    """
    dt = _check_dt(dt)
    w = _disturbance_bound(limits, w_max)
    q, v = _check_state(q, v)
    position, viability = _effective_upper(limits.q_max - q, v, limits.a_max - w, dt)
    return UpperBoundTerms(
        position=position - w,
        velocity=(limits.v_max - v) / dt - w,
        viability=viability - w,
        actuator=np.broadcast_to(limits.a_max, np.broadcast(q, v, limits.a_max).shape),
    )


# --------------------------------------------------------------------------------------------
# Alg. 3 + Alg. 4
# --------------------------------------------------------------------------------------------


def escape_acceleration(q, v, limits: JointLimits) -> np.ndarray:
    """Alg. 4: full brake ``-a_max`` above ``q_max`` or moving up inside the bounds, ``+a_max``
    below ``q_min`` or moving down. Written so it is mirror-symmetric; a state at rest inside the
    bounds is always viable and gets 0."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    inside = (q >= limits.q_min) & (q <= limits.q_max)
    direction = np.where(q > limits.q_max, -1.0, np.where(q < limits.q_min, 1.0, 0.0))
    direction = np.where(inside, -np.sign(v), direction)
    return direction * limits.a_max


def _check_state(q, v):
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise ValueError(f"state must be finite, got q = {q}, v = {v}")
    return q, v


class _BoundsEvaluator:
    """Alg. 3 + 4 for one (limits, dt, w_max, method), vectorized over joints.

    Upper and lower bounds are computed in one pass over the stacked joint ``[q, -q]`` with the
    mirrored limits, so ``lb(q, v) = -ub(-q, -v)`` holds exactly and no side is favoured.

    :meth:`reference` is the formulation (any batch shape, every method). One state of the
    ``viability`` or ``robust`` method, the case of a control loop, takes the compiled hot path
    of :mod:`synthesis.viability_kernel`: the same floating-point operations in the same order,
    so the same bits (at 14 joints numpy's per-call dispatch, not the arithmetic, is the cost).
    """

    def __init__(self, limits: JointLimits, dt: float, w: np.ndarray, method: str):
        self.limits = limits
        self.n = limits.n_joints
        self.dt = dt
        self.method = method
        if method == "viability":
            w = np.zeros_like(limits.a_max)  # Del Prete 2018: nominal kernel, no disturbance
        elif method == "naive":
            w = np.zeros_like(limits.a_max)  # (1.2) ignores the disturbance
        self.w = w
        self.bound_s = np.concatenate([limits.q_max, -limits.q_min])  # "q_max" of each side
        self.v_max_s = np.concatenate([limits.v_max, limits.v_max])
        self.a_max_s = np.concatenate([limits.a_max, limits.a_max])
        self.w_s = np.concatenate([w, w])
        self.braking_s = self.a_max_s - self.w_s  # (2.5): the worst-case braking authority
        self.two_braking_s = 2.0 * self.braking_s
        self._kernel = None
        if method != "naive":
            from robust_dexterity.synthesis import viability_kernel  # Numba: compiled on first use

            self._kernel = viability_kernel
            self._side = viability_kernel.side_constants(
                self.bound_s, self.v_max_s, self.a_max_s, self.w_s, self.braking_s, dt
            )
            self._scalar = viability_kernel.scalar_constants(dt, _TINY_GAP, KERNEL_TOLERANCE)

    def __call__(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        kernel, n = self._kernel, self.n
        if kernel is not None and q.ndim <= 1 and v.ndim <= 1:
            # A scalar broadcasts to every joint, as in the reference.
            q = np.full(n, q) if q.ndim == 0 else q
            v = np.full(n, v) if v.ndim == 0 else v
        if kernel is not None and q.shape == (n,) and v.shape == (n,):
            upper = np.empty(2 * n)
            status = kernel.upper_bounds(q, v, self._side, self._scalar, upper)
            if status == kernel.OK:
                return -upper[n:], upper[:n]
            if status == kernel.NOT_FINITE:
                raise ValueError(f"state must be finite, got q = {q}, v = {v}")
        return self.reference(q, v)

    def reference(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """The bounds in their plain stacked formulation, for any batch shape."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        n = self.n
        if q.shape != (n,) or v.shape != (n,):
            shape = np.broadcast_shapes(q.shape, v.shape)
            if n == 1 and shape and shape[-1] != 1:
                # One joint: any array of states is a batch; joints go on a new last axis.
                lb, ub = self.reference(q[..., np.newaxis], v[..., np.newaxis])
                return lb[..., 0], ub[..., 0]
            shape = np.broadcast_shapes(shape, (n,))
            q = np.broadcast_to(q, shape)
            v = np.broadcast_to(v, shape)
        stacked = np.concatenate([q, -q, v, -v], axis=-1)
        if not np.isfinite(stacked).all():
            raise ValueError(f"state must be finite, got q = {q}, v = {v}")
        q_s, v_s = stacked[..., : 2 * n], stacked[..., 2 * n :]
        dt = self.dt
        gap = self.bound_s - q_s
        if self.method == "naive":
            upper = _naive_upper(gap, v_s, self.v_max_s, self.a_max_s, dt)
            upper = np.maximum(upper, -self.a_max_s)
            lb, ub = -upper[..., n:], upper[..., :n]
            conflict = lb > ub
            if conflict.any():
                brake = escape_acceleration(q, v, self.limits)
                lb = np.where(conflict, brake, lb)
                ub = np.where(conflict, brake, ub)
            return lb, ub
        # Alg. 3 on the effective acceleration u + w, minus the worst disturbance +w.
        position, viability = _effective_upper(gap, v_s, self.braking_s, dt)
        effective = np.minimum(np.minimum(position, (self.v_max_s - v_s) / dt), viability)
        # The command range stays [-a_max, a_max]; on the kernel -a_max <= upper holds in exact
        # arithmetic, the lower clip only removes rounding.
        upper = np.maximum(np.minimum(effective - self.w_s, self.a_max_s), -self.a_max_s)
        return self._resolve(q, v, -upper[..., n:], upper[..., :n], self._inside(gap, v_s))

    def _inside(self, gap, v_s) -> np.ndarray:
        """Kernel (2.7) on both sides at once: gap >= 0 and v <= min(v_max, sqrt(2 B gap)),
        each widened by the tolerance (in position too: sqrt is ill-conditioned at the corners).
        """
        widened_gap = np.maximum(gap + KERNEL_TOLERANCE, 0.0)
        return (gap >= -KERNEL_TOLERANCE) & (
            v_s
            <= np.minimum(self.v_max_s, np.sqrt(self.two_braking_s * widened_gap))
            + KERNEL_TOLERANCE
        )

    def _resolve(self, q, v, lb, ub, inside_s) -> tuple[np.ndarray, np.ndarray]:
        """Crossed sides meet halfway; states outside the kernel get Alg. 4."""
        n = self.n
        # Within rounding of the kernel boundary the two sides can cross by an ulp: meet halfway
        # (symmetric). Under (2.28) no larger crossing exists on the kernel (tested).
        crossed = lb > ub
        if crossed.any():
            middle = 0.5 * (lb + ub)
            lb = np.where(crossed, middle, lb)
            ub = np.where(crossed, middle, ub)
        viable = inside_s[..., :n] & inside_s[..., n:]
        if not viable.all():
            brake = escape_acceleration(q, v, self.limits)  # Alg. 4, never overwritten
            lb = np.where(viable, lb, brake)
            ub = np.where(viable, ub, brake)
        return lb, ub


_EVALUATORS: dict[tuple, tuple[JointLimits, _BoundsEvaluator]] = {}
_MAX_EVALUATORS = 64


def _evaluator(limits, dt, w_max, method, check_condition) -> _BoundsEvaluator:
    if method not in METHODS:
        raise ValueError(f"method = {method!r}; valid: {', '.join(METHODS)}")
    if not isinstance(limits, JointLimits):
        raise ValueError(f"limits must be a JointLimits, got {type(limits).__name__}")
    w_bytes = np.asarray(w_max, dtype=float).tobytes()
    key = (id(limits), float(dt), w_bytes, method, bool(check_condition))
    hit = _EVALUATORS.get(key)
    if hit is not None and hit[0] is limits:  # limits are immutable; identity is enough
        return hit[1]
    dt = _check_dt(dt)
    w = _disturbance_bound(limits, w_max)
    if method == "robust" and check_condition:
        check_discrete_time_condition(limits, dt, w)
    evaluator = _BoundsEvaluator(limits, dt, w, method)
    if len(_EVALUATORS) >= _MAX_EVALUATORS:
        _EVALUATORS.pop(next(iter(_EVALUATORS)))
    _EVALUATORS[key] = (limits, evaluator)  # keeping limits alive keeps its id unique
    return evaluator


def acceleration_bounds(
    q,
    v,
    limits: JointLimits,
    dt: float,
    w_max=0.0,
    method: str = "robust",
    *,
    check_condition: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Command bounds ``(lb, ub)`` for joints at position ``q`` and velocity ``v``.

    ``method``:
      * ``"naive"``: (1.2), ignores the disturbance; conflicting bounds become the brake of Alg. 4.
      * ``"viability"``: Del Prete et al. 2018 (Alg. 3 with ``w_max = 0``, nominal kernel,
        Alg. 4 outside it); ignores ``w_max``.
      * ``"robust"``: Alg. 3 with ``w_max``; Alg. 4 outside the robust kernel.

    ``q`` and ``v`` have the joints on the last axis (any leading batch shape; scalars
    broadcast to every joint); with one joint, any array of states is a batch. ``dt`` must be
    the period the plant holds the command for (no ``1.01 dt`` margins). ``check_condition``
    raises if ``w_max`` breaks the discrete-time condition (2.28), under which the guarantee
    (``lb <= ub`` on the whole kernel) holds. The set-up (validation, condition check, stacked
    limits) is cached per (limits, dt, w_max, method).
    """
    return _evaluator(limits, dt, w_max, method, check_condition)(q, v)


def _reference_acceleration_bounds(
    q,
    v,
    limits: JointLimits,
    dt: float,
    w_max=0.0,
    method: str = "robust",
    *,
    check_condition: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`acceleration_bounds` through the plain formulation only, never the hot path (the
    oracle of tests/test_viability_fast_path.py; slower for one state, the same bits)."""
    return _evaluator(limits, dt, w_max, method, check_condition).reference(q, v)


@dataclass(frozen=True)
class DiscreteTimeCondition:
    """Admissible disturbance ratios ``alpha = w_max / a_max`` per joint, Section 2.3.2.

    ``alpha_1``, ``alpha_2``: the roots (2.22) of the thesis' position condition (2.19)/(2.21)
    (kept to reproduce the thesis' numbers (2.29)-(2.31)). ``alpha_position``: the exact position
    condition, ``q_max - q_min >= dt^2 (a_max + 2 w + 2 w^2 / (a_max - w))`` (the thesis' (2.16)
    drops the factor 2 on the last term), solved for ``alpha``. ``alpha_3``: the velocity
    condition (2.27). ``admissible_ratio = min(alpha_position, 1/3, alpha_3)`` is what is checked;
    ``admissible_ratio_thesis = min(alpha_1, 1/3, alpha_3)`` is (2.28) as printed.
    """

    alpha_1: np.ndarray
    alpha_2: np.ndarray
    alpha_3: np.ndarray
    alpha_position: np.ndarray
    admissible_ratio: np.ndarray
    admissible_ratio_thesis: np.ndarray
    binding: tuple[str, ...]  # per joint: "position", "one third" or "velocity"
    ratio: np.ndarray  # the requested w_max / a_max
    satisfied: np.ndarray  # per joint, the three conditions hold for the requested w_max


def _position_condition_margin(limits: JointLimits, dt: float, w: np.ndarray) -> np.ndarray:
    """``q_max - q_min - dt^2 (a_max + 2 w + 2 w^2/(a_max - w))``, >= 0 when it holds."""
    a = limits.a_max
    return (limits.q_max - limits.q_min) - dt**2 * (a + 2.0 * w + 2.0 * w * w / (a - w))


def discrete_time_condition(limits: JointLimits, dt: float, w_max=0.0) -> DiscreteTimeCondition:
    """The admissible disturbance ratios of Section 2.3.2 and whether ``w_max`` satisfies them."""
    dt = _check_dt(dt)
    w = _disturbance_bound(limits, w_max)
    a = limits.a_max
    k2 = (a * dt) ** 2  # (2.23)
    range_term = a * (limits.q_max - limits.q_min)
    s = k2 + range_term
    disc = np.maximum(s * s - 4.0 * k2 * (range_term - k2), 0.0)
    alpha_1 = (s - np.sqrt(disc)) / (2.0 * k2)  # (2.22)
    alpha_2 = (s + np.sqrt(disc)) / (2.0 * k2)
    alpha_3 = (limits.v_max - dt * a) / (dt * a)  # (2.27)
    # Exact: (q_max - q_min)(a - w) >= dt^2 a (a + w)  <=>  alpha <= (r - a dt^2) / (r + a dt^2).
    r = limits.q_max - limits.q_min
    alpha_position = (r - a * dt**2) / (r + a * dt**2)
    candidates = np.stack([alpha_position, np.full_like(a, 1.0 / 3.0), alpha_3])
    names = ("position", "one third", "velocity")
    binding = tuple(names[i] for i in np.argmin(candidates, axis=0))
    admissible = candidates.min(axis=0)
    admissible_thesis = np.minimum(np.minimum(alpha_1, 1.0 / 3.0), alpha_3)
    satisfied = (
        (w <= a / 3.0)
        & (limits.v_max >= dt * (a + w))
        & (_position_condition_margin(limits, dt, w) >= 0.0)
    )
    return DiscreteTimeCondition(
        alpha_1=alpha_1,
        alpha_2=alpha_2,
        alpha_3=alpha_3,
        alpha_position=alpha_position,
        admissible_ratio=admissible,
        admissible_ratio_thesis=admissible_thesis,
        binding=binding,
        ratio=w / a,
        satisfied=satisfied,
    )


def check_discrete_time_condition(limits: JointLimits, dt: float, w_max=0.0) -> None:
    """Raises ``ValueError`` naming the joint, ``w_max``, the limit and the condition that fails.

    Checked as: ``w_max <= a_max / 3`` (2.14); ``v_max >= dt (a_max + w_max)`` (2.9)-(2.10);
    ``q_max - q_min >= dt^2 (a_max + 2 w_max + 2 w_max^2 / (a_max - w_max))`` (2.17), corrected.
    """
    dt = _check_dt(dt)
    w = _disturbance_bound(limits, w_max)
    a = limits.a_max
    checks = (
        (w <= a / 3.0, "w_max <= a_max / 3 (2.14)", a / 3.0, "a_max / 3"),
        (
            limits.v_max >= dt * (a + w),
            "v_max >= dt (a_max + w_max) (2.10)",
            limits.v_max / dt - a,
            "v_max / dt - a_max",
        ),
        (
            _position_condition_margin(limits, dt, w) >= 0.0,
            "q_max - q_min >= dt^2 (a_max + 2 w_max + 2 w_max^2 / (a_max - w_max)) (2.17)",
            a * discrete_time_condition(limits, dt, 0.0).alpha_position,
            "the largest w_max this position range allows",
        ),
    )
    for ok, text, limit, limit_name in checks:
        bad = np.flatnonzero(~ok)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"joint {i}: w_max = {w[i]:.6g} breaks the discrete-time condition {text}: "
                f"{limit_name} = {limit[i]:.6g} (q in [{limits.q_min[i]:.6g}, "
                f"{limits.q_max[i]:.6g}], v_max = {limits.v_max[i]:.6g}, "
                f"a_max = {a[i]:.6g}, dt = {dt:.6g}); the robust guarantee needs a smaller "
                "w_max or a shorter dt"
            )


# --------------------------------------------------------------------------------------------
# The ideal plant and the disturbances, shared by tests and simulations
# --------------------------------------------------------------------------------------------


def step_double_integrator(q, v, a, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One exact step of ``q'' = a`` with ``a`` (command plus disturbance) held for ``dt``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    return q + dt * v + 0.5 * dt * dt * a, v + dt * a


def max_position_within_step(q, v, a, dt: float) -> np.ndarray:
    """The exact maximum of ``q + t v + t^2 a / 2`` over ``t`` in ``[0, dt]``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    end = q + dt * v + 0.5 * dt * dt * a
    # Interior maximum when decelerating from an upward velocity: t* = -v/a in (0, dt), i.e.
    # 0 < v < -a dt (written without dividing, so a tiny a cannot overflow).
    interior = (v > 0.0) & (v < -a * dt)
    rise = np.divide(v * v, -2.0 * a, out=np.zeros(np.broadcast(q, v, a).shape), where=interior)
    peak = np.where(interior, q + rise, -np.inf)
    return np.maximum(np.maximum(q, end), peak)


def min_position_within_step(q, v, a, dt: float) -> np.ndarray:
    """The exact minimum of ``q + t v + t^2 a / 2`` over ``t`` in ``[0, dt]``."""
    return -max_position_within_step(
        -np.asarray(q, float), -np.asarray(v, float), -np.asarray(a, float), dt
    )


def disturbance(kind: str, w_max, v, rng: np.random.Generator | None = None) -> np.ndarray:
    """One step of disturbance in ``[-w_max, w_max]`` (shape of ``v``).

    ``random``: uniform on the whole interval ``[-w_max, w_max]``; ``max``: ``+w_max``;
    ``min``: ``-w_max``; ``sign``: ``w_max`` times the velocity's sign, pushing along the motion
    (Figs. 2.10, 2.11); at rest it pushes up (``+w_max``).
    """
    v = np.asarray(v, dtype=float)
    w_max = np.broadcast_to(np.asarray(w_max, dtype=float), v.shape)
    if kind == "random":
        if rng is None:
            raise ValueError("the 'random' disturbance needs a numpy Generator (rng=...)")
        return rng.uniform(-1.0, 1.0, size=v.shape) * w_max
    if kind == "max":
        return w_max.copy()
    if kind == "min":
        return -w_max
    if kind == "sign":
        return np.where(v < 0.0, -w_max, w_max)
    raise ValueError(f"disturbance kind = {kind!r}; valid: {', '.join(DISTURBANCES)}")


def disturbance_policy(
    kind: str, w_max, rng: np.random.Generator | None = None
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A callable ``(q, v) -> w`` for :func:`disturbance` of one kind (validated now)."""
    if kind not in DISTURBANCES:
        raise ValueError(f"disturbance kind = {kind!r}; valid: {', '.join(DISTURBANCES)}")
    if kind == "random" and rng is None:
        raise ValueError("the 'random' disturbance needs a numpy Generator (rng=...)")
    return lambda q, v: disturbance(kind, w_max, v, rng)


# --------------------------------------------------------------------------------------------
# Recovery from non-viable states (Alg. 4 rolled out)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EscapeResult:
    """Outcome of applying Alg. 4 from a non-viable state until it re-enters the kernel."""

    recovered: np.ndarray  # per joint
    steps: np.ndarray  # steps until the kernel was re-entered (-1 if not within max_steps)
    message: str


def escape_rollout(
    q,
    v,
    limits: JointLimits,
    dt: float,
    w_max=0.0,
    disturbance_kind: str = "sign",
    max_steps: int = 1000,
    rng: np.random.Generator | None = None,
) -> EscapeResult:
    """Applies the robust bounds (Alg. 4 while outside the kernel) under one disturbance and
    reports whether and when each joint is back in the robust kernel.

    Some states cannot be recovered: e.g. far beyond a bound, the full brake of Alg. 4 under the
    velocity-sign adversary makes every swing across the range larger. Such joints come back with
    ``recovered = False`` and the message says so.
    """
    dt = _check_dt(dt)
    w = _disturbance_bound(limits, w_max)
    push = disturbance_policy(disturbance_kind, w, rng)
    q, v = _check_state(q, v)
    q = np.array(np.broadcast_to(q, np.broadcast(q, v).shape), dtype=float)
    v = np.array(np.broadcast_to(v, q.shape), dtype=float)
    steps = np.where(_is_viable(q, v, limits, w, 0.0), 0, -1)
    for k in range(1, max_steps + 1):
        if np.all(steps >= 0):
            break
        lb, _ = acceleration_bounds(q, v, limits, dt, w, "robust", check_condition=False)
        q, v = step_double_integrator(q, v, lb + push(q, v), dt)
        back = (steps < 0) & _is_viable(q, v, limits, w, 0.0)
        steps = np.where(back, k, steps)
    recovered = steps >= 0
    if np.all(recovered):
        message = f"back in the robust kernel after at most {int(steps.max())} steps"
    else:
        lost = np.flatnonzero(~recovered).tolist()
        message = (
            f"joints {lost} did not return to the robust kernel within {max_steps} steps under "
            f"the {disturbance_kind!r} disturbance: the full brake of Alg. 4 cannot recover them"
        )
    return EscapeResult(recovered=recovered, steps=steps, message=message)


# ------------------------------------------------------------------------------------------------
# The joint-limit violation metric (one home for every study: single joint, Baxter, arm-hand)
# ------------------------------------------------------------------------------------------------

# A violation smaller than this (rad, rad/s) is floating-point round-off, not a violation.
VIOLATION_TOLERANCE = 1e-9


def _column_limits(limits: JointLimits):
    return (
        np.reshape(limits.q_min, (-1, 1)),
        np.reshape(limits.q_max, (-1, 1)),
        np.reshape(limits.v_max, (-1, 1)),
    )


def limit_excess(q, v, limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample position and velocity excess beyond ``limits`` (>= 0), joints x samples."""
    lo, hi, v_max = _column_limits(limits)
    q, v = np.atleast_2d(q), np.atleast_2d(v)
    position = np.maximum(np.maximum(q - hi, lo - q), 0.0)
    velocity = np.maximum(np.abs(v) - v_max, 0.0)
    return position, velocity


def step_violations(q, v, c, limits: JointLimits, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity violations of each control step of the ideal plant ``q'' = c``,
    exact within the step (joints x steps): ``q``, ``v`` have one sample more than ``c``
    (step ``k`` starts at sample ``k`` and holds ``c[:, k]`` until sample ``k + 1``)."""
    q, v, c = np.atleast_2d(q), np.atleast_2d(v), np.atleast_2d(c)
    lo, hi, v_max = _column_limits(limits)
    start, vel = q[:, :-1], v[:, :-1]
    high = max_position_within_step(start, vel, c, dt)
    low = min_position_within_step(start, vel, c, dt)
    position = np.maximum(np.maximum(high - hi, lo - low), 0.0)
    # The velocity is linear within a step: its extreme is at an end.
    speed = np.maximum(np.abs(v[:, :-1]), np.abs(v[:, 1:]))
    velocity = np.maximum(speed - v_max, 0.0)
    return position, velocity


def sampled_step_violations(
    t, q, v, limits: JointLimits, dt: float, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity violations per control step (joints x steps) from samples at times
    ``t`` (a real plant's, between the control instants), each the largest of its step."""
    position_s, velocity_s = limit_excess(q, v, limits)
    n = position_s.shape[0]
    step_of = np.minimum((np.asarray(t) / dt - 1e-9).astype(int), steps - 1)
    step_of = np.maximum(step_of, 0)
    position = np.zeros((n, steps))
    velocity = np.zeros((n, steps))
    np.maximum.at(position.T, step_of, position_s.T)
    np.maximum.at(velocity.T, step_of, velocity_s.T)
    return position, velocity


def violation_summary(position: np.ndarray, velocity: np.ndarray) -> dict:
    """Largest position (rad) and velocity (rad/s) violation, and the control steps in which any
    joint violates either by more than :data:`VIOLATION_TOLERANCE` (joints x steps inputs)."""
    violating = (position > VIOLATION_TOLERANCE) | (velocity > VIOLATION_TOLERANCE)
    return {
        "max_position_violation": float(position.max()),
        "max_velocity_violation": float(velocity.max()),
        "steps_in_violation": int(np.any(violating, axis=0).sum()),
        "steps": int(position.shape[1]),
    }
