"""Outward-rounded interval arithmetic and interval enclosures of a MultibodyPlant's dynamics.

Two interval engines, one purpose each (see docs/kernels.md):

* :class:`Interval`, a small vectorized numpy type: every bound is rounded outward by one ulp
  (``numpy.nextafter``) after each operation, libm functions by two. It evaluates thousands of
  boxes in one call, which is what branch-and-bound and cell decompositions need.
* mpmath's ``iv`` context (directed rounding at any precision) re-checks the few numbers a
  certificate rests on (:func:`mp_interval`, used by ``synthesis.kernels`` to verify results).

:class:`PlantIntervalDynamics` takes a ``MultibodyPlant`` (float), converts it to
``MultibodyPlant_[Expression]`` with ``ToSymbolic()``, asks Drake for the symbolic mass matrix
``M(q)``, bias term ``C(q, v) v`` and gravity ``tau_g(q)``, and compiles each expression tree once
into Python code that runs on floats, numpy arrays or :class:`Interval` alike. So the enclosures
come from the plant itself, not from hand-written formulas.

Convention (thesis eq. 3.1): ``tau = M(q) qdd + h(q, v)`` with ``h = C(q, v) v - tau_g(q)``, the
sign Drake uses for ``CalcGravityGeneralizedForces`` (``tau_g`` is the generalized force *of*
gravity, so the thesis' ``g(q)`` is ``-tau_g``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import ClassVar

import numpy as np
from mpmath import iv
from pydrake.symbolic import Expression, ExpressionKind, MakeVectorVariable

_TWO_PI = 2.0 * math.pi
_FOUR_EPS = 4.0 * float(np.finfo(float).eps)


def _down(x: np.ndarray, steps: int = 1) -> np.ndarray:
    for _ in range(steps):
        x = np.nextafter(x, -np.inf)
    return x


def _up(x: np.ndarray, steps: int = 1) -> np.ndarray:
    for _ in range(steps):
        x = np.nextafter(x, np.inf)
    return x


class Interval:
    """A vectorized closed interval ``[lo, hi]`` (numpy arrays of one broadcast shape).

    Arithmetic rounds outward, so the result encloses the exact range of the operation over the
    operand boxes (for ``+ - * /`` and integer powers exactly; for ``sin``/``cos``/``sqrt``
    under libm's documented error of at most one ulp, covered by a two-ulp widening).
    """

    __slots__ = ("hi", "lo")
    __array_priority__ = 1000  # numpy scalars on the left defer to our operators

    def __init__(self, lo, hi=None):
        lo_arr = np.asarray(lo, dtype=float)
        hi_arr = lo_arr if hi is None else np.asarray(hi, dtype=float)
        lo_arr, hi_arr = np.broadcast_arrays(lo_arr, hi_arr)
        if np.any(lo_arr > hi_arr):
            bad = np.flatnonzero(lo_arr > hi_arr)[0]
            raise ValueError(
                f"interval lower bound {lo_arr.flat[bad]} exceeds upper bound {hi_arr.flat[bad]}; "
                "need lo <= hi"
            )
        self.lo = np.array(lo_arr)
        self.hi = np.array(hi_arr)

    @classmethod
    def _raw(cls, lo: np.ndarray, hi: np.ndarray) -> Interval:
        out = object.__new__(cls)
        out.lo = lo
        out.hi = hi
        return out

    # ---- inspection ------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        return self.lo.shape

    @property
    def mid(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def width(self) -> np.ndarray:
        return self.hi - self.lo

    def mag(self) -> np.ndarray:
        """Largest absolute value in the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def contains(self, x, *, atol: float = 0.0) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return (self.lo - atol <= x) & (x <= self.hi + atol)

    def __getitem__(self, index) -> Interval:
        return Interval._raw(self.lo[index], self.hi[index])

    def __repr__(self) -> str:
        return f"Interval(lo={self.lo!r}, hi={self.hi!r})"

    # ---- arithmetic ------------------------------------------------------------------------
    @staticmethod
    def _coerce(other) -> Interval:
        if isinstance(other, Interval):
            return other
        value = np.asarray(other, dtype=float)
        return Interval._raw(value, value)

    def __add__(self, other) -> Interval:
        o = Interval._coerce(other)
        return Interval._raw(_down(self.lo + o.lo), _up(self.hi + o.hi))

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval._raw(-self.hi, -self.lo)

    def __sub__(self, other) -> Interval:
        o = Interval._coerce(other)
        return Interval._raw(_down(self.lo - o.hi), _up(self.hi - o.lo))

    def __rsub__(self, other) -> Interval:
        return Interval._coerce(other) - self

    def __mul__(self, other) -> Interval:
        o = Interval._coerce(other)
        with np.errstate(over="ignore", invalid="ignore"):
            products = np.stack(
                np.broadcast_arrays(self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
            )
        # 0 * inf would be nan; in a product of bounded factors it only arises as 0 * (huge).
        products = np.where(np.isnan(products), 0.0, products)
        return Interval._raw(_down(products.min(axis=0)), _up(products.max(axis=0)))

    __rmul__ = __mul__

    def reciprocal(self) -> Interval:
        """``1 / [lo, hi]``; an interval containing 0 maps to the whole extended line
        (the thesis' division rule, Sec. 3.2.2, taken as one enclosing interval)."""
        straddles = (self.lo <= 0.0) & (self.hi >= 0.0)
        with np.errstate(divide="ignore"):
            lo = np.where(straddles, -np.inf, _down(1.0 / self.hi))
            hi = np.where(straddles, np.inf, _up(1.0 / self.lo))
        return Interval._raw(lo, hi)

    def __truediv__(self, other) -> Interval:
        o = Interval._coerce(other)
        straddles = (o.lo <= 0.0) & (o.hi >= 0.0)
        safe_lo = np.where(straddles, 1.0, o.lo)
        safe_hi = np.where(straddles, 1.0, o.hi)
        with np.errstate(over="ignore"):  # overflow to inf is the correct outward bound
            quotients = np.stack(
                np.broadcast_arrays(
                    self.lo / safe_lo, self.lo / safe_hi, self.hi / safe_lo, self.hi / safe_hi
                )
            )
        lo = np.where(straddles, -np.inf, _down(quotients.min(axis=0)))
        hi = np.where(straddles, np.inf, _up(quotients.max(axis=0)))
        return Interval._raw(lo, hi)

    def __rtruediv__(self, other) -> Interval:
        return Interval._coerce(other) / self

    def __pow__(self, exponent) -> Interval:
        return ipow(self, exponent)


def ipow(x: Interval, exponent) -> Interval:
    """``x ** exponent`` for a constant exponent (integers for any sign of ``x``)."""
    x = Interval._coerce(x)
    if isinstance(exponent, Interval):
        if np.all(exponent.lo == exponent.hi):
            exponent = float(exponent.lo.flat[0]) if exponent.lo.size else 0.0
        else:
            raise ValueError("interval exponents are not supported; got a non-constant exponent")
    p = float(exponent)
    if p == 0.0:
        return Interval._raw(np.ones_like(x.lo), np.ones_like(x.hi))
    if p.is_integer():
        n = int(p)
        if n < 0:
            return ipow(x, -n).reciprocal()
        lo_p, hi_p = x.lo**n, x.hi**n
        if n % 2 == 1:
            # odd powers are monotone; numpy's integer power is a product chain: widen per factor
            return Interval._raw(_down(lo_p, n), _up(hi_p, n))
        contains_zero = (x.lo <= 0.0) & (x.hi >= 0.0)
        lo = np.where(contains_zero, 0.0, _down(np.minimum(lo_p, hi_p), n))
        return Interval._raw(lo, _up(np.maximum(lo_p, hi_p), n))
    if np.any(x.lo < 0.0):
        raise ValueError(f"non-integer power {p} of an interval reaching below 0 ({x.lo.min()})")
    return iexp(ilog(x) * p)


def _contains_point_mod_2pi(lo: np.ndarray, hi: np.ndarray, phase: float) -> np.ndarray:
    """Does ``[lo, hi]`` contain some ``phase + 2 k pi``? Errs towards yes (safe for enclosures)."""
    slack = _FOUR_EPS * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    k0 = np.floor((lo - phase) / _TWO_PI)
    hit = np.zeros(lo.shape, dtype=bool)
    for dk in (0.0, 1.0, 2.0):
        point = phase + (k0 + dk) * _TWO_PI
        hit |= (point >= lo - slack) & (point <= hi + slack)
    return hit | (hi - lo >= _TWO_PI)


def _periodic(x: Interval, fn: Callable, max_phase: float, min_phase: float) -> Interval:
    x = Interval._coerce(x)
    a, b = fn(x.lo), fn(x.hi)
    lo = _down(np.minimum(a, b), 2)
    hi = _up(np.maximum(a, b), 2)
    lo = np.where(_contains_point_mod_2pi(x.lo, x.hi, min_phase), -1.0, np.maximum(lo, -1.0))
    hi = np.where(_contains_point_mod_2pi(x.lo, x.hi, max_phase), 1.0, np.minimum(hi, 1.0))
    return Interval._raw(lo, hi)


def isin(x: Interval) -> Interval:
    return _periodic(x, np.sin, 0.5 * math.pi, -0.5 * math.pi)


def icos(x: Interval) -> Interval:
    return _periodic(x, np.cos, 0.0, math.pi)


def isqrt(x: Interval) -> Interval:
    x = Interval._coerce(x)
    if np.any(x.lo < 0.0):
        raise ValueError(f"sqrt of an interval reaching below 0 (lower bound {x.lo.min()})")
    return Interval._raw(np.maximum(_down(np.sqrt(x.lo), 2), 0.0), _up(np.sqrt(x.hi), 2))


def iexp(x: Interval) -> Interval:
    x = Interval._coerce(x)
    return Interval._raw(np.maximum(_down(np.exp(x.lo), 2), 0.0), _up(np.exp(x.hi), 2))


def ilog(x: Interval) -> Interval:
    x = Interval._coerce(x)
    if np.any(x.lo <= 0.0):
        raise ValueError(f"log of an interval reaching 0 or below (lower bound {x.lo.min()})")
    return Interval._raw(_down(np.log(x.lo), 2), _up(np.log(x.hi), 2))


def iabs(x: Interval) -> Interval:
    x = Interval._coerce(x)
    contains_zero = (x.lo <= 0.0) & (x.hi >= 0.0)
    lo = np.where(contains_zero, 0.0, np.minimum(np.abs(x.lo), np.abs(x.hi)))
    return Interval._raw(lo, x.mag())


def mp_interval(lo: float, hi: float | None = None):
    """An mpmath ``iv.mpf`` interval (directed rounding), for re-checking certificates."""

    return iv.mpf([lo, lo if hi is None else hi])


# ---- compiling Drake symbolic expressions ------------------------------------------------------


class _NumericOps:
    """Operations on floats / numpy arrays (the plant's values at points)."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    log = staticmethod(np.log)
    abs = staticmethod(np.abs)

    @staticmethod
    def pow(x, p):
        return np.power(x, p)


class _IntervalOps:
    """The same operations on :class:`Interval` (outward rounded)."""

    sin = staticmethod(isin)
    cos = staticmethod(icos)
    sqrt = staticmethod(isqrt)
    exp = staticmethod(iexp)
    log = staticmethod(ilog)
    abs = staticmethod(iabs)
    pow = staticmethod(ipow)


NUMERIC_OPS = _NumericOps()
INTERVAL_OPS = _IntervalOps()


class ExpressionCompiler:
    """Turns ``pydrake.symbolic.Expression`` trees into one Python function of a variable list.

    Shared subtrees (Drake repeats ``sin(q(0))`` and whole products) become one temporary each;
    the generated code only uses ``+ - * /`` and ``ops.<fn>``, so it evaluates on floats, numpy
    arrays and :class:`Interval` by passing :data:`NUMERIC_OPS` or :data:`INTERVAL_OPS`.
    """

    _UNARY: ClassVar[dict[str, str]] = {
        "Sin": "sin",
        "Cos": "cos",
        "Sqrt": "sqrt",
        "Exp": "exp",
        "Log": "log",
        "Abs": "abs",
    }

    def __init__(self, variables: Sequence):
        self._index = {var.get_id(): i for i, var in enumerate(variables)}
        self._lines: list[str] = []
        self._memo: dict[str, str] = {}

    def _emit(self, code: str) -> str:
        if code in self._memo:
            return self._memo[code]
        name = f"t{len(self._lines)}"
        self._lines.append(f"    {name} = {code}")
        self._memo[code] = name
        return name

    def _visit(self, expr) -> str:

        if isinstance(expr, int | float):
            return repr(float(expr))
        if not isinstance(expr, Expression):
            expr = Expression(expr)
        kind = expr.get_kind()
        if kind == ExpressionKind.Constant:
            return repr(float(expr.Evaluate()))
        if kind == ExpressionKind.Var:
            var = next(iter(expr.GetVariables()))
            if var.get_id() not in self._index:
                raise ValueError(f"expression uses variable {var} that is not in the argument list")
            return f"x[{self._index[var.get_id()]}]"
        _, args = expr.Unapply()
        name = kind.name
        if name == "Add":
            terms = [self._visit(a) for a in args]
            return self._emit("(" + " + ".join(terms) + ")")
        if name == "Mul":
            factors = [self._visit(a) for a in args]
            return self._emit("(" + " * ".join(factors) + ")")
        if name == "Div":
            return self._emit(f"({self._visit(args[0])} / {self._visit(args[1])})")
        if name == "Pow":
            base, exponent = args
            if not isinstance(exponent, int | float):
                if exponent.get_kind() != ExpressionKind.Constant:
                    raise ValueError(f"only constant exponents are supported, got {exponent}")
                exponent = float(exponent.Evaluate())
            return self._emit(f"ops.pow({self._visit(base)}, {float(exponent)!r})")
        if name in self._UNARY:
            return self._emit(f"ops.{self._UNARY[name]}({self._visit(args[0])})")
        raise ValueError(f"expression kind {name} is not supported by the interval compiler")

    def compile(self, expressions: Sequence) -> Callable:
        """``fn(x, ops) -> list`` of the expressions' values at ``x`` (indexable by variable)."""
        outputs = [self._visit(e) for e in expressions]
        source = "def _fn(x, ops):\n" + "\n".join(self._lines)
        source += "\n    return [" + ", ".join(outputs) + "]\n"
        namespace: dict = {}
        exec(compile(source, "<compiled-expressions>", "exec"), namespace)
        fn = namespace["_fn"]
        fn.source = source
        return fn


@dataclasses.dataclass(frozen=True)
class IntervalBox:
    """A batch of state boxes: ``q`` and ``v`` are :class:`Interval` of shape ``(n, batch...)``."""

    q: Interval
    v: Interval


class PlantIntervalDynamics:
    """Interval (and point) evaluation of ``M(q)`` and ``h(q, v)`` for any ``MultibodyPlant``.

    The plant's symbolic ``M``, ``C v`` and ``tau_g`` are computed once (``ToSymbolic``) and
    compiled; evaluation then costs a few numpy operations per expression node for a whole batch.
    """

    def __init__(self, plant):

        if plant.num_velocities() != plant.num_positions():
            raise ValueError(
                f"need one velocity per position (revolute/prismatic joints); the plant has "
                f"{plant.num_positions()} positions and {plant.num_velocities()} velocities"
            )
        self.num_dofs = n = plant.num_positions()
        symbolic = plant.ToSymbolic()
        context = symbolic.CreateDefaultContext()
        q = MakeVectorVariable(n, "q")
        v = MakeVectorVariable(n, "v")
        symbolic.SetPositions(context, q)
        symbolic.SetVelocities(context, v)
        mass = symbolic.CalcMassMatrix(context)
        coriolis = symbolic.CalcBiasTerm(context)
        gravity = symbolic.CalcGravityGeneralizedForces(context)
        # elementwise on Expressions (numpy's object-array subtraction raises spurious warnings)
        bias = np.array([coriolis[i] - gravity[i] for i in range(n)], dtype=object)
        variables = list(q) + list(v)
        self.mass_expressions = mass
        self.bias_expressions = bias
        self._variables = variables
        self._mass_fn = ExpressionCompiler(variables).compile(list(mass.ravel()))
        self._bias_fn = ExpressionCompiler(variables).compile(list(bias))
        self._derivative_fn = None  # compiled on first use (derivatives of M and h)
        self.effort_lower = np.asarray(plant.GetEffortLowerLimits(), dtype=float)
        self.effort_upper = np.asarray(plant.GetEffortUpperLimits(), dtype=float)

    # ---- points ------------------------------------------------------------------------------
    def _point_args(self, q, v) -> list:
        q = np.asarray(q, dtype=float)
        v = np.zeros_like(q) if v is None else np.asarray(v, dtype=float)
        if q.shape[0] != self.num_dofs or v.shape != q.shape:
            raise ValueError(
                f"q and v need shape ({self.num_dofs}, ...); got {q.shape} and {v.shape}"
            )
        return [q[i] for i in range(self.num_dofs)] + [v[i] for i in range(self.num_dofs)]

    def mass_matrix(self, q) -> np.ndarray:
        """``M(q)`` at points, shape ``(n, n, batch...)``."""
        args = self._point_args(q, None)
        values = np.broadcast_arrays(*self._mass_fn(args, NUMERIC_OPS), args[0])[:-1]
        return np.stack(values).reshape((self.num_dofs, self.num_dofs, *np.shape(args[0])))

    def bias(self, q, v) -> np.ndarray:
        """``h(q, v) = C(q, v) v - tau_g(q)`` at points, shape ``(n, batch...)``."""
        args = self._point_args(q, v)
        values = np.broadcast_arrays(*self._bias_fn(args, NUMERIC_OPS), args[0])[:-1]
        return np.stack(values)

    # ---- boxes -------------------------------------------------------------------------------
    def _box_args(self, q: Interval, v: Interval | None) -> list:
        if q.shape[0] != self.num_dofs:
            raise ValueError(f"q box needs leading dimension {self.num_dofs}; got {q.shape}")
        if v is None:
            v = Interval(np.zeros_like(q.lo))
        return [q[i] for i in range(self.num_dofs)] + [v[i] for i in range(self.num_dofs)]

    @staticmethod
    def _stack(values: list, shape: tuple[int, ...]) -> Interval:
        los = [np.broadcast_to(Interval._coerce(x).lo, shape) for x in values]
        his = [np.broadcast_to(Interval._coerce(x).hi, shape) for x in values]
        return Interval._raw(np.stack(los), np.stack(his))

    def _natural_mass(self, q: Interval, v: Interval | None = None) -> Interval:
        args = self._box_args(q, v)
        out = self._stack(self._mass_fn(args, INTERVAL_OPS), args[0].shape)
        n = self.num_dofs
        return Interval._raw(
            out.lo.reshape((n, n, *out.shape[1:])), out.hi.reshape((n, n, *out.shape[1:]))
        )

    def _natural_bias(self, q: Interval, v: Interval) -> Interval:
        args = self._box_args(q, v)
        return self._stack(self._bias_fn(args, INTERVAL_OPS), args[0].shape)

    def derivative_enclosures(self, q: Interval, v: Interval) -> tuple[Interval, ...]:
        """Enclosures of ``dM/dq_j`` (shape ``(n, n, n, batch)``, index ``[j, row, col]``),
        ``dh/dq_j`` and ``dh/dv_j`` (``(n, n, batch)``, index ``[j, row]``) over the box(es),
        from Drake's symbolic ``Differentiate`` of the same expressions."""
        n = self.num_dofs
        if self._derivative_fn is None:
            q_vars, v_vars = self._variables[:n], self._variables[n:]
            exprs = [m.Differentiate(x) for x in q_vars for m in self.mass_expressions.ravel()]
            exprs += [h.Differentiate(x) for x in q_vars for h in self.bias_expressions]
            exprs += [h.Differentiate(x) for x in v_vars for h in self.bias_expressions]
            self._derivative_fn = ExpressionCompiler(self._variables).compile(exprs)
        args = self._box_args(q, v)
        out = self._stack(self._derivative_fn(args, INTERVAL_OPS), args[0].shape)
        batch = out.shape[1:]
        k = n * n * n
        dmass = out[:k]
        dh_dq = out[k : k + n * n]
        dh_dv = out[k + n * n :]
        return (
            Interval._raw(dmass.lo.reshape((n, n, n, *batch)), dmass.hi.reshape((n, n, n, *batch))),
            Interval._raw(dh_dq.lo.reshape((n, n, *batch)), dh_dq.hi.reshape((n, n, *batch))),
            Interval._raw(dh_dv.lo.reshape((n, n, *batch)), dh_dv.hi.reshape((n, n, *batch))),
        )

    def mass_matrix_enclosure(self, q: Interval, *, centered: bool = True) -> Interval:
        """An interval matrix containing ``M(q)`` for every ``q`` in the box(es),
        shape ``(n, n, batch...)``.

        Drake's expressions repeat ``sin``/``cos`` of the same angle, so plain (natural) interval
        evaluation overestimates (dependency). ``centered`` intersects it with the mean-value
        form ``M(q_mid) + sum_j dM/dq_j(Q) (Q_j - q_mid_j)``, whose overestimation shrinks
        quadratically with the box width; both are enclosures, so their intersection is one.
        """
        natural = self._natural_mass(q)
        if not centered:
            return natural
        mid = Interval(q.mid)
        at_mid = self._natural_mass(mid)
        zero_v = Interval(np.zeros_like(q.lo))
        dmass, _, _ = self.derivative_enclosures(q, zero_v)
        offset = q - mid
        spread = at_mid
        for j in range(self.num_dofs):
            spread = spread + dmass[j] * offset[j]
        return _intersect(natural, spread)

    def bias_enclosure(self, q: Interval, v: Interval, *, centered: bool = True) -> Interval:
        """An interval vector containing ``h(q, v)`` over the box(es), shape ``(n, batch...)``
        (natural evaluation intersected with the mean-value form, as for ``M``)."""
        natural = self._natural_bias(q, v)
        if not centered:
            return natural
        q_mid, v_mid = Interval(q.mid), Interval(v.mid)
        spread = self._natural_bias(q_mid, v_mid)
        _, dh_dq, dh_dv = self.derivative_enclosures(q, v)
        q_off, v_off = q - q_mid, v - v_mid
        for j in range(self.num_dofs):
            spread = spread + dh_dq[j] * q_off[j] + dh_dv[j] * v_off[j]
        return _intersect(natural, spread)


def inverse_mass_bound(mass: Interval) -> np.ndarray:
    """Elementwise bound of ``|M^-1|`` for every matrix of an interval matrix, per box
    (shape ``(n, n, batch)``), or ``inf`` where it cannot be certified.

    With ``X`` the float inverse of the midpoint, ``X M = I + F`` and ``|F| <= E`` (interval
    products, rounded outward), ``M^-1 = (I + F)^-1 X``; when ``e = ||E||_inf < 1``,
    ``|(I + F)^-1| <= I + e / (1 - e) 11^T`` (every entry of ``E^k`` is at most ``e^k``).
    """
    n = mass.shape[0]
    mid = np.moveaxis(mass.mid, (0, 1), (-2, -1))
    approx_inverse = np.linalg.inv(mid)  # (batch, n, n)
    x = np.moveaxis(approx_inverse, (-2, -1), (0, 1))  # (n, n, batch)
    product = None
    rows = []
    for r in range(n):
        row = []
        for c in range(n):
            product = Interval(0.0)
            for k in range(n):
                product = product + Interval(x[r, k]) * mass[k, c]
            row.append(product - (1.0 if r == c else 0.0))
        rows.append(row)
    f_mag = np.stack([np.stack([rows[r][c].mag() for c in range(n)]) for r in range(n)])
    e = _up(f_mag.sum(axis=1).max(axis=0))  # ||E||_inf per box
    scale = np.where(e < 1.0, _up(e / np.where(e < 1.0, _down(1.0 - e), 1.0)), np.inf)
    abs_x = np.abs(x)
    column_sums = _up(abs_x.sum(axis=0))  # (n, batch): sum_k |X_kc|
    bound = _up(abs_x + scale[None, None, :] * column_sums[None, :, :])
    return np.where(np.isfinite(scale)[None, None, :], bound, np.inf)


def _intersect(a: Interval, b: Interval) -> Interval:
    lo = np.maximum(a.lo, b.lo)
    hi = np.minimum(a.hi, b.hi)
    if np.any(lo > hi):
        raise RuntimeError("two enclosures of one function are disjoint: an interval bug")
    return Interval._raw(lo, hi)


def inner_acceleration_scale(
    dynamics: PlantIntervalDynamics,
    q: Interval,
    v: Interval,
    direction: np.ndarray,
    tau_min: np.ndarray | None = None,
    tau_max: np.ndarray | None = None,
    *,
    torque_margin: np.ndarray | float = 0.0,
    mass_bound: np.ndarray | None = None,
) -> np.ndarray:
    """Largest ``alpha`` of eq. (3.12) such that every acceleration in ``[-alpha a, alpha a]``
    needs torques within ``[tau_min + margin, tau_max - margin]`` at every state of the box(es).

    ``M_bar`` is the elementwise largest ``|M_ij|`` over the box, so ``M qdd`` ranges within
    ``+-M_bar a alpha``; with ``h`` in ``[h_lo, h_hi]`` eq. (3.12) reads
    ``M_bar a alpha + h_hi <= tau_max`` and ``-M_bar a alpha + h_lo >= tau_min`` per joint.
    Returns ``alpha`` per box (shape ``batch...``); ``0`` where even ``qdd = 0`` is not certified
    (gravity not compensable), so the caller sees the failure instead of a clamp.
    The bound is rounded down, so the certificate survives the final division.
    ``mass_bound``: an ``(n, n)`` bound of ``|M_ij|`` valid on every box (e.g. computed on finer
    position cells, since ``M`` depends on ``q`` only); by default it is enclosed per box.
    """
    n = dynamics.num_dofs
    a = np.asarray(direction, dtype=float).reshape(n, *([1] * (q.lo.ndim - 1)))
    if np.any(a <= 0.0):
        raise ValueError(
            f"the acceleration direction a must be positive per joint; got {direction}"
        )
    lower = dynamics.effort_lower if tau_min is None else np.asarray(tau_min, dtype=float)
    upper = dynamics.effort_upper if tau_max is None else np.asarray(tau_max, dtype=float)
    shape = (n, *([1] * (q.lo.ndim - 1)))
    margin = np.broadcast_to(np.asarray(torque_margin, dtype=float), (n,)).reshape(shape)
    lower = lower.reshape(shape) + margin
    upper = upper.reshape(shape) - margin
    if mass_bound is None:
        m_bar = dynamics.mass_matrix_enclosure(q).mag()
    else:
        m_bar = np.broadcast_to(
            np.asarray(mass_bound, dtype=float).reshape(n, n, *([1] * (q.lo.ndim - 1))),
            (n, n, *q.lo.shape[1:]),
        )
    h = dynamics.bias_enclosure(q, v)
    demand = _up(np.einsum("ij...,j...->i...", m_bar, np.broadcast_to(a, q.lo.shape)), 2)
    room_up = _down(upper - h.hi)
    room_down = _down(h.lo - lower)
    room = np.minimum(room_up, room_down)
    alpha = _down(room / demand)
    alpha = np.where(room < 0.0, 0.0, alpha)
    return alpha.min(axis=0)


def inner_acceleration_bounds_1dof(
    dynamics: PlantIntervalDynamics,
    q: Interval,
    v: Interval,
    tau_min: float | None = None,
    tau_max: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations feasible at *every* state of each 1-DOF box: ``(qdd_low, qdd_high)`` with
    ``qdd_low = max over box of (tau_min - h) / M`` and ``qdd_high = min over box of
    (tau_max - h) / M`` (the asymmetric, 1-DOF form of eq. 3.12 used by Alg. 5)."""
    if dynamics.num_dofs != 1:
        raise ValueError(f"needs a 1-DOF plant; this one has {dynamics.num_dofs} DOFs")
    lower = float(dynamics.effort_lower[0] if tau_min is None else tau_min)
    upper = float(dynamics.effort_upper[0] if tau_max is None else tau_max)
    mass = dynamics.mass_matrix_enclosure(q)[0, 0]
    h = dynamics.bias_enclosure(q, v)[0]
    if np.any(mass.lo <= 0.0):
        raise ValueError("the mass matrix enclosure reaches 0: boxes too large to bound M^-1")
    qdd_high = ((upper - h) / mass).lo  # guaranteed reachable upward everywhere in the box
    qdd_low = ((lower - h) / mass).hi  # guaranteed reachable downward everywhere in the box
    return qdd_low, qdd_high
