"""Bounded reading of the files dbnoil loads: regular files, zip archives, ``.npy`` members, JSON.

Every loader of the project (experts, learners, demonstrations, the reproduction's
own files) reads through these primitives, so that no input, however hostile,
makes a loader allocate more than the limits below, block on a FIFO, or raise
anything but the caller's own :class:`~dbnoil.errors.DbnoilError` subclass
(:class:`~dbnoil.errors.ModelFormatError` or :class:`~dbnoil.errors.DataFormatError`),
with the file, and the member when there is one, named in the message.

Limits (module constants; every function takes an override)
-----------------------------------------------------------
:data:`MAX_FILE_BYTES` (2 GiB)
    Largest file a loader reads. Only regular files are read: FIFOs, devices,
    sockets and directories (also behind symlinks) are refused from ``os.stat``
    alone, before anything is opened for reading.
:data:`MAX_MEMBER_BYTES` (1 GiB)
    Largest uncompressed size a zip member may *declare*.
:data:`MAX_TOTAL_BYTES` (2 GiB)
    Largest sum of the declared uncompressed sizes of an archive's members.
:data:`FREE_INFLATE_BYTES` (128 MiB) and :data:`MAX_INFLATE_RATIO` (100)
    Beyond ``FREE_INFLATE_BYTES``, the declared uncompressed total may be at most
    ``MAX_INFLATE_RATIO`` times the archive's size on disk. Deflate reaches ratios
    near 1,000 only on runs of identical bytes; dbnoil's arrays (positions,
    covariances, Q-values) compress about 1.1 to 3 times, so a legitimate file
    never comes near the ratio, while a 1 MiB bomb can make a loader hold at most
    128 + 100 MiB.
:data:`MAX_MEMBERS` (4,096)
    Largest number of members in an archive.
:data:`MAX_NPY_HEADER_BYTES` (64 KiB)
    Largest ``.npy`` header (numpy itself writes 128 bytes or a little more).
:data:`MAX_JSON_BYTES` (64 MiB)
    Largest JSON document (a header, a config, a reproduction's bookkeeping file).
:data:`MAX_JSON_ELEMENTS` (a million)
    Most values a JSON document may hold, counted before it is parsed as its ``[``,
    ``{`` and ``,`` (an upper bound: a list of ``n`` objects counts ``2n``); ten million
    ``{}`` in 30 MB would otherwise take 800 MB. dbnoil's own headers hold a few hundred.
:data:`MAX_JSON_DIGITS` (300)
    Longest integer in a JSON document: every integer then converts to a finite float.

How a zip is checked (:class:`SafeZip`)
---------------------------------------
On opening: the file is a regular file within the size limit; the archive opens;
it has at most :data:`MAX_MEMBERS` members; no member name is listed twice, is
absolute, contains ``..``, a backslash, a NUL or a drive letter, or names a
directory; no member is encrypted or compressed with anything but *stored* or
*deflate*; every declared size is within :data:`MAX_MEMBER_BYTES` and their sum
within :data:`MAX_TOTAL_BYTES` and the inflate-ratio rule. A member is then read
with a bound: at most its declared size is ever inflated (``zipfile`` stops at the
declared size and checks the CRC-32), and an ``.npy`` member's header is parsed
*first*, its dtype (plain boolean, integer or floating only) and shape checked
against the caller's expectation and against the declared member size, and only
then is the array allocated and filled in 1 MiB chunks.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import stat
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Iterable, Mapping, Sequence
from typing import IO, Any

import numpy as np

from dbnoil.errors import DataFormatError, DbnoilError

__all__ = [
    "FREE_INFLATE_BYTES",
    "MAX_FILE_BYTES",
    "MAX_INFLATE_RATIO",
    "MAX_JSON_BYTES",
    "MAX_JSON_DIGITS",
    "MAX_JSON_ELEMENTS",
    "MAX_MEMBERS",
    "MAX_MEMBER_BYTES",
    "MAX_NPY_HEADER_BYTES",
    "MAX_TOTAL_BYTES",
    "SafeZip",
    "check_regular_file",
    "load_npz",
    "open_regular_file",
    "parse_json",
    "read_json_file",
    "read_regular_file",
]

MAX_FILE_BYTES = 2 * 2**30
MAX_MEMBER_BYTES = 2**30
MAX_TOTAL_BYTES = 2 * 2**30
FREE_INFLATE_BYTES = 128 * 2**20
MAX_INFLATE_RATIO = 100
MAX_MEMBERS = 4096
MAX_NPY_HEADER_BYTES = 64 * 2**10
MAX_JSON_BYTES = 64 * 2**20
MAX_JSON_ELEMENTS = 1_000_000
MAX_JSON_DIGITS = 300

_CHUNK = 2**20
_ALLOWED_KINDS = frozenset("biuf")
_ALLOWED_COMPRESSION = {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED}
#: What zipfile, zlib and numpy raise on damaged archives and members.
_READ_ERRORS = (
    OSError,
    EOFError,
    ValueError,
    KeyError,
    TypeError,
    SyntaxError,
    OverflowError,
    MemoryError,
    struct.error,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    RuntimeError,
    tokenize.TokenError,  # numpy parses an .npy header's dict with the tokenizer
)

PathLike = str | os.PathLike[str]


def _error(
    error_cls: type[DbnoilError], path: PathLike | None, message: str, member: str | None = None
) -> DbnoilError:
    """``error_cls`` with the file (and member) named, in the style of each error class.

    :class:`DataFormatError` gets ``path=`` (its message then starts ``file PATH:``);
    any other class gets ``"PATH: message"`` and a ``path`` attribute.
    """
    where = f"member {member!r}: " if member is not None else ""
    if isinstance(error_cls, type) and issubclass(error_cls, DataFormatError):
        return error_cls(where + message, path=None if path is None else os.fspath(path))
    prefix = f"{os.fspath(path)}: " if path is not None else ""
    exc = error_cls(prefix + where + message)
    exc.path = None if path is None else os.fspath(path)  # type: ignore[attr-defined]
    return exc


def _size(n: int) -> str:
    """``n`` bytes in words (``'3.0 GiB (3221225472 bytes)'``)."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit} ({n} bytes)"
    return f"{n} bytes"


