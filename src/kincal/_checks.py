"""Ground floor: argument checks that return cleaned values or raise :class:`InputError`.

Every public entry point checks its arguments before any work, with the argument's name in the
message (as scipy's ``least_squares`` does): shape, dtype, finiteness, range, choice. The
checks return what the caller then uses (a float64 array, a float, an int), so a function reads
``q = float_array(q, "q", (None, n))`` and never looks at the raw argument again.

Shapes are tuples of ``int`` (that size), ``None`` (any size, shown by ``letters``) and a
leading ``...`` (any number of leading batch dimensions).
"""

from __future__ import annotations

import math
from collections.abc import Collection
from types import EllipsisType
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError

__all__ = ["choice", "float_array", "integer", "number", "out_array", "shape_text"]

Array = NDArray[np.float64]
Shape = tuple[int | EllipsisType | None, ...]
T = TypeVar("T")


def shape_text(shape: Shape, letters: str = "NMKL") -> str:
    """``(None, 3)`` -> ``"(N, 3)"``, ``(..., 4, 4)`` -> ``"(..., 4, 4)"``."""
    names = iter(letters)
    parts = ["..." if s is Ellipsis else (next(names, "m") if s is None else str(s)) for s in shape]
    return f"({parts[0]},)" if len(parts) == 1 else f"({', '.join(parts)})"


def _matches(shape: Shape, got: tuple[int, ...]) -> bool:
    if shape and shape[0] is Ellipsis:
        tail = shape[1:]
        return len(got) >= len(tail) and _matches(tail, got[len(got) - len(tail) :])
    return len(got) == len(shape) and all(
        s is None or s == g for s, g in zip(shape, got, strict=True)
    )


def float_array(
    x: ArrayLike,
    name: str,
    shape: Shape | None = None,
    *,
    finite: Literal["all", "no_inf", "any"] = "all",
    frozen: bool = False,
    letters: str = "NMKL",
) -> Array:
    """``x`` as a float64 array of the given shape, checked.

    Parameters
    ----------
    x : array_like
    name : str
        The argument's name, used as the error's key.
    shape : tuple, optional
        Expected shape (see the module docstring); any shape when omitted.
    finite : {"all", "no_inf", "any"}
        ``"all"``: every value finite; ``"no_inf"``: NaN allowed (a missing sample), no inf;
        ``"any"``: no check.
    frozen : bool
        Return a read-only copy (for the fields of frozen records).
    letters : str
        Names shown for ``None`` sizes in the message.

    Raises
    ------
    InputError
        With ``key=name``: not numeric, wrong shape, or values not finite.
    """
    try:
        arr = np.array(x, dtype=np.float64) if frozen else np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        want = "" if shape is None else f", shape {shape_text(shape, letters)}"
        raise InputError(f"must be numeric{want}", key=name) from None
    if shape is not None and not _matches(shape, arr.shape):
        raise InputError(
            f"expected shape {shape_text(shape, letters)}, received {arr.shape}", key=name
        )
    if finite == "all" and not np.all(np.isfinite(arr)):
        raise InputError(f"every value must be finite; {_where_not_finite(arr)}", key=name)
    if finite == "no_inf" and np.any(np.isinf(arr)):
        raise InputError("must not hold infinite values", key=name)
    if frozen:
        arr.setflags(write=False)
    return arr


def _where_not_finite(arr: Array) -> str:
    if arr.ndim <= 1:
        return f"got {arr.tolist()}" if arr.size <= 12 else "non-finite values present"
    rows = np.flatnonzero(~np.all(np.isfinite(arr.reshape(arr.shape[0], -1)), axis=1))
    return f"non-finite values in rows {rows[:10].tolist()}"


def number(
    value: Any,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    strict: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a finite float in ``[low, high]`` (``(low, high)`` with ``strict``)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    ok = math.isfinite(v) and isinstance(value, int | float | np.integer | np.floating)
    ok = ok and not isinstance(value, bool)
    if ok and low is not None:
        ok = v > low if strict else v >= low
    if ok and high is not None:
        ok = v < high if strict else v <= high
    if not ok:
        raise InputError(
            f"expected {_range_text(low, high, strict, unit)}, got {value!r}", key=name
        )
    return v


def integer(value: Any, name: str, *, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]`` (bools and non-integral floats refused)."""
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if ok and low is not None:
        ok = value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        want = _range_text(low, high, False, "").replace("number", "integer")
        raise InputError(f"expected {want}, got {value!r}", key=name)
    return int(value)


def choice(value: T, name: str, options: Collection[T]) -> T:
    """``value`` if it is one of ``options``."""
    if value not in options:
        shown = ", ".join(o if isinstance(o, str) else repr(o) for o in options)
        raise InputError(f"expected one of {shown}, got {value!r}", key=name)
    return value


def _range_text(low: float | None, high: float | None, strict: bool, unit: str) -> str:
    lo, hi = (">", "<") if strict else (">=", "<=")
    parts = []
    if low is not None:
        parts.append(f"{lo} {low:g}")
    if high is not None:
        parts.append(f"{hi} {high:g}")
    text = "a finite number" + (" " + " and ".join(parts) if parts else "")
    return text + (f" [{unit}]" if unit else "")


def out_array(out: Array | None, shape: tuple[int, ...]) -> Array:
    """An output buffer of ``shape``: ``out`` itself when it is a writeable C-contiguous float64
    array of that shape (a kernel writes through it), a fresh one when ``out`` is None.

    Raises
    ------
    ValueError
        Any other ``out`` (a programming error of the caller, not bad input).
    """
    if out is None:
        return np.empty(shape)
    if (
        not isinstance(out, np.ndarray)
        or out.shape != shape
        or out.dtype != np.float64
        or not out.flags.c_contiguous
        or not out.flags.writeable
    ):
        got = getattr(out, "shape", type(out).__name__)
        raise ValueError(f"out: expected a writeable C-contiguous float64 array {shape}, got {got}")
    return out
