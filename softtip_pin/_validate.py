"""Small validation helpers shared by the parameter dataclasses and the API, and files read whole.

Files read whole: JSON parsed under bounds, then checked against a declarative schema before any use.

Every file softtip reads back (a rollout's header, an output folder's manifest and summary.json) goes
through two steps before anything uses a value of it:

1. :func:`parse_json`: the text's size is capped, its nesting depth is counted *before* ``json.loads``
   (Python's parser recurses: 100 000 nested brackets end in RecursionError, and deeper ones can exhaust
   the C stack), then the parsed value is walked once without recursion to cap the number of values, the
   length of every string and key, and every integer's magnitude (a 400-digit integer overflows
   ``float``).
2. :func:`check`: the value against a schema built of the small combinators below (:class:`Num`,
   :class:`Str`, :class:`List`, :class:`Vec`, :class:`Obj`, ...): the type, the range and the length of
   every field that is read, nested ones included, with the path of the first field that fails in the
   message (``meta.surface.normal is 'abc', not 3 finite numbers``).

A small validator of our own rather than the ``jsonschema`` package: that package would be a new
runtime dependency (with a compiled one of its own, rpds-py), it bounds neither the size nor the depth
of the document it is given (it recurses too), and its messages would need rewriting into one line
each; the schemas here are a few dozen lines and read as the format's documentation.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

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


# --- files read whole: a bounded JSON parse and a declarative schema ---------------------------------
__all__ = ["check_range", "as_vector", "SchemaFault", "parse_json", "check", "Any_", "Num", "Int", "Bool", "Str",
           "List", "Vec", "Obj",
           "OneOf", "Nullable", "MAX_DEPTH", "MAX_NODES", "MAX_TEXT"]

MAX_DEPTH = 32
"""Deepest nesting of a file softtip reads (a rollout header is 4 deep)."""
MAX_NODES = 100_000
"""Most values (numbers, strings, list items, object entries) in one file."""
MAX_TEXT = 100_000
"""Longest string (or key) in a file [characters]."""
MAX_INT_DIGITS = 30
"""Longest integer in a file [digits]: a count or a time in ns fits in 20."""


class SchemaFault(ValueError):
    """A file's value that fails its schema: ``where`` (a dotted path) and ``what`` (one phrase)."""

    def __init__(self, where: str, what: str) -> None:
        where = where if len(where) <= 120 else where[:119] + "…"
        self.where, self.what = where, what
        super().__init__(f"{where} {what}" if where else what)


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")


def json_depth(text: str) -> int:
    """Deepest bracket nesting of a JSON text, counted without parsing it (strings skipped)."""
    import numpy as np

    brackets = _NOT_BRACKET.sub("", _STRING.sub("", text))
    if not brackets:
        return 0
    b = np.frombuffer(brackets.encode("ascii"), np.uint8)
    return int(np.cumsum(np.where((b == ord("[")) | (b == ord("{")), 1, -1)).max())


def _short(x: object, n: int = 40) -> str:
    s = repr(x)
    return s if len(s) <= n else s[: n - 1] + "…"


def parse_json(text: str | bytes, max_chars: int, *, max_depth: int = MAX_DEPTH, max_nodes: int = MAX_NODES,
               max_text: int = MAX_TEXT) -> object:
    """``json.loads(text)`` under bounds, or :class:`SchemaFault` naming the bound it broke.

    ``text`` over ``max_chars``, not UTF-8, deeper than ``max_depth``, not JSON, with more than ``max_nodes``
    values, a string or key over ``max_text`` characters or an integer over :data:`MAX_INT_DIGITS` digits.
    NaN and Infinity are accepted (softtip writes them: an unset set-point's period is Infinity).
    """
    import json

    if len(text) > max_chars:
        raise SchemaFault("", f"is {len(text)} characters long, over the {max_chars} a file of this kind holds")
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise SchemaFault("", "is not UTF-8 text") from None
    depth = json_depth(text)
    if depth > max_depth:
        raise SchemaFault("", f"nests {depth} levels deep, over the {max_depth} a file of this kind holds")

    def bounded_int(s: str) -> int:
        if len(s.lstrip("-")) > MAX_INT_DIGITS:
            raise SchemaFault("", f"holds an integer of {len(s)} digits (at most {MAX_INT_DIGITS})")
        return int(s)

    try:
        value = json.loads(text, parse_int=bounded_int)
    except (ValueError, RecursionError) as e:
        if isinstance(e, SchemaFault):
            raise
        raise SchemaFault("", f"is not valid JSON ({str(e)[:80]})") from None
    nodes = 0
    stack: list = [(value, "")]
    while stack:
        x, where = stack.pop()
        nodes += 1
        if nodes > max_nodes:
            raise SchemaFault("", f"holds more than {max_nodes} values")
        if isinstance(x, str):
            if len(x) > max_text:
                raise SchemaFault(where, f"is a text of {len(x)} characters (at most {max_text})")
        elif isinstance(x, list):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(x))
        elif isinstance(x, dict):
            for k, v in x.items():
                if len(k) > max_text:
                    raise SchemaFault(where, f"has a key of {len(k)} characters (at most {max_text})")
                stack.append((v, f"{where}.{k}" if where else k))
    return value


# --- the schema combinators ------------------------------------------------------------------------------
class Schema:
    """A check of one value: :meth:`check` raises :class:`SchemaFault` or returns None."""

    def check(self, x: object, where: str) -> None:  # pragma: no cover - the base
        raise NotImplementedError


@dataclass(frozen=True)
class Any_(Schema):
    """Any value (its size is bounded by :func:`parse_json`)."""

    def check(self, x, where):
        return None


