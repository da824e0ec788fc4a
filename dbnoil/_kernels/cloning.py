"""Compiled episodes of a cloned policy (behaviour cloning, :mod:`dbnoil.baselines.cloning`).

The same world, step rule and imitation costs as the learner's episode loop
(:mod:`dbnoil._kernels.episode`, whose inlined helpers this module calls): only the
action differs, chosen by the cloned policy from the position instead of by a Q-table.
The readable numpy twin is :func:`dbnoil.baselines.cloning.reference_policy_episode`;
the tests check that both give the same bits.
"""

from __future__ import annotations

import numba
import numpy as np

from dbnoil._kernels.episode import advance, nearest_center, step_costs
from dbnoil._kernels.params import LOST, RUNNING

_JIT = {"cache": True, "nogil": True}
_INLINE = {**_JIT, "inline": "always"}


@numba.njit(**_INLINE)
def knn_action(policy, x: np.ndarray, best_d: np.ndarray, best_i: np.ndarray, votes) -> int:
    """The majority label of the ``k`` demonstrated positions nearest ``x`` (squared
    distances; equal distances: the lower index first); a tie between labels goes to the
    label of the nearest neighbour among them."""
    n = policy.points.shape[0]
    k = min(policy.k, n)
    for r in range(k):
        best_d[r] = np.inf
        best_i[r] = -1
    for j in range(n):
        dd = 0.0
        for i in range(x.shape[0]):
            t = policy.points[j, i] - x[i]
            dd += t * t
        if dd < best_d[k - 1]:
            pos = k - 1
            while pos > 0 and best_d[pos - 1] > dd:
                best_d[pos] = best_d[pos - 1]
                best_i[pos] = best_i[pos - 1]
                pos -= 1
            best_d[pos] = dd
            best_i[pos] = j
    for a in range(votes.shape[0]):
        votes[a] = 0
    top = 0
    for r in range(k):
        lab = policy.labels[best_i[r]]
        votes[lab] += 1
        if votes[lab] > top:
            top = votes[lab]
    for r in range(k):
        lab = policy.labels[best_i[r]]
        if votes[lab] == top:
            return lab
    return 0


@numba.njit(**_INLINE)
def mlp_action(policy, x: np.ndarray, h1: np.ndarray, h2: np.ndarray, logits) -> int:
    """argmax of the ReLU network's logits at ``x / scale`` (per axis; ties: the lowest action);
    every sum accumulates from the bias in input order."""
    for j in range(h1.shape[0]):
        acc = policy.b1[j]
        for i in range(x.shape[0]):
            acc += (x[i] / policy.scale[i]) * policy.w1[i, j]
        h1[j] = acc if acc > 0.0 else 0.0
    for j in range(h2.shape[0]):
        acc = policy.b2[j]
        for i in range(h1.shape[0]):
            acc += h1[i] * policy.w2[i, j]
        h2[j] = acc if acc > 0.0 else 0.0
    best = 0
    for j in range(logits.shape[0]):
        acc = policy.b3[j]
        for i in range(h2.shape[0]):
            acc += h2[i] * policy.w3[i, j]
        logits[j] = acc
        if acc > logits[best]:
            best = j
    return best


@numba.njit(**_JIT)
def run_policy_episode(world, costs, policy, out) -> tuple[int, int]:
    """One greedy episode of a cloned policy from ``out.positions[0]``; returns (outcome,
    number of actions).

    Each step: the activated cluster (eq. (5)) gives the speed ``Psi``; the policy's
    action ``a`` from the position; ``v = Psi * directions[a]``; the step rule and the
    costs ``(P_dot, P_ddot, R_hat)`` of the learner's loop (eqs. (4), (6), (7)). Writes
    ``out.positions[: n + 1]``, ``out.actions``, ``out.costs``, ``out.clusters``.
    """
    d = out.positions.shape[1]
    D = costs.dynamics.shape[0]
    gs = np.zeros(D)
    x = np.zeros(d)
    x1 = np.zeros(d)
    v = np.zeros(d)
    diff = np.zeros(d)
    pc = np.zeros(3)
    k = max(policy.k, 1)
    best_d = np.empty(k)
    best_i = np.empty(k, dtype=np.int64)
    votes = np.zeros(policy.n_actions, dtype=np.int64)
    h = policy.b1.shape[0]
    h1 = np.zeros(h)
    h2 = np.zeros(policy.b2.shape[0])
    logits = np.zeros(policy.n_actions)
    for i in range(d):
        x[i] = out.positions[0, i]
        gs[i] = x[i]
    outcome = RUNNING
    t = 0
    while t < world.max_steps:
        m = nearest_center(costs.centers, gs)
        if policy.kind == 0:
            a = knn_action(policy, x, best_d, best_i, votes)
        else:
            a = mlp_action(policy, x, h1, h2, logits)
        psi = costs.speeds[m]
        for i in range(d):
            v[i] = psi * world.directions[a, i] + world.current[i]
        outcome = advance(world, x, v, t + 1, x1)
        step_costs(costs, gs, m, v, x1, diff, pc)
        out.actions[t] = a
        out.costs[t, 0] = pc[0]
        out.costs[t, 1] = pc[1]
        out.costs[t, 2] = pc[2]
        out.rewards[t] = 0.0
        out.states[t] = -1
        out.clusters[t] = m
        for i in range(d):
            out.positions[t + 1, i] = x1[i]
            x[i] = x1[i]
            gs[i] = x1[i]
            if D >= 2 * d:
                gs[d + i] = v[i]
        t += 1
        if outcome != RUNNING:
            break
    if outcome == RUNNING:  # pragma: no cover - the loop ends at max_steps with LOST
        outcome = LOST
    return outcome, t
