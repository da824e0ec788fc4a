"""One episode of the online phase (Section II-B): the typed kernel boundary and its reference.

An episode is a pure function of typed bundles (``NamedTuple`` s, as dynamax passes its
parameters) that writes per-step arrays::

    outcome, n = run_episode(world, costs, table, learning, reward, draws, out)

* :class:`WorldParams` -- the goal, arena, time limit, ``dt`` and the action directions;
* :class:`CostTables` -- the expert's answers to the cost queries (eqs. (4)-(7)), from
  :class:`~dbnoil.learner.imitation_cost.CostModel`;
* :class:`TableArrays` -- the Q-table of eq. (9) and its grid index
  (:meth:`dbnoil.learner.qtable.QTable.arrays_view`), updated in place;
* :class:`LearningParams` -- epsilon (eq. (8)), ``eta`` and ``gamma`` (eq. (11)), the policy's
  cost column and the update rule;
* :class:`RewardParams` -- what rewards the learner (:class:`~dbnoil.learner.rewards.RewardSpec`);
* :class:`Draws` -- the episode's random numbers, drawn beforehand;
* :class:`EpisodeBuffers` -- the outputs: positions, actions, costs, rewards, Q-table
  states and activated clusters of every step.

The bundles are defined in :mod:`dbnoil._kernels.params` (below every module that
fills them). ``method="fast"`` runs the compiled loop of :mod:`dbnoil._kernels.episode`;
``method="reference"`` runs :func:`reference_episode`, the same steps written plainly
with the readable update of :func:`dbnoil.learner.qtable.probabilistic_update` (eq. (11)). The
tests check that both give the same bits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal, NamedTuple

import numpy as np

from dbnoil._kernels.params import (
    CostTables,
    Draws,
    EpisodeBuffers,
    LearningParams,
    RewardParams,
    TableArrays,
    WorldParams,
)
from dbnoil.errors import ConfigError
from dbnoil.learner.imitation_cost import chi2_cdf
from dbnoil.learner.qtable import probabilistic_update, q_learning_update
from dbnoil.learner.rewards import step_reward
from dbnoil.world.actions import (
    COLLISION,
    LOST,
    OUTCOME_NAMES,
    OUTSIDE,
    RUNNING,
    SUCCESS,
    classify_code,
    goal_distance,
)
from dbnoil.world.arena import PlaneShell

__all__ = [
    "CostTables",
    "Draws",
    "EpisodeBatch",
    "EpisodeBuffers",
    "LearningParams",
    "RewardParams",
    "TableArrays",
    "WorldParams",
    "batch_records",
    "batch_summaries",
    "draw",
    "feature_order_sums",
    "fill_batch",
    "fill_batch_on_shell",
    "new_batch",
    "new_buffers",
    "reference_episode",
    "reference_step_costs",
    "run_episode",
    "run_episodes",
]

Method = Literal["fast", "reference"]

#: The kernel's ``SAFE_SQUARE``: below it, distances are compared unsquared.
_SAFE_SQUARE = 1e-280


def draw(rng: np.random.Generator, max_steps: int, n_actions: int) -> Draws:
    """The episode's random numbers, in the order the learner has always drawn them."""
    u_eps = rng.random(max_steps)
    rand_act = rng.integers(0, n_actions, max_steps).astype(np.int64)
    u_tie = rng.random(max_steps)
    return Draws(u_eps, rand_act, u_tie)


def new_buffers(start: np.ndarray, max_steps: int) -> EpisodeBuffers:
    """Empty output buffers for an episode from ``start`` (``d`` coordinates)."""
    start = np.asarray(start, dtype=float).ravel()
    positions = np.empty((max_steps + 1, start.shape[0]))
    positions[0] = start
    return EpisodeBuffers(
        positions=positions,
        actions=np.empty(max_steps, dtype=np.int64),
        costs=np.empty((max_steps, 3)),
        rewards=np.empty(max_steps),
        states=np.empty(max_steps, dtype=np.int64),
        clusters=np.empty(max_steps, dtype=np.int64),
        best_costs=np.full(max_steps, np.nan),
        chose_best=np.zeros(max_steps, dtype=np.bool_),
    )


