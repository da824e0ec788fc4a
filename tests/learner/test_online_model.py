"""The learner's own online model and an expert following new demonstrations
(dbnoil.learner.online_model)."""

from __future__ import annotations

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import ConfigError
from dbnoil.learner.imitation_cost import CostModel
from dbnoil.learner.online_model import (
    FollowTeacher,
    OnlineModel,
    episode_paths,
    follow_expert,
)

SWIRL = dbnoil.Config().with_updates(teacher={"swirl": 60.0})


@pytest.fixture(scope="module")
def expert():
    return dbnoil.fit_expert(dbnoil.simulate_demonstrations(30, seed=1), seed=1)


def test_follow_teacher_is_the_update_then_follow_expert_by_hand(expert) -> None:
    """The callback at episode 40 gives the learner a manual update at 40 gives."""
    new = dbnoil.simulate_demonstrations(6, seed=2, config=SWIRL)
    a = dbnoil.OILLearner(expert, seed=3).learn(80, callback=FollowTeacher({40: new}, seed=7))
    b = dbnoil.OILLearner(expert, seed=3).learn(40)
    follow_expert(b, expert.update(new, seed=7))
    b.learn(40)
    assert a.expert.equals(b.expert) and not a.expert.equals(expert)
    np.testing.assert_array_equal(a.log.to_arrays()["r_hat"], b.log.to_arrays()["r_hat"])
    # the costs are the new expert's tables, the pairs' clusters read under it
    ref = CostModel.from_expert(a.expert)
    np.testing.assert_array_equal(a.costs.centers, ref.centers)
    pos, _, _ = a.pairs()
    np.testing.assert_array_equal(a.pair_clusters(), ref.activated(pos))
    assert a.build_qstar(seed=0).transition_matrix.shape[0] > 0


def test_the_costs_follow_the_new_teacher(expert) -> None:
    """After following a swirling teacher, the teacher's own swirling motion costs less."""
    new = dbnoil.simulate_demonstrations(20, seed=4, config=SWIRL)
    updated = expert.update(new, seed=0, forgetting=0.2)
    run = dbnoil.teacher_trajectory([12.0, 3.0], SWIRL, noise=False)
    from dbnoil.learner.imitation_cost import trajectory_costs

    before = trajectory_costs(expert, run.true_positions, expert.dt).r_hat.mean()
    after = trajectory_costs(updated, run.true_positions, expert.dt).r_hat.mean()
    assert after < before


def test_follow_expert_refuses_another_world(expert) -> None:
    learner = dbnoil.OILLearner(expert, seed=0)
    other = dbnoil.fit_expert(
        dbnoil.simulate_demonstrations(5, seed=1, config=dbnoil.Config().with_updates(world={"dt": 0.25})),
        seed=1,
    )
    with pytest.raises(ConfigError, match="does not fit"):
        follow_expert(learner, other)
    with pytest.raises(ConfigError, match="ExpertDBN"):
        follow_expert(learner, "model")
    with pytest.raises(ConfigError, match="Demonstrations"):
        FollowTeacher({10: [np.zeros((4, 2))]})


def test_the_learners_own_model_grows_and_predicts_its_next_cluster(expert) -> None:
    own = OnlineModel(every=40, seed=0)
    learner = dbnoil.OILLearner(expert, seed=5).learn(160, callback=own)
    assert [r.episode for r in own.history] == [40, 80, 120, 160]
    assert np.isnan(own.history[0].prediction_accuracy)
    acc = [r.prediction_accuracy for r in own.history[1:]]
    assert all(0.0 <= a <= 1.0 for a in acc)
    assert own.model is not None and own.model.online is not None
    assert own.history[-1].n_steps == sum(len(p) for p in episode_paths(learner, 120))
    # deterministic for a seed
    again = OnlineModel(every=40, seed=0)
    dbnoil.OILLearner(expert, seed=5).learn(160, callback=again)
    assert again.model.equals(own.model)
    np.testing.assert_array_equal(np.array(again.history), np.array(own.history))
