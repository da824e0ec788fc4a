"""Saving and loading dbnoil models in a versioned file format that runs no code.

A saved model is one zip archive (an ``.npz`` in numpy's sense: every array is an
``.npy`` member, so ``np.load(path, allow_pickle=False)["emission/means"]`` reads
one) holding a JSON header and the model's arrays. Nothing in it is pickled:
arrays are read with ``allow_pickle=False`` and only plain numeric dtypes are
accepted, the header is parsed with :func:`json.loads`. Any file name will do.

Container (shared by every dbnoil file kind)
--------------------------------------------
Members, in this order, deflate-compressed, with the fixed time stamp
1980-01-01 00:00:00 (saving the same model twice gives the same bytes):

``header.json``
    A UTF-8 JSON object (see below).
``<name>.npy``
    One per array listed in the header's ``arrays`` table, in the table's order,
    in the NPY format (version 1.0, or 2.0 for very large headers), written with
    ``allow_pickle=False``. ``<name>`` is made of ``/``-separated words of
    ``[A-Za-z0-9_]``, e.g. ``emission/means.npy``.

No other member is allowed. Every container header has these keys:

``format`` (str)
    The file kind, ``"dbnoil-<kind>"``: ``"dbnoil-expert"`` for an :class:`ExpertDBN`.
``format_version`` (int >= 1)
    The version of that kind's layout (:data:`EXPERT_FORMAT_VERSION` for experts).
``dbnoil_version`` (str)
    The dbnoil release that wrote the file (informational).
``header_sha256`` (str; from the version of each kind named in :func:`register_format`)
    The lower-case hex SHA-256 of the header itself, without this key, written in the
    canonical form of :func:`header_digest` (sorted keys, no white space, ASCII): every
    key of the header, and so (through ``arrays``) every array, is covered, so that an
    edited ``dt``, metadata or config is refused as corrupted. Files of the versions
    before (dbnoil 0.1) have no digest and are read as before.
``arrays`` (list)
    One object per array member: ``name`` (str), ``member`` (``name + ".npy"``),
    ``dtype`` (numpy's ``dtype.str``, e.g. ``"<f8"``, ``"<i8"``, ``"|b1"``),
    ``shape`` (list of ints) and ``sha256`` (lower-case hex SHA-256 of the
    member's complete ``.npy`` bytes). Only boolean, signed/unsigned integer and
    floating dtypes are allowed; object, string, structured and complex arrays
    are refused when writing and when reading.

plus the kind's own keys. JSON numbers are finite (``NaN`` and ``Infinity`` are
refused) and object keys are unique; ``header.json`` holds at most
:data:`MAX_HEADER_BYTES` (8 MiB) and :data:`MAX_HEADER_ELEMENTS` (a million) values.

Versioning
----------
A change to what a kind's files hold gives that kind a new ``format_version``.
Readers refuse versions greater than theirs ("saved by a newer dbnoil") and read
older versions through migrations (registered with :func:`register_format`, one step per version, applied
to the header and arrays before they are interpreted).

Errors
------
:func:`read_container` raises :class:`~dbnoil.errors.ModelFormatError`, with the
file named in the message, for every way a container can be wrong: missing or
unreadable, not a zip, truncated, corrupted (zip CRC, bad JSON, digest mismatch),
another format, a newer or unknown version, a refused dtype, inconsistent shapes.
:func:`write_container` writes through :func:`dbnoil._core.atomic.atomic_write`, so a
crash mid-write leaves the old file or none.

The formats
-----------
Each file kind documents its layout in its own module, next to this container:
:mod:`dbnoil.expert.file_format` (``dbnoil-expert``) and :mod:`dbnoil.learner.file_format`
(``dbnoil-learner``). A kind registers its version and migrations with
:func:`register_format`.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil._core.safe_reading import SafeZip, parse_json
from dbnoil._version import __version__
from dbnoil.errors import ModelError, ModelFormatError

__all__ = [
    "MAX_HEADER_BYTES",
    "MAX_HEADER_ELEMENTS",
    "RESERVED_KEYS",
    "format_error",
    "header_digest",
    "read_container",
    "register_format",
    "same_layout",
    "write_container",
]

PathLike = str | os.PathLike[str]

Migration = Callable[
    [dict[str, Any], dict[str, np.ndarray]], tuple[dict[str, Any], dict[str, np.ndarray]]
]

#: The newest format version this dbnoil writes and reads, per file kind
#: (filled by :func:`register_format` when a format's module is imported).
_FORMAT_VERSIONS: dict[str, int] = {}

#: ``(kind, version) -> migrate(header, arrays) -> (header, arrays)`` bringing a file of
#: ``version`` to ``version + 1``.
_MIGRATIONS: dict[tuple[str, int], Migration] = {}

#: The first version of each kind whose header carries ``header_sha256``.
_DIGEST_SINCE: dict[str, int] = {}


def register_format(
    kind: str,
    version: int,
    migrations: Mapping[int, Migration],
    *,
    header_digest_since: int | None = None,
) -> None:
    """Declare file kind ``"dbnoil-<kind>"`` at ``version``, with ``migrations[v]``
    bringing a file of version ``v`` to ``v + 1``; files of version
    ``header_digest_since`` and later carry (and must carry) ``header_sha256``."""
    _FORMAT_VERSIONS[kind] = int(version)
    for v, migrate in migrations.items():
        _MIGRATIONS[(kind, int(v))] = migrate
    if header_digest_since is not None:
        _DIGEST_SINCE[kind] = int(header_digest_since)


def same_layout(
    header: dict[str, Any], arrays: dict[str, np.ndarray]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The migration to a version that changed nothing but the container (the version that
    added ``header_sha256``): ``header`` and ``arrays`` as they are."""
    return header, arrays


