"""Demonstrations: the teacher's odometry trajectories, in memory and on disk.

A :class:`Demonstrations` holds ``n`` trajectories, each a sequence of observed
positions ``Z`` (the odometry of the paper's eq. 1) sampled at strictly increasing
times, with an integer id, and optionally the true positions they were measured
from (known for simulated data).

Files
-----
The format follows the file's suffix (case-insensitive).

``.npz`` (written with :func:`numpy.savez`, read with ``allow_pickle=False``):

* ``format_version``: integer scalar, ``1``;
* ``trajectory_id``: ``(N,)`` integers;
* ``t``: ``(N,)`` times (s);
* ``positions``: ``(N, 2)`` observed positions;
* ``true_positions`` (optional): ``(N, 2)``.

``.csv`` (UTF-8, comma-separated, one header line): the columns ``trajectory_id``,
``t``, ``x``, ``y`` in any order, plus optionally ``true_x`` and ``true_y`` (both
or neither). Other columns are ignored, except one named ``z``, which is an error
(positions are 2-D). Floats are written with :func:`repr`, so a save/load round
trip is exact.

In both formats the rows of one trajectory are contiguous, in time order (``t``
strictly increasing), at least 3 of them, and every number is finite. Trajectories
come back in the order of their first row.

Errors
------
Every problem with a file or an array is a :class:`~dbnoil.errors.DataFormatError`
whose message and attributes name the file, the trajectory and the row where they
apply, and the field. Rows are counted as follows:

* CSV: the physical line number in the file, the header being row 1 (so the first
  data row is row 2), as a text editor shows it;
* NPZ: the 0-based index into the file's concatenated arrays;
* in-memory arrays (:class:`Demonstrations` itself): the 0-based sample index
  within the trajectory.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import os
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil.atomic import atomic_write
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.seeding import SeedLike, as_generator

__all__ = ["DIM", "FORMAT_VERSION", "MIN_LENGTH", "Demonstrations", "Trajectory"]

#: Dimension of a position (the plane).
DIM = 2
#: Fewest samples a trajectory may have (a velocity and a change of velocity).
MIN_LENGTH = 3
#: Version written to, and accepted from, ``.npz`` files.
FORMAT_VERSION = 1
#: Largest relative deviation of a time step from the median that :attr:`Demonstrations.dt`
#: accepts.
DT_TOLERANCE = 0.01

_CSV_REQUIRED = ("trajectory_id", "t", "x", "y")
_CSV_TRUE = ("true_x", "true_y")
_NPZ_REQUIRED = ("format_version", "trajectory_id", "t", "positions")
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
# What numpy, zipfile and zlib raise on a truncated or corrupted archive.
_NPZ_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One demonstration: a read-only view into a :class:`Demonstrations`.

    Attributes
    ----------
    id : int
        The trajectory id.
    t : numpy.ndarray
        Times, shape ``(T,)``, strictly increasing.
    z : numpy.ndarray
        Observed (odometry) positions, shape ``(T, 2)``.
    true_z : numpy.ndarray or None
        True positions, shape ``(T, 2)``, when known.
    """

    id: int
    t: np.ndarray
    z: np.ndarray
    true_z: np.ndarray | None = None

    def __len__(self) -> int:
        """Number of samples ``T``."""
        return len(self.t)

    def __repr__(self) -> str:
        return f"Trajectory(id={self.id}, T={len(self.t)})"


# ---------------------------------------------------------------------------
# validation shared by the class and the loaders


def _row_of(rows: np.ndarray | None, index: int) -> int:
    return int(index) if rows is None else int(rows[index])


