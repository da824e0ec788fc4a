"""Compiled inner loops of the online phase (numba).

Imported only by the functions that run episodes, never by ``import dbnoil`` or
``import dbnoil.learner``. Everything here works on plain arrays; the readable
description of each step lives in :mod:`dbnoil.learner` and :mod:`dbnoil.qtable`,
and the tests check these loops against numpy references built on the expert's
public queries (:mod:`dbnoil.imitation_cost`).

Codes
-----
reward kind: 0 imitation cost (``1 - cost`` of the policy), 1 sparse task reward,
2 decrease of the distance to the goal per unit step, 3 a reward grid (IRL).
policy: 0 global (``R_hat``), 1 action (``P_dot``), 2 state (``P_ddot``).
update: 0 probabilistic (eq. 11, then the column renormalised), 1 Q-learning.
abnormality: 0 chi-square CDF (2-D blocks: ``1 - exp(-d^2/2)``), 1 ``1 - exp(-d^2/2)``.
outcome: 0 running, 1 success, 2 lost, 3 outside.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from dbnoil.qtable import DIRECTIONS  # the one definition of the 8 actions

_JIT = {"cache": True, "nogil": True}

_DX = DIRECTIONS[:, 0].copy()
_DY = DIRECTIONS[:, 1].copy()

RUNNING, SUCCESS, LOST, OUTSIDE = 0, 1, 2, 3


@numba.njit(**_JIT)
def cell_of(x: float, y: float, origin: np.ndarray, cell: float, gx: int, gy: int) -> int:
    cx = math.floor((x - origin[0]) / cell)
    cy = math.floor((y - origin[1]) / cell)
    cx = min(max(cx, 0), gx - 1)
    cy = min(max(cy, 0), gy - 1)
    return cx * gy + cy


@numba.njit(**_JIT)
def nearest_state(
    states: np.ndarray,
    n: int,
    head: np.ndarray,
    nxt: np.ndarray,
    origin: np.ndarray,
    cell: float,
    gx: int,
    gy: int,
    x: float,
    y: float,
) -> tuple[int, float]:
    """Nearest recorded state among the 3x3 grid cells around (x, y): (index, squared distance).

    Exact for any state within ``cell`` of the point; (-1, inf) if those cells are empty.
    """
    cx = min(max(math.floor((x - origin[0]) / cell), 0), gx - 1)
    cy = min(max(math.floor((y - origin[1]) / cell), 0), gy - 1)
    best = -1
    best_d = np.inf
    for i in range(max(cx - 1, 0), min(cx + 2, gx)):
        for j in range(max(cy - 1, 0), min(cy + 2, gy)):
            k = head[i * gy + j]
            while k >= 0:
                dx = states[k, 0] - x
                dy = states[k, 1] - y
                d = dx * dx + dy * dy
                if d < best_d or (d == best_d and k < best):
                    best_d = d
                    best = k
                k = nxt[k]
    return best, best_d


@numba.njit(**_JIT)
def nearest_state_global(states: np.ndarray, n: int, x: float, y: float) -> tuple[int, float]:
    best = -1
    best_d = np.inf
    for k in range(n):
        dx = states[k, 0] - x
        dy = states[k, 1] - y
        d = dx * dx + dy * dy
        if d < best_d:
            best_d = d
            best = k
    return best, best_d


@numba.njit(**_JIT)
def nearest_any(
    states: np.ndarray,
    n: int,
    head: np.ndarray,
    nxt: np.ndarray,
    origin: np.ndarray,
    cell: float,
    gx: int,
    gy: int,
    x: float,
    y: float,
) -> tuple[int, float]:
    """The exact nearest recorded state: the grid answer when it lies within one
    cell (then nothing closer can be outside the 3x3 block), else a full scan."""
    k, d = nearest_state(states, n, head, nxt, origin, cell, gx, gy, x, y)
    if k < 0 or d > cell * cell:
        k, d = nearest_state_global(states, n, x, y)
    return k, d


@numba.njit(**_JIT)
def add_state(
    states: np.ndarray,
    values: np.ndarray,
    n: int,
    head: np.ndarray,
    nxt: np.ndarray,
    origin: np.ndarray,
    cell: float,
    gx: int,
    gy: int,
    x: float,
    y: float,
    init_value: float,
) -> int:
    """Append a state (the caller guarantees capacity); returns its index."""
    states[n, 0] = x
    states[n, 1] = y
    for a in range(values.shape[1]):
        values[n, a] = init_value
    c = cell_of(x, y, origin, cell, gx, gy)
    nxt[n] = head[c]
    head[c] = n
    return n


@numba.njit(**_JIT)
def lookup_or_add(
    states: np.ndarray,
    values: np.ndarray,
    n_arr: np.ndarray,
    head: np.ndarray,
    nxt: np.ndarray,
    origin: np.ndarray,
    cell: float,
    gx: int,
    gy: int,
    rho2: float,
    x: float,
    y: float,
    init_value: float,
) -> int:
    """Eq. (9)'s growth rule: the nearest state within rho, else a new column."""
    k, d = nearest_state(states, n_arr[0], head, nxt, origin, cell, gx, gy, x, y)
    if k >= 0 and d <= rho2:
        return k
    k = add_state(states, values, n_arr[0], head, nxt, origin, cell, gx, gy, x, y, init_value)
    n_arr[0] += 1
    return k


