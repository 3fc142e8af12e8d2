"""Small validation helpers shared by the parameter dataclasses and the API."""

from __future__ import annotations

import math
import numbers

import numpy as np

from .exceptions import ParameterError, StateError


def check_range(
    name: str,
    value: float,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> float:
    """Return ``float(value)`` or raise :class:`ParameterError` naming the range.

    ``value`` must be a real number (a Python or numpy int or float, a 0-d numeric array): a string such as
    ``"0.015"`` or a bool is refused, never converted.
    """
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf":
        value = value[()]
    if isinstance(value, (str, bytes, bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ParameterError(name, value, "a real number")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "a real number") from None
    lo_ok = x > low if low_open else x >= low
    hi_ok = x < high if high_open else x <= high
    if not (math.isfinite(x) and lo_ok and hi_ok):
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        u = f" {unit}" if unit else ""
        raise ParameterError(name, value, f"a finite value in {lb}{low:g}, {high:g}{hb}{u}")
    return x


def as_vector(name: str, x: object, size: int) -> np.ndarray:
    """Return a float64 copy of ``x`` with shape ``(size,)``, finite, or raise."""
    try:
        arr = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise StateError(f"{name} must be a vector of {size} real numbers, got {x!r}") from None
    if arr.shape != (size,):
        raise StateError(f"{name} must have {size} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise StateError(f"{name} has non-finite entries: {arr}")
    return arr