def _first_true(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _check_trajectory(
    z: np.ndarray,
    t: np.ndarray,
    tid: int,
    *,
    true_z: np.ndarray | None = None,
    path: str | None = None,
    rows: np.ndarray | None = None,
    fields: tuple[str, str, str] = ("positions", "times", "true_positions"),
) -> None:
    """Validate one trajectory's float64 arrays; raise DataFormatError on the first problem.

    ``rows[i]`` is how sample ``i`` is reported (``None``: ``i`` itself); ``fields``
    names the position, time and true-position data in messages.
    """
    z_name, t_name, true_name = fields
    if z.ndim != 2 or z.shape[1] != DIM:
        raise DataFormatError(
            f"positions must be 2-D coordinates, an array of shape (T, {DIM}); got shape {z.shape}",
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
            f"t must be strictly increasing within a trajectory: t = {float(t[i])!r} follows "
            f"t = {float(t[i - 1])!r}",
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
    except (TypeError, ValueError) as exc:
        raise DataFormatError(
            f"cannot be read as an array of floats ({exc})", trajectory=tid, field=what
        ) from None
    arr.setflags(write=False)
    return arr


def _as_id(value: Any, index: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise DataFormatError(
            f"trajectory ids must be integers, got {value!r} at index {index}", field="ids"
        )
    if not _INT64_MIN <= int(value) <= _INT64_MAX:
        raise DataFormatError(
            f"trajectory id {int(value)} at index {index} does not fit in a 64-bit integer",
            field="ids",
        )
    return int(value)


# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class Demonstrations:
    """A set of demonstrations: observed positions, times and ids, one entry per trajectory.

    Parameters
    ----------
    positions:
        Observed (odometry) positions, one ``(T_i, 2)`` array per trajectory.
    times:
        Sampling times (s), one ``(T_i,)`` strictly increasing array per trajectory.
    ids:
        Distinct integer ids, one per trajectory.
    true_positions:
        The true positions, one ``(T_i, 2)`` array per trajectory, or ``None``
        (unknown, e.g. recorded data).

    Every array is copied to float64 and made read-only. Validation (at least one
    trajectory, matching lengths, ``T_i >= 3``, finite values, strictly increasing
    times, distinct ids) raises :class:`~dbnoil.errors.DataFormatError` naming the
    trajectory and the 0-based sample index.

    Examples
    --------
    >>> import numpy as np
    >>> demos = Demonstrations.from_arrays([np.zeros((4, 2)), np.ones((3, 2))], dt=0.5)
    >>> len(demos), demos.n_samples, demos.dt
    (2, 7, 0.5)
    >>> demos[1].id, demos[1].t.tolist()
    (1, [0.0, 0.5, 1.0])
    """

    positions: tuple[np.ndarray, ...]
    times: tuple[np.ndarray, ...]
    ids: tuple[int, ...]
    true_positions: tuple[np.ndarray, ...] | None = None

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
        ids = tuple(_as_id(v, i) for i, v in enumerate(self.ids))
        seen: set[int] = set()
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
        zs, ts, trues = [], [], []
        for i, tid in enumerate(ids):
            z = _float_array(self.positions[i], "positions", tid)
            t = _float_array(self.times[i], "times", tid)
            true_z = None if true_in is None else _float_array(true_in[i], "true_positions", tid)
            _check_trajectory(z, t, tid, true_z=true_z)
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

    def __getitem__(self, index: int) -> Trajectory:
        """The ``index``-th trajectory (by position, not id) as a :class:`Trajectory`."""
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)):
            raise TypeError(f"Demonstrations indices must be integers, got {type(index).__name__}")
        n = len(self)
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
        pairs = list(zip(self.positions, other.positions, strict=True)) + list(
            zip(self.times, other.times, strict=True)
        )
        if self.true_positions is not None and other.true_positions is not None:
            pairs += list(zip(self.true_positions, other.true_positions, strict=True))
        return all(a.shape == b.shape and np.array_equal(a, b) for a, b in pairs)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"Demonstrations(n={len(self)}, n_samples={self.n_samples}, dim={self.dim}, "
            f"true_positions={'yes' if self.true_positions is not None else 'no'})"
        )

    # ------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        """Dimension of a position (always 2)."""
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
        """First observed position of each trajectory, shape ``(n, 2)``."""
        return np.array([z[0] for z in self.positions], dtype=np.float64)

    @property
    def dt(self) -> float:
        """The sampling time: the median time step over all trajectories.

        Raises
        ------
        DataFormatError
            ("non-uniform sampling") if any step of any trajectory differs from the
            median by more than 1%, naming the first such trajectory and sample.
        """
        steps = [np.diff(t) for t in self.times]
        dt = float(np.median(np.concatenate(steps)))
        for tid, s in zip(self.ids, steps, strict=True):
            off = np.abs(s - dt) > DT_TOLERANCE * dt
            if off.any():
                i = _first_true(off)
                raise DataFormatError(
                    f"non-uniform sampling: the time step {float(s[i])!r} s to this sample differs "
                    f"from the median step {dt!r} s by more than {DT_TOLERANCE:.0%}",
                    trajectory=tid,
                    row=i + 1,
                    field="times",
                )
        return dt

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
        idx = [int(i) for i in np.asarray(indices, dtype=np.int64).reshape(-1)]
        chosen = [self[i] for i in idx]
        return Demonstrations(
            positions=tuple(c.z for c in chosen),
            times=tuple(c.t for c in chosen),
            ids=tuple(c.id for c in chosen),
            true_positions=None if self.true_positions is None else tuple(c.true_z for c in chosen),  # type: ignore[misc]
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
        ids: Sequence[int] | None = None,
        true_positions: Sequence[Any] | None = None,
    ) -> Demonstrations:
        """Build demonstrations from one ``(T_i, 2)`` array per trajectory.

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
            Trajectory ids; ``0 .. n-1`` by default.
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
                "give a list with one (T_i, 2) array per trajectory, not a single array",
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

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the demonstrations to ``path`` (``.npz`` or ``.csv``), atomically.

        Returns
        -------
        pathlib.Path
            The path written.

        Raises
        ------
        DataFormatError
            On an unknown suffix.
        """
        path = Path(path)
        kind = _kind(path)
        if kind == "npz":
            arrays: dict[str, np.ndarray] = {
                "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
                "trajectory_id": np.repeat(np.array(self.ids, dtype=np.int64), self.lengths),
                "t": np.concatenate(self.times),
                "positions": np.concatenate(self.positions),
            }
            if self.true_positions is not None:
                arrays["true_positions"] = np.concatenate(self.true_positions)
            with atomic_write(path, "wb") as fh:
                np.savez(fh, **arrays)  # type: ignore[arg-type]
        else:
            with atomic_write(path, "wb") as fh:
                fh.write(self._csv_text().encode("utf-8"))
        return path

    def _csv_text(self) -> str:
        columns = list(_CSV_REQUIRED)
        has_true = self.true_positions is not None
        if has_true:
            columns += list(_CSV_TRUE)
        lines = [",".join(columns)]
        for i, tid in enumerate(self.ids):
            t = self.times[i].tolist()
            z = self.positions[i].tolist()
            if has_true:
                tz = self.true_positions[i].tolist()  # type: ignore[index]
                for k in range(len(t)):
                    lines.append(
                        f"{tid},{t[k]!r},{z[k][0]!r},{z[k][1]!r},{tz[k][0]!r},{tz[k][1]!r}"
                    )
            else:
                for k in range(len(t)):
                    lines.append(f"{tid},{t[k]!r},{z[k][0]!r},{z[k][1]!r}")
        return "\n".join(lines) + "\n"

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Demonstrations:
        """Read demonstrations from a ``.npz`` or ``.csv`` file (see the module documentation).

        Raises
        ------
        DataFormatError
            On an unknown suffix, an unreadable, empty, truncated or corrupted file, a
            missing column or array, an unparsable or non-finite number, a wrong
            dimension, mismatched lengths, non-contiguous trajectories, times not
            strictly increasing, or a trajectory with fewer than 3 points. The
            message names the file, and where they apply the trajectory, the row
            and the field.
        """
        path = Path(path)
        kind = _kind(path)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise DataFormatError(f"cannot read the file: {exc}", path=str(path)) from exc
        if not data.strip():
            raise DataFormatError("the file is empty", path=str(path))
        if kind == "npz":
            return _load_npz(path)
        return _load_csv(path, data)


