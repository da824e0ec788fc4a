"""A learner beside random, nearest-goal and given policies, from held-out track starts."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.evaluation.metrics import sspd, sted
from dbnoil.experiments.comparison import (
    CHANCE_MARGIN,
    ComparisonWarning,
    NearestGoalPolicy,
    compare_with_baselines,
)
from dbnoil.learner.oil import OILLearner
from dbnoil.world.actions import unit_directions


@pytest.fixture(scope="module")
def trained(expert) -> OILLearner:
    return OILLearner(expert, seed=0).learn(300)


@pytest.fixture(scope="module")
def held_out() -> dbnoil.Demonstrations:
    return dbnoil.simulate_demonstrations(8, seed=21)


def test_every_policy_starts_where_a_held_out_track_starts(trained, held_out) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", ComparisonWarning)  # the learner beats chance here
        comp = compare_with_baselines(trained, held_out, seed=3)
    assert [s.name for s in comp.scores] == ["learner", "random", "behaviour cloning", "nearest goal"]
    assert comp.reference == "held-out tracks" and comp.n_starts == len(held_out)
    # the learner's numbers are OILLearner.evaluate's from the tracks' first positions
    starts = np.array([z[0] for z in held_out.positions])
    ev = trained.evaluate(starts=starts, seed=np.random.default_rng(3))
    learner = comp.score("learner")
    assert learner.success == ev.success_rate
    pairs = list(zip(ev.trajectories, held_out.positions, strict=True))
    want = np.mean([sted(a, b, dt=0.5) for a, b in pairs])
    assert math.isclose(learner.sted, want, rel_tol=1e-12)
    want = np.mean([sspd(a, b) for a, b in pairs])
    assert math.isclose(learner.sspd, want, rel_tol=1e-12)
    # in the paper's radial world the nearest goal is the teacher's own heading
    assert comp.score("nearest goal").success == 1.0
    assert comp.score("random").success < learner.success
    assert comp.score("random").sted > learner.sted > 0
    # behaviour cloning is bench's k-NN policy, run from the same starts
    from dbnoil.baselines.cloning import fit_cloned_policy

    demos = [gs[:, :2] for gs in trained.expert.training.split()]
    bc = fit_cloned_policy(demos, trained.config, kind="knn", k=5).evaluate(
        trained.expert, trained.config, starts
    )
    assert comp.score("behaviour cloning").success == bc.success_rate
    row = comp.to_dict()
    assert row["reference"] == "held-out tracks" and len(row["policies"]) == 4


def test_a_learner_no_better_than_chance_is_reported(expert, held_out) -> None:
    untrained = OILLearner(expert, seed=0).learn(1)  # greedy on uniform columns: random ties
    with pytest.warns(ComparisonWarning, match="within 10 points of a random policy"):
        comp = compare_with_baselines(untrained, held_out, seed=0)
    gap = comp.score("learner").success - comp.score("random").success
    assert gap < CHANCE_MARGIN and len(comp.warnings) == 1


def test_without_references_a_data_world_says_so(expert) -> None:
    lrn = OILLearner(expert, seed=0).learn(5)
    comp = compare_with_baselines(lrn, n_starts=5, seed=0, warn=False)
    assert comp.reference == "teacher" and comp.score("learner").sted is not None
    comp = compare_with_baselines(lrn, starts=np.array([[14.0, 3.0]]), warn=False)
    assert comp.reference is None and comp.score("random").sted is None
    assert any("no reference paths" in w for w in comp.warnings)


def test_extra_policies_run_in_the_learners_action_space(trained, held_out) -> None:
    class East:
        def predict(self, obs, *args, **kwargs):
            return 0, None

    comp = compare_with_baselines(trained, held_out, seed=0, policies={"east": East()}, warn=False)
    east = comp.score("east")
    assert east.name == "east" and east.success + east.lost + east.outside == 1.0


def test_nearest_goal_policy_picks_the_direction_closest_in_angle() -> None:
    from dbnoil.config import WorldConfig

    world = WorldConfig(extra_goals=((10.0, 10.0),))
    dirs = unit_directions(2)
    policy = NearestGoalPolicy(world, dirs)
    rng = np.random.default_rng(0)
    for x in rng.uniform(-20, 20, (200, 2)):
        goals = np.array(world.goals)
        g = goals[np.argmin(np.linalg.norm(goals - x, axis=1))] - x
        angles = [math.acos(np.clip(d @ g / np.linalg.norm(g), -1, 1)) for d in dirs]
        a, _ = policy.predict(np.concatenate([x, [0.0, 0.0]]))
        assert math.isclose(angles[a], min(angles), abs_tol=1e-12)


def test_bad_inputs_are_refused(trained) -> None:
    line3 = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    with pytest.raises(DataFormatError, match=r"world\.dim"):
        compare_with_baselines(trained, dbnoil.Demonstrations.from_arrays([line3], dt=0.5))
    two = dbnoil.simulate_demonstrations(2, seed=1)
    with pytest.raises(ConfigError, match="not both"):
        compare_with_baselines(trained, two, starts=np.zeros((1, 2)))
    with pytest.raises(ConfigError, match="OILLearner"):
        compare_with_baselines("learner")
    with pytest.raises(ConfigError, match="epsilon"):
        trained.evaluate(3, epsilon=1.5)
