"""The online phase (Section II-B): the OIL learner and its incremental Q-table.

The learner ``L`` moves in the goal-tracking world by 8 cardinal and ordinal unit
directions times ``Psi``, the speed of the expert's activated cluster (II-B.2);
it picks them epsilon-greedily from a probabilistic Q-table (eqs. 8, 9) that
grows as it explores (threshold ``rho``), and is rewarded by ``1 - R_hat``, the
imitation cost that the expert DBN's queries assign to its motion (eqs. 4-7,
:mod:`dbnoil.imitation_cost`), with the probabilistic update of eq. (11). After
training its recorded state-action pairs are clustered with GNG into ``Q*``
(eq. 10), and its own transition matrix is counted (Fig. 7).

The same machinery trains the baselines of the experiments (Q-learning with a
sparse reward, IRL, self-learning): only :class:`RewardSpec` differs.

Usage, in the manner of Stable-Baselines3::

    learner = OILLearner(expert, config, seed=0)
    learner.learn(4000, progress_bar=True, checkpoint_every=500, checkpoint_path="run.npz")
    result = learner.evaluate(300, seed=1)
    learner.save("learner.npz")

Learner file, ``format = "dbnoil-learner"``, ``format_version = 1``
--------------------------------------------------------------------
:meth:`OILLearner.save` writes the container of :mod:`dbnoil.persistence` (a zip
of ``header.json`` and ``.npy`` members, each with its SHA-256 digest in the
header's ``arrays`` table; nothing pickled) and :meth:`OILLearner.load` reads it.
Header keys besides the container's (no other key is allowed):

``expert`` (object)
    The embedded expert's header keys, exactly those of a ``dbnoil-expert`` file
    (:func:`~dbnoil.persistence.expert_payload`); its arrays are the ``expert/*``
    members below, named as in an expert file behind the ``expert/`` prefix.
``config`` (object)
    :meth:`~dbnoil.config.Config.to_dict`; it must build a valid :class:`~dbnoil.config.Config`.
``reward`` (object)
    :meth:`RewardSpec.to_dict`: exactly ``kind`` (``"imitation"``, ``"sparse"``,
    ``"distance"``, ``"grid"``), ``update`` (``"probabilistic"``, ``"q_learning"``),
    ``outcome_rewards`` (4 finite numbers), ``scale``, ``shift`` (finite numbers),
    ``grid_origin`` (2 finite numbers), ``grid_cell`` (> 0), ``grid_shape``
    (2 ints >= 1), ``name`` (str); it must build a valid :class:`RewardSpec` (with
    the probabilistic update, every step's reward in ``[0, 1]``: :meth:`RewardSpec.reward_bounds`).
``episode`` (int >= 0)
    Episodes trained so far, ``n`` below.
``seed`` (int >= 0 or null)
    The seed the learner was made with (informational).
``rng_state`` (object)
    The PCG64 generator's state as numpy writes it: ``{"bit_generator": "PCG64",
    "state": {"state": int, "inc": odd int}, "has_uint32": 0 or 1, "uinteger": int}``
    (``state`` and ``inc`` in ``[0, 2**128)``, ``uinteger`` in ``[0, 2**32)``).
``has_qstar`` (bool)
    Whether the ``qstar/*`` arrays are present (they are exactly when it is true).

Arrays (``S`` Q-table states, ``N`` recorded state-action pairs, ``n`` episodes,
``G = grid_shape[0] * grid_shape[1]``, ``K`` Q* clusters, ``L`` clustered pairs,
``E`` Q* edges). "int" arrays may have any integer dtype and "float" arrays any
floating dtype (this dbnoil writes the dtype in brackets); booleans are refused
for both. No array outside this table is allowed.

===========================  ============  ========  ==============================================
name                         dtype         shape     content
===========================  ============  ========  ==============================================
``expert/*``                 as an expert  as one    the embedded expert's arrays
``q/states``                 float (f8)    (S, 2)    the recorded states ``s+``, in the arena
                                                     ``[-L, L]^2`` (``world.arena_half_size``)
``q/values``                 float (f8)    (S, 8)    finite; with the probabilistic update >= 0
                                                     and every row sums to 1 (within 1e-9)
``q/visits``                 int (i8)      (S,)      >= 0
``pairs/positions``          float (f8)    (N, 2)    in the arena ``[-L, L]^2``
``pairs/actions``            int (i1)      (N,)      in ``0..7``
``pairs/episodes``           int (i8)      (N,)      non-decreasing in ``[0, n)``; episode ``e``
                                                     has ``log/n_actions[e]`` pairs
``log/episode``              int (i8)      (n,)      ``0, 1, ..., n - 1``
``log/outcome``              int (i1)      (n,)      in ``1..3`` (:data:`OUTCOME_NAMES`)
``log/n_actions``            int (i8)      (n,)      in ``[0, world.max_steps]``
``log/p_dot``, ``p_ddot``,   float (f8)    (n,)      in ``[0, 1]``; NaN only where
``log/r_hat``                                        ``n_actions == 0``
``log/return``               float (f8)    (n,)      the episode's sum of rewards, finite (NaN
                                                     is tolerated for non-imitation rewards,
                                                     which earlier releases did not log)
``log/epsilon``              float (f8)    (n,)      in ``[0, 1]``
``log/n_states``             int (i8)      (n,)      >= 1, non-decreasing, at most ``S``
``log/final_distance``       float (f8)    (n,)      finite, >= 0
``log/wall_time``            float (f8)    (n,)      finite, >= 0
``reward/grid``              float (f8)    (G,)      finite; present exactly for a ``"grid"`` reward
``qstar/centers``            float (f8)    (K, 2)    in the arena, ``K >= 1``
``qstar/mean_actions``       float (f8)    (K, 2)    finite
``qstar/values``             float (f8)    (K, 8)    >= 0, rows sum to 1
``qstar/counts``             int (i8)      (K,)      the number of labels of each cluster (>= 1)
``qstar/transition_matrix``  float (f8)    (K, K)    >= 0, rows sum to 1
``qstar/labels``             int (i8)      (L,)      in ``[0, K)``; ``L`` = pairs of episodes
                                                     ``first_episode ..``
``qstar/edges``              int (i8)      (E, 2)    in ``[0, K)``
``qstar/first_episode``      int (i8)      ()        in ``[0, n]``
===========================  ============  ========  ==============================================

Every departure from this raises :class:`~dbnoil.errors.ModelFormatError` naming
the file and the problem. Versioning follows :mod:`dbnoil.persistence`: a change
to what a learner file holds gives ``"dbnoil-learner"`` a new ``format_version``
(``dbnoil.persistence._FORMAT_VERSIONS["learner"]``) with a migration from the
previous one; readers refuse versions newer than theirs.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from dbnoil.config import Config
from dbnoil.errors import ConfigError, ModelFormatError
from dbnoil.imitation_cost import CostModel
from dbnoil.qtable import ACTION_NAMES, DIRECTIONS, N_ACTIONS, QTable
from dbnoil.seeding import SeedLike, as_generator

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.dbn import ExpertDBN

__all__ = [
    "ACTION_NAMES",
    "DIRECTIONS",
    "OUTCOME_NAMES",
    "Callback",
    "EvaluationResult",
    "OILLearner",
    "QStar",
    "RewardSpec",
    "StopOnSuccessRate",
    "TrainingLog",
    "train_learner",
]

#: Outcome codes of the compiled loop (index) and their names.
OUTCOME_NAMES = ("running", "success", "lost", "outside")
_POLICY_CODE = {"global": 0, "action": 1, "state": 2}
_REWARD_CODE = {"imitation": 0, "sparse": 1, "distance": 2, "grid": 3}
_UPDATE_CODE = {"probabilistic": 0, "q_learning": 1}
LEARNER_FORMAT_VERSION = 1


# ===================================================================== rewards
@dataclass(frozen=True)
class RewardSpec:
    """What rewards the learner and how its table is updated.

    Attributes
    ----------
    kind:
        ``"imitation"``: ``1 - cost`` of the learner's imitation policy (OIL);
        ``"sparse"``: only the outcome rewards below; ``"distance"``: the decrease
        of the distance to the goal per unit of step length (in ``[-1, 1]``) plus
        the outcome rewards; ``"grid"``: a reward per grid cell of the reached
        position (e.g. learned by IRL) plus the outcome rewards.
    update:
        ``"probabilistic"`` (eq. 11, the column renormalised: rewards must lie in
        ``[0, 1]``) or ``"q_learning"`` (``Q += eta (r + gamma max Q' - Q)``).
    outcome_rewards:
        Added on the step that ends an episode as ``(running, success, lost, outside)``.
    scale, shift:
        The reward used is ``scale * r + shift``.
    grid, grid_origin, grid_cell:
        The ``"grid"`` reward: a row-major ``(gx * gy,)`` array over cells of size
        ``grid_cell`` starting at ``grid_origin`` (the same layout as
        :class:`~dbnoil.qtable.QTable`'s index).
    name:
        A label for reports.
    """

    kind: Literal["imitation", "sparse", "distance", "grid"] = "imitation"
    update: Literal["probabilistic", "q_learning"] = "probabilistic"
    outcome_rewards: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    scale: float = 1.0
    shift: float = 0.0
    grid: np.ndarray | None = field(default=None, compare=False)
    grid_origin: tuple[float, float] = (0.0, 0.0)
    grid_cell: float = 1.0
    grid_shape: tuple[int, int] = (1, 1)
    name: str = "OIL"

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str) or self.kind not in _REWARD_CODE:
            raise ConfigError(
                f"reward kind must be one of {sorted(_REWARD_CODE)}, got {self.kind!r}"
            )
        if not isinstance(self.update, str) or self.update not in _UPDATE_CODE:
            raise ConfigError(f"update must be one of {sorted(_UPDATE_CODE)}, got {self.update!r}")
        outcome = _number_tuple("outcome_rewards", self.outcome_rewards, 4)
        object.__setattr__(self, "outcome_rewards", outcome)
        for name in ("scale", "shift"):
            object.__setattr__(self, name, _finite_float(name, getattr(self, name)))
        object.__setattr__(self, "grid_origin", _number_tuple("grid_origin", self.grid_origin, 2))
        cell = _finite_float("grid_cell", self.grid_cell)
        if cell <= 0:
            raise ConfigError(f"grid_cell must be > 0, got {self.grid_cell!r}")
        object.__setattr__(self, "grid_cell", cell)
        shape = self.grid_shape
        if (
            not isinstance(shape, (list, tuple))
            or len(shape) != 2
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in shape)
            or min(int(v) for v in shape) < 1
        ):
            raise ConfigError(f"grid_shape must be 2 integers >= 1, got {shape!r}")
        object.__setattr__(self, "grid_shape", tuple(int(v) for v in shape))
        if not isinstance(self.name, str):
            raise ConfigError(f"name must be a string, got {self.name!r}")
        if self.kind == "grid":
            if self.grid is None:
                raise ConfigError("a 'grid' reward needs its grid")
            g = np.ascontiguousarray(self.grid, dtype=float).ravel()
            gx, gy = self.grid_shape
            if g.size != gx * gy or not np.all(np.isfinite(g)):
                raise ConfigError(
                    "the reward grid must be finite with grid_shape[0] * grid_shape[1] cells"
                )
            object.__setattr__(self, "grid", g)
        if self.update == "probabilistic" and self.kind == "sparse":
            raise ConfigError("the probabilistic update needs rewards in [0, 1]; use q_learning")
        if self.update == "probabilistic":
            lo, hi = self.reward_bounds()
            if not (lo >= 0.0 and hi <= 1.0):
                raise ConfigError(
                    f"the probabilistic update needs rewards in [0, 1]; this {self.kind!r} "
                    f"reward spans [{lo:g}, {hi:g}] (use scale/shift or q_learning)"
                )

    def reward_bounds(self) -> tuple[float, float]:
        """The smallest and largest reward of one step (after ``scale`` and ``shift``)."""
        o = self.outcome_rewards
        if self.kind == "imitation":
            lo, hi = 0.0, 1.0  # 1 - cost; no outcome rewards
        elif self.kind == "sparse":
            lo, hi = min(o), max(o)
        elif self.kind == "distance":
            lo, hi = -1.0 + min(o), 1.0 + max(o)
        else:
            g = np.asarray(self.grid, dtype=float)
            lo, hi = float(g.min()) + min(o), float(g.max()) + max(o)
        a, b = self.scale * lo + self.shift, self.scale * hi + self.shift
        return (min(a, b), max(a, b))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "update": self.update,
            "outcome_rewards": list(self.outcome_rewards),
            "scale": self.scale,
            "shift": self.shift,
            "grid_origin": list(self.grid_origin),
            "grid_cell": self.grid_cell,
            "grid_shape": list(self.grid_shape),
            "name": self.name,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], grid: np.ndarray | None = None) -> RewardSpec:
        """The inverse of :meth:`to_dict` (``grid`` for a ``"grid"`` reward).

        Exactly the keys of :meth:`to_dict` with values of their types; anything
        else raises :class:`~dbnoil.errors.ModelFormatError`.
        """
        if not isinstance(data, dict):
            raise ModelFormatError(
                f"invalid reward specification: must be an object, got {type(data).__name__}"
            )
        missing = [k for k in _REWARD_KEYS if k not in data]
        unknown = sorted(set(data) - set(_REWARD_KEYS))
        if missing or unknown:
            raise ModelFormatError(
                f"invalid reward specification: missing key(s) {missing}, unknown key(s) {unknown}"
            )
        for key in ("outcome_rewards", "grid_origin", "grid_shape"):
            if not isinstance(data[key], list):
                raise ModelFormatError(
                    f"invalid reward specification: {key} must be a list, got {data[key]!r}"
                )
        try:
            return cls(
                kind=data["kind"],
                update=data["update"],
                outcome_rewards=tuple(data["outcome_rewards"]),  # type: ignore[arg-type]
                scale=data["scale"],
                shift=data["shift"],
                grid=grid,
                grid_origin=tuple(data["grid_origin"]),  # type: ignore[arg-type]
                grid_cell=data["grid_cell"],
                grid_shape=tuple(data["grid_shape"]),  # type: ignore[arg-type]
                name=data["name"],
            )
        except (ConfigError, TypeError, ValueError) as exc:
            raise ModelFormatError(f"invalid reward specification: {exc}") from None


_REWARD_KEYS = (
    "kind",
    "update",
    "outcome_rewards",
    "scale",
    "shift",
    "grid_origin",
    "grid_cell",
    "grid_shape",
    "name",
)


def _is_finite_number(value: Any) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:  # an int beyond the float range
        return False


def _finite_float(name: str, value: Any) -> float:
    if not _is_finite_number(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _number_tuple(name: str, value: Any, size: int) -> tuple[float, ...]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise ConfigError(f"{name} must be {size} finite numbers, got {value!r}")
    return tuple(_finite_float(f"{name}[{i}]", v) for i, v in enumerate(value))


# ===================================================================== log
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

    Columns: ``episode``, ``outcome`` (``"success"``, ``"lost"``, ``"outside"``),
    ``n_actions``, the episode means of ``p_dot``, ``p_ddot`` and ``r_hat``,
    ``return`` (sum of rewards), ``epsilon``, ``n_states`` (Q-table size at the
    end of the episode), ``final_distance`` to the goal and ``wall_time`` (s).
    """

    columns = _LOG_COLUMNS

    def __init__(self) -> None:
        self._rows: list[tuple] = []

    def append(self, row: dict[str, Any]) -> None:
        self._rows.append(tuple(row[c] for c in _LOG_COLUMNS))

    def __len__(self) -> int:
        return len(self._rows)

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
        """Write the log as CSV, atomically."""
        from dbnoil.atomic import atomic_write

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(_LOG_COLUMNS)
        for r in self._rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in r])
        with atomic_write(path, "w") as fh:
            fh.write(buf.getvalue())

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for c in _LOG_COLUMNS:
            if c == "outcome":
                out[c] = np.array([OUTCOME_NAMES.index(v) for v in self["outcome"]], dtype=np.int8)
            else:
                out[c] = self[c]
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> TrainingLog:
        """The inverse of :meth:`to_arrays`; a malformed column raises
        :class:`~dbnoil.errors.ModelFormatError` (see the learner file format)."""
        cols = _checked_log_arrays(arrays)
        log = cls()
        lists = {c: cols[c].tolist() for c in _LOG_COLUMNS}
        lists["outcome"] = [OUTCOME_NAMES[v] for v in lists["outcome"]]
        log._rows = list(zip(*(lists[c] for c in _LOG_COLUMNS), strict=True))
        return log


_LOG_INT_COLUMNS = frozenset({"episode", "outcome", "n_actions", "n_states"})
_COST_COLUMNS = ("p_dot", "p_ddot", "r_hat")


def _dtype_problem(name: str, arr: Any, integer: bool) -> str | None:
    """Why ``arr`` cannot be the (integer or float) array ``name``, or None."""
    if not isinstance(arr, np.ndarray):
        return f"array {name!r} is not an array ({type(arr).__name__})"
    kind = arr.dtype.kind
    if integer and kind not in "iu":
        return f"array {name!r} has dtype {arr.dtype}, expected an integer dtype"
    if not integer and kind != "f":
        return f"array {name!r} has dtype {arr.dtype}, expected a floating dtype"
    return None


def _as_int64(name: str, arr: np.ndarray) -> np.ndarray:
    if arr.dtype.kind == "u" and arr.size and int(arr.max()) > np.iinfo(np.int64).max:
        raise ModelFormatError(f"array {name!r} holds integers beyond the int64 range")
    return arr.astype(np.int64)


def _checked_log_arrays(arrays: Any, prefix: str = "") -> dict[str, np.ndarray]:
    """The training log's columns, checked (dtypes, 1-D, equal lengths, values) and as
    int64 / float64 arrays. Problems raise :class:`ModelFormatError`."""
    if not isinstance(arrays, dict):
        raise ModelFormatError("training log arrays must be a mapping of columns")
    missing = [f"{prefix}{c}" for c in _LOG_COLUMNS if c not in arrays]
    if missing:
        raise ModelFormatError(f"missing training log array(s) {missing}")
    cols: dict[str, np.ndarray] = {}
    for c in _LOG_COLUMNS:
        name = f"{prefix}{c}"
        arr = arrays[c]
        problem = _dtype_problem(name, arr, c in _LOG_INT_COLUMNS)
        if problem:
            raise ModelFormatError(f"wrong dtype: {problem}")
        if arr.ndim != 1:
            raise ModelFormatError(
                f"inconsistent shapes: training log column {name!r} must be 1-D, got shape {arr.shape}"
            )
        cols[c] = _as_int64(name, arr) if c in _LOG_INT_COLUMNS else arr.astype(np.float64)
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
    if out.size and (out.min() < 1 or out.max() > 3):
        raise bad("outcome", "holds an unknown outcome code (codes are 1, 2, 3)")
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
    for c in ("final_distance", "wall_time"):
        v = cols[c]
        if not np.all(np.isfinite(v) & (v >= 0)):
            raise bad(c, "must be finite and >= 0")
    return cols


# ===================================================================== callbacks
class Callback:
    """Hooks called during :meth:`OILLearner.learn` (Stable-Baselines3 style).

    Override :meth:`on_episode_end` and return False to stop training.
    """

    def on_training_start(self, learner: OILLearner) -> None:
        """Called once before the first episode."""

    def on_episode_end(self, learner: OILLearner, row: dict[str, Any]) -> bool:
        """Called after every episode with its log row; False stops training."""
        return True

    def on_training_end(self, learner: OILLearner) -> None:
        """Called once after the last episode (also when stopped early)."""


class _FunctionCallback(Callback):
    def __init__(self, fn: Callable[[OILLearner, dict[str, Any]], bool | None]) -> None:
        self.fn = fn

    def on_episode_end(self, learner: OILLearner, row: dict[str, Any]) -> bool:
        return self.fn(learner, row) is not False


class StopOnSuccessRate(Callback):
    """Stop once the success rate over the last ``window`` episodes reaches ``threshold``."""

    def __init__(self, threshold: float = 0.95, window: int = 100) -> None:
        self.threshold = float(threshold)
        self.window = int(window)

    def on_episode_end(self, learner: OILLearner, row: dict[str, Any]) -> bool:
        log = learner.log
        if len(log) < self.window:
            return True
        return log.success_rate(self.window) < self.threshold


def _as_callbacks(callback: Any) -> list[Callback]:
    if callback is None:
        return []
    if isinstance(callback, Callback):
        return [callback]
    if isinstance(callback, (list, tuple)):
        return [c for cb in callback for c in _as_callbacks(cb)]
    if callable(callback):
        return [_FunctionCallback(callback)]
    raise ConfigError(
        f"callback must be a Callback, a callable or a list of them, got {callback!r}"
    )


# ===================================================================== results
@dataclass(frozen=True)
class EvaluationResult:
    """Greedy test runs (epsilon = 0) from new starts.

    Attributes
    ----------
    starts:
        ``(n, 2)`` start positions.
    trajectories:
        ``n`` arrays ``(T_i + 1, 2)`` of positions, start included.
    actions:
        ``n`` arrays ``(T_i,)`` of action indices.
    outcomes:
        ``(n,)`` ``"success"``, ``"lost"`` or ``"outside"``.
    n_actions:
        ``(n,)`` number of actions taken.
    costs:
        ``(n, 3)`` episode means of ``p_dot``, ``p_ddot``, ``r_hat``.
    table:
        ``"q"`` (eq. 9) or ``"qstar"`` (eq. 10): the table that chose the actions.
    """

    starts: np.ndarray
    trajectories: list[np.ndarray]
    actions: list[np.ndarray]
    outcomes: np.ndarray
    n_actions: np.ndarray
    costs: np.ndarray
    table: str

    def rate(self, outcome: str) -> float:
        """Fraction of runs that ended with ``outcome``."""
        return float(np.mean(self.outcomes == outcome))

    @property
    def success_rate(self) -> float:
        return self.rate("success")


@dataclass(frozen=True)
class QStar:
    """The learner's clustered state-action representation, eq. (10), and its TM (Fig. 7).

    Attributes
    ----------
    centers:
        ``(K, 2)`` mean position of each cluster ``S^_k``.
    mean_actions:
        ``(K, 2)`` mean action (velocity) ``a._k`` of each cluster.
    values:
        ``(K, 8)`` ``P(a_n | S^_k)``: the visit-weighted mean of the Q columns of
        the recorded states nearest to the cluster (each row sums to 1); for a
        cluster with no recorded state, the frequency of its pairs' actions.
    counts:
        ``(K,)`` state-action pairs per cluster.
    transition_matrix:
        ``(K, K)`` the learner's own ``P(S^_{t+1} | S^_t)``, counted along its
        episodes (never across their ends).
    labels:
        ``(N,)`` cluster of every recorded pair.
    edges:
        ``(E, 2)`` GNG's topology between clusters.
    first_episode:
        The pairs of episodes ``first_episode ..`` were clustered (``labels``
        follows :meth:`OILLearner.pairs` from there).
    """

    centers: np.ndarray
    mean_actions: np.ndarray
    values: np.ndarray
    counts: np.ndarray
    transition_matrix: np.ndarray
    labels: np.ndarray
    edges: np.ndarray
    first_episode: int = 0

    @property
    def n_clusters(self) -> int:
        return int(self.centers.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "centers": self.centers,
            "mean_actions": self.mean_actions,
            "values": self.values,
            "counts": self.counts,
            "transition_matrix": self.transition_matrix,
            "labels": self.labels,
            "edges": self.edges,
            "first_episode": np.array(self.first_episode, dtype=np.int64),
        }


def _nearest_center(centers: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Eq. (5) computed like the episode loop: ``argmin_m sum_f (x_f - c_mf)^2``, the
    squares added in feature order, ties to the lowest index."""
    x = np.asarray(x, dtype=float)
    best = np.zeros(x.shape[0], dtype=np.int64)
    best_d = np.full(x.shape[0], np.inf)
    for m in range(centers.shape[0]):
        d = np.zeros(x.shape[0])
        for f in range(centers.shape[1]):
            t = x[:, f] - centers[m, f]
            d = d + t * t
        closer = d < best_d
        best[closer] = m
        best_d[closer] = d[closer]
    return best


def _cell_index(
    points: np.ndarray, origin: np.ndarray, cell: float, gx: int, gy: int
) -> np.ndarray:
    """The episode loop's ``cell_of``: the row-major cell ``cx * gy + cy`` of each point,
    clamped to the grid."""
    cx = np.clip(np.floor((points[:, 0] - origin[0]) / cell), 0, gx - 1).astype(np.int64)
    cy = np.clip(np.floor((points[:, 1] - origin[1]) / cell), 0, gy - 1).astype(np.int64)
    return cx * gy + cy


# ===================================================================== learner
class OILLearner:
    """The online imitation learner (OIL) of Section II-B.

    Parameters
    ----------
    expert:
        The expert DBN whose queries define the imitation costs and ``Psi``.
    config:
        ``config.world`` (arena, goal, ``dt``, time limit) and ``config.learner``
        (policy, ``rho``, ``eta``, ``gamma``, epsilon schedule, cost function).
    seed:
        Seed of all randomness (starts, exploration, tie breaking).
    reward:
        What rewards the learner; the OIL reward by default. The baselines of the
        experiments change only this.
    """

    def __init__(
        self,
        expert: ExpertDBN,
        config: Config | None = None,
        seed: SeedLike = None,
        *,
        reward: RewardSpec | None = None,
    ) -> None:
        from dbnoil.dbn import ExpertDBN

        if not isinstance(expert, ExpertDBN):
            raise ConfigError(f"expert must be an ExpertDBN, got {type(expert).__name__}")
        if expert.dim != 2:
            raise ConfigError(
                f"the learner moves in the plane; the expert has dimension {expert.dim}"
            )
        self.expert = expert
        self.config = Config() if config is None else config
        if not isinstance(self.config, Config):
            raise ConfigError(f"config must be a dbnoil.Config, got {type(self.config).__name__}")
        self.reward = RewardSpec() if reward is None else reward
        lc = self.config.learner
        self.costs = CostModel.from_expert(
            expert, activation=lc.activation, kind=lc.abnormality, scale=lc.cost_scale
        )
        self.seed = (
            int(seed)
            if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
            else None
        )
        self.rng = as_generator(seed)
        init = 1.0 / N_ACTIONS if self.reward.update == "probabilistic" else 0.0
        self.table = QTable(
            rho=lc.rho, half_size=self.config.world.arena_half_size, init_value=init
        )
        self.log = TrainingLog()
        self.episode = 0
        self._pairs_pos: list[np.ndarray] = []
        self._pairs_act: list[np.ndarray] = []
        self._pairs_ep: list[np.ndarray] = []
        self.qstar: QStar | None = None

    # ------------------------------------------------------------ properties
    @property
    def n_states(self) -> int:
        """Number of columns of the Q-table."""
        return self.table.n_states

    @property
    def q_table(self) -> np.ndarray:
        """``(n_states, 8)``: ``q_table[m, n] = P(a_n | s+_m)`` (eq. 9, transposed)."""
        return self.table.q

    @property
    def state_positions(self) -> np.ndarray:
        """``(n_states, 2)`` the recorded states ``s+``."""
        return self.table.state_positions

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All recorded state-action pairs: positions ``(N, 2)``, actions ``(N,)``, episodes ``(N,)``."""
        if not self._pairs_pos:
            return np.zeros((0, 2)), np.zeros(0, dtype=np.int8), np.zeros(0, dtype=np.int64)
        return (
            np.concatenate(self._pairs_pos),
            np.concatenate(self._pairs_act),
            np.concatenate(self._pairs_ep),
        )

    # ------------------------------------------------------------ one episode
    def _run(
        self,
        start: np.ndarray,
        table: QTable,
        epsilon: float,
        learn: bool,
        rng: np.random.Generator,
    ) -> tuple[int, int, dict[str, np.ndarray]]:
        from dbnoil import _episode_kernel as K

        w = self.config.world
        T = w.max_steps
        u_eps = rng.random(T)
        rand_act = rng.integers(0, N_ACTIONS, T).astype(np.int64)
        u_tie = rng.random(T)
        if learn:
            table.ensure_capacity(T + 2)
        out = {
            "pos": np.empty((T + 1, 2)),
            "act": np.empty(T, dtype=np.int64),
            "cost": np.empty((T, 3)),
            "state": np.empty(T, dtype=np.int64),
            "cluster": np.empty(T, dtype=np.int64),
        }
        c = self.costs
        r = self.reward
        lc = self.config.learner
        grid = r.grid if r.grid is not None else np.zeros(1)
        outcome, n = K.run_episode(
            np.asarray(start, dtype=float),
            np.asarray(w.goal, dtype=float),
            w.arena_half_size,
            w.goal_radius,
            T,
            w.dt,
            c.centers,
            c.speeds,
            c.action_mean,
            c.action_icholesky,
            c.dynamics,
            c.prediction_offset,
            c.prediction_icholesky,
            c.scale,
            *table.kernel_args(),
            epsilon,
            lc.eta,
            lc.gamma,
            _POLICY_CODE[lc.policy],
            _REWARD_CODE[r.kind],
            _UPDATE_CODE[r.update],
            learn,
            np.asarray(r.outcome_rewards, dtype=float),
            grid,
            np.asarray(r.grid_origin, dtype=float),
            r.grid_cell,
            int(r.grid_shape[0]),
            int(r.grid_shape[1]),
            r.scale,
            r.shift,
            u_eps,
            rand_act,
            u_tie,
            out["pos"],
            out["act"],
            out["cost"],
            out["state"],
            out["cluster"],
        )
        return int(outcome), int(n), out

    def _step_rewards(self, out: dict[str, np.ndarray], n: int, outcome: int) -> np.ndarray:
        """The ``(n,)`` rewards the episode loop gave (recomputed as it computes them).

        Step ``t`` ends with the outcome ``running`` except the last, which ends
        with the episode's ``outcome``; ``"sparse"``, ``"distance"`` and ``"grid"``
        add that outcome's reward at every step, as the loop does.
        """
        r = self.reward
        pos = out["pos"][: n + 1]
        o = np.asarray(r.outcome_rewards, dtype=float)
        step_outcome = np.zeros(n, dtype=np.int64)
        if n:
            step_outcome[-1] = outcome
        if r.kind == "imitation":
            col = {"global": 2, "action": 0, "state": 1}[self.config.learner.policy]
            base = 1.0 - out["cost"][:n, col]
        elif r.kind == "sparse":
            base = o[step_outcome]
        elif r.kind == "distance":
            goal = np.asarray(self.config.world.goal, dtype=float)
            d = np.sqrt((pos[:, 0] - goal[0]) ** 2 + (pos[:, 1] - goal[1]) ** 2)
            step = self.config.world.dt * self.costs.speeds[out["cluster"][:n]]
            decrease = d[:-1] - d[1:]
            base = np.divide(decrease, step, out=np.zeros(n), where=step > 0)
            base = base + o[step_outcome]
        else:
            gx, gy = r.grid_shape
            cells = _cell_index(pos[1:], np.asarray(r.grid_origin), r.grid_cell, gx, gy)
            base = np.asarray(r.grid)[cells] + o[step_outcome]
        return r.scale * base + r.shift

    def _episode_reward(self, out: dict[str, np.ndarray], n: int, outcome: int) -> float:
        """Sum of the rewards of an episode (recomputed for the log, every reward kind)."""
        return float(np.sum(self._step_rewards(out, n, outcome)))

    def _pair_clusters(self, pos: np.ndarray, act: np.ndarray, ep: np.ndarray) -> np.ndarray:
        """The activated cluster (eq. 5) of every recorded pair, as the episode loop found it.

        With ``activation="generalized_state"`` the loop activates on ``[position,
        velocity of the previous action]`` (zero velocity at an episode's first
        step), so the generalized states are rebuilt along each episode (pairs are
        stored in time order, whole episodes at a time).
        """
        c = self.costs
        F = c.centers.shape[1]
        N = pos.shape[0]
        if F <= 2 or N == 0:
            return _nearest_center(c.centers, pos[:, :F])
        first = np.ones(N, dtype=bool)
        first[1:] = ep[1:] != ep[:-1]
        idx = np.arange(N)
        step = idx - np.maximum.accumulate(np.where(first, idx, 0))
        order = np.argsort(step, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(np.bincount(step))])
        gs = np.zeros((N, F))
        gs[:, :2] = pos
        m = np.zeros(N, dtype=np.int64)
        vel = np.zeros((N, 2))
        act = np.asarray(act, dtype=np.int64)
        for t in range(bounds.size - 1):
            sel = order[bounds[t] : bounds[t + 1]]  # the t-th pair of every episode that long
            if t:
                gs[sel, 2:4] = vel[sel - 1]
            m[sel] = _nearest_center(c.centers, gs[sel])
            vel[sel] = c.speeds[m[sel]][:, None] * DIRECTIONS[act[sel]]
        return m

    # ------------------------------------------------------------ training
    def learn(
        self,
        episodes: int,
        *,
        callback: Any = None,
        progress_bar: bool = False,
        checkpoint_every: int | None = None,
        checkpoint_path: str | os.PathLike[str] | None = None,
    ) -> OILLearner:
        """Train for ``episodes`` more episodes.

        Parameters
        ----------
        episodes:
            Number of episodes to run now (training continues where it stopped).
        callback:
            A :class:`Callback`, a callable ``(learner, row) -> bool | None``, or a
            list of them; returning False stops training after that episode.
        progress_bar:
            Show a tqdm bar with the recent success rate.
        checkpoint_every, checkpoint_path:
            Save the whole learner (Q-table, log, random state) to
            ``checkpoint_path`` every ``checkpoint_every`` episodes, atomically;
            :meth:`load` and :meth:`learn` resume it exactly.
        """
        if not isinstance(episodes, (int, np.integer)) or episodes < 0:
            raise ConfigError(f"episodes must be a non-negative integer, got {episodes!r}")
        if (checkpoint_every is None) != (checkpoint_path is None):
            raise ConfigError("checkpoint_every and checkpoint_path go together")
        if checkpoint_every is not None and checkpoint_every < 1:
            raise ConfigError("checkpoint_every must be a positive integer")
        callbacks = _as_callbacks(callback)
        for cb in callbacks:
            cb.on_training_start(self)
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm

            bar = tqdm(total=int(episodes), desc=f"{self.reward.name} training", unit="ep")
        w = self.config.world
        lc = self.config.learner
        goal = np.asarray(w.goal, dtype=float)
        try:
            for _ in range(int(episodes)):
                t0 = time.perf_counter()
                from dbnoil.world import sample_starts

                start = sample_starts(1, self.rng, w)[0]
                eps = lc.epsilon(self.episode)
                outcome, n, out = self._run(start, self.table, eps, True, self.rng)
                self._pairs_pos.append(out["pos"][:n].copy())
                self._pairs_act.append(out["act"][:n].astype(np.int8))
                self._pairs_ep.append(np.full(n, self.episode, dtype=np.int64))
                cost = out["cost"][:n]
                means = cost.mean(axis=0) if n else np.full(3, np.nan)
                row = {
                    "episode": self.episode,
                    "outcome": OUTCOME_NAMES[outcome],
                    "n_actions": n,
                    "p_dot": float(means[0]),
                    "p_ddot": float(means[1]),
                    "r_hat": float(means[2]),
                    "return": self._episode_reward(out, n, outcome),
                    "epsilon": eps,
                    "n_states": self.table.n_states,
                    "final_distance": float(np.linalg.norm(out["pos"][n] - goal)),
                    "wall_time": time.perf_counter() - t0,
                }
                self.log.append(row)
                self.episode += 1
                self.qstar = None
                if checkpoint_every is not None and self.episode % checkpoint_every == 0:
                    self.save(checkpoint_path)  # type: ignore[arg-type]
                if bar is not None:
                    bar.update()
                    if self.episode % 50 == 0:
                        bar.set_postfix(
                            success=f"{self.log.success_rate(100):.2f}", states=self.n_states
                        )
                if not all([cb.on_episode_end(self, row) for cb in callbacks]):
                    break
        finally:
            if bar is not None:
                bar.close()
            for cb in callbacks:
                cb.on_training_end(self)
        return self

    # ------------------------------------------------------------ Q*
    def build_qstar(
        self, seed: SeedLike = 0, *, last_episodes: int | str | None = "config"
    ) -> QStar:
        """Cluster the recorded state-action pairs with GNG into Q* (eq. 10) and count the TM.

        Pairs are ``[position, velocity of the action]``, the velocity weighted
        like the expert's vocabulary (``config.vocabulary.velocity_weight``); the
        velocity is ``Psi`` of the cluster the episode loop activated for the pair
        (on its generalized state with ``activation="generalized_state"``) times
        the action's direction.
        ``last_episodes`` restricts them to the most recent episodes
        (``config.learner.qstar_episodes`` by default; ``None`` takes all, as the
        paper words it).
        """
        from dbnoil.gng import GNGU
        from dbnoil.vocabulary import transition_counts, transition_matrix

        pos, act, ep = self.pairs()
        if last_episodes == "config":
            last_episodes = self.config.learner.qstar_episodes
        first = 0
        if last_episodes is not None:
            first = max(self.episode - int(last_episodes), 0)
            keep = ep >= first
            pos, act, ep = pos[keep], act[keep], ep[keep]
        if pos.shape[0] < 2:
            raise ConfigError("Q* needs at least 2 recorded state-action pairs; train first")
        m = self._pair_clusters(pos, act, ep)
        vel = self.costs.speeds[m][:, None] * DIRECTIONS[act.astype(np.int64)]
        X = np.column_stack([pos, vel])
        wv = self.config.vocabulary.velocity_weight
        # plain GNG (no utility criterion), as the paper says for Q*
        gcfg = dataclasses.replace(
            self.config.gng, max_nodes=self.config.learner.qstar_max_nodes, utility_k=None
        )
        res = GNGU.from_config(gcfg, weights=np.array([1.0, 1.0, wv, wv]), seed=seed).fit(X)
        raw = res.labels
        used = np.unique(raw)
        remap = -np.ones(res.nodes.shape[0], dtype=np.int64)
        remap[used] = np.arange(used.size)
        labels = remap[raw]
        K_ = used.size
        counts = np.bincount(labels, minlength=K_)
        centers = np.zeros((K_, 2))
        mean_act = np.zeros((K_, 2))
        np.add.at(centers, labels, pos)
        np.add.at(mean_act, labels, vel)
        centers /= counts[:, None]
        mean_act /= counts[:, None]
        # P(a | S^_k): visit-weighted Q columns of the recorded states nearest to each cluster
        sp = self.state_positions
        owner = (
            np.argmin(((sp[:, None, :] - centers[None]) ** 2).sum(-1), axis=1) if len(sp) else []
        )
        values = np.zeros((K_, N_ACTIONS))
        weight = np.zeros(K_)
        q = self.q_table
        if self.reward.update == "probabilistic":
            col = q
        else:  # Q-learning values: a softmax-free greedy distribution (1 on the argmax)
            col = (q == q.max(axis=1, keepdims=True)).astype(float)
            col /= col.sum(axis=1, keepdims=True)
        vis = self.table.visit_counts.astype(float)
        for i, k in enumerate(owner):
            values[k] += vis[i] * col[i]
            weight[k] += vis[i]
        freq = np.zeros((K_, N_ACTIONS))
        np.add.at(freq, (labels, act.astype(np.int64)), 1.0)
        empty = weight == 0
        values[empty] = freq[empty]
        values /= values.sum(axis=1, keepdims=True)
        # the learner's TM, within episodes
        bounds = np.nonzero(np.diff(ep))[0] + 1
        seqs = np.split(labels, bounds)
        C = transition_counts(seqs, K_)
        P = transition_matrix(C, 0.0)
        edges = np.array(
            sorted(
                (int(remap[a]), int(remap[b]))
                for a, b in res.edges.edges
                if remap[a] >= 0 and remap[b] >= 0
            ),
            dtype=np.int64,
        ).reshape(-1, 2)
        self.qstar = QStar(centers, mean_act, values, counts, P, labels, edges, first)
        return self.qstar

    # ------------------------------------------------------------ testing
    def evaluate(
        self,
        n_starts: int = 300,
        *,
        seed: SeedLike = None,
        starts: np.ndarray | None = None,
        table: Literal["q", "qstar"] = "q",
        min_separation: float = 0.0,
    ) -> EvaluationResult:
        """Greedy runs (epsilon = 0, no learning) from ``n_starts`` new start positions.

        ``table="q"`` acts on the Q-table (eq. 9); ``"qstar"`` on Q* (eq. 10; built
        with seed 0 if needed), as the paper's testing stage does. Ties between
        equal values are broken with the generator seeded by ``seed``.
        """
        from dbnoil.world import sample_starts

        rng = as_generator(seed)
        if starts is None:
            starts = sample_starts(int(n_starts), rng, self.config.world, min_separation)
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        if table == "q":
            tab = self.table
            if tab.n_states == 0:
                raise ConfigError("the learner has no recorded state yet; train it first")
        elif table == "qstar":
            qs = self.qstar if self.qstar is not None else self.build_qstar(0)
            tab = QTable.from_arrays(
                self.config.learner.rho,
                self.config.world.arena_half_size,
                self.table.init_value,
                qs.centers,
                qs.values,
                qs.counts.astype(np.int64),
            )
        else:
            raise ConfigError(f"table must be 'q' or 'qstar', got {table!r}")
        trajs, acts, outs, nacts, costs = [], [], [], [], []
        for s in starts:
            outcome, n, out = self._run(s, tab, 0.0, False, rng)
            trajs.append(out["pos"][: n + 1].copy())
            acts.append(out["act"][:n].copy())
            outs.append(OUTCOME_NAMES[outcome])
            nacts.append(n)
            costs.append(out["cost"][:n].mean(axis=0) if n else np.full(3, np.nan))
        return EvaluationResult(
            starts=starts,
            trajectories=trajs,
            actions=acts,
            outcomes=np.array(outs, dtype=object),
            n_actions=np.array(nacts, dtype=np.int64),
            costs=np.array(costs).reshape(-1, 3),
            table=table,
        )

    # ------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> None:
        """Save the learner, its expert and its random state in the versioned
        ``dbnoil-learner`` format (no pickle), atomically.

        The format (header keys, array names, dtypes, shapes, what each holds, the
        version rule) is described in this module's docstring, "Learner file";
        the container is :mod:`dbnoil.persistence`'s.
        """
        from dbnoil.persistence import _write_container, expert_payload

        eh, ea = expert_payload(self.expert, path)
        arrays: dict[str, np.ndarray] = {f"expert/{k}": v for k, v in ea.items()}
        for k, v in self.table.arrays().items():
            arrays[f"q/{k}"] = v
        pos, act, ep = self.pairs()
        arrays["pairs/positions"] = pos
        arrays["pairs/actions"] = act.astype(np.int8)
        arrays["pairs/episodes"] = ep.astype(np.int64)
        for k, v in self.log.to_arrays().items():
            arrays[f"log/{k}"] = v
        if self.reward.kind == "grid":
            arrays["reward/grid"] = np.asarray(self.reward.grid, dtype=np.float64)
        if self.qstar is not None:
            for k, v in self.qstar.arrays().items():
                arrays[f"qstar/{k}"] = np.asarray(v)
        state = self.rng.bit_generator.state
        header = {
            "expert": eh,
            "config": self.config.to_dict(),
            "reward": self.reward.to_dict(),
            "episode": int(self.episode),
            "seed": self.seed,
            "rng_state": state,
            "has_qstar": self.qstar is not None,
        }
        _write_container(path, "learner", header, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> OILLearner:
        """Load a learner saved by :meth:`save` (a checkpoint resumes exactly).

        Runs no code from the file. Every problem with the file (container,
        header keys and their types, array names, dtypes, shapes and values, the
        embedded expert, configuration and reward) raises
        :class:`~dbnoil.errors.ModelFormatError` naming ``path`` and what is wrong.
        """
        from dbnoil.persistence import _error, _read_container, expert_from_payload

        header, arrays = _read_container(path, "learner")
        try:
            parts = _parse_learner_file(header, arrays)
        except ModelFormatError as exc:
            raise _error(path, str(exc)) from None
        ea = {k[len("expert/") :]: v for k, v in arrays.items() if k.startswith("expert/")}
        expert = expert_from_payload(path, header["expert"], ea)
        try:
            learner = cls(expert, parts["config"], None, reward=parts["reward"])
        except (ConfigError, ValueError, TypeError, ArithmeticError) as exc:
            raise _error(path, f"the stored learner is invalid: {exc}") from None
        learner.seed = parts["seed"]
        learner.rng = parts["rng"]
        try:
            learner.table = QTable.from_arrays(
                parts["config"].learner.rho,
                parts["config"].world.arena_half_size,
                learner.table.init_value,
                parts["q/states"],
                parts["q/values"],
                parts["q/visits"],
            )
            learner.log = TrainingLog.from_arrays(parts["log"])
        except (ModelFormatError, ConfigError) as exc:
            raise _error(path, str(exc)) from None
        learner.episode = parts["episode"]
        pos, act, eps = parts["pairs/positions"], parts["pairs/actions"], parts["pairs/episodes"]
        if pos.shape[0]:
            learner._pairs_pos = [pos]
            learner._pairs_act = [act]
            learner._pairs_ep = [eps]
        learner.qstar = parts["qstar"]
        return learner

    def __repr__(self) -> str:
        return (
            f"OILLearner(policy={self.config.learner.policy!r}, reward={self.reward.name!r}, "
            f"episodes={self.episode}, states={self.n_states})"
        )


# ===================================================================== the learner file
_LEARNER_HEADER_KEYS = ("expert", "config", "reward", "episode", "seed", "rng_state", "has_qstar")

#: name -> (integer dtype?, shape: ints or size symbols) of the learner's own arrays
_ArraySpec = dict[str, tuple[bool, tuple[int | str, ...]]]
_CORE_ARRAYS: _ArraySpec = {
    "q/states": (False, ("S", 2)),
    "q/values": (False, ("S", N_ACTIONS)),
    "q/visits": (True, ("S",)),
    "pairs/positions": (False, ("N", 2)),
    "pairs/actions": (True, ("N",)),
    "pairs/episodes": (True, ("N",)),
    **{f"log/{c}": (c in _LOG_INT_COLUMNS, ("n",)) for c in _LOG_COLUMNS},
}
_GRID_ARRAYS: _ArraySpec = {"reward/grid": (False, ("G",))}
_QSTAR_ARRAYS: _ArraySpec = {
    "qstar/centers": (False, ("K", 2)),
    "qstar/mean_actions": (False, ("K", 2)),
    "qstar/values": (False, ("K", N_ACTIONS)),
    "qstar/counts": (True, ("K",)),
    "qstar/transition_matrix": (False, ("K", "K")),
    "qstar/labels": (True, ("L",)),
    "qstar/edges": (True, ("E", 2)),
    "qstar/first_episode": (True, ()),
}
_SIZE_NAMES = {
    "n": "the header's episode counter",
    "G": "grid_shape[0] * grid_shape[1]",
    "S": "Q-table states",
    "N": "recorded pairs",
    "K": "Q* clusters",
}
_ROW_SUM_TOLERANCE = 1e-9


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_shapes(arrays: dict[str, np.ndarray], specs: _ArraySpec, sizes: dict[str, int]) -> None:
    """Every array's shape against its pattern; a size symbol is bound by its first use."""
    for name, (_, pattern) in specs.items():
        shape = arrays[name].shape
        ok = len(shape) == len(pattern)
        for dim, p in zip(shape, pattern, strict=False):
            if isinstance(p, str):
                ok = ok and sizes.setdefault(p, dim) == dim
            else:
                ok = ok and dim == p
        if not ok:
            expected = (
                "(" + ", ".join(str(p) for p in pattern) + ("," if len(pattern) == 1 else "") + ")"
            )
            known = [
                f"{p} = {sizes[p]}" + (f" ({_SIZE_NAMES[p]})" if p in _SIZE_NAMES else "")
                for p in dict.fromkeys(q for q in pattern if isinstance(q, str))
                if p in sizes
            ]
            where = f" with {', '.join(known)}" if known else ""
            raise ModelFormatError(
                f"inconsistent shapes: array {name!r} is {tuple(shape)}, expected {expected}{where}"
            )


def _rows_are_distributions(values: np.ndarray) -> bool:
    return bool(
        np.all(np.isfinite(values))
        and np.all(values >= 0)
        and np.all(np.abs(values.sum(axis=1) - 1.0) <= _ROW_SUM_TOLERANCE)
    )


def _rng_from_state(state: Any) -> np.random.Generator:
    """A generator from a stored PCG64 state (numpy's ``bit_generator.state``), checked."""

    def bad(what: str) -> ModelFormatError:
        return ModelFormatError(f"header.json: invalid random state (rng_state): {what}")

    keys = {"bit_generator", "state", "has_uint32", "uinteger"}
    if not isinstance(state, dict) or set(state) != keys:
        raise bad(f"must be an object with exactly the keys {sorted(keys)}")
    if state["bit_generator"] != "PCG64":
        raise bad(f"bit_generator must be 'PCG64', got {state['bit_generator']!r}")
    inner = state["state"]
    if not isinstance(inner, dict) or set(inner) != {"state", "inc"}:
        raise bad("state must be an object with exactly the keys ['inc', 'state']")
    for key, value, limit in (
        ("state.state", inner["state"], 2**128),
        ("state.inc", inner["inc"], 2**128),
        ("has_uint32", state["has_uint32"], 2),
        ("uinteger", state["uinteger"], 2**32),
    ):
        if not _is_int(value) or not 0 <= value < limit:
            raise bad(f"{key} must be an integer in [0, {limit}), got {value!r}")
    if inner["inc"] % 2 == 0:
        raise bad("state.inc must be odd")
    bg = np.random.PCG64()
    try:
        bg.state = {
            "bit_generator": "PCG64",
            "state": {"state": inner["state"], "inc": inner["inc"]},
            "has_uint32": state["has_uint32"],
            "uinteger": state["uinteger"],
        }
    except (TypeError, ValueError, KeyError, OverflowError) as exc:  # pragma: no cover
        raise bad(str(exc)) from None
    return np.random.Generator(bg)


def _parse_learner_file(header: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """Check everything of a learner file but the embedded expert (see the module
    docstring); return its parts converted, or raise :class:`ModelFormatError`."""
    from dbnoil.errors import DbnoilError
    from dbnoil.persistence import _RESERVED_KEYS

    def bad(what: str) -> ModelFormatError:
        return ModelFormatError(what)

    # ---- header
    missing = [k for k in _LEARNER_HEADER_KEYS if k not in header]
    if missing:
        raise bad(f"header.json lacks {missing}")
    unknown = sorted(set(header) - set(_LEARNER_HEADER_KEYS) - set(_RESERVED_KEYS))
    if unknown:
        raise bad(f"header.json has unknown key(s) {unknown}")
    for key in ("expert", "config", "reward"):
        if not isinstance(header[key], dict):
            raise bad(f"header.json: {key} must be an object, got {type(header[key]).__name__}")
    episode = header["episode"]
    if not _is_int(episode) or episode < 0:
        raise bad(f"header.json: episode must be an integer >= 0, got {episode!r}")
    has_qstar = header["has_qstar"]
    if not isinstance(has_qstar, bool):
        raise bad(f"header.json: has_qstar must be true or false, got {has_qstar!r}")
    seed = header["seed"]
    if seed is not None and (not _is_int(seed) or seed < 0):
        raise bad(f"header.json: seed must be an integer >= 0 or null, got {seed!r}")
    rng = _rng_from_state(header["rng_state"])
    try:
        config = Config.from_dict(header["config"])
    except (
        DbnoilError,
        TypeError,
        ValueError,
        ArithmeticError,
        KeyError,
        IndexError,
        AttributeError,
    ) as exc:
        raise bad(f"header.json: invalid configuration: {exc}") from None
    if not isinstance(config, Config):  # pragma: no cover - Config.from_dict's contract
        raise bad("header.json: invalid configuration")
    spec = header["reward"]

    # ---- array names and dtypes
    expected: _ArraySpec = dict(_CORE_ARRAYS)
    if spec.get("kind") == "grid":
        expected.update(_GRID_ARRAYS)
    if has_qstar:
        expected.update(_QSTAR_ARRAYS)
    own = {k: v for k, v in arrays.items() if not k.startswith("expert/")}
    absent = [k for k in expected if k not in own]
    if absent:
        why = " (has_qstar is true)" if any(k.startswith("qstar/") for k in absent) else ""
        raise bad(f"missing array(s) {absent}{why}")
    extra = sorted(set(own) - set(expected))
    if extra:
        raise bad(f"unexpected array(s) {extra}: not part of the learner format")
    problems = [
        p
        for name, (integer, _) in expected.items()
        if (p := _dtype_problem(name, own[name], integer))
    ]
    if problems:
        raise bad("wrong dtype: " + "; ".join(problems))

    # ---- reward (its grid's size is checked by RewardSpec)
    grid = None
    if "reward/grid" in expected:
        g = own["reward/grid"]
        if g.ndim != 1:
            raise bad(f"inconsistent shapes: array 'reward/grid' is {g.shape}, expected (G,)")
        grid = g.astype(np.float64)
    reward = RewardSpec.from_dict(spec, grid)

    # ---- shapes
    sizes = {"n": episode, "G": reward.grid_shape[0] * reward.grid_shape[1]}
    _check_shapes(own, expected, sizes)
    a = {
        name: _as_int64(name, own[name]) if integer else own[name].astype(np.float64)
        for name, (integer, _) in expected.items()
    }

    # ---- the training log
    cols = _checked_log_arrays({c: own[f"log/{c}"] for c in _LOG_COLUMNS}, prefix="log/")
    max_steps = config.world.max_steps
    n_actions = cols["n_actions"]
    if n_actions.size and n_actions.max() > max_steps:
        raise bad(
            f"invalid training log: column log/n_actions exceeds world.max_steps = {max_steps}"
        )
    if reward.kind == "imitation" and np.any(np.isnan(cols["return"])):
        raise bad("invalid training log: column log/return must be finite for an imitation reward")

    # ---- the Q-table
    S = a["q/states"].shape[0]
    half = config.world.arena_half_size
    if not np.all(np.isfinite(a["q/states"])):
        raise bad("invalid Q-table: q/states holds non-finite numbers")
    if not np.all(np.abs(a["q/states"]) <= half):
        raise bad(f"invalid Q-table: q/states must lie in the arena [-{half:g}, {half:g}]^2")
    values = a["q/values"]
    if not np.all(np.isfinite(values)):
        raise bad("invalid Q-table: q/values holds non-finite numbers")
    if reward.update == "probabilistic" and not _rows_are_distributions(values):
        raise bad(
            "invalid Q-table: with the probabilistic update every row of q/values must be "
            f"non-negative and sum to 1 (within {_ROW_SUM_TOLERANCE:g})"
        )
    if S and a["q/visits"].min() < 0:
        raise bad("invalid Q-table: q/visits must be >= 0")
    if episode and cols["n_states"][-1] > S:
        raise bad(
            f"invalid training log: column log/n_states reaches {cols['n_states'][-1]}, "
            f"but the Q-table has {S} states"
        )

    # ---- the state-action pairs
    pos, act, eps = a["pairs/positions"], a["pairs/actions"], a["pairs/episodes"]
    if not np.all(np.isfinite(pos)):
        raise bad("invalid pairs: pairs/positions holds non-finite numbers")
    if not np.all(np.abs(pos) <= half):
        raise bad(f"invalid pairs: pairs/positions must lie in the arena [-{half:g}, {half:g}]^2")
    if act.size and (act.min() < 0 or act.max() >= N_ACTIONS):
        raise bad(f"invalid pairs: pairs/actions must lie in 0..{N_ACTIONS - 1}")
    if eps.size and (eps.min() < 0 or eps.max() >= episode):
        raise bad(f"invalid pairs: pairs/episodes must lie in [0, {episode}) (the episode counter)")
    if np.any(np.diff(eps) < 0):
        raise bad("invalid pairs: pairs/episodes must be non-decreasing")
    if not np.array_equal(np.bincount(eps, minlength=episode), n_actions):
        raise bad("invalid pairs: the pairs of each episode must number log/n_actions of it")

    # ---- Q*
    qstar = None
    if has_qstar:
        K = a["qstar/centers"].shape[0]
        first = int(a["qstar/first_episode"])
        labels, counts, edges = a["qstar/labels"], a["qstar/counts"], a["qstar/edges"]
        if K < 1:
            raise bad("invalid Q*: it has no cluster")
        if not 0 <= first <= episode:
            raise bad(f"invalid Q*: qstar/first_episode must lie in [0, {episode}], got {first}")
        if not (
            np.all(np.isfinite(a["qstar/centers"])) and np.all(np.isfinite(a["qstar/mean_actions"]))
        ):
            raise bad("invalid Q*: qstar/centers and qstar/mean_actions must be finite")
        if not np.all(np.abs(a["qstar/centers"]) <= half * (1 + 1e-9)):
            raise bad(f"invalid Q*: qstar/centers must lie in the arena [-{half:g}, {half:g}]^2")
        for name in ("qstar/values", "qstar/transition_matrix"):
            if not _rows_are_distributions(a[name]):
                raise bad(
                    f"invalid Q*: every row of {name} must be non-negative and sum to 1 "
                    f"(within {_ROW_SUM_TOLERANCE:g})"
                )
        if labels.size and (labels.min() < 0 or labels.max() >= K):
            raise bad(f"invalid Q*: qstar/labels must lie in [0, {K})")
        if edges.size and (edges.min() < 0 or edges.max() >= K):
            raise bad(f"invalid Q*: qstar/edges must lie in [0, {K})")
        clustered = int(np.count_nonzero(eps >= first))
        if labels.shape[0] != clustered:
            raise bad(
                f"invalid Q*: qstar/labels has {labels.shape[0]} labels, but episodes {first}.. "
                f"recorded {clustered} pairs"
            )
        if counts.min() < 1 or not np.array_equal(np.bincount(labels, minlength=K), counts):
            raise bad("invalid Q*: qstar/counts must be each cluster's number of labels (>= 1)")
        qstar = QStar(
            centers=a["qstar/centers"],
            mean_actions=a["qstar/mean_actions"],
            values=a["qstar/values"],
            counts=counts,
            transition_matrix=a["qstar/transition_matrix"],
            labels=labels,
            edges=edges,
            first_episode=first,
        )
    return {
        "config": config,
        "reward": reward,
        "episode": episode,
        "seed": seed,
        "rng": rng,
        "q/states": a["q/states"],
        "q/values": values,
        "q/visits": a["q/visits"],
        "log": cols,
        "pairs/positions": pos,
        "pairs/actions": act.astype(np.int8),
        "pairs/episodes": eps,
        "qstar": qstar,
    }


def train_learner(
    expert: ExpertDBN,
    config: Config | None = None,
    seed: SeedLike = None,
    *,
    episodes: int = 4000,
    progress_bar: bool = False,
    callback: Any = None,
) -> OILLearner:
    """Build an :class:`OILLearner` and train it for ``episodes`` episodes.

    >>> import dbnoil
    >>> from dbnoil.learner import train_learner
    >>> expert = dbnoil.ExpertDBN.load("models/expert_default.npz")  # doctest: +SKIP
    >>> learner = train_learner(expert, seed=0, episodes=200)  # doctest: +SKIP
    """
    return OILLearner(expert, config, seed).learn(
        episodes, progress_bar=progress_bar, callback=callback
    )
