"""Demonstrations: a teacher's trajectories, in memory and on disk, simulated or recorded.

A :class:`Demonstrations` holds ``n`` trajectories, each a sequence of observed
positions ``Z`` (the odometry of the paper's eq. 1) of dimension ``d = 1, 2`` or ``3``
sampled at strictly increasing times (seconds), with an id, and optionally the true
positions they were measured from (known for simulated data).

Ids are integers (within int64) or string *labels* (non-empty, no surrounding
white space, no control characters), kept as they are.

Reading recorded tracks
-----------------------
:meth:`Demonstrations.load` reads a ``.csv`` or ``.npz`` file,
:meth:`Demonstrations.from_dataframe` a :class:`pandas.DataFrame`. Both take the
names of the id, time and position columns (``position_columns`` of 1 to 3 names)
and then, in this order:

1. **Ids.** A column whose every value is an integer gives integer ids (one outside
   int64 is an error); otherwise every id is kept as its text, a label.
2. **Times** are numbers (seconds) or ISO 8601 date-times (``2020-06-30T00:01:07``,
   ``...Z``, ``...+02:00``; a space may replace the ``T``). Date-times with an offset
   are converted to UTC, those without one are taken as UTC; mixing the two is an
   error. Date-times become seconds since the earliest one, which is kept as
   ``demos.source.time_origin``.
3. **Grouping.** Rows are grouped by id (rows of a trajectory need not be contiguous,
   as in a log sorted by time across vessels) and sorted by time within each
   trajectory; trajectories come in the order of their first row.
4. **Duplicates.** Rows of one trajectory with the same time and the same values in
   every column used are *exact duplicates*: all but the first are dropped, and the
   count is reported (``demos.source.report.n_duplicates`` and a warning). The same
   time with another position is a *conflicting duplicate*, an error naming both rows.
5. ``max_gap=S``: a trajectory is split wherever two consecutive samples are more
   than ``S`` seconds apart; its pieces are labelled ``"<id>#1"``, ``"<id>#2"``, ...
   (a trajectory that is not split keeps its id).
6. ``resample=DT``: each trajectory is interpolated linearly (positions and true
   positions) onto the uniform grid ``t_0, t_0 + DT, ...`` from its own first time
   to its last, so that :attr:`Demonstrations.dt` is ``DT``.
7. **Short trajectories.** A trajectory of the file with fewer than 3 samples is an
   error; a piece made by ``max_gap`` or ``resample`` with fewer than 3 samples is
   dropped, with a warning naming it (``report.dropped``).

Columns that are neither used nor listed in ``ignore_columns`` are never silently
ignored: they give a :class:`DemonstrationsWarning` naming them (``report.unused_columns``),
so an ``altitude`` column that should have been a third coordinate is noticed. Name it
in ``position_columns`` to use it, or in ``ignore_columns`` to silence the warning.

Files written by dbnoil
-----------------------
The format follows the file's suffix (case-insensitive).

``.npz`` (written with :func:`numpy.savez`, read through :mod:`dbnoil.safe_zip`:
regular files only, duplicate or unknown members refused, every ``.npy`` header
checked before anything is allocated):

* ``format_version``: integer scalar, ``1`` (integer ids) or ``2`` (labels);
* ``trajectory_id``: ``(N,)`` integers: the ids (version 1), or each row's index into
  the label table (version 2);
* ``t``: ``(N,)`` times (s);
* ``positions``: ``(N, d)`` observed positions, ``d`` in 1..3;
* ``true_positions`` (optional): ``(N, d)``;
* version 2 only: ``labels_utf8`` ``(B,)`` uint8, the UTF-8 bytes of the labels one after
  the other, ``labels_offsets`` ``(K + 1,)`` int64 their boundaries, and ``labels_kind``
  ``(K,)`` uint8, 0 for an integer id (stored as its decimal text), 1 for a label;
* optional: ``time_origin_utf8`` ``(B,)`` uint8, the ISO 8601 time of ``t = 0``.

``.csv`` (UTF-8, comma-separated): a first line
``# dbnoil rows=N trajectories=K ids=int|str|mixed [time_origin=ISO] crc32=XXXXXXXX``
(``time_origin`` when known; ``crc32`` the CRC-32 of the bytes after that line), the
header ``trajectory_id,t,x[,y[,z]]`` (plus ``true_x``... when true positions are known)
and one line per sample, ending with a newline. Floats are
written with :func:`repr`, so a save/load round trip is exact. ``pandas.read_csv(path,
comment="#")`` reads it too.

The first line is how a truncated or altered file is detected: when it is present, a
file whose content does not match its checksum, with fewer rows or trajectories than it
records, or whose last line lacks its newline (cut inside a number), is an error (delete
the line to read a file edited on purpose). It is written *first* rather than as a trailer because
a trailer disappears with the very truncation it should reveal, and a file without it
could not be told from a file written by another program. Files without it (written
by hand or by other tools) are read as they are.

Limits: a CSV file of at most :data:`MAX_CSV_BYTES` (1 GiB), at most :data:`MAX_ROWS`
(10 million) rows, and at most as many samples made by ``resample``; an ``.npz`` file within
:mod:`dbnoil.safe_zip`'s limits. Beyond them, a :class:`~dbnoil.errors.DataFormatError`.

Errors
------
Every problem with a file or an array is a :class:`~dbnoil.errors.DataFormatError`
whose message and attributes name the file, the trajectory and the row where they
apply, and the column under the file's own name. Rows are counted as follows:

* CSV: the physical line number in the file, the first line being row 1, as a text
  editor shows it;
* NPZ and DataFrame: the 0-based row index into the file's arrays or the frame;
* in-memory arrays (:class:`Demonstrations` itself): the 0-based sample index within
  the trajectory; for loaded data that was not resampled, the file's row.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import os
import re
import warnings
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Union

import numpy as np

from dbnoil.atomic import atomic_write
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.seeding import SeedLike, as_generator

__all__ = [
    "DIM",
    "FORMAT_VERSION",
    "MAX_DIM",
    "MIN_LENGTH",
    "DataSource",
    "Demonstrations",
    "DemonstrationsWarning",
    "LoadReport",
    "Trajectory",
    "check_moves",
]

#: Dimension of the paper's positions (the plane); the default of the simulated world.
DIM = 2
#: Largest dimension of a position.
MAX_DIM = 3
#: Fewest samples a trajectory may have (a velocity and a change of velocity).
MIN_LENGTH = 3
#: Newest version written to, and accepted from, ``.npz`` files (1 is written when
#: every id is an integer, so that older readers still read such files).
FORMAT_VERSION = 2
#: Largest relative deviation of a time step from the median that :attr:`Demonstrations.dt`
#: accepts.
DT_TOLERANCE = 0.01

TrajectoryId = Union[int, str]  # noqa: UP007 (used at run time in isinstance-free aliases)

_NATIVE_POSITIONS = ("x", "y", "z")
_NATIVE_ID, _NATIVE_TIME = "trajectory_id", "t"
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_INT_RE = re.compile(r"[+-]?[0-9]+")
_CONTROL_RE = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
_PREAMBLE = "# dbnoil"
_NPZ_MEMBERS = {
    "format_version",
    "trajectory_id",
    "t",
    "positions",
    "true_positions",
    "labels_utf8",
    "labels_offsets",
    "labels_kind",
    "time_origin_utf8",
}
#: Largest number of rows a file or frame may hold, and of samples ``resample`` may make
#: (beyond it: DataFormatError). Reading a CSV at the limit takes about 3 GB of memory.
MAX_ROWS = 10_000_000
#: Largest CSV file read (bytes).
MAX_CSV_BYTES = 2**30


class DemonstrationsWarning(UserWarning):
    """Something in recorded tracks was dropped or left unused (never silently)."""


@dataclass(frozen=True)
class LoadReport:
    """What a loader did to a file or frame on the way to :class:`Demonstrations`.

    Attributes
    ----------
    n_rows:
        Data rows read.
    n_trajectories:
        Distinct ids in the input.
    n_duplicates:
        Exact duplicate rows dropped.
    n_reordered:
        Trajectories whose rows were not in time order (they were sorted).
    n_splits:
        Extra trajectories made by ``max_gap``.
    dropped:
        Labels of the pieces dropped for having fewer than 3 samples.
    unused_columns:
        Columns neither used nor listed in ``ignore_columns`` (each gave a warning).
    resample:
        The ``resample`` step (s), or ``None``.
    max_gap:
        The ``max_gap`` (s), or ``None``.
    """

    n_rows: int
    n_trajectories: int
    n_duplicates: int = 0
    n_reordered: int = 0
    n_splits: int = 0
    dropped: tuple[str, ...] = ()
    unused_columns: tuple[str, ...] = ()
    resample: float | None = None
    max_gap: float | None = None


@dataclass(frozen=True)
class DataSource:
    """Where loaded demonstrations came from, so later errors name the file and columns.

    Attributes
    ----------
    path:
        The file, or ``None`` (a DataFrame).
    id_column, time_column:
        The input's own names of the id and time columns.
    position_columns, true_position_columns:
        Its names of the coordinates (``true_position_columns`` empty when absent).
    rows:
        Per trajectory, the input row of each sample, or ``None`` for a resampled
        trajectory (its samples are not rows).
    time_origin:
        ISO 8601 time of ``t = 0`` when the times were date-times, else ``None``.
    report:
        The :class:`LoadReport`.
    """

    path: str | None
    id_column: str = _NATIVE_ID
    time_column: str = _NATIVE_TIME
    position_columns: tuple[str, ...] = ("x", "y")
    true_position_columns: tuple[str, ...] = ()
    rows: tuple[np.ndarray | None, ...] | None = None
    time_origin: str | None = None
    report: LoadReport | None = None

    def row_of(self, trajectory: int, sample: int) -> int:
        """The input row of ``sample`` of trajectory ``trajectory`` (or ``sample`` itself)."""
        if self.rows is None or self.rows[trajectory] is None:
            return int(sample)
        return int(self.rows[trajectory][sample])  # type: ignore[index]

    def subset(self, indices: Sequence[int]) -> DataSource:
        rows = None if self.rows is None else tuple(self.rows[i] for i in indices)
        return replace(self, rows=rows)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One demonstration: a read-only view into a :class:`Demonstrations`.

    Attributes
    ----------
    id : int or str
        The trajectory id (an integer or a label).
    t : numpy.ndarray
        Times, shape ``(T,)``, strictly increasing.
    z : numpy.ndarray
        Observed (odometry) positions, shape ``(T, d)``.
    true_z : numpy.ndarray or None
        True positions, shape ``(T, d)``, when known.
    """

    id: int | str
    t: np.ndarray
    z: np.ndarray
    true_z: np.ndarray | None = None

    def __len__(self) -> int:
        """Number of samples ``T``."""
        return len(self.t)

    def __repr__(self) -> str:
        return f"Trajectory(id={self.id!r}, T={len(self.t)})"


