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
``arrays`` (list)
    One object per array member: ``name`` (str), ``member`` (``name + ".npy"``),
    ``dtype`` (numpy's ``dtype.str``, e.g. ``"<f8"``, ``"<i8"``, ``"|b1"``),
    ``shape`` (list of ints) and ``sha256`` (lower-case hex SHA-256 of the
    member's complete ``.npy`` bytes). Only boolean, signed/unsigned integer and
    floating dtypes are allowed; object, string, structured and complex arrays
    are refused when writing and when reading.

plus the kind's own keys. JSON numbers are finite (``NaN`` and ``Infinity`` are
refused) and object keys are unique.

Expert file, ``format = "dbnoil-expert"``, ``format_version = 1``
------------------------------------------------------------------
Header keys besides the container's:

``dt`` (number > 0)
    Sampling time in seconds.
``n_clusters`` (int), ``dim`` (int)
    ``M`` and ``d`` (the generalized state has ``D = 2d`` components).
``cpds`` (list)
    The node/CPD layout of the 2-slice template, one object per CPD, in this order:
    ``{"name", "class", "kind", "nodes", "parents", "arrays"}`` where ``nodes`` is
    the list of template nodes ``[variable, slice]`` the CPD belongs to,
    ``parents`` the parents of the first node and ``arrays`` maps the CPD's
    parameter to its array name::

        initial      InitialCPD                    nodes S0      parents -        probabilities
        transition   TransitionCPD                 nodes S1      parents S0       matrix
        emission     ClusterGaussianCPD            nodes X0      parents S0       means, covariances
        dynamics     ConditionalLinearGaussianCPD  nodes X1      parents X0, S1   A, B, inputs, noise
        observation  LinearGaussianCPD             nodes Z0, Z1  parents X0       H, R

    A version 1 reader requires exactly this layout (:func:`expert_layout`).
``cluster_prior`` (str)
    The name of the prior's array, ``"cluster_prior"``.
``training`` (null or object)
    ``null`` when the model has no :class:`~dbnoil.dbn.TrainingRecord`, else the map
    from each record field to its array name ``"training/<field>"``.
``metadata`` (object)
    The model's metadata, which must survive a JSON round trip unchanged.

Arrays (``M`` clusters, ``D = 2d``, ``k`` inputs per cluster, ``N`` training
steps, ``n`` trajectories, ``E`` topology edges):

=================================  ============  ===========================
name                               dtype         shape
=================================  ============  ===========================
``initial/probabilities``          float64       ``(M,)``
``transition/matrix``              float64       ``(M, M)``
``emission/means``                 float64       ``(M, D)``
``emission/covariances``           float64       ``(M, D, D)``
``dynamics/A``                     float64       ``(D, D)``
``dynamics/B``                     float64       ``(D, k)``
``dynamics/inputs``                float64       ``(M, k)``
``dynamics/noise``                 float64       ``(M, D, D)``
``observation/H``                  float64       ``(d, D)``
``observation/R``                  float64       ``(d, d)``
``cluster_prior``                  float64       ``(M,)``
``training/generalized_states``    int or float  ``(N, D)``, finite
``training/generalized_errors``    int or float  ``(N, D + d)``, finite
``training/labels``                int           ``(N,)``, values in ``[0, M)``
``training/lengths``               int           ``(n,)``, ``n >= 1``, each ``>= 1``,
                                                 summing to ``N``
``training/counts``                int or float  ``(M,)``, ``bincount(labels)``
``training/transition_counts``     int or float  ``(M, M)``, the ``s_t -> s_{t+1}``
                                                 counts within trajectories
``training/dwell_time``            int or float  ``(M,)``, mean run length (steps)
``training/edges``                 int           ``(E, 2)``, values in ``[0, M)``
=================================  ============  ===========================

The ``training/*`` arrays are present exactly when ``training`` is not null; the
training arrays keep the dtype they were saved with. The record must be the one
its labels imply: ``counts`` the members per cluster, ``transition_counts`` the
transitions between consecutive steps of the same trajectory (the ``lengths``
split the concatenated arrays), ``dwell_time`` each cluster's mean run length
within the trajectories (``0`` exactly for clusters without members); every
number finite, every count a non-negative integer. A loaded model is identical
to the saved one bit for bit: parameters, ``dt``, cluster prior, metadata and
training record.

Versioning
----------
A change to what a kind's files hold gives that kind a new ``format_version``.
Readers refuse versions greater than theirs ("saved by a newer dbnoil") and read
older versions through migrations (``_MIGRATIONS``, one step per version, applied
to the header and arrays before they are interpreted). Version 1 is the first.

Errors
------
:func:`load_expert` raises :class:`~dbnoil.errors.ModelFormatError`, with the file
named in the message, for every way a file can be wrong: missing or unreadable,
not a zip, truncated, corrupted (zip CRC, bad JSON, digest mismatch), another
format, a newer or unknown version, a missing or unexpected array, a refused
dtype, inconsistent shapes, or a model that fails
:meth:`~dbnoil.dbn.ExpertDBN.check_model` (the :class:`~dbnoil.errors.ModelError`
is chained as the cause). :func:`save_expert` raises
:class:`~dbnoil.errors.ModelError` for a model that cannot be stored faithfully
(invalid parameters, metadata that is not JSON-ready, an inconsistent training
record) before it touches the file; it writes through
:func:`dbnoil.atomic.atomic_write`, so a crash mid-write leaves the old file or
none.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import zipfile
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from dbnoil.atomic import atomic_write
from dbnoil.cpds import (
    ClusterGaussianCPD,
    ConditionalLinearGaussianCPD,
    InitialCPD,
    LinearGaussianCPD,
    TransitionCPD,
)
from dbnoil.dbn import ExpertDBN, TrainingRecord
from dbnoil.errors import ModelError, ModelFormatError

__all__ = [
    "EXPERT_FORMAT",
    "EXPERT_FORMAT_VERSION",
    "expert_from_payload",
    "expert_layout",
    "expert_payload",
    "load_expert",
    "save_expert",
]

PathLike = str | os.PathLike[str]

EXPERT_FORMAT = "dbnoil-expert"
EXPERT_FORMAT_VERSION = 1

#: The newest format version this dbnoil writes and reads, per file kind.
_FORMAT_VERSIONS: dict[str, int] = {"expert": EXPERT_FORMAT_VERSION, "learner": 1}

#: ``(kind, version) -> migrate(header, arrays) -> (header, arrays)`` bringing a file of
#: ``version`` to ``version + 1``. Empty while every kind is at its first version.
_MIGRATIONS: dict[
    tuple[str, int],
    Callable[[dict[str, Any], dict[str, np.ndarray]], tuple[dict[str, Any], dict[str, np.ndarray]]],
] = {}

_HEADER_MEMBER = "header.json"
_TABLE_KEYS = frozenset({"name", "member", "dtype", "shape", "sha256"})
_RESERVED_KEYS = ("format", "format_version", "dbnoil_version", "arrays")
_NAME_RE = re.compile(r"[A-Za-z0-9_]+(/[A-Za-z0-9_]+)*")
_SHA_RE = re.compile(r"[0-9a-f]{64}")
_ALLOWED_KINDS = frozenset("biuf")
_MAX_HEADER_BYTES = 64 * 2**20
_NPY_HEADER_ALLOWANCE = 2**20  # an array member may exceed its data by at most its .npy header
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


# ===================================================================== container
def _error(path: PathLike, message: str) -> ModelFormatError:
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


def _write_container(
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
    clash = [key for key in _RESERVED_KEYS if key in header]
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
    from dbnoil import __version__

    full = {
        "format": f"dbnoil-{kind}",
        "format_version": version,
        "dbnoil_version": __version__,
        **header,
        "arrays": table,
    }
    try:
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


def _json_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name} is not allowed")


def _json_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text} is out of range")
    return value


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _read_member(
    path: PathLike, zf: zipfile.ZipFile, member: str, limit: int | None = None
) -> bytes:
    try:
        info = zf.getinfo(member)
        if limit is not None and info.file_size > limit:
            raise _error(
                path, f"corrupted: member {member!r} is implausibly large ({info.file_size} bytes)"
            )
        return zf.read(info)  # checks the CRC-32
    except ModelFormatError:
        raise
    except Exception as exc:  # zipfile's failure modes on damaged archives are many
        why = f"{type(exc).__name__}: {exc}"
        raise _error(path, f"corrupted: member {member!r} cannot be read ({why})") from exc


def _parse_npy(path: PathLike, name: str, data: bytes) -> np.ndarray:
    fh = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise _error(path, f"array {name!r}: unsupported .npy version {version}")
        if not _dtype_allowed(dtype):
            raise _error(
                path,
                f"array {name!r} has dtype {dtype} in its .npy header; refused "
                "(dbnoil files hold boolean, integer and floating arrays only)",
            )
        expected = fh.tell() + math.prod(int(n) for n in shape) * dtype.itemsize
        if len(data) != expected:
            raise _error(
                path,
                f"array {name!r}: {len(data)} bytes, but its .npy header announces {expected}",
            )
        fh.seek(0)
        arr = np.load(fh, allow_pickle=False)
        if fh.read(1):
            raise _error(path, f"array {name!r}: trailing bytes after the array data")
    except ModelFormatError:
        raise
    except Exception as exc:  # numpy raises ValueError, OSError, EOFError, SyntaxError, ...
        raise _error(
            path, f"array {name!r} is not a valid .npy array ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(arr, np.ndarray) or tuple(arr.shape) != tuple(shape):
        raise _error(path, f"array {name!r} is not a valid .npy array")
    return arr


def _open_zip(path: PathLike) -> zipfile.ZipFile:
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError as exc:
        raise _error(path, "no such file") from exc
    except IsADirectoryError as exc:
        raise _error(path, "is a directory, not a model file") from exc
    except OSError as exc:
        raise _error(path, f"cannot read the file ({exc.strerror or exc})") from exc
    if not data:
        raise _error(path, "the file is empty (0 bytes); truncated?")
    try:
        return zipfile.ZipFile(io.BytesIO(data))
    except Exception as exc:  # BadZipFile, ValueError, OSError, struct.error, ...
        if data.startswith(b"PK\x03\x04"):
            raise _error(
                path,
                f"truncated or corrupted: the zip archive cannot be opened ({type(exc).__name__}: {exc})",
            ) from exc
        raise _error(path, "not a dbnoil model file (not a zip archive)") from exc


def _check_table(path: PathLike, table: Any) -> list[dict[str, Any]]:
    if not isinstance(table, list):
        raise _error(path, "header.json: 'arrays' must be a list")
    seen: set[str] = set()
    for i, entry in enumerate(table):
        where = f"header.json: arrays[{i}]"
        if not isinstance(entry, dict) or set(entry) != _TABLE_KEYS:
            raise _error(path, f"{where} must have exactly name, member, dtype, shape and sha256")
        name = entry["name"]
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise _error(path, f"{where}: invalid array name {name!r}")
        if name in seen:
            raise _error(path, f"{where}: array {name!r} is listed twice")
        seen.add(name)
        if entry["member"] != f"{name}.npy":
            raise _error(path, f"{where}: member of {name!r} must be {name + '.npy'!r}")
        shape = entry["shape"]
        if not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
        ):
            raise _error(path, f"{where}: shape of {name!r} must be a list of non-negative ints")
        if not isinstance(entry["sha256"], str) or not _SHA_RE.fullmatch(entry["sha256"]):
            raise _error(path, f"{where}: sha256 of {name!r} must be 64 lower-case hex digits")
        if not isinstance(entry["dtype"], str):
            raise _error(path, f"{where}: dtype of {name!r} must be a string")
        try:
            dtype = np.dtype(entry["dtype"])
        except (TypeError, ValueError, SyntaxError) as exc:
            raise _error(path, f"array {name!r}: unknown dtype {entry['dtype']!r}") from exc
        if not _dtype_allowed(dtype):
            raise _error(
                path,
                f"array {name!r} has dtype {dtype}; refused "
                "(dbnoil files hold boolean, integer and floating arrays only)",
            )
    return table


def _read_container(path: PathLike, kind: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and verify a ``dbnoil-<kind>`` container; return ``(header, arrays)``.

    Checks the zip, the header's JSON, format name and version, the arrays table,
    every member's digest, dtype and shape, and applies the migrations that bring
    an older version up to date. Every failure is a :class:`ModelFormatError`
    naming ``path``.
    """
    current = _FORMAT_VERSIONS[kind]
    expected_format = f"dbnoil-{kind}"
    with _open_zip(path) as zf:
        names = [info.filename for info in zf.infolist()]
        if len(set(names)) != len(names):
            raise _error(path, "corrupted: the zip archive lists a member twice")
        if _HEADER_MEMBER not in names:
            raise _error(path, f"not a dbnoil model file (no {_HEADER_MEMBER} member)")
        raw = _read_member(path, zf, _HEADER_MEMBER, _MAX_HEADER_BYTES)
        try:
            header = json.loads(
                raw.decode("utf-8"),
                parse_constant=_json_constant,
                parse_float=_json_float,
                object_pairs_hook=_json_object,
            )
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise _error(path, f"corrupted: header.json is not valid JSON ({exc})") from exc
        if not isinstance(header, dict):
            raise _error(path, "corrupted: header.json is not a JSON object")
        fmt = header.get("format")
        if fmt != expected_format:
            if isinstance(fmt, str) and fmt.startswith("dbnoil-"):
                raise _error(path, f"wrong format: the file holds {fmt!r}, not {expected_format!r}")
            raise _error(
                path, f"wrong format: not a {expected_format!r} file (format name {fmt!r})"
            )
        version = header.get("format_version")
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise _error(
                path, f"unknown format version {version!r} (this dbnoil reads 1 to {current})"
            )
        if version > current:
            writer = header.get("dbnoil_version")
            by = f" (written by dbnoil {writer})" if isinstance(writer, str) else ""
            raise _error(
                path,
                f"saved by a newer dbnoil; format version {version}, this dbnoil reads {current}{by}",
            )
        table = _check_table(path, header.get("arrays"))
        listed = {entry["member"] for entry in table}
        for entry in table:
            if entry["member"] not in names:
                raise _error(
                    path,
                    f"missing array {entry['name']!r} (no member {entry['member']!r} in the archive)",
                )
        extra = [n for n in names if n != _HEADER_MEMBER and n not in listed]
        if extra:
            raise _error(path, f"unexpected member(s) {extra} not listed in header.json")
        arrays: dict[str, np.ndarray] = {}
        for entry in table:
            name = entry["name"]
            limit = (
                _NPY_HEADER_ALLOWANCE
                + math.prod(entry["shape"]) * np.dtype(entry["dtype"]).itemsize
            )
            data = _read_member(path, zf, entry["member"], limit)
            if hashlib.sha256(data).hexdigest() != entry["sha256"]:
                raise _error(path, f"corrupted: array {name!r} does not match its SHA-256 digest")
            arr = _parse_npy(path, name, data)
            if arr.dtype.str != np.dtype(entry["dtype"]).str:
                raise _error(
                    path,
                    f"array {name!r} has dtype {arr.dtype.str} in its .npy header "
                    f"but {entry['dtype']} in header.json",
                )
            if list(arr.shape) != entry["shape"]:
                raise _error(
                    path,
                    f"inconsistent shape: array {name!r} is {tuple(arr.shape)} in its .npy header "
                    f"but {tuple(entry['shape'])} in header.json",
                )
            arrays[name] = arr
    while version < current:
        migrate = _MIGRATIONS.get((kind, version))
        if migrate is None:
            raise _error(
                path, f"format version {version} cannot be read by this dbnoil (no migration)"
            )
        try:
            header, arrays = migrate(header, arrays)
        except ModelFormatError:
            raise
        except Exception as exc:
            raise _error(path, f"cannot migrate format version {version}: {exc}") from exc
        version += 1
        header["format_version"] = version
    return header, arrays


# ===================================================================== expert
_CPDS: tuple[tuple[str, type, tuple[tuple[str, int], ...]], ...] = (
    ("initial", InitialCPD, (("S", 0),)),
    ("transition", TransitionCPD, (("S", 1),)),
    ("emission", ClusterGaussianCPD, (("X", 0),)),
    ("dynamics", ConditionalLinearGaussianCPD, (("X", 1),)),
    ("observation", LinearGaussianCPD, (("Z", 0), ("Z", 1))),
)
_CPD_FIELDS: dict[str, tuple[str, ...]] = {
    "initial": ("probabilities",),
    "transition": ("matrix",),
    "emission": ("means", "covariances"),
    "dynamics": ("A", "B", "inputs", "noise"),
    "observation": ("H", "R"),
}
_TRAINING_FIELDS = (
    "generalized_states",
    "generalized_errors",
    "labels",
    "lengths",
    "counts",
    "transition_counts",
    "dwell_time",
    "edges",
)
_TRAINING_INT_FIELDS = frozenset({"labels", "lengths", "edges"})
_EXPERT_KEYS = ("dt", "n_clusters", "dim", "cpds", "cluster_prior", "training", "metadata")


def expert_layout() -> list[dict[str, Any]]:
    """The node/CPD layout stored in (and required of) a version 1 expert header."""
    out = []
    for name, cls, nodes in _CPDS:
        out.append(
            {
                "name": name,
                "class": cls.__name__,
                "kind": cls.kind,
                "nodes": [[v, t] for v, t in nodes],
                "parents": [[v, t] for v, t in cls.parents],
                "arrays": {field: f"{name}/{field}" for field in _CPD_FIELDS[name]},
            }
        )
    return out


def _training_names() -> dict[str, str]:
    return {field: f"training/{field}" for field in _TRAINING_FIELDS}


def _dtype_problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    problems = []
    for name, arr in arrays.items():
        dtype = arr.dtype
        if name.startswith("training/"):
            field = name.split("/", 1)[1]
            if field in _TRAINING_INT_FIELDS and dtype.kind not in "iu":
                problems.append(f"array {name!r} has dtype {dtype}, expected an integer dtype")
            elif dtype.kind not in "iuf":
                problems.append(
                    f"array {name!r} has dtype {dtype}, expected an integer or float dtype"
                )
        elif dtype != np.float64:
            problems.append(f"array {name!r} has dtype {dtype}, expected float64")
    return problems


def _shape_problems(arrays: Mapping[str, np.ndarray], training: bool) -> list[str]:
    """Shapes and index ranges that the model's classes take for granted."""
    means = arrays["emission/means"]
    if means.ndim != 2 or means.shape[0] < 1 or means.shape[1] < 2 or means.shape[1] % 2:
        return [f"'emission/means' must be (M, 2d) with M >= 1 and d >= 1, got {means.shape}"]
    M, D = means.shape
    d = D // 2
    B = arrays["dynamics/B"]
    if B.ndim != 2:
        return [f"'dynamics/B' must be a matrix (D, k), got {B.shape}"]
    k = B.shape[1]
    expected: dict[str, tuple[int, ...]] = {
        "initial/probabilities": (M,),
        "transition/matrix": (M, M),
        "emission/covariances": (M, D, D),
        "dynamics/A": (D, D),
        "dynamics/B": (D, k),
        "dynamics/inputs": (M, k),
        "dynamics/noise": (M, D, D),
        "observation/H": (d, D),
        "observation/R": (d, d),
        "cluster_prior": (M,),
    }
    problems = [
        f"{name!r} is {arrays[name].shape}, expected {shape} (M={M}, D={D}, k={k})"
        for name, shape in expected.items()
        if arrays[name].shape != shape
    ]
    if not training or problems:
        return problems
    t = {field: arrays[f"training/{field}"] for field in _TRAINING_FIELDS}
    gs = t["generalized_states"]
    if gs.ndim != 2 or gs.shape[1] != D:
        return [f"'training/generalized_states' is {gs.shape}, expected (N, {D})"]
    N = gs.shape[0]
    ge = t["generalized_errors"]
    if ge.shape != (N, D + d):
        problems.append(f"'training/generalized_errors' is {ge.shape}, expected ({N}, {D + d})")
    for field, shape in (
        ("labels", (N,)),
        ("counts", (M,)),
        ("transition_counts", (M, M)),
        ("dwell_time", (M,)),
    ):
        if t[field].shape != shape:
            problems.append(f"'training/{field}' is {t[field].shape}, expected {shape}")
    lengths, edges, labels = t["lengths"], t["edges"], t["labels"]
    if lengths.ndim != 1:
        problems.append(f"'training/lengths' is {lengths.shape}, expected (n,)")
    if edges.ndim != 2 or edges.shape[1] != 2:
        problems.append(f"'training/edges' is {edges.shape}, expected (E, 2)")
    if problems or _dtype_problems({f"training/{f}": t[f] for f in _TRAINING_INT_FIELDS}):
        return problems
    if lengths.size < 1 or (lengths < 1).any() or int(lengths.sum(dtype=np.int64)) != N:
        problems.append(
            f"'training/lengths' must hold at least one trajectory, each of length >= 1, "
            f"summing to N = {N}"
        )
    if labels.size and (labels.min() < 0 or labels.max() >= M):
        problems.append(f"'training/labels' must lie in [0, {M})")
    if edges.size and (edges.min() < 0 or edges.max() >= M):
        problems.append(f"'training/edges' must lie in [0, {M})")
    return problems


def _training_problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """The training record's values (its shapes, dtypes and index ranges checked first).

    Everything must be finite and the counts and dwell times those that the labels
    and trajectory lengths imply (see the module docstring).
    """
    t = {field: arrays[f"training/{field}"] for field in _TRAINING_FIELDS}
    M = arrays["emission/means"].shape[0]
    problems = []
    for field in ("generalized_states", "generalized_errors"):
        bad = ~np.isfinite(t[field]).all(axis=1)
        if bad.any():
            problems.append(
                f"'training/{field}' has NaN or infinite values (first at row {int(np.argmax(bad))})"
            )
    labels = t["labels"].astype(np.int64)
    lengths = t["lengths"].astype(np.int64)

    def count_problem(field: str, expected: np.ndarray, what: str) -> None:
        arr = t[field]
        if not np.all(np.isfinite(arr)):
            problems.append(f"'training/{field}' has NaN or infinite values")
        elif (arr < 0).any() or not np.all(arr == np.floor(arr)):
            problems.append(f"'training/{field}' must hold non-negative integers")
        elif not np.array_equal(arr, expected):
            where = tuple(int(i) for i in np.argwhere(arr != expected)[0])
            index = where[0] if len(where) == 1 else where
            problems.append(
                f"'training/{field}' must be {what}; entry {index} is "
                f"{arr[where]:g}, the labels give {expected[where]:g}"
            )

    count_problem("counts", np.bincount(labels, minlength=M), "the members per cluster")
    traj = np.repeat(np.arange(lengths.size), lengths)
    same = traj[1:] == traj[:-1]
    tc = np.zeros((M, M), dtype=np.int64)
    np.add.at(tc, (labels[:-1][same], labels[1:][same]), 1)
    count_problem(
        "transition_counts", tc, "the s_t -> s_t+1 counts within the trajectories of the labels"
    )
    dwell = t["dwell_time"]
    if not np.all(np.isfinite(dwell)):
        problems.append("'training/dwell_time' has NaN or infinite values")
    elif (dwell < 0).any():
        problems.append("'training/dwell_time' must be non-negative")
    else:
        new_run = np.r_[True, ~same | (labels[1:] != labels[:-1])]
        runs = np.bincount(labels[new_run], minlength=M)
        members = np.bincount(labels, minlength=M)
        expected = np.zeros(M)
        np.divide(members, runs, out=expected, where=runs > 0)
        bad = ~np.isclose(dwell, expected, rtol=1e-9, atol=1e-12)
        if bad.any():
            m = int(np.argmax(bad))
            why = "it has no members" if members[m] == 0 else f"{members[m]} member(s)"
            problems.append(
                f"'training/dwell_time' must be each cluster's mean run length (steps; 0 "
                f"without members): cluster {m} has {float(dwell[m]):g}, the labels give "
                f"{expected[m]:g} ({why})"
            )
    return problems


def _metadata_json(metadata: Any) -> str:
    if not isinstance(metadata, dict):
        raise ModelError(f"metadata must be a dict, got {type(metadata).__name__}")
    try:
        text = json.dumps(metadata, allow_nan=False)
    except (TypeError, ValueError, RecursionError) as exc:
        raise ModelError(f"metadata is not JSON-ready ({exc})") from exc
    if json.loads(text) != metadata:
        raise ModelError(
            "metadata would not survive JSON unchanged (tuples, non-string keys or "
            "other non-JSON values); use lists, string keys, str, int, float, bool, None"
        )
    return text


def expert_payload(
    model: ExpertDBN, path: PathLike = "<memory>"
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The expert's header keys and arrays, as :func:`save_expert` stores them.

    Other file kinds (a learner's checkpoint) embed an expert with these, under
    their own prefix; :func:`expert_from_payload` is the inverse. ``path`` only
    names the destination in error messages.
    """
    if not isinstance(model, ExpertDBN):
        raise ModelError(f"save_expert needs an ExpertDBN, got {type(model).__name__}")
    where = f"cannot save {os.fspath(path)}"
    try:
        model.check_model()
        metadata_text = _metadata_json(model.metadata)
    except ModelError as exc:
        raise ModelError(f"{where}: {exc}") from exc
    arrays: dict[str, np.ndarray] = {}
    for name, _, _ in _CPDS:
        params = getattr(model, name).arrays()
        for field in _CPD_FIELDS[name]:
            arrays[f"{name}/{field}"] = np.asarray(params[field])
    arrays["cluster_prior"] = np.asarray(model.cluster_prior)
    training = None
    if model.training is not None:
        if not isinstance(model.training, TrainingRecord):
            raise ModelError(f"{where}: training must be a TrainingRecord")
        training = _training_names()
        record = model.training.arrays()
        for field, name in training.items():
            arrays[name] = np.asarray(record[field])
    problems = _dtype_problems(arrays)
    if not problems:
        problems = _shape_problems(arrays, training is not None)
    if not problems and training is not None:
        problems = _training_problems(arrays)
    if problems:
        raise ModelError(f"{where}:\n  - " + "\n  - ".join(problems))
    header = {
        "dt": model.dt,
        "n_clusters": int(model.n_clusters),
        "dim": int(model.dim),
        "cpds": expert_layout(),
        "cluster_prior": "cluster_prior",
        "training": training,
        "metadata": json.loads(metadata_text),
    }
    return header, arrays


def save_expert(model: ExpertDBN, path: PathLike) -> None:
    """Save ``model`` to ``path`` in the ``dbnoil-expert`` format, atomically.

    Raises :class:`~dbnoil.errors.ModelError` (and leaves ``path`` alone) when the
    model cannot be stored faithfully: invalid parameters, metadata that is not
    JSON-ready, or a training record whose shapes or dtypes are inconsistent.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from dbnoil.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(
    ...     np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]), np.stack([np.eye(4)] * 2),
    ...     [[0.9, 0.1], [0.0, 1.0]], metadata={"note": "by hand"})
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     save_expert(model, os.path.join(tmp, "expert.npz"))
    ...     loaded = load_expert(os.path.join(tmp, "expert.npz"))
    >>> loaded.equals(model), loaded.metadata, loaded.training
    (True, {'note': 'by hand'}, None)
    """
    header, arrays = expert_payload(model, path)
    _write_container(path, "expert", header, arrays)


def load_expert(path: PathLike) -> ExpertDBN:
    """Load an :class:`~dbnoil.dbn.ExpertDBN` saved by :func:`save_expert`.

    Runs no code from the file. Every problem with the file raises
    :class:`~dbnoil.errors.ModelFormatError` naming ``path`` and what is wrong.
    """
    header, arrays = _read_container(path, "expert")
    return expert_from_payload(path, header, arrays)


def expert_from_payload(
    path: PathLike, header: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
) -> ExpertDBN:
    """Validate an expert's header keys and arrays and build the model.

    The inverse of :func:`expert_payload`; every problem raises
    :class:`~dbnoil.errors.ModelFormatError` naming ``path``.
    """
    missing = [key for key in _EXPERT_KEYS if key not in header]
    if missing:
        raise _error(path, f"header.json lacks {', '.join(repr(k) for k in missing)}")
    unknown = sorted(set(header) - set(_EXPERT_KEYS) - set(_RESERVED_KEYS))
    if unknown:
        raise _error(path, f"header.json has unknown key(s) {unknown}")
    dt = header["dt"]
    if (
        not isinstance(dt, (int, float))
        or isinstance(dt, bool)
        or not (math.isfinite(dt) and dt > 0)
    ):
        raise _error(path, f"header.json: dt must be a positive number, got {dt!r}")
    if not isinstance(header["metadata"], dict):
        raise _error(path, "header.json: metadata must be a JSON object")
    if header["cpds"] != expert_layout():
        raise _error(path, "header.json: the node/CPD layout differs from format version 1's")
    if header["cluster_prior"] != "cluster_prior":
        raise _error(path, "header.json: cluster_prior must name the array 'cluster_prior'")
    has_training = header["training"] is not None
    if has_training and header["training"] != _training_names():
        raise _error(
            path,
            "header.json: training must be null or map each record field to 'training/<field>'",
        )
    needed = [f"{name}/{field}" for name, _, _ in _CPDS for field in _CPD_FIELDS[name]]
    needed.append("cluster_prior")
    if has_training:
        needed += list(_training_names().values())
    absent = [name for name in needed if name not in arrays]
    if absent:
        raise _error(path, f"missing array(s) {absent}")
    extra = sorted(set(arrays) - set(needed))
    if extra:
        raise _error(path, f"unexpected array(s) {extra}")
    problems = _dtype_problems(arrays)
    if problems:
        raise _error(path, "wrong dtype: " + "; ".join(problems))
    problems = _shape_problems(arrays, has_training)
    if problems:
        raise _error(path, "inconsistent shapes: " + "; ".join(problems))
    if has_training:
        problems = _training_problems(arrays)
        if problems:
            raise _error(path, "invalid training record: " + "; ".join(problems))
    M, d = arrays["emission/means"].shape[0], arrays["observation/H"].shape[0]
    if (
        type(header["n_clusters"]) is not int
        or type(header["dim"]) is not int
        or header["n_clusters"] != M
        or header["dim"] != d
    ):
        raise _error(
            path,
            f"inconsistent shapes: header.json says n_clusters={header['n_clusters']!r}, "
            f"dim={header['dim']!r} but the arrays have M={M}, d={d}",
        )
    training = None
    if has_training:
        training = TrainingRecord(
            **{field: arrays[f"training/{field}"] for field in _TRAINING_FIELDS}
        )
    try:
        cpds = [
            cls(**{field: arrays[f"{name}/{field}"] for field in _CPD_FIELDS[name]})
            for name, cls, _ in _CPDS
        ]
        return ExpertDBN(
            *cpds,
            dt=dt,
            cluster_prior=arrays["cluster_prior"],
            training=training,
            metadata=header["metadata"],
        )
    # ModelError is a ValueError; the others guard against numpy surprises in the checks.
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise _error(path, f"the stored model is invalid: {exc}") from exc
