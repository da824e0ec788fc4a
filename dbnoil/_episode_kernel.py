"""Compiled inner loops of the online phase (numba).

Imported only by the functions that run episodes, never by ``import dbnoil`` or
``import dbnoil.learner``. The loops take the typed bundles of
:mod:`dbnoil.episode` (``NamedTuple`` s of arrays and scalars, numba accepts them)
and write per-step arrays, so nothing has to be recomputed after an episode. The
readable numpy version of every step is :func:`dbnoil.episode.run_episode` with
``method="reference"``; the tests check that both give the same bits.

Every compiled kernel of dbnoil follows this convention: a private module
``_<name>_kernel.py`` whose functions are decorated with ``numba.njit(cache=True)``
at import, imported lazily by the public module that uses it, with the readable
reference beside the public function (``method="fast" | "reference"``).

Codes
-----
reward kind: 0 imitation cost (``1 - cost`` of the policy), 1 sparse task reward,
2 decrease of the distance to the goal per unit step, 3 a reward grid (IRL).
cost column (the policy): 0 ``P_dot`` (action), 1 ``P_ddot`` (state), 2 ``R_hat`` (global).
update: 0 probabilistic (eq. 11, then the column renormalised), 1 Q-learning.
abnormality: 0 chi-square CDF with the block's dimension, 1 ``1 - exp(-d^2/2)``
(both the same for 2-D blocks).
outcome: :data:`dbnoil.actions.RUNNING` ... :data:`~dbnoil.actions.OUTSIDE`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from dbnoil.actions import LOST, OUTSIDE, RUNNING, SUCCESS

_JIT = {"cache": True, "nogil": True}

#: Squares above this are far from the subnormal range: comparing them is exact enough.
SAFE_SQUARE = 1e-280


@numba.njit(**_JIT)
def cell_of(x: float, y: float, origin: np.ndarray, cell: float, gx: int, gy: int) -> int:
    """The row-major grid cell ``cx * gy + cy`` of a point, clamped to the grid."""
    cx = math.floor((x - origin[0]) / cell)
    cy = math.floor((y - origin[1]) / cell)
    cx = min(max(cx, 0), gx - 1)
    cy = min(max(cy, 0), gy - 1)
    return cx * gy + cy


@numba.njit(**_JIT)
def nearest_state(table, x: float, y: float) -> tuple[int, float]:
    """Nearest recorded state among the 3x3 grid cells around (x, y): (index, squared distance).

    Exact for any state within ``cell`` of the point; (-1, inf) if those cells are empty.
    When ``rho^2`` underflows (a tiny ``rho``) the distance is returned unsquared
    (:func:`distance_measure`), so that nothing underflows.
    """
    gx, gy, cell, origin = table.gx, table.gy, table.cell, table.origin
    exact = table.rho2 < SAFE_SQUARE
    cx = min(max(math.floor((x - origin[0]) / cell), 0), gx - 1)
    cy = min(max(math.floor((y - origin[1]) / cell), 0), gy - 1)
    best = -1
    best_d = np.inf
    for i in range(max(cx - 1, 0), min(cx + 2, gx)):
        for j in range(max(cy - 1, 0), min(cy + 2, gy)):
            k = table.head[i * gy + j]
            while k >= 0:
                dx = table.states[k, 0] - x
                dy = table.states[k, 1] - y
                d = math.hypot(dx, dy) if exact else dx * dx + dy * dy
                if d < best_d or (d == best_d and k < best):
                    best_d = d
                    best = k
                k = table.next[k]
    return best, best_d


@numba.njit(**_JIT)
def nearest_state_global(table, x: float, y: float) -> tuple[int, float]:
    """Nearest recorded state by a full scan (ties: lowest index)."""
    exact = table.rho2 < SAFE_SQUARE
    best = -1
    best_d = np.inf
    for k in range(table.n[0]):
        dx = table.states[k, 0] - x
        dy = table.states[k, 1] - y
        d = math.hypot(dx, dy) if exact else dx * dx + dy * dy
        if d < best_d:
            best_d = d
            best = k
    return best, best_d


@numba.njit(**_JIT)
def nearest_any(table, x: float, y: float) -> tuple[int, float]:
    """The exact nearest recorded state: the grid answer when it lies within one
    cell (then nothing closer can be outside the 3x3 block), else a full scan."""
    k, d = nearest_state(table, x, y)
    if k < 0 or d > distance_measure(table, table.cell):
        k, d = nearest_state_global(table, x, y)
    return k, d


@numba.njit(**_JIT)
def distance_measure(table, r: float) -> float:
    """How :func:`nearest_state` measures a distance ``r``: squared, or as it is
    when ``rho^2`` underflows."""
    return r if table.rho2 < SAFE_SQUARE else r * r


@numba.njit(**_JIT)
def add_state(table, x: float, y: float) -> int:
    """Append a state with ``init_value`` in every action (the caller guarantees capacity)."""
    n = table.n[0]
    table.states[n, 0] = x
    table.states[n, 1] = y
    for a in range(table.values.shape[1]):
        table.values[n, a] = table.init_value
    c = cell_of(x, y, table.origin, table.cell, table.gx, table.gy)
    table.next[n] = table.head[c]
    table.head[c] = n
    table.n[0] = n + 1
    return n


@numba.njit(**_JIT)
def lookup_or_add(table, x: float, y: float) -> int:
    """Eq. (9)'s growth rule: the nearest state within rho, else a new column."""
    k, d = nearest_state(table, x, y)
    if k >= 0 and d <= distance_measure(table, table.rho):
        return k
    return add_state(table, x, y)