def _kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise DataFormatError(
            f"unknown file suffix {path.suffix!r}; demonstrations are stored as .npz or .csv",
            path=str(path),
        )
    return suffix[1:]


def _group(
    tids: Sequence[int] | np.ndarray,
    rows: np.ndarray | None,
    path: str,
    field: str,
) -> list[tuple[int, int, int]]:
    """Split contiguous runs of equal ids into ``(id, start, stop)``; reject repeats."""
    tids = np.asarray(tids, dtype=np.int64)
    bounds = np.concatenate(([0], np.flatnonzero(tids[1:] != tids[:-1]) + 1, [len(tids)]))
    groups: list[tuple[int, int, int]] = []
    first_row: dict[int, int] = {}
    for a, b in itertools.pairwise(bounds):
        tid = int(tids[a])
        if tid in first_row:
            raise DataFormatError(
                f"the rows of a trajectory must be contiguous: this trajectory started at row "
                f"{first_row[tid]}, was interrupted, and appears again here",
                path=path,
                trajectory=tid,
                row=_row_of(rows, int(a)),
                field=field,
            )
        first_row[tid] = _row_of(rows, int(a))
        groups.append((tid, int(a), int(b)))
    return groups


def _build(
    path: str,
    tids: np.ndarray,
    t: np.ndarray,
    z: np.ndarray,
    true_z: np.ndarray | None,
    rows: np.ndarray | None,
    fields: tuple[str, str, str, str],
) -> Demonstrations:
    id_field, z_field, t_field, true_field = fields
    groups = _group(tids, rows, path, id_field)
    zs, ts, trues = [], [], []
    for tid, a, b in groups:
        sub_rows = np.arange(a, b) if rows is None else rows[a:b]
        tz = None if true_z is None else true_z[a:b]
        _check_trajectory(
            z[a:b],
            t[a:b],
            tid,
            true_z=tz,
            path=path,
            rows=sub_rows,
            fields=(z_field, t_field, true_field),
        )
        zs.append(z[a:b])
        ts.append(t[a:b])
        trues.append(tz)
    return Demonstrations(
        positions=tuple(zs),
        times=tuple(ts),
        ids=tuple(g[0] for g in groups),
        true_positions=None if true_z is None else tuple(trues),  # type: ignore[arg-type]
    )


