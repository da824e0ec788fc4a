"""The building blocks of :class:`dbnoil.data.demonstrations.Demonstrations`: constants,
the load report, the data source, one trajectory, and the checks of ids and samples.

Kept apart so that the modules import one way: the loaders (:mod:`dbnoil.data.tracks`,
:mod:`dbnoil.data.files`) return a :class:`LoadedTracks`, and the container
(:mod:`dbnoil.data.demonstrations`), on top of them, builds itself from it. Every error
that points into an input is built by one :class:`RowLocator`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, NamedTuple, Union

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError

__all__ = [
    "DIM",
    "DT_TOLERANCE",
    "FORMAT_VERSION",
    "MAX_CSV_BYTES",
    "MAX_DIM",
    "MAX_ROWS",
    "MIN_LENGTH",
    "DataSource",
    "DemonstrationsWarning",
    "LoadReport",
    "LoadedTracks",
    "RowLocator",
    "Trajectory",
]

#: Dimension of the paper's positions (the plane); the default of the simulated world.
DIM = 2
#: Largest dimension of a position.
MAX_DIM = 3
#: Fewest samples a trajectory may have (a velocity and a change of velocity).
MIN_LENGTH = 3
#: Newest version written to, and accepted from, ``.npz`` files (3: a manifest lists and
#: digests every array; 1 and 2, without it, are still read).
FORMAT_VERSION = 3
#: Largest relative deviation of a time step from the median that :attr:`Demonstrations.dt`
#: accepts.
DT_TOLERANCE = 0.01

TrajectoryId = Union[int, str]  # noqa: UP007 (used at run time in isinstance-free aliases)
#: How a loader reads the ids of a column: ``"auto"`` (integers if every cell is one, else
#: labels), ``"int"``, ``"str"`` or ``"mixed"`` (a CSV's first line says which), ``"given"``
#: (already typed: an NPZ file, or demonstrations in memory).
IdKind = Literal["auto", "int", "str", "mixed", "given"]

_NATIVE_POSITIONS = ("x", "y", "z")
_NATIVE_ID, _NATIVE_TIME = "trajectory_id", "t"
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1
_INT_RE = re.compile(r"[+-]?[0-9]+")
_CONTROL_RE = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
_PREAMBLE = "# dbnoil"
_NPZ_MEMBERS = {
    "manifest_utf8",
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
    """Something in recorded tracks was dropped or left unused (never silently).

    Examples
    --------
    >>> import warnings
    >>> from dbnoil.data.demonstrations import Demonstrations
    >>> demos = Demonstrations.from_arrays([[[0.0], [1.0], [2.0], [9.0], [10.0]]],
    ...                                    times=[[0, 1, 2, 9, 10]])
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     pieces = demos.resample(max_gap=2.0)
    >>> pieces.ids, caught[0].category.__name__
    (('0#1',), 'DemonstrationsWarning')
    """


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
    short:
        Ids of the input's tracks with fewer than 3 distinct rows (dropped, with a warning).
    jumps:
        Ids of the tracks with a jump (:func:`dbnoil.data.cleaning.find_jumps`), whatever
        was done with them (``jumps="warn"``, ``"split"`` or ``"drop"``).
    motionless:
        Ids of the tracks dropped by ``min_speed``.
    projection:
        The projection of ``coordinates="lonlat"``
        (:meth:`dbnoil.data.cleaning.LocalProjection.to_dict`), or ``None``.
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
    short: tuple[str, ...] = ()
    jumps: tuple[str, ...] = ()
    motionless: tuple[str, ...] = ()
    projection: dict[str, Any] | None = None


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

    Examples
    --------
    >>> from dbnoil.data.demonstrations import Demonstrations
    >>> traj = Demonstrations.from_arrays([np.zeros((4, 2))], dt=0.5, ids=["a"])[0]
    >>> traj, len(traj), traj.t.tolist()
    (Trajectory(id='a', T=4), 4, [0.0, 0.5, 1.0, 1.5])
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


class LoadedTracks(NamedTuple):
    """What a loader read, ready to become a :class:`~dbnoil.data.demonstrations.Demonstrations`
    (``Demonstrations(**tracks._asdict())``).

    Attributes
    ----------
    positions:
        One ``(T_i, d)`` float64 array of observed positions per trajectory.
    times:
        One ``(T_i,)`` float64 array of times (s) per trajectory.
    ids:
        The trajectory ids.
    true_positions:
        One ``(T_i, d)`` array per trajectory, or ``None``.
    source:
        Where they came from.
    """

    positions: tuple[np.ndarray, ...]
    times: tuple[np.ndarray, ...]
    ids: tuple[TrajectoryId, ...]
    true_positions: tuple[np.ndarray, ...] | None
    source: DataSource


@dataclass(frozen=True)
class RowLocator:
    """Where the samples of an input came from: builds the errors that name the file, the
    trajectory, the row and the field of a sample.

    Attributes
    ----------
    path:
        The file, or ``None``.
    rows:
        The row reported for sample ``i`` is ``rows[i]`` (``None``: ``i`` itself).
    ids:
        The trajectory of sample ``i`` is ``ids[i]`` (``None``: not known per sample).

    Examples
    --------
    >>> where = RowLocator("demos.csv", rows=np.array([2, 3, 4]), ids=[7, 7, 7])
    >>> str(where.error("cannot parse 'a' as a number", 1, "x"))
    "file demos.csv, trajectory 7, row 3, field 'x': cannot parse 'a' as a number"
    """

    path: str | None
    rows: np.ndarray | None = None
    ids: Sequence[TrajectoryId] | None = None

    def row(self, index: int) -> int:
        """The row reported for sample ``index``."""
        return int(index) if self.rows is None else int(self.rows[index])

    def error(
        self,
        message: str,
        index: int | None = None,
        field: str | None = None,
        *,
        trajectory: TrajectoryId | None = None,
    ) -> DataFormatError:
        """A :class:`DataFormatError` about sample ``index`` (``None``: no sample) of ``field``;
        ``trajectory`` overrides the sample's own id."""
        if trajectory is None and self.ids is not None and index is not None:
            trajectory = self.ids[index]
        return DataFormatError(
            message,
            path=self.path,
            trajectory=trajectory,
            row=None if index is None else self.row(index),
            field=field,
        )


