"""Maximum Entropy inverse reinforcement learning on a grid over the arena.

The paper compares its imitation learner with inverse reinforcement learning
(IRL) in Section III-C without saying which IRL. This module implements the
standard one, Maximum Entropy IRL (Ziebart, Maas, Bagnell and Dey 2008,
"Maximum Entropy Inverse Reinforcement Learning", AAAI), in numpy: the teacher's
demonstrations become paths on a grid of cells (:class:`GridMDP`,
:func:`demonstrations_to_cells`), :func:`maxent_irl` learns a reward per cell
whose MaxEnt path distribution matches the teacher's state visitation, and
:func:`irl_reward_spec` turns it into a ``"grid"``
:class:`~dbnoil.learner.oil.RewardSpec` for the online learner.

The model
---------
A path ``zeta = (s_0, ..., s_k)`` is a sequence of cells, each step one of the
:class:`GridMDP`'s deterministic moves, that ends at its first goal cell within
``horizon`` moves. MaxEnt IRL models the demonstrations as drawn from

    P(zeta | s_0, theta) = exp(sum_i r(s_i)) / Z(s_0),   r = features @ theta,

over all such paths from the same start (every visited cell's reward counts,
the start and the final goal cell included). The log-likelihood of the
demonstrations is concave in ``theta``; its gradient is the feature-matching gap
``f_expert - E_theta[f]`` (the empirical feature counts of the demonstrations
minus their expectation under the model).

Algorithm (Ziebart et al. 2008, Algorithm 1, in log space)

* Backward pass (soft value iteration over the finite horizon):
  ``V_T(s) = r(s)`` on goal cells and ``-inf`` elsewhere (a path must have
  reached the goal by then); for ``t < T``, ``V_t(g) = r(g)`` on goal cells
  (absorbing: the path ends there, no outgoing moves) and
  ``V_t(s) = r(s) + logsumexp_a V_{t+1}(s'(s, a))`` elsewhere, so that
  ``V_0(s_0) = log Z(s_0)``. The local policy is
  ``pi_t(a | s) = exp(r(s) + V_{t+1}(s'(s, a)) - V_t(s))``.
* Forward pass: ``D_0`` is the empirical distribution of the demonstrations'
  start cells; ``D_{t+1}(s') = sum_{s not goal, a} D_t(s) pi_t(a | s) [s'(s, a) = s']``
  (the mass that reaches a goal cell is counted there once and leaves). The
  expected visitation is ``sum_t D_t``.
* Gradient ``f_expert - E_pi[f] - l2 * (theta - mean(theta))`` (one-hot
  features; ``- l2 * theta`` with ``shrink_to="zero"``), ascended with Adam.
  ``log Z`` and the gradient come from the same two passes, so the
  log-likelihood is recorded at no extra cost.

Choices Ziebart et al. and the paper leave open
-----------------------------------------------
Grid and cell size
    Cells of side ``cell`` starting at ``(-L, -L)``, ``ceil(2L / cell)`` per axis,
    indexed row-major as ``cx * gy + cy`` with ``cx = floor((x - origin_x) / cell)``
    clipped to ``[0, gx - 1]`` (likewise ``cy``): the layout of
    :class:`~dbnoil.learner.oil.RewardSpec`'s ``"grid"`` reward and of
    ``dbnoil._kernels.episode.cell_of``. :meth:`GridMDP.from_world`'s default cell
    is 2 units, about two teacher steps (a 25 x 25 grid on the default arena).
Actions
    The 8 moves to the neighbouring cells, in the order of the learner's
    directions (E, NE, N, NW, W, SW, S, SE). A move that would leave the grid is
    *disallowed* (it has probability 0; a border cell has 5 moves, a corner 3),
    rather than turned into staying in place, which would give border cells
    spurious self-loops. A "stay" action is off by default (``stay=True`` adds it
    last): demonstrations collapse consecutive duplicate cells, so a stay is never
    demonstrated and could only add loops of zero demonstrated probability.
Terminal rule
    :meth:`GridMDP.from_world` makes the goal cells the cells whose centre lies
    within ``goal_radius`` of the goal (closed disk), plus the cell that contains
    the goal (so there is always one). On the default world with ``cell = 2`` this
    is the single cell ``[-1, 1]^2``; with ``cell = 1`` the four cells around the
    goal. Goal cells are absorbing terminals: a path ends at its first goal cell.
    A path must reach a goal cell within the horizon (``V_T = -inf`` elsewhere),
    as every demonstration does.
Fixed-horizon variant (no goal cell)
    ``GridMDP(..., goal_cells=(), stay=True)`` has no terminal cell: a path is
    any sequence of exactly ``T`` moves (``V_T = r`` everywhere; every path then
    visits ``T + 1`` cells, a stay counting as a visit), and the demonstrations
    are given as cell paths of exactly ``T`` moves, e.g. reaching a cell and
    staying there. Every feasible cell's reward, a goal's included, then enters
    the path probabilities (up to one constant common to all cells, which the
    L2 prior toward the mean fixes): a cell where the demonstrations linger is
    learned to have the highest raw reward, rather than being given it.
Demonstrations that end next to the goal
    The teacher stops inside the goal disk, which can lie partly outside the goal
    cells: :func:`demonstrations_to_cells` completes a path that never enters a
    goal cell by the straight line from its last cell to the nearest goal cell.
Horizon
    ``T`` moves, by default ``ceil(1.25 * M) + 2`` with ``M`` the most moves in a
    demonstration ("a bit above the longest demonstration"); ``T < M`` is an error
    (that demonstration would have probability zero).
Optimizer
    Adam (beta1 = 0.9, beta2 = 0.999, eps = 1e-8) from ``theta = 0`` with the
    step ``learning_rate / sqrt(1 + k / 50)`` at iteration ``k`` (a fixed,
    deterministic schedule); ``learning_rate = 0.3`` and ``iterations = 300`` by
    default (on the default teacher the gradient norm is then below 1e-6).
Regularization
    An L2 penalty of weight ``l2 = 1e-2``. With the default one-hot features it
    pulls each cell's reward toward the *mean* cell reward (a Gaussian prior
    around a common step cost learned from the data), not toward 0: the
    demonstrations are explained mostly by a uniform step cost near -3, and a
    prior at 0 would leave every cell that few model paths reach with a reward
    far *above* the cells the teacher crossed. Without any penalty the reward of
    a never-visited cell drifts to ``-inf``. ``shrink_to="zero"`` (the default
    for user features) is the usual ``l2 / 2 * |theta|^2``.
Rewards that no path probability depends on (the convention)
    With absorbing goal cells every path, demonstrated or modelled, visits
    exactly one goal cell exactly once, so adding a constant to the reward of
    every goal cell changes no path probability: the *level* of the goal reward
    is not identifiable, and the learned raw value there is whatever the L2
    prior leaves (about the mean reward). Nor does the reward of a cell that
    lies on no path from a demonstrated start to a goal cell within the horizon
    (:func:`feasible_cells`) matter. :attr:`IRLResult.reward` fixes both *by
    convention, after learning*: the best goal cell is given the highest reward
    of the other feasible cells (the goal region costs least), an infeasible
    cell the lowest. So "the goal has the highest ``IRLResult.reward``" holds by
    construction and says nothing about the data. What the data do determine is
    :attr:`IRLResult.raw_reward` (``features @ theta``) on the feasible non-goal
    cells, the soft values' differences between non-goal cells (a goal reward
    adds the same constant to all of them), the policy (the same under either
    reward) and the expected visitation. :attr:`IRLResult.values` and the policy
    are those of the raw reward. In the fixed-horizon variant the goal's reward
    is identifiable and only the infeasible cells are set by the convention.
What the learned reward looks like
    Shortest-path-like demonstrations into an absorbing goal are explained by a
    nearly uniform step cost (a negative reward per cell); the rest is cell by
    cell detail: cells on demonstrated paths get more than the cells that model
    paths would cross but the teacher does not. The reward does *not* increase
    steadily toward the goal (reaching the goal is what ends the cost); the soft
    value ``V_t``, the log of the sum over the remaining paths, does, and among
    the non-goal cells ``V_0`` is highest next to the goal.
Normalization for the learner
    :func:`irl_reward_spec` maps the reward to ``[-1, 0]`` by
    ``(r - max r) / (max r - min r)``. MaxEnt rewards are defined only up to the
    conventions above (and, for a learner with other dynamics, up to a
    constant), and the online learner's episodes end at the goal or at a time
    limit: a positive per-step reward would make an agent prefer to wander until
    the time limit rather than end its episode at the goal. With every cell's
    reward ``<= 0`` each step costs something and the goal region costs least,
    so reaching the goal (which ends the episode) is best.

Everything is vectorized: on the default 25 x 25 grid with 100 demonstrations of
the default teacher, the 300 iterations take under a second.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil._core.validation import finite_number, readonly
from dbnoil.baselines.grid_mdp import MOVES, GridMDP, check_cell_paths, demonstrations_to_cells
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.learner.rewards import RewardSpec

__all__ = [
    "MOVES",
    "GridMDP",
    "IRLResult",
    "backward_pass",
    "demonstrations_to_cells",
    "feasible_cells",
    "forward_pass",
    "irl_reward_spec",
    "log_likelihood_gradient",
    "maxent_irl",
    "normalized_reward",
]

_NEG_INF = -np.inf


# =============================================================== the passes
def backward_pass(mdp: GridMDP, reward: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Soft value iteration in log space over ``horizon`` moves.

    Parameters
    ----------
    mdp:
        The grid.
    reward:
        Reward per cell, ``(n_cells,)``.
    horizon:
        ``T``, the most moves a path may take (exactly ``T`` moves when the MDP
        has no goal cell).

    Returns
    -------
    values : numpy.ndarray
        ``(T + 1, n_cells)``: ``V_t(s)``, the log of the sum over paths from ``s``
        that reach a goal cell within ``T - t`` moves of ``exp(sum of rewards)``
        (``-inf`` where none does); with no goal cell, over all paths of exactly
        ``T - t`` moves (``V_T = r``).
    policy : numpy.ndarray
        ``(T, n_cells, n_actions)``: ``pi_t(a | s)`` for the move number ``t``.
        Rows of goal cells are zero (no outgoing move); rows of cells from which
        no goal is reachable in time are uniform over the valid moves (such cells
        are never reached from a cell with a finite value).
    """
    r = np.asarray(reward, dtype=np.float64)
    n, A = mdp.n_cells, mdp.n_actions
    goal = mdp.goal_mask
    nxt_ext = np.where(mdp.valid, mdp.next_state, n)  # index n holds -inf
    n_valid = mdp.valid.sum(axis=1)
    uniform = np.where(mdp.valid, 1.0 / np.maximum(n_valid, 1)[:, None], 0.0)
    values = np.empty((horizon + 1, n))
    policy = np.empty((horizon, n, A))
    v_ext = np.full(n + 1, _NEG_INF)
    # with no goal cell (the fixed-horizon variant) every cell may end a path
    values[horizon] = np.where(goal, r, _NEG_INF) if mdp.goal_cells else r
    with np.errstate(invalid="ignore", divide="ignore"):
        for t in range(horizon - 1, -1, -1):
            v_ext[:n] = values[t + 1]
            q = v_ext[nxt_ext]  # (n, A): V_{t+1}(s'), -inf for disallowed moves
            # a row-wise logsumexp with the shifted exponentials kept for the policy
            # (scipy.special.logsumexp computes the same; tests compare the two)
            qmax = q.max(axis=1)
            finite = np.isfinite(qmax)
            shift = np.where(finite, qmax, 0.0)
            e = np.exp(q - shift[:, None])
            total = e.sum(axis=1)
            values[t] = np.where(goal, r, r + shift + np.log(total))
            pol = np.where(finite[:, None], e / np.where(finite, total, 1.0)[:, None], uniform)
            pol[goal] = 0.0
            policy[t] = pol
    return values, policy


