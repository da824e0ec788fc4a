"""How :mod:`dbnoil.evaluation.metrics` checks its arguments: trajectories, collections of
them, sample times and the options.

Every check raises a :class:`~dbnoil.errors.DataFormatError` (bad data: its message names
the argument, the trajectory and the row, which it also carries as ``field``,
``trajectory`` and ``row``) or a :class:`~dbnoil.errors.ConfigError` (a bad option).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, get_args

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError

#: ``"fast"`` (compiled) or ``"reference"`` (the numpy reference).
Method = Literal["fast", "reference"]
#: :func:`~dbnoil.evaluation.metrics.sspd` or :func:`~dbnoil.evaluation.metrics.sted`.
Metric = Literal["sspd", "sted"]
#: What :func:`~dbnoil.evaluation.metrics.sted` does where two trajectories do not cover the
#: same time span.
Unequal = Literal["hold", "common"]

_METHODS = get_args(Method)
_METRICS = get_args(Metric)
_UNEQUAL = get_args(Unequal)
#: largest coordinate accepted: squared distances (of up to 1e7 coordinates) stay finite
_MAX_ABS = 1e150


def _error(
    message: str, *, field: str, trajectory: int | None = None, row: int | None = None
) -> DataFormatError:
    """A DataFormatError whose message already names the argument; facts as attributes."""
    err = DataFormatError(message)
    err.field = field
    err.trajectory = trajectory
    err.row = row
    return err


def _label(field: str, index: int | None) -> str:
    return field if index is None else f"{field}[{index}]"


def _as_trajectory(x: Any, field: str, index: int | None = None) -> np.ndarray:
    """``x`` as a C-contiguous float64 ``(n, d)`` array, or a DataFormatError."""
    name = _label(field, index)
    if isinstance(x, (str, bytes)):
        raise _error(
            f"{name} must be an array of numbers of shape (n, d), got a string {x!r:.40}",
            field=field,
            trajectory=index,
        )
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise _error(
            f"{name} is not a rectangular array of numbers of shape (n, d): {exc}",
            field=field,
            trajectory=index,
        ) from None
    if arr.dtype.kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers", "O": "Python objects"}.get(
            arr.dtype.kind, "text" if arr.dtype.kind in "US" else f"dtype {arr.dtype}"
        )
        raise _error(
            f"{name} must hold real numbers (integer or float), got {what} (dtype {arr.dtype})",
            field=field,
            trajectory=index,
        )
    if arr.ndim != 2:
        hint = (
            "; for 1-D positions pass x[:, None]"
            if arr.ndim == 1
            else "; pass a sequence of trajectories to cdist/pdist"
            if arr.ndim == 3
            else ""
        )
        raise _error(
            f"{name} must be a 2-D array of shape (n, d), one row per sample, "
            f"got {arr.ndim}-D shape {arr.shape}{hint}",
            field=field,
            trajectory=index,
        )
    n, d = arr.shape
    if d < 1:
        raise _error(
            f"{name} has shape {arr.shape}: need d >= 1 coordinates per sample",
            field=field,
            trajectory=index,
        )
    if n < 2:
        raise _error(
            f"{name} has {n} sample{'s' if n != 1 else ''}; need at least 2 (one segment)",
            field=field,
            trajectory=index,
        )
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        row = int(np.flatnonzero(~finite)[0])
        raise _error(
            f"{name} row {row} is not finite: {arr[row].tolist()}",
            field=field,
            trajectory=index,
            row=row,
        )
    big = np.abs(arr).max(axis=1) > _MAX_ABS
    if big.any():
        row = int(np.flatnonzero(big)[0])
        raise _error(
            f"{name} row {row} has a coordinate beyond +-{_MAX_ABS:g} (squared distances "
            f"would overflow float64): {arr[row].tolist()}",
            field=field,
            trajectory=index,
            row=row,
        )
    return arr


def _as_pair(a: Any, b: Any) -> tuple[np.ndarray, np.ndarray]:
    a = _as_trajectory(a, "a")
    b = _as_trajectory(b, "b")
    if a.shape[1] != b.shape[1]:
        raise _error(
            f"b has d = {b.shape[1]} coordinates per sample but a has d = {a.shape[1]}",
            field="b",
        )
    return a, b


def _as_collection(As: Any, field: str) -> list[np.ndarray]:
    if isinstance(As, (str, bytes)):
        raise _error(f"{field} must be a sequence of trajectories, got a string", field=field)
    if isinstance(As, np.ndarray):
        if As.ndim == 2:
            raise _error(
                f"{field} is a single 2-D array of shape {As.shape}; pass a sequence of "
                f"trajectories (e.g. [{field.lower()[0]}]) or a 3-D array (k, n, d)",
                field=field,
            )
        if As.ndim != 3 and As.dtype != object:
            raise _error(
                f"{field} must be a sequence of (n, d) trajectories or a 3-D array (k, n, d), "
                f"got shape {As.shape}",
                field=field,
            )
    try:
        items = list(As)
    except TypeError:
        raise _error(
            f"{field} must be a sequence of trajectories, got {type(As).__name__}", field=field
        ) from None
    if _all_checked_already(items):
        return items
    return [_as_trajectory(x, field, i) for i, x in enumerate(items)]


def _all_checked_already(items: list[Any]) -> bool:
    """True when every item is already what :func:`_as_trajectory` would return, itself:
    a C-contiguous float64 ``(n, d)`` array with ``n >= 2``, one ``d >= 1`` for all, every
    value finite and within :data:`_MAX_ABS`. One check over all of them at once (a test of
    300 paths otherwise checks 300 arrays one by one); on any doubt the caller checks each,
    which names the first bad trajectory and row exactly as before."""
    if not items:
        return False
    d = -1
    for x in items:
        if not (
            type(x) is np.ndarray
            and x.dtype == np.float64
            and x.ndim == 2
            and x.flags.c_contiguous
            and x.shape[0] >= 2
            and x.shape[1] >= 1
        ):
            return False
        if d < 0:
            d = x.shape[1]
        elif x.shape[1] != d:
            return False
    allv = np.concatenate(items)
    return bool(np.all(np.abs(allv) <= _MAX_ABS))  # NaN and inf fail the comparison


def _check_dims(A: list[np.ndarray], fa: str, B: list[np.ndarray], fb: str) -> None:
    allt = [(fa, i, x) for i, x in enumerate(A)] + [(fb, j, y) for j, y in enumerate(B)]
    if not allt:
        return
    f0, i0, x0 = allt[0]
    for f, i, x in allt[1:]:
        if x.shape[1] != x0.shape[1]:
            raise _error(
                f"{f}[{i}] has d = {x.shape[1]} coordinates per sample but {f0}[{i0}] has "
                f"d = {x0.shape[1]}; all trajectories must have the same d",
                field=f,
                trajectory=i,
            )


def _as_dt(dt: Any) -> float:
    ok = isinstance(dt, (int, float, np.integer, np.floating)) and not isinstance(dt, bool)
    if not ok or not (math.isfinite(float(dt)) and float(dt) > 0):
        raise _error(f"dt must be a finite number > 0, got {dt!r}", field="dt")
    return float(dt)


def _as_times(times: Any, n: int, dt: float, field: str, index: int | None = None) -> np.ndarray:
    """Sample times: ``k * dt`` by default, else validated (1-D, n, finite, increasing)."""
    if times is None:
        return np.arange(n, dtype=np.float64) * dt
    name = _label(field, index)
    try:
        t = np.asarray(times)
    except (TypeError, ValueError) as exc:
        raise _error(
            f"{name} is not an array of numbers: {exc}", field=field, trajectory=index
        ) from None
    if t.dtype.kind not in "iuf":
        raise _error(
            f"{name} must hold real numbers, got dtype {t.dtype}", field=field, trajectory=index
        )
    if t.shape != (n,):
        raise _error(
            f"{name} must be 1-D with one time per sample ({n}), got shape {t.shape}",
            field=field,
            trajectory=index,
        )
    t = np.ascontiguousarray(t, dtype=np.float64)
    if not np.isfinite(t).all():
        row = int(np.flatnonzero(~np.isfinite(t))[0])
        raise _error(
            f"{name}[{row}] is not finite: {t[row]}", field=field, trajectory=index, row=row
        )
    steps = np.diff(t)
    if not (steps > 0).all():
        row = int(np.flatnonzero(~(steps > 0))[0]) + 1
        raise _error(
            f"{name} must be strictly increasing, but {name}[{row}] = {t[row]:g} <= "
            f"{name}[{row - 1}] = {t[row - 1]:g}",
            field=field,
            trajectory=index,
            row=row,
        )
    return t


def _as_times_list(
    times: Sequence[Any] | None, trajs: list[np.ndarray], dt: float, field: str
) -> list[np.ndarray]:
    if times is None:
        return [_as_times(None, x.shape[0], dt, field) for x in trajs]
    if isinstance(times, (str, bytes)):
        raise _error(f"{field} must be None or a sequence of times arrays", field=field)
    try:
        items = list(times)
    except TypeError:
        raise _error(
            f"{field} must be None or a sequence of times arrays, one per trajectory, "
            f"got {type(times).__name__}",
            field=field,
        ) from None
    if len(items) != len(trajs):
        raise _error(
            f"{field} has {len(items)} times arrays for {len(trajs)} trajectories", field=field
        )
    return [
        _as_times(t, x.shape[0], dt, field, i)
        for i, (t, x) in enumerate(zip(items, trajs, strict=True))
    ]


def _span(ta: np.ndarray, tb: np.ndarray, common: bool) -> tuple[float, float]:
    if common:
        return max(ta[0], tb[0]), min(ta[-1], tb[-1])
    return min(ta[0], tb[0]), max(ta[-1], tb[-1])


def _check_overlap(
    TA: list[np.ndarray],
    TB: list[np.ndarray],
    I: np.ndarray,
    J: np.ndarray,
    common: bool,
    fa: str,
    fb: str,
) -> None:
    if not common or I.shape[0] == 0:
        return
    sa = np.array([t[0] for t in TA])
    ea = np.array([t[-1] for t in TA])
    sb = np.array([t[0] for t in TB])
    eb = np.array([t[-1] for t in TB])
    bad = np.maximum(sa[I], sb[J]) >= np.minimum(ea[I], eb[J])
    if bad.any():
        q = int(np.flatnonzero(bad)[0])
        i, j = int(I[q]), int(J[q])
        raise _error(
            f'unequal="common" needs overlapping time spans, but {fa}[{i}] covers '
            f"[{sa[i]:g}, {ea[i]:g}] and {fb}[{j}] covers [{sb[j]:g}, {eb[j]:g}]",
            field=fb,
            trajectory=j,
        )


def _check_method(method: Any) -> None:
    if method not in _METHODS:
        raise ConfigError(f"method must be one of {_METHODS}, got {method!r}")


def _check_metric(metric: Any) -> None:
    if metric not in _METRICS:
        raise ConfigError(f"metric must be one of {_METRICS}, got {metric!r}")


def _check_unequal(unequal: Any) -> bool:
    if unequal not in _UNEQUAL:
        raise ConfigError(f"unequal must be one of {_UNEQUAL}, got {unequal!r}")
    return unequal == "common"


def _check_sted_only(metric: str, **given: Any) -> None:
    """Refuse the STED options (given under their argument names) for another metric."""
    if metric == "sted":
        return
    for key, value in given.items():
        if key == "dt":
            unset = value == 1.0
        elif key == "unequal":
            unset = value == "hold"
        else:
            unset = value is None
        if not unset:
            raise ConfigError(f"{key} applies to metric='sted' only, not {metric!r}")
