"""The project's own exception types.

Every error that a user can provoke with bad input (a file, an argument, a
configuration) is raised as one of these, never as a raw ``KeyError`` or a numpy
error, so that callers can catch :class:`DbnoilError` and nothing else.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DataFormatError",
    "DbnoilError",
    "ModelError",
    "ModelFormatError",
]


class DbnoilError(Exception):
    """Base class of every error that dbnoil raises on purpose."""


class ConfigError(DbnoilError, ValueError):
    """A configuration value is out of range or inconsistent with another."""


class DataFormatError(DbnoilError, ValueError):
    """A demonstration file or array is malformed.

    The message names the file (when there is one), the trajectory and the row.
    The same facts are kept as attributes for programs.

    Parameters
    ----------
    message:
        What is wrong, in words.
    path:
        The file being read, if any.
    trajectory:
        The trajectory id concerned, if known.
    row:
        The line number in a CSV file (the header is row 1), the 0-based index into
        the concatenated arrays of an NPZ file, or the 0-based sample index within the
        trajectory for in-memory arrays.
    field:
        The column or array name concerned, if known.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        trajectory: object | None = None,
        row: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = path
        self.trajectory = trajectory
        self.row = row
        self.field = field
        where = []
        if path is not None:
            where.append(f"file {path!s}")
        if trajectory is not None:
            where.append(f"trajectory {trajectory}")
        if row is not None:
            where.append(f"row {row}")
        if field is not None:
            where.append(f"field {field!r}")
        prefix = (", ".join(where) + ": ") if where else ""
        super().__init__(prefix + message)


class ModelError(DbnoilError, ValueError):
    """A model's parameters are inconsistent (shapes, positive definiteness, stochasticity)."""


class ModelFormatError(DbnoilError, ValueError):
    """A saved model or learner file is truncated, corrupted, of another version or inconsistent."""