def forward_pass(mdp: GridMDP, policy: np.ndarray, start_distribution: np.ndarray) -> np.ndarray:
    """Visitation of each cell at each move number under ``policy``.

    Returns ``(T + 1, n_cells)``: ``D_t(s)``, the probability of being in ``s``
    after ``t`` moves (``D_0`` is ``start_distribution``). Mass that reaches a
    goal cell is counted there once and leaves (goal cells are absorbing
    terminals). The expected visitation is the sum over ``t``.
    """
    horizon = policy.shape[0]
    n = mdp.n_cells
    d = np.empty((horizon + 1, n))
    d[0] = start_distribution
    nxt = mdp.next_state.ravel()
    for t in range(horizon):
        w = d[t][:, None] * policy[t]  # goal rows of the policy are zero
        d[t + 1] = np.bincount(nxt, weights=w.ravel(), minlength=n)
    return d


def feasible_cells(mdp: GridMDP, starts: Any, horizon: int) -> np.ndarray:
    """Cells that lie on some path from one of ``starts`` to a goal cell within ``horizon`` moves.

    (With no goal cell: on some path of exactly ``horizon`` moves from one of
    ``starts``.) The reward of any other cell enters no path probability: it is
    not identifiable.
    Returns a ``(n_cells,)`` bool array.
    """
    n = mdp.n_cells
    nxt, valid, goal = mdp.next_state, mdp.valid, mdp.goal_mask
    # can[t]: a goal cell is reachable from s within horizon - t moves (with no
    # goal cell: some path of exactly horizon - t moves starts at s)
    can = np.empty((horizon + 1, n), dtype=bool)
    can[horizon] = goal if mdp.goal_cells else True
    for t in range(horizon - 1, -1, -1):
        can[t] = goal | np.any(valid & can[t + 1][nxt], axis=1)
    at = np.zeros(n, dtype=bool)
    at[np.asarray(starts, dtype=np.int64)] = True
    on_path = at & can[0]
    for t in range(1, horizon + 1):
        moving = at & can[t - 1] & ~goal
        at = np.zeros(n, dtype=bool)
        at[nxt[valid & moving[:, None]]] = True
        on_path |= at & can[t]
    return on_path


