"""IRL's reward variants and the reproducibility figure of a learned reward."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dbnoil
from dbnoil.baselines.grid_mdp import GridMDP, demonstrations_to_cells
from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.baselines.irl import maxent_irl
from dbnoil.baselines.irl_rewards import (
    IRL_REWARDS,
    agreement_table,
    fit_irl_reward,
    gaussian_features,
    goal_features,
    irl_features,
    reward_agreement,
)
from dbnoil.config import Config
from dbnoil.errors import ConfigError


@pytest.fixture(scope="module")
def demo_sets() -> list[dbnoil.Demonstrations]:
    return [dbnoil.simulate_demonstrations(30, seed=s) for s in (11, 12, 13)]


# ------------------------------------------------------------------ the features
def test_goal_features_by_hand() -> None:
    """A 3 x 3 grid of unit cells with the goal at the centre: corners at sqrt(2), edges at 1."""
    mdp = GridMDP(shape=(3, 3), cell=1.0, goal_cells=(4,))
    f = goal_features(mdp, [(1.5, 1.5)])
    corner, edge = 1.0, 1.0 / math.sqrt(2.0)  # u = d / max d
    u = np.array([corner, edge, corner, edge, 0.0, edge, corner, edge, corner])
    np.testing.assert_allclose(f, np.column_stack((np.ones(9), u, u * u)), rtol=1e-15)
    # the reward is 1 * a + u * b + u^2 * c: by hand for theta = (-1, -2, 0.5)
    r = f @ np.array([-1.0, -2.0, 0.5])
    assert math.isclose(r[0], -1.0 - 2.0 + 0.5)
    assert math.isclose(r[1], -1.0 - 2.0 / math.sqrt(2.0) + 0.5 / 2.0)
    assert r[4] == -1.0
    # two goals: the distance is to the nearer one
    two = goal_features(mdp, [(0.5, 0.5), (2.5, 2.5)])
    assert two[0, 1] == 0.0 and two[8, 1] == 0.0 and two[2, 1] == 1.0


def test_the_goal_reward_is_the_features_times_theta(demo_sets) -> None:
    world = Config().world
    res = fit_irl_reward(demo_sets[0], world, "goal", iterations=60)
    a, b, c = res.theta
    centres = res.mdp.cell_centers()
    d = np.hypot(centres[:, 0] - world.goal[0], centres[:, 1] - world.goal[1])
    u = d / d.max()
    np.testing.assert_allclose(res.raw_reward, a + b * u + c * u * u, rtol=1e-12, atol=1e-12)
    # a cost per step that grows away from the goal: the goal's neighbourhood costs least
    inner = res.feasible & ~res.mdp.goal_mask
    near = inner & (d < 6.0)
    far = inner & (d > 18.0)
    assert res.raw_reward[near].min() > res.raw_reward[far].max()


def test_gaussian_features() -> None:
    mdp = GridMDP(shape=(4, 3), cell=2.0, goal_cells=(0,))
    k = gaussian_features(mdp, 1.0)
    np.testing.assert_array_equal(np.diag(k), 1.0)
    np.testing.assert_allclose(k, k.T, rtol=0, atol=0)
    # neighbours one cell apart: exp(-1 / 2); diagonal neighbours: exp(-1)
    assert math.isclose(k[0, 1], math.exp(-0.5), rel_tol=1e-15)
    assert math.isclose(k[0, 4], math.exp(-1.0), rel_tol=1e-15)
    assert math.isclose(gaussian_features(mdp, 2.0)[0, 1], math.exp(-1 / 8), rel_tol=1e-15)
    with pytest.raises(ConfigError, match="bandwidth"):
        gaussian_features(mdp, 0.0)


def test_every_variant_has_features_and_a_prior() -> None:
    mdp = GridMDP.from_world(Config().world, 2.0)
    assert irl_features("cells", mdp, [(0.0, 0.0)]) == (None, "mean")
    for v in IRL_REWARDS[1:]:
        f, shrink = irl_features(v, mdp, [(0.0, 0.0)])  # type: ignore[arg-type]
        assert f is not None and f.shape[0] == mdp.n_cells
        assert shrink == ("zero" if v == "goal" else "mean")
    with pytest.raises(ConfigError, match="irl_reward must be one of"):
        irl_features("smooth", mdp, [(0.0, 0.0)])  # type: ignore[arg-type]


def test_the_cells_variant_is_the_worlds_reward_bit_for_bit(demo_sets) -> None:
    world = Config().world
    got = fit_irl_reward(demo_sets[0], world, "cells", iterations=40)
    mdp = GridMDP.from_world(world, 2.0)
    want = maxent_irl(mdp, demonstrations_to_cells(demo_sets[0], mdp), iterations=40)
    np.testing.assert_array_equal(got.raw_reward, want.raw_reward)
    np.testing.assert_array_equal(got.reward, want.reward)


def test_smoothing_makes_the_reward_reproducible(demo_sets) -> None:
    """The free per-cell reward of two demonstration sets barely agrees; the smoothed and
    the goal-feature rewards agree far better (the figure the reproduction reports)."""
    world = Config().world
    rows = {}
    for v in IRL_REWARDS:
        res = [fit_irl_reward(d, world, v, iterations=60) for d in demo_sets]  # type: ignore[arg-type]
        rows[v] = agreement_table(v, res)
        assert rows[v].n_sets == 3 and rows[v].n_pairs == 3
    assert rows["cells"].pearson[0] < 0.5
    assert rows["smoothed1"].pearson[0] > rows["cells"].pearson[0] + 0.2
    assert rows["goal"].pearson[0] > 0.95


# ------------------------------------------------------------------ agreement
def test_identical_demonstration_sets_agree_perfectly(demo_sets) -> None:
    world = Config().world
    for v in ("cells", "goal"):
        a = fit_irl_reward(demo_sets[1], world, v, iterations=30)  # type: ignore[arg-type]
        b = fit_irl_reward(demo_sets[1], world, v, iterations=30)  # type: ignore[arg-type]
        p, s, n = reward_agreement(a, b)
        assert (p, s) == (1.0, 1.0)
        # the cells compared: feasible for both, goal cells aside
        assert n == int((a.feasible & ~a.mdp.goal_mask).sum())


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(-4, 4), min_size=3, max_size=30).flatmap(
        lambda a: st.tuples(st.just(a), st.lists(st.integers(-4, 4), min_size=len(a), max_size=len(a)))
    )
)
def test_agreement_equals_scipys_pearson_and_spearman(pair) -> None:
    from scipy import stats

    a, b = (np.array(x, dtype=float) for x in pair)
    p, s, n = reward_agreement(a, b)
    assert n == len(a)
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        assert math.isnan(p) and math.isnan(s)
        return
    assert math.isclose(p, stats.pearsonr(a, b)[0], rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(s, stats.spearmanr(a, b)[0], rel_tol=1e-9, abs_tol=1e-12)


def test_agreement_masks_and_refuses_what_it_cannot_compare() -> None:
    a = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    b = np.array([1.0, 2.0, 3.0, 4.0, -100.0])
    assert reward_agreement(a, b)[0] < 0
    mask = np.array([True, True, True, True, False])
    assert reward_agreement(a, b, mask) == (1.0, 1.0, 4)
    assert math.isnan(reward_agreement(a[:2], b[:2])[0])
    with pytest.raises(ConfigError, match="one shape"):
        reward_agreement(a, b[:3])
    with pytest.raises(ConfigError, match="at least 2"):
        agreement_table("cells", [])


# ------------------------------------------------------------------ tuning
def test_irl_reward_is_a_hyperparameter() -> None:
    h = Hyperparameters(gamma=0.95, eta=0.3, irl_reward="smoothed1")
    assert h.irl_reward == "smoothed1" and h.updates() == {"gamma": 0.95, "eta": 0.3}
    assert h.cloning() == {}
    with pytest.raises(ConfigError, match="irl_reward must be one of"):
        Hyperparameters(irl_reward="smoothed3")