def _real(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@dataclass(frozen=True)
class Num(Schema):
    """A JSON number in ``[low, high]`` (``low_open``/``high_open``: excluded); ``finite=False`` admits ±inf, NaN."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    finite: bool = True

    def _what(self) -> str:
        finite = "a finite number" if self.finite else "a number"
        if self.low == -math.inf and self.high == math.inf:
            return finite
        lb, hb = ("(" if self.low_open else "["), (")" if self.high_open else "]")
        return f"{finite} in {lb}{self.low:g}, {self.high:g}{hb}"

    def check(self, x, where):
        if not _real(x):
            raise SchemaFault(where, f"is {_short(x)}, not {self._what()}")
        try:
            f = float(x)
        except OverflowError:
            raise SchemaFault(where, f"is {_short(x)}, not {self._what()}") from None
        if math.isnan(f) or math.isinf(f):
            if self.finite:
                raise SchemaFault(where, f"is {f}, not {self._what()}")
            return
        above = f > self.low if self.low_open else f >= self.low
        below = f < self.high if self.high_open else f <= self.high
        ok = above and below
        if not ok:
            raise SchemaFault(where, f"is {f:g}, not {self._what()}")


@dataclass(frozen=True)
class Int(Schema):
    """A JSON integer in ``[low, high]``."""

    low: int = -(2**63)
    high: int = 2**63 - 1

    def check(self, x, where):
        if not isinstance(x, int) or isinstance(x, bool) or not self.low <= x <= self.high:
            raise SchemaFault(where, f"is {_short(x)}, not an integer in [{self.low}, {self.high}]")


@dataclass(frozen=True)
class Bool(Schema):
    """true or false."""

    def check(self, x, where):
        if not isinstance(x, bool):
            raise SchemaFault(where, f"is {_short(x)}, not true or false")


@dataclass(frozen=True)
class Str(Schema):
    """A string of at most ``max_len`` characters, without NUL; ``choices``: one of them."""

    max_len: int = 1000
    choices: tuple[str, ...] = ()

    def check(self, x, where):
        if not isinstance(x, str):
            raise SchemaFault(where, f"is {_short(x)}, not a text")
        if len(x) > self.max_len:
            raise SchemaFault(where, f"is {len(x)} characters long, over {self.max_len}")
        if "\0" in x:
            raise SchemaFault(where, "holds a NUL character")
        if self.choices and x not in self.choices:
            raise SchemaFault(where, f"is {_short(x)}, not one of {', '.join(self.choices)}")


@dataclass(frozen=True)
class Nullable(Schema):
    """null or ``inner``."""

    inner: Schema

    def check(self, x, where):
        if x is not None:
            self.inner.check(x, where)


@dataclass(frozen=True)
class OneOf(Schema):
    """The first of ``options`` that accepts the value (the last one's fault otherwise)."""

    options: tuple[Schema, ...]

    def check(self, x, where):
        fault = None
        for s in self.options:
            try:
                s.check(x, where)
                return
            except SchemaFault as e:
                fault = e
        raise fault  # type: ignore[misc]


@dataclass(frozen=True)
class List(Schema):
    """A list of at most ``max_items`` (at least ``min_items``) values, each ``item``."""

    item: Schema
    max_items: int = 10_000
    min_items: int = 0

    def check(self, x, where):
        if not isinstance(x, list):
            raise SchemaFault(where, f"is {_short(x)}, not a list")
        if not self.min_items <= len(x) <= self.max_items:
            raise SchemaFault(where, f"has {len(x)} items, not {self.min_items} to {self.max_items}")
        for i, v in enumerate(x):
            self.item.check(v, f"{where}[{i}]")


@dataclass(frozen=True)
class Vec(Schema):
    """A list of exactly ``n`` finite numbers (``nonzero``: not all zero)."""

    n: int = 3
    nonzero: bool = False

    def check(self, x, where):
        what = f"not {self.n} finite numbers" + (" (not all zero)" if self.nonzero else "")
        if not isinstance(x, list) or len(x) != self.n or not all(_real(c) for c in x):
            raise SchemaFault(where, f"is {_short(x)}, {what}")
        try:
            fs = [float(c) for c in x]
        except OverflowError:
            raise SchemaFault(where, f"is {_short(x)}, {what}") from None
        if not all(math.isfinite(c) for c in fs) or (self.nonzero and not any(fs)):
            raise SchemaFault(where, f"is {_short(x)}, {what}")


@dataclass(frozen=True)
class Obj(Schema):
    """An object whose ``fields`` (name: schema) are checked where present, ``required`` ones always present.

    ``extra``: the schema of any other entry (``None``: no other entry). ``when``: a function of the object
    returning a further schema for it (a surface's kind decides its other fields).
    """

    fields: Mapping[str, Schema] = field(default_factory=dict)
    required: tuple[str, ...] = ()
    extra: Schema | None = Any_()
    when: Callable[[dict], Schema | None] | None = None

    def check(self, x, where):
        if not isinstance(x, dict):
            raise SchemaFault(where, f"is {_short(x)}, not an object")
        for name in self.required:
            if name not in x:
                raise SchemaFault(f"{where}.{name}" if where else name, "is missing")
        for k, v in x.items():
            sub = f"{where}.{k}" if where else k
            s = self.fields.get(k, self.extra)
            if s is None:
                raise SchemaFault(sub, "is not a field of this file")
            s.check(v, sub)
        if self.when is not None:
            more = self.when(x)
            if more is not None:
                more.check(x, where)


def check(value: object, schema: Schema, where: str = "") -> object:
    """``value`` if it fits ``schema``; :class:`SchemaFault` naming the first field that does not."""
    schema.check(value, where)
    return value
