"""Outward-rounded interval arithmetic and interval enclosures of a MultibodyPlant's dynamics.

Two interval engines, one purpose each (see docs/kernels.md):

* :class:`Interval`, a small vectorized numpy type: every bound is rounded outward by one ulp
  (``numpy.nextafter``) after each operation, libm functions by two. It evaluates thousands of
  boxes in one call, which is what branch-and-bound and cell decompositions need.
  :class:`ScalarInterval` is its one-box twin on Python floats (the same rounding, op for op),
  for algorithms that analyze one box at a time, where numpy's per-call dispatch on 0-d arrays
  would cost far more than the arithmetic.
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

import functools
import math
from collections.abc import Callable, Sequence
from typing import ClassVar

import numpy as np
from mpmath import iv
from pydrake.symbolic import Expression, ExpressionKind, MakeVectorVariable

_TWO_PI = 2.0 * math.pi
_FOUR_EPS = 4.0 * float(np.finfo(float).eps)
# libm's sin, cos, sqrt, exp, log and pow err by at most one ulp: two ulps outward cover them
_LIBM_ULPS = 2


def _down(x: np.ndarray, steps: int = 1) -> np.ndarray:
    for _ in range(steps):
        x = np.nextafter(x, -np.inf)
    return x


def _up(x: np.ndarray, steps: int = 1) -> np.ndarray:
    for _ in range(steps):
        x = np.nextafter(x, np.inf)
    return x


def _down_float(x: float, steps: int = 1) -> float:
    """:func:`_down` for one Python float (``math.nextafter`` rounds as ``numpy.nextafter``)."""
    for _ in range(steps):
        x = math.nextafter(x, -math.inf)
    return x


def _up_float(x: float, steps: int = 1) -> float:
    for _ in range(steps):
        x = math.nextafter(x, math.inf)
    return x


def _unordered_bounds(lo, hi) -> ValueError:
    return ValueError(f"interval lower bound {lo} exceeds upper bound {hi}; need lo <= hi")


def _disjoint_enclosures() -> RuntimeError:
    return RuntimeError("two enclosures of one function are disjoint: an interval bug")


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
            raise _unordered_bounds(lo_arr.flat[bad], hi_arr.flat[bad])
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

    def intersect(self, other) -> Interval:
        """The common part of two enclosures of one function (so it must not be empty)."""
        o = Interval._coerce(other)
        lo = np.maximum(self.lo, o.lo)
        hi = np.minimum(self.hi, o.hi)
        if np.any(lo > hi):
            raise _disjoint_enclosures()
        return Interval._raw(lo, hi)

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
            # odd powers are monotone; numpy's integer power is pow (libm's, or on AVX-512 CPUs
            # its own SIMD loop, an ulp from libm's): n ulps cover either, as a product chain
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
    lo = _down(np.minimum(a, b), _LIBM_ULPS)
    hi = _up(np.maximum(a, b), _LIBM_ULPS)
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
    return Interval._raw(
        np.maximum(_down(np.sqrt(x.lo), _LIBM_ULPS), 0.0), _up(np.sqrt(x.hi), _LIBM_ULPS)
    )


def iexp(x: Interval) -> Interval:
    x = Interval._coerce(x)
    return Interval._raw(
        np.maximum(_down(np.exp(x.lo), _LIBM_ULPS), 0.0), _up(np.exp(x.hi), _LIBM_ULPS)
    )


def ilog(x: Interval) -> Interval:
    x = Interval._coerce(x)
    if np.any(x.lo <= 0.0):
        raise ValueError(f"log of an interval reaching 0 or below (lower bound {x.lo.min()})")
    return Interval._raw(_down(np.log(x.lo), _LIBM_ULPS), _up(np.log(x.hi), _LIBM_ULPS))


def iabs(x: Interval) -> Interval:
    x = Interval._coerce(x)
    contains_zero = (x.lo <= 0.0) & (x.hi >= 0.0)
    lo = np.where(contains_zero, 0.0, np.minimum(np.abs(x.lo), np.abs(x.hi)))
    return Interval._raw(lo, x.mag())


class ScalarInterval:
    """One closed interval ``[lo, hi]`` of Python floats, rounded exactly as :class:`Interval`
    rounds, operation for operation (``math.nextafter`` steps as ``numpy.nextafter`` does).

    For algorithms that analyze one box at a time, such as the priority queue of
    ``synthesis.kernels.extended_bravo``: on a 0-d :class:`Interval` every bound of every
    operation pays numpy's dispatch (about a microsecond per call), which dwarfs the arithmetic.
    tests/synthesis/test_intervals_scalar.py checks it against :class:`Interval`.
    """

    __slots__ = ("hi", "lo")
    __array_ufunc__ = None  # numpy scalars on the left defer to our reflected operators

    def __init__(self, lo: float, hi: float | None = None):
        lo = float(lo)
        hi = lo if hi is None else float(hi)
        if lo > hi:
            raise _unordered_bounds(lo, hi)
        self.lo = lo
        self.hi = hi

    @classmethod
    def _raw(cls, lo: float, hi: float) -> ScalarInterval:
        out = object.__new__(cls)
        out.lo = lo
        out.hi = hi
        return out

    @staticmethod
    def _coerce(other) -> ScalarInterval:
        if isinstance(other, ScalarInterval):
            return other
        value = float(other)
        return ScalarInterval._raw(value, value)

    # ---- inspection ------------------------------------------------------------------------
    @property
    def mid(self) -> float:
        return 0.5 * (self.lo + self.hi)

    @property
    def width(self) -> float:
        return self.hi - self.lo

    def mag(self) -> float:
        """Largest absolute value in the interval."""
        return max(abs(self.lo), abs(self.hi))

    def contains(self, x: float, *, atol: float = 0.0) -> bool:
        return self.lo - atol <= x <= self.hi + atol

    def intersect(self, other) -> ScalarInterval:
        """The common part of two enclosures of one function (so it must not be empty)."""
        o = ScalarInterval._coerce(other)
        lo = max(self.lo, o.lo)
        hi = min(self.hi, o.hi)
        if lo > hi:
            raise _disjoint_enclosures()
        return ScalarInterval._raw(lo, hi)

    def __repr__(self) -> str:
        return f"ScalarInterval(lo={self.lo!r}, hi={self.hi!r})"

    # ---- arithmetic (the rules of Interval's operators) ------------------------------------
    def __add__(self, other) -> ScalarInterval:
        o = ScalarInterval._coerce(other)
        return ScalarInterval._raw(_down_float(self.lo + o.lo), _up_float(self.hi + o.hi))

    __radd__ = __add__

    def __neg__(self) -> ScalarInterval:
        return ScalarInterval._raw(-self.hi, -self.lo)

    def __sub__(self, other) -> ScalarInterval:
        o = ScalarInterval._coerce(other)
        return ScalarInterval._raw(_down_float(self.lo - o.hi), _up_float(self.hi - o.lo))

    def __rsub__(self, other) -> ScalarInterval:
        return ScalarInterval._coerce(other) - self

    def __mul__(self, other) -> ScalarInterval:
        o = ScalarInterval._coerce(other)
        products = [
            0.0 if p != p else p  # 0 * inf is nan: 0, as in Interval
            for p in (self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        ]
        return ScalarInterval._raw(_down_float(min(products)), _up_float(max(products)))

    __rmul__ = __mul__

    def reciprocal(self) -> ScalarInterval:
        """``1 / [lo, hi]``, the whole extended line if the interval contains 0."""
        if self.lo <= 0.0 <= self.hi:
            return ScalarInterval._raw(-math.inf, math.inf)
        return ScalarInterval._raw(_down_float(1.0 / self.hi), _up_float(1.0 / self.lo))

    def __truediv__(self, other) -> ScalarInterval:
        o = ScalarInterval._coerce(other)
        if o.lo <= 0.0 <= o.hi:
            return ScalarInterval._raw(-math.inf, math.inf)
        quotients = (self.lo / o.lo, self.lo / o.hi, self.hi / o.lo, self.hi / o.hi)
        return ScalarInterval._raw(_down_float(min(quotients)), _up_float(max(quotients)))

    def __rtruediv__(self, other) -> ScalarInterval:
        return ScalarInterval._coerce(other) / self

    def __pow__(self, exponent: float) -> ScalarInterval:
        """``x ** exponent`` for a constant exponent, as :func:`ipow`."""
        p = float(exponent)
        if p == 0.0:
            return ScalarInterval._raw(1.0, 1.0)
        if p.is_integer():
            n = int(p)
            if n < 0:
                return (self**-n).reciprocal()
            lo_p, hi_p = _float_power(self.lo, n), _float_power(self.hi, n)
            if n % 2 == 1:
                return ScalarInterval._raw(_down_float(lo_p, n), _up_float(hi_p, n))
            lo = 0.0 if self.lo <= 0.0 <= self.hi else _down_float(min(lo_p, hi_p), n)
            return ScalarInterval._raw(lo, _up_float(max(lo_p, hi_p), n))
        if self.lo < 0.0:
            raise ValueError(f"non-integer power {p} of an interval reaching below 0 ({self.lo})")
        return (self.log() * p).exp()

    # ---- functions (the rules of isin, icos, isqrt, iexp, ilog, iabs) ----------------------
    def sin(self) -> ScalarInterval:
        return self._periodic(math.sin, 0.5 * math.pi, -0.5 * math.pi)

    def cos(self) -> ScalarInterval:
        return self._periodic(math.cos, 0.0, math.pi)

    def _periodic(self, fn: Callable, max_phase: float, min_phase: float) -> ScalarInterval:
        if self.hi - self.lo >= _TWO_PI:  # a whole period (also keeps infinities from libm)
            return ScalarInterval._raw(-1.0, 1.0)
        a, b = fn(self.lo), fn(self.hi)
        if _float_contains_point_mod_2pi(self.lo, self.hi, min_phase):
            lo = -1.0
        else:
            lo = max(_down_float(min(a, b), _LIBM_ULPS), -1.0)
        if _float_contains_point_mod_2pi(self.lo, self.hi, max_phase):
            hi = 1.0
        else:
            hi = min(_up_float(max(a, b), _LIBM_ULPS), 1.0)
        return ScalarInterval._raw(lo, hi)

    def sqrt(self) -> ScalarInterval:
        if self.lo < 0.0:
            raise ValueError(f"sqrt of an interval reaching below 0 (lower bound {self.lo})")
        return ScalarInterval._raw(
            max(_down_float(math.sqrt(self.lo), _LIBM_ULPS), 0.0),
            _up_float(math.sqrt(self.hi), _LIBM_ULPS),
        )

    def exp(self) -> ScalarInterval:
        return ScalarInterval._raw(
            max(_down_float(_float_exp(self.lo), _LIBM_ULPS), 0.0),
            _up_float(_float_exp(self.hi), _LIBM_ULPS),
        )

    def log(self) -> ScalarInterval:
        if self.lo <= 0.0:
            raise ValueError(f"log of an interval reaching 0 or below (lower bound {self.lo})")
        return ScalarInterval._raw(
            _down_float(math.log(self.lo), _LIBM_ULPS), _up_float(math.log(self.hi), _LIBM_ULPS)
        )

    def abs(self) -> ScalarInterval:
        lo = 0.0 if self.lo <= 0.0 <= self.hi else min(abs(self.lo), abs(self.hi))
        return ScalarInterval._raw(lo, self.mag())


def _float_power(x: float, n: int) -> float:
    """``x ** n`` (``n >= 1``) as numpy computes it on arrays: ``x * x`` for ``n = 2``, libm's
    ``pow`` otherwise (numpy 2's SIMD ``pow`` on AVX-512 CPUs rounds an ulp apart from it at
    times; the n-ulp widening covers both), overflowing to infinity instead of raising."""
    if n == 2:
        return x * x
    try:
        return x**n
    except OverflowError:
        return math.copysign(math.inf, x) if n % 2 == 1 else math.inf


def _float_exp(x: float) -> float:
    """``math.exp`` overflowing to infinity (as ``numpy.exp``) instead of raising."""
    try:
        return math.exp(x)
    except OverflowError:
        return math.inf


def _float_contains_point_mod_2pi(lo: float, hi: float, phase: float) -> bool:
    """:func:`_contains_point_mod_2pi` for one finite interval narrower than a period."""
    slack = _FOUR_EPS * max(1.0, abs(lo), abs(hi))
    k0 = math.floor((lo - phase) / _TWO_PI)
    return any(lo - slack <= phase + (k0 + dk) * _TWO_PI <= hi + slack for dk in (0.0, 1.0, 2.0))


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

    interval = Interval  # the type that enclosures built with these operations are made of
    sin = staticmethod(isin)
    cos = staticmethod(icos)
    sqrt = staticmethod(isqrt)
    exp = staticmethod(iexp)
    log = staticmethod(ilog)
    abs = staticmethod(iabs)
    pow = staticmethod(ipow)


def _scalar_op(method: Callable) -> staticmethod:
    """A :class:`ScalarInterval` method as an ``ops`` function that, like :func:`isin` and the
    other :class:`Interval` functions, also takes a float."""
    return staticmethod(lambda x, *args: method(ScalarInterval._coerce(x), *args))


class _ScalarIntervalOps:
    """The same operations on :class:`ScalarInterval` (one box, same rounding)."""

    interval = ScalarInterval
    sin = _scalar_op(ScalarInterval.sin)
    cos = _scalar_op(ScalarInterval.cos)
    sqrt = _scalar_op(ScalarInterval.sqrt)
    exp = _scalar_op(ScalarInterval.exp)
    log = _scalar_op(ScalarInterval.log)
    abs = _scalar_op(ScalarInterval.abs)
    pow = _scalar_op(ScalarInterval.__pow__)


NUMERIC_OPS = _NumericOps()
INTERVAL_OPS = _IntervalOps()
SCALAR_INTERVAL_OPS = _ScalarIntervalOps()


class ExpressionCompiler:
    """Turns ``pydrake.symbolic.Expression`` trees into one Python function of a variable list.

    Shared subtrees (Drake repeats ``sin(q(0))`` and whole products) become one temporary each;
    the generated code only uses ``+ - * /`` and ``ops.<fn>``, so it evaluates on floats, numpy
    arrays, :class:`Interval` and :class:`ScalarInterval` by passing :data:`NUMERIC_OPS`,
    :data:`INTERVAL_OPS` or :data:`SCALAR_INTERVAL_OPS`.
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


