"""Small argument checks shared by the modules (the config has its own, per field).

One function per kind of value, each raising the caller's project error (a
:class:`~dbnoil.errors.ConfigError` by default) that names the argument.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dbnoil.errors import ConfigError, DbnoilError, ModelFormatError

__all__ = [
    "as_int64",
    "dtype_problem",
    "finite_number",
    "finite_numbers",
    "is_finite_number",
    "readonly",
]


def is_finite_number(value: Any) -> bool:
    """True for a real, finite number (int or float, numpy's included); False for
    booleans, strings, NaN, infinities and integers beyond the float range."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:  # an int beyond the float range
        return False


def finite_number(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    signed: bool = False,
    error: type[DbnoilError] = ConfigError,
) -> float:
    """``value`` as a float if it is a real, finite number: ``>= 0`` by default,
    ``> 0`` when ``positive``, of any sign when ``signed``. Booleans are refused.
    Otherwise ``error`` (a :class:`ConfigError` by default) naming ``name``.

    >>> finite_number("rho", 3)
    3.0
    """
    ok = is_finite_number(value)
    if ok:
        v = float(value)
        ok = signed or (v > 0 if positive else v >= 0)
    if not ok:
        bound = "" if signed else (" > 0" if positive else " >= 0")
        raise error(f"{name} must be a finite number{bound}, got {value!r}")
    return float(value)


def finite_numbers(
    name: str, value: Any, size: int, *, error: type[DbnoilError] = ConfigError
) -> tuple[float, ...]:
    """``value`` as a tuple of ``size`` finite floats (any sign), else ``error``."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise error(f"{name} must be {size} finite numbers, got {value!r}")
    return tuple(
        finite_number(f"{name}[{i}]", v, signed=True, error=error) for i, v in enumerate(value)
    )


def dtype_problem(name: str, arr: Any, integer: bool) -> str | None:
    """Why ``arr`` cannot be the (integer or float) array ``name`` of a file, or None."""
    if not isinstance(arr, np.ndarray):
        return f"array {name!r} is not an array ({type(arr).__name__})"
    kind = arr.dtype.kind
    if integer and kind not in "iu":
        return f"array {name!r} has dtype {arr.dtype}, expected an integer dtype"
    if not integer and kind != "f":
        return f"array {name!r} has dtype {arr.dtype}, expected a floating dtype"
    return None


def as_int64(name: str, arr: np.ndarray) -> np.ndarray:
    """An integer array as int64; unsigned values beyond its range raise
    :class:`~dbnoil.errors.ModelFormatError` instead of wrapping."""
    if arr.dtype.kind == "u" and arr.size and int(arr.max()) > np.iinfo(np.int64).max:
        raise ModelFormatError(f"array {name!r} holds integers beyond the int64 range")
    return arr.astype(np.int64)


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only in place (results handed to users are not to be edited)."""
    a.setflags(write=False)
    return a