def header_digest(header: Mapping[str, Any]) -> str:
    """The ``header_sha256`` of a container header: the SHA-256 of its canonical JSON
    (sorted keys, no white space, ASCII), without the ``header_sha256`` key itself.

    Examples
    --------
    >>> header_digest({"b": 1, "a": [0.5]}) == header_digest({"a": [0.5], "b": 1})
    True
    >>> len(header_digest({}))
    64
    """
    body = {k: v for k, v in header.items() if k != _DIGEST_KEY}
    text = json.dumps(
        body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    )
    return hashlib.sha256(text.encode("ascii")).hexdigest()


_HEADER_MEMBER = "header.json"
_DIGEST_KEY = "header_sha256"
_TABLE_KEYS = frozenset({"name", "member", "dtype", "shape", "sha256"})
RESERVED_KEYS = ("format", "format_version", "dbnoil_version", "arrays", _DIGEST_KEY)
_NAME_RE = re.compile(r"[A-Za-z0-9_]+(/[A-Za-z0-9_]+)*")
_SHA_RE = re.compile(r"[0-9a-f]{64}")
_ALLOWED_KINDS = frozenset("biuf")
#: The largest ``header.json`` read (bytes; dbnoil's own are about 10 KiB).
MAX_HEADER_BYTES = 8 * 2**20
#: The most values (objects, lists, numbers, strings) a ``header.json`` may hold.
MAX_HEADER_ELEMENTS = 1_000_000
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


# ===================================================================== container
def format_error(path: PathLike, message: str) -> ModelFormatError:
    exc = ModelFormatError(f"{os.fspath(path)}: {message}")
    exc.path = os.fspath(path)  # type: ignore[attr-defined]
    return exc


def _dtype_allowed(dtype: np.dtype) -> bool:
    return (
        dtype.kind in _ALLOWED_KINDS
        and not dtype.hasobject
        and dtype.fields is None
        and dtype.subdtype is None
    )


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=False)
    return buf.getvalue()


def _zip_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    return info


