"""The typed bundles that cross the boundary into the compiled episode loop.

Each is a ``NamedTuple`` of arrays and scalars (numba accepts them as they are), with
its shapes documented; :mod:`dbnoil.learner.episode` runs an episode on them and explains each
one's role. They live in a module of their own, below the modules that fill them
(:class:`~dbnoil.learner.imitation_cost.CostModel`, :class:`~dbnoil.learner.qtable.QTable`,
:class:`~dbnoil.learner.rewards.RewardSpec`, the learner), so that imports run one way.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "COLLISION",
    "LOST",
    "OUTSIDE",
    "RUNNING",
    "SUCCESS",
    "CostTables",
    "Draws",
    "EpisodeBuffers",
    "GNGParams",
    "LearningParams",
    "MJPFBuffers",
    "MJPFData",
    "MJPFModel",
    "PolicyParams",
    "RewardParams",
    "TableArrays",
    "WorldParams",
    "kernel_input",
]


#: Outcome codes of an episode, as the compiled loops return them
#: (:data:`dbnoil.world.actions.OUTCOME_NAMES` gives their names, index = code).
#: ``COLLISION``: the position entered an obstacle (``world.obstacles``).
RUNNING, SUCCESS, LOST, OUTSIDE, COLLISION = 0, 1, 2, 3, 4


def kernel_input(a: object, dtype: type = np.float64) -> np.ndarray:
    """``a`` as a read-only C-contiguous view, the one array type a kernel's inputs take.

    numba compiles (and caches) one specialisation per combination of argument types,
    and a read-only array is another type than a writable one: an expert loaded from
    a file (read-only arrays) and one fitted in memory would otherwise each compile the
    episode loop anew. The caller's array keeps its flags.
    """
    view = np.ascontiguousarray(a, dtype=dtype).view()
    view.setflags(write=False)
    return view


class WorldParams(NamedTuple):
    """The world of an episode (:class:`~dbnoil.config.WorldConfig`), in ``d`` dimensions.

    goals: ``(G, d)`` the goal points; center ``(d,)`` and half_sizes ``(d,)``: the arena
    is the box of those half sides around the centre; goal_radius; max_steps; dt (s);
    directions: ``(A, d)`` where the actions move the learner (its actuators: the unit
    directions of :func:`dbnoil.world.actions.unit_directions`, rotated where
    ``learner.action_rotation`` says); current: ``(d,)`` a constant flow added to every
    step of the learner (``learner.current``; zero for the teacher's world);
    obstacle_centers ``(K, d)`` and obstacle_radii ``(K,)``: the disks no one may enter
    (``world.obstacles``; ``K = 0`` in an open world).
    """

    goals: np.ndarray
    center: np.ndarray
    half_sizes: np.ndarray
    goal_radius: float
    max_steps: int
    dt: float
    directions: np.ndarray
    current: np.ndarray
    obstacle_centers: np.ndarray
    obstacle_radii: np.ndarray


class CostTables(NamedTuple):
    """The expert's tabulated answers (see :class:`~dbnoil.learner.imitation_cost.CostModel`).

    centers ``(M, F)``; speeds ``(M,)`` (``Psi``); action_mean ``(M, d)`` and
    action_icholesky ``(M, d, d)`` of ``g_a`` (eq. (4)); dynamics ``(D, D)`` the CLG's
    ``A``; prediction_offset ``(M, D)`` and prediction_icholesky ``(M, d, d)`` of
    ``g_s`` of the one-step prediction (eq. (6)); scale, kind (0 chi-square, 1 exp).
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
    """A view of :class:`~dbnoil.learner.qtable.QTable`'s arrays (written in place by an episode).

    states ``(C, d)``, values ``(C, A)``, visits ``(C,)`` with ``C`` the capacity;
    n ``(1,)`` the number of recorded states; head ``(prod(shape),)`` and next ``(C,)``
    the grid index's linked lists; origin ``(d,)``, cell and shape ``(d,)`` the grid
    (row-major cells); rho and rho2 the new-state threshold and its square;
    init_value of a new column.
    """

    states: np.ndarray
    values: np.ndarray
    visits: np.ndarray
    n: np.ndarray
    head: np.ndarray
    next: np.ndarray
    origin: np.ndarray
    cell: float
    shape: np.ndarray
    rho: float
    rho2: float
    init_value: float


class LearningParams(NamedTuple):
    """epsilon (eq. (8)); eta, gamma (eq. (11)); cost_column (0 ``P_dot``, 1 ``P_ddot``,
    2 ``R_hat``: the policy); update (0: eq. (11); 1: Q-learning); learn (update the table);
    diagnostics (also evaluate every action's cost at every step)."""

    epsilon: float
    eta: float
    gamma: float
    cost_column: int
    update: int
    learn: bool
    diagnostics: bool = False


class RewardParams(NamedTuple):
    """A :class:`~dbnoil.learner.rewards.RewardSpec` as arrays (see :meth:`RewardSpec.params`)."""

    kind: int
    outcome_rewards: np.ndarray
    grid: np.ndarray
    grid_origin: np.ndarray
    grid_cell: float
    grid_gx: int
    grid_gy: int
    scale: float
    shift: float
    discount: float  # the potential reward's gamma (kind 4)
    unit: float  # the potential reward's unit length (kind 4)


class Draws(NamedTuple):
    """The random numbers of one episode, ``(max_steps,)`` each: u_eps (explore when
    ``< epsilon``), rand_act (the random action), u_tie (greedy tie breaking)."""

    u_eps: np.ndarray
    rand_act: np.ndarray
    u_tie: np.ndarray


class EpisodeBuffers(NamedTuple):
    """Per-step outputs; the first ``n`` rows are written (``n + 1`` for positions).

    positions ``(T + 1, d)`` (row 0: the start, set by the caller); actions ``(T,)``;
    costs ``(T, 3)`` ``P_dot, P_ddot, R_hat``; rewards ``(T,)``; states ``(T,)`` the
    Q-table column acted from; clusters ``(T,)`` the activated cluster (eq. (5));
    best_costs ``(T,)`` the smallest cost of the policy any action would have had and
    chose_best ``(T,)`` whether the chosen action had it (written with diagnostics only).
    """

    positions: np.ndarray
    actions: np.ndarray
    costs: np.ndarray
    rewards: np.ndarray
    states: np.ndarray
    clusters: np.ndarray
    best_costs: np.ndarray
    chose_best: np.ndarray


class MJPFModel(NamedTuple):
    """The expert's parameters as the MJPF kernel takes them (:func:`dbnoil.expert.mjpf._model_arrays`).

    init_prob, init_cdf ``(M,)`` ``P(S_0)`` and its CDF; trans, trans_cdf ``(M, M)`` the TM
    and its row CDFs; means ``(M, D)``, covs and cov_chol ``(M, D, D)``, cov_logdet ``(M,)``
    the cluster Gaussians; a_r, a_c, a_v the non-zero entries (row, column, value) of the
    CLG's ``A``; offsets ``(M, D)`` ``B u_m``; noise ``(M, D, D)`` ``Q_m``; h_r, h_c, h_v
    those of ``H``; R ``(d, d)`` and logdet_R.
    """

    init_prob: np.ndarray
    init_cdf: np.ndarray
    trans: np.ndarray
    trans_cdf: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    cov_chol: np.ndarray
    cov_logdet: np.ndarray
    a_r: np.ndarray
    a_c: np.ndarray
    a_v: np.ndarray
    offsets: np.ndarray
    noise: np.ndarray
    h_r: np.ndarray
    h_c: np.ndarray
    h_v: np.ndarray
    R: np.ndarray
    logdet_R: float


class MJPFData(NamedTuple):
    """A batch for the MJPF kernel: z ``(T, d)`` the trajectories concatenated, starts
    ``(n + 1,)`` their offsets, u_trans ``(T, N)`` and u_res ``(T,)`` the uniforms,
    threshold the resampling threshold (a fraction of ``N``)."""

    z: np.ndarray
    starts: np.ndarray
    u_trans: np.ndarray
    u_res: np.ndarray
    threshold: float


class MJPFBuffers(NamedTuple):
    """The MJPF kernel's outputs per step (rows of the concatenated batch): post, pred,
    lam ``(T, M)``; fs ``(T, D)``; fc ``(T, D, D)``; sll, ess ``(T,)``; resampled
    ``(T,)`` bool; innov, maha, bhat, ddiv ``(T,)`` (see :class:`dbnoil.expert.mjpf.MJPFResult`)."""

    post: np.ndarray
    pred: np.ndarray
    lam: np.ndarray
    fs: np.ndarray
    fc: np.ndarray
    sll: np.ndarray
    ess: np.ndarray
    resampled: np.ndarray
    innov: np.ndarray
    maha: np.ndarray
    bhat: np.ndarray
    ddiv: np.ndarray


class GNGParams(NamedTuple):
    """GNG-U's parameters as its kernel takes them (:class:`dbnoil.config.GNGUConfig`):
    max_nodes, eps_b, eps_n (winner and neighbour steps), lam (insertion interval),
    alpha (error reduction at an insertion), decay, age_max, use_utility and k (the
    utility criterion ``E_max > k U_i``; off for plain GNG)."""

    max_nodes: int
    eps_b: float
    eps_n: float
    lam: int
    alpha: float
    decay: float
    age_max: int
    use_utility: bool
    k: float


class PolicyParams(NamedTuple):
    """A cloned policy as its compiled episode loop takes it (:mod:`dbnoil.baselines.cloning`).

    kind: 0 k-nearest neighbours, 1 a ReLU network. kNN: points ``(N, d)`` the
    demonstrated positions, labels ``(N,)`` their actions, k. Network: scale ``(d,)``
    (coordinate ``i`` of a position is divided by ``scale[i]``), w1 ``(d, h)``, b1
    ``(h,)``, w2 ``(h, h)``, b2 ``(h,)``, w3 ``(h, A)``, b3 ``(A,)``. n_actions ``A``.
    The fields of the other kind hold ``(1, 1)``-shaped placeholders.
    """

    kind: int
    points: np.ndarray
    labels: np.ndarray
    k: int
    n_actions: int
    scale: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    w3: np.ndarray
    b3: np.ndarray