class PlantIntervalDynamics:
    """Interval (and point) evaluation of ``M(q)`` and ``h(q, v)`` for any ``MultibodyPlant``.

    The plant's symbolic ``M``, ``C v`` and ``tau_g`` are computed once (``ToSymbolic``) and
    compiled; evaluation then costs a few numpy operations per expression node for a whole batch
    (:class:`Interval` boxes), or a few float operations for one box (:class:`ScalarInterval`,
    the ``scalar_*`` methods, which give the same numbers).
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
        self.effort_lower = np.asarray(plant.GetEffortLowerLimits(), dtype=float)
        self.effort_upper = np.asarray(plant.GetEffortUpperLimits(), dtype=float)

    # ---- derivatives (compiled on first use) -------------------------------------------------
    @functools.cached_property
    def _mass_slopes(self) -> tuple[Callable, list[int]]:
        """``dM/dq_j`` (blocks of ``n * n`` entries, ``j = 0 .. n-1``) and the argument index
        of each block's variable."""
        n = self.num_dofs
        q_vars = self._variables[:n]
        exprs = [m.Differentiate(x) for x in q_vars for m in self.mass_expressions.ravel()]
        return ExpressionCompiler(self._variables).compile(exprs), list(range(n))

    @functools.cached_property
    def _bias_slopes(self) -> tuple[Callable, list[int]]:
        """``dh/dq_j`` and ``dh/dv_j`` for ``j = 0 .. n-1`` (blocks of ``n`` entries, in that
        interleaved order, the summation order of the mean-value form) and the argument index
        of each block's variable."""
        n = self.num_dofs
        order = [k for j in range(n) for k in (j, n + j)]
        exprs = [h.Differentiate(self._variables[k]) for k in order for h in self.bias_expressions]
        return ExpressionCompiler(self._variables).compile(exprs), order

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

    # ---- enclosures, on per-variable intervals of either type ---------------------------------
    @staticmethod
    def _enclose(values_fn: Callable, slopes, args: list, ops, centered: bool) -> list:
        """Enclosures of the compiled ``values_fn`` entries over the box ``args`` (one interval
        per variable, :class:`Interval` or :class:`ScalarInterval` as ``ops`` says).

        Drake's expressions repeat ``sin``/``cos`` of the same angle, so plain (natural) interval
        evaluation overestimates (dependency). ``centered`` intersects it with the mean-value
        form ``f(mid) + sum_k df/dx_k(box) (x_k - mid_k)``, whose overestimation shrinks
        quadratically with the box width; both are enclosures, so their intersection is one.
        """
        values = values_fn(args, ops)
        natural = [ops.interval._coerce(e) for e in values]
        if not centered or all(isinstance(e, float) for e in values):
            return natural  # constant entries (a single joint's M) cannot be narrowed
        slopes_fn, slope_args = slopes
        mid = [ops.interval(x.mid) for x in args]
        spread = values_fn(mid, ops)
        slope_values = slopes_fn(args, ops)
        m = len(spread)
        for block, k in enumerate(slope_args):
            offset = args[k] - mid[k]
            row = slope_values[block * m : (block + 1) * m]
            spread = [s + d * offset for s, d in zip(spread, row, strict=True)]
        return [e.intersect(s) for e, s in zip(natural, spread, strict=True)]

    def _mass_entries(self, q: list, ops, centered: bool = True) -> list:
        """``M``'s entries (row-major) over the box with positions ``q`` (velocity 0)."""
        args = [*q, *([ops.interval(0.0)] * self.num_dofs)]
        return self._enclose(self._mass_fn, self._mass_slopes, args, ops, centered)

    def _bias_entries(self, q: list, v: list, ops, centered: bool = True) -> list:
        return self._enclose(self._bias_fn, self._bias_slopes, [*q, *v], ops, centered)

    # ---- boxes (batches of Interval) -----------------------------------------------------------
    def _split_box(self, box: Interval, name: str) -> list:
        if box.shape[0] != self.num_dofs:
            raise ValueError(f"{name} box needs leading dimension {self.num_dofs}; got {box.shape}")
        return [box[i] for i in range(self.num_dofs)]

    @staticmethod
    def _stack(values: list, shape: tuple[int, ...]) -> Interval:
        los = [np.broadcast_to(Interval._coerce(x).lo, shape) for x in values]
        his = [np.broadcast_to(Interval._coerce(x).hi, shape) for x in values]
        return Interval._raw(np.stack(los), np.stack(his))

    @staticmethod
    def _reshape(x: Interval, shape: tuple[int, ...]) -> Interval:
        return Interval._raw(x.lo.reshape(shape), x.hi.reshape(shape))

    def derivative_enclosures(self, q: Interval, v: Interval) -> tuple[Interval, ...]:
        """Enclosures of ``dM/dq_j`` (shape ``(n, n, n, batch)``, index ``[j, row, col]``),
        ``dh/dq_j`` and ``dh/dv_j`` (``(n, n, batch)``, index ``[j, row]``) over the box(es),
        from Drake's symbolic ``Differentiate`` of the same expressions."""
        n = self.num_dofs
        args = self._split_box(q, "q") + self._split_box(v, "v")
        batch = args[0].shape
        mass_fn, _ = self._mass_slopes
        bias_fn, _ = self._bias_slopes
        dmass = self._stack(mass_fn(args, INTERVAL_OPS), batch)
        dh = self._reshape(self._stack(bias_fn(args, INTERVAL_OPS), batch), (n, 2, n, *batch))
        return self._reshape(dmass, (n, n, n, *batch)), dh[:, 0], dh[:, 1]

    def mass_matrix_enclosure(self, q: Interval, *, centered: bool = True) -> Interval:
        """An interval matrix containing ``M(q)`` for every ``q`` in the box(es),
        shape ``(n, n, batch...)``; ``centered``: see :meth:`_enclose`."""
        q_args = self._split_box(q, "q")
        batch = q_args[0].shape
        entries = self._mass_entries(q_args, INTERVAL_OPS, centered)
        return self._reshape(self._stack(entries, batch), (self.num_dofs, self.num_dofs, *batch))

    def bias_enclosure(self, q: Interval, v: Interval, *, centered: bool = True) -> Interval:
        """An interval vector containing ``h(q, v)`` over the box(es), shape ``(n, batch...)``
        (natural evaluation intersected with the mean-value form, as for ``M``)."""
        q_args, v_args = self._split_box(q, "q"), self._split_box(v, "v")
        entries = self._bias_entries(q_args, v_args, INTERVAL_OPS, centered)
        return self._stack(entries, q_args[0].shape)

    # ---- one box (ScalarInterval per joint) ----------------------------------------------------
    def _check_scalar_box(self, box: Sequence[ScalarInterval], name: str) -> list:
        if len(box) != self.num_dofs:
            raise ValueError(f"{name} needs {self.num_dofs} intervals; got {len(box)}")
        return list(box)

    def scalar_mass_matrix_enclosure(self, q: Sequence[ScalarInterval]) -> list[ScalarInterval]:
        """:meth:`mass_matrix_enclosure` of one box (``q``: one interval per joint), the same
        numbers as a list of ``n * n`` entries, row-major."""
        return self._mass_entries(self._check_scalar_box(q, "q"), SCALAR_INTERVAL_OPS)

    def scalar_bias_enclosure(
        self, q: Sequence[ScalarInterval], v: Sequence[ScalarInterval]
    ) -> list[ScalarInterval]:
        """:meth:`bias_enclosure` of one box, the same numbers as a list of ``n`` entries."""
        q_args, v_args = self._check_scalar_box(q, "q"), self._check_scalar_box(v, "v")
        return self._bias_entries(q_args, v_args, SCALAR_INTERVAL_OPS)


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
    lower, upper = _torque_limits_1dof(dynamics, tau_min, tau_max)
    mass = dynamics.mass_matrix_enclosure(q)[0, 0]
    h = dynamics.bias_enclosure(q, v)[0]
    return _guaranteed_accelerations(mass, h, lower, upper)


