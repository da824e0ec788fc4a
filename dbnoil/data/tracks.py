"""Reading recorded tracks: columns, ids, times, grouping, duplicates, gaps and resampling.

The steps of :meth:`dbnoil.data.demonstrations.Demonstrations.load` and
:meth:`~dbnoil.data.demonstrations.Demonstrations.from_dataframe` documented in
:mod:`dbnoil.data.demonstrations`; the container is built by the constructor passed in
(:class:`~dbnoil.data.trajectory.LoadedTracks` is what :func:`_assemble` returns, and
:class:`~dbnoil.data.demonstrations.Demonstrations` builds itself from it).
"""

from __future__ import annotations

import datetime as _dt
import math
import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbnoil.data.cleaning import (
    LocalProjection,
    TrackCleaning,
    barely_moving,
    data_median_speed,
    degrees_hint,
    find_jumps,
)
from dbnoil.data.trajectory import (
    _INT64_MAX,
    _INT64_MIN,
    _INT_RE,
    _NATIVE_ID,
    _NATIVE_TIME,
    MAX_DIM,
    MAX_ROWS,
    MIN_LENGTH,
    DataSource,
    DemonstrationsWarning,
    IdKind,
    LoadedTracks,
    LoadReport,
    RowLocator,
    TrajectoryId,
    _as_id,
    _first_true,
    _label_problem,
    _positive_seconds,
)
from dbnoil.errors import ConfigError, DataFormatError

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

    counts = Counter(header)
    for col in header:
        if col and counts[col] > 1:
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
    in_header = set(counts)
    used = (id_col, t_col, *pos, *true)
    for col in used:
        if used.count(col) > 1:
            raise ConfigError(f"column {col!r} is given for two roles")
    for col, role in (
        [(id_col, "the id column"), (t_col, "the time column")]
        + [(c, "a position column") for c in pos]
        + [(c, "a true-position column") for c in true]
    ):
        if col not in in_header:
            raise missing(col, role)
    for col in ignore or ():
        if col not in in_header:
            raise missing(col, "named in ignore_columns")
        if col in used:
            raise ConfigError(f"column {col!r} is both used and in ignore_columns")
    skip = {*used, *(ignore or ())}
    unused = tuple(c for c in header if c not in skip)
    return _Columns(id_col, t_col, tuple(pos), tuple(true), unused)


# ---------------------------------------------------------------------------
# cells -> arrays


def _parse_ids(
    values: list[Any], where: RowLocator, col: str, kind: IdKind, as_spelled: bool = False
) -> list[TrajectoryId]:
    """Ids from cells: ``kind`` ``"auto"`` (ints if every cell is one), ``int``, ``str``, ``mixed``.

    With ``as_spelled``, ``"auto"`` reads text ids as labels as soon as one integer is
    spelled otherwise than its number (``007``, ``+7``), so that ``007`` and ``7`` differ.
    """

    def as_text(i: int, v: Any) -> str:
        if isinstance(v, str):
            return v.strip()
        if isinstance(v, (bool, np.bool_)) or v is None:
            raise where.error(f"trajectory id {v!r} is neither an integer nor a label", i, col)
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        if isinstance(v, (float, np.floating)):
            if math.isfinite(v) and float(v).is_integer():
                return str(int(v))
            raise where.error(
                f"trajectory id {v!r} is neither an integer nor a label (a missing value?)", i, col
            )
        return str(v).strip()

    if kind == "given" and isinstance(values, np.ndarray):
        return values  # an .npz file's ids, checked by its reader (integers or labels)
    if kind == "given":  # already typed (demonstrations in memory): only validated
        out_given: list[TrajectoryId] = []
        for i, v in enumerate(values):
            try:
                out_given.append(_as_id(v, i))
            except DataFormatError as exc:
                raise where.error(str(exc).split(": ", 1)[-1], i, col) from None
        return out_given
    texts = [as_text(i, v) for i, v in enumerate(values)]
    # "auto": numbers (a DataFrame's integer cells) are integer ids; text cells are all
    # integers or all labels, whichever every text cell allows
    is_text = [isinstance(v, str) for v in values]
    text_kind = kind
    if kind == "auto":
        ints = all(_INT_RE.fullmatch(s) for s, tx in zip(texts, is_text, strict=True) if tx)
        if ints and as_spelled:
            ints = all(str(int(s)) == s for s, tx in zip(texts, is_text, strict=True) if tx)
        text_kind = "int" if ints else "str"
    out: list[TrajectoryId] = []
    for i, s in enumerate(texts):
        cell_kind = "int" if kind == "auto" and not is_text[i] else text_kind
        if cell_kind == "str" or (cell_kind == "mixed" and not _INT_RE.fullmatch(s)):
            why = _label_problem(s)
            if why is not None:
                raise where.error(f"trajectory label {s!r} is refused ({why})", i, col)
            out.append(s)
            continue
        if not _INT_RE.fullmatch(s):
            raise where.error(f"cannot parse {s!r} as an integer trajectory id", i, col)
        value = int(s)
        if not _INT64_MIN <= value <= _INT64_MAX:
            raise where.error(
                f"trajectory id {value} does not fit in a 64-bit integer (ids outside int64 are "
                "refused rather than wrapped)",
                i,
                col,
            )
        out.append(value)
    return out


