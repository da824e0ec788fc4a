"""How much memory a training run needs, and how much the machine has.

Every config field has its own upper bound (:mod:`dbnoil.config`), but the memory
of a training run depends on several fields and on the number of episodes
together: ``world.max_steps`` sizes every episode's buffers, ``learner.rho`` and
the arena the Q-table, the episodes times the steps the recorded state-action
pairs behind Q* (eq. (10)) and the training log. :func:`estimate_learner_memory`
adds these up from the layout of :class:`~dbnoil.learner.oil.OILLearner` and its
compiled episode loop, as an upper bound (every episode running to
``max_steps``), and :func:`check_learner_memory` refuses a run whose estimate
exceeds the machine's memory with a :class:`~dbnoil.errors.ConfigError` that
gives both numbers.

What is counted (bytes; ``T = world.max_steps``, ``d = world.dim`` coordinates,
``A = 3^d - 1`` actions, ``E`` the episodes the run reaches, ``P = E * T`` the
pairs in the worst case)

``episode buffers``
    One episode's inputs and outputs: three random streams (``8 T`` each, the
    action stream drawn as int64 and copied once more), positions ``8 d (T + 1)``,
    actions, rewards, states, clusters and best costs ``8 T`` each, the three
    costs ``24 T``, a flag ``T``: ``(97 + 8 d) T + 8 d``.
``Q-table``
    ``8 d + 8 A + 16`` bytes per column (position, action values, visits, the
    grid chain: 96 in the plane), times 3 for the doubling growth (old and new
    arrays coexist while it grows) for the columns and the ``T + 2`` the loop
    reserves before each episode, plus the grid index ``8 prod_i g_i`` with ``g_i``
    its cells along axis ``i`` (:func:`dbnoil.learner.qtable.grid_shape`). The columns
    are at most ``P + 2`` and at most the number of points at pairwise distance
    ``> rho`` in the arena widened by one step: balls of radius ``rho / 2``
    around them are disjoint, so at most ``prod_i (2 L'_i + rho) / (V_d (rho / 2)^d)``
    with ``L'_i`` the half side along axis ``i`` plus a step and ``V_d`` the unit
    ball's volume.
``state-action pairs``
    Position, action, episode and activated cluster of every step, ``8 d + 17``
    bytes a pair (41 in the plane), twice (the lists and their concatenation).
``training log``
    About 400 bytes an episode (a row of 11 Python values, and its arrays).
``Q*``
    The pairs of the last ``learner.qstar_episodes`` episodes as ``2 d`` features
    (``16 d`` bytes a pair), GNG's permutations (``8`` bytes a pair per
    ``gng.passes``) and its ``(n, n)`` edge ages (``8 n^2``,
    ``n = learner.qstar_max_nodes``).
``file``
    Saving builds every array's ``.npy`` bytes and the compressed archive in
    memory: twice the pairs, the Q-table and the log again.
``evaluation``
    ``n_starts`` greedy runs keep their trajectories: ``(8 d + 8) T + 8 d`` bytes each.
``expert``
    When the expert is given: a learner file holds a copy of it, so saving builds
    its arrays' bytes twice more (``.npy`` bytes and the compressed archive).

The machine's memory (:func:`machine_memory_limit`) is the smallest of the
physical memory, the control group's limit (``memory.max``, cgroup v1's
``memory.limit_in_bytes``), the address-space limit ``RLIMIT_AS`` and, when set,
the environment variable ``DBNOIL_MEMORY_LIMIT`` (bytes).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from dbnoil._core.resources import MemoryEstimate, format_bytes, machine_memory_limit
from dbnoil.errors import ConfigError
from dbnoil.learner import qtable

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.config import Config

__all__ = [
    "MemoryEstimate",
    "check_learner_memory",
    "estimate_learner_memory",
    "machine_memory_limit",
]

#: Bytes a Q-table column takes in the plane (position, 8 action values, visits, grid chain).
QTABLE_COLUMN_BYTES = 16 + 64 + 8 + 8
#: Bytes a recorded state-action pair takes in the plane (position, int8 action, int64
#: episode, int64 activated cluster).
PAIR_BYTES = 16 + 1 + 8 + 8
#: Bytes a training-log row takes (11 Python values, then its arrays).
LOG_ROW_BYTES = 400


def _dim(config: Config) -> int:
    return int(getattr(config.world, "dim", 2))


def _qtable_columns(config: Config, pairs: int) -> int:
    w = config.world
    d = _dim(config)
    rho = config.learner.rho
    # the last step may leave the arena
    halves = [float(h) + w.max_speed * w.dt for h in w.half_sizes]
    ball = math.pi ** (d / 2) / math.gamma(d / 2 + 1) * (rho / 2) ** d
    packing = math.prod(2 * h + rho for h in halves) / ball
    return int(min(pairs + 2, math.ceil(packing)))


def _array_bytes(obj: object, depth: int = 4, seen: set[int] | None = None) -> int:
    """Bytes of the numpy arrays reachable from ``obj`` through attributes and containers."""
    import numpy as np

    seen = set() if seen is None else seen
    if id(obj) in seen or depth < 0:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if isinstance(obj, dict):
        items: list[object] = list(obj.values())
    elif isinstance(obj, (list, tuple)):
        items = list(obj)
    elif hasattr(obj, "__dict__") and not isinstance(obj, type):
        items = list(vars(obj).values())
    elif hasattr(obj, "__slots__"):
        items = [getattr(obj, n, None) for n in obj.__slots__]  # type: ignore[attr-defined]
    else:
        return 0
    return sum(_array_bytes(item, depth - 1, seen) for item in items)


def estimate_learner_memory(
    config: Config, episodes: int, *, n_starts: int = 0, expert: object | None = None
) -> MemoryEstimate:
    """An upper estimate of the memory of training an OIL learner for ``episodes`` episodes.

    Parameters
    ----------
    config:
        The learner's configuration.
    episodes:
        The episodes the run will have reached (a resumed run: its target, not
        the episodes still to go).
    n_starts:
        Greedy test runs whose trajectories are kept (:meth:`OILLearner.evaluate`).
    expert:
        The learner's :class:`~dbnoil.expert.dbn.ExpertDBN`, whose copy in a learner file
        is counted when given.

    Returns
    -------
    MemoryEstimate

    Examples
    --------
    >>> from dbnoil.config import Config
    >>> est = estimate_learner_memory(Config(), 4000)
    >>> 10 * 2**20 < est.total < 2**30
    True
    """
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 0:
        try:
            episodes = int(episodes)  # numpy integers
        except (TypeError, ValueError):
            raise ConfigError(
                f"episodes must be a non-negative integer, got {episodes!r}"
            ) from None
        if episodes < 0:
            raise ConfigError(f"episodes must be a non-negative integer, got {episodes!r}")
    w = config.world
    lc = config.learner
    T = w.max_steps
    d = _dim(config)
    n_actions = 3**d - 1
    column_bytes = 8 * d + 8 * n_actions + 16
    pair_bytes = 8 * d + 17
    pairs = episodes * T
    columns = _qtable_columns(config, pairs)
    _, shape = qtable.grid_shape(w.half_sizes, lc.rho)
    # the loop reserves T + 2 free columns before every episode
    table = 3 * column_bytes * max(columns + T + 2, 16) + 8 * math.prod(shape.tolist())
    recent = episodes if lc.qstar_episodes is None else min(lc.qstar_episodes, episodes)
    qpairs = recent * T
    n = lc.qstar_max_nodes
    qstar = qpairs * (16 * d + 8 * config.gng.passes) + 8 * n * n + 32 * d * n
    log = LOG_ROW_BYTES * episodes
    parts = {
        "episode buffers": (97 + 8 * d) * T + 8 * d,
        "Q-table": table,
        "state-action pairs": 2 * pair_bytes * pairs,
        "training log": log,
        "Q*": qstar,
        "file": 2 * (pair_bytes * pairs + column_bytes * columns + 88 * episodes),
        "evaluation": int(n_starts) * ((8 * d + 8) * T + 8 * d),
    }
    if expert is not None:
        parts["expert"] = 2 * _array_bytes(expert)
    return MemoryEstimate(total=int(sum(parts.values())), parts=parts)


def check_learner_memory(
    config: Config,
    episodes: int,
    *,
    n_starts: int = 0,
    expert: object | None = None,
    limit: int | None = None,
) -> MemoryEstimate:
    """Refuse a training run that would not fit in memory; return its estimate otherwise.

    Parameters
    ----------
    config, episodes, n_starts, expert:
        As for :func:`estimate_learner_memory`.
    limit:
        The memory allowed (bytes); default :func:`machine_memory_limit`.

    Raises
    ------
    ConfigError
        The estimate exceeds the limit; the message gives both, and the largest
        items of the estimate.
    """
    est = estimate_learner_memory(config, episodes, n_starts=n_starts, expert=expert)
    if limit is None:
        limit, source = machine_memory_limit()
    else:
        source = "the given limit"
    if est.total > limit:
        raise ConfigError(
            f"training for {episodes:,} episodes of up to world.max_steps = "
            f"{config.world.max_steps:,} steps needs an estimated {est}, more than the "
            f"{format_bytes(limit)} available ({source}); lower world.max_steps, the episodes "
            "or learner.qstar_episodes"
        )
    return est
