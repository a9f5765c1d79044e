"""The house's one set of parameter checks: finite, positive, in a range, a count.

Every params dataclass of every layer validates its fields in ``__post_init__`` with these, so a
bad value always gives the same one-line ``ValueError``: the name as the user spells it, the value,
what would be valid and the unit. They live in ``models``, the lowest layer, so that every layer
can use them without importing upward.
"""

from __future__ import annotations

import math
import numbers


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def _show(value) -> str:
    """``value`` as the user would type it: a numpy scalar prints as its Python number, not as
    ``np.float64(...)``."""
    if type(value) in (bool, int, float) or not isinstance(value, numbers.Real):
        return repr(value)
    return repr(int(value) if isinstance(value, numbers.Integral) else float(value))


def _hint(hint: str) -> str:
    return f"; {hint}" if hint else ""


def _number(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} = {value!r} must be a number{_unit(unit) and ' (' + unit + ')'}")
    return float(value)


def check_finite(name: str, value, unit: str = "") -> float:
    """``value`` as a float; a ValueError naming ``name`` if it is NaN, infinite or not a number."""
    x = _number(name, value, unit)
    if not math.isfinite(x):
        raise ValueError(f"{name} = {_show(value)} must be a finite number{_unit(unit)}")
    return x


def check_positive(
    name: str, value, unit: str = "", *, allow_zero: bool = False, hint: str = ""
) -> float:
    """``value`` as a float, finite and > 0 (>= 0 with ``allow_zero``); ``hint`` (how to give a
    good value) ends the message after a semicolon."""
    x = _number(name, value, unit)
    if not (math.isfinite(x) and (x >= 0.0 if allow_zero else x > 0.0)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(
            f"{name} = {_show(value)}{_unit(unit)} must be finite and {bound}{_hint(hint)}"
        )
    return x


def check_range(
    name: str,
    value,
    low: float,
    high: float,
    unit: str = "",
    *,
    open_low: bool = False,
    open_high: bool = False,
) -> float:
    """``value`` as a float in ``[low, high]`` (a bracket is open with ``open_low``/``open_high``)."""
    x = _number(name, value, unit)
    above = x > low if open_low else x >= low
    below = x < high if open_high else x <= high
    if not (math.isfinite(x) and above and below):
        interval = f"{'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
        raise ValueError(
            f"{name} = {_show(value)}{_unit(unit)} must lie in {interval}{_unit(unit)}"
        )
    return x


def check_count(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum`` (a bool or a float is an error, not truncated)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} = {_show(value)} must be an integer >= {minimum}")
    return int(value)
