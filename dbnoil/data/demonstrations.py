"""Demonstrations: a teacher's trajectories, in memory and on disk, simulated or recorded.

A :class:`Demonstrations` holds ``n`` trajectories, each a sequence of observed
positions ``Z`` (the odometry of the paper's eq. (1)) of dimension ``d = 1, 2`` or ``3``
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

``.npz`` (written with :func:`numpy.savez`, read through :mod:`dbnoil._core.safe_reading`:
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
:mod:`dbnoil._core.safe_reading`'s limits. Beyond them, a :class:`~dbnoil.errors.DataFormatError`.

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
import io
import math
import os
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil.data.cleaning import JUMP_FACTOR, Coordinates, JumpAction, TrackCleaning
from dbnoil.data.files import (
    csv_first_line,
    npz_arrays_and_manifest,
    read_csv_tracks,
    read_npz_tracks,
)
from dbnoil.data.tracks import _assemble, _Columns, _resolve_columns
from dbnoil.data.trajectory import (
    _INT_RE,
    _NATIVE_ID,
    _NATIVE_POSITIONS,
    _NATIVE_TIME,
    DIM,
    DT_TOLERANCE,
    FORMAT_VERSION,
    MAX_DIM,
    MAX_ROWS,
    MIN_LENGTH,
    DataSource,
    DemonstrationsWarning,
    LoadedTracks,
    LoadReport,
    Trajectory,
    TrajectoryId,
    _as_id,
    _check_trajectory,
    _first_true,
    _float_array,
    _positive_seconds,
)
from dbnoil.errors import ConfigError, DataFormatError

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
        return type(self)._from_tracks(out._replace(source=new_src if src is not None else None))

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
        coordinates: Coordinates = "xy",
        jumps: JumpAction = "warn",
        jump_factor: float = JUMP_FACTOR,
        min_speed: float | None = None,
        ids: Literal["as_spelled", "numeric"] = "as_spelled",
        projection: Any = None,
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
        coordinates, jumps, jump_factor, min_speed, ids, projection:
            The cleaning of recorded tracks, as :meth:`load` takes them.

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
        cleaning = TrackCleaning(coordinates, jumps, jump_factor, min_speed, ids, projection)
        loaded = _assemble(
            None, spec, cells, rows, resample, max_gap, preamble=None, stacklevel=3,
            cleaning=cleaning,
        )  # fmt: skip
        return cls._from_tracks(loaded)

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
            members = npz_arrays_and_manifest(self._npz_arrays())
            with (
                atomic_write(path, "wb") as fh,
                zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_STORED) as zf,
            ):
                for member, data in members:
                    info = zipfile.ZipInfo(member, date_time=(1980, 1, 1, 0, 0, 0))
                    info.external_attr = 0o644 << 16
                    zf.writestr(info, data)
        else:
            text = self._csv_text(str(path))
            with atomic_write(path, "wb") as fh:
                fh.write(text.encode("utf-8"))
        return path

    def _npz_arrays(self) -> dict[str, np.ndarray]:
        labels = any(isinstance(i, str) for i in self.ids)
        arrays: dict[str, np.ndarray] = {"format_version": np.array(FORMAT_VERSION, dtype=np.int64)}
        if labels:
            arrays["trajectory_id"] = np.repeat(np.arange(len(self), dtype=np.int64), self.lengths)
            utf8, offsets = _encode_strings([str(i) for i in self.ids])
            arrays["labels_utf8"] = utf8
            arrays["labels_offsets"] = offsets
            arrays["labels_kind"] = np.array(
                [1 if isinstance(i, str) else 0 for i in self.ids], dtype=np.uint8
            )
        else:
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
        return (
            csv_first_line(self.n_samples, len(self), id_kind, origin, body.encode("utf-8")) + body
        )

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
        coordinates: Coordinates = "xy",
        jumps: JumpAction = "warn",
        jump_factor: float = JUMP_FACTOR,
        min_speed: float | None = None,
        ids: Literal["as_spelled", "numeric"] = "as_spelled",
        projection: Any = None,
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
        coordinates, jumps, jump_factor, min_speed, ids:
            CSV files without dbnoil's first line (recorded data) only; an ``.npz`` file in
            dbnoil's layout and a file dbnoil wrote are read as they are.
        coordinates:
            ``"xy"`` (default): positions in a metric frame; a warning when they look
            like degrees. ``"lonlat"``: the first two position columns are longitude
            and latitude in degrees, projected to metres about the data's centre
            (:class:`~dbnoil.data.cleaning.LocalProjection`, recorded in
            ``report.projection`` and, by fitting, in the expert).
        jumps:
            What to do with a track that jumps (a step faster than ``jump_factor`` times
            both its own and the data's median speed, :func:`~dbnoil.data.cleaning.find_jumps`):
            ``"warn"`` (default), ``"split"`` it there, or ``"drop"`` it; always reported.
        jump_factor:
            See ``jumps`` (default :data:`~dbnoil.data.cleaning.JUMP_FACTOR`).
        min_speed:
            Drop tracks whose median step speed is below this (units/s, metres/s with
            ``"lonlat"``), with a warning naming them; without it, a warning when most
            tracks barely move.
        ids:
            ``"as_spelled"`` (default): ``007`` and ``7`` are two tracks;
            ``"numeric"``: integer spellings are numbers (they merge).
        projection:
            With ``"lonlat"``: a :class:`~dbnoil.data.cleaning.LocalProjection` (or its
            ``to_dict()``, as an expert records it in ``metadata["projection"]``) to
            project with, so that new tracks land in that expert's frame.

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
        path = Path(path)
        kind = _kind(path)
        cleaning = TrackCleaning(coordinates, jumps, jump_factor, min_speed, ids, projection)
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
            given += [
                n
                for n, v, default in (
                    ("coordinates", coordinates, "xy"),
                    ("jumps", jumps, "warn"),
                    ("jump_factor", jump_factor, JUMP_FACTOR),
                    ("min_speed", min_speed, None),
                    ("ids", ids, "as_spelled"),
                    ("projection", projection, None),
                )
                if v != default
            ]
            if given or ignore_columns:
                raise ConfigError(
                    f"{', '.join(given) or 'ignore_columns'}: column options apply to CSV "
                    f"files; {path} is an .npz file in dbnoil's layout"
                )
            return cls._from_tracks(read_npz_tracks(path, resample, max_gap))
        return cls._from_tracks(
            read_csv_tracks(
                path,
                id_column,
                time_column,
                position_columns,
                true_position_columns,
                ignore_columns,
                resample,
                max_gap,
                cleaning,
            )
        )

    @classmethod
    def _from_tracks(cls, tracks: LoadedTracks) -> Demonstrations:
        """The demonstrations a loader read (:class:`~dbnoil.data.trajectory.LoadedTracks`)."""
        return cls(**tracks._asdict())


def check_moves(demos: Demonstrations) -> None:
    """Raise :class:`DataFormatError` when no trajectory of ``demos`` ever moves.

    Used by fitting: a motionless teacher gives an expert with one zero-speed cluster, whose
    learner never moves, at imitation cost 0. Motion is measured against the resolution of
    the positions themselves (a spread of at most 4 units in the last place of the largest
    coordinate is none), so tracks in tiny units or far from the origin are judged alike.
    """
    scale = max(float(np.max(np.abs(z))) for z in demos.positions)
    tol = 4.0 * float(np.spacing(scale))
    span = max(float(np.max(np.ptp(z, axis=0))) for z in demos.positions)
    if span <= tol:
        src = demos.source
        raise DataFormatError(
            f"the demonstrations do not move: in all {len(demos)} trajectories every "
            f"position equals the first to within float rounding (largest spread {span:.3g} "
            f"at coordinates up to {scale:.3g}); an expert needs motion to imitate",
            path=None if src is None else src.path,
            field="positions" if src is None else ",".join(src.position_columns),
        )


def _kind(path: Path) -> Literal["npz", "csv"]:
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise DataFormatError(
            f"unknown file suffix {path.suffix!r}; demonstrations are stored as .npz or .csv",
            path=str(path),
        )
    return "npz" if suffix == ".npz" else "csv"


def _encode_strings(values: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    encoded = [v.encode("utf-8") for v in values]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in encoded])]).astype(np.int64)
    data = np.frombuffer(b"".join(encoded), dtype=np.uint8).copy()
    return data, offsets
