"""The IRL baseline's reward variants, and how reproducible a learned reward is.

:func:`dbnoil.baselines.irl.maxent_irl` learns ``reward = features @ theta`` on a
:class:`~dbnoil.baselines.grid_mdp.GridMDP`. With the default one-hot features (a free
reward per cell) the reward of a cell is evidence only where the demonstrations and
the model's paths pass; two demonstration sets of the same teacher give grids that
barely correlate, and a learner rewarded by such a grid meets noise wherever it
strays. The variants of :data:`IRL_REWARDS` regularise the reward by its features, so
that what is learned from some cells carries over to their neighbours:

``"cells"``
    One-hot features (a free reward per cell), the L2 prior pulling each cell toward
    the mean cell reward (weight ``1e-2``): the reward the baseline always had.
``"smoothed1"``, ``"smoothed2"``
    Gaussian kernel features ``K[i, j] = exp(-|c_i - c_j|^2 / (2 (b * cell)^2))``
    over the cell centres ``c`` (bandwidth ``b`` = 1 or 2 cells), so that
    ``reward = K @ theta`` is smooth at the scale of ``b`` cells; the L2 prior on
    ``theta`` pulls toward its mean (weight ``1e-2``). The bandwidth is the
    regularisation: a wider kernel shares more of the evidence between cells.
``"goal"``
    Features that generalise over the whole arena (:func:`goal_features`): a
    constant (the step cost), the distance from the cell's centre to the nearest
    goal and its square, both in units of the largest such distance on the grid;
    the L2 prior pulls ``theta`` toward zero (weight ``1e-2``). Three numbers
    describe the reward, so every demonstration informs every cell.

The reward is a reward of states (cells), as MaxEnt IRL on the grid defines it: a
heading to the goal, a feature of a state *and* a move, is not one of them.

Which variant the IRL method uses, with its discount and learning rate, is chosen
by the same tuning protocol as every method's (:mod:`dbnoil.experiments.tuning`;
the ``irl_reward`` hyperparameter of
:class:`~dbnoil.baselines.hyperparameters.Hyperparameters`).

Reproducibility (:func:`reward_agreement`, :func:`agreement_table`): the Pearson and
Spearman correlations of two learned rewards over the cells where both are evidence
(feasible for both demonstration sets, :func:`~dbnoil.baselines.irl.feasible_cells`,
and not a goal cell, whose level no path probability depends on).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np

from dbnoil.baselines.grid_mdp import GridMDP, demonstrations_to_cells
from dbnoil.baselines.irl import IRLResult, maxent_irl
from dbnoil.config import WorldConfig
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError

__all__ = [
    "IRL_REWARDS",
    "AgreementRow",
    "IRLReward",
    "agreement_of",
    "agreement_table",
    "comparable",
    "fit_irl_reward",
    "gaussian_features",
    "goal_features",
    "irl_features",
    "reward_agreement",
]

#: The IRL reward variants (see the module's notes), in the tuning grid's order.
IRLReward = Literal["cells", "smoothed1", "smoothed2", "goal"]
IRL_REWARDS: tuple[str, ...] = get_args(IRLReward)
#: The L2 weight of every variant.
IRL_L2 = 1e-2


def check_irl_reward(variant: Any) -> str:
    """``variant`` if it is one of :data:`IRL_REWARDS`, else a :class:`ConfigError`."""
    if not isinstance(variant, str) or variant not in IRL_REWARDS:
        raise ConfigError(f"irl_reward must be one of {list(IRL_REWARDS)}, got {variant!r}")
    return variant


def goal_features(mdp: GridMDP, goals: Sequence[Sequence[float]]) -> np.ndarray:
    """``(n_cells, 3)``: 1, ``u`` and ``u^2`` per cell, ``u = d / max d``.

    ``d`` is the distance from the cell's centre to the nearest of ``goals`` and
    ``max d`` its largest value over the grid (1 when every centre is a goal).

    Examples
    --------
    A 3 x 1 grid of unit cells with the goal at the centre of the last cell:
    the distances are 2, 1 and 0.

    >>> from dbnoil.baselines.grid_mdp import GridMDP
    >>> from dbnoil.baselines.irl_rewards import goal_features
    >>> goal_features(GridMDP(shape=(3, 1), cell=1.0, goal_cells=(2,)), [(2.5, 0.5)])
    array([[1.  , 1.  , 1.  ],
           [1.  , 0.5 , 0.25],
           [1.  , 0.  , 0.  ]])
    """
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
    c = mdp.cell_centers()
    d = np.sqrt(((c[:, None, :] - g[None, :, :]) ** 2).sum(axis=-1)).min(axis=1)
    top = float(d.max())
    u = d / top if top > 0 else np.zeros_like(d)
    return np.column_stack((np.ones_like(u), u, u * u))


def gaussian_features(mdp: GridMDP, bandwidth: float) -> np.ndarray:
    """``(n_cells, n_cells)``: ``exp(-|c_i - c_j|^2 / (2 (bandwidth * cell)^2))``.

    ``c`` are the cell centres and ``bandwidth`` is in cells (``> 0``).
    """
    if not (isinstance(bandwidth, (int, float)) and math.isfinite(bandwidth) and bandwidth > 0):
        raise ConfigError(f"bandwidth must be a finite number > 0, got {bandwidth!r}")
    c = mdp.cell_centers()
    sq = ((c[:, None, :] - c[None, :, :]) ** 2).sum(axis=-1)
    return np.exp(-sq / (2.0 * (bandwidth * mdp.cell) ** 2))


def irl_features(
    variant: IRLReward, mdp: GridMDP, goals: Sequence[Sequence[float]]
) -> tuple[np.ndarray | None, Literal["mean", "zero"]]:
    """The features of ``variant`` (``None``: one-hot) and where its L2 prior pulls."""
    check_irl_reward(variant)
    if variant == "cells":
        return None, "mean"
    if variant == "goal":
        return goal_features(mdp, goals), "zero"
    return gaussian_features(mdp, float(variant[len("smoothed") :])), "mean"


def fit_irl_reward(
    demos: Demonstrations,
    world: WorldConfig,
    variant: IRLReward = "cells",
    *,
    cell: float = 2.0,
    iterations: int = 150,
) -> IRLResult:
    """MaxEnt IRL (:func:`~dbnoil.baselines.irl.maxent_irl`) of ``variant`` from ``demos``.

    The grid is :meth:`GridMDP.from_world` of ``world`` with cells of side ``cell``;
    ``"cells"`` is exactly the reward :func:`~dbnoil.baselines.irl.maxent_irl` learns
    by default.

    Raises
    ------
    ConfigError
        An unknown variant, or what :func:`~dbnoil.baselines.irl.maxent_irl` refuses.

    Examples
    --------
    >>> import dbnoil
    >>> from dbnoil.baselines.irl_rewards import fit_irl_reward
    >>> demos = dbnoil.simulate_demonstrations(20, seed=0)
    >>> res = fit_irl_reward(demos, dbnoil.Config().world, "goal", iterations=100)
    >>> res.theta.shape
    (3,)
    """
    mdp = GridMDP.from_world(world, cell)
    paths = demonstrations_to_cells(demos, mdp)
    feats, shrink = irl_features(variant, mdp, world.goals)
    return maxent_irl(
        mdp, paths, features=feats, iterations=iterations, l2=IRL_L2, shrink_to=shrink
    )


# ============================================================ reproducibility
def _ranks(x: np.ndarray) -> np.ndarray:
    """Average ranks (ties share the mean of their positions), from 1."""
    order = np.argsort(x, kind="stable")
    xs = x[order]
    ranks = np.empty(len(x))
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    da, db = a - a.mean(), b - b.mean()
    den = math.sqrt(float(da @ da) * float(db @ db))
    return min(1.0, max(-1.0, float(da @ db) / den)) if den > 0 else math.nan


def reward_agreement(
    a: IRLResult | np.ndarray,
    b: IRLResult | np.ndarray,
    cells: np.ndarray | None = None,
) -> tuple[float, float, int]:
    """Pearson and Spearman correlations of two rewards, and the number of cells compared.

    Parameters
    ----------
    a, b:
        Two learned rewards: :class:`~dbnoil.baselines.irl.IRLResult` (their
        :attr:`~dbnoil.baselines.irl.IRLResult.raw_reward`, compared over the cells
        feasible for both and not goal cells) or ``(n_cells,)`` arrays.
    cells:
        A bool mask of the cells to compare (every cell by default for arrays;
        with results, further restricts the cells above).

    Returns
    -------
    tuple
        ``(pearson, spearman, n)``; a correlation is NaN where either reward is
        constant over the cells, or fewer than 3 cells remain.

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.baselines.irl_rewards import reward_agreement
    >>> p, s, n = reward_agreement(np.array([1.0, 2.0, 4.0]), np.array([0.0, 1.0, 9.0]))
    >>> round(p, 4), s, n
    (0.9732, 1.0, 3)
    """
    mask = None
    if isinstance(a, IRLResult) and isinstance(b, IRLResult):
        if a.mdp.shape != b.mdp.shape:
            raise ConfigError("the two rewards are on different grids")
        goal = a.mdp.goal_mask | b.mdp.goal_mask
        mask = a.feasible & b.feasible & ~goal
        ra, rb = np.asarray(a.raw_reward), np.asarray(b.raw_reward)
    elif isinstance(a, IRLResult) or isinstance(b, IRLResult):
        raise ConfigError("compare two IRLResults or two arrays")
    else:
        ra, rb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        if ra.shape != rb.shape or ra.ndim != 1:
            raise ConfigError(
                f"the rewards must be two arrays of one shape, got {ra.shape}, {rb.shape}"
            )
    if cells is not None:
        c = np.asarray(cells, dtype=bool)
        if c.shape != ra.shape:
            raise ConfigError(f"cells must be a bool mask of shape {ra.shape}, got {c.shape}")
        mask = c if mask is None else mask & c
    if mask is not None:
        ra, rb = ra[mask], rb[mask]
    n = int(ra.size)
    if n < 3:
        return math.nan, math.nan, n
    return _pearson(ra, rb), _pearson(_ranks(ra), _ranks(rb)), n


@dataclass(frozen=True)
class AgreementRow:
    """The agreement of one variant's rewards over every pair of demonstration sets.

    ``pearson`` and ``spearman`` hold ``(median, min, max)`` over the pairs; ``cells``
    is the median number of cells a pair compares.
    """

    variant: str
    n_sets: int
    n_pairs: int
    pearson: tuple[float, float, float]
    spearman: tuple[float, float, float]
    cells: float


def _summary(v: Sequence[float]) -> tuple[float, float, float]:
    x = np.asarray(v, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    return (float(np.median(x)), float(x.min()), float(x.max()))


def agreement_table(variant: str, results: Sequence[IRLResult]) -> AgreementRow:
    """:func:`reward_agreement` over every pair of ``results`` (one per demonstration set).

    Examples
    --------
    Two identical demonstration sets agree perfectly:

    >>> import dbnoil
    >>> from dbnoil.baselines.irl_rewards import agreement_table, fit_irl_reward
    >>> demos = dbnoil.simulate_demonstrations(15, seed=3)
    >>> res = fit_irl_reward(demos, dbnoil.Config().world, iterations=30)
    >>> row = agreement_table("cells", [res, res])
    >>> row.n_pairs, row.pearson[0], row.spearman[0]
    (1, 1.0, 1.0)
    """
    if len({r.mdp.shape for r in results}) > 1:
        raise ConfigError("the rewards are on different grids")
    return agreement_of(variant, [comparable(r) for r in results])


def comparable(result: IRLResult) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`reward_agreement` compares of a learned reward: its raw reward and the
    cells it is compared on (feasible, not a goal cell)."""
    return np.asarray(result.raw_reward), np.asarray(result.feasible & ~result.mdp.goal_mask)


def agreement_of(variant: str, sets: Sequence[tuple[np.ndarray, np.ndarray]]) -> AgreementRow:
    """:func:`agreement_table` from each set's :func:`comparable` arrays (the same pairs,
    cells and correlations; what a worker process sends back instead of the whole fit)."""
    if len(sets) < 2:
        raise ConfigError(f"the agreement needs at least 2 rewards, got {len(sets)}")
    got = [
        reward_agreement(ra, rb, cells=ma & mb)
        for (ra, ma), (rb, mb) in itertools.combinations(sets, 2)
    ]
    return AgreementRow(
        variant=variant,
        n_sets=len(sets),
        n_pairs=len(got),
        pearson=_summary([g[0] for g in got]),
        spearman=_summary([g[1] for g in got]),
        cells=float(np.median([g[2] for g in got])),
    )
