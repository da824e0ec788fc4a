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
    """Base class of every error that dbnoil raises on purpose.

    Examples
    --------
    >>> from dbnoil.config import Config
    >>> try:
    ...     Config().with_updates(world={"dt": -1})
    ... except DbnoilError as exc:
    ...     print(type(exc).__name__)
    ConfigError
    """


class ConfigError(DbnoilError, ValueError):
    """A configuration value is out of range or inconsistent with another.

    The message names the field as ``section.field`` (and the file, for a config file).

    Examples
    --------
    >>> from dbnoil.config import LearnerConfig
    >>> LearnerConfig(rho=-1.0)
    Traceback (most recent call last):
    ...
    dbnoil.errors.ConfigError: learner.rho must be a finite number in [1e-12, 1e+06], got -1.0
    """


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

    Examples
    --------
    >>> exc = DataFormatError("cannot parse 'a' as a number", path="d.csv", row=3, field="x")
    >>> str(exc)
    "file d.csv, row 3, field 'x': cannot parse 'a' as a number"
    >>> exc.path, exc.row, exc.field, exc.trajectory
    ('d.csv', 3, 'x', None)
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
    """A model's parameters are inconsistent (shapes, positive definiteness, stochasticity).

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> means, covariances = np.zeros((2, 4)), np.stack([np.eye(4)] * 2)
    >>> ExpertDBN.from_parameters(means, covariances, np.array([[0.5, 0.2], [0.0, 1.0]]))
    Traceback (most recent call last):
    ...
    dbnoil.errors.ModelError: invalid expert model:
      - TransitionCPD: P(S_t+1 | S_t): row(s) 0 do not sum to 1 (e.g. 0.7)
    """


class ModelFormatError(DbnoilError, ValueError):
    """A saved model or learner file is truncated, corrupted, of another version or inconsistent.

    The message starts with the file's name; the ``path`` attribute holds it too.

    Examples
    --------
    >>> import os, tempfile
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     bad = os.path.join(tmp, "bad.npz")
    ...     with open(bad, "wb") as fh:
    ...         _ = fh.write(b"not a model")
    ...     try:
    ...         ExpertDBN.load(bad)
    ...     except ModelFormatError as exc:
    ...         print(str(exc).replace(bad, "bad.npz"))
    bad.npz: not a zip archive
    """
