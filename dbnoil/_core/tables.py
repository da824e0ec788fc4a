"""CSV tables: the one writer and reader of dbnoil's CSV outputs (training logs, reports).

Floats are written either exactly (``repr``, so that they read back bit for bit: the
training log) or with a format for humans (``".6g"``: the reproduction's tables);
every write is atomic (:func:`dbnoil._core.atomic.atomic_write`).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from typing import Any

from dbnoil._core.atomic import atomic_write

__all__ = ["format_cell", "read_csv", "write_csv"]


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


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The rows of a CSV with a header line, as dicts of strings."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))