# ---------------------------------------------------------------------------
# validation shared by the class and the loaders


def _row_of(rows: np.ndarray | None, index: int) -> int:
    return int(index) if rows is None else int(rows[index])


def _first_true(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _check_trajectory(
    z: np.ndarray,
    t: np.ndarray,
    tid: TrajectoryId,
    *,
    true_z: np.ndarray | None = None,
    dim: int | None = None,
    path: str | None = None,
    rows: np.ndarray | None = None,
    fields: tuple[str, str, str] = ("positions", "times", "true_positions"),
) -> None:
    """Validate one trajectory's float64 arrays; raise DataFormatError on the first problem.

    ``rows[i]`` is how sample ``i`` is reported (``None``: ``i`` itself); ``fields``
    names the position, time and true-position data in messages; ``dim`` is the
    dimension the other trajectories have.
    """
    z_name, t_name, true_name = fields
    if z.ndim != 2 or not 1 <= z.shape[1] <= MAX_DIM:
        raise DataFormatError(
            f"positions must be coordinates of dimension 1 to {MAX_DIM}, an array of shape "
            f"(T, d); got shape {z.shape}",
            path=path,
            trajectory=tid,
            field=z_name,
        )
    if dim is not None and z.shape[1] != dim:
        raise DataFormatError(
            f"positions of dimension {z.shape[1]}, but the first trajectory's have {dim}",
            path=path,
            trajectory=tid,
            field=z_name,
        )
    if t.ndim != 1 or len(t) != len(z):
        raise DataFormatError(
            f"times must have shape ({len(z)},) to match the positions, got {t.shape}",
            path=path,
            trajectory=tid,
            field=t_name,
        )
    if len(t) < MIN_LENGTH:
        raise DataFormatError(
            f"a trajectory needs at least {MIN_LENGTH} points, this one has {len(t)}",
            path=path,
            trajectory=tid,
            row=_row_of(rows, 0) if len(t) else None,
            field=t_name,
        )
    bad = ~np.isfinite(z)
    if bad.any():
        i = _first_true(bad.any(axis=1))
        raise DataFormatError(
            f"position {z[i].tolist()} is not finite (NaN or infinity)",
            path=path,
            trajectory=tid,
            row=_row_of(rows, i),
            field=z_name,
        )
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        i = _first_true(bad_t)
        raise DataFormatError(
            f"time {t[i]!r} is not finite",
            path=path,
            trajectory=tid,
            row=_row_of(rows, i),
            field=t_name,
        )
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = _first_true(steps <= 0) + 1
        raise DataFormatError(
            f"{t_name} must be strictly increasing within a trajectory: {t_name} = "
            f"{float(t[i])!r} follows {t_name} = {float(t[i - 1])!r}",
            path=path,
            trajectory=tid,
            row=_row_of(rows, i),
            field=t_name,
        )
    if true_z is not None:
        if true_z.shape != z.shape:
            raise DataFormatError(
                f"true positions must have the positions' shape {z.shape}, got {true_z.shape}",
                path=path,
                trajectory=tid,
                field=true_name,
            )
        bad = ~np.isfinite(true_z)
        if bad.any():
            i = _first_true(bad.any(axis=1))
            raise DataFormatError(
                f"true position {true_z[i].tolist()} is not finite (NaN or infinity)",
                path=path,
                trajectory=tid,
                row=_row_of(rows, i),
                field=true_name,
            )


def _float_array(value: Any, what: str, tid: object) -> np.ndarray:
    """A read-only float64 copy of ``value`` or a DataFormatError."""
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise DataFormatError(
            f"cannot be read as an array of floats ({exc})", trajectory=tid, field=what
        ) from None
    arr.setflags(write=False)
    return arr


def _label_problem(value: str) -> str | None:
    if not value:
        return "an empty label"
    if value != value.strip():
        return "white space around the label"
    if _CONTROL_RE.search(value):
        return "a control character or line break (newline, tab, NUL, ...)"
    return None


def _as_id(value: Any, index: int) -> TrajectoryId:
    if isinstance(value, str):
        why = _label_problem(value)
        if why is not None:
            raise DataFormatError(
                f"trajectory label {value!r} at index {index} is refused ({why})", field="ids"
            )
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise DataFormatError(
            f"trajectory ids must be integers or strings, got {value!r} at index {index}",
            field="ids",
        )
    if not _INT64_MIN <= int(value) <= _INT64_MAX:
        raise DataFormatError(
            f"trajectory id {int(value)} at index {index} does not fit in a 64-bit integer",
            field="ids",
        )
    return int(value)


def _positive_seconds(name: str, value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number of seconds > 0, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be a finite number of seconds > 0, got {value!r}")
    return v


# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class Demonstrations:
    """A set of demonstrations: observed positions, times and ids, one entry per trajectory.

    Parameters
    ----------
    positions:
        Observed (odometry) positions, one ``(T_i, d)`` array per trajectory,
        ``d`` in 1..3 and the same for all.
    times:
        Sampling times (s), one ``(T_i,)`` strictly increasing array per trajectory.
    ids:
        Distinct ids, one per trajectory: integers (within int64) or string labels.
    true_positions:
        The true positions, one ``(T_i, d)`` array per trajectory, or ``None``
        (unknown, e.g. recorded data).
    source:
        Where loaded data came from (:class:`DataSource`); ``None`` for arrays. Not
        part of equality.

    Every array is copied to float64 and made read-only. Validation (at least one
    trajectory, matching lengths, ``T_i >= 3``, finite values, strictly increasing
    times, distinct ids) raises :class:`~dbnoil.errors.DataFormatError` naming the
    trajectory and the 0-based sample index.

    Indexing with an integer gives a :class:`Trajectory`; with a slice, an integer
    array or list, or a boolean mask it gives a :class:`Demonstrations`
    (``demos[:60]``).

    Examples
    --------
    >>> import numpy as np
    >>> demos = Demonstrations.from_arrays([np.zeros((4, 2)), np.ones((3, 2))], dt=0.5)
    >>> len(demos), demos.n_samples, demos.dt
    (2, 7, 0.5)
    >>> demos[1].id, demos[1].t.tolist()
    (1, [0.0, 0.5, 1.0])
    >>> len(demos[:1])
    1
    """

    positions: tuple[np.ndarray, ...]
    times: tuple[np.ndarray, ...]
    ids: tuple[TrajectoryId, ...]
    true_positions: tuple[np.ndarray, ...] | None = None
    source: DataSource | None = field(default=None)

    def __post_init__(self) -> None:
        for name in ("positions", "times", "ids"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes, np.ndarray)) or not isinstance(value, Sequence):
                raise DataFormatError(
                    f"must be a sequence with one entry per trajectory, got {type(value).__name__}",
                    field=name,
                )
        n = len(self.positions)
        if n == 0:
            raise DataFormatError(
                "a Demonstrations needs at least one trajectory", field="positions"
            )
        if len(self.times) != n or len(self.ids) != n:
            raise DataFormatError(
                f"positions, times and ids must have one entry per trajectory, got "
                f"{n}, {len(self.times)} and {len(self.ids)}",
                field="ids" if len(self.times) == n else "times",
            )
        if self.source is not None and not isinstance(self.source, DataSource):
            raise DataFormatError(
                f"source must be a DataSource or None, got {type(self.source).__name__}",
                field="source",
            )
        if self.source is not None and self.source.rows is not None:
            rows_in = self.source.rows
            if len(rows_in) != n or any(
                r is not None and len(r) != len(self.positions[i]) for i, r in enumerate(rows_in)
            ):
                raise DataFormatError(
                    "source.rows must hold one row array (or None) per trajectory, each as long "
                    "as its trajectory",
                    field="source",
                )
        ids = tuple(_as_id(v, i) for i, v in enumerate(self.ids))
        seen: set[TrajectoryId] = set()
        for tid in ids:
            if tid in seen:
                raise DataFormatError(
                    "trajectory ids must be distinct", trajectory=tid, field="ids"
                )
            seen.add(tid)
        true_in = self.true_positions
        if true_in is not None:
            if isinstance(true_in, np.ndarray) or not isinstance(true_in, Sequence):
                raise DataFormatError(
                    "must be None or a sequence with one array per trajectory",
                    field="true_positions",
                )
            if len(true_in) != n:
                raise DataFormatError(
                    f"must have one entry per trajectory ({n}), got {len(true_in)}",
                    field="true_positions",
                )
        src = self.source
        path = None if src is None else src.path
        zs, ts, trues = [], [], []
        dim = None
        for i, tid in enumerate(ids):
            z = _float_array(self.positions[i], "positions", tid)
            t = _float_array(self.times[i], "times", tid)
            true_z = None if true_in is None else _float_array(true_in[i], "true_positions", tid)
            rows = None if src is None or src.rows is None else src.rows[i]
            fields = ("positions", "times", "true_positions")
            if src is not None:
                fields = (
                    src.position_columns[0],
                    src.time_column,
                    (src.true_position_columns or ("true_positions",))[0],
                )
            _check_trajectory(
                z, t, tid, true_z=true_z, dim=dim, path=path, rows=rows, fields=fields
            )
            dim = z.shape[1]
            zs.append(z)
            ts.append(t)
            trues.append(true_z)
        object.__setattr__(self, "positions", tuple(zs))
        object.__setattr__(self, "times", tuple(ts))
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "true_positions", None if true_in is None else tuple(trues))

    # ------------------------------------------------------------- container
    def __len__(self) -> int:
        """Number of trajectories."""
        return len(self.positions)

    def __getitem__(self, index: Any) -> Any:
        """The ``index``-th trajectory (by position, not id), or a selection of them.

        An integer gives a :class:`Trajectory`; a slice, a sequence or array of
        integers, or a boolean mask of length ``n`` gives a :class:`Demonstrations`.
        """
        n = len(self)
        if isinstance(index, slice):
            return self.subset(range(n)[index])
        if isinstance(index, (np.ndarray, list, tuple, range)):
            arr = np.asarray(index)
            if arr.dtype == np.bool_:
                if arr.shape != (n,):
                    raise IndexError(f"a boolean mask must have shape ({n},), got {arr.shape}")
                return self.subset(np.flatnonzero(arr))
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                raise TypeError(
                    f"Demonstrations index arrays must hold integers, got dtype {arr.dtype}"
                )
            return self.subset(arr.astype(np.int64).reshape(-1))
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)):
            raise TypeError(
                "Demonstrations indices must be integers, slices or integer arrays, got "
                f"{type(index).__name__}"
            )
        if not -n <= index < n:
            raise IndexError(f"trajectory index {index} out of range for {n} trajectories")
        i = int(index) % n
        true_z = None if self.true_positions is None else self.true_positions[i]
        return Trajectory(id=self.ids[i], t=self.times[i], z=self.positions[i], true_z=true_z)

    def __iter__(self) -> Iterator[Trajectory]:
        """Iterate over the trajectories in order."""
        return (self[i] for i in range(len(self)))

    def __eq__(self, other: object) -> bool:
        """Equal ids, and bit-for-bit equal (``numpy.array_equal``) arrays."""
        if not isinstance(other, Demonstrations):
            return NotImplemented
        if self.ids != other.ids or (self.true_positions is None) != (other.true_positions is None):
            return False
        if any(type(a) is not type(b) for a, b in zip(self.ids, other.ids, strict=True)):
            return False
        pairs = list(zip(self.positions, other.positions, strict=True)) + list(
            zip(self.times, other.times, strict=True)
        )
        if self.true_positions is not None and other.true_positions is not None:
            pairs += list(zip(self.true_positions, other.true_positions, strict=True))
        return all(a.shape == b.shape and np.array_equal(a, b) for a, b in pairs)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        origin = (
            ""
            if self.source is None or self.source.path is None
            else f", source={self.source.path!r}"
        )
        return (
            f"Demonstrations(n={len(self)}, n_samples={self.n_samples}, dim={self.dim}, "
            f"true_positions={'yes' if self.true_positions is not None else 'no'}{origin})"
        )

    # ------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        """Dimension ``d`` of a position (1 to 3; 2 for the paper's plane)."""
        return int(self.positions[0].shape[1])

    @property
    def lengths(self) -> np.ndarray:
        """Number of samples of each trajectory, int64 array of shape ``(n,)``."""
        return np.array([len(t) for t in self.times], dtype=np.int64)

    @property
    def n_samples(self) -> int:
        """Total number of samples over all trajectories."""
        return int(sum(len(t) for t in self.times))

    @property
    def starts(self) -> np.ndarray:
        """First observed position of each trajectory, shape ``(n, d)``."""
        return np.array([z[0] for z in self.positions], dtype=np.float64)

    @property
    def ends(self) -> np.ndarray:
        """Last observed position of each trajectory, shape ``(n, d)``."""
        return np.array([z[-1] for z in self.positions], dtype=np.float64)

    @property
    def durations(self) -> np.ndarray:
        """``t[-1] - t[0]`` of each trajectory (s), shape ``(n,)``."""
        return np.array([t[-1] - t[0] for t in self.times], dtype=np.float64)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The smallest and largest observed coordinate on each axis, two ``(d,)`` arrays."""
        z = np.concatenate(self.positions)
        return z.min(axis=0), z.max(axis=0)

    @property
    def report(self) -> LoadReport | None:
        """What the loader did (duplicates dropped, splits, unused columns), or ``None``."""
        return None if self.source is None else self.source.report

    @property
    def dt(self) -> float:
        """The sampling time: the median time step over all trajectories.

        Raises
        ------
        DataFormatError
            ("non-uniform sampling") if any step of any trajectory differs from the
            median by more than 1%, naming the file, the first such trajectory and
            its row, and the time column (the file's own name for loaded data).
        """
        steps = [np.diff(t) for t in self.times]
        dt = float(np.median(np.concatenate(steps)))
        src = self.source
        for k, (tid, s) in enumerate(zip(self.ids, steps, strict=True)):
            off = np.abs(s - dt) > DT_TOLERANCE * dt
            if off.any():
                i = _first_true(off)
                hint = "" if src is None else "; give resample=DT (and max_gap=S) to the loader"
                raise DataFormatError(
                    f"non-uniform sampling: the time step {float(s[i])!r} s to this sample differs "
                    f"from the median step {dt!r} s by more than {DT_TOLERANCE:.0%}{hint}",
                    path=None if src is None else src.path,
                    trajectory=tid,
                    row=i + 1 if src is None else src.row_of(k, i + 1),
                    field="times" if src is None else src.time_column,
                )
        return dt

    def resample(self, dt: float | None = None, *, max_gap: float | None = None) -> Demonstrations:
        """The same trajectories split at gaps longer than ``max_gap`` seconds and/or
        interpolated onto a uniform grid of step ``dt`` seconds, as the loaders do.

        Pieces are labelled ``"<id>#k"``; pieces with fewer than 3 samples are dropped with
        a :class:`DemonstrationsWarning`. ``source`` (when loaded) is kept, with the
        report of this step.

        Examples
        --------
        >>> d = Demonstrations.from_arrays([[[0.0], [1.0], [3.0], [4.0]]], times=[[0, 1, 3, 4]])
        >>> d.resample(0.5).times[0].tolist()
        [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
        """
        if dt is None and max_gap is None:
            raise ConfigError("give dt (a resampling step) and/or max_gap, in seconds")
        src = self.source
        d = self.dim
        pos = tuple(f"positions[{k}]" for k in range(d))
        true = tuple(f"true_positions[{k}]" for k in range(d)) if self.true_positions else ()
        spec = _Columns(_NATIVE_ID, _NATIVE_TIME, pos, true, ())
        z = np.concatenate(self.positions)
        cells: dict[str, Any] = {
            _NATIVE_ID: list(np.repeat(np.arange(len(self)), self.lengths)),
            _NATIVE_TIME: np.concatenate(self.times),
        }
        cells[_NATIVE_ID] = [self.ids[int(i)] for i in cells[_NATIVE_ID]]
        for k, c in enumerate(pos):
            cells[c] = z[:, k]
        if self.true_positions is not None:
            tz = np.concatenate(self.true_positions)
            for k, c in enumerate(true):
                cells[c] = tz[:, k]
        rows = np.concatenate(
            [
                np.arange(n)
                if src is None or src.rows is None or src.rows[i] is None
                else src.rows[i]
                for i, n in enumerate(self.lengths)
            ]
        ).astype(np.int64)
        out = _assemble(
            None if src is None else src.path,
            spec,
            cells,
            rows,
            dt,
            max_gap,
            preamble=None,
            id_kind="given",
            stacklevel=3,
        )
        names = _NATIVE_POSITIONS[:d] if src is None else src.position_columns
        new_src = replace(
            out.source,  # type: ignore[arg-type]
            id_column=_NATIVE_ID if src is None else src.id_column,
            time_column=_NATIVE_TIME if src is None else src.time_column,
            position_columns=tuple(names),
            true_position_columns=(
                tuple(f"true_{c}" for c in names)
                if self.true_positions is not None and src is None
                else (() if src is None else src.true_position_columns)
            ),
            time_origin=None if src is None else src.time_origin,
        )
        return replace(out, source=new_src if src is not None else None)

    def check_moves(self) -> None:
        """Refuse demonstrations in which nothing moves.

        A teacher that never moves gives an expert with one zero-speed cluster whose
        learner never moves either, at imitation cost 0; fitting calls this first.

        Raises
        ------
        DataFormatError
            If every position of every trajectory equals that trajectory's first
            position (to 1e-12 of the coordinates' magnitude), naming the file.
        """
        check_moves(self)

    # ------------------------------------------------------------ selections
    def subset(self, indices: Sequence[int] | np.ndarray) -> Demonstrations:
        """The trajectories at ``indices`` (positions, not ids), in that order.

        Raises
        ------
        IndexError
            If an index is out of range.
        DataFormatError
            If ``indices`` is empty or repeats a trajectory.
        """
        n = len(self)
        idx = [int(i) for i in np.asarray(indices, dtype=np.int64).reshape(-1)]
        for i in idx:
            if not -n <= i < n:
                raise IndexError(f"trajectory index {i} out of range for {n} trajectories")
        idx = [i % n for i in idx]
        chosen = [self[i] for i in idx]
        return Demonstrations(
            positions=tuple(c.z for c in chosen),
            times=tuple(c.t for c in chosen),
            ids=tuple(c.id for c in chosen),
            true_positions=None if self.true_positions is None else tuple(c.true_z for c in chosen),  # type: ignore[misc]
            source=None if self.source is None else self.source.subset(idx),
        )

    def shuffled(self, rng: SeedLike = None) -> Demonstrations:
        """The same trajectories (with their ids) in a random order drawn from ``rng``."""
        order = as_generator(rng).permutation(len(self))
        return self.subset(order)

    @classmethod
    def from_arrays(
        cls,
        positions: Sequence[Any] | np.ndarray,
        *,
        dt: float | None = None,
        times: Sequence[Any] | None = None,
        ids: Sequence[TrajectoryId] | None = None,
        true_positions: Sequence[Any] | None = None,
    ) -> Demonstrations:
        """Build demonstrations from one ``(T_i, d)`` array per trajectory.

        Parameters
        ----------
        positions:
            Observed positions, one array-like per trajectory.
        dt:
            Sampling time: trajectory ``i`` is sampled at ``0, dt, 2 dt, ...``.
            Give exactly one of ``dt`` and ``times``.
        times:
            One ``(T_i,)`` array of times per trajectory.
        ids:
            Trajectory ids (integers or labels); ``0 .. n-1`` by default.
        true_positions:
            Optional true positions, one array-like per trajectory.

        Raises
        ------
        ConfigError
            If both or neither of ``dt`` and ``times`` are given, or ``dt`` is not > 0.
        DataFormatError
            If the arrays are invalid (see the class).
        """
        if isinstance(positions, np.ndarray) and positions.ndim == 2:
            raise DataFormatError(
                "give a list with one (T_i, d) array per trajectory, not a single array",
                field="positions",
            )
        positions = list(positions)
        if (dt is None) == (times is None):
            raise ConfigError("give exactly one of dt and times")
        if times is None:
            if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
                raise ConfigError(f"dt must be a finite number > 0, got {dt!r}")
            times = [np.arange(len(np.asarray(z))) * float(dt) for z in positions]
        if ids is None:
            ids = range(len(positions))
        return cls(
            positions=tuple(positions),
            times=tuple(times),
            ids=tuple(ids),
            true_positions=None if true_positions is None else tuple(true_positions),
        )

    # ------------------------------------------------------------ DataFrames
    @classmethod
    def from_dataframe(
        cls,
        df: Any,
        id_column: str = _NATIVE_ID,
        time_column: str = _NATIVE_TIME,
        position_columns: Sequence[str] | str | None = None,
        resample: float | None = None,
        max_gap: float | None = None,
        *,
        true_position_columns: Sequence[str] | str | None = None,
        ignore_columns: Sequence[str] | str = (),
    ) -> Demonstrations:
        """Build demonstrations from a :class:`pandas.DataFrame` with one row per sample.

        Parameters
        ----------
        df:
            The frame.
        id_column, time_column:
            The id column (integers or labels) and the time column (numbers in
            seconds, ISO 8601 strings, or a ``datetime64`` column).
        position_columns:
            1 to 3 coordinate columns (a list or ``"a,b,c"``); by default the
            longest prefix of ``x, y, z`` the frame has.
        resample, max_gap:
            Seconds; see the module documentation.
        true_position_columns:
            True positions, as many columns as ``position_columns``; by default
            ``true_<name>`` for each position column when all exist.
        ignore_columns:
            Columns left unused without a warning.

        Raises
        ------
        DataFormatError
            As :meth:`load`; rows are the frame's 0-based row positions.
        ConfigError
            ``resample`` or ``max_gap`` not a number > 0.
        """
        try:
            columns = [str(c) for c in df.columns]
            n_rows = len(df)
        except (AttributeError, TypeError) as exc:
            raise DataFormatError(f"expected a pandas DataFrame, got {type(df).__name__}") from exc
        spec = _resolve_columns(
            columns,
            None,
            None,
            id_column,
            time_column,
            position_columns,
            true_position_columns,
            ignore_columns,
        )
        if n_rows == 0:
            raise DataFormatError("the DataFrame has no rows")
        if n_rows > MAX_ROWS:
            raise DataFormatError(f"too many rows ({n_rows}; the limit is {MAX_ROWS})")
        position = {c: i for i, c in enumerate(columns)}
        cells = {name: df.iloc[:, position[name]].tolist() for name in spec.used}
        rows = np.arange(n_rows, dtype=np.int64)
        return _assemble(None, spec, cells, rows, resample, max_gap, preamble=None, stacklevel=3)

    def to_dataframe(self, *, datetimes: bool = False) -> Any:
        """The samples as a :class:`pandas.DataFrame`, one row per sample.

        Columns: the id column, the time column (seconds since ``source.time_origin``
        when the times were date-times) and the position columns, under the names they
        had in the loaded file (``trajectory_id``, ``t``, ``x``, ``y``, ``z`` otherwise),
        then ``true_<name>`` when true positions are known.
        :meth:`from_dataframe` with the same names gives back equal demonstrations.

        Parameters
        ----------
        datetimes:
            Give the times as date-times (``time_origin`` plus the seconds, to the
            nanosecond; UTC when the origin had an offset) instead of seconds.

        Raises
        ------
        ConfigError
            ``datetimes=True`` for demonstrations whose times were not date-times.
        """
        import pandas as pd

        id_col, t_col, pos_cols, true_cols = self._column_names()
        seconds = np.concatenate(self.times)
        times: Any = seconds
        if datetimes:
            origin = None if self.source is None else self.source.time_origin
            if origin is None:
                raise ConfigError(
                    "datetimes=True needs a time origin: these times were not read as date-times"
                )
            times = pd.Timestamp(origin) + pd.to_timedelta(np.round(seconds * 1e9), unit="ns")
        data: dict[str, Any] = {
            id_col: np.repeat(np.array(self.ids, dtype=object), self.lengths),
            t_col: times,
        }
        z = np.concatenate(self.positions)
        for k, name in enumerate(pos_cols):
            data[name] = z[:, k]
        if self.true_positions is not None:
            tz = np.concatenate(self.true_positions)
            for k, name in enumerate(true_cols):
                data[name] = tz[:, k]
        frame = pd.DataFrame(data)
        if all(isinstance(i, int) for i in self.ids):
            frame[id_col] = frame[id_col].astype(np.int64)
        return frame

    def _column_names(self) -> tuple[str, str, tuple[str, ...], tuple[str, ...]]:
        src = self.source
        if src is not None and len(src.position_columns) == self.dim:
            pos = src.position_columns
            true = src.true_position_columns or tuple(f"true_{c}" for c in pos)
            return src.id_column, src.time_column, pos, true
        pos = _NATIVE_POSITIONS[: self.dim]
        return _NATIVE_ID, _NATIVE_TIME, pos, tuple(f"true_{c}" for c in pos)

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the demonstrations to ``path`` (``.npz`` or ``.csv``), atomically.

        The dbnoil layout of the module documentation is written (columns
        ``trajectory_id``, ``t``, ``x``...), whatever names a loaded file had.

        Returns
        -------
        pathlib.Path
            The path written.

        Raises
        ------
        DataFormatError
            On an unknown suffix, or (CSV) integer ids mixed with a label that reads
            as an integer.
        """
        path = Path(path)
        kind = _kind(path)
        if kind == "npz":
            arrays = self._npz_arrays()
            with atomic_write(path, "wb") as fh:
                np.savez(fh, **arrays)  # type: ignore[arg-type]
        else:
            text = self._csv_text(str(path))
            with atomic_write(path, "wb") as fh:
                fh.write(text.encode("utf-8"))
        return path

    def _npz_arrays(self) -> dict[str, np.ndarray]:
        labels = any(isinstance(i, str) for i in self.ids)
        arrays: dict[str, np.ndarray] = {}
        if labels:
            arrays["format_version"] = np.array(2, dtype=np.int64)
            arrays["trajectory_id"] = np.repeat(np.arange(len(self), dtype=np.int64), self.lengths)
            utf8, offsets = _encode_strings([str(i) for i in self.ids])
            arrays["labels_utf8"] = utf8
            arrays["labels_offsets"] = offsets
            arrays["labels_kind"] = np.array(
                [1 if isinstance(i, str) else 0 for i in self.ids], dtype=np.uint8
            )
        else:
            arrays["format_version"] = np.array(1, dtype=np.int64)
            arrays["trajectory_id"] = np.repeat(np.array(self.ids, dtype=np.int64), self.lengths)
        arrays["t"] = np.concatenate(self.times)
        arrays["positions"] = np.concatenate(self.positions)
        if self.true_positions is not None:
            arrays["true_positions"] = np.concatenate(self.true_positions)
        origin = None if self.source is None else self.source.time_origin
        if origin is not None:
            arrays["time_origin_utf8"] = np.frombuffer(origin.encode("utf-8"), dtype=np.uint8)
        return arrays

    def _csv_text(self, path: str | None = None) -> str:
        kinds = {type(i) for i in self.ids}
        id_kind = "mixed" if len(kinds) > 1 else ("str" if str in kinds else "int")
        if id_kind == "mixed":
            for tid in self.ids:
                if isinstance(tid, str) and _INT_RE.fullmatch(tid):
                    raise DataFormatError(
                        f"cannot write label {tid!r} beside integer ids to CSV: it would read "
                        "back as an integer (save as .npz, or make every id a label)",
                        path=path,
                        trajectory=tid,
                        field=_NATIVE_ID,
                    )
        pos = _NATIVE_POSITIONS[: self.dim]
        columns = [_NATIVE_ID, _NATIVE_TIME, *pos]
        has_true = self.true_positions is not None
        if has_true:
            columns += [f"true_{c}" for c in pos]
        out = io.StringIO()
        origin = None if self.source is None else self.source.time_origin
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(columns)
        for i, tid in enumerate(self.ids):
            t = self.times[i].tolist()
            z = self.positions[i].tolist()
            tz = self.true_positions[i].tolist() if has_true else None  # type: ignore[index]
            for k in range(len(t)):
                cells = [tid, repr(t[k]), *(repr(v) for v in z[k])]
                if tz is not None:
                    cells += [repr(v) for v in tz[k]]
                writer.writerow(cells)
        body = out.getvalue()
        crc = zlib.crc32(body.encode("utf-8"))
        first = (
            f"{_PREAMBLE} rows={self.n_samples} trajectories={len(self)} ids={id_kind}"
            + ("" if origin is None else f" time_origin={origin}")
            + f" crc32={crc:08x}\n"
        )
        return first + body

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        id_column: str | None = None,
        time_column: str | None = None,
        position_columns: Sequence[str] | str | None = None,
        resample: float | None = None,
        max_gap: float | None = None,
        *,
        true_position_columns: Sequence[str] | str | None = None,
        ignore_columns: Sequence[str] | str = (),
    ) -> Demonstrations:
        """Read demonstrations from a ``.csv`` or ``.npz`` file (see the module documentation).

        Parameters
        ----------
        path:
            The file (a regular file; the format follows the suffix).
        id_column, time_column, position_columns, true_position_columns, ignore_columns:
            CSV only: the file's own column names (defaults: ``trajectory_id``, ``t``,
            the longest prefix of ``x, y, z`` present, ``true_<name>`` when all exist).
        resample:
            Interpolate every trajectory onto a uniform grid of this step (s).
        max_gap:
            Split trajectories at gaps longer than this (s).

        Raises
        ------
        DataFormatError
            On an unknown suffix, an unreadable, empty, truncated or corrupted file, a
            missing column or array, an unparsable or non-finite number, a wrong
            dimension, mismatched lengths, a conflicting duplicate, an id outside
            int64, or a trajectory with fewer than 3 points. The message names the
            file, and where they apply the trajectory, the row and the column.
        ConfigError
            ``resample`` or ``max_gap`` not a number > 0, or column options given for
            an ``.npz`` file.
        """
        from dbnoil.safe_zip import read_regular_file

        path = Path(path)
        kind = _kind(path)
        resample = _positive_seconds("resample", resample)
        max_gap = _positive_seconds("max_gap", max_gap)
        if kind == "npz":
            given = [
                n
                for n, v in (
                    ("id_column", id_column),
                    ("time_column", time_column),
                    ("position_columns", position_columns),
                    ("true_position_columns", true_position_columns),
                )
                if v is not None
            ]
            if given or ignore_columns:
                raise ConfigError(
                    f"{', '.join(given) or 'ignore_columns'}: column options apply to CSV "
                    f"files; {path} is an .npz file in dbnoil's layout"
                )
            return _load_npz(path, resample, max_gap)
        data = read_regular_file(path, MAX_CSV_BYTES, error_cls=DataFormatError)
        if not data.strip():
            raise DataFormatError("the file is empty", path=str(path))
        return _load_csv(
            path,
            data,
            id_column,
            time_column,
            position_columns,
            true_position_columns,
            ignore_columns,
            resample,
            max_gap,
        )


def check_moves(demos: Demonstrations) -> None:
    """Raise :class:`DataFormatError` when no trajectory of ``demos`` ever moves.

    Used by fitting (issue 11): a motionless teacher gives an expert with one zero-speed
    cluster, whose learner never moves, at imitation cost 0.
    """
    scale = max(float(np.max(np.abs(z))) for z in demos.positions)
    tol = 1e-12 * max(scale, 1.0)
    span = max(float(np.max(np.ptp(z, axis=0))) for z in demos.positions)
    if span <= tol:
        src = demos.source
        raise DataFormatError(
            f"the demonstrations do not move: in all {len(demos)} trajectories every "
            f"position equals the first (largest spread {span:.3g}); an expert needs motion "
            "to imitate",
            path=None if src is None else src.path,
            field="positions" if src is None else ",".join(src.position_columns),
        )


def _kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise DataFormatError(
            f"unknown file suffix {path.suffix!r}; demonstrations are stored as .npz or .csv",
            path=str(path),
        )
    return suffix[1:]


def _encode_strings(values: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    encoded = [v.encode("utf-8") for v in values]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in encoded])]).astype(np.int64)
    data = np.frombuffer(b"".join(encoded), dtype=np.uint8).copy()
    return data, offsets


