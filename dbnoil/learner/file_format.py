"""The learner's file format: ``format = "dbnoil-learner"``, ``format_version = 3``.

:meth:`~dbnoil.learner.oil.OILLearner.save` writes the container of :mod:`dbnoil._core.persistence`
(a zip of ``header.json`` and ``.npy`` members, each with its SHA-256 digest in the
header's ``arrays`` table; nothing pickled) and :meth:`~dbnoil.learner.oil.OILLearner.load`
reads it. The same seed and training give byte-identical files: nothing in them
depends on the clock (wall times stay in the in-memory :class:`~dbnoil.learner.training_log.TrainingLog`).
Header keys besides the container's (no other key is allowed):

``expert`` (object)
    The embedded expert's header keys, exactly those of a ``dbnoil-expert`` file
    (:func:`~dbnoil._core.persistence.expert_payload`); its arrays are the ``expert/*``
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

Arrays (``d = world.dim`` and ``A = 3^d - 1`` actions, ``S`` Q-table states, ``N``
recorded state-action pairs, ``n`` episodes,
``G = grid_shape[0] * grid_shape[1]``, ``K`` Q* clusters, ``L`` clustered pairs,
``E`` Q* edges). "int" arrays may have any integer dtype and "float" arrays any
floating dtype (this dbnoil writes the dtype in brackets); booleans are refused
for both. No array outside this table is allowed.

===========================  ============  ========  ==============================================
name                         dtype         shape     content
===========================  ============  ========  ==============================================
``expert/*``                 as an expert  as one    the embedded expert's arrays
``q/states``                 float (f8)    (S, d)    the recorded states ``s+``, in the arena
                                                     (``world.half_sizes`` around the centre)
``q/values``                 float (f8)    (S, A)    finite; with the probabilistic update >= 0
                                                     and every row sums to 1 (within 1e-9)
``q/visits``                 int (i8)      (S,)      >= 0
``pairs/positions``          float (f8)    (N, d)    in the arena (``world``)
``pairs/actions``            int (i1)      (N,)      in ``0..7``
``pairs/episodes``           int (i8)      (N,)      non-decreasing in ``[0, n)``; episode ``e``
                                                     has ``log/n_actions[e]`` pairs
``pairs/clusters``           int (i8)      (N,)      the expert's cluster activated for the
                                                     pair, in ``[0, M)``
``log/episode``              int (i8)      (n,)      ``0, 1, ..., n - 1``
``log/outcome``              int (i1)      (n,)      in ``1..4`` (:data:`OUTCOME_NAMES`)
``log/n_actions``            int (i8)      (n,)      in ``[0, world.max_steps]``
``log/p_dot``, ``p_ddot``,   float (f8)    (n,)      in ``[0, 1]``; NaN only where
``log/r_hat``                                        ``n_actions == 0``
``log/return``               float (f8)    (n,)      the episode's sum of rewards, finite (NaN
                                                     is tolerated for non-imitation rewards,
                                                     which earlier releases did not log)
``log/epsilon``              float (f8)    (n,)      in ``[0, 1]``
``log/n_states``             int (i8)      (n,)      >= 1, non-decreasing, at most ``S``
``log/final_distance``       float (f8)    (n,)      finite, >= 0
``reward/grid``              float (f8)    (G,)      finite; present exactly for a ``"grid"`` reward
``qstar/centers``            float (f8)    (K, d)    in the arena, ``K >= 1``
``qstar/mean_actions``       float (f8)    (K, d)    finite
``qstar/values``             float (f8)    (K, A)    >= 0, rows sum to 1
``qstar/counts``             int (i8)      (K,)      the number of labels of each cluster (>= 1)
``qstar/transition_matrix``  float (f8)    (K, K)    >= 0, rows sum to 1
``qstar/labels``             int (i8)      (L,)      in ``[0, K)``; ``L`` = pairs of episodes
                                                     ``first_episode ..``
``qstar/edges``              int (i8)      (E, 2)    in ``[0, K)``
``qstar/first_episode``      int (i8)      ()        in ``[0, n]``
===========================  ============  ========  ==============================================

Every departure from this raises :class:`~dbnoil.errors.ModelFormatError` naming
the file and the problem. Versioning follows :mod:`dbnoil._core.persistence`: a change
to what a learner file holds gives ``"dbnoil-learner"`` a new ``format_version``
with a migration from the previous one; readers refuse versions newer than theirs.

Version 1 (dbnoil 0.1) also stored ``log/wall_time`` and no ``pairs/clusters``; its
migration drops the times and finds each pair's cluster by position (eq. (5)), which
is what the episode loop activated with ``learner.activation = "position"``. A
version 1 file with ``activation = "generalized_state"`` cannot be migrated (the
velocities of its pairs were not stored) and is refused with a clear error. Version 3
adds the container's ``header_sha256`` (the digest of ``header.json``: an edited config,
reward or counter is refused) to the layout of version 2, which is still read.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from dbnoil._core.persistence import (
    RESERVED_KEYS,
    format_error,
    read_container,
    register_format,
    same_layout,
    write_container,
)
from dbnoil._core.validation import as_int64, dtype_problem
from dbnoil.config import Config
from dbnoil.errors import ConfigError, DbnoilError, ModelFormatError
from dbnoil.expert.dbn import expert_from_payload
from dbnoil.expert.file_format import expert_payload
from dbnoil.expert.inference import nearest_cluster
from dbnoil.learner.qstar import QStar
from dbnoil.learner.qtable import QTable
from dbnoil.learner.rewards import RewardSpec
from dbnoil.learner.state import LearnerState, Pairs, empty_pairs, initial_q_value
from dbnoil.learner.training_log import (
    LOG_INT_COLUMNS,
    STORED_COLUMNS,
    TrainingLog,
    checked_log_arrays,
)

__all__ = ["LEARNER_FORMAT", "LEARNER_FORMAT_VERSION", "load_learner", "save_learner"]

LEARNER_FORMAT = "dbnoil-learner"
LEARNER_FORMAT_VERSION = 3

_LEARNER_HEADER_KEYS = ("expert", "config", "reward", "episode", "seed", "rng_state", "has_qstar")

#: name -> (integer dtype?, shape: ints or size symbols) of the learner's own arrays
_ArraySpec = dict[str, tuple[bool, tuple[int | str, ...]]]
_CORE_ARRAYS: _ArraySpec = {
    "q/states": (False, ("S", "d")),
    "q/values": (False, ("S", "A")),
    "q/visits": (True, ("S",)),
    "pairs/positions": (False, ("N", "d")),
    "pairs/actions": (True, ("N",)),
    "pairs/episodes": (True, ("N",)),
    "pairs/clusters": (True, ("N",)),
    **{f"log/{c}": (c in LOG_INT_COLUMNS, ("n",)) for c in STORED_COLUMNS},
}
_GRID_ARRAYS: _ArraySpec = {"reward/grid": (False, ("G",))}
_QSTAR_ARRAYS: _ArraySpec = {
    "qstar/centers": (False, ("K", "d")),
    "qstar/mean_actions": (False, ("K", "d")),
    "qstar/values": (False, ("K", "A")),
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
    "d": "world.dim",
    "A": "3^d - 1 actions",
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
    def bad(what: str) -> ModelFormatError:
        return ModelFormatError(what)

    # ---- header
    missing = [k for k in _LEARNER_HEADER_KEYS if k not in header]
    if missing:
        raise bad(f"header.json lacks {missing}")
    unknown = sorted(set(header) - set(_LEARNER_HEADER_KEYS) - set(RESERVED_KEYS))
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
        if (p := dtype_problem(name, own[name], integer))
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
    d = config.world.dim
    n_dirs = 3**d - 1
    sizes = {
        "n": episode,
        "G": reward.grid_shape[0] * reward.grid_shape[1],
        "d": d,
        "A": n_dirs,
    }
    _check_shapes(own, expected, sizes)
    a = {
        name: as_int64(name, own[name]) if integer else own[name].astype(np.float64)
        for name, (integer, _) in expected.items()
    }

    # ---- the training log
    cols = checked_log_arrays({c: own[f"log/{c}"] for c in STORED_COLUMNS}, prefix="log/")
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
    half = config.world.half_sizes
    center = np.asarray(config.world.arena_center, dtype=float)
    within = f"{half[0]:g}" if config.world.is_cube else str([float(h) for h in half])
    arena = f"the arena (within {within} of {center.tolist()} on every axis)"
    if not np.all(np.isfinite(a["q/states"])):
        raise bad("invalid Q-table: q/states holds non-finite numbers")
    if not np.all(np.abs(a["q/states"] - center) <= half):
        raise bad(f"invalid Q-table: q/states must lie in {arena}")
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
    if not np.all(np.abs(pos - center) <= half):
        raise bad(f"invalid pairs: pairs/positions must lie in {arena}")
    if act.size and (act.min() < 0 or act.max() >= n_dirs):
        raise bad(f"invalid pairs: pairs/actions must lie in 0..{n_dirs - 1}")
    if eps.size and (eps.min() < 0 or eps.max() >= episode):
        raise bad(f"invalid pairs: pairs/episodes must lie in [0, {episode}) (the episode counter)")
    if np.any(np.diff(eps) < 0):
        raise bad("invalid pairs: pairs/episodes must be non-decreasing")
    if not np.array_equal(np.bincount(eps, minlength=episode), n_actions):
        raise bad("invalid pairs: the pairs of each episode must number log/n_actions of it")
    clusters = a["pairs/clusters"]
    n_clusters = int(header["expert"].get("n_clusters", 0)) if isinstance(
        header["expert"].get("n_clusters"), int
    ) else 0
    if clusters.size and (clusters.min() < 0 or clusters.max() >= n_clusters):
        raise bad(f"invalid pairs: pairs/clusters must lie in [0, {n_clusters}) (the expert's)")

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
        if not np.all(np.abs(a["qstar/centers"] - center) <= half * (1 + 1e-9)):
            raise bad(f"invalid Q*: qstar/centers must lie in {arena}")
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
        "pairs/clusters": clusters,
        "qstar": qstar,
    }


def save_learner(state: LearnerState, path: str | os.PathLike[str]) -> None:
    """Write a learner's state (:meth:`OILLearner.state <dbnoil.learner.oil.OILLearner.state>`)
    to ``path`` in this format, atomically."""
    eh, ea = expert_payload(state.expert, path)
    arrays: dict[str, np.ndarray] = {f"expert/{k}": v for k, v in ea.items()}
    for k, v in state.table.arrays().items():
        arrays[f"q/{k}"] = v
    pairs = state.pairs
    arrays["pairs/positions"] = pairs.positions
    arrays["pairs/actions"] = pairs.actions.astype(np.int8)
    arrays["pairs/episodes"] = pairs.episodes.astype(np.int64)
    arrays["pairs/clusters"] = pairs.clusters.astype(np.int64)
    for k, v in state.log.to_arrays(timing=False).items():
        arrays[f"log/{k}"] = v
    if state.reward.kind == "grid":
        arrays["reward/grid"] = np.asarray(state.reward.grid, dtype=np.float64)
    if state.qstar is not None:
        for k, v in state.qstar.arrays().items():
            arrays[f"qstar/{k}"] = np.asarray(v)
    header = {
        "expert": eh,
        "config": state.config.to_dict(),
        "reward": state.reward.to_dict(),
        "episode": int(state.episode),
        "seed": state.seed,
        "rng_state": state.rng.bit_generator.state,
        "has_qstar": state.qstar is not None,
    }
    write_container(path, "learner", header, arrays)


def load_learner(path: str | os.PathLike[str]) -> LearnerState:
    """Read a learner file (see the module docstring) as a :class:`LearnerState`
    (:meth:`OILLearner.load <dbnoil.learner.oil.OILLearner.load>` builds the learner from
    it); every problem raises :class:`~dbnoil.errors.ModelFormatError` naming ``path``."""
    header, arrays = read_container(path, "learner")
    try:
        parts = _parse_learner_file(header, arrays)
    except ModelFormatError as exc:
        raise format_error(path, str(exc)) from None
    ea = {k[len("expert/") :]: v for k, v in arrays.items() if k.startswith("expert/")}
    expert = expert_from_payload(path, header["expert"], ea)
    config: Config = parts["config"]
    reward: RewardSpec = parts["reward"]
    try:
        table = QTable.from_arrays(
            config.learner.rho,
            config.world.half_sizes,
            initial_q_value(reward, 3**config.world.dim - 1),
            parts["q/states"],
            parts["q/values"],
            parts["q/visits"],
            center=config.world.arena_center,
        )
        log = TrainingLog.from_arrays(parts["log"])
    except (ModelFormatError, ConfigError) as exc:
        raise format_error(path, str(exc)) from None
    pairs = (
        Pairs(
            parts["pairs/positions"],
            parts["pairs/actions"],
            parts["pairs/episodes"],
            parts["pairs/clusters"],
        )
        if parts["pairs/positions"].shape[0]
        else empty_pairs(config.world.dim)
    )
    return LearnerState(
        expert=expert,
        config=config,
        reward=reward,
        episode=parts["episode"],
        seed=parts["seed"],
        rng=parts["rng"],
        table=table,
        log=log,
        pairs=pairs,
        qstar=parts["qstar"],
    )


def _migrate_v1(
    header: dict[str, Any], arrays: dict[str, np.ndarray]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Version 1 -> 2: drop ``log/wall_time``, add ``pairs/clusters`` (see the module doc)."""
    arrays = {k: v for k, v in arrays.items() if k != "log/wall_time"}
    config = header.get("config")
    learner_cfg = config.get("learner", {}) if isinstance(config, dict) else {}
    if isinstance(learner_cfg, dict) and learner_cfg.get("activation") == "generalized_state":
        raise ModelFormatError(
            "format version 1 with learner.activation = 'generalized_state' cannot be "
            "migrated (its pairs' velocities were not stored); train the learner again"
        )
    pos = arrays.get("pairs/positions")
    means = arrays.get("expert/emission/means")
    if not isinstance(pos, np.ndarray) or not isinstance(means, np.ndarray):
        raise ModelFormatError("format version 1 lacks pairs/positions or the expert's means")
    if pos.ndim != 2 or means.ndim != 2 or pos.shape[1] * 2 != means.shape[1]:
        raise ModelFormatError("format version 1: inconsistent pairs/positions and expert means")
    if pos.shape[0]:
        clusters = np.atleast_1d(nearest_cluster(means.astype(float), pos.astype(float)))
    else:
        clusters = np.zeros(0)
    arrays["pairs/clusters"] = clusters.astype(np.int64)
    return header, arrays


register_format(
    "learner", LEARNER_FORMAT_VERSION, {1: _migrate_v1, 2: same_layout}, header_digest_since=3
)