def write_container(
    path: PathLike,
    kind: str,
    header: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
) -> None:
    """Write a ``dbnoil-<kind>`` container atomically (see the module docstring).

    ``header`` holds the kind's own keys (JSON-ready; the container keys are added
    here) and ``arrays`` the arrays by name. A header that is not JSON-ready or an
    array of a refused dtype raises :class:`ModelError` before the file is touched.
    """
    version = _FORMAT_VERSIONS[kind]
    clash = [key for key in RESERVED_KEYS if key in header]
    if clash:
        raise ValueError(f"header keys {clash} are reserved for the container")
    members: list[tuple[str, bytes]] = []
    table: list[dict[str, Any]] = []
    for name, value in arrays.items():
        if not _NAME_RE.fullmatch(name):
            raise ValueError(f"invalid array name {name!r}")
        arr = np.asarray(value)
        if not _dtype_allowed(arr.dtype):
            raise ModelError(
                f"cannot save {os.fspath(path)}: array {name!r} has dtype {arr.dtype}; "
                "only boolean, integer and floating arrays can be stored"
            )
        data = _npy_bytes(arr)
        member = f"{name}.npy"
        members.append((member, data))
        table.append(
            {
                "name": name,
                "member": member,
                "dtype": arr.dtype.str,
                "shape": [int(n) for n in arr.shape],
                "sha256": hashlib.sha256(data).hexdigest(),
            }
        )
    full = {
        "format": f"dbnoil-{kind}",
        "format_version": version,
        "dbnoil_version": __version__,
        **header,
        "arrays": table,
    }
    try:
        if version >= _DIGEST_SINCE.get(kind, version + 1):
            full[_DIGEST_KEY] = header_digest(full)
        text = json.dumps(full, indent=2, allow_nan=False, ensure_ascii=True) + "\n"
    except (TypeError, ValueError, RecursionError) as exc:
        raise ModelError(
            f"cannot save {os.fspath(path)}: the header is not JSON-ready ({exc})"
        ) from exc
    with (
        atomic_write(path, "wb") as fh,
        zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf,
    ):
        zf.writestr(_zip_info(_HEADER_MEMBER), text.encode("utf-8"))
        for member, data in members:
            zf.writestr(_zip_info(member), data)


def _check_table(path: PathLike, table: Any) -> list[dict[str, Any]]:
    if not isinstance(table, list):
        raise format_error(path, "header.json: 'arrays' must be a list")
    seen: set[str] = set()
    for i, entry in enumerate(table):
        where = f"header.json: arrays[{i}]"
        if not isinstance(entry, dict) or set(entry) != _TABLE_KEYS:
            raise format_error(
                path, f"{where} must have exactly name, member, dtype, shape and sha256"
            )
        name = entry["name"]
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise format_error(path, f"{where}: invalid array name {name!r}")
        if name in seen:
            raise format_error(path, f"{where}: array {name!r} is listed twice")
        seen.add(name)
        if entry["member"] != f"{name}.npy":
            raise format_error(path, f"{where}: member of {name!r} must be {name + '.npy'!r}")
        shape = entry["shape"]
        if not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
        ):
            raise format_error(
                path, f"{where}: shape of {name!r} must be a list of non-negative ints"
            )
        if not isinstance(entry["sha256"], str) or not _SHA_RE.fullmatch(entry["sha256"]):
            raise format_error(
                path, f"{where}: sha256 of {name!r} must be 64 lower-case hex digits"
            )
        if not isinstance(entry["dtype"], str):
            raise format_error(path, f"{where}: dtype of {name!r} must be a string")
        try:
            dtype = np.dtype(entry["dtype"])
        except (TypeError, ValueError, SyntaxError) as exc:
            raise format_error(path, f"array {name!r}: unknown dtype {entry['dtype']!r}") from exc
        if not _dtype_allowed(dtype):
            raise format_error(
                path,
                f"array {name!r} has dtype {dtype}; refused "
                "(dbnoil files hold boolean, integer and floating arrays only)",
            )
    return table


def _check_digest(path: PathLike, header: dict[str, Any], kind: str, version: int) -> None:
    """``header_sha256`` present and right from the kind's digest version on, absent before."""
    since = _DIGEST_SINCE.get(kind)
    digest = header.get(_DIGEST_KEY)
    if since is None or version < since:
        if digest is not None:
            raise format_error(
                path, f"header.json: format version {version} has no {_DIGEST_KEY} key"
            )
        return
    if not isinstance(digest, str) or not _SHA_RE.fullmatch(digest):
        raise format_error(
            path,
            f"corrupted: header.json of format version {version} lacks its {_DIGEST_KEY} "
            "(64 lower-case hex digits)",
        )
    try:
        expected = header_digest(header)
    except (TypeError, ValueError, RecursionError) as exc:  # pragma: no cover (parsed JSON)
        raise format_error(path, f"corrupted: header.json cannot be digested ({exc})") from exc
    if digest != expected:
        raise format_error(
            path,
            "corrupted: header.json does not match its header_sha256 digest (edited or damaged "
            "since dbnoil wrote it)",
        )


