"""The files of demonstrations: dbnoil's CSV (with its first line) and NPZ layouts.

Read through :mod:`dbnoil._core.safe_reading` (NPZ) and a bounded read (CSV); each reader returns
a :class:`~dbnoil.data.trajectory.LoadedTracks`, from which
:class:`~dbnoil.data.demonstrations.Demonstrations` builds itself. The layouts are documented in
:mod:`dbnoil.data.demonstrations`.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import re
import zlib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.safe_reading import SafeZip, parse_json, read_regular_file
from dbnoil.data.cleaning import TrackCleaning
from dbnoil.data.tracks import (
    _assemble,
    _Columns,
    _resolve_columns,
    _to_datetime,
)
from dbnoil.data.trajectory import (
    _INT64_MAX,
    _INT64_MIN,
    _INT_RE,
    _NATIVE_POSITIONS,
    _NPZ_MEMBERS,
    _PREAMBLE,
    FORMAT_VERSION,
    MAX_CSV_BYTES,
    MAX_DIM,
    MAX_ROWS,
    LoadedTracks,
    RowLocator,
    TrajectoryId,
    _first_true,
    _label_problem,
)
from dbnoil.errors import DataFormatError

__all__ = [
    "FREE_NPZ_ROWS",
    "MAX_MANIFEST_BYTES",
    "NPZ_BYTES_PER_ROW",
    "csv_first_line",
    "npz_arrays_and_manifest",
    "npz_row_limit",
    "read_csv_tracks",
    "read_npz_tracks",
]

#: An NPZ file may hold this many rows whatever its size (:func:`npz_row_limit`).
FREE_NPZ_ROWS = 100_000
#: Beyond :data:`FREE_NPZ_ROWS`, one row per this many bytes of the file.
NPZ_BYTES_PER_ROW = 2
#: The largest manifest (bytes of JSON) of an NPZ file of format version 3.
MAX_MANIFEST_BYTES = 2**20
#: The manifest's own keys.
_MANIFEST_KEYS = ("format", "format_version", "ids", "arrays")
_MANIFEST_FORMAT = "dbnoil-demonstrations"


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
    known = {"format_version", "rows", "trajectories", "ids", "time_origin", "crc32", "sha256"}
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
    version = fields.get("format_version", "1")
    if version not in ("1", "2"):
        raise DataFormatError(
            f"format_version={version!r} in the first line; this dbnoil reads 1 and 2 (written "
            "by a newer dbnoil?)",
            path=path,
            row=1,
        )
    if version == "2" and (
        "crc32" in fields or not re.fullmatch(r"[0-9a-f]{64}", fields.get("sha256", ""))
    ):
        raise DataFormatError(
            "the first line of format_version=2 ends with sha256=<64 hex digits> (and has no "
            "crc32)",
            path=path,
            row=1,
        )
    if version == "1" and "sha256" in fields:
        raise DataFormatError(
            "sha256= in the first line belongs to format_version=2", path=path, row=1
        )
    origin = fields.get("time_origin")
    if origin is not None and _to_datetime(origin) is None:
        raise DataFormatError(
            f"time_origin={origin!r} in the first line is not an ISO 8601 date-time",
            path=path,
            row=1,
        )
    return fields


def csv_first_line(
    rows: int, trajectories: int, ids: str, time_origin: str | None, body: bytes
) -> str:
    """The first line of a CSV file of format version 2 (its newline included): the counts,
    the kind of ids, the time origin, then the SHA-256 of everything else the file holds,
    the line's own fields included, so that an edit of any of them is refused."""
    head = f"{_PREAMBLE} format_version=2 rows={rows} trajectories={trajectories} ids={ids}" + (
        "" if time_origin is None else f" time_origin={time_origin}"
    )
    digest = hashlib.sha256(head.encode("utf-8") + b"\n" + body).hexdigest()
    return f"{head} sha256={digest}\n"


def _cell_id(cells: list[str], index: int) -> TrajectoryId | None:
    if index >= len(cells) or not cells[index].strip():
        return None
    text = cells[index].strip()
    return int(text) if _INT_RE.fullmatch(text) else text