def run_episode(
    world: WorldParams,
    costs: CostTables,
    table: TableArrays,
    learning: LearningParams,
    reward: RewardParams,
    draws: Draws,
    out: EpisodeBuffers,
    *,
    method: Method = "fast",
) -> tuple[int, int]:
    """Run one episode; returns ``(outcome code, number of actions)`` (see the module doc)."""
    if method == "fast":
        from dbnoil._kernels import episode as K

        outcome, n = K.run_episode(world, costs, table, learning, reward, draws, out)
        return int(outcome), int(n)
    if method == "reference":
        return reference_episode(world, costs, table, learning, reward, draws, out)
    raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")


class EpisodeBatch(NamedTuple):
    """Several episodes' inputs and outputs, stacked (:func:`run_episodes`).

    ``epsilons (B,)``; ``draws``: a :class:`Draws` of ``(B, T)`` arrays; ``out``: an
    :class:`EpisodeBuffers` of ``(B, T + 1, d)`` positions (row ``[i, 0]``: episode ``i``'s
    start) and ``(B, T[, 3])`` per-step arrays; ``outcomes``, ``counts`` (actions),
    ``n_states`` (the table's columns after each episode) and ``final`` (the distance of
    each episode's last position to the nearest goal), ``(B,)`` each.
    """

    epsilons: np.ndarray
    draws: Draws
    out: EpisodeBuffers
    outcomes: np.ndarray
    counts: np.ndarray
    n_states: np.ndarray
    final: np.ndarray


def new_batch(n: int, max_steps: int, dim: int) -> EpisodeBatch:
    """An empty batch of ``n`` episodes (the caller fills the starts, epsilons and draws)."""
    T = max_steps
    return EpisodeBatch(
        epsilons=np.empty(n),
        draws=Draws(np.empty((n, T)), np.empty((n, T), dtype=np.int64), np.empty((n, T))),
        out=EpisodeBuffers(
            positions=np.empty((n, T + 1, dim)),
            actions=np.empty((n, T), dtype=np.int64),
            costs=np.empty((n, T, 3)),
            rewards=np.empty((n, T)),
            states=np.empty((n, T), dtype=np.int64),
            clusters=np.empty((n, T), dtype=np.int64),
            best_costs=np.full((n, T), np.nan),
            chose_best=np.zeros((n, T), dtype=np.bool_),
        ),
        outcomes=np.empty(n, dtype=np.int64),
        counts=np.empty(n, dtype=np.int64),
        n_states=np.empty(n, dtype=np.int64),
        final=np.empty(n),
    )


def fill_batch(
    batch: EpisodeBatch,
    rng: np.random.Generator,
    n_actions: int,
    start: Callable[[int], np.ndarray],
    epsilon: Callable[[int], float],
) -> None:
    """Row ``i`` of ``batch``: the start ``start(i)``, then ``epsilon(i)`` and the episode's
    draws (:func:`draw`), row after row: the order in which one episode at a time draws."""
    T = batch.draws.u_eps.shape[1]
    u_eps, rand_act, u_tie = batch.draws
    for i in range(batch.epsilons.shape[0]):
        batch.out.positions[i, 0] = start(i)
        batch.epsilons[i] = epsilon(i)
        u_eps[i], rand_act[i], u_tie[i] = draw(rng, T, n_actions)


def fill_batch_on_shell(
    batch: EpisodeBatch,
    rng: np.random.Generator,
    n_actions: int,
    shell: PlaneShell,
    epsilon: Callable[[int], float],
) -> int:
    """:func:`fill_batch` with ``start(i)`` one start of
    :class:`~dbnoil.world.arena.StartSampler` on the plane's start shell, in one compiled
    call: the same draws in the same order, the same bits (``shell`` is
    :meth:`StartSampler.plane_shell() <dbnoil.world.arena.StartSampler.plane_shell>`).

    Returns -1, or the first row whose start could not be placed (the caller raises
    :meth:`~dbnoil.world.arena.StartSampler.placement_error`).
    """
    from dbnoil._kernels import batch as KB

    for i in range(batch.epsilons.shape[0]):
        batch.epsilons[i] = epsilon(i)
    u_eps, rand_act, u_tie = batch.draws
    return int(
        KB.draw_shell_batch(
            rng,
            batch.out.positions[:, 0],
            u_eps,
            rand_act,
            u_tie,
            int(n_actions),
            shell.params,
            shell.goals,
            float(shell.goal_r2),
            shell.obstacles,
        )
    )