def read_container(path: PathLike, kind: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and verify a ``dbnoil-<kind>`` container; return ``(header, arrays)``.

    Checks the zip, the header's JSON, format name and version, the arrays table,
    every member's digest, dtype and shape, and applies the migrations that bring
    an older version up to date. Every failure is a :class:`ModelFormatError`
    naming ``path``.
    """
    current = _FORMAT_VERSIONS[kind]
    expected_format = f"dbnoil-{kind}"
    # SafeZip: regular files only, bounded sizes, no duplicate or traversal member names,
    # declared sizes checked before anything is inflated (dbnoil._core.safe_reading)
    with SafeZip(path, ModelFormatError) as zf:
        names = zf.names
        if _HEADER_MEMBER not in names:
            raise format_error(path, f"not a dbnoil model file (no {_HEADER_MEMBER} member)")
        raw = zf.read_bytes(_HEADER_MEMBER, max_bytes=MAX_HEADER_BYTES)
        # strict JSON (unique keys, finite numbers, bounded integers, at most
        # MAX_HEADER_ELEMENTS values): dbnoil._core.safe_reading's reader
        header = parse_json(
            raw,
            ModelFormatError,
            path=path,
            what="corrupted: header.json",
            max_elements=MAX_HEADER_ELEMENTS,
        )
        if not isinstance(header, dict):
            raise format_error(path, "corrupted: header.json is not a JSON object")
        fmt = header.get("format")
        if fmt != expected_format:
            if isinstance(fmt, str) and fmt.startswith("dbnoil-"):
                raise format_error(
                    path, f"wrong format: the file holds {fmt!r}, not {expected_format!r}"
                )
            raise format_error(
                path, f"wrong format: not a {expected_format!r} file (format name {fmt!r})"
            )
        version = header.get("format_version")
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise format_error(
                path, f"unknown format version {version!r} (this dbnoil reads 1 to {current})"
            )
        if version > current:
            writer = header.get("dbnoil_version")
            by = f" (written by dbnoil {writer})" if isinstance(writer, str) else ""
            raise format_error(
                path,
                f"saved by a newer dbnoil; format version {version}, this dbnoil reads {current}{by}",
            )
        _check_digest(path, header, kind, version)
        table = _check_table(path, header.get("arrays"))
        listed = {entry["member"] for entry in table}
        for entry in table:
            if entry["member"] not in names:
                raise format_error(
                    path,
                    f"missing array {entry['name']!r} (no member {entry['member']!r} in the archive)",
                )
        extra = [n for n in names if n != _HEADER_MEMBER and n not in listed]
        if extra:
            raise format_error(path, f"unexpected member(s) {extra} not listed in header.json")
        arrays: dict[str, np.ndarray] = {}
        for entry in table:
            name = entry["name"]
            # the .npy header is checked against the table before anything is allocated
            arr, digest = zf.read_npy(
                entry["member"], shape=entry["shape"], dtype=entry["dtype"], digest=True
            )
            if digest != entry["sha256"]:
                raise format_error(
                    path, f"corrupted: array {name!r} does not match its SHA-256 digest"
                )
            arrays[name] = arr
    while version < current:
        migrate = _MIGRATIONS.get((kind, version))
        if migrate is None:
            raise format_error(
                path, f"format version {version} cannot be read by this dbnoil (no migration)"
            )
        try:
            header, arrays = migrate(header, arrays)
        except ModelFormatError:
            raise
        except Exception as exc:
            raise format_error(path, f"cannot migrate format version {version}: {exc}") from exc
        version += 1
        header["format_version"] = version
    return header, arrays
