"""The Gymnasium ecosystem: the env replays the compiled loop's episodes exactly, the
learner acts in the env (``predict``), and ``ImitationReward`` is the learner's reward."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dbnoil
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.learner.environment import LearnerActionsEnv
from dbnoil.learner.imitation_cost import imitation_costs
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.wrappers import ImitationReward
from dbnoil.world.environment import GoalTrackingEnv


@pytest.fixture(scope="module")
def trained(expert) -> OILLearner:
    return OILLearner(expert, seed=3).learn(500)


@pytest.fixture(scope="module")
def expert3d():
    cfg = Config().with_updates(world={"dim": 3})
    demos = dbnoil.simulate_demonstrations(100, seed=0, config=cfg)
    return dbnoil.fit_expert(demos, cfg, seed=0), cfg


def _replay(env: gymnasium.Env, start: np.ndarray, actions: np.ndarray) -> tuple[list, list]:
    obs, _ = env.reset(options={"start": start})
    positions, rewards, info = [obs[: start.shape[0]].copy()], [], {}
    for a in actions:
        obs, r, terminated, truncated, info = env.step(int(a))
        positions.append(obs[: start.shape[0]].copy())
        rewards.append(r)
        if terminated or truncated:
            break
    return positions, rewards, info


def test_the_env_replays_the_kernels_episodes_exactly(trained) -> None:
    ev = trained.evaluate(12, seed=5)
    env = LearnerActionsEnv(trained.expert, trained.config)
    for start, traj, acts, outcome in zip(
        ev.starts, ev.trajectories, ev.actions, ev.outcomes, strict=True
    ):
        positions, _, info = _replay(env, start, acts)
        np.testing.assert_array_equal(np.array(positions), traj)
        assert info["outcome"] == outcome


def test_the_env_replays_training_episodes_in_3d(expert3d) -> None:
    expert, cfg = expert3d
    lrn = OILLearner(expert, cfg, seed=2)
    env = LearnerActionsEnv(expert, cfg)
    assert env.action_space == gymnasium.spaces.Discrete(26)
    rng = np.random.default_rng(4)
    lrn.learn(30)
    for _ in range(5):  # exploring episodes, learning on: the same positions and outcomes
        start = dbnoil.sample_starts(1, rng, cfg.world)[0]
        outcome, n, out = lrn._run(start, lrn.table, 0.5, True, rng)
        positions, _, info = _replay(env, start, out.actions[:n])
        np.testing.assert_array_equal(np.array(positions), out.positions[: n + 1])
        assert info["outcome"] == dbnoil.world.actions.OUTCOME_NAMES[outcome]


@pytest.mark.parametrize("policy", ["global", "action", "state"])
def test_the_wrappers_reward_is_the_learners_reward(trained, policy) -> None:
    cfg = trained.config.with_updates(learner={"policy": policy})
    lrn = OILLearner(trained.expert, cfg, seed=0)
    lrn.table = trained.table
    rng = np.random.default_rng(9)
    start = np.array([14.0, -6.0])
    _, n, out = lrn._run(start, lrn.table, 0.2, False, rng)
    env = ImitationReward(LearnerActionsEnv(lrn.expert, cfg), lrn.expert, policy=policy)
    obs, _ = env.reset(options={"start": start})
    got, infos = [], []
    prev = [obs]
    for a in out.actions[:n]:
        obs, r, term, trunc, info = env.step(int(a))
        got.append(r)
        infos.append(info)
        prev.append(obs)
        if term or trunc:
            break
    np.testing.assert_array_equal(got, out.rewards[:n])  # bit for bit: the same arithmetic
    gs = np.array(prev[:-1])
    nxt = np.array(prev[1:])
    ref = imitation_costs(lrn.expert, gs, nxt[:, 2:], nxt[:, :2])  # the expert's queries
    np.testing.assert_allclose([i["r_hat"] for i in infos], ref.r_hat, atol=1e-9)
    np.testing.assert_allclose([i["p_dot"] for i in infos], ref.p_dot, atol=1e-9)
    assert all(i["task_reward"] in (0.0, 1.0, -1.0) for i in infos)


def test_the_learner_acts_in_both_envs_with_predict(trained) -> None:
    for env, actions in (
        (LearnerActionsEnv(trained.expert, trained.config), "discrete"),
        (GoalTrackingEnv(trained.config), "velocity"),
    ):
        successes = 0
        for seed in range(10):
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:  # ties broken at random, as evaluate() breaks them
                action, _ = trained.predict(obs, actions=actions, deterministic=False)
                assert env.action_space.contains(action)
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            successes += info["outcome"] == "success"
        assert successes >= 9
    obs = np.array([10.0, 5.0, 0.0, 0.0])
    k, _ = trained.table.nearest(obs[:2])
    assert trained.predict(obs)[0] == int(np.argmax(trained.q_table[k]))  # deterministic
    batch, state = trained.predict(np.zeros((3, 4)), actions="discrete")
    assert batch.shape == (3,) and state is None
    with pytest.raises(dbnoil.DataFormatError, match="generalized states"):
        trained.predict(np.zeros(3))


@pytest.mark.parametrize("actions", ["discrete", "velocity"])
def test_sb3_evaluate_policy_runs_the_learner_on_either_action_space(trained, actions) -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    base = (
        LearnerActionsEnv(trained.expert, trained.config)
        if actions == "discrete"
        else GoalTrackingEnv(trained.config)
    )
    env = Monitor(ImitationReward(base, trained.expert, config=trained.config))
    policy = trained.as_policy(actions=actions)
    rewards, lengths = evaluate_policy(
        policy, env, n_eval_episodes=5, deterministic=True, return_episode_rewards=True
    )
    assert len(rewards) == 5 and all(r > 0 for r in rewards) and sb3.__version__
    assert all(1 <= n <= trained.config.world.max_steps for n in lengths)
    with pytest.raises(ConfigError, match="actions"):
        trained.as_policy(actions="both")


def test_imitation_reward_passes_check_env_around_gymnasium_make(expert) -> None:
    for form in ("paper", "cost"):
        for made in (
            gymnasium.make("dbnoil/GoalTracking-v0"),
            gymnasium.make("dbnoil/LearnerActions-v0", expert=expert),
        ):
            env = ImitationReward(made, expert, form=form)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                check_env(env)
            # Gymnasium warns that a wrapper is checked; nothing else may be said
            assert [
                str(w.message) for w in caught if "different from the unwrapped" not in str(w.message)
            ] == []
            assert env.spec is not None and env.spec.additional_wrappers[-1].name == "ImitationReward"


def test_the_cost_form_is_minus_the_cost_and_penalises_leaving(expert) -> None:
    paper = ImitationReward(GoalTrackingEnv(), expert, form="paper")
    cost = ImitationReward(GoalTrackingEnv(), expert, form="cost")
    start = {"start": [20.0, 20.0]}
    paper.reset(options=start)
    cost.reset(options=start)
    step = np.array([1.0, 1.0], np.float32)  # straight out of the arena (max_speed 4, dt 0.5)
    for k in range(1, 10):
        _, rp, term_p, _, ip = paper.step(step)
        _, rc, term_c, _, ic = cost.step(step)
        assert rp == 1.0 - ip["r_hat"]
        assert term_p == term_c and ip["outcome"] == ic["outcome"]
        if term_c:
            assert ic["outcome"] == "outside" and ic["exit_penalty"] == 200 - k
            assert rc == -ic["r_hat"] - (200 - k)
            break
        assert rc == -ic["r_hat"] and ic["exit_penalty"] == 0.0
    else:
        raise AssertionError("the walk never left the arena")
    with pytest.raises(ConfigError, match="form"):
        ImitationReward(GoalTrackingEnv(), expert, form="reward")


def test_gymnasium_make_with_the_module_prefix_needs_no_import(repo) -> None:
    code = (
        "import sys, gymnasium\n"
        "assert 'dbnoil' not in sys.modules\n"
        "env = gymnasium.make('dbnoil:dbnoil/GoalTracking-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(obs.shape)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=repo, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(4,)"


def test_the_envs_pass_gymnasiums_checker(expert, expert3d) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(GoalTrackingEnv(), skip_render_check=True)
        check_env(LearnerActionsEnv(expert), skip_render_check=True)
        exp3, cfg3 = expert3d
        check_env(LearnerActionsEnv(exp3, cfg3), skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    wrapped = ImitationReward(LearnerActionsEnv(expert), expert)
    assert wrapped.observation_space == wrapped.unwrapped.observation_space
    box = GoalTrackingEnv().action_space
    assert box.dtype == np.float32 and np.all(box.low == -1) and np.all(box.high == 1)


def test_the_envs_default_to_the_experts_world_in_2d_and_3d(expert, expert3d) -> None:
    exp3, cfg3 = expert3d
    env3 = LearnerActionsEnv(exp3)
    assert env3.world == cfg3.world and env3.action_space == gymnasium.spaces.Discrete(26)
    assert GoalTrackingEnv(exp3).world == cfg3.world
    assert LearnerActionsEnv(expert).world == GoalTrackingEnv(expert).world == Config().world
    obs, _ = env3.reset(seed=0)
    assert obs.shape == (6,)


def test_mismatched_expert_and_env_are_refused(expert, expert3d) -> None:
    exp3, _ = expert3d
    with pytest.raises(ConfigError, match=r"world\.dim = 2"):
        LearnerActionsEnv(exp3, Config())
    with pytest.raises(ConfigError, match=r"dt"):
        LearnerActionsEnv(expert, Config().with_updates(world={"dt": 0.25}))
    with pytest.raises(ConfigError, match=r"outside the world's arena"):
        small = {"arena_half_size": 5.0, "start_radius": (1.6, 4.0)}
        LearnerActionsEnv(expert, Config().with_updates(world=small))
    with pytest.raises(ConfigError, match="expert must be an ExpertDBN"):
        LearnerActionsEnv(Config())
    with pytest.raises(ConfigError, match="generalized states of 6"):
        ImitationReward(GoalTrackingEnv(), exp3)
    with pytest.raises(ConfigError, match="policy"):
        ImitationReward(GoalTrackingEnv(), expert, policy="both")
    with pytest.raises(ConfigError, match=r"integer in 0\.\.7"):
        env = LearnerActionsEnv(expert)
        env.reset(seed=0)
        env.step(8)


def test_3d_learner_reaches_the_goal_from_new_starts(expert3d) -> None:
    """Issue 9: in the 3-D world, 2,000 episodes reach the goal from >= 80% of new starts."""
    expert, cfg = expert3d
    lrn = OILLearner(expert, cfg, seed=0).learn(2000)
    ev = lrn.evaluate(100, seed=77)
    assert ev.success_rate >= 0.8, ev
