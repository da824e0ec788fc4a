"""The training log: per-episode statistics of a learner's training, as columns.

Columns (:attr:`TrainingLog.columns`): ``episode``, ``outcome`` (``"success"``,
``"lost"``, ``"outside"``, ``"collision"``), ``n_actions``, the episode means of ``p_dot``, ``p_ddot`` and
``r_hat`` (eqs. (4), (6), (7)), ``return`` (sum of the rewards the loop gave), ``epsilon``,
``n_states`` (Q-table size at the episode's end), ``final_distance`` to the goal and
``wall_time`` (s). The wall time is the only column that is not a function of the seed;
learner files leave it out (it reads NaN after loading), the CSV keeps it.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from dbnoil._core.tables import write_csv
from dbnoil._core.validation import as_int64, dtype_problem
from dbnoil.errors import ModelFormatError
from dbnoil.world.actions import OUTCOME_NAMES

__all__ = ["LOG_INT_COLUMNS", "STORED_COLUMNS", "TrainingLog", "checked_log_arrays"]

_LOG_COLUMNS = (
    "episode",
    "outcome",
    "n_actions",
    "p_dot",
    "p_ddot",
    "r_hat",
    "return",
    "epsilon",
    "n_states",
    "final_distance",
    "wall_time",
)


class TrainingLog:
    """Per-episode statistics of training, as columns.

    Columns: ``episode``, ``outcome`` (``"success"``, ``"lost"``, ``"outside"``, ``"collision"``),
    ``n_actions``, the episode means of ``p_dot``, ``p_ddot`` and ``r_hat``,
    ``return`` (sum of rewards), ``epsilon``, ``n_states`` (Q-table size at the
    end of the episode), ``final_distance`` to the goal and ``wall_time`` (s).
    """

    columns = _LOG_COLUMNS

    def __init__(self) -> None:
        self._rows: list[tuple] = []

    def append(self, row: dict[str, Any]) -> None:
        self._rows.append(tuple(row[c] for c in _LOG_COLUMNS))

    def extend(self, columns: dict[str, list[Any]]) -> None:
        """Append several rows given as columns (each a list, one value per row)."""
        self._rows.extend(zip(*(columns[c] for c in _LOG_COLUMNS), strict=True))

    def __len__(self) -> int:
        return len(self._rows)

    def __repr__(self) -> str:
        if not self._rows:
            return "TrainingLog(episodes=0)"
        last = min(len(self), 100)
        return (
            f"TrainingLog(episodes={len(self)}, success_rate_last_{last}="
            f"{self.success_rate(last):.3f}, columns={list(self.columns)})"
        )

    def __getitem__(self, column: str) -> np.ndarray:
        if column not in _LOG_COLUMNS:
            raise KeyError(f"no column {column!r}; columns are {_LOG_COLUMNS}")
        i = _LOG_COLUMNS.index(column)
        vals = [r[i] for r in self._rows]
        if column == "outcome":
            return np.array(vals, dtype=object)
        dtype = np.int64 if column in ("episode", "n_actions", "n_states") else float
        return np.array(vals, dtype=dtype)

    def row(self, i: int) -> dict[str, Any]:
        return dict(zip(_LOG_COLUMNS, self._rows[i], strict=True))

    def success_rate(self, last: int | None = None) -> float:
        """Fraction of successes over the last ``last`` episodes (all when None)."""
        out = self["outcome"]
        if last is not None:
            out = out[-last:]
        return float(np.mean(out == "success")) if out.size else float("nan")

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write the log as CSV, atomically; floats exactly (``repr``)."""
        write_csv(path, _LOG_COLUMNS, self._rows)

    def to_arrays(self, *, timing: bool = True) -> dict[str, np.ndarray]:
        """The columns as arrays (outcomes as codes); ``timing=False`` leaves out
        ``wall_time``, which learner files do not store (so that the same seed
        gives the same bytes)."""
        out = {}
        for c in _LOG_COLUMNS:
            if c == "wall_time" and not timing:
                continue
            if c == "outcome":
                out[c] = np.array([OUTCOME_NAMES.index(v) for v in self["outcome"]], dtype=np.int8)
            else:
                out[c] = self[c]
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> TrainingLog:
        """The inverse of :meth:`to_arrays`; a malformed column raises
        :class:`~dbnoil.errors.ModelFormatError` (see the learner file format).
        Without a ``wall_time`` column the times read NaN (not recorded)."""
        cols = checked_log_arrays(arrays)
        log = cls()
        lists = {c: cols[c].tolist() for c in _LOG_COLUMNS}
        lists["outcome"] = [OUTCOME_NAMES[v] for v in lists["outcome"]]
        log._rows = list(zip(*(lists[c] for c in _LOG_COLUMNS), strict=True))
        return log