@numba.njit(**_JIT)
def nearest_center(centers: np.ndarray, gs: np.ndarray) -> int:
    """Eq. (5): argmin_m sum_f (gs[f] - centers[m, f])^2, squares added in feature
    order (ties: lowest index)."""
    best = 0
    best_d = np.inf
    F = centers.shape[1]
    for m in range(centers.shape[0]):
        d = 0.0
        for f in range(F):
            t = gs[f] - centers[m, f]
            d += t * t
        if d < best_d:
            best_d = d
            best = m
    return best


@numba.njit(**_JIT)
def maha2(icl: np.ndarray, dx: np.ndarray) -> float:
    """Squared Mahalanobis distance of ``dx`` with an inverse Cholesky factor ``icl``."""
    s = 0.0
    for i in range(icl.shape[0]):
        y = 0.0
        for j in range(icl.shape[1]):
            y += icl[i, j] * dx[j]
        s += y * y
    return s


@numba.njit(**_JIT)
def abnormality(d2: float, scale: float, dof: int, kind: int) -> float:
    """A squared Mahalanobis distance of a ``dof``-dimensional block mapped to [0, 1]
    (:func:`dbnoil.imitation_cost.abnormality`): ``F_chi2(dof)((d / scale)^2)`` or
    ``1 - exp(-(d / scale)^2 / 2)``."""
    y = 0.5 * d2 / (scale * scale)
    if kind == 1 or dof == 2:
        return -math.expm1(-y)
    if dof % 2 == 1:
        a = 0.5
        p = math.erf(math.sqrt(y))
    else:
        a = 1.0
        p = -math.expm1(-y)
    while a < 0.5 * dof:
        if y > 0:
            p -= math.exp(a * math.log(y) - y - math.lgamma(a + 1.0))
        a += 1.0
    return min(max(p, 0.0), 1.0)


@numba.njit(**_JIT)
def classify(x: float, y: float, step: int, world) -> int:
    """The stop rule of :func:`dbnoil.world.classify`: outside, then success, then lost."""
    half = world.half_size
    if not (abs(x) <= half and abs(y) <= half):
        return OUTSIDE
    dx = x - world.goal[0]
    dy = y - world.goal[1]
    if math.sqrt(dx * dx + dy * dy) <= world.goal_radius:
        return SUCCESS
    if step >= world.max_steps:
        return LOST
    return RUNNING


