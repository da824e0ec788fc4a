"""The learner's own dynamics in the drift and embodiment scenarios: a current the teacher's
world did not have, actuators rotated from the teacher's directions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbnoil.baselines.cloning import fit_cloned_policy
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.learner.environment import LearnerActionsEnv
from dbnoil.learner.oil import OILLearner
from dbnoil.world.actions import DIRECTIONS, actuator_directions, unit_directions
from dbnoil.world.arena import world_params
from dbnoil.world.environment import GoalTrackingEnv
from dbnoil.world.scenarios import (
    DRIFT_CURRENT,
    EMBODIMENT_DEGREES,
    scenario_config,
)
from dbnoil.world.teacher import simulate_demonstrations


def test_the_drift_moves_a_resting_learner() -> None:
    cfg = scenario_config("drift", Config())
    assert cfg.learner.current == DRIFT_CURRENT and cfg.teacher == Config().teacher
    env = GoalTrackingEnv(cfg)
    env.reset(seed=0, options={"start": [10.0, 5.0]})
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))  # command: stand still
    np.testing.assert_allclose(
        info["position"] - [10.0, 5.0], cfg.world.dt * np.array(DRIFT_CURRENT), atol=1e-12
    )
    # without the current a resting agent stays where it is
    still = GoalTrackingEnv(Config())
    still.reset(seed=0, options={"start": [10.0, 5.0]})
    np.testing.assert_array_equal(still.step(np.zeros(2, np.float32))[4]["position"], [10.0, 5.0])


def test_rotated_actuators_move_where_stated(expert) -> None:
    cfg = scenario_config("embodiment", Config())
    assert cfg.learner.action_rotation == EMBODIMENT_DEGREES == 45.0
    env = LearnerActionsEnv(expert, cfg)
    env.reset(seed=0, options={"start": [10.0, 5.0]})
    psi = env.costs.speeds[env.activated_cluster()]
    _, _, _, _, info = env.step(0)  # "east"
    step = info["position"] - [10.0, 5.0]
    np.testing.assert_allclose(step, cfg.world.dt * psi * DIRECTIONS[1], rtol=1e-12)  # north-east
    assert math.degrees(math.atan2(step[1], step[0])) == pytest.approx(45.0)
    d = actuator_directions(2, 90.0)
    np.testing.assert_allclose(d, np.roll(DIRECTIONS, -2, axis=0), atol=1e-15)  # E -> N
    assert actuator_directions(2, 0.0) is not None
    np.testing.assert_array_equal(actuator_directions(2, 0.0), unit_directions(2))
    with pytest.raises(ConfigError):
        actuator_directions(3, 45.0)
    with pytest.raises(ConfigError):
        Config().with_updates(learner={"action_rotation": 200.0})


@pytest.mark.parametrize("scenario", ["drift", "embodiment"])
def test_compiled_learner_is_its_reference_in_the_new_dynamics(expert, scenario) -> None:
    cfg = scenario_config(scenario, Config()).with_updates(learner={"epsilon_decay_episodes": 10})
    fast = OILLearner(expert, cfg, seed=3).learn(12)
    ref = OILLearner(expert, cfg, seed=3, method="reference").learn(12)
    assert fast.equals(ref)
    w = fast._world_params()
    if scenario == "drift":
        np.testing.assert_array_equal(w.current, DRIFT_CURRENT)
    else:
        np.testing.assert_allclose(w.directions, actuator_directions(2, 45.0))
    # the learner's steps are its actuators' motion plus the current
    res = fast.evaluate(3, seed=1, diagnostics=True)
    for path, acts in zip(res.trajectories, res.actions, strict=True):
        steps = np.diff(path, axis=0) / cfg.world.dt - w.current
        unit = steps / np.linalg.norm(steps, axis=1, keepdims=True)
        np.testing.assert_allclose(unit, w.directions[acts], atol=1e-9)


def test_defaults_change_nothing() -> None:
    w = world_params(Config().world)
    np.testing.assert_array_equal(w.current, [0.0, 0.0])
    assert Config().learner.current == () and Config().learner.action_rotation == 0.0
    assert scenario_config("paper", Config()) == Config()


def test_cloning_copies_the_teachers_actions_into_the_current(expert) -> None:
    """BC labels are the teacher's directions; in the drift its steps add the current."""
    demos = simulate_demonstrations(30, seed=0)
    policy = fit_cloned_policy(demos, kind="knn", k=5)
    cfg = scenario_config("drift", Config())
    start = np.array([[15.0, 0.0]])
    res = policy.evaluate(expert, cfg, start)
    first = res.actions[0][0]
    assert first == policy.act(start)[0] == 4  # "west", toward the goal, as the teacher did
    step = (res.trajectories[0][1] - start[0]) / cfg.world.dt - np.array(DRIFT_CURRENT)
    np.testing.assert_allclose(step / np.linalg.norm(step), DIRECTIONS[4], atol=1e-12)