LOG_INT_COLUMNS = frozenset({"episode", "outcome", "n_actions", "n_states"})
#: The columns a learner file stores (all but the wall time).
STORED_COLUMNS = tuple(c for c in _LOG_COLUMNS if c != "wall_time")
_COST_COLUMNS = ("p_dot", "p_ddot", "r_hat")


def checked_log_arrays(arrays: Any, prefix: str = "") -> dict[str, np.ndarray]:
    """The training log's columns, checked (dtypes, 1-D, equal lengths, values) and as
    int64 / float64 arrays. Problems raise :class:`ModelFormatError`."""
    if not isinstance(arrays, dict):
        raise ModelFormatError("training log arrays must be a mapping of columns")
    missing = [f"{prefix}{c}" for c in STORED_COLUMNS if c not in arrays]
    if missing:
        raise ModelFormatError(f"missing training log array(s) {missing}")
    cols: dict[str, np.ndarray] = {}
    if "wall_time" not in arrays:
        n = np.shape(arrays["episode"])[0] if np.ndim(arrays["episode"]) == 1 else 0
        arrays = {**arrays, "wall_time": np.full(n, np.nan)}
    for c in _LOG_COLUMNS:
        name = f"{prefix}{c}"
        arr = arrays[c]
        problem = dtype_problem(name, arr, c in LOG_INT_COLUMNS)
        if problem:
            raise ModelFormatError(f"wrong dtype: {problem}")
        if arr.ndim != 1:
            raise ModelFormatError(
                f"inconsistent shapes: training log column {name!r} must be 1-D, got shape {arr.shape}"
            )
        cols[c] = as_int64(name, arr) if c in LOG_INT_COLUMNS else arr.astype(np.float64)
    lengths = {c: cols[c].shape[0] for c in _LOG_COLUMNS}
    if len(set(lengths.values())) != 1:
        raise ModelFormatError(
            f"inconsistent shapes: training log columns have different lengths {lengths}"
        )
    n = lengths["episode"]

    def bad(c: str, what: str) -> ModelFormatError:
        return ModelFormatError(f"invalid training log: column {prefix}{c!s} {what}")

    if not np.array_equal(cols["episode"], np.arange(n)):
        raise bad("episode", f"must be 0, 1, ..., {n - 1} in order")
    out = cols["outcome"]
    if out.size and (out.min() < 1 or out.max() > len(OUTCOME_NAMES) - 1):
        raise bad("outcome", "holds an unknown outcome code (codes are 1, 2, 3, 4)")
    acts = cols["n_actions"]
    if acts.size and acts.min() < 0:
        raise bad("n_actions", "must be >= 0")
    ns = cols["n_states"]
    if ns.size and ns.min() < 1:
        raise bad("n_states", "must be >= 1")
    if np.any(np.diff(ns) < 0):
        raise bad("n_states", "must be non-decreasing (the Q-table never shrinks)")
    eps = cols["epsilon"]
    if not np.all((eps >= 0) & (eps <= 1)):
        raise bad("epsilon", "must lie in [0, 1]")
    acted = acts > 0
    for c in _COST_COLUMNS:
        v = cols[c]
        inside = (v >= 0) & (v <= 1)
        if not np.all(inside | (np.isnan(v) & ~acted)):
            raise bad(c, "must lie in [0, 1] (NaN only for an episode without actions)")
    if np.any(np.isinf(cols["return"])):
        raise bad("return", "must not be infinite")
    v = cols["final_distance"]
    if not np.all(np.isfinite(v) & (v >= 0)):
        raise bad("final_distance", "must be finite and >= 0")
    v = cols["wall_time"]
    if not np.all(np.isnan(v) | (np.isfinite(v) & (v >= 0))):
        raise bad("wall_time", "must be finite and >= 0 (or NaN: not recorded)")
    return cols