@numba.njit(**_JIT)
def greedy(values: np.ndarray, k: int, u: float) -> int:
    """Eq. (8): argmax_a values[k, a] with ties broken uniformly by ``u`` in [0, 1)."""
    A = values.shape[1]
    best = values[k, 0]
    for a in range(1, A):
        if values[k, a] > best:
            best = values[k, a]
    count = 0
    for a in range(A):
        if values[k, a] == best:
            count += 1
    pick = min(int(u * count), count - 1)
    for a in range(A):
        if values[k, a] == best:
            if pick == 0:
                return a
            pick -= 1
    return 0


@numba.njit(**_JIT)
def step_reward(
    reward, p_costs: np.ndarray, cost_column: int, outcome: int, x0: float, y0: float,
    x1: float, y1: float, step_length: float, world,
) -> float:  # fmt: skip
    """The reward of one step (:meth:`dbnoil.rewards.RewardSpec.step_reward`)."""
    if reward.kind == 0:
        r = 1.0 - p_costs[cost_column]
    elif reward.kind == 1:
        r = reward.outcome_rewards[outcome]
    elif reward.kind == 2:
        d0 = math.sqrt((x0 - world.goal[0]) ** 2 + (y0 - world.goal[1]) ** 2)
        d1 = math.sqrt((x1 - world.goal[0]) ** 2 + (y1 - world.goal[1]) ** 2)
        r = (d0 - d1) / step_length if step_length > 0 else 0.0
        r += reward.outcome_rewards[outcome]
    else:
        c = cell_of(x1, y1, reward.grid_origin, reward.grid_cell, reward.grid_gx, reward.grid_gy)
        r = reward.grid[c] + reward.outcome_rewards[outcome]
    return reward.scale * r + reward.shift


@numba.njit(**_JIT)
def update_value(table, k: int, a: int, r: float, boot: float, learning) -> None:
    """Eq. (11) then the column renormalised (``update = 0``), or Q-learning (``1``)."""
    values = table.values
    if learning.update == 0:
        values[k, a] = (1.0 - learning.eta) * values[k, a] + learning.eta * (
            r + learning.gamma * boot
        )
        tot = 0.0
        for b in range(values.shape[1]):
            tot += values[k, b]
        if tot > 0:
            for b in range(values.shape[1]):
                values[k, b] /= tot
    else:
        values[k, a] += learning.eta * (r + learning.gamma * boot - values[k, a])
    table.visits[k] += 1


@numba.njit(**_JIT)
def step_costs(costs, gs, m, vx, vy, nx, ny, diff, pc) -> None:
    """``pc = (P_dot, P_ddot, R_hat)`` of the action ``(vx, vy)`` from generalized state
    ``gs`` in activated cluster ``m`` reaching ``(nx, ny)`` (eqs. 4, 6, 7)."""
    d = 2
    D = costs.dynamics.shape[0]
    # eq. (4): the action against g_a of the activated cluster
    diff[0] = vx - costs.action_mean[m, 0]
    diff[1] = vy - costs.action_mean[m, 1]
    pc[0] = abnormality(maha2(costs.action_icholesky[m], diff), costs.scale, d, costs.kind)
    # eq. (6): the reached position against g_s of P(X~_t | X~_{t-1}, S_{t-1} = m)
    px = costs.prediction_offset[m, 0]
    py = costs.prediction_offset[m, 1]
    for j in range(D):
        px += costs.dynamics[0, j] * gs[j]
        py += costs.dynamics[1, j] * gs[j]
    diff[0] = nx - px
    diff[1] = ny - py
    pc[1] = abnormality(maha2(costs.prediction_icholesky[m], diff), costs.scale, d, costs.kind)
    pc[2] = 0.5 * (pc[0] + pc[1])  # eq. (7)