def batch_summaries(
    batch: EpisodeBatch, *, method: Method = "fast"
) -> tuple[np.ndarray, np.ndarray]:
    """Each episode's mean costs ``(B, 3)`` (NaN for an episode without actions) and return
    ``(B,)`` (the sum of its rewards), as the training log records them: ``"fast"`` in one
    compiled call, ``"reference"`` with ``costs[i, :n].mean(axis=0)`` and ``np.sum`` per
    episode (the same bits)."""
    b = batch.counts.shape[0]
    means, returns = np.empty((b, 3)), np.empty(b)
    out = batch.out
    if method == "fast":
        from dbnoil._kernels import batch as KB

        KB.episode_summaries(out.costs, out.rewards, batch.counts, means, returns)
        return means, returns
    if method != "reference":
        raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")
    for i, n in enumerate(batch.counts.tolist()):
        means[i] = out.costs[i, :n].mean(axis=0) if n else np.nan
        returns[i] = np.sum(out.rewards[i, :n])
    return means, returns


def batch_records(
    batch: EpisodeBatch, first_episode: int, wall_time: float, *, method: Method = "fast"
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], dict[str, list]]:
    """What a learner records of a finished batch (episodes ``first_episode, ...``): its
    state-action pairs ``(positions, actions as int8, episodes, clusters)``, every step of
    every episode in order, and its training log's rows as columns
    (:class:`~dbnoil.learner.training_log.TrainingLog`; ``wall_time`` per episode)."""
    out, counts = batch.out, batch.counts
    b, T = counts.shape[0], out.actions.shape[1]
    taken = np.arange(T) < counts[:, None]  # each episode's steps, in order
    episodes = first_episode + np.arange(b, dtype=np.int64)
    pairs = (
        out.positions[:, :T][taken],
        out.actions[taken].astype(np.int8),
        np.repeat(episodes, counts),
        out.clusters[taken],
    )
    means, returns = batch_summaries(batch, method=method)
    columns = {
        "episode": episodes.tolist(),
        "outcome": [OUTCOME_NAMES[o] for o in batch.outcomes.tolist()],
        "n_actions": counts.tolist(),
        "p_dot": means[:, 0].tolist(),
        "p_ddot": means[:, 1].tolist(),
        "r_hat": means[:, 2].tolist(),
        "return": returns.tolist(),
        "epsilon": batch.epsilons.tolist(),
        "n_states": batch.n_states.tolist(),
        "final_distance": batch.final.tolist(),
        "wall_time": [wall_time] * b,
    }
    return pairs, columns


def run_episodes(
    world: WorldParams,
    costs: CostTables,
    table: TableArrays,
    learning: LearningParams,
    reward: RewardParams,
    batch: EpisodeBatch,
    *,
    method: Method = "fast",
) -> None:
    """Run a batch's episodes one after the other on one table, each as :func:`run_episode`
    runs it (``learning`` with episode ``i``'s ``batch.epsilons[i]``); fills ``batch``.

    The table must have room for every state the batch may add (``B * (T + 1)``). The
    same bits as one :func:`run_episode` call per episode: ``"fast"`` is one compiled
    call for the whole batch, ``"reference"`` the loop over the readable episode.
    """
    if method == "fast":
        from dbnoil._kernels import batch as KB

        KB.run_episodes(
            world,
            costs,
            table,
            learning,
            reward,
            batch.epsilons,
            batch.draws,
            batch.out,
            batch.outcomes,
            batch.counts,
            batch.n_states,
            batch.final,
        )
        return
    if method != "reference":
        raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")
    for i in range(batch.epsilons.shape[0]):
        lp = learning._replace(epsilon=float(batch.epsilons[i]))
        d = Draws(*(a[i] for a in batch.draws))
        buf = EpisodeBuffers(*(a[i] for a in batch.out))
        o, n = reference_episode(world, costs, table, lp, reward, d, buf)
        batch.outcomes[i], batch.counts[i] = o, n
        batch.n_states[i] = int(table.n[0])
        batch.final[i] = goal_distance(world, batch.out.positions[i, n])


# ----------------------------------------------------------------- the reference
def _table_cell(table: TableArrays, x: np.ndarray) -> int:
    idx = 0
    for i in range(x.shape[0]):
        c = min(max(math.floor((x[i] - table.origin[i]) / table.cell), 0), int(table.shape[i]) - 1)
        idx = idx * int(table.shape[i]) + c
    return idx


