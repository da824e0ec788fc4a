"""CSV tables: the one writer and reader of dbnoil's CSV outputs (training logs, reports).

Floats are written either exactly (``repr``, so that they read back bit for bit: the
training log) or with a format for humans (``".6g"``: the reproduction's tables);
every write is atomic (:func:`dbnoil._core.atomic.atomic_write`). Reading goes through
:func:`dbnoil._core.safe_reading.read_regular_file`: a FIFO, a device (a symlink to
``/dev/zero``) or a directory is refused at once, and at most :data:`MAX_TABLE_BYTES`
are read.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from typing import Any

from dbnoil._core.atomic import atomic_write
from dbnoil._core.safe_reading import read_regular_file
from dbnoil.errors import DataFormatError, DbnoilError

__all__ = ["MAX_TABLE_BYTES", "format_cell", "read_csv", "write_csv"]

#: The largest CSV table read (bytes; the training log of a 4,000-episode run is 3.4 MB).
MAX_TABLE_BYTES = 2**30


def format_cell(value: Any, float_format: str | None = None) -> Any:
    """A float as ``repr`` (exact) or with ``float_format``; anything else unchanged."""
    if isinstance(value, float):
        return repr(value) if float_format is None else format(value, float_format)
    return value


def write_csv(
    path: str | os.PathLike[str],
    header: Sequence[str],
    rows: Sequence[Sequence[Any]],
    *,
    float_format: str | None = None,
) -> None:
    """Write ``header`` and ``rows`` as CSV to ``path``, atomically.

    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     write_csv(pathlib.Path(tmp) / "t.csv", ["a", "b"], [[0.1, 2]])
    ...     read_csv(pathlib.Path(tmp) / "t.csv")
    [{'a': '0.1', 'b': '2'}]
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([format_cell(v, float_format) for v in r])
    with atomic_write(path, "w") as fh:
        fh.write(buf.getvalue())


def read_csv(
    path: str | os.PathLike[str],
    *,
    max_bytes: int = MAX_TABLE_BYTES,
    error_cls: type[DbnoilError] = DataFormatError,
) -> list[dict[str, str]]:
    """The rows of a CSV with a header line, as dicts of strings.

    Raises
    ------
    error_cls
        (:class:`~dbnoil.errors.DataFormatError` by default) the file is missing, not a
        regular file, larger than ``max_bytes``, not UTF-8 or not CSV; the message names it.
    """
    data = read_regular_file(path, max_bytes, error_cls)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _error(error_cls, path, f"not UTF-8 text ({exc})") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        return list(reader)
    except csv.Error as exc:
        raise _error(error_cls, path, f"malformed CSV at line {reader.line_num}: {exc}") from None


def _error(error_cls: type[DbnoilError], path: str | os.PathLike[str], message: str) -> DbnoilError:
    if issubclass(error_cls, DataFormatError):
        return error_cls(message, path=os.fspath(path))
    return error_cls(f"{os.fspath(path)}: {message}")
