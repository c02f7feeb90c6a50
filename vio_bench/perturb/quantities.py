"""Perturbation values as text: numbers with units, ranges and options, checked exactly.

Each helper converts to one base unit (degrees, metres, integer nanoseconds, plain numbers)
and raises :class:`PerturbSpecError` with what was expected.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from fractions import Fraction
from typing import Any

from vio_bench.core.errors import PerturbSpecError
from vio_bench.perturb import syntax as sx

MAX_TIME_NS = 10**15  # about 11.6 days; keeps every stamp inside int64


def finite(x: float, what: str) -> float:
    """``x`` as a float; raise unless it is finite."""
    x = float(x)
    if not math.isfinite(x):
        raise PerturbSpecError(f"{what} must be finite, got {x}")
    return x


def _quantity(text: str, units: Mapping[str, Any], what: str) -> tuple[Fraction, str]:
    q = sx.split_quantity(text)
    if q is None:
        raise PerturbSpecError(f"{what} '{text}' is not a number with a unit")
    number, unit = q
    if unit not in units:
        if not unit:
            raise PerturbSpecError(f"{what} '{text}' needs a unit ({'|'.join(units)})")
        raise PerturbSpecError(f"{what} '{text}' has unit '{unit}', expected {'|'.join(units)}")
    return sx.exact(number), unit


def angle_deg(text: str, what: str = "angle") -> float:
    """``"10deg" -> 10.0``, ``"0.5rad" -> 28.64..``; a unit is required."""
    x, unit = _quantity(text, {"deg": 1, "rad": 1}, what)
    v = sx.to_float(x, what)
    return v if unit == "deg" else math.degrees(v)


def length_m(text: str, what: str = "distance") -> float:
    """``"5cm" -> 0.05`` (correctly rounded); a unit among mm, cm, m is required."""
    x, unit = _quantity(text, sx.M_PER_UNIT, what)
    return sx.to_float(x * sx.M_PER_UNIT[unit], what)


def time_ns(text: str, what: str = "time") -> int:
    """``"0.1ms" -> 100000``; a unit among s, ms, us, ns is required; must be whole ns."""
    x, unit = _quantity(text, sx.NS_PER_UNIT, what)
    ns = x * sx.NS_PER_UNIT[unit]
    if ns.denominator != 1:
        raise PerturbSpecError(f"{what} '{text}' is not a whole number of nanoseconds")
    if abs(ns) > MAX_TIME_NS:
        raise PerturbSpecError(f"{what} '{text}' is beyond {MAX_TIME_NS // 10**9} s")
    return int(ns)


def bare(text: str, what: str) -> float:
    """A plain number without unit."""
    if not sx.is_number(text):
        raise PerturbSpecError(f"{what} '{text}' must be a plain number (no unit)")
    return sx.to_float(sx.exact(text), what)


def with_unit(text: str, unit: str, what: str) -> float:
    """A number followed by exactly ``unit`` (``"5px"``, ``"200ppm"``, ``"2%"`` as 2.0)."""
    x, _ = _quantity(text, {unit: 1}, what)
    return sx.to_float(x, what)


def split_range(text: str, what: str) -> tuple[str, str]:
    """``"0.5:2s" -> ("0.5s", "2s")``: a unit written only at the end applies to both ends."""
    parts = text.split(":")
    if len(parts) == 1:
        return text, text
    if len(parts) != 2:
        raise PerturbSpecError(f"{what} range '{text}' must be LO:HI")
    lo, hi = parts
    q_lo, q_hi = sx.split_quantity(lo), sx.split_quantity(hi)
    if q_lo is None or q_hi is None:
        raise PerturbSpecError(f"{what} range '{text}' must be LO:HI with numbers")
    if not q_lo[1]:
        lo = q_lo[0] + q_hi[1]
    return lo, hi



def check_options(options: Mapping[str, str], allowed: tuple[str, ...], key: str) -> None:
    """Raise when ``options`` names one that ``key`` does not have."""
    for name in options:
        if name not in allowed:
            expected = ", ".join(allowed) if allowed else "none"
            raise PerturbSpecError(f"'{key}' has no option '{name}' (options: {expected})")


def bounded(key: str, value: float, lo: float, hi: float, hi_open: bool = False) -> float:
    """``value`` as a finite float inside ``[lo, hi]`` (``[lo, hi)`` with ``hi_open``)."""
    v = finite(value, key)
    if v < lo or v > hi or (hi_open and v == hi):
        bound = f"{lo} <= {key} {'<' if hi_open else '<='} {hi}"
        raise PerturbSpecError(f"{key} must satisfy {bound}, got {v}")
    return v