def read_csv_tracks(
    path: Path,
    id_column: str | None,
    time_column: str | None,
    position_columns: Sequence[str] | str | None,
    true_position_columns: Sequence[str] | str | None,
    ignore_columns: Sequence[str] | str,
    resample: float | None,
    max_gap: float | None,
    cleaning: TrackCleaning | None = None,
) -> LoadedTracks:
    """The tracks of a CSV file (a regular file of at most :data:`MAX_CSV_BYTES`); ``cleaning``
    applies to recorded data (a file without dbnoil's first line)."""
    name = str(path)
    data = read_regular_file(path, MAX_CSV_BYTES, error_cls=DataFormatError)
    if not data.strip():
        raise DataFormatError("the file is empty", path=name)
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
        body = data[data.index(b"\n") + 1 :]
        if "sha256" in preamble:
            head = first.rstrip("\r").rpartition(" sha256=")[0].encode("utf-8")
            if hashlib.sha256(head + b"\n" + body).hexdigest() != preamble["sha256"]:
                raise DataFormatError(
                    "the file is truncated or altered since dbnoil wrote it: its first line and "
                    "content do not match the SHA-256 in that line; a file edited on purpose is "
                    "read as it is once that first line is deleted",
                    path=name,
                    row=1,
                )
        if "crc32" in preamble:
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
        id_kind="auto" if preamble is None else preamble["ids"],  # type: ignore[arg-type]
        cleaning=cleaning if preamble is None else None,  # dbnoil's own files are clean
    )


# ---------------------------------------------------------------------------
# NPZ


def _reraise(exc: DataFormatError, name: str, key: str) -> DataFormatError:
    message = str(exc)
    prefix = f"file {name}: "
    if message.startswith(prefix):
        message = message[len(prefix) :]
    return DataFormatError(message, path=name, field=key)


