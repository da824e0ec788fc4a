"""Several training episodes per compiled call (numba).

:func:`run_episodes` runs episode ``i`` of a batch exactly as
:func:`dbnoil._kernels.episode.run_episode` runs one episode, with its own epsilon, its
own draws and its own rows of the stacked buffers, one after the other on the same
Q-table: the same bits as one call per episode, without a Python round trip, a buffer
allocation and a dispatch per episode. The readable version is
:func:`dbnoil.learner.episode.run_episodes` with ``method="reference"``.
"""

from __future__ import annotations

import numba
import numpy as np

from dbnoil._kernels.episode import goal_distance, run_episode
from dbnoil._kernels.params import Draws, EpisodeBuffers, LearningParams


@numba.njit(cache=True, nogil=True)
def run_episodes(
    world, costs, table, learning, reward, epsilons, draws, out, outcomes, counts, n_states, final
):
    """Episode ``i`` from ``out.positions[i, 0]`` with ``epsilons[i]`` and row ``i`` of
    ``draws``; writes row ``i`` of ``out`` and ``outcomes[i]``, ``counts[i]`` (actions),
    ``n_states[i]`` (the table's columns after it) and ``final[i]`` (its last position's
    distance to the nearest goal)."""
    for i in range(epsilons.shape[0]):
        lp = LearningParams(
            epsilons[i],
            learning.eta,
            learning.gamma,
            learning.cost_column,
            learning.update,
            learning.learn,
            learning.diagnostics,
        )
        buf = EpisodeBuffers(
            out.positions[i],
            out.actions[i],
            out.costs[i],
            out.rewards[i],
            out.states[i],
            out.clusters[i],
            out.best_costs[i],
            out.chose_best[i],
        )
        d = Draws(draws.u_eps[i], draws.rand_act[i], draws.u_tie[i])
        o, n = run_episode(world, costs, table, lp, reward, d, buf)
        outcomes[i] = o
        counts[i] = n
        n_states[i] = table.n[0]
        final[i] = goal_distance(world, out.positions[i, n])
    return np.int64(0)


@numba.njit(cache=True)
def draw_shell_batch(
    gen, starts, u_eps, rand_act, u_tie, n_actions, shell, goals, goal_r2, obstacles
):
    """Each episode's start on the plane's start shell, then its draws, episode after
    episode from ``gen``: the draws of ``StartSampler(world)(1, gen)`` and of
    :func:`dbnoil.learner.episode.draw`, in their order and with their floating-point
    operations (``dbnoil.world.arena``'s candidates: ``goal + sqrt(U[r_in^2, r_out^2]) (cos a,
    sin a)``, ``a ~ U[0, 2 pi)``, ``shell.batch`` at a time; the first inside the shrunk
    arena, outside every goal disk (where ``shell.may_reach_goal``) and every obstacle).

    ``shell`` holds ``(r_in^2, r_out^2, goal x, goal y, centre x, centre y, half side x,
    half side y, may reach goal, candidates per draw, most candidates)`` as floats;
    ``obstacles`` is ``(K, 3)``: centre and radius. Returns -1, or the first episode whose
    start could not be placed within the most candidates (its rows are not filled).
    """
    r_in2, r_out2 = shell[0], shell[1]
    g0, g1, c0, c1, b0, b1 = shell[2], shell[3], shell[4], shell[5], shell[6], shell[7]
    may_reach = shell[8] != 0.0
    per_draw, max_tries = int(shell[9]), int(shell[10])
    T = u_eps.shape[1]
    for i in range(u_eps.shape[0]):
        placed = False
        tried = 0
        while not placed and tried < max_tries:
            size = min(per_draw, max_tries - tried)
            tried += size
            radius = np.sqrt(gen.uniform(r_in2, r_out2, size))
            angle = gen.uniform(0.0, 2.0 * np.pi, size)
            for j in range(size):
                r = radius[j]
                x = g0 + r * np.cos(angle[j])
                y = g1 + r * np.sin(angle[j])
                if abs(x - c0) > b0 or abs(y - c1) > b1:
                    continue
                ok = True
                if may_reach:
                    for g in range(goals.shape[0]):
                        dx = x - goals[g, 0]
                        dy = y - goals[g, 1]
                        if not dx * dx + dy * dy > goal_r2:
                            ok = False
                            break
                if ok:
                    for k in range(obstacles.shape[0]):
                        dx = x - obstacles[k, 0]
                        dy = y - obstacles[k, 1]
                        rk = obstacles[k, 2]
                        if not dx * dx + dy * dy > rk * rk:
                            ok = False
                            break
                if ok:
                    starts[i, 0] = x
                    starts[i, 1] = y
                    placed = True
                    break
        if not placed:
            return i
        u_eps[i] = gen.random(T)
        rand_act[i] = gen.integers(0, n_actions, T)
        u_tie[i] = gen.random(T)
    return -1


@numba.njit(cache=True)
def _block_sum(a, lo, n):
    """NumPy's ``pairwise_sum_DOUBLE`` of ``a[lo : lo + n]`` for ``n <= 128``: a plain loop
    below 8, else 8 accumulators added as a tree, then the rest."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@numba.njit(cache=True)
def _pairwise_sum(a, lo, n):
    """NumPy's pairwise summation of ``a[lo : lo + n]``, for the same bits as ``np.sum``:
    blocks of at most 128 (:func:`_block_sum`), a longer range split in halves (the first a
    multiple of 8) and their sums added, left + right. NumPy recurses; this walks the same
    tree with explicit stacks (a cached numba function must not recurse)."""
    if n <= 128:
        return _block_sum(a, lo, n)
    seg_lo = np.empty(256, dtype=np.int64)
    seg_n = np.empty(256, dtype=np.int64)
    seg_open = np.zeros(256, dtype=np.bool_)
    vals = np.empty(128)
    top, nv = 1, 0
    seg_lo[0], seg_n[0] = lo, n
    while top > 0:
        top -= 1
        s_lo, s_n, opened = seg_lo[top], seg_n[top], seg_open[top]
        if s_n <= 128:
            vals[nv] = _block_sum(a, s_lo, s_n)
            nv += 1
        elif opened:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]  # left + right
        else:
            n2 = s_n // 2
            n2 -= n2 % 8
            seg_lo[top], seg_n[top], seg_open[top] = s_lo, s_n, True
            seg_lo[top + 1], seg_n[top + 1], seg_open[top + 1] = s_lo + n2, s_n - n2, False
            seg_lo[top + 2], seg_n[top + 2], seg_open[top + 2] = s_lo, n2, False
            top += 3
    return vals[0]


@numba.njit(cache=True)
def episode_summaries(costs, rewards, counts, means, returns):
    """Row ``i``: ``means[i] = costs[i, :n].mean(axis=0)`` (NaN where ``n = 0``) and
    ``returns[i] = np.sum(rewards[i, :n])`` with ``n = counts[i]``, with NumPy's bits: the
    means summed row after row (an axis-0 reduction), the returns pairwise."""
    for i in range(counts.shape[0]):
        n = counts[i]
        for c in range(costs.shape[2]):
            if n == 0:
                means[i, c] = np.nan
                continue
            s = 0.0
            for t in range(n):
                s += costs[i, t, c]
            means[i, c] = s / n
        returns[i] = 0.0 + _pairwise_sum(rewards[i], 0, n)
    return np.int64(0)