def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


# ===================================================================== files
def check_regular_file(
    path: PathLike,
    max_bytes: int = MAX_FILE_BYTES,
    error_cls: type[DbnoilError] = DbnoilError,
) -> os.stat_result:
    """Check that ``path`` is a regular file of at most ``max_bytes`` bytes; return its stat.

    Uses :func:`os.stat` only (it follows symlinks, so a link to ``/dev/zero`` is
    seen as the device), so a FIFO is refused without being opened and nothing
    can block.

    Parameters
    ----------
    path:
        The file.
    max_bytes:
        The largest size accepted.
    error_cls:
        The exception class raised (e.g. :class:`~dbnoil.errors.ModelFormatError`).

    Raises
    ------
    error_cls
        Missing, unreadable, not a regular file (directory, FIFO, device, socket)
        or larger than ``max_bytes``; the message names ``path``.

    Examples
    --------
    >>> from dbnoil.errors import ModelFormatError
    >>> check_regular_file("/dev/null", error_cls=ModelFormatError)
    Traceback (most recent call last):
    ...
    dbnoil.errors.ModelFormatError: /dev/null: is a character device, not a regular file
    """
    try:
        st = os.stat(path)
    except FileNotFoundError as exc:
        raise _error(error_cls, path, "no such file") from exc
    except (OSError, ValueError) as exc:  # permission, name too long, embedded NUL, loop
        why = getattr(exc, "strerror", None) or str(exc)
        raise _error(error_cls, path, f"cannot read the file ({why})") from exc
    return _check_stat(path, st, max_bytes, error_cls)


def _check_stat(
    path: PathLike, st: os.stat_result, max_bytes: int, error_cls: type[DbnoilError]
) -> os.stat_result:
    if not stat.S_ISREG(st.st_mode):
        kind = _kind_of(st.st_mode)
        tail = "" if kind == "not a regular file" else ", not a regular file"
        raise _error(error_cls, path, f"is {kind}{tail}")
    if st.st_size > max_bytes:
        raise _error(
            error_cls,
            path,
            f"is too large: {_size(st.st_size)}, the limit is {_size(max_bytes)}",
        )
    return st