# =============================================================== the result
@dataclass(frozen=True, eq=False)
class IRLResult:
    """What :func:`maxent_irl` learned.

    Attributes
    ----------
    theta : numpy.ndarray
        Feature weights ``(k,)`` (``k = n_cells`` for the one-hot default).
    reward : numpy.ndarray
        Reward per cell ``(n_cells,)`` *after the convention* (what
        :func:`normalized_reward` and :func:`irl_reward_spec` use):
        :attr:`raw_reward` on the feasible non-goal cells
        (:func:`feasible_cells`); the reachable goal cells shifted by a common
        constant so that the best one has the highest of those rewards (an
        unreachable goal cell gets that highest reward); the infeasible non-goal
        cells set to the lowest of them. None of these changes alters any path
        probability (see the module's notes). That the goal cells hold the top
        reward is therefore *set*, not learned: with absorbing goal cells the
        data say nothing about their level.
    raw_reward : numpy.ndarray
        ``(n_cells,)`` ``features @ theta`` as learned, before any convention:
        the reward :attr:`values` and :attr:`policy` are computed from. Where
        it differs from :attr:`reward` (goal cells, infeasible cells) its value
        is whatever the optimizer and the L2 prior left (typically the mean
        reward), not evidence.
    policy : numpy.ndarray
        ``(horizon, n_cells, n_actions)`` MaxEnt policy ``pi_t(a | s)`` (the
        actions are :attr:`GridMDP.moves`).
    expected_visitation : numpy.ndarray
        ``(n_cells,)`` expected visits per path under the policy from the
        empirical start distribution.
    expert_visitation : numpy.ndarray
        ``(n_cells,)`` mean visits per demonstration.
    history : dict of numpy.ndarray
        Per iteration, entry 0 at the start and entry ``k`` after ``k`` updates
        (``iterations + 1`` entries): ``"gap"``, the feature-matching gap
        ``max |f_expert - E[f]|``; ``"gap_l1"``, ``sum |f_expert - E[f]|``;
        ``"grad_norm"``, the Euclidean norm of the regularised gradient;
        ``"log_likelihood"``, the mean log-likelihood of a demonstration.
    mdp : GridMDP
        The grid.
    horizon : int
        ``T``, in moves.
    start_distribution : numpy.ndarray
        ``(n_cells,)`` empirical distribution of the start cells.
    values : numpy.ndarray
        ``(horizon + 1, n_cells)`` soft values ``V_t`` of the raw reward
        ``features @ theta`` (``V_0(s) = log Z(s)``).
    feasible : numpy.ndarray
        ``(n_cells,)`` bool, :func:`feasible_cells` of the demonstrated starts.
    """

    theta: np.ndarray
    reward: np.ndarray
    policy: np.ndarray
    expected_visitation: np.ndarray
    expert_visitation: np.ndarray
    history: dict[str, np.ndarray]
    mdp: GridMDP
    horizon: int
    start_distribution: np.ndarray
    values: np.ndarray
    feasible: np.ndarray
    raw_reward: np.ndarray

    @property
    def gap(self) -> float:
        """The final feature-matching gap ``max |f_expert - E[f]|``."""
        return float(self.history["gap"][-1])

    def reward_grid(self) -> np.ndarray:
        """The reward as a ``(gx, gy)`` array (``[cx, cy]``)."""
        return self.reward.reshape(self.mdp.shape)