def _distances(table: TableArrays, x: np.ndarray) -> np.ndarray:
    """Distances to the recorded states as the kernel measures them: squared, or
    unsquared (scaled, so nothing underflows) when ``rho^2`` underflows."""
    n = int(table.n[0])
    diff = table.states[:n] - x
    if table.rho2 >= _SAFE_SQUARE:
        out = np.zeros(n)
        for i in range(x.shape[0]):  # the kernel's order of additions
            out = out + diff[:, i] * diff[:, i]
        return out
    m = np.abs(diff).max(axis=1) if n else np.zeros(0)
    safe = np.where(m > 0, m, 1.0)
    acc = np.zeros(n)
    for i in range(x.shape[0]):
        t = diff[:, i] / safe
        acc = acc + t * t
    return np.where(m > 0, m * np.sqrt(acc), 0.0)


def _nearest_state(table: TableArrays, x: np.ndarray) -> tuple[int, float]:
    """The exact nearest recorded state (ties: lowest index), ``(-1, inf)`` when empty."""
    d = _distances(table, x)
    if d.size == 0:
        return -1, math.inf
    k = int(np.argmin(d))
    return k, float(d[k])


def _lookup_or_add(table: TableArrays, x: np.ndarray) -> int:
    """eq. (9)'s growth rule, see :meth:`dbnoil.learner.qtable.QTable.lookup_or_add`."""
    k, dk = _nearest_state(table, x)
    limit = table.rho if table.rho2 < _SAFE_SQUARE else table.rho2
    if k >= 0 and dk <= limit:
        return k
    n = int(table.n[0])
    table.states[n] = x
    table.values[n] = table.init_value
    c = _table_cell(table, x)
    table.next[n] = table.head[c]
    table.head[c] = n
    table.n[0] = n + 1
    return n


def _abnormality(d2: float, scale: float, dof: int, kind: int) -> float:
    """:func:`dbnoil.learner.imitation_cost.abnormality` of a squared distance, one value."""
    y = 0.5 * d2 / (scale * scale)
    if kind == 1 or dof == 2:
        return -math.expm1(-y)
    return float(chi2_cdf(2.0 * y, dof))


def _maha2(icl: np.ndarray, dx: np.ndarray) -> float:
    y = np.zeros(icl.shape[0])
    for j in range(icl.shape[1]):  # the kernel's order of additions
        y = y + icl[:, j] * dx[j]
    s = 0.0
    for v in y:
        s += v * v
    return s


def _greedy(q: np.ndarray, u: float) -> int:
    """eq. (8): the best action, ties broken uniformly by ``u``."""
    best = np.flatnonzero(q == q.max())
    return int(best[min(int(u * best.size), best.size - 1)])