# ---------------------------------------------------------------------------
# columns


@dataclass(frozen=True)
class _Columns:
    id: str
    time: str
    positions: tuple[str, ...]
    true: tuple[str, ...]
    unused: tuple[str, ...]

    @property
    def used(self) -> tuple[str, ...]:
        return (self.id, self.time, *self.positions, *self.true)


def _names(value: Sequence[str] | str | None, what: str) -> tuple[str, ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        parts = [p.strip() for p in value.split(",")]
    else:
        try:
            parts = [p.strip() if isinstance(p, str) else p for p in value]
        except TypeError:
            raise ConfigError(f"{what} must be column names, got {value!r}") from None
    if not all(isinstance(p, str) and p for p in parts):
        raise ConfigError(f"{what} must be non-empty column names, got {value!r}")
    return tuple(parts)


def _resolve_columns(
    header: list[str],
    path: str | None,
    header_row: int | None,
    id_column: str | None,
    time_column: str | None,
    position_columns: Sequence[str] | str | None,
    true_position_columns: Sequence[str] | str | None,
    ignore_columns: Sequence[str] | str,
) -> _Columns:
    """Check the requested columns against ``header``; every error names the column."""

    def missing(col: str, why: str) -> DataFormatError:
        return DataFormatError(
            f"missing column {col!r} ({why}); the header has {header}",
            path=path,
            row=header_row,
            field=col,
        )

    for col in header:
        if col and header.count(col) > 1:
            raise DataFormatError(
                f"column {col!r} appears more than once in the header",
                path=path,
                row=header_row,
                field=col,
            )
    id_col = _NATIVE_ID if id_column is None else id_column
    t_col = _NATIVE_TIME if time_column is None else time_column
    for name, value in (("id_column", id_col), ("time_column", t_col)):
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{name} must be a column name, got {value!r}")
    pos = _names(position_columns, "position_columns")
    if pos is None:
        if "x" not in header:
            raise missing("x", "the default position columns are x[, y[, z]]")
        pos = ("x",)
        for c in ("y", "z"):
            if c not in header:
                break
            pos = (*pos, c)
    if not 1 <= len(pos) <= MAX_DIM:
        raise ConfigError(
            f"position_columns must name 1 to {MAX_DIM} coordinates, got {len(pos)}: {list(pos)}"
        )
    true = _names(true_position_columns, "true_position_columns")
    if true is None:
        candidates = [f"true_{c}" for c in pos]
        present = [c for c in candidates if c in header]
        if present and len(present) != len(candidates):
            other = next(c for c in candidates if c not in header)
            raise missing(other, f"true positions need all of {candidates}")
        true = tuple(present)
    elif len(true) != len(pos):
        raise ConfigError(
            f"true_position_columns must name as many columns as position_columns "
            f"({len(pos)}), got {list(true)}"
        )
    ignore = _names(ignore_columns, "ignore_columns") if ignore_columns else ()
    used = (id_col, t_col, *pos, *true)
    for col in used:
        if used.count(col) > 1:
            raise ConfigError(f"column {col!r} is given for two roles")
    for col, role in (
        [(id_col, "the id column"), (t_col, "the time column")]
        + [(c, "a position column") for c in pos]
        + [(c, "a true-position column") for c in true]
    ):
        if col not in header:
            raise missing(col, role)
    for col in ignore or ():
        if col not in header:
            raise missing(col, "named in ignore_columns")
        if col in used:
            raise ConfigError(f"column {col!r} is both used and in ignore_columns")
    unused = tuple(c for c in header if c not in used and c not in (ignore or ()))
    return _Columns(id_col, t_col, tuple(pos), tuple(true), unused)


# ---------------------------------------------------------------------------
# cells -> arrays


def _parse_ids(
    values: list[Any], rows: np.ndarray, path: str | None, col: str, kind: str
) -> list[TrajectoryId]:
    """Ids from cells: ``kind`` ``"auto"`` (ints if every cell is one), ``int``, ``str``, ``mixed``."""

    def as_text(i: int, v: Any) -> str:
        if isinstance(v, str):
            return v.strip()
        if isinstance(v, (bool, np.bool_)) or v is None:
            raise DataFormatError(
                f"trajectory id {v!r} is neither an integer nor a label",
                path=path,
                row=int(rows[i]),
                field=col,
            )
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        if isinstance(v, (float, np.floating)):
            if math.isfinite(v) and float(v).is_integer():
                return str(int(v))
            raise DataFormatError(
                f"trajectory id {v!r} is neither an integer nor a label (a missing value?)",
                path=path,
                row=int(rows[i]),
                field=col,
            )
        return str(v).strip()

    if kind == "given":  # already typed (an .npz file): only validated
        out_given: list[TrajectoryId] = []
        for i, v in enumerate(values):
            try:
                out_given.append(_as_id(v, i))
            except DataFormatError as exc:
                raise DataFormatError(
                    str(exc).split(": ", 1)[-1], path=path, row=int(rows[i]), field=col
                ) from None
        return out_given
    texts = [as_text(i, v) for i, v in enumerate(values)]
    # "auto": numbers (a DataFrame's integer cells) are integer ids; text cells are all
    # integers or all labels, whichever every text cell allows
    is_text = [isinstance(v, str) for v in values]
    text_kind = kind
    if kind == "auto":
        ints = all(_INT_RE.fullmatch(s) for s, tx in zip(texts, is_text, strict=True) if tx)
        text_kind = "int" if ints else "str"
    out: list[TrajectoryId] = []
    for i, s in enumerate(texts):
        cell_kind = "int" if kind == "auto" and not is_text[i] else text_kind
        if cell_kind == "str" or (cell_kind == "mixed" and not _INT_RE.fullmatch(s)):
            why = _label_problem(s)
            if why is not None:
                raise DataFormatError(
                    f"trajectory label {s!r} is refused ({why})",
                    path=path,
                    row=int(rows[i]),
                    field=col,
                )
            out.append(s)
            continue
        if not _INT_RE.fullmatch(s):
            raise DataFormatError(
                f"cannot parse {s!r} as an integer trajectory id",
                path=path,
                row=int(rows[i]),
                field=col,
            )
        value = int(s)
        if not _INT64_MIN <= value <= _INT64_MAX:
            raise DataFormatError(
                f"trajectory id {value} does not fit in a 64-bit integer (ids outside int64 are "
                "refused rather than wrapped)",
                path=path,
                row=int(rows[i]),
                field=col,
            )
        out.append(value)
    return out


def _parse_floats(
    values: list[Any],
    rows: np.ndarray,
    tids: list[TrajectoryId],
    path: str | None,
    col: str,
) -> np.ndarray:
    if isinstance(values, np.ndarray) and values.dtype.kind in "iuf":
        out = values.astype(np.float64)
        bad = ~np.isfinite(out)
        if bad.any():
            i = _first_true(bad)
            raise DataFormatError(
                f"{float(out[i])!r} is not finite (NaN or infinity)",
                path=path,
                trajectory=tids[i],
                row=int(rows[i]),
                field=col,
            )
        return out
    out = np.empty(len(values), dtype=np.float64)
    for i, v in enumerate(values):
        try:
            if isinstance(v, (bool, np.bool_)):
                raise TypeError
            x = float(v)
        except (TypeError, ValueError, OverflowError):
            raise DataFormatError(
                f"cannot parse {v!r} as a number",
                path=path,
                trajectory=tids[i],
                row=int(rows[i]),
                field=col,
            ) from None
        if not math.isfinite(x):
            text = v.strip() if isinstance(v, str) else v
            raise DataFormatError(
                f"{text!r} is not finite (NaN, infinity or a missing value)",
                path=path,
                trajectory=tids[i],
                row=int(rows[i]),
                field=col,
            )
        out[i] = x
    return out


def _to_datetime(v: Any) -> _dt.datetime | None:
    if isinstance(v, _dt.datetime) and v != v:  # pandas' NaT
        return None
    if isinstance(v, _dt.datetime):
        return v.to_pydatetime() if hasattr(v, "to_pydatetime") else v
    if isinstance(v, np.datetime64):
        if np.isnat(v):
            return None
        us = v.astype("datetime64[us]").astype(np.int64)
        return _dt.datetime(1970, 1, 1) + _dt.timedelta(microseconds=int(us))
    if isinstance(v, str):
        s = v.strip()
        if s.endswith(("Z", "z")):
            s = s[:-1] + "+00:00"
        try:
            return _dt.datetime.fromisoformat(s)
        except ValueError:
            return None
    return None


def _parse_times(
    values: list[Any],
    rows: np.ndarray,
    tids: list[TrajectoryId],
    path: str | None,
    col: str,
) -> tuple[np.ndarray, str | None]:
    """Seconds from numbers, or from ISO 8601 date-times (since the earliest one)."""

    def numeric(v: Any) -> bool:
        if isinstance(v, (bool, np.bool_)):
            return False
        if isinstance(v, (int, float, np.integer, np.floating)):
            return True
        if isinstance(v, str):
            try:
                float(v)
            except ValueError:
                return False
            return True
        return False

    if isinstance(values, np.ndarray) and values.dtype.kind in "iuf":
        return _parse_floats(values, rows, tids, path, col), None
    # the first value decides: numbers (seconds) or date-times; a later cell of the
    # other kind is then an error naming that cell
    if numeric(values[0]):
        return _parse_floats(values, rows, tids, path, col), None
    stamps: list[_dt.datetime] = []
    aware: bool | None = None
    for i, v in enumerate(values):
        stamp = _to_datetime(v)
        if stamp is None:
            raise DataFormatError(
                f"cannot parse {v!r} as a time: give seconds or ISO 8601 date-times "
                "(e.g. 2020-06-30T00:01:07Z) in one column, not both",
                path=path,
                trajectory=tids[i],
                row=int(rows[i]),
                field=col,
            )
        is_aware = stamp.tzinfo is not None and stamp.utcoffset() is not None
        if aware is None:
            aware = is_aware
        elif aware != is_aware:
            raise DataFormatError(
                f"date-time {v!r} {'has' if is_aware else 'lacks'} a UTC offset, unlike the "
                "column's first one; give every time with an offset or none",
                path=path,
                trajectory=tids[i],
                row=int(rows[i]),
                field=col,
            )
        if is_aware:
            stamp = stamp.astimezone(_dt.timezone.utc).replace(tzinfo=None)
        stamps.append(stamp)
    origin = min(stamps)
    seconds = np.array([(s - origin).total_seconds() for s in stamps], dtype=np.float64)
    text = origin.isoformat() + ("+00:00" if aware else "")
    return seconds, text


# ---------------------------------------------------------------------------
# the common assembly of loaded tracks


def _interpolate(t: np.ndarray, z: np.ndarray, grid: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(grid, t, z[:, k]) for k in range(z.shape[1])], axis=1)