# ================================================================ learning
def log_likelihood_gradient(
    mdp: GridMDP,
    cell_paths: Sequence[Any],
    theta: Any,
    *,
    features: Any = None,
    horizon: int,
) -> tuple[float, np.ndarray]:
    """The mean log-likelihood of the demonstrations under ``theta`` and its gradient.

    ``log P(zeta | s_0) = sum_i r(s_i) - log Z(s_0)`` with ``r = features @ theta``
    (one-hot features when ``None``), averaged over the paths; the gradient is the
    feature-matching gap ``f_expert - E_theta[f]`` (Ziebart et al. 2008), from one
    backward and one forward pass. :func:`maxent_irl` ascends this gradient (less its
    L2 penalty) and records the same log-likelihood in its history.

    Raises
    ------
    DataFormatError
        A path that :func:`~dbnoil.baselines.grid_mdp.check_cell_paths` refuses.
    ConfigError
        ``theta`` or ``features`` of the wrong shape.
    """
    paths = check_cell_paths(mdp, cell_paths)
    n = mdp.n_cells
    feats = None if features is None else np.asarray(features, dtype=np.float64)
    k = n if feats is None else feats.shape[1]
    th = np.asarray(theta, dtype=np.float64)
    if th.shape != (k,) or (feats is not None and feats.shape[0] != n):
        raise ConfigError(f"theta must have shape ({k},) for features of {k} columns")
    r = th if feats is None else feats @ th
    visits = np.bincount(np.concatenate(paths), minlength=n) / len(paths)
    starts = np.array([int(p[0]) for p in paths])
    start = np.bincount(starts, minlength=n) / len(paths)
    values, policy = backward_pass(mdp, r, int(horizon))
    expected = forward_pass(mdp, policy, start).sum(axis=0)
    ll = float(visits @ r - values[0, starts].mean())
    diff = visits - expected
    return ll, (diff if feats is None else feats.T @ diff)