def open_regular_file(
    path: PathLike,
    max_bytes: int = MAX_FILE_BYTES,
    error_cls: type[DbnoilError] = DbnoilError,
) -> IO[bytes]:
    """Open a regular file of at most ``max_bytes`` for binary reading, never blocking.

    The file is checked with :func:`check_regular_file`, opened with ``O_NONBLOCK``
    (a FIFO swapped in between the check and the open cannot block) and checked
    again on the open descriptor.
    """
    check_regular_file(path, max_bytes, error_cls)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError as exc:
        raise _error(error_cls, path, "no such file") from exc
    except OSError as exc:
        raise _error(error_cls, path, f"cannot read the file ({exc.strerror or exc})") from exc
    try:
        _check_stat(path, os.fstat(fd), max_bytes, error_cls)
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular_file(
    path: PathLike,
    max_bytes: int = MAX_FILE_BYTES,
    error_cls: type[DbnoilError] = DbnoilError,
) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (never more are read)."""
    with open_regular_file(path, max_bytes, error_cls) as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise _error(error_cls, path, f"cannot read the file ({exc.strerror or exc})") from exc
    if len(data) > max_bytes:  # grew after the check
        raise _error(error_cls, path, f"is too large: the limit is {_size(max_bytes)}")
    return data


# ===================================================================== JSON
def _json_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name} is not allowed")


def _json_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text} is out of range")
    return value


def _json_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_JSON_DIGITS:  # beyond every bound dbnoil has; floats end at 309 digits
        raise ValueError(f"integer of {digits} digits is out of range")
    return int(text)


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def parse_json(
    text: str | bytes,
    error_cls: type[DbnoilError] = DbnoilError,
    *,
    path: PathLike | None = None,
    what: str = "JSON",
    max_elements: int = MAX_JSON_ELEMENTS,
) -> Any:
    """Parse strict JSON: unique object keys, finite numbers, integers of at most
    :data:`MAX_JSON_DIGITS` digits, at most ``max_elements`` values.

    Raises
    ------
    error_cls
        Not UTF-8, not JSON, a duplicate key, ``NaN``/``Infinity``, an overflowing
        number, too many values or too deep a nesting; the message names ``path`` and
        ``what``.

    Examples
    --------
    >>> parse_json('{"a": 1, "b": [2.5]}')
    {'a': 1, 'b': [2.5]}
    >>> parse_json('{"a": 1, "a": 2}', what="config")
    Traceback (most recent call last):
    ...
    dbnoil.errors.DbnoilError: config is not valid JSON (duplicate key 'a')
    """
    try:
        if isinstance(text, (bytes, bytearray)):
            text = bytes(text).decode("utf-8")
        # an upper bound of the values, before anything is built from them
        values = text.count(",") + text.count("[") + text.count("{") + 1
        if values > max_elements:
            raise ValueError(
                f"it holds more than {max_elements:,} values (counted as its '[', '{{' and ',')"
            )
        return json.loads(
            text,
            parse_constant=_json_constant,
            parse_float=_json_float,
            parse_int=_json_int,
            object_pairs_hook=_json_object,
        )
    except (UnicodeDecodeError, ValueError, RecursionError, TypeError) as exc:
        raise _error(error_cls, path, f"{what} is not valid JSON ({exc})") from exc


def read_json_file(
    path: PathLike,
    error_cls: type[DbnoilError] = DbnoilError,
    *,
    max_bytes: int = MAX_JSON_BYTES,
    expect: type | tuple[type, ...] | None = None,
) -> Any:
    """Read a regular JSON file of at most ``max_bytes`` with :func:`parse_json`.

    ``expect``: the type the document must have (e.g. ``dict`` or ``list``).
    """
    data = read_regular_file(path, max_bytes, error_cls)
    value = parse_json(data, error_cls, path=path, what="the file")
    if expect is not None and not isinstance(value, expect):
        names = expect if isinstance(expect, tuple) else (expect,)
        want = " or ".join({dict: "an object", list: "a list"}.get(t, t.__name__) for t in names)
        raise _error(error_cls, path, f"must hold a JSON {want}, got {type(value).__name__}")
    return value


# ===================================================================== zip
def _bad_name(name: str) -> str | None:
    """Why a member name is refused, or ``None``."""
    if not name:
        return "an empty name"
    if "\x00" in name:
        return "a NUL character"
    if "\\" in name:
        return "a backslash"
    if name.startswith("/"):
        return "an absolute path"
    if len(name) >= 2 and name[1] == ":":
        return "a drive letter"
    if name.endswith("/"):
        return "a directory entry"
    if any(part in ("..", ".", "") for part in name.split("/")):
        return "a '..', '.' or empty path component"
    return None


def _dtype_problem(dtype: Any) -> str | None:
    if dtype.hasobject:
        return "object arrays are refused (they would need pickle)"
    if dtype.fields is not None or dtype.subdtype is not None:
        return "structured arrays are refused"
    if dtype.kind not in _ALLOWED_KINDS:
        return "only boolean, integer and floating arrays are accepted"
    return None


def _declared_member_count(fh: IO[bytes], size: int) -> int | None:
    """The entry count an archive's end-of-central-directory record declares (None: not found).

    Read from the last 64 KiB (the record and its comment) and, for zip64, the
    zip64 record its locator points to; only a few bytes are parsed.
    """
    tail_len = min(size, 22 + 65535 + 20)
    fh.seek(size - tail_len)
    tail = fh.read(tail_len)
    at = tail.rfind(b"PK\x05\x06")
    if at < 0 or len(tail) - at < 22:
        return None
    count = struct.unpack("<H", tail[at + 10 : at + 12])[0]
    if count != 0xFFFF or at < 20 or tail[at - 20 : at - 16] != b"PK\x06\x07":
        return count
    offset = struct.unpack("<Q", tail[at - 12 : at - 4])[0]
    if offset + 56 > size:
        return None
    fh.seek(offset)
    record = fh.read(56)
    if record[:4] != b"PK\x06\x06":
        return None
    return int(struct.unpack("<Q", record[32:40])[0])


class SafeZip:
    """A zip archive opened with every check of the module docstring; read members with bounds.

    Use as a context manager::

        with SafeZip(path, ModelFormatError) as zf:
            header = zf.read_bytes("header.json", max_bytes=2**20)
            means = zf.read_npy("emission/means.npy", shape=(M, D), dtype="<f8")

    Parameters
    ----------
    path:
        The archive (a regular file, checked with :func:`check_regular_file`).
    error_cls:
        The exception class of every error (the caller's).
    max_file_bytes, max_member_bytes, max_total_bytes, max_members:
        Overrides of the module's limits.
    names:
        When given, the exact set of member names allowed; any other member is an
        error naming it. (Missing members are found by :meth:`read_npy` and
        :meth:`require`.)
    """

    def __init__(
        self,
        path: PathLike,
        error_cls: type[DbnoilError] = DbnoilError,
        *,
        max_file_bytes: int = MAX_FILE_BYTES,
        max_member_bytes: int = MAX_MEMBER_BYTES,
        max_total_bytes: int = MAX_TOTAL_BYTES,
        max_members: int = MAX_MEMBERS,
        names: Iterable[str] | None = None,
    ) -> None:
        self.path = path
        self.error_cls = error_cls
        self.max_member_bytes = max_member_bytes
        self._fh = open_regular_file(path, max_file_bytes, error_cls)
        try:
            archive_bytes = os.fstat(self._fh.fileno()).st_size
            self.file_bytes = archive_bytes
            if archive_bytes == 0:
                raise self._err("the file is empty (0 bytes); truncated?")
            declared = _declared_member_count(self._fh, archive_bytes)
            if declared is not None and declared > max_members:
                # refused before zipfile builds one object per directory entry
                raise self._err(
                    f"too many members ({declared} declared; the limit is {max_members})"
                )
            try:
                self._zf = zipfile.ZipFile(self._fh)
            except _READ_ERRORS as exc:
                self._fh.seek(0)
                magic = self._fh.read(4)
                if magic == b"PK\x03\x04":
                    raise self._err(
                        f"truncated or corrupted: the zip archive cannot be opened "
                        f"({type(exc).__name__}: {exc})"
                    ) from exc
                raise self._err("not a zip archive") from exc
            self._infos: dict[str, zipfile.ZipInfo] = {}
            self._check_members(archive_bytes, max_member_bytes, max_total_bytes, max_members)
            if names is not None:
                allowed = set(names)
                extra = [n for n in self._infos if n not in allowed]
                if extra:
                    raise self._err(f"unexpected member(s) {extra}")
        except BaseException:
            self.close()
            raise

    # -------------------------------------------------------------- checks
    def _err(self, message: str, member: str | None = None) -> DbnoilError:
        return _error(self.error_cls, self.path, message, member)

    def _check_members(
        self, archive_bytes: int, max_member: int, max_total: int, max_members: int
    ) -> None:
        infos = self._zf.infolist()
        if len(infos) > max_members:
            raise self._err(f"too many members ({len(infos)}; the limit is {max_members})")
        total = 0
        compressed = 0
        for info in infos:
            name = info.filename
            why = _bad_name(name)
            if why is not None:
                raise self._err(f"refused member name {name!r} ({why})")
            if name in self._infos:
                raise self._err(f"corrupted: the archive lists member {name!r} twice")
            if info.flag_bits & 0x1:
                raise self._err("encrypted members are refused", name)
            if info.compress_type not in _ALLOWED_COMPRESSION:
                raise self._err(
                    f"compression method {info.compress_type} is refused (only stored and deflate)",
                    name,
                )
            if info.file_size > max_member:
                raise self._err(
                    f"declares {_size(info.file_size)} uncompressed; the limit per member "
                    f"is {_size(max_member)}",
                    name,
                )
            if info.compress_size > archive_bytes:
                raise self._err(
                    f"corrupted: declares {info.compress_size} compressed bytes in a file "
                    f"of {archive_bytes}",
                    name,
                )
            if info.compress_type == zipfile.ZIP_STORED and info.compress_size != info.file_size:
                raise self._err("corrupted: a stored member's sizes disagree", name)
            total += info.file_size
            compressed += info.compress_size
            self._infos[name] = info
        if total > max_total:
            raise self._err(
                f"the members declare {_size(total)} uncompressed; the limit is {_size(max_total)}"
            )
        ratio_limit = FREE_INFLATE_BYTES + MAX_INFLATE_RATIO * archive_bytes
        if total > ratio_limit:
            raise self._err(
                f"refused as a decompression bomb: {_size(archive_bytes)} on disk declare "
                f"{_size(total)} uncompressed (the limit is {FREE_INFLATE_BYTES // 2**20} MiB "
                f"+ {MAX_INFLATE_RATIO} x the file size)"
            )

    # -------------------------------------------------------------- access
    @property
    def names(self) -> list[str]:
        """The member names, in the archive's order."""
        return list(self._infos)

    def info(self, member: str) -> zipfile.ZipInfo:
        """The :class:`zipfile.ZipInfo` of ``member`` (an error naming it when missing)."""
        try:
            return self._infos[member]
        except KeyError:
            raise self._err("missing from the archive", member) from None

    def require(self, members: Iterable[str]) -> None:
        """Raise naming the first of ``members`` that the archive lacks."""
        for member in members:
            self.info(member)

    def read_bytes(self, member: str, max_bytes: int | None = None) -> bytes:
        """The bytes of ``member``: its declared size at most ``max_bytes``, CRC checked."""
        info = self.info(member)
        limit = self.max_member_bytes if max_bytes is None else max_bytes
        if info.file_size > limit:
            raise self._err(
                f"is implausibly large: declares {_size(info.file_size)}, the limit is "
                f"{_size(limit)}",
                member,
            )
        try:
            with self._zf.open(info) as fh:
                data = fh.read(info.file_size + 1)
                if fh.read(1):  # cannot happen with zipfile's bound; checked all the same
                    raise self._err("holds more than its declared size", member)
        except DbnoilError:
            raise
        except _READ_ERRORS as exc:
            raise self._err(
                f"corrupted: cannot be read ({type(exc).__name__}: {exc})", member
            ) from exc
        if len(data) != info.file_size:
            raise self._err(
                f"truncated: {len(data)} bytes, its entry declares {info.file_size}", member
            )
        return data

    def read_npy(
        self,
        member: str,
        *,
        shape: Sequence[int | None] | None = None,
        max_elements: int | None = None,
        dtype: Any = None,
        ndim: int | None = None,
        digest: bool = False,
        limit_note: str | None = None,
    ) -> Any:
        """Read the ``.npy`` array ``member`` after checking its header.

        Parameters
        ----------
        member:
            The member name (e.g. ``"positions.npy"``).
        shape:
            The expected shape; ``None`` entries match any length. Checked against
            the ``.npy`` header before anything is allocated.
        max_elements:
            The largest element count accepted (default: what
            :data:`MAX_MEMBER_BYTES` holds).
        dtype:
            The exact dtype required (e.g. ``"<f8"``); by default any boolean,
            integer or floating dtype.
        ndim:
            The number of dimensions required (when ``shape`` is not given).
        digest:
            Also return the lower-case hex SHA-256 of the member's complete bytes.
        limit_note:
            Why ``max_elements`` is what it is, for the message that refuses more.

        Returns
        -------
        numpy.ndarray, or (numpy.ndarray, str) with ``digest``
            A writeable array of exactly the header's dtype and shape.
        """
        info = self.info(member)
        hasher = hashlib.sha256() if digest else None
        try:
            with self._zf.open(info) as fh:
                arr = self._read_npy_stream(
                    fh, info, member, shape, max_elements, dtype, ndim, hasher, limit_note
                )
        except DbnoilError:
            raise
        except _READ_ERRORS as exc:
            raise self._err(
                f"corrupted: not a readable .npy array ({type(exc).__name__}: {exc})", member
            ) from exc
        if hasher is not None:
            return arr, hasher.hexdigest()
        return arr

    def _read_exact(self, fh: IO[bytes], n: int, member: str, hasher: Any) -> bytes:
        data = fh.read(n)
        if len(data) != n:
            raise self._err("truncated: the .npy data ends early", member)
        if hasher is not None:
            hasher.update(data)
        return data

    def _read_npy_stream(
        self,
        fh: IO[bytes],
        info: zipfile.ZipInfo,
        member: str,
        shape: Sequence[int | None] | None,
        max_elements: int | None,
        dtype: Any,
        ndim: int | None,
        hasher: Any,
        limit_note: str | None = None,
    ) -> Any:
        fmt = np.lib.format
        prefix = self._read_exact(fh, fmt.MAGIC_LEN, member, hasher)
        version = fmt.read_magic(io.BytesIO(prefix))
        if version == (1, 0):
            len_bytes = self._read_exact(fh, 2, member, hasher)
            header_len = struct.unpack("<H", len_bytes)[0]
        elif version in ((2, 0), (3, 0)):
            len_bytes = self._read_exact(fh, 4, member, hasher)
            header_len = struct.unpack("<I", len_bytes)[0]
        else:  # read_magic accepts any major/minor byte
            raise self._err(f"unsupported .npy version {version}", member)
        if header_len > MAX_NPY_HEADER_BYTES:
            raise self._err(
                f"its .npy header announces {header_len} bytes; the limit is "
                f"{MAX_NPY_HEADER_BYTES}",
                member,
            )
        header = self._read_exact(fh, header_len, member, hasher)
        buf = io.BytesIO(prefix + len_bytes + header)
        fmt.read_magic(buf)
        if version == (1, 0):
            got_shape, fortran, got_dtype = fmt.read_array_header_1_0(
                buf, max_header_size=MAX_NPY_HEADER_BYTES + 1
            )
        elif version == (2, 0):
            got_shape, fortran, got_dtype = fmt.read_array_header_2_0(
                buf, max_header_size=MAX_NPY_HEADER_BYTES + 1
            )
        else:
            raise self._err("unsupported .npy version 3.0 (a UTF-8 header)", member)
        got_dtype = np.dtype(got_dtype)
        problem = _dtype_problem(got_dtype)
        if problem is not None:
            raise self._err(f"dtype {got_dtype} in its .npy header: {problem}", member)
        if dtype is not None and got_dtype.str != np.dtype(dtype).str:
            raise self._err(
                f"has dtype {got_dtype.str} in its .npy header, expected {np.dtype(dtype).str}",
                member,
            )
        if not isinstance(got_shape, tuple) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in got_shape
        ):
            raise self._err(f"invalid shape {got_shape!r} in its .npy header", member)
        if shape is not None:
            want = tuple(shape)
            if len(want) != len(got_shape) or any(
                w is not None and w != g for w, g in zip(want, got_shape, strict=False)
            ):
                shown = ", ".join("*" if w is None else str(w) for w in want)
                shown = f"({shown},)" if len(want) == 1 else f"({shown})"
                raise self._err(
                    f"has shape {got_shape} in its .npy header, expected {shown}", member
                )
        if ndim is not None and len(got_shape) != ndim:
            raise self._err(
                f"has {len(got_shape)} dimensions in its .npy header, expected {ndim}", member
            )
        count = math.prod(got_shape)  # Python ints: no overflow
        limit = max_elements
        if limit is None:
            limit = self.max_member_bytes // max(got_dtype.itemsize, 1)
        if count > limit:
            note = f": {limit_note}" if limit_note else ""
            raise self._err(
                f"its .npy header announces shape {got_shape} ({count} elements); "
                f"the limit is {limit}{note}",
                member,
            )
        nbytes = count * got_dtype.itemsize
        offset = fmt.MAGIC_LEN + len(len_bytes) + header_len
        if offset + nbytes != info.file_size:
            raise self._err(
                f"its .npy header announces {nbytes} bytes of data, but the member "
                f"declares {info.file_size - offset}",
                member,
            )
        if fortran:
            arr = np.empty(got_shape[::-1], dtype=got_dtype)
        else:
            arr = np.empty(got_shape, dtype=got_dtype)
        if nbytes:
            view = memoryview(arr.reshape(-1).view(np.uint8))
            pos = 0
            while pos < nbytes:
                n = fh.readinto(view[pos : min(pos + _CHUNK, nbytes)])
                if not n:
                    raise self._err(f"truncated: {pos} of {nbytes} bytes of .npy data", member)
                if hasher is not None:
                    hasher.update(view[pos : pos + n])
                pos += n
        if fh.read(1):  # reaching the end also makes zipfile check the CRC-32
            raise self._err("trailing bytes after the .npy data", member)
        return arr.T if fortran else arr

    # -------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Close the archive and the file."""
        zf = getattr(self, "_zf", None)
        if zf is not None:
            zf.close()
        self._fh.close()

    def __enter__(self) -> SafeZip:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def load_npz(
    path: PathLike,
    error_cls: type[DbnoilError] = DbnoilError,
    *,
    expected: Mapping[str, Sequence[int | None] | None] | None = None,
    dtypes: Mapping[str, Any] | None = None,
    max_elements: int | None = None,
    max_file_bytes: int = MAX_FILE_BYTES,
) -> dict[str, Any]:
    """Read every array of an ``.npz`` file with :class:`SafeZip`'s bounds.

    Parameters
    ----------
    path:
        The file.
    error_cls:
        The caller's exception class.
    expected:
        When given, the exact array names (without ``.npy``) the file must hold,
        each with its expected shape (``None``: any shape; ``None`` entries: any
        length). A missing or extra array is an error naming it.
    dtypes:
        Exact dtypes required, by array name.
    max_elements:
        The largest element count of any one array.
    max_file_bytes:
        The largest file accepted.

    Returns
    -------
    dict
        Array name -> array, in the archive's order.
    """
    names = None if expected is None else {f"{name}.npy" for name in expected}
    out: dict[str, Any] = {}
    with SafeZip(path, error_cls, max_file_bytes=max_file_bytes, names=names) as zf:
        if expected is not None:
            zf.require(f"{name}.npy" for name in expected)
        for member in zf.names:
            if not member.endswith(".npy"):
                raise _error(error_cls, path, "not an .npy member", member)
            name = member[: -len(".npy")]
            shape = None if expected is None else expected[name]
            dtype = None if dtypes is None else dtypes.get(name)
            out[name] = zf.read_npy(member, shape=shape, dtype=dtype, max_elements=max_elements)
    return out