def _parse_floats(values: list[Any], where: RowLocator, col: str) -> np.ndarray:
    if isinstance(values, np.ndarray) and values.dtype.kind in "iuf":
        out = values.astype(np.float64)
        bad = ~np.isfinite(out)
        if bad.any():
            i = _first_true(bad)
            raise where.error(f"{float(out[i])!r} is not finite (NaN or infinity)", i, col)
        return out
    out = np.empty(len(values), dtype=np.float64)
    for i, v in enumerate(values):
        if isinstance(v, str) and not v.isascii():  # float() reads "١" and "１" as 1
            raise where.error(
                f"cannot parse {v!r} as a number (it holds characters beyond ASCII)", i, col
            )
        try:
            if isinstance(v, (bool, np.bool_)):
                raise TypeError
            x = float(v)
        except (TypeError, ValueError, OverflowError):
            raise where.error(f"cannot parse {v!r} as a number", i, col) from None
        if not math.isfinite(x):
            text = v.strip() if isinstance(v, str) else v
            raise where.error(f"{text!r} is not finite (NaN, infinity or a missing value)", i, col)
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


def _parse_times(values: list[Any], where: RowLocator, col: str) -> tuple[np.ndarray, str | None]:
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
        return _parse_floats(values, where, col), None
    # the first value decides: numbers (seconds) or date-times; a later cell of the
    # other kind is then an error naming that cell
    if numeric(values[0]):
        return _parse_floats(values, where, col), None
    stamps: list[_dt.datetime] = []
    aware: bool | None = None
    for i, v in enumerate(values):
        stamp = _to_datetime(v)
        if stamp is None:
            raise where.error(
                f"cannot parse {v!r} as a time: give seconds or ISO 8601 date-times "
                "(e.g. 2020-06-30T00:01:07Z) in one column, not both",
                i,
                col,
            )
        is_aware = stamp.tzinfo is not None and stamp.utcoffset() is not None
        if aware is None:
            aware = is_aware
        elif aware != is_aware:
            raise where.error(
                f"date-time {v!r} {'has' if is_aware else 'lacks'} a UTC offset, unlike the "
                "column's first one; give every time with an offset or none",
                i,
                col,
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


#: ``resample`` makes at most this many samples, or :data:`MAX_RESAMPLE_FACTOR` times the
#: input's rows when that is more (and never more than :data:`MAX_ROWS`).
FREE_RESAMPLE_SAMPLES = 100_000
#: See :data:`FREE_RESAMPLE_SAMPLES`.
MAX_RESAMPLE_FACTOR = 100


def _grouped(
    tids: Sequence[TrajectoryId], codes: np.ndarray | None
) -> dict[TrajectoryId, np.ndarray]:
    """The rows of each id, ids in the order of their first row, rows in file order."""
    if codes is None:
        lists: dict[TrajectoryId, list[int]] = {}
        for i, tid in enumerate(tids):
            lists.setdefault(tid, []).append(i)
        return {tid: np.array(m, dtype=np.int64) for tid, m in lists.items()}
    if not len(codes):
        return {}
    uniq, first, inverse = np.unique(codes, return_index=True, return_inverse=True)
    by_first = np.argsort(first, kind="stable")
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[by_first] = np.arange(len(uniq))
    group = rank[inverse.reshape(-1)]
    order = np.argsort(group, kind="stable").astype(np.int64)
    bounds = np.cumsum(np.bincount(group, minlength=len(uniq)))[:-1]
    out: dict[TrajectoryId, np.ndarray] = {}
    for part in np.split(order, bounds):
        tid = tids[int(part[0])]
        out[int(tid) if isinstance(tid, np.integer) else tid] = part
    return out


def _resample_sizes(
    pieces: list[tuple[TrajectoryId, np.ndarray]],
    t: np.ndarray,
    resample: float,
    n_rows: int,
    where: RowLocator,
    time_field: str,
) -> list[int]:
    """The samples ``resample`` makes of each piece, counted (exactly) before any is made."""
    limit = min(MAX_ROWS, max(FREE_RESAMPLE_SAMPLES, MAX_RESAMPLE_FACTOR * n_rows))
    sizes: list[int] = []
    total = 0
    for label, piece in pieces:
        span = float(t[piece[-1]] - t[piece[0]])
        steps = span / resample * (1 + 1e-12) + 1e-9
        n = math.floor(steps) + 1 if steps <= limit else limit + 1
        total += n
        if total > limit:
            raise where.error(
                f"resample={resample:g} s would make more than {limit:,} samples from "
                f"{n_rows:,} rows (at most {MAX_RESAMPLE_FACTOR} times the rows or "
                f"{FREE_RESAMPLE_SAMPLES:,}, and at most {MAX_ROWS:,}; this trajectory alone "
                f"spans {span:g} s); give a longer step or a max_gap",
                int(piece[0]),
                time_field,
                trajectory=label,
            )
        sizes.append(n)
    return sizes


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
    id_kind: IdKind = "auto",
    stacklevel: int = 4,
    codes: np.ndarray | None = None,
    cleaning: TrackCleaning | None = None,
) -> LoadedTracks:
    """Parse the columns, group, drop duplicates, clean, split, resample; see the module
    docs. ``cleaning`` (the loaders' options) is None when demonstrations are re-assembled
    (:meth:`~dbnoil.data.demonstrations.Demonstrations.resample`): nothing is cleaned.

    ``codes``: one integer per row that is equal exactly for the rows of one id (an NPZ
    file's ids or label indices), so that the rows are grouped without a Python loop.
    """
    resample = _positive_seconds("resample", resample)
    max_gap = _positive_seconds("max_gap", max_gap)
    prefix = "" if path is None else f"{path}: "
    tids = _parse_ids(
        cells[spec.id], RowLocator(path, rows), spec.id, id_kind,
        as_spelled=cleaning is not None and cleaning.ids == "as_spelled",
    )  # fmt: skip
    where = RowLocator(path, rows, tids)
    t, origin = _parse_times(cells[spec.time], where, spec.time)
    z = np.stack([_parse_floats(cells[c], where, c) for c in spec.positions], axis=1)
    true_z = (
        np.stack([_parse_floats(cells[c], where, c) for c in spec.true], axis=1)
        if spec.true
        else None
    )
    projection = None
    if cleaning is not None and cleaning.coordinates == "lonlat":
        projection = _project_lonlat(z, true_z, spec, rows, tids, path, cleaning.projection)
    if preamble is not None:
        origin = preamble.get("time_origin", origin)
    groups = _grouped(tids, codes)
    n_rows = len(rows)
    if preamble is not None:
        want_rows, want_traj = int(preamble["rows"]), int(preamble["trajectories"])
        if want_rows != n_rows or want_traj != len(groups):
            raise DataFormatError(
                f"the file is truncated or altered: its first line records {want_rows} rows and "
                f"{want_traj} trajectories, but it holds {n_rows} rows and {len(groups)} "
                "trajectories",
                path=path,
                row=int(rows[-1]) if len(rows) else None,
            )
    values = z if true_z is None else np.concatenate([z, true_z], axis=1)
    value_cols = (*spec.positions, *spec.true)
    n_dup = n_reordered = n_splits = 0
    short: list[str] = []
    tracks: list[tuple[TrajectoryId, Any]] = []
    for tid, idx in groups.items():
        order = np.argsort(t[idx], kind="stable")
        if np.any(order != np.arange(len(idx))):
            n_reordered += 1
        idx = idx[order]
        same = np.flatnonzero(np.diff(t[idx]) == 0) + 1
        if same.size:
            # each sample against the one before it at that time: all equal, or a conflict
            a, b = idx[same - 1], idx[same]
            differ = values[a] != values[b]
            if differ.any():
                j = _first_true(differ.any(axis=1))
                k = _first_true(differ[j])
                a_j, b_j = int(a[j]), int(b[j])
                when = cells[spec.time][b_j]
                when = when.strip() if isinstance(when, str) else when
                raise where.error(
                    f"conflicting duplicate: rows {int(rows[a_j])} and {int(rows[b_j])} have the "
                    f"same {spec.time} ({when!s}) but {value_cols[k]} {float(values[a_j, k])!r} "
                    f"and {float(values[b_j, k])!r}",
                    b_j,
                    value_cols[k],
                )
            keep = np.ones(len(idx), dtype=bool)
            keep[same] = False
            n_dup += int(same.size)
            idx = idx[keep]
        if len(idx) < MIN_LENGTH:
            if cleaning is None:
                raise where.error(
                    f"a trajectory needs at least {MIN_LENGTH} points, this one has {len(idx)} "
                    "(remove it from the file)",
                    idx[0],
                    spec.time,
                )
            short.append(str(tid))
            continue
        tracks.append((tid, idx))
    jumped: list[str] = []
    motionless: list[str] = []
    if cleaning is not None and tracks:
        tracks, jumped, motionless, n_jump_splits = _clean_tracks(
            tracks, t, z, rows, spec, path, prefix, cleaning, stacklevel + 1
        )
        n_splits += n_jump_splits
    pieces: list[tuple[TrajectoryId, np.ndarray]] = []
    taken = set(groups)
    for tid, idx in tracks:
        split = [idx] if not isinstance(idx, list) else idx
        if max_gap is not None:
            gapped = []
            for piece in split:
                cuts = np.flatnonzero(np.diff(t[piece]) > max_gap) + 1
                gapped.extend(np.split(piece, cuts) if cuts.size else [piece])
            n_splits += len(gapped) - len(split)
            split = gapped
        for k, piece in enumerate(split, start=1):
            label: TrajectoryId = tid if len(split) == 1 else f"{tid}#{k}"
            if len(split) > 1:
                if label in taken:
                    raise where.error(
                        f"splitting at gaps longer than max_gap = {max_gap:g} s would label a "
                        f"piece {label!r}, which is already an id of the input",
                        piece[0],
                        spec.id,
                    )
                taken.add(label)
            pieces.append((label, piece))
    sizes = None
    if resample is not None:
        sizes = _resample_sizes(pieces, t, resample, n_rows, where, spec.time)
    dropped: list[str] = []
    out_z: list[np.ndarray] = []
    out_t: list[np.ndarray] = []
    out_true: list[np.ndarray] = []
    out_ids: list[TrajectoryId] = []
    out_rows: list[np.ndarray | None] = []
    for p, (label, piece) in enumerate(pieces):
        pt, pz = t[piece], z[piece]
        ptrue = None if true_z is None else true_z[piece]
        prow: np.ndarray | None = rows[piece]
        if sizes is not None and resample is not None:
            grid = pt[0] + resample * np.arange(sizes[p], dtype=np.float64)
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
        n_rows=n_rows,
        n_trajectories=len(groups),
        n_duplicates=n_dup,
        n_reordered=n_reordered,
        n_splits=n_splits,
        dropped=tuple(dropped),
        unused_columns=spec.unused,
        resample=resample,
        max_gap=max_gap,
        short=tuple(short),
        jumps=tuple(jumped),
        motionless=tuple(motionless),
        projection=None if projection is None else projection.to_dict(),
    )
    if short:
        warnings.warn(
            f"{prefix}dropped {len(short)} track(s) with fewer than {MIN_LENGTH} distinct rows: "
            + _shown(short),
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    if spec.unused:
        warnings.warn(
            f"{prefix}column(s) {list(spec.unused)} not used (give them in position_columns to "
            "use them as coordinates, or in ignore_columns to silence this warning)",
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    if n_dup:
        warnings.warn(
            f"{prefix}dropped {n_dup} exact duplicate row(s) (same id, time and values)",
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    if dropped:
        shown = ", ".join(repr(d) for d in dropped[:5]) + (" ..." if len(dropped) > 5 else "")
        warnings.warn(
            f"{prefix}dropped {len(dropped)} piece(s) with fewer than {MIN_LENGTH} samples after "
            f"max_gap/resample: {shown}",
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    if not out_ids:
        raise DataFormatError(
            f"no trajectory of at least {MIN_LENGTH} samples is left after cleaning and "
            f"max_gap/resample ({len(short)} short track(s), {len(motionless)} motionless, "
            f"{len(dropped)} piece(s) dropped)",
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
    return LoadedTracks(
        positions=tuple(out_z),
        times=tuple(out_t),
        ids=tuple(out_ids),
        true_positions=tuple(out_true) if true_z is not None else None,
        source=source,
    )


def _shown(labels: list[str], k: int = 5) -> str:
    return ", ".join(repr(x) for x in labels[:k]) + (f" ... ({len(labels)})" if len(labels) > k else "")


def _project_lonlat(
    z: np.ndarray,
    true_z: np.ndarray | None,
    spec: _Columns,
    rows: np.ndarray,
    tids: list[TrajectoryId],
    path: str | None,
    given: LocalProjection | None = None,
) -> LocalProjection:
    """Longitude/latitude (the first two position columns, degrees) to metres, in place,
    about the data's centre (:class:`~dbnoil.data.cleaning.LocalProjection`)."""
    if z.shape[1] < 2:
        raise ConfigError(
            "coordinates='lonlat' needs two position columns, longitude then latitude; got "
            f"{list(spec.positions)}"
        )
    for k, (limit, what) in enumerate(((360.0, "longitude"), (90.0, "latitude"))):
        bad = np.flatnonzero(np.abs(z[:, k]) > limit)
        if bad.size:
            i = int(bad[0])
            raise DataFormatError(
                f"{float(z[i, k])!r} is not a {what} in degrees (coordinates='lonlat')",
                path=path,
                trajectory=tids[i],
                row=int(rows[i]),
                field=spec.positions[k],
            )
    proj = LocalProjection.about(z[:, 0], z[:, 1]) if given is None else given
    z[:, 0], z[:, 1] = proj.forward(z[:, 0], z[:, 1])
    if true_z is not None:
        true_z[:, 0], true_z[:, 1] = proj.forward(true_z[:, 0], true_z[:, 1])
    return proj


def _clean_tracks(
    tracks: list[tuple[TrajectoryId, np.ndarray]],
    t: np.ndarray,
    z: np.ndarray,
    rows: np.ndarray,
    spec: _Columns,
    path: str | None,
    where: str,
    cleaning: TrackCleaning,
    stacklevel: int,
) -> tuple[list[tuple[TrajectoryId, Any]], list[str], list[str], int]:
    """The jump check and the motionless filter (:mod:`dbnoil.data.cleaning`) on the
    tracks' sorted, de-duplicated rows; returns the tracks kept (a track split at its jumps
    holds the list of its pieces), the ids with jumps, the ids dropped as motionless and
    the number of extra pieces made."""
    median = data_median_speed([(t[idx], z[idx]) for _, idx in tracks])
    if cleaning.coordinates == "xy":
        hint = degrees_hint(spec.positions, z, median)
        if hint is not None:
            warnings.warn(
                f"{where}the positions look like degrees ({hint}); they are used as planar "
                "units. Pass coordinates='lonlat' (--lonlat) to project longitude/latitude to "
                "metres",
                DemonstrationsWarning,
                stacklevel=stacklevel,
            )
    jumped: list[str] = []
    notes: list[str] = []
    kept: list[tuple[TrajectoryId, Any]] = []
    n_extra = 0
    for tid, idx in tracks:
        steps = find_jumps(t[idx], z[idx], median, cleaning.jump_factor)
        if steps.size == 0:
            kept.append((tid, idx))
            continue
        jumped.append(str(tid))
        i = int(steps[0])
        v = float(np.linalg.norm(z[idx[i + 1]] - z[idx[i]]) / (t[idx[i + 1]] - t[idx[i]]))
        notes.append(
            f"{tid!r} at row {int(rows[idx[i + 1]])} ({v:.4g} units/s"
            + (f", {steps.size} jump(s)" if steps.size > 1 else "")
            + ")"
        )
        if cleaning.jumps == "warn":
            kept.append((tid, idx))
        elif cleaning.jumps == "split":
            pieces = np.split(idx, steps + 1)
            n_extra += len(pieces) - 1
            kept.append((tid, pieces))
        # "drop": the track is left out
    if jumped:
        done = {
            "warn": "kept as they are (jumps='split' or 'drop' to act on them)",
            "split": "split there (pieces too short are dropped below)",
            "drop": "dropped",
        }[cleaning.jumps]
        warnings.warn(
            f"{where}{len(jumped)} track(s) jump faster than {cleaning.jump_factor:g} times "
            f"both their own and the data's median speed ({median:.4g} units/s), {done}: "
            + "; ".join(notes[:5])
            + (" ..." if len(notes) > 5 else ""),
            DemonstrationsWarning,
            stacklevel=stacklevel,
        )
    motionless: list[str] = []
    if kept:
        rows_of = [np.concatenate(i) if isinstance(i, list) else i for _, i in kept]
        speeds = []
        for idx in rows_of:
            v = np.linalg.norm(np.diff(z[idx], axis=0), axis=1) / np.diff(t[idx])
            speeds.append(float(np.median(v)) if v.size else 0.0)
        allz = z[np.concatenate(rows_of)]
        data_extent = float(np.linalg.norm(np.ptp(allz, axis=0)))
        extents = [float(np.linalg.norm(np.ptp(z[idx], axis=0))) for idx in rows_of]
        still = barely_moving(extents, data_extent)
        if cleaning.min_speed is not None:
            slow = [k for k, v in enumerate(speeds) if v < cleaning.min_speed]
            motionless = [str(kept[k][0]) for k in slow]
            if slow:
                warnings.warn(
                    f"{where}dropped {len(slow)} of {len(kept)} track(s) whose median speed is "
                    f"below min_speed = {cleaning.min_speed:g} units/s: " + _shown(motionless),
                    DemonstrationsWarning,
                    stacklevel=stacklevel,
                )
            kept = [kt for k, kt in enumerate(kept) if k not in set(slow)]
        elif still.sum() * 2 > len(kept):
            moving = sorted(v for v, s in zip(speeds, still, strict=True) if not s)
            suggestion = f" (the others' median speeds start at {moving[0]:.3g})" if moving else ""
            warnings.warn(
                f"{where}{int(still.sum())} of {len(kept)} tracks barely move (their extent is "
                f"under 1% of the data's): they set the time and length units of fitting and "
                f"most starts of a world from the data. Give min_speed (units/s) to drop "
                f"them{suggestion}",
                DemonstrationsWarning,
                stacklevel=stacklevel,
            )
    return kept, jumped, motionless, n_extra