def maxent_irl(
    mdp: GridMDP,
    cell_paths: Sequence[Any],
    *,
    features: Any = None,
    horizon: int | None = None,
    iterations: int = 300,
    learning_rate: float = 0.3,
    l2: float = 1e-2,
    seed: SeedLike = None,
    validate: bool = True,
    shrink_to: Literal["mean", "zero"] | None = None,
) -> IRLResult:
    """Maximum Entropy IRL (Ziebart et al. 2008) from demonstrated cell paths.

    Parameters
    ----------
    mdp:
        The grid.
    cell_paths:
        One path of cell indices per demonstration (e.g. from
        :func:`demonstrations_to_cells`): legal moves, ending at the first goal
        cell.
    features:
        ``None`` (one-hot per cell: the reward is ``theta``), or a
        ``(n_cells, k)`` finite array: ``reward = features @ theta``.
    horizon:
        ``T``, the most moves a modelled path may take; default
        ``ceil(1.25 * M) + 2`` with ``M`` the most moves of a demonstration.
        With no goal cell (the fixed-horizon variant) every path takes exactly
        ``T`` moves, by default ``M``.
    iterations:
        Number of Adam updates (``>= 0``).
    learning_rate:
        Adam's initial step; iteration ``k`` uses ``learning_rate / sqrt(1 + k / 50)``.
    l2:
        Weight of the L2 penalty (``>= 0``): ``l2 / 2 * |theta - mean(theta)|^2``
        or ``l2 / 2 * |theta|^2``, see ``shrink_to``.
    seed:
        ``None`` (default): ``theta`` starts at zero and nothing is random. A seed
        or generator starts it at ``N(0, 0.01^2)`` draws instead.
    validate:
        Check that every path's moves are legal and that it ends at (and only
        at) its first goal cell. ``False`` skips these checks (not the index
        range): the caller vouches for the paths.
    shrink_to:
        Where the L2 penalty pulls ``theta``: ``"mean"`` (its mean: the default
        for one-hot features, see the module's notes) or ``"zero"`` (the default
        for user features).

    Returns
    -------
    IRLResult
        Its :attr:`~IRLResult.raw_reward` is ``features @ theta``; its
        :attr:`~IRLResult.reward` is the same with the rewards the data cannot
        determine fixed by convention (see the module's notes).

    Raises
    ------
    DataFormatError
        If there is no path, a path is empty, not integer, leaves the grid, or
        (with ``validate``) makes an illegal move or does not end at a goal cell,
        or, with no goal cell, does not take exactly ``horizon`` moves.
    ConfigError
        If ``features``, ``horizon``, ``iterations``, ``learning_rate`` or
        ``l2`` are invalid, ``horizon`` is shorter than a demonstration, or
        ``seed`` is not a seed.

    Examples
    --------
    Ten demonstrations along the bottom row of a 4 x 2 grid into the goal cell at
    its east end: the cells they cross are learned to cost less than the row
    above, which no demonstration visits.

    >>> from dbnoil.baselines.irl import GridMDP, maxent_irl
    >>> mdp = GridMDP(shape=(4, 2), cell=1.0, goal_cells=(6,))
    >>> result = maxent_irl(mdp, [[0, 2, 4, 6]] * 10, iterations=100)
    >>> bottom, top = result.raw_reward[[0, 2, 4]], result.raw_reward[[1, 3, 5]]
    >>> bool(bottom.min() > top.max())
    True
    >>> result.gap < 0.05
    True
    """
    if not isinstance(mdp, GridMDP):
        raise ConfigError(f"mdp must be a GridMDP, got {type(mdp).__name__}")
    paths = check_cell_paths(mdp, cell_paths, validate=validate)
    n = mdp.n_cells
    longest = max(len(p) - 1 for p in paths)
    if horizon is None:
        horizon = math.ceil(1.25 * longest) + 2 if mdp.goal_cells else longest
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ConfigError(f"horizon must be a positive integer, got {horizon!r}")
    horizon = int(horizon)
    if horizon < longest:
        raise ConfigError(
            f"horizon {horizon} is shorter than the longest demonstration ({longest} moves): "
            f"that demonstration would have probability zero"
        )
    if not mdp.goal_cells:
        for i, p in enumerate(paths):
            if len(p) - 1 != horizon:
                raise DataFormatError(
                    f"with no goal cell every path must take exactly horizon = {horizon} "
                    f"moves, this one takes {len(p) - 1} (pad it with stays, stay=True)",
                    trajectory=i,
                    field="cell_paths",
                )
    if (
        isinstance(iterations, bool)
        or not isinstance(iterations, (int, np.integer))
        or iterations < 0
    ):
        raise ConfigError(f"iterations must be an integer >= 0, got {iterations!r}")
    lr = finite_number("learning_rate", learning_rate, positive=True)
    l2 = finite_number("l2", l2)
    if shrink_to is None:
        shrink_to = "mean" if features is None else "zero"
    if shrink_to not in ("mean", "zero"):
        raise ConfigError(f"shrink_to must be 'mean', 'zero' or None, got {shrink_to!r}")

    if features is None:
        feats = None
        k = n
    else:
        try:
            feats = np.array(features, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError("features must be a numeric (n_cells, k) array") from None
        if feats.ndim != 2 or feats.shape[0] != n or feats.shape[1] < 1:
            raise ConfigError(
                f"features must have shape (n_cells, k) = ({n}, k), got {feats.shape}"
            )
        if not np.all(np.isfinite(feats)):
            raise ConfigError("features must be finite")
        k = feats.shape[1]

    n_paths = len(paths)
    counts = np.bincount(np.concatenate(paths), minlength=n).astype(np.float64)
    expert_visitation = counts / n_paths
    start = np.bincount([int(p[0]) for p in paths], minlength=n) / n_paths
    starts = np.array([int(p[0]) for p in paths])

    def to_features(v: np.ndarray) -> np.ndarray:
        return v if feats is None else feats.T @ v

    def to_reward(th: np.ndarray) -> np.ndarray:
        return th if feats is None else feats @ th

    f_expert = to_features(expert_visitation)
    center = shrink_to == "mean"

    def evaluate(th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        r = to_reward(th)
        values, policy = backward_pass(mdp, r, horizon)
        visit = forward_pass(mdp, policy, start).sum(axis=0)
        # mean log-likelihood: sum of the path's rewards minus log Z(start)
        ll = float(expert_visitation @ r - values[0, starts].mean())
        return r, values, policy, visit, ll

    if seed is None:
        theta = np.zeros(k)
    else:
        theta = as_generator(seed).normal(0.0, 0.01, size=k)
    m = np.zeros(k)
    v = np.zeros(k)
    b1, b2, eps = 0.9, 0.999, 1e-8
    hist: dict[str, list[float]] = {"gap": [], "gap_l1": [], "grad_norm": [], "log_likelihood": []}
    for it in range(iterations + 1):
        r, values, policy, visit, ll = evaluate(theta)
        diff = f_expert - to_features(visit)
        grad = diff - l2 * (theta - theta.mean() if center else theta)
        hist["gap"].append(float(np.max(np.abs(diff))))
        hist["gap_l1"].append(float(np.sum(np.abs(diff))))
        hist["grad_norm"].append(float(np.linalg.norm(grad)))
        hist["log_likelihood"].append(ll)
        if it == iterations:
            break
        m = b1 * m + (1 - b1) * grad
        v = b2 * v + (1 - b2) * grad * grad
        m_hat = m / (1 - b1 ** (it + 1))
        v_hat = v / (1 - b2 ** (it + 1))
        step = lr / math.sqrt(1.0 + it / 50.0)
        theta = theta + step * m_hat / (np.sqrt(v_hat) + eps)

    raw_reward = np.array(r, dtype=np.float64)
    reward = raw_reward.copy()
    goal = mdp.goal_mask
    feasible = feasible_cells(mdp, starts, horizon)
    inner = feasible & ~goal
    if np.any(inner):
        top, bottom = reward[inner].max(), reward[inner].min()
        reached = goal & feasible
        if np.any(reached):
            # (x - max) + top: exactly top for the best goal cell
            reward[reached] = (reward[reached] - reward[reached].max()) + top
        reward[goal & ~feasible] = top
        reward[~goal & ~feasible] = bottom
    return IRLResult(
        theta=readonly(theta),
        reward=readonly(reward),
        raw_reward=readonly(raw_reward),
        policy=readonly(policy),
        expected_visitation=readonly(visit),
        expert_visitation=readonly(expert_visitation),
        history={key: readonly(np.array(val)) for key, val in hist.items()},
        mdp=mdp,
        horizon=horizon,
        start_distribution=readonly(start),
        values=readonly(values),
        feasible=readonly(feasible),
    )


# ============================================================ for the learner
def normalized_reward(result: IRLResult) -> np.ndarray:
    """``result.reward`` mapped to ``[-1, 0]`` by ``(r - max r) / (max r - min r)``.

    A constant reward maps to zeros. See the module's notes for why the
    learner's reward must be non-positive.
    """
    r = np.asarray(result.reward, dtype=np.float64)
    lo, hi = float(r.min()), float(r.max())
    if hi - lo <= 0:
        return np.zeros_like(r)
    return (r - hi) / (hi - lo)


def irl_reward_spec(result: IRLResult, name: str = "IRL") -> RewardSpec:
    """A ``"grid"`` :class:`~dbnoil.learner.oil.RewardSpec` from a learned reward.

    The grid is :func:`normalized_reward` (in ``[-1, 0]``: every step costs
    something, the goal region least), with the MDP's origin, cell and shape,
    and the ``"q_learning"`` update (the probabilistic update needs rewards in
    ``[0, 1]``). The outcome rewards are left at their defaults.
    """
    if not isinstance(result, IRLResult):
        raise ConfigError(f"result must be an IRLResult, got {type(result).__name__}")
    mdp = result.mdp
    return RewardSpec(
        kind="grid",
        update="q_learning",
        grid=normalized_reward(result),
        grid_origin=mdp.origin,
        grid_cell=mdp.cell,
        grid_shape=mdp.shape,
        name=name,
    )