def _assemble(
    path: str | None,
    spec: _Columns,
    cells: dict[str, list[Any]],
    rows: np.ndarray,
    resample: float | None,
    max_gap: float | None,
    *,
    preamble: dict[str, str] | None,
    id_kind: str = "auto",
    stacklevel: int = 4,
) -> Demonstrations:
    """Parse the columns, group, drop duplicates, split, resample; see the module docs."""
    resample = _positive_seconds("resample", resample)
    max_gap = _positive_seconds("max_gap", max_gap)
    tids = _parse_ids(cells[spec.id], rows, path, spec.id, id_kind)
    t, origin = _parse_times(cells[spec.time], rows, tids, path, spec.time)
    z = np.stack([_parse_floats(cells[c], rows, tids, path, c) for c in spec.positions], axis=1)
    true_z = (
        np.stack([_parse_floats(cells[c], rows, tids, path, c) for c in spec.true], axis=1)
        if spec.true
        else None
    )
    if preamble is not None:
        origin = preamble.get("time_origin", origin)
    groups: dict[TrajectoryId, list[int]] = {}
    for i, tid in enumerate(tids):
        groups.setdefault(tid, []).append(i)
    if preamble is not None:
        want_rows, want_traj = int(preamble["rows"]), int(preamble["trajectories"])
        if want_rows != len(tids) or want_traj != len(groups):
            raise DataFormatError(
                f"the file is truncated or altered: its first line records {want_rows} rows and "
                f"{want_traj} trajectories, but it holds {len(tids)} rows and {len(groups)} "
                "trajectories",
                path=path,
                row=int(rows[-1]) if len(rows) else None,
            )
    values = z if true_z is None else np.concatenate([z, true_z], axis=1)
    value_cols = (*spec.positions, *spec.true)
    n_dup = n_reordered = n_splits = n_made = 0
    dropped: list[str] = []
    out_z: list[np.ndarray] = []
    out_t: list[np.ndarray] = []
    out_true: list[np.ndarray] = []
    out_ids: list[TrajectoryId] = []
    out_rows: list[np.ndarray | None] = []
    taken = set(groups)
    for tid, members in groups.items():
        idx = np.array(members, dtype=np.int64)
        order = np.argsort(t[idx], kind="stable")
        if np.any(order != np.arange(len(idx))):
            n_reordered += 1
        idx = idx[order]
        tt = t[idx]
        same = np.flatnonzero(np.diff(tt) == 0) + 1
        keep = np.ones(len(idx), dtype=bool)
        for j in same:
            a, b = idx[j - 1], idx[j]
            # compare with the last kept sample at that time
            differ = np.flatnonzero(values[a] != values[b])
            if differ.size:
                k = int(differ[0])
                when = cells[spec.time][b]
                when = when.strip() if isinstance(when, str) else when
                raise DataFormatError(
                    f"conflicting duplicate: rows {int(rows[a])} and {int(rows[b])} have the same "
                    f"{spec.time} ({when!s}) but {value_cols[k]} {float(values[a, k])!r} and "
                    f"{float(values[b, k])!r}",
                    path=path,
                    trajectory=tid,
                    row=int(rows[b]),
                    field=value_cols[k],
                )
            keep[j] = False
            n_dup += 1
        idx = idx[keep]
        if len(idx) < MIN_LENGTH:
            raise DataFormatError(
                f"a trajectory needs at least {MIN_LENGTH} points, this one has {len(idx)} "
                "(remove it from the file)",
                path=path,
                trajectory=tid,
                row=int(rows[idx[0]]),
                field=spec.time,
            )
        pieces = [idx]
        if max_gap is not None:
            cuts = np.flatnonzero(np.diff(t[idx]) > max_gap) + 1
            if cuts.size:
                pieces = np.split(idx, cuts)
                n_splits += len(pieces) - 1
        for k, piece in enumerate(pieces, start=1):
            label: TrajectoryId = tid if len(pieces) == 1 else f"{tid}#{k}"
            if len(pieces) > 1:
                if label in taken:
                    raise DataFormatError(
                        f"splitting at gaps longer than max_gap = {max_gap:g} s would label a "
                        f"piece {label!r}, which is already an id of the input",
                        path=path,
                        trajectory=tid,
                        row=int(rows[piece[0]]),
                        field=spec.id,
                    )
                taken.add(label)
            pt, pz = t[piece], z[piece]
            ptrue = None if true_z is None else true_z[piece]
            prow: np.ndarray | None = rows[piece]
            if resample is not None:
                n = math.floor((pt[-1] - pt[0]) / resample * (1 + 1e-12) + 1e-9) + 1
                n_made += n
                if n_made > MAX_ROWS:
                    raise DataFormatError(
                        f"resample={resample:g} s would make more than {MAX_ROWS} samples "
                        f"(this trajectory alone spans {pt[-1] - pt[0]:g} s); give a longer step "
                        "or a max_gap",
                        path=path,
                        trajectory=label,
                        row=int(rows[piece[0]]),
                        field=spec.time,
                    )
                grid = pt[0] + resample * np.arange(n, dtype=np.float64)
                pz = _interpolate(pt, pz, grid)
                ptrue = None if ptrue is None else _interpolate(pt, ptrue, grid)
                pt, prow = grid, None
            if len(pt) < MIN_LENGTH:
                dropped.append(str(label))
                continue
            out_ids.append(label)
            out_t.append(pt)
            out_z.append(pz)
            out_rows.append(prow)
            if ptrue is not None:
                out_true.append(ptrue)
    report = LoadReport(
        n_rows=len(tids),
        n_trajectories=len(groups),
        n_duplicates=n_dup,
        n_reordered=n_reordered,
        n_splits=n_splits,
        dropped=tuple(dropped),
        unused_columns=spec.unused,
        resample=resample,
        max_gap=max_gap,
    )
    where = "" if path is None else f"{path}: "
    if spec.unused:
        warnings.warn(
            f"{where}column(s) {list(spec.unused)} not used (give them in position_columns to "
            "use them as coordinates, or in ignore_columns to silence this warning)",
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    if n_dup:
        warnings.warn(
            f"{where}dropped {n_dup} exact duplicate row(s) (same id, time and values)",
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    if dropped:
        shown = ", ".join(repr(d) for d in dropped[:5]) + (" ..." if len(dropped) > 5 else "")
        warnings.warn(
            f"{where}dropped {len(dropped)} piece(s) with fewer than {MIN_LENGTH} samples after "
            f"max_gap/resample: {shown}",
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    if not out_ids:
        raise DataFormatError(
            f"no trajectory of at least {MIN_LENGTH} samples is left after max_gap/resample "
            f"({len(dropped)} piece(s) dropped)",
            path=path,
        )
    source = DataSource(
        path=path,
        id_column=spec.id,
        time_column=spec.time,
        position_columns=spec.positions,
        true_position_columns=spec.true,
        rows=tuple(out_rows),
        time_origin=origin,
        report=report,
    )
    return Demonstrations(
        positions=tuple(out_z),
        times=tuple(out_t),
        ids=tuple(out_ids),
        true_positions=tuple(out_true) if true_z is not None else None,
        source=source,
    )


# ---------------------------------------------------------------------------
# CSV


def _parse_preamble(line: str, path: str) -> dict[str, str]:
    fields: dict[str, str] = {}
    for token in line[len(_PREAMBLE) :].split():
        key, sep, value = token.partition("=")
        if not sep or key in fields:
            raise DataFormatError(
                f"malformed first line {line!r} (expected '# dbnoil rows=N trajectories=K ...')",
                path=path,
                row=1,
            )
        fields[key] = value
    known = {"rows", "trajectories", "ids", "time_origin", "crc32"}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise DataFormatError(
            f"unknown key(s) {unknown} in the first line (written by a newer dbnoil?)",
            path=path,
            row=1,
        )
    for key in ("rows", "trajectories"):
        if not re.fullmatch(r"[0-9]{1,12}", fields.get(key, "")):
            raise DataFormatError(
                f"the first line must record {key}=<count>, got {line!r}", path=path, row=1
            )
    if "crc32" in fields and not re.fullmatch(r"[0-9a-f]{8}", fields["crc32"]):
        raise DataFormatError(
            f"crc32={fields['crc32']!r} in the first line; expected 8 hex digits", path=path, row=1
        )
    if fields.setdefault("ids", "int") not in ("int", "str", "mixed"):
        raise DataFormatError(
            f"ids={fields['ids']!r} in the first line; expected int, str or mixed",
            path=path,
            row=1,
        )
    return fields


def _cell_id(cells: list[str], index: int) -> TrajectoryId | None:
    if index >= len(cells) or not cells[index].strip():
        return None
    text = cells[index].strip()
    return int(text) if _INT_RE.fullmatch(text) else text


def _load_csv(
    path: Path,
    data: bytes,
    id_column: str | None,
    time_column: str | None,
    position_columns: Sequence[str] | str | None,
    true_position_columns: Sequence[str] | str | None,
    ignore_columns: Sequence[str] | str,
    resample: float | None,
    max_gap: float | None,
) -> Demonstrations:
    name = str(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"not UTF-8 text: {exc}", path=name) from None
    preamble: dict[str, str] | None = None
    if text.startswith(_PREAMBLE + " ") or text.startswith(_PREAMBLE + "\n"):
        first, _, _ = text.partition("\n")
        preamble = _parse_preamble(first.rstrip("\r"), name)
        if not text.endswith("\n"):
            raise DataFormatError(
                "the file is truncated: a file written by dbnoil ends with a newline, this one "
                "stops inside its last line",
                path=name,
                row=text.count("\n") + 1,
            )
        if "crc32" in preamble:
            body = data[data.index(b"\n") + 1 :]
            if f"{zlib.crc32(body):08x}" != preamble["crc32"]:
                raise DataFormatError(
                    "the file is truncated or altered since dbnoil wrote it: its content does not "
                    f"match the checksum in its first line (crc32={preamble['crc32']}); a file "
                    "edited on purpose is read as it is once that first line is deleted",
                    path=name,
                    row=1,
                )
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    header_row = 0
    try:
        for cells in reader:
            if reader.line_num == 1 and preamble is not None:
                continue
            if cells:
                header = [c.strip() for c in cells]
                header_row = reader.line_num
                break
    except csv.Error as exc:
        raise DataFormatError(f"malformed CSV: {exc}", path=name, row=reader.line_num) from None
    if header is None:
        raise DataFormatError("the file is empty (no header)", path=name)
    spec = _resolve_columns(
        header,
        name,
        header_row,
        id_column,
        time_column,
        position_columns,
        true_position_columns,
        ignore_columns,
    )
    width = len(header)
    positions = [header.index(c) for c in spec.used]
    id_index = header.index(spec.id)
    columns: list[list[str]] = [[] for _ in spec.used]
    rows: list[int] = []
    try:
        for cells in reader:
            if not cells:
                continue
            row = reader.line_num
            if len(cells) != width:
                raise DataFormatError(
                    f"the row has {len(cells)} fields but the header has {width} "
                    f"(truncated or malformed line?)",
                    path=name,
                    trajectory=_cell_id(cells, id_index),
                    row=row,
                )
            for out, k in zip(columns, positions, strict=True):
                out.append(cells[k])
            rows.append(row)
            if len(rows) > MAX_ROWS:
                raise DataFormatError(f"too many rows (more than {MAX_ROWS})", path=name, row=row)
    except csv.Error as exc:
        raise DataFormatError(f"malformed CSV: {exc}", path=name, row=reader.line_num) from None
    if not rows:
        raise DataFormatError("the file has a header but no data rows", path=name, row=header_row)
    cells_by_name = dict(zip(spec.used, columns, strict=True))
    return _assemble(
        name,
        spec,
        cells_by_name,
        np.array(rows, dtype=np.int64),
        resample,
        max_gap,
        preamble=preamble,
        id_kind="auto" if preamble is None else preamble["ids"],
    )


# ---------------------------------------------------------------------------
# NPZ


def _reraise(exc: DataFormatError, name: str, key: str) -> DataFormatError:
    message = str(exc)
    prefix = f"file {name}: "
    if message.startswith(prefix):
        message = message[len(prefix) :]
    return DataFormatError(message, path=name, field=key)


def _load_npz(path: Path, resample: float | None, max_gap: float | None) -> Demonstrations:
    from dbnoil.safe_zip import SafeZip

    name = str(path)
    arrays: dict[str, np.ndarray] = {}
    with SafeZip(path, DataFormatError) as zf:
        members = {m[:-4] if m.endswith(".npy") else m: m for m in zf.names}
        extra = sorted(
            k for k, m in members.items() if k not in _NPZ_MEMBERS or not m.endswith(".npy")
        )
        if extra:
            raise DataFormatError(
                f"unknown member(s) {extra}; a demonstrations file holds {sorted(_NPZ_MEMBERS)}",
                path=name,
                field=extra[0],
            )
        for key in ("format_version", "trajectory_id", "t", "positions"):
            if key not in members:
                raise DataFormatError(
                    f"missing array {key!r}; the file holds {sorted(members)}",
                    path=name,
                    field=key,
                )

        def read(key: str, **kw: Any) -> np.ndarray:
            try:
                return zf.read_npy(members[key], **kw)
            except DataFormatError as exc:
                raise _reraise(exc, name, key) from exc

        arrays["format_version"] = read("format_version", shape=(), max_elements=1)
        version = arrays["format_version"]
        if not np.issubdtype(version.dtype, np.integer) or int(version) not in (1, 2):
            raise DataFormatError(
                f"unsupported format_version {version.tolist()!r}; this dbnoil reads versions "
                f"1 and {FORMAT_VERSION}",
                path=name,
                field="format_version",
            )
        arrays["trajectory_id"] = read("trajectory_id", ndim=1)
        n = len(arrays["trajectory_id"])
        for key in ("t", "positions", "true_positions"):
            if key not in members:
                continue
            arr = read(key, ndim=1 if key == "t" else None)
            arrays[key] = arr
        for key in ("labels_utf8", "labels_offsets", "labels_kind", "time_origin_utf8"):
            if key in members:
                arrays[key] = read(key, ndim=1)
    tids = arrays["trajectory_id"]
    if not np.issubdtype(tids.dtype, np.integer):
        raise DataFormatError(
            f"must be a 1-D integer array, got dtype {tids.dtype} and shape {tids.shape}",
            path=name,
            field="trajectory_id",
        )
    if tids.dtype.kind == "u" and n and int(tids.max()) > _INT64_MAX:
        row = int(np.argmax(tids > _INT64_MAX))
        raise DataFormatError(
            f"trajectory id {int(tids[row])} does not fit in a 64-bit integer (ids outside int64 "
            "are refused rather than wrapped)",
            path=name,
            row=row,
            field="trajectory_id",
        )
    floats: dict[str, np.ndarray] = {}
    dim = None
    for key in ("t", "positions", "true_positions"):
        if key not in arrays:
            continue
        arr = arrays[key]
        if arr.dtype == np.bool_ or not (
            np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
        ):
            raise DataFormatError(
                f"must hold real numbers, got dtype {arr.dtype}", path=name, field=key
            )
        if key == "t":
            ok = arr.ndim == 1
        else:
            ok = (
                arr.ndim == 2
                and 1 <= arr.shape[1] <= MAX_DIM
                and (dim is None or arr.shape[1] == dim)
            )
        if not ok:
            shape = (
                "(N,)"
                if key == "t"
                else f"(N, d) with d in 1..{MAX_DIM}"
                + ("" if dim is None else f" (d = {dim}, as the positions)")
            )
            raise DataFormatError(
                f"wrong dimension: expected shape {shape}, got {arr.shape}", path=name, field=key
            )
        if key == "positions":
            dim = arr.shape[1]
        floats[key] = arr.astype(np.float64)
    for key, arr in floats.items():
        if len(arr) != n:
            short_key, short = (key, len(arr)) if len(arr) < n else ("trajectory_id", n)
            raise DataFormatError(
                f"mismatched lengths: trajectory_id has {n} rows, {key} has {len(arr)}",
                path=name,
                row=short,
                field=short_key,
            )
    if n == 0:
        raise DataFormatError("the file holds no samples", path=name, field="trajectory_id")
    id_values: list[Any]
    if int(arrays["format_version"]) == 2:
        id_values = _npz_labels(arrays, tids, name)
    else:
        for key in ("labels_utf8", "labels_offsets", "labels_kind"):
            if key in arrays:
                raise DataFormatError(
                    f"member {key!r} belongs to format version 2, this file is version 1",
                    path=name,
                    field=key,
                )
        id_values = tids.tolist()
    origin = None
    if "time_origin_utf8" in arrays:
        raw = arrays["time_origin_utf8"]
        try:
            origin = bytes(raw.astype(np.uint8)).decode("utf-8")
        except (UnicodeDecodeError, ValueError) as exc:
            raise DataFormatError(
                f"time_origin is not UTF-8 text: {exc}", path=name, field="time_origin_utf8"
            ) from None
        if raw.dtype != np.uint8 or _to_datetime(origin) is None:
            raise DataFormatError(
                f"time_origin {origin!r} is not an ISO 8601 date-time",
                path=name,
                field="time_origin_utf8",
            )
    for key, arr in floats.items():
        bad = (~np.isfinite(arr)).reshape(len(arr), -1).any(axis=1)
        if bad.any():
            row = _first_true(bad)
            raise DataFormatError(
                f"value {arr[row].tolist()!r} is not finite (NaN or infinity)",
                path=name,
                trajectory=id_values[row],
                row=row,
                field=key,
            )
    d = floats["positions"].shape[1]
    pos_names = tuple(f"positions[{k}]" for k in range(d))
    true_names = (
        tuple(f"true_positions[{k}]" for k in range(d)) if "true_positions" in floats else ()
    )
    spec = _Columns("trajectory_id", "t", pos_names, true_names, ())
    cells: dict[str, Any] = {"trajectory_id": id_values, "t": floats["t"]}
    for k, c in enumerate(pos_names):
        cells[c] = floats["positions"][:, k]
    for k, c in enumerate(true_names):
        cells[c] = floats["true_positions"][:, k]
    demos = _assemble(
        name,
        spec,
        cells,
        np.arange(n, dtype=np.int64),
        resample,
        max_gap,
        preamble=None,
        id_kind="given",
    )
    # messages after loading name the arrays of the file ("positions", "t")
    src = replace(
        demos.source,  # type: ignore[arg-type]
        position_columns=_NATIVE_POSITIONS[:d],
        true_position_columns=tuple(f"true_{c}" for c in _NATIVE_POSITIONS[:d])
        if true_names
        else (),
        time_origin=origin,
    )
    return replace(demos, source=src)


def _npz_labels(arrays: dict[str, np.ndarray], tids: np.ndarray, name: str) -> list[Any]:
    for key in ("labels_utf8", "labels_offsets", "labels_kind"):
        if key not in arrays:
            raise DataFormatError(
                f"missing array {key!r} (format version 2 stores labels)", path=name, field=key
            )
    utf8, offsets, kinds = arrays["labels_utf8"], arrays["labels_offsets"], arrays["labels_kind"]
    k = len(kinds)
    if (
        utf8.dtype != np.uint8
        or not np.issubdtype(offsets.dtype, np.integer)
        or len(offsets) != k + 1
        or (k and (offsets[0] != 0 or offsets[-1] != len(utf8) or np.any(np.diff(offsets) < 0)))
    ):
        raise DataFormatError(
            "inconsistent label table (labels_utf8, labels_offsets, labels_kind)",
            path=name,
            field="labels_offsets",
        )
    if np.any(tids < 0) or np.any(tids >= k):
        row = int(np.argmax((tids < 0) | (tids >= k)))
        raise DataFormatError(
            f"label index {int(tids[row])} outside the table of {k} labels",
            path=name,
            row=row,
            field="trajectory_id",
        )
    raw = bytes(utf8)
    labels: list[Any] = []
    for j in range(k):
        try:
            text = raw[int(offsets[j]) : int(offsets[j + 1])].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DataFormatError(
                f"label {j} is not UTF-8 text: {exc}", path=name, field="labels_utf8"
            ) from None
        if kinds[j] == 0:
            if not _INT_RE.fullmatch(text) or not _INT64_MIN <= int(text) <= _INT64_MAX:
                raise DataFormatError(
                    f"label {j} ({text!r}) is marked as an integer id but is not one in int64",
                    path=name,
                    field="labels_kind",
                )
            labels.append(int(text))
        elif kinds[j] == 1:
            why = _label_problem(text)
            if why is not None:
                raise DataFormatError(
                    f"label {j} ({text!r}) is refused ({why})", path=name, field="labels_utf8"
                )
            labels.append(text)
        else:
            raise DataFormatError(
                f"labels_kind[{j}] = {int(kinds[j])}; expected 0 (integer) or 1 (label)",
                path=name,
                field="labels_kind",
            )
    if len(set(labels)) != k:
        raise DataFormatError("the label table repeats a label", path=name, field="labels_utf8")
    return [labels[int(i)] for i in tids]