# ---------------------------------------------------------------------------
# NPZ


def _read_npz_arrays(path: Path) -> dict[str, np.ndarray]:
    """Read the known arrays of an .npz file; every numpy/zip failure is a DataFormatError."""
    name = str(path)
    arrays: dict[str, np.ndarray] = {}
    try:
        fh = path.open("rb")
    except OSError as exc:
        raise DataFormatError(f"cannot read the file: {exc}", path=name) from exc
    # numpy is given an open file (not the path) so that the file is closed even when
    # numpy or zipfile fail half-way.
    with fh:
        try:
            archive = np.load(fh, allow_pickle=False)
        except _NPZ_READ_ERRORS as exc:
            raise DataFormatError(
                f"not a readable .npz archive (truncated or corrupted?): {exc}", path=name
            ) from exc
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise DataFormatError("not an .npz archive (a single .npy array?)", path=name)
        with archive:
            for key in (*_NPZ_REQUIRED, "true_positions"):
                if key not in archive.files:
                    if key == "true_positions":
                        continue
                    raise DataFormatError(
                        f"missing array {key!r}; the file holds {sorted(archive.files)}",
                        path=name,
                        field=key,
                    )
                try:
                    arrays[key] = archive[key]
                except _NPZ_READ_ERRORS as exc:
                    raise DataFormatError(
                        f"cannot read array {key!r} (truncated or corrupted file?): {exc}",
                        path=name,
                        field=key,
                    ) from exc
    return arrays


def _load_npz(path: Path) -> Demonstrations:
    name = str(path)
    arrays = _read_npz_arrays(path)
    version = arrays["format_version"]
    if (
        version.size != 1
        or not np.issubdtype(version.dtype, np.integer)
        or int(version.reshape(-1)[0]) != FORMAT_VERSION
    ):
        raise DataFormatError(
            f"unsupported format_version {version.tolist()!r}; this dbnoil reads version "
            f"{FORMAT_VERSION}",
            path=name,
            field="format_version",
        )
    tids = arrays["trajectory_id"]
    if tids.ndim != 1 or not np.issubdtype(tids.dtype, np.integer):
        raise DataFormatError(
            f"must be a 1-D integer array, got dtype {tids.dtype} and shape {tids.shape}",
            path=name,
            field="trajectory_id",
        )
    floats: dict[str, np.ndarray] = {}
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
        want_ndim = 1 if key == "t" else 2
        if arr.ndim != want_ndim or (want_ndim == 2 and arr.shape[1] != DIM):
            shape = "(N,)" if key == "t" else f"(N, {DIM}) (2-D coordinates)"
            raise DataFormatError(
                f"wrong dimension: expected shape {shape}, got {arr.shape}", path=name, field=key
            )
        floats[key] = arr.astype(np.float64)
    n = len(tids)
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
    return _build(
        name,
        tids,
        floats["t"],
        floats["positions"],
        floats.get("true_positions"),
        None,
        ("trajectory_id", "positions", "t", "true_positions"),
    )


