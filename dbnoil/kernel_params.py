"""The typed bundles that cross the boundary into the compiled episode loop.

Each is a ``NamedTuple`` of arrays and scalars (numba accepts them as they are), with
its shapes documented; :mod:`dbnoil.episode` runs an episode on them and explains each
one's role. They live in a module of their own, below the modules that fill them
(:class:`~dbnoil.imitation_cost.CostModel`, :class:`~dbnoil.qtable.QTable`,
:class:`~dbnoil.rewards.RewardSpec`, the learner), so that imports run one way.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "CostTables",
    "Draws",
    "EpisodeBuffers",
    "LearningParams",
    "RewardParams",
    "TableArrays",
    "WorldParams",
]


class WorldParams(NamedTuple):
    """The world of an episode (:class:`~dbnoil.config.WorldConfig`).

    goal: ``(2,)``; half_size: the arena is ``[-half_size, half_size]^2``; goal_radius;
    max_steps; dt (s); directions: ``(A, 2)`` unit directions of the actions
    (:data:`dbnoil.actions.DIRECTIONS`).
    """

    goal: np.ndarray
    half_size: float
    goal_radius: float
    max_steps: int
    dt: float
    directions: np.ndarray


class CostTables(NamedTuple):
    """The expert's tabulated answers (see :class:`~dbnoil.imitation_cost.CostModel`).

    centers ``(M, F)``; speeds ``(M,)`` (``Psi``); action_mean ``(M, d)`` and
    action_icholesky ``(M, d, d)`` of ``g_a`` (eq. 4); dynamics ``(D, D)`` the CLG's
    ``A``; prediction_offset ``(M, D)`` and prediction_icholesky ``(M, d, d)`` of
    ``g_s`` of the one-step prediction (eq. 6); scale, kind (0 chi-square, 1 exp).
    """

    centers: np.ndarray
    speeds: np.ndarray
    action_mean: np.ndarray
    action_icholesky: np.ndarray
    dynamics: np.ndarray
    prediction_offset: np.ndarray
    prediction_icholesky: np.ndarray
    scale: float
    kind: int


class TableArrays(NamedTuple):
    """A view of :class:`~dbnoil.qtable.QTable`'s arrays (written in place by an episode).

    states ``(C, 2)``, values ``(C, A)``, visits ``(C,)`` with ``C`` the capacity;
    n ``(1,)`` the number of recorded states; head ``(gx * gy,)`` and next ``(C,)`` the
    grid index's linked lists; origin ``(2,)``, cell, gx, gy the grid; rho and rho2 the
    new-state threshold and its square; init_value of a new column.
    """

    states: np.ndarray
    values: np.ndarray
    visits: np.ndarray
    n: np.ndarray
    head: np.ndarray
    next: np.ndarray
    origin: np.ndarray
    cell: float
    gx: int
    gy: int
    rho: float
    rho2: float
    init_value: float


class LearningParams(NamedTuple):
    """epsilon (eq. 8); eta, gamma (eq. 11); cost_column (0 ``P_dot``, 1 ``P_ddot``,
    2 ``R_hat``: the policy); update (0 eq. 11, 1 Q-learning); learn (update the table)."""

    epsilon: float
    eta: float
    gamma: float
    cost_column: int
    update: int
    learn: bool


class RewardParams(NamedTuple):
    """A :class:`~dbnoil.rewards.RewardSpec` as arrays (see :meth:`RewardSpec.params`)."""

    kind: int
    outcome_rewards: np.ndarray
    grid: np.ndarray
    grid_origin: np.ndarray
    grid_cell: float
    grid_gx: int
    grid_gy: int
    scale: float
    shift: float


class Draws(NamedTuple):
    """The random numbers of one episode, ``(max_steps,)`` each: u_eps (explore when
    ``< epsilon``), rand_act (the random action), u_tie (greedy tie breaking)."""

    u_eps: np.ndarray
    rand_act: np.ndarray
    u_tie: np.ndarray


class EpisodeBuffers(NamedTuple):
    """Per-step outputs; the first ``n`` rows are written (``n + 1`` for positions).

    positions ``(T + 1, 2)`` (row 0: the start, set by the caller); actions ``(T,)``;
    costs ``(T, 3)`` ``P_dot, P_ddot, R_hat``; rewards ``(T,)``; states ``(T,)`` the
    Q-table column acted from; clusters ``(T,)`` the activated cluster (eq. 5).
    """

    positions: np.ndarray
    actions: np.ndarray
    costs: np.ndarray
    rewards: np.ndarray
    states: np.ndarray
    clusters: np.ndarray
