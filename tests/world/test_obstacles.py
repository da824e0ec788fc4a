"""Obstacles: the config's bounds, the stop rule (compiled = numpy), the teacher's field
around the disks, the sparse reward, and the ``obstacle`` scenario's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.rewards import RewardSpec, step_reward
from dbnoil.world.actions import (
    COLLISION,
    LOST,
    OUTSIDE,
    RUNNING,
    SUCCESS,
    classify_code,
    unit_directions,
)
from dbnoil.world.arena import classify, sample_starts, world_params
from dbnoil.world.environment import GoalTrackingEnv
from dbnoil.world.obstacles import avoid_obstacles
from dbnoil.world.scenarios import OBSTACLES, get_scenario, scenario_config
from dbnoil.world.teacher import (
    force_field,
    simulate_demonstrations,
    teacher_paths,
    teacher_trajectory,
)

ONE = ((8.0, 0.0, 3.0),)


def _cfg(obstacles=ONE, **teacher) -> Config:
    return Config().with_updates(world={"obstacles": obstacles}, teacher=teacher)


# ----------------------------------------------------------------- config
def test_no_obstacles_by_default_and_the_disks_are_normalised() -> None:
    assert WorldConfig().obstacles == ()
    w = WorldConfig(obstacles=[[8, 0, 3], np.array([-8.0, 0.0, 2.0])])
    assert w.obstacles == ((8.0, 0.0, 3.0), (-8.0, 0.0, 2.0))
    assert Config.from_dict(Config(world=w).to_dict()).world == w  # the JSON round trip


@pytest.mark.parametrize(
    ("disks", "words"),
    [
        ([(2.0, 0.0, 1.0)], "covers the goal"),  # 2 <= 1 + 1.5: touches the goal disk
        ([(0.0, 0.0, 5.0)], "covers the goal"),
        ([(23.0, 0.0, 3.0)], "inside the arena"),  # reaches x = 26 > 25
        ([(0.0, -24.5, 1.0)], "inside the arena"),
        ([(8.0, 0.0)], "3 numbers"),
        ([(8.0, 0.0, 0.0)], "radius must be a finite number > 0"),
        ([(8.0, math.nan, 2.0)], "finite"),
        ([(8.0, 0.0, 2.0)] * 1001, "at most 1000"),
        ("disk", "list of disks"),
    ],
)
def test_config_refuses_bad_obstacles(disks, words) -> None:
    with pytest.raises(ConfigError, match=words):
        WorldConfig(obstacles=disks)


def test_a_disk_just_clear_of_the_goal_disk_is_accepted() -> None:
    WorldConfig(obstacles=[(2.0 + 1e-9, 0.0, 0.5)])  # 0.5 + 1.5 < 2 + 1e-9
    with pytest.raises(ConfigError, match="covers the goal"):
        WorldConfig(obstacles=[(2.0, 0.0, 0.5)])
    with pytest.raises(ConfigError, match="covers the goal"):  # an extra goal counts too
        WorldConfig(extra_goals=[(10.0, 0.0)], obstacles=[(12.0, 0.0, 1.0)])


def test_obstacles_are_disks_in_the_plane() -> None:
    with pytest.raises(ConfigError, match=r"world\.dim must be 2"):
        WorldConfig(dim=3, obstacles=[(8.0, 0.0, 0.0, 2.0)])


# ----------------------------------------------------------------- stop rule
def test_classify_reports_a_collision_inside_and_on_the_circle() -> None:
    w = WorldConfig(obstacles=ONE)
    assert classify([8.0, 0.0], 1, w) == "collision"
    assert classify([5.0, 0.0], 1, w) == "collision"  # on the circle
    assert classify([5.0 - 1e-12, 0.0], 1, w) is None
    assert classify([8.0, 3.0], 200, w) == "collision"  # before lost
    assert classify([30.0, 0.0], 1, w) == "outside"
    assert classify([0.5, 0.0], 1, w) == "success"
    assert classify([8.0, 0.0], 1, WorldConfig()) is None  # no obstacle by default


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-30, 30, allow_nan=False),
    st.floats(-30, 30, allow_nan=False),
    st.integers(0, 250),
)
def test_the_compiled_stop_rule_equals_its_numpy_twin(x, y, step) -> None:
    from dbnoil._kernels import episode as K

    world = world_params(WorldConfig(obstacles=(*OBSTACLES, (0.0, 10.0, 2.5))))
    p = np.array([x, y])
    assert K.classify(p, step, world) == classify_code(p, step, world)


def test_the_compiled_stop_rule_matches_a_brute_force_count() -> None:
    from dbnoil._kernels import episode as K

    world = world_params(WorldConfig(obstacles=OBSTACLES))
    pts = np.random.default_rng(0).uniform(-26, 26, size=(4000, 2))
    codes = np.array([K.classify(p, 3, world) for p in pts])
    hit = np.zeros(len(pts), dtype=bool)
    for cx, cy, r in OBSTACLES:
        hit |= np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) <= r
    out = np.any(np.abs(pts) > 25.0, axis=1)
    np.testing.assert_array_equal(codes == COLLISION, hit & ~out)
    np.testing.assert_array_equal(codes == OUTSIDE, out)
    assert {int(c) for c in codes} == {RUNNING, SUCCESS, OUTSIDE, COLLISION}


def test_the_sparse_reward_treats_a_collision_like_outside() -> None:
    spec = RewardSpec(kind="sparse", update="q_learning", outcome_rewards=(0.0, 1.0, -0.2, -1.0))
    params, world = spec.params(), world_params(WorldConfig(obstacles=ONE))
    x0, x1 = np.array([4.0, 0.0]), np.array([5.5, 0.0])
    got = [step_reward(params, np.zeros(3), 2, o, x0, x1, 1.0, world) for o in range(5)]
    assert got == [0.0, 1.0, -0.2, -1.0, -1.0]


def test_starts_never_lie_in_an_obstacle() -> None:
    w = WorldConfig(obstacles=[(15.0, 0.0, 6.0)])  # covers much of the annulus's east
    starts = sample_starts(400, 0, w)
    assert np.all(np.hypot(starts[:, 0] - 15.0, starts[:, 1]) > 6.0)
    one = sample_starts(1, 3, w)[0]
    assert math.hypot(one[0] - 15.0, one[1]) > 6.0


def test_an_environment_step_into_an_obstacle_terminates_with_the_outside_reward() -> None:
    env = GoalTrackingEnv(WorldConfig(obstacles=ONE))
    env.reset(seed=0, options={"start": [12.0, 0.0]})
    rewards, done = [], False
    while not done:
        _, r, terminated, truncated, info = env.step(np.array([-1.0, 0.0], np.float32))
        rewards.append(r)
        done = terminated or truncated
    assert terminated and info["outcome"] == "collision" and rewards[-1] == -1.0
    assert math.hypot(info["position"][0] - 8.0, info["position"][1]) <= 3.0


# ----------------------------------------------------------------- the learner's loop
@pytest.mark.parametrize(
    "reward",
    [None, RewardSpec(kind="sparse", update="q_learning", outcome_rewards=(0, 1, 0, -1))],
)
def test_compiled_loop_equals_the_numpy_reference_with_obstacles(expert, reward) -> None:
    cfg = _cfg(OBSTACLES).with_updates(learner={"policy": "global"})
    fast = OILLearner(expert, cfg, seed=4, reward=reward).learn(25)
    ref = OILLearner(expert, cfg, seed=4, reward=reward, method="reference").learn(25)
    np.testing.assert_array_equal(fast.q_table, ref.q_table)
    for col in ("outcome", "n_actions", "r_hat", "return"):
        np.testing.assert_array_equal(fast.log[col], ref.log[col])
    assert "collision" in list(fast.log["outcome"])
    ev_f = fast.evaluate(30, seed=2, epsilon=1.0)
    ref.method = "reference"
    ev_r = ref.evaluate(30, seed=2, epsilon=1.0)
    np.testing.assert_array_equal(ev_f.outcomes, ev_r.outcomes)
    for a, b in zip(ev_f.trajectories, ev_r.trajectories, strict=True):
        np.testing.assert_array_equal(a, b)
    ends = [t[-1] for t, o in zip(ev_f.trajectories, ev_f.outcomes, strict=True) if o == "collision"]
    assert ends
    for e in ends:
        assert min(math.hypot(e[0] - cx, e[1] - cy) - r for cx, cy, r in OBSTACLES) <= 0.0


# ----------------------------------------------------------------- the teacher
def test_a_straight_path_through_the_obstacle_fails_and_the_teacher_goes_around() -> None:
    cfg = _cfg()
    world = world_params(cfg.world)
    x, outcome = np.array([16.0, 0.5]), RUNNING
    for t in range(1, 201):  # straight at the goal, 1 unit a step
        x = x - x / np.linalg.norm(x)
        outcome = classify_code(x, t, world)
        if outcome != RUNNING:
            break
    assert outcome == COLLISION
    run = teacher_trajectory([16.0, 0.5], cfg, rng=0)
    assert run.outcome == "success"
    gaps = np.hypot(run.true_positions[:, 0] - 8.0, run.true_positions[:, 1]) - 3.0
    assert gaps.min() > 0.0
    # and in the open world the same teacher would have walked straight through the disk
    free = teacher_trajectory([16.0, 0.5], Config(), noise=False).true_positions
    assert np.any(np.hypot(free[:, 0] - 8.0, free[:, 1]) <= 3.0)


def test_the_scenarios_teacher_reaches_the_goal_from_its_starts() -> None:
    cfg = scenario_config("obstacle", Config())
    demos = simulate_demonstrations(60, seed=1, config=cfg)
    assert all(
        classify(z[-1], len(z) - 1, cfg.world) == "success" for z in demos.true_positions
    )
    starts = sample_starts(200, 7, cfg.world)
    ends = [p[-1] for p in teacher_paths(starts, cfg)]
    assert all(classify(e, 1, cfg.world) == "success" for e in ends)


def test_teacher_paths_stop_at_a_collision_like_the_one_start_run() -> None:
    cfg = _cfg(obstacle_margin=0.0, beta=8.0, lam=0.0)  # 4 units a step: it may cut in
    starts = np.array([[16.0, 0.01], [0.0, 15.0], [-14.0, 3.0]])
    for s, p in zip(starts, teacher_paths(starts, cfg), strict=True):
        one = teacher_trajectory(s, cfg, noise=False)
        np.testing.assert_allclose(p, one.true_positions, rtol=0, atol=1e-12)
        assert classify(p[-1], len(p) - 1, cfg.world) == one.outcome
    assert teacher_trajectory(starts[0], cfg, noise=False).outcome == "collision"


def test_the_modulation_keeps_speed_along_the_tangent_and_vanishes_far_away() -> None:
    disks = [(0.0, 0.0, 2.0)]
    # on the margin's circle heading in: the normal part is gone, the tangent doubles
    v = avoid_obstacles([[0.0, 3.0]], [[0.3, -1.0]], disks, margin=1.0)
    np.testing.assert_allclose(v, [[0.6, 0.0]], atol=1e-15)
    far = avoid_obstacles([[1e4, 0.0]], [[-1.0, 0.5]], disks)
    np.testing.assert_allclose(far, [[-1.0, 0.5]], rtol=1e-7)
    none = avoid_obstacles([[3.0, 0.0]], [[-1.0, 0.5]], [])
    np.testing.assert_array_equal(none, [[-1.0, 0.5]])
    # force_field without obstacles is the paper's field, bit for bit
    p = np.array([[10.0, 3.0], [-4.0, 7.0]])
    np.testing.assert_array_equal(
        force_field(p, (0.0, 0.0), 2.0, 1.5, 30.0), force_field(p, (0.0, 0.0), 2.0, 1.5, 30.0,
                                                               obstacles=(), margin=1.0)
    )  # fmt: skip


def test_two_disks_the_nearest_dominates() -> None:
    disks = [(0.0, 0.0, 1.0), (50.0, 0.0, 1.0)]
    x, f = np.array([[2.0, 0.0]]), np.array([[-1.0, 0.2]])
    both = avoid_obstacles(x, f, disks)
    one = avoid_obstacles(x, f, disks[:1])
    np.testing.assert_allclose(both, one, rtol=0.02)


@pytest.mark.parametrize("bad", [-1.0, math.inf])
def test_the_modulation_refuses_a_bad_margin(bad) -> None:
    with pytest.raises(ConfigError, match="margin"):
        avoid_obstacles([[3.0, 0.0]], [[-1.0, 0.0]], [(0.0, 0.0, 1.0)], margin=bad)
    with pytest.raises(ConfigError, match="plane"):
        avoid_obstacles([[3.0, 0.0, 0.0]], [[-1.0, 0.0, 0.0]], [(0.0, 0.0, 1.0)])


# ----------------------------------------------------------------- the scenario
def test_the_obstacle_scenario_blocks_the_straight_line_from_many_starts() -> None:
    sc = get_scenario("obstacle")
    cfg = scenario_config(sc, Config())
    assert cfg.world.obstacles == OBSTACLES and sc.trains
    world = world_params(cfg.world)
    dirs = unit_directions(2)
    starts = sample_starts(300, 11, cfg.world)
    outcomes = []
    for s in starts:  # the nearest-goal policy in the learner's 8 directions, 1 unit a step
        x, o = s.copy(), RUNNING
        for t in range(1, 201):
            x = x + dirs[int(np.argmax(dirs @ -x))]
            o = classify_code(x, t, world)
            if o != RUNNING:
                break
        outcomes.append(o)
    outcomes = np.array(outcomes)
    assert 0.35 < np.mean(outcomes == COLLISION) < 0.65
    assert np.mean(outcomes == SUCCESS) < 0.6
    assert not np.any(outcomes == LOST)


def test_a_cloned_policy_collides_the_same_way_compiled_and_in_numpy(expert) -> None:
    from dbnoil.baselines.cloning import fit_cloned_policy

    cfg = _cfg(OBSTACLES)
    demos = simulate_demonstrations(15, seed=3)  # the open world's teacher: straight lines
    policy = fit_cloned_policy(demos, cfg, kind="knn", k=3)
    starts = sample_starts(40, np.random.default_rng(5), cfg.world)
    fast = policy.evaluate(expert, cfg, starts)
    ref = policy.evaluate(expert, cfg, starts, method="reference")
    assert list(fast.outcomes) == list(ref.outcomes) and "collision" in list(fast.outcomes)
    for a, b in zip(fast.trajectories, ref.trajectories, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_cost_form_charges_a_collision_like_leaving_the_arena(expert) -> None:
    from dbnoil.learner.wrappers import ImitationReward

    cfg = _cfg()
    env = ImitationReward(GoalTrackingEnv(cfg.world), expert, config=cfg, form="cost")
    env.reset(seed=0, options={"start": [12.0, 0.0]})
    done = False
    while not done:
        _, r, terminated, truncated, info = env.step(np.array([-1.0, 0.0], np.float32))
        done = terminated or truncated
    assert info["outcome"] == "collision"
    assert info["exit_penalty"] == cfg.world.max_steps - info["step"] > 0
    assert r <= -info["exit_penalty"]
