"""The one error type that user input raises.

Every check on user input (scene files, design files, CLI options, keyword arguments of the public
functions) raises :class:`InputError`, whose message names the offending field and its valid range.
The CLI turns it into a one-line message and exit code 2, never a traceback.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np


class InputError(ValueError):
    """Bad user input: ``field`` names what was wrong, the message says what is valid."""

    def __init__(self, field: str, message: str):
        self.field, self.message = field, message
        super().__init__(f"{field}: {message}")

    def renamed(self, field: str, name: str) -> InputError:
        """This error named ``name`` where it is about ``field`` (a flag or a file that stands for
        that key), else itself."""
        return InputError(name, self.message) if self.field == field else self

    def within(self, prefix: str) -> InputError:
        """The same error with its field named from ``prefix`` (``prefix.field``, or ``prefix: field``
        when ``prefix`` ends with a colon: a file)."""
        return InputError(f"{prefix} {self.field}" if prefix.endswith(":") else f"{prefix}.{self.field}", self.message)


def check_choice(field: str, value: object, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise naming the valid names."""
    choices = tuple(choices)
    if value not in choices:
        raise InputError(field, f"unknown value {value!r}; valid: {', '.join(choices)}")
    return value  # type: ignore[return-value]


def check_number(field: str, value: object, lo: float = -math.inf, hi: float = math.inf, *,
                 lo_open: bool = False, hi_open: bool = False, integer: bool = False) -> float:
    """Return ``value`` as a float (or int) if it is a finite number in the stated interval."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(field, f"expected a number, got {value!r}")
    if integer and not isinstance(value, (int, np.integer)):  # 8.0 too: the value is used as it was given
        hint = " (write it without a decimal point)" if math.isfinite(value) and float(value).is_integer() else ""
        raise InputError(field, f"expected an integer, got {value!r}{hint}")
    v = int(value) if integer else float(value)
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if not math.isfinite(v) or bad_lo or bad_hi:
        left = "(" if lo_open or math.isinf(lo) else "["  # infinities are never valid values
        right = ")" if hi_open or math.isinf(hi) else "]"
        raise InputError(field, f"{value!r} is outside the valid range {left}{_bound(lo, integer)}, "
                                f"{_bound(hi, integer)}{right}")
    return v


def _bound(limit: float, integer: bool) -> str:
    """An interval's end as a message shows it: whole, for integer fields, else in ``:g`` form."""
    return str(int(limit)) if integer and math.isfinite(limit) and float(limit).is_integer() else f"{limit:g}"


def _short(value: object, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    if isinstance(value, np.ndarray):
        return f"an array of {value.dtype} of shape {value.shape}"
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _holds_bool(value: object) -> bool:
    """Whether a (nested) list or tuple holds a boolean, which numpy would take for 0 or 1."""
    return isinstance(value, bool) or (isinstance(value, (list, tuple)) and any(_holds_bool(v) for v in value))


def check_array(field: str, value: object, *, ndim: int | tuple[int, ...], lo: float = -math.inf,
                hi: float = math.inf, shape: dict[int, int] | None = None) -> np.ndarray:
    """Return ``value`` as a float64 array after checking dimensions, NaN/inf and value range.

    ``shape`` maps axis index to its required length.
    """
    try:
        raw = np.asarray(value)
    except ValueError:  # ragged nesting
        raw = None
    if raw is None or raw.dtype.kind not in "iuf" or _holds_bool(value):
        raise InputError(field, f"expected an array of real numbers with rows of equal length, got {_short(value)}")
    arr = raw.astype(np.float64)
    ndims = (ndim,) if isinstance(ndim, int) else ndim
    if arr.ndim not in ndims:
        raise InputError(field, f"expected {' or '.join(map(str, ndims))} dimensions, got shape {arr.shape}")
    for axis, length in (shape or {}).items():
        if arr.shape[axis] != length:
            raise InputError(field, f"axis {axis} must have length {length}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, "contains NaN or infinite values")
    if arr.size and (arr.min() < lo or arr.max() > hi):
        raise InputError(field, f"values must lie in [{lo:g}, {hi:g}], got [{arr.min():g}, {arr.max():g}]")
    return arr
