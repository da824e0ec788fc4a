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