@numba.njit(**_JIT)
def run_episode(world, costs, table, learning, reward, draws, out) -> tuple[int, int]:
    """One episode of the online phase; returns (outcome, number of actions).

    Each step ``t``: choose ``a_t`` epsilon-greedily from the Q column of the
    current state (eq. 8), move by ``dt * Psi * dir(a_t)`` with ``Psi`` the speed of
    the activated cluster (II-B.2), compute ``P_dot`` of the action against ``g_a``
    of the activated cluster (eq. 4) and ``P_ddot`` of the reached position against
    ``g_s`` of the one-step prediction (eq. 6), their mean ``R_hat`` (eq. 7), the
    reward, and (when learning) update the Q column (eq. 11 or Q-learning).
    Writes ``out.positions[: n + 1]`` and ``out.<per step>[:n]``; with
    ``learning.diagnostics`` also the smallest cost any of the actions would have had
    and whether the chosen one had it.
    """
    D = costs.dynamics.shape[0]
    gs = np.zeros(D)
    new_gs = np.zeros(D)
    diff = np.zeros(2)
    pc = np.zeros(3)
    pb = np.zeros(3)
    gs[0] = out.positions[0, 0]
    gs[1] = out.positions[0, 1]
    if learning.learn:
        k = lookup_or_add(table, gs[0], gs[1])
    else:
        k, _d0 = nearest_any(table, gs[0], gs[1])
    outcome = RUNNING
    t = 0
    while t < world.max_steps:
        m = nearest_center(costs.centers, gs)
        if draws.u_eps[t] < learning.epsilon:
            a = draws.rand_act[t]
        else:
            a = greedy(table.values, k, draws.u_tie[t])
        psi = costs.speeds[m]
        vx = psi * world.directions[a, 0]
        vy = psi * world.directions[a, 1]
        nx = gs[0] + world.dt * vx
        ny = gs[1] + world.dt * vy
        step_costs(costs, gs, m, vx, vy, nx, ny, diff, pc)
        if learning.diagnostics:
            best = np.inf
            for b in range(world.directions.shape[0]):
                bvx = psi * world.directions[b, 0]
                bvy = psi * world.directions[b, 1]
                step_costs(
                    costs, gs, m, bvx, bvy, gs[0] + world.dt * bvx, gs[1] + world.dt * bvy,
                    diff, pb,
                )  # fmt: skip
                if pb[learning.cost_column] < best:
                    best = pb[learning.cost_column]
            out.best_costs[t] = best
            out.chose_best[t] = pc[learning.cost_column] <= best
        outcome = classify(nx, ny, t + 1, world)
        r = step_reward(
            reward, pc, learning.cost_column, outcome, gs[0], gs[1], nx, ny, world.dt * psi, world
        )
        new_gs[0] = nx
        new_gs[1] = ny
        if D >= 4:
            new_gs[2] = vx
            new_gs[3] = vy
        terminal = outcome == SUCCESS or outcome == OUTSIDE
        if outcome == RUNNING or outcome == LOST:
            if learning.learn:
                k2 = lookup_or_add(table, nx, ny)
            else:
                k2, _d2 = nearest_any(table, nx, ny)
        else:
            k2 = k
        if learning.learn:
            boot = 0.0
            if not terminal:
                boot = table.values[k2, 0]
                for b in range(1, table.values.shape[1]):
                    if table.values[k2, b] > boot:
                        boot = table.values[k2, b]
            update_value(table, k, a, r, boot, learning)
        out.actions[t] = a
        out.costs[t, 0] = pc[0]
        out.costs[t, 1] = pc[1]
        out.costs[t, 2] = pc[2]
        out.rewards[t] = r
        out.states[t] = k
        out.clusters[t] = m
        out.positions[t + 1, 0] = nx
        out.positions[t + 1, 1] = ny
        t += 1
        for j in range(D):
            gs[j] = new_gs[j]
        k = k2
        if outcome != RUNNING:
            break
    return outcome, t
