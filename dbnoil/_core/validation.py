"""Small argument checks shared by the modules (the config has its own, per field).

One function per kind of value, each raising the caller's project error (a
:class:`~dbnoil.errors.ConfigError` by default) that names the argument.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError, DbnoilError, ModelFormatError

__all__ = [
    "as_int64",
    "dtype_problem",
    "finite_number",
    "finite_numbers",
    "int_at_least",
    "is_finite_number",
    "readonly",
    "real_array",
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
    ``> 0`` when ``positive``, of any sign when ``signed``. Booleans, and integers that no
    float equals exactly (``10**29``), are refused.
    Otherwise ``error`` (a :class:`ConfigError` by default) naming ``name``.

    >>> finite_number("rho", 3)
    3.0
    """
    ok = is_finite_number(value)
    if ok:
        v = float(value)
        # an integer that no float equals (10**29) would change on the way: refused
        ok = (signed or (v > 0 if positive else v >= 0)) and (
            not isinstance(value, (int, np.integer)) or v == value
        )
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


def int_at_least(
    name: str, value: Any, minimum: int, *, error: type[DbnoilError] = ConfigError
) -> int:
    """``value`` as a Python ``int >= minimum`` (numpy integers accepted; booleans and
    floats refused), else ``error`` (a :class:`ConfigError` by default) naming ``name``.

    >>> int_at_least("k", 3, 1)
    3
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise error(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise error(f"{name} must be an integer >= {minimum}, got {value}")
    return int(value)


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


_KIND_NAMES = {
    "b": "booleans",
    "c": "complex numbers",
    "O": "Python objects (ragged or mixed input?)",
    "U": "strings",
    "S": "bytes",
    "M": "datetimes",
    "m": "timedeltas",
    "V": "structured or void data",
}


def real_array(
    x: Any, name: str, error: Callable[[str], Exception] = DataFormatError
) -> np.ndarray:
    """``x`` as a float64 array of real numbers, or ``error`` (a
    :class:`~dbnoil.errors.DataFormatError` by default) saying why it is not one.

    Refuses strings, booleans, complex numbers, ragged sequences and other objects
    (``np.asarray(x, dtype=float)`` would raise a raw ``ValueError``/``TypeError`` or,
    for complex input, silently drop the imaginary part). The values are not checked
    for finiteness here. An array that is already float64 is returned as it is (no copy).

    Examples
    --------
    >>> real_array([1, 2], "x")
    array([1., 2.])
    >>> real_array([1 + 2j], "x")
    Traceback (most recent call last):
    ...
    dbnoil.errors.DataFormatError: x must hold real numbers, got complex numbers (dtype complex128)
    """
    if isinstance(x, (str, bytes)):
        raise error(f"{name} must be real numbers, got the string {x!r}")
    try:
        arr = np.asarray(x)
    except (ValueError, TypeError, OverflowError) as exc:
        raise error(f"{name} must be a rectangular array of real numbers ({exc})") from None
    kind = arr.dtype.kind
    if (
        kind == "O"
        and arr.size
        and all(
            isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in arr.flat
        )
    ):
        try:  # an object array of plain real numbers (e.g. ints beyond int64)
            return arr.astype(np.float64)
        except (ValueError, TypeError, OverflowError) as exc:
            raise error(f"{name} holds numbers that are not representable ({exc})") from None
    if kind not in "iuf":
        what = _KIND_NAMES.get(kind, f"dtype {arr.dtype}")
        raise error(f"{name} must hold real numbers, got {what} (dtype {arr.dtype})")
    if arr.dtype != np.float64:
        with np.errstate(over="ignore"):
            arr = arr.astype(np.float64)
    return arr