def reference_episode(
    world: WorldParams,
    costs: CostTables,
    table: TableArrays,
    learning: LearningParams,
    reward: RewardParams,
    draws: Draws,
    out: EpisodeBuffers,
) -> tuple[int, int]:
    """:func:`run_episode` written plainly in numpy (the compiled loop's reference).

    Per step ``t`` with generalized state ``x~_t = [x_t, v_{t-1}]``:

    1. ``m = argmin_m ||x_t - xi_m||^2`` (eq. (5)) and ``Psi = ||xidot_m||``;
    2. ``a_t`` epsilon-greedy on ``Q(s_t, .)`` (eq. (8)), ``v_t = Psi A[a_t] + c`` with
       ``c`` the world's current (zero but in a drifting world), ``x_{t+1} = x_t + dt v_t``
       (II-B.2);
    3. ``P_dot = f(d_M(g_a(m), v_t))`` (eq. (4)), ``P_ddot = f(d_M(g_s(m), x_{t+1}))``
       with ``g_s`` the position block of ``N(A x~_t + c_m, Sigma_m)`` (eq. (6)),
       ``R_hat = (P_dot + P_ddot) / 2`` (eq. (7));
    4. the reward (:func:`dbnoil.learner.rewards.step_reward`) and, when learning,
       the update of ``Q(s_t, a_t)`` by eq. (11) (:func:`dbnoil.learner.qtable.probabilistic_update`)
       or Q-learning, bootstrapping on ``max_a Q(s_{t+1}, a)`` unless the step ended
       the episode in success, outside or collision.
    """
    d = out.positions.shape[1]
    D = costs.dynamics.shape[0]
    gs = np.zeros(D)
    x = out.positions[0].copy()
    gs[:d] = x
    if learning.learn:
        k = _lookup_or_add(table, x)
    else:
        k = _nearest_state(table, x)[0]
    outcome = RUNNING
    t = 0
    while t < world.max_steps:
        m = int(np.argmin(_feature_order_sums(gs, costs.centers)))  # eq. (5)
        if draws.u_eps[t] < learning.epsilon:
            a = int(draws.rand_act[t])
        else:
            a = _greedy(table.values[k], float(draws.u_tie[t]))
        psi = float(costs.speeds[m])
        v = psi * world.directions[a] + world.current  # the action's motion and the current
        new = x + world.dt * v
        pc = _step_costs(costs, gs, m, v, new)
        if learning.diagnostics:
            every = [
                _step_costs(
                    costs, gs, m, psi * u + world.current, x + world.dt * (psi * u + world.current)
                )
                for u in world.directions
            ]
            best = min(c[learning.cost_column] for c in every)
            out.best_costs[t] = best
            out.chose_best[t] = pc[learning.cost_column] <= best
        outcome = classify_code(new, t + 1, world)
        r = step_reward(reward, pc, learning.cost_column, outcome, x, new, world.dt * psi, world)
        if outcome in (RUNNING, LOST):
            if learning.learn:
                k2 = _lookup_or_add(table, new)
            else:
                k2 = _nearest_state(table, new)[0]
        else:
            k2 = k
        if learning.learn:
            terminal = outcome in (SUCCESS, OUTSIDE, COLLISION)
            boot = 0.0 if terminal else float(table.values[k2].max())
            if learning.update == 0:
                table.values[k] = probabilistic_update(
                    table.values[k], a, r, boot, learning.eta, learning.gamma
                )
            else:
                table.values[k] = q_learning_update(
                    table.values[k], a, r, boot, learning.eta, learning.gamma
                )
            table.visits[k] += 1
        out.actions[t] = a
        out.costs[t] = pc
        out.rewards[t] = r
        out.states[t] = k
        out.clusters[t] = m
        out.positions[t + 1] = new
        t += 1
        x = new
        gs[:d] = new
        if D >= 2 * d:
            gs[d : 2 * d] = v
        k = k2
        if outcome != RUNNING:
            break
    return outcome, t


def _step_costs(
    costs: CostTables, gs: np.ndarray, m: int, v: np.ndarray, new: np.ndarray
) -> np.ndarray:
    """``(P_dot, P_ddot, R_hat)`` (eqs. (4), (6), (7)) of action ``v`` from ``gs`` in cluster ``m``."""
    d = v.shape[0]
    p_dot = _abnormality(
        _maha2(costs.action_icholesky[m], v - costs.action_mean[m]), costs.scale, d, costs.kind
    )
    pred = costs.prediction_offset[m, :d].copy()
    for j in range(costs.dynamics.shape[0]):  # the kernel's order of additions
        pred = pred + costs.dynamics[:d, j] * gs[j]
    p_ddot = _abnormality(
        _maha2(costs.prediction_icholesky[m], new - pred), costs.scale, d, costs.kind
    )
    return np.array([p_dot, p_ddot, 0.5 * (p_dot + p_ddot)])


def _feature_order_sums(gs: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """``sum_f (gs_f - c_mf)^2`` per cluster, the squares added in feature order."""
    s = np.zeros(centers.shape[0])
    for f in range(centers.shape[1]):
        t = gs[f] - centers[:, f]
        s = s + t * t
    return s


def feature_order_sums(gs: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """``sum_f (gs_f - c_mf)^2`` per cluster (eq. (5)'s distances), added in feature order as
    the compiled loops add them (for references of other compiled episodes)."""
    return _feature_order_sums(gs, centers)


def reference_step_costs(
    costs: CostTables, gs: np.ndarray, m: int, v: np.ndarray, new: np.ndarray
) -> np.ndarray:
    """``(P_dot, P_ddot, R_hat)`` (eqs. (4), (6), (7)) of the motion ``v`` from ``gs`` in
    cluster ``m`` reaching ``new``, with the compiled loops' order of operations."""
    return _step_costs(costs, gs, m, v, new)