def npz_row_limit(file_bytes: int) -> int:
    """The most rows an NPZ file of ``file_bytes`` bytes may hold: :data:`FREE_NPZ_ROWS`
    plus one per :data:`NPZ_BYTES_PER_ROW` bytes of the file, and at most :data:`MAX_ROWS`.

    dbnoil's own files take 24 to 56 bytes a row (they are not compressed); deflate makes
    about 3 of a row of recorded data; a file of 16 KiB announcing 4 million identical rows
    is refused from its ``.npy`` headers, before anything is allocated.

    >>> npz_row_limit(16 * 2**10)
    108192
    """
    return min(MAX_ROWS, FREE_NPZ_ROWS + file_bytes // NPZ_BYTES_PER_ROW)


def read_npz_tracks(path: Path, resample: float | None, max_gap: float | None) -> LoadedTracks:
    """The tracks of an NPZ file in dbnoil's layout (read with :class:`SafeZip`'s bounds, at
    most :func:`npz_row_limit` rows, every member checked against the manifest of format 3)."""
    name = str(path)
    arrays: dict[str, np.ndarray] = {}
    digests: dict[str, str] = {}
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
        rows_limit = npz_row_limit(zf.file_bytes)
        why = (
            f"a file of {zf.file_bytes:,} bytes holds at most {rows_limit:,} rows "
            f"({FREE_NPZ_ROWS:,} + 1 per {NPZ_BYTES_PER_ROW} bytes)"
        )

        def read(key: str, **kw: Any) -> np.ndarray:
            try:
                arr, digests[key] = zf.read_npy(members[key], digest=True, limit_note=why, **kw)
            except DataFormatError as exc:
                raise _reraise(exc, name, key) from exc
            return arr

        arrays["format_version"] = read("format_version", shape=(), max_elements=1)
        version = arrays["format_version"]
        if not np.issubdtype(version.dtype, np.integer) or int(version) not in (1, 2, 3):
            raise DataFormatError(
                f"unsupported format_version {version.tolist()!r}; this dbnoil reads versions "
                f"1 to {FORMAT_VERSION}",
                path=name,
                field="format_version",
            )
        if int(version) < 3 and "manifest_utf8" in members:
            raise DataFormatError(
                f"member 'manifest_utf8' belongs to format version 3, this file is version "
                f"{int(version)}",
                path=name,
                field="manifest_utf8",
            )
        arrays["trajectory_id"] = read("trajectory_id", ndim=1, max_elements=rows_limit)
        n = len(arrays["trajectory_id"])
        for key in ("t", "positions", "true_positions"):
            if key not in members:
                continue
            limit = rows_limit if key == "t" else rows_limit * MAX_DIM
            arrays[key] = read(key, ndim=1 if key == "t" else None, max_elements=limit)
        for key in ("labels_utf8", "labels_offsets", "labels_kind", "time_origin_utf8"):
            if key in members:
                arrays[key] = read(key, ndim=1)
        manifest = None
        if int(version) == 3:
            if "manifest_utf8" not in members:
                raise DataFormatError(
                    "missing array 'manifest_utf8' (format version 3 lists and digests every "
                    "array)",
                    path=name,
                    field="manifest_utf8",
                )
            manifest = read("manifest_utf8", ndim=1, dtype="|u1", max_elements=MAX_MANIFEST_BYTES)
    if manifest is not None:
        _check_manifest(manifest, arrays, digests, name)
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
    id_values: Any
    version = int(arrays["format_version"])
    if version == 2 or (version == 3 and "labels_utf8" in arrays):
        labels = _npz_label_table(arrays, tids, name)
        table = np.empty(len(labels), dtype=object)
        table[:] = labels
        id_values = table[tids]
    else:
        for key in ("labels_utf8", "labels_offsets", "labels_kind"):
            if key in arrays:
                raise DataFormatError(
                    f"member {key!r} belongs to a file of labels, this one has integer ids "
                    f"(format version {version})",
                    path=name,
                    field=key,
                )
        id_values = tids.astype(np.int64)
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
            raise RowLocator(name, ids=id_values).error(
                f"value {arr[row].tolist()!r} is not finite (NaN or infinity)", row, key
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
    tracks = _assemble(
        name,
        spec,
        cells,
        np.arange(n, dtype=np.int64),
        resample,
        max_gap,
        preamble=None,
        id_kind="given",
        codes=tids,
    )
    # messages after loading name the arrays of the file ("positions", "t")
    src = replace(
        tracks.source,
        position_columns=_NATIVE_POSITIONS[:d],
        true_position_columns=tuple(f"true_{c}" for c in _NATIVE_POSITIONS[:d])
        if true_names
        else (),
        time_origin=origin,
    )
    return tracks._replace(source=src)


def _npz_label_table(arrays: dict[str, np.ndarray], tids: np.ndarray, name: str) -> list[Any]:
    """The label table of a file of labels, every label and every row's index checked."""
    for key in ("labels_utf8", "labels_offsets", "labels_kind"):
        if key not in arrays:
            raise DataFormatError(
                f"missing array {key!r} (a file of labels stores the label table)",
                path=name,
                field=key,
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
    return labels


# ---------------------------------------------------------------------------
# the manifest of format version 3


def _array_entry(arr: np.ndarray, data: bytes) -> dict[str, Any]:
    return {
        "dtype": arr.dtype.str,
        "shape": [int(k) for k in arr.shape],
        "sha256": hashlib.sha256(data).hexdigest(),
    }


def npz_arrays_and_manifest(arrays: dict[str, np.ndarray]) -> list[tuple[str, bytes]]:
    """The members of an NPZ file of format version 3: each array's ``.npy`` bytes, then
    ``manifest_utf8``, the JSON that lists every array with its dtype, shape and SHA-256."""
    members: list[tuple[str, bytes]] = []
    listed: dict[str, Any] = {}
    for key, arr in arrays.items():
        data = _npy_bytes(arr)
        members.append((f"{key}.npy", data))
        listed[key] = _array_entry(arr, data)
    manifest = {
        "format": _MANIFEST_FORMAT,
        "format_version": FORMAT_VERSION,
        "ids": "labels" if "labels_utf8" in arrays else "int",
        "arrays": listed,
    }
    text = json.dumps(manifest, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    blob = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    members.append(("manifest_utf8.npy", _npy_bytes(blob)))
    return members


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def _check_manifest(
    blob: np.ndarray, arrays: dict[str, np.ndarray], digests: dict[str, str], name: str
) -> None:
    """Every array as the manifest lists it (dtype, shape, digest), and none else."""

    def bad(message: str) -> DataFormatError:
        return DataFormatError(message, path=name, field="manifest_utf8")

    manifest = parse_json(bytes(blob), DataFormatError, path=name, what="its manifest_utf8")
    if not isinstance(manifest, dict) or set(manifest) != set(_MANIFEST_KEYS):
        raise bad(f"the manifest must be a JSON object of exactly {list(_MANIFEST_KEYS)}")
    if manifest["format"] != _MANIFEST_FORMAT or manifest["format_version"] != 3:
        raise bad(f"the manifest must say format {_MANIFEST_FORMAT!r}, format_version 3")
    labels = "labels_utf8" in arrays
    if manifest["ids"] != ("labels" if labels else "int"):
        raise bad(
            f"the manifest says ids {manifest['ids']!r}, but the file "
            f"{'holds' if labels else 'lacks'} a label table"
        )
    listed = manifest["arrays"]
    present = {k for k in arrays if k != "manifest_utf8"}
    if not isinstance(listed, dict) or set(listed) != present:
        shown = sorted(listed) if isinstance(listed, dict) else listed
        raise bad(
            f"the manifest lists {shown!s:.200}, the file holds {sorted(present)} (an array "
            "added, removed or renamed)"
        )
    for key in sorted(present):
        entry = listed[key]
        arr = arrays[key]
        want = {"dtype": arr.dtype.str, "shape": list(arr.shape), "sha256": digests[key]}
        if entry != want:
            raise DataFormatError(
                f"does not match the manifest (dtype, shape and SHA-256 of {key!r}: the file was "
                "altered since dbnoil wrote it)",
                path=name,
                field=key,
            )