# ---------------------------------------------------------------------------
# CSV


def _parse_float(text: str, *, path: str, tid: int | None, row: int, field: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DataFormatError(
            f"cannot parse {text!r} as a number", path=path, trajectory=tid, row=row, field=field
        ) from None
    if not math.isfinite(value):
        raise DataFormatError(
            f"{text.strip()!r} is not finite (NaN or infinity)",
            path=path,
            trajectory=tid,
            row=row,
            field=field,
        )
    return value


def _parse_id(text: str, *, path: str, row: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise DataFormatError(
            f"cannot parse {text!r} as an integer trajectory id",
            path=path,
            row=row,
            field="trajectory_id",
        ) from None
    if not _INT64_MIN <= value <= _INT64_MAX:
        raise DataFormatError(
            f"trajectory id {value} does not fit in a 64-bit integer",
            path=path,
            row=row,
            field="trajectory_id",
        )
    return value


def _load_csv(path: Path, data: bytes) -> Demonstrations:
    name = str(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"not UTF-8 text: {exc}", path=name) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    header_row = 0
    try:
        for cells in reader:
            if cells:
                header = [c.strip() for c in cells]
                header_row = reader.line_num
                break
    except csv.Error as exc:
        raise DataFormatError(f"malformed CSV: {exc}", path=name, row=reader.line_num) from None
    if header is None:
        raise DataFormatError("the file is empty (no header)", path=name)
    for col in header:
        if col.lower() == "z":
            raise DataFormatError(
                f"wrong dimension: the column {col!r} looks like a third coordinate; "
                f"positions must be 2-D (x, y)",
                path=name,
                row=header_row,
                field=col,
            )
        if header.count(col) > 1 and col:
            raise DataFormatError(
                f"column {col!r} appears more than once in the header",
                path=name,
                row=header_row,
                field=col,
            )
    for col in _CSV_REQUIRED:
        if col not in header:
            raise DataFormatError(
                f"missing column {col!r}; the header must name {list(_CSV_REQUIRED)} "
                f"(got {header})",
                path=name,
                row=header_row,
                field=col,
            )
    present_true = [c for c in _CSV_TRUE if c in header]
    if len(present_true) == 1:
        other = next(c for c in _CSV_TRUE if c not in header)
        raise DataFormatError(
            f"missing column {other!r}: true positions need both true_x and true_y",
            path=name,
            row=header_row,
            field=other,
        )
    has_true = bool(present_true)
    value_cols = ["t", "x", "y", *(_CSV_TRUE if has_true else ())]
    col_index = {c: header.index(c) for c in (*_CSV_REQUIRED, *present_true)}
    width = len(header)
    tids: list[int] = []
    rows: list[int] = []
    values: list[list[float]] = []
    try:
        for cells in reader:
            if not cells:
                continue
            row = reader.line_num
            id_col = col_index["trajectory_id"]
            tid = _parse_id(cells[id_col], path=name, row=row) if id_col < len(cells) else None
            if len(cells) != width or tid is None:
                raise DataFormatError(
                    f"the row has {len(cells)} fields but the header has {width} "
                    f"(truncated or malformed line?)",
                    path=name,
                    trajectory=tid,
                    row=row,
                )
            values.append(
                [
                    _parse_float(cells[col_index[c]], path=name, tid=tid, row=row, field=c)
                    for c in value_cols
                ]
            )
            tids.append(tid)
            rows.append(row)
    except csv.Error as exc:
        raise DataFormatError(f"malformed CSV: {exc}", path=name, row=reader.line_num) from None
    if not values:
        raise DataFormatError("the file has a header but no data rows", path=name, row=header_row)
    table = np.array(values, dtype=np.float64)
    return _build(
        name,
        np.array(tids, dtype=np.int64),
        table[:, 0],
        table[:, 1:3],
        table[:, 3:5] if has_true else None,
        np.array(rows, dtype=np.int64),
        ("trajectory_id", "x", "t", "true_x"),
    )
