"""Compiled inner loops of the online phase (numba).

Imported only by the functions that run episodes, never by ``import dbnoil`` or
``import dbnoil.learner.oil``. The loops take the typed bundles of
:mod:`dbnoil.learner.episode` (``NamedTuple`` s of arrays and scalars, numba accepts them)
and write per-step arrays, so nothing has to be recomputed after an episode. The
readable numpy version of every step is :func:`dbnoil.learner.episode.run_episode` with
``method="reference"``; the tests check that both give the same bits.

Every compiled kernel of dbnoil follows this convention: a private module
``_<name>_kernel.py`` whose functions are decorated with ``numba.njit(cache=True)``
at import, imported lazily by the public module that uses it, with the readable
reference beside the public function (``method="fast" | "reference"``).

Codes
-----
reward kind: 0 imitation cost (``1 - cost`` of the policy), 1 sparse task reward,
2 decrease of the distance to the goal per unit step, 3 a reward grid (IRL), 4 the
potential-based shaping ``discount * phi(x1) - phi(x0)`` of ``phi = -(d - goal_radius) / unit``.
cost column (the policy): 0 ``P_dot`` (action), 1 ``P_ddot`` (state), 2 ``R_hat`` (global).
update: 0 probabilistic (eq. (11), then the column renormalised), 1 Q-learning.
abnormality: 0 chi-square CDF with the block's dimension, 1 ``1 - exp(-d^2/2)``
(both the same for 2-D blocks).
outcome: :data:`dbnoil.world.actions.RUNNING` ... :data:`~dbnoil.world.actions.COLLISION`
(entering an obstacle: a failure that ends the episode as leaving the arena does; the
outcome rewards treat it as ``outside``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from dbnoil._kernels.params import COLLISION, LOST, OUTSIDE, RUNNING, SUCCESS

_JIT = {"cache": True, "nogil": True}
#: The small helpers are inlined into the episode loop: passing the typed bundles to a
#: call that numba does not inline copies them at every step.
_INLINE = {**_JIT, "inline": "always"}

#: Squares above this are far from the subnormal range: comparing them is exact enough.
SAFE_SQUARE = 1e-280


@numba.njit(**_JIT)
def cell_of(x: float, y: float, origin: np.ndarray, cell: float, gx: int, gy: int) -> int:
    """The row-major cell ``cx * gy + cy`` of a point in a 2-D grid, clamped (the IRL
    reward grid's layout)."""
    cx = math.floor((x - origin[0]) / cell)
    cy = math.floor((y - origin[1]) / cell)
    cx = min(max(cx, 0), gx - 1)
    cy = min(max(cy, 0), gy - 1)
    return cx * gy + cy


@numba.njit(**_INLINE)
def table_cell(table, x: np.ndarray) -> int:
    """The Q-table grid's row-major cell of point ``x`` (``d`` coordinates), clamped;
    in 2-D ``cx * gy + cy``."""
    idx = 0
    for i in range(x.shape[0]):
        c = min(max(math.floor((x[i] - table.origin[i]) / table.cell), 0), table.shape[i] - 1)
        idx = idx * table.shape[i] + c
    return idx


@numba.njit(**_INLINE)
def point_distance(states: np.ndarray, k: int, x: np.ndarray, rho2: float) -> float:
    """How :func:`nearest_state` measures the distance from recorded state ``k`` to
    ``x``: squared, or unsquared (``hypot``-like, nothing underflows) when ``rho^2``
    does. (Arrays, not the table, are passed: the hot loops then copy no bundle.)"""
    if rho2 >= SAFE_SQUARE:
        d = 0.0
        for i in range(x.shape[0]):
            t = states[k, i] - x[i]
            d += t * t
        return d
    m = 0.0
    for i in range(x.shape[0]):
        m = max(m, abs(states[k, i] - x[i]))
    if m == 0.0:
        return 0.0
    d = 0.0
    for i in range(x.shape[0]):
        t = (states[k, i] - x[i]) / m
        d += t * t
    return m * math.sqrt(d)


@numba.njit(**_INLINE)
def _axis_cell(table, x: np.ndarray, i: int) -> int:
    return min(max(math.floor((x[i] - table.origin[i]) / table.cell), 0), table.shape[i] - 1)


@numba.njit(**_INLINE)
def nearest_state(table, x: np.ndarray) -> tuple[int, float]:
    """Nearest recorded state among the ``3^d`` grid cells around ``x``: (index, distance
    as :func:`point_distance` measures it). Exact for any state within ``cell`` of the
    point; (-1, inf) if those cells are empty."""
    d = x.shape[0]
    states, head, nxt, rho2 = table.states, table.head, table.next, table.rho2
    b0 = _axis_cell(table, x, 0)
    b1 = _axis_cell(table, x, 1) if d > 1 else 0
    b2 = _axis_cell(table, x, 2) if d > 2 else 0
    best = -1
    best_d = np.inf
    for code in range(3**d):  # the neighbouring cells, row-major as table_cell
        idx = b0 + code % 3 - 1
        if idx < 0 or idx >= table.shape[0]:
            continue
        if d > 1:
            c = b1 + (code // 3) % 3 - 1
            if c < 0 or c >= table.shape[1]:
                continue
            idx = idx * table.shape[1] + c
        if d > 2:
            c = b2 + (code // 9) % 3 - 1
            if c < 0 or c >= table.shape[2]:
                continue
            idx = idx * table.shape[2] + c
        k = head[idx]
        while k >= 0:
            dk = point_distance(states, k, x, rho2)
            if dk < best_d or (dk == best_d and k < best):
                best_d = dk
                best = k
            k = nxt[k]
    return best, best_d


@numba.njit(**_INLINE)
def nearest_state_global(table, x: np.ndarray) -> tuple[int, float]:
    """Nearest recorded state by a full scan (ties: lowest index)."""
    states, rho2 = table.states, table.rho2
    best = -1
    best_d = np.inf
    for k in range(table.n[0]):
        dk = point_distance(states, k, x, rho2)
        if dk < best_d:
            best_d = dk
            best = k
    return best, best_d


@numba.njit(**_INLINE)
def distance_measure(table, r: float) -> float:
    """How :func:`nearest_state` measures a distance ``r``: squared, or as it is
    when ``rho^2`` underflows."""
    return r if table.rho2 < SAFE_SQUARE else r * r


@numba.njit(**_INLINE)
def nearest_any(table, x: np.ndarray) -> tuple[int, float]:
    """The exact nearest recorded state: the grid answer when it lies within one
    cell (then nothing closer can be outside the neighbouring cells), else a full scan."""
    k, d = nearest_state(table, x)
    if k < 0 or d > distance_measure(table, table.cell):
        k, d = nearest_state_global(table, x)
    return k, d


@numba.njit(**_INLINE)
def add_state(table, x: np.ndarray) -> int:
    """Append a state with ``init_value`` in every action (the caller guarantees capacity)."""
    n = table.n[0]
    for i in range(x.shape[0]):
        table.states[n, i] = x[i]
    for a in range(table.values.shape[1]):
        table.values[n, a] = table.init_value
    c = table_cell(table, x)
    table.next[n] = table.head[c]
    table.head[c] = n
    table.n[0] = n + 1
    return n


@numba.njit(**_INLINE)
def lookup_or_add(table, x: np.ndarray) -> int:
    """eq. (9)'s growth rule: the nearest state within rho, else a new column."""
    k, d = nearest_state(table, x)
    if k >= 0 and d <= distance_measure(table, table.rho):
        return k
    return add_state(table, x)


@numba.njit(**_INLINE)
def nearest_center(centers: np.ndarray, gs: np.ndarray) -> int:
    """eq. (5): argmin_m sum_f (gs[f] - centers[m, f])^2, squares added in feature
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


@numba.njit(**_INLINE)
def maha2(icl: np.ndarray, dx: np.ndarray) -> float:
    """Squared Mahalanobis distance of ``dx`` with an inverse Cholesky factor ``icl``."""
    s = 0.0
    for i in range(icl.shape[0]):
        y = 0.0
        for j in range(icl.shape[1]):
            y += icl[i, j] * dx[j]
        s += y * y
    return s


@numba.njit(**_INLINE)
def abnormality(d2: float, scale: float, dof: int, kind: int) -> float:
    """A squared Mahalanobis distance of a ``dof``-dimensional block mapped to [0, 1]
    (:func:`dbnoil.learner.imitation_cost.abnormality`): ``F_chi2(dof)((d / scale)^2)`` or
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


@numba.njit(**_INLINE)
def goal_distance(world, x: np.ndarray) -> float:
    """Distance from ``x`` to the nearest goal point."""
    best = np.inf
    for g in range(world.goals.shape[0]):
        s = 0.0
        for i in range(x.shape[0]):
            t = x[i] - world.goals[g, i]
            s += t * t
        best = min(best, math.sqrt(s))
    return best


@numba.njit(**_INLINE)
def in_obstacle(world, x: np.ndarray) -> bool:
    """Whether ``x`` lies in an obstacle: ``sum_i (x_i - c_i)^2 <= r^2`` for a disk
    (squares added in coordinate order, the circle included)."""
    for k in range(world.obstacle_radii.shape[0]):
        s = 0.0
        for i in range(x.shape[0]):
            t = x[i] - world.obstacle_centers[k, i]
            s += t * t
        r = world.obstacle_radii[k]
        if s <= r * r:
            return True
    return False


@numba.njit(**_INLINE)
def classify(x: np.ndarray, step: int, world) -> int:
    """The stop rule of :func:`dbnoil.world.arena.classify`: outside (a coordinate ``i``
    beyond ``half_sizes[i]`` of the centre, or not finite), then collision (in an
    obstacle), then success (within ``goal_radius`` of a goal), then lost (``max_steps``
    reached). Its numpy twin is :func:`dbnoil.world.actions.classify_code`."""
    for i in range(x.shape[0]):
        if not (abs(x[i] - world.center[i]) <= world.half_sizes[i]):
            return OUTSIDE
    if in_obstacle(world, x):
        return COLLISION
    if goal_distance(world, x) <= world.goal_radius:
        return SUCCESS
    if step >= world.max_steps:
        return LOST
    return RUNNING


@numba.njit(**_INLINE)
def advance(world, x: np.ndarray, v: np.ndarray, step: int, out: np.ndarray) -> int:
    """The step rule shared by the episode loop and :class:`dbnoil.world.environment.GoalTrackingEnv`:
    ``out = x + dt v``, then :func:`classify` of ``out`` after ``step`` steps."""
    for i in range(x.shape[0]):
        out[i] = x[i] + world.dt * v[i]
    return classify(out, step, world)


@numba.njit(**_INLINE)
def greedy(values: np.ndarray, k: int, u: float) -> int:
    """eq. (8): argmax_a values[k, a] with ties broken uniformly by ``u`` in [0, 1)."""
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


@numba.njit(**_INLINE)
def step_reward(
    reward, p_costs: np.ndarray, cost_column: int, outcome: int, x0: np.ndarray,
    x1: np.ndarray, step_length: float, world,
) -> float:  # fmt: skip
    """The reward of one step (:func:`dbnoil.learner.rewards.step_reward`); a collision
    earns the outcome reward of ``outside``."""
    o = OUTSIDE if outcome == COLLISION else outcome
    if reward.kind == 0:
        r = 1.0 - p_costs[cost_column]
    elif reward.kind == 1:
        r = reward.outcome_rewards[o]
    elif reward.kind == 2:
        d0 = goal_distance(world, x0)
        d1 = goal_distance(world, x1)
        r = (d0 - d1) / step_length if step_length > 0 else 0.0
        r += reward.outcome_rewards[o]
    elif reward.kind == 4:
        rim = world.goal_radius
        d0 = goal_distance(world, x0) - rim
        d1 = goal_distance(world, x1) - rim
        r = (d0 - reward.discount * d1) / reward.unit + reward.outcome_rewards[o]
    else:
        c = cell_of(x1[0], x1[1], reward.grid_origin, reward.grid_cell, reward.grid_gx,
                    reward.grid_gy)  # fmt: skip
        r = reward.grid[c] + reward.outcome_rewards[o]
    return reward.scale * r + reward.shift


@numba.njit(**_INLINE)
def update_value(table, k: int, a: int, r: float, boot: float, learning) -> None:
    """eq. (11) then the column renormalised (``update = 0``), or Q-learning (``1``)."""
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


@numba.njit(**_INLINE)
def step_costs(costs, gs, m, v, x1, diff, pc) -> None:
    """``pc = (P_dot, P_ddot, R_hat)`` of the action ``v`` from generalized state ``gs``
    in activated cluster ``m`` reaching ``x1`` (eqs. (4), (6), (7))."""
    d = v.shape[0]
    D = costs.dynamics.shape[0]
    # eq. (4): the action against g_a of the activated cluster
    for i in range(d):
        diff[i] = v[i] - costs.action_mean[m, i]
    pc[0] = abnormality(maha2(costs.action_icholesky[m], diff), costs.scale, d, costs.kind)
    # eq. (6): the reached position against g_s of P(X~_t | X~_{t-1}, S_{t-1} = m)
    for i in range(d):
        p = costs.prediction_offset[m, i]
        for j in range(D):
            p += costs.dynamics[i, j] * gs[j]
        diff[i] = x1[i] - p
    pc[1] = abnormality(maha2(costs.prediction_icholesky[m], diff), costs.scale, d, costs.kind)
    pc[2] = 0.5 * (pc[0] + pc[1])  # eq. (7)


@numba.njit(**_JIT)
def run_episode(world, costs, table, learning, reward, draws, out) -> tuple[int, int]:
    """One episode of the online phase; returns (outcome, number of actions).

    Each step ``t``: choose ``a_t`` epsilon-greedily from the Q column of the
    current state (eq. (8)), move by ``dt * (Psi * dir(a_t) + current)`` with ``Psi`` the
    speed of the activated cluster (II-B.2) and ``current`` the world's flow (zero but in
    a drifting world), compute ``P_dot`` of the reached motion against ``g_a``
    of the activated cluster (eq. (4)) and ``P_ddot`` of the reached position against
    ``g_s`` of the one-step prediction (eq. (6)), their mean ``R_hat`` (eq. (7)), the
    reward, and (when learning) update the Q column (eq. (11) or Q-learning).
    Writes ``out.positions[: n + 1]`` and ``out.<per step>[:n]``; with
    ``learning.diagnostics`` also the smallest cost any of the actions would have had
    and whether the chosen one had it.
    """
    d = out.positions.shape[1]
    D = costs.dynamics.shape[0]
    gs = np.zeros(D)
    x = np.zeros(d)
    x1 = np.zeros(d)
    xb = np.zeros(d)
    v = np.zeros(d)
    vb = np.zeros(d)
    diff = np.zeros(d)
    pc = np.zeros(3)
    pb = np.zeros(3)
    for i in range(d):
        x[i] = out.positions[0, i]
        gs[i] = x[i]
    if learning.learn:
        k = lookup_or_add(table, x)
    else:
        k, _d0 = nearest_any(table, x)
    outcome = RUNNING
    t = 0
    while t < world.max_steps:
        m = nearest_center(costs.centers, gs)
        if draws.u_eps[t] < learning.epsilon:
            a = draws.rand_act[t]
        else:
            a = greedy(table.values, k, draws.u_tie[t])
        psi = costs.speeds[m]
        for i in range(d):  # the motion: the action's, and the world's current
            v[i] = psi * world.directions[a, i] + world.current[i]
        outcome = advance(world, x, v, t + 1, x1)
        step_costs(costs, gs, m, v, x1, diff, pc)
        if learning.diagnostics:
            best = np.inf
            for b in range(world.directions.shape[0]):
                for i in range(d):
                    vb[i] = psi * world.directions[b, i] + world.current[i]
                    xb[i] = x[i] + world.dt * vb[i]
                step_costs(costs, gs, m, vb, xb, diff, pb)
                if pb[learning.cost_column] < best:
                    best = pb[learning.cost_column]
            out.best_costs[t] = best
            out.chose_best[t] = pc[learning.cost_column] <= best
        r = step_reward(reward, pc, learning.cost_column, outcome, x, x1, world.dt * psi, world)
        terminal = outcome == SUCCESS or outcome == OUTSIDE or outcome == COLLISION
        if outcome == RUNNING or outcome == LOST:
            if learning.learn:
                k2 = lookup_or_add(table, x1)
            else:
                k2, _d2 = nearest_any(table, x1)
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
        for i in range(d):
            out.positions[t + 1, i] = x1[i]
            x[i] = x1[i]
            gs[i] = x1[i]
            if D >= 2 * d:
                gs[d + i] = v[i]
        t += 1
        k = k2
        if outcome != RUNNING:
            break
    return outcome, t