def scalar_inner_acceleration_bounds_1dof(
    dynamics: PlantIntervalDynamics,
    q: ScalarInterval,
    v: ScalarInterval,
    tau_min: float | None = None,
    tau_max: float | None = None,
) -> tuple[float, float]:
    """:func:`inner_acceleration_bounds_1dof` of one box, the same numbers as floats, for
    algorithms that analyze one box at a time."""
    lower, upper = _torque_limits_1dof(dynamics, tau_min, tau_max)
    (mass,) = dynamics.scalar_mass_matrix_enclosure([q])
    (h,) = dynamics.scalar_bias_enclosure([q], [v])
    return _guaranteed_accelerations(mass, h, lower, upper)


def _torque_limits_1dof(dynamics: PlantIntervalDynamics, tau_min, tau_max) -> tuple[float, float]:
    if dynamics.num_dofs != 1:
        raise ValueError(f"needs a 1-DOF plant; this one has {dynamics.num_dofs} DOFs")
    lower = float(dynamics.effort_lower[0] if tau_min is None else tau_min)
    upper = float(dynamics.effort_upper[0] if tau_max is None else tau_max)
    return lower, upper


def _guaranteed_accelerations(mass, h, lower: float, upper: float):
    """``(qdd_low, qdd_high)`` from enclosures of ``M`` and ``h`` (either interval type)."""
    if np.any(mass.lo <= 0.0):
        raise ValueError("the mass matrix enclosure reaches 0: boxes too large to bound M^-1")
    qdd_high = ((upper - h) / mass).lo  # guaranteed reachable upward everywhere in the box
    qdd_low = ((lower - h) / mass).hi  # guaranteed reachable downward everywhere in the box
    return qdd_low, qdd_high