# ---------------------------------------------------------------------------
# validation shared by the class and the loaders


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
    where = RowLocator(path, rows)

    def error(message: str, index: int | None, field: str) -> DataFormatError:
        return where.error(message, index, field, trajectory=tid)

    if z.ndim != 2 or not 1 <= z.shape[1] <= MAX_DIM:
        raise error(
            f"positions must be coordinates of dimension 1 to {MAX_DIM}, an array of shape "
            f"(T, d); got shape {z.shape}",
            None,
            z_name,
        )
    if dim is not None and z.shape[1] != dim:
        raise error(
            f"positions of dimension {z.shape[1]}, but the first trajectory's have {dim}",
            None,
            z_name,
        )
    if t.ndim != 1 or len(t) != len(z):
        raise error(
            f"times must have shape ({len(z)},) to match the positions, got {t.shape}",
            None,
            t_name,
        )
    if len(t) < MIN_LENGTH:
        raise error(
            f"a trajectory needs at least {MIN_LENGTH} points, this one has {len(t)}",
            0 if len(t) else None,
            t_name,
        )
    _check_finite_points(z, "position", where, tid, z_name)
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        i = _first_true(bad_t)
        raise error(f"time {t[i]!r} is not finite", i, t_name)
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = _first_true(steps <= 0) + 1
        raise error(
            f"{t_name} must be strictly increasing within a trajectory: {t_name} = "
            f"{float(t[i])!r} follows {t_name} = {float(t[i - 1])!r}",
            i,
            t_name,
        )
    if true_z is not None:
        if true_z.shape != z.shape:
            raise error(
                f"true positions must have the positions' shape {z.shape}, got {true_z.shape}",
                None,
                true_name,
            )
        _check_finite_points(true_z, "true position", where, tid, true_name)


def _check_finite_points(
    points: np.ndarray, what: str, where: RowLocator, tid: TrajectoryId, field: str
) -> None:
    """A DataFormatError naming the first row of ``points`` with a NaN or an infinity."""
    bad = ~np.isfinite(points)
    if bad.any():
        i = _first_true(bad.any(axis=1))
        raise where.error(
            f"{what} {points[i].tolist()} is not finite (NaN or infinity)", i, field, trajectory=tid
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