@numba.njit(**_JIT)
def nearest_center(centers: np.ndarray, gs: np.ndarray) -> int:
    """Eq. (5): argmin_m ||gs[:F] - centers[m]||^2 (ties: lowest index)."""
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
def maha2(icl: np.ndarray, dx0: float, dx1: float) -> float:
    """Squared Mahalanobis distance of a 2-vector with an inverse Cholesky factor."""
    y0 = icl[0, 0] * dx0 + icl[0, 1] * dx1
    y1 = icl[1, 0] * dx0 + icl[1, 1] * dx1
    return y0 * y0 + y1 * y1


@numba.njit(**_JIT)
def abnormality2(d2: float, scale: float) -> float:
    """Both abnormalities coincide for 2-D blocks: 1 - exp(-(d/s)^2 / 2)."""
    return -math.expm1(-0.5 * d2 / (scale * scale))


@numba.njit(**_JIT)
def classify(
    x: float, y: float, step: int, goal: np.ndarray, half: float, radius: float, max_steps: int
) -> int:
    """The stop rule of :func:`dbnoil.world.classify`: outside, then success, then lost."""
    if abs(x) > half or abs(y) > half:
        return OUTSIDE
    dx = x - goal[0]
    dy = y - goal[1]
    if math.sqrt(dx * dx + dy * dy) <= radius:
        return SUCCESS
    if step >= max_steps:
        return LOST
    return RUNNING


@numba.njit(**_JIT)
def greedy(values: np.ndarray, k: int, u: float) -> int:
    """argmax_a values[k, a] with ties broken uniformly by ``u`` in [0, 1)."""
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
def run_episode(
    # world
    start: np.ndarray,
    goal: np.ndarray,
    half: float,
    radius: float,
    max_steps: int,
    dt: float,
    # expert tables (CostModel)
    centers: np.ndarray,
    speeds: np.ndarray,
    act_mean: np.ndarray,
    act_icl: np.ndarray,
    dyn: np.ndarray,
    pred_off: np.ndarray,
    pred_icl: np.ndarray,
    scale: float,
    # Q-table and its grid index
    states: np.ndarray,
    values: np.ndarray,
    visits: np.ndarray,
    n_arr: np.ndarray,
    head: np.ndarray,
    nxt: np.ndarray,
    origin: np.ndarray,
    cell: float,
    gx: int,
    gy: int,
    rho2: float,
    init_value: float,
    # learning
    epsilon: float,
    eta: float,
    gamma: float,
    policy: int,
    reward_kind: int,
    update: int,
    learn: bool,
    sparse: np.ndarray,
    reward_grid: np.ndarray,
    rg_origin: np.ndarray,
    rg_cell: float,
    rg_gx: int,
    rg_gy: int,
    reward_scale: float,
    reward_shift: float,
    # randomness, pre-drawn (max_steps each)
    u_eps: np.ndarray,
    rand_act: np.ndarray,
    u_tie: np.ndarray,
    # outputs (max_steps + 1 rows for positions)
    out_pos: np.ndarray,
    out_act: np.ndarray,
    out_cost: np.ndarray,
    out_state: np.ndarray,
    out_cluster: np.ndarray,
) -> tuple[int, int]:
    """One episode of the online phase. Returns (outcome, number of actions).

    Each step ``t``: choose ``a_t`` epsilon-greedily from the Q column of the
    current state (eq. 8), move by ``dt * Psi * dir(a_t)`` with ``Psi`` the speed of
    the activated cluster (II-B.2), compute ``P_dot`` of the action against ``g_a``
    of the activated cluster (eq. 4) and ``P_ddot`` of the reached position against
    ``g_s`` of the one-step prediction (eq. 6), their mean ``R_hat`` (eq. 7), the
    reward, and (when ``learn``) update the Q column (eq. 11 or Q-learning).
    """
    D = dyn.shape[0]
    gs = np.zeros(D)
    gs[0] = start[0]
    gs[1] = start[1]
    new_gs = np.zeros(D)
    out_pos[0, 0] = start[0]
    out_pos[0, 1] = start[1]
    if learn:
        k = lookup_or_add(
            states, values, n_arr, head, nxt, origin, cell, gx, gy, rho2, gs[0], gs[1], init_value
        )
    else:
        k, _d0 = nearest_any(states, n_arr[0], head, nxt, origin, cell, gx, gy, gs[0], gs[1])
    outcome = RUNNING
    t = 0
    while t < max_steps:
        m = nearest_center(centers, gs)
        if u_eps[t] < epsilon:
            a = rand_act[t]
        else:
            a = greedy(values, k, u_tie[t])
        psi = speeds[m]
        vx = psi * _DX[a]
        vy = psi * _DY[a]
        nx = gs[0] + dt * vx
        ny = gs[1] + dt * vy
        # eq. (4): the action against g_a of the activated cluster
        p_dot = abnormality2(maha2(act_icl[m], vx - act_mean[m, 0], vy - act_mean[m, 1]), scale)
        # eq. (6): the reached position against g_s of P(X~_t | X~_{t-1}, S_{t-1} = m)
        px = pred_off[m, 0]
        py = pred_off[m, 1]
        for j in range(D):
            px += dyn[0, j] * gs[j]
            py += dyn[1, j] * gs[j]
        p_ddot = abnormality2(maha2(pred_icl[m], nx - px, ny - py), scale)
        r_hat = 0.5 * (p_dot + p_ddot)  # eq. (7)
        outcome = classify(nx, ny, t + 1, goal, half, radius, max_steps)
        # reward
        if reward_kind == 0:
            if policy == 0:
                r = 1.0 - r_hat
            elif policy == 1:
                r = 1.0 - p_dot
            else:
                r = 1.0 - p_ddot
        elif reward_kind == 1:
            r = sparse[outcome]
        elif reward_kind == 2:
            d0 = math.sqrt((gs[0] - goal[0]) ** 2 + (gs[1] - goal[1]) ** 2)
            d1 = math.sqrt((nx - goal[0]) ** 2 + (ny - goal[1]) ** 2)
            step = dt * psi
            r = (d0 - d1) / step if step > 0 else 0.0
            r += sparse[outcome]
        else:
            c = cell_of(nx, ny, rg_origin, rg_cell, rg_gx, rg_gy)
            r = reward_grid[c] + sparse[outcome]
        r = reward_scale * r + reward_shift
        # next state
        new_gs[0] = nx
        new_gs[1] = ny
        if D >= 4:
            new_gs[2] = vx
            new_gs[3] = vy
        terminal = outcome == SUCCESS or outcome == OUTSIDE
        if outcome == RUNNING or outcome == LOST:
            if learn:
                k2 = lookup_or_add(
                    states, values, n_arr, head, nxt, origin, cell, gx, gy, rho2, nx, ny, init_value
                )
            else:
                k2, _d2 = nearest_any(states, n_arr[0], head, nxt, origin, cell, gx, gy, nx, ny)
        else:
            k2 = k
        if learn:
            boot = 0.0
            if not terminal:
                boot = values[k2, 0]
                for b in range(1, values.shape[1]):
                    if values[k2, b] > boot:
                        boot = values[k2, b]
            if update == 0:
                # eq. (11), then the column is renormalised to a distribution
                values[k, a] = (1.0 - eta) * values[k, a] + eta * (r + gamma * boot)
                tot = 0.0
                for b in range(values.shape[1]):
                    tot += values[k, b]
                if tot > 0:
                    for b in range(values.shape[1]):
                        values[k, b] /= tot
            else:
                values[k, a] += eta * (r + gamma * boot - values[k, a])
            visits[k] += 1
        out_act[t] = a
        out_cost[t, 0] = p_dot
        out_cost[t, 1] = p_ddot
        out_cost[t, 2] = r_hat
        out_state[t] = k
        out_cluster[t] = m
        out_pos[t + 1, 0] = nx
        out_pos[t + 1, 1] = ny
        t += 1
        for j in range(D):
            gs[j] = new_gs[j]
        k = k2
        if outcome != RUNNING:
            break
    return outcome, t
