"""Tests of dbnoil.world.arena: start sampling, the stop rule and the Gymnasium environment."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import dbnoil  # noqa: F401  (registers dbnoil/GoalTracking-v0)
from dbnoil._kernels import episode as K
from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError
from dbnoil.world.actions import classify_code
from dbnoil.world.arena import (
    START_MARGIN_FRACTION,
    StartSampler,
    classify,
    sample_starts,
    validate_start,
    world_params,
)
from dbnoil.world.environment import GoalTrackingEnv

ENV_ID = "dbnoil/GoalTracking-v0"
# The only check_env warning we cannot avoid: the brief fixes the action space to
# Box(-max_speed, max_speed), and Gymnasium recommends a normalized [-1, 1] box.
UNAVOIDABLE = "symmetric and normalized space"


# --------------------------------------------------------------------------- env checker


def _checked(env: gymnasium.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught if UNAVOIDABLE not in str(w.message)]


def test_check_env_passes_on_made_env() -> None:
    env = gymnasium.make(ENV_ID)
    assert _checked(env.unwrapped) == []
    env.close()


def test_check_env_passes_with_rgb_array_and_custom_world() -> None:
    env = gymnasium.make(ENV_ID, config=WorldConfig(dt=0.25, max_steps=50), render_mode="rgb_array")
    assert _checked(env.unwrapped) == []
    assert env.unwrapped.metadata["render_fps"] == pytest.approx(4.0)
    env.close()


def test_make_runs_an_episode_through_the_wrappers() -> None:
    env = gymnasium.make(ENV_ID)
    obs, info = env.reset(seed=5)
    assert obs.shape == (4,) and obs.dtype == np.float64
    done = False
    steps = 0
    while not done:
        obs, _reward, terminated, truncated, info = env.step(env.action_space.sample())
        done = terminated or truncated
        steps += 1
    assert info["outcome"] in ("success", "outside", "lost")
    assert steps <= WorldConfig().max_steps
    env.close()


# --------------------------------------------------------------------------- determinism


def _rollout(env: gymnasium.Env, seed: int) -> list[tuple]:
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs.tobytes(), info["position"].tobytes())]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs.tobytes(), reward, terminated, truncated, info["step"], info["outcome"]))
        done = terminated or truncated
    return out


def test_two_envs_with_the_same_seed_agree_bit_for_bit() -> None:
    env_1, env_2 = gymnasium.make(ENV_ID), gymnasium.make(ENV_ID)
    for seed in (0, 1, 123):
        assert _rollout(env_1, seed) == _rollout(env_2, seed)
    env_1.close()
    env_2.close()


def test_interleaved_envs_stay_in_step() -> None:
    env_1, env_2 = GoalTrackingEnv(), GoalTrackingEnv()
    o1, _ = env_1.reset(seed=7)
    o2, _ = env_2.reset(seed=7)
    assert o1.tobytes() == o2.tobytes()
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-4, 4, size=2)
        r1 = env_1.step(a)
        r2 = env_2.step(a)
        assert r1[0].tobytes() == r2[0].tobytes() and r1[1:4] == r2[1:4]
        if r1[2] or r1[3]:
            break


def test_different_seeds_give_different_starts() -> None:
    env = GoalTrackingEnv()
    starts = {env.reset(seed=s)[0][:2].tobytes() for s in range(10)}
    assert len(starts) == 10


# --------------------------------------------------------------------------- outcomes


def _drive(env: GoalTrackingEnv, policy) -> tuple[list, dict]:
    rewards = []
    obs, info = env.reset(options={"start": (10.0, 0.0)})
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append((reward, terminated, truncated, info["outcome"]))
        if terminated or truncated:
            return rewards, info


def test_driving_straight_to_the_goal_succeeds() -> None:
    env = GoalTrackingEnv()
    world = env.world

    def to_goal(obs: np.ndarray) -> np.ndarray:
        return (env.goal - obs[:2]) / world.dt / world.max_speed  # clipped by the env

    rewards, info = _drive(env, to_goal)
    assert info["outcome"] == "success"
    assert rewards[-1] == (1.0, True, False, "success")
    assert all(r == (0.0, False, False, None) for r in rewards[:-1])
    assert info["distance"] <= world.goal_radius
    # 10 units at 4 units/s with dt = 0.5: 2 units a step, so 5 steps at most.
    assert info["step"] <= 5


def test_driving_away_goes_outside() -> None:
    env = GoalTrackingEnv()
    rewards, info = _drive(env, lambda obs: np.array([4.0, 0.0]))
    assert info["outcome"] == "outside"
    assert rewards[-1] == (-1.0, True, False, "outside")
    assert info["position"][0] > env.world.arena_half_size
    # 15 units to the edge at 2 units a step: the 8th step crosses it.
    assert info["step"] == 8


def test_standing_still_is_lost_at_exactly_max_steps() -> None:
    world = WorldConfig(max_steps=30)
    env = GoalTrackingEnv(world)
    rewards, info = _drive(env, lambda obs: np.zeros(2))
    assert len(rewards) == world.max_steps
    assert info["step"] == world.max_steps
    assert rewards[-1] == (0.0, False, True, "lost")
    assert all(r == (0.0, False, False, None) for r in rewards[:-1])


def test_step_after_the_end_or_before_reset_needs_reset() -> None:
    env = GoalTrackingEnv()
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))
    with pytest.raises(gymnasium.error.ResetNeeded):
        _ = env.position
    _drive(env, lambda obs: np.array([4.0, 0.0]))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))
    env.reset(seed=0)
    env.step(np.zeros(2))  # fine again


# --------------------------------------------------------------------------- observation


def test_observation_is_position_and_clipped_velocity() -> None:
    env = GoalTrackingEnv()
    obs, info = env.reset(options={"start": [1.0, 2.0]})
    np.testing.assert_array_equal(obs, [1.0, 2.0, 0.0, 0.0])
    assert info == {
        "distance": pytest.approx(np.hypot(1, 2)),
        "position": pytest.approx(np.array([1.0, 2.0])),
        "velocity": pytest.approx(np.zeros(2)),
        "step": 0,
        "outcome": None,
    }
    # actions are fractions of max_speed (4) per axis, clipped to [-1, 1]
    obs, *_ = env.step(np.array([2.5, -0.25], dtype=np.float32))
    np.testing.assert_array_equal(obs, [1.0 + 0.5 * 4.0, 2.0 - 0.5, 4.0, -1.0])
    np.testing.assert_array_equal(env.position, obs[:2])
    np.testing.assert_array_equal(env.path, [[1.0, 2.0], obs[:2]])
    assert obs in env.observation_space


def test_observations_stay_in_the_space_in_the_corner() -> None:
    env = GoalTrackingEnv()
    half = env.world.arena_half_size
    obs, _ = env.reset(options={"start": (half, half)})  # the corner belongs to the arena
    assert obs in env.observation_space
    obs, *_, info = env.step(np.array([1e9, 1e9]))
    assert info["outcome"] == "outside"
    assert obs in env.observation_space
    np.testing.assert_array_equal(obs[:2], env.observation_space.high[:2])


def test_info_position_is_a_copy() -> None:
    env = GoalTrackingEnv()
    _, info = env.reset(seed=0)
    info["position"][:] = 99.0
    assert env.position[0] != 99.0
    env.position[0] = 42.0
    assert env.position[0] != 42.0


@pytest.mark.parametrize(
    "start",
    [(30.0, 0.0), (0.0, -25.5), (np.nan, 0.0), (1.0,), (1.0, 2.0, 3.0), "ab", None],
)
def test_invalid_start_option_is_a_config_error(start) -> None:
    env = GoalTrackingEnv()
    if start is None:
        env.reset(options={"start": start})  # None means "sample one"
        return
    with pytest.raises(ConfigError):
        env.reset(options={"start": start})


def test_unknown_option_and_bad_action_are_config_errors() -> None:
    env = GoalTrackingEnv()
    with pytest.raises(ConfigError, match="unknown reset option"):
        env.reset(options={"strat": (0, 0)})
    env.reset(seed=0)
    for bad in ([1.0], [np.inf, 0.0], [[1.0, 2.0]]):
        with pytest.raises(ConfigError):
            env.step(np.array(bad))


def test_constructor_accepts_configs_and_rejects_others() -> None:
    world = WorldConfig(arena_half_size=10.0, start_radius=(3.0, 6.0))
    assert GoalTrackingEnv(Config(world=world)).world == world
    assert GoalTrackingEnv(world).world == world
    assert GoalTrackingEnv().world == WorldConfig()
    with pytest.raises(ConfigError):
        GoalTrackingEnv({"dt": 0.1})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="render_mode"):
        GoalTrackingEnv(render_mode="human")


# --------------------------------------------------------------------------- rendering


def test_rgb_array_rendering_draws_goal_and_path() -> None:
    env = GoalTrackingEnv(render_mode="rgb_array")
    env.reset(options={"start": (-15.0, 10.0)})
    first = env.render()
    assert first.shape == (200, 200, 3) and first.dtype == np.uint8
    centre = first[100, 100]  # the goal (0, 0) is in the middle of the picture
    assert centre[1] > centre[0] and centre[1] > centre[2]
    for _ in range(4):
        env.step(np.array([4.0, 0.0]))
    later = env.render()
    blue = (later[..., 2] > 150) & (later[..., 0] < 100)
    assert blue.sum() > 10  # the path
    assert not np.array_equal(first, later)
    env.close()
    env.close()


def test_render_without_mode_returns_none() -> None:
    env = GoalTrackingEnv()
    env.reset(seed=0)
    assert env.render() is None


# --------------------------------------------------------------------------- classify


def test_classify_boundaries_and_precedence() -> None:
    world = WorldConfig(goal=(24.0, 0.0), max_steps=10)
    half = world.arena_half_size
    assert classify((half, -half), 0, world) is None  # the border is inside
    assert classify((np.nextafter(half, np.inf), 0.0), 0, world) == "outside"
    assert classify((np.nan, 0.0), 0, world) == "outside"
    assert classify((24.0 - 1.5, 0.0), 3, world) == "success"  # the circle counts
    assert classify((25.1, 0.0), 3, world) == "outside"  # outside beats success
    assert classify((24.0, 0.5), 10, world) == "success"  # success beats lost
    assert classify((0.0, 0.0), 9, world) is None
    assert classify((0.0, 0.0), 10, world) == "lost"


def test_validate_start() -> None:
    world = WorldConfig()
    out = validate_start([3, 4], world)
    assert out.dtype == np.float64 and out.tolist() == [3.0, 4.0]
    with pytest.raises(ConfigError, match="outside the arena"):
        validate_start((0.0, 26.0), world)


# --------------------------------------------------------------------------- sample_starts


def test_sample_starts_lie_on_the_annulus_inside_the_arena() -> None:
    world = WorldConfig()
    starts = sample_starts(2000, 0, world)
    assert starts.shape == (2000, 2) and starts.dtype == np.float64
    r = np.hypot(*(starts - np.array(world.goal)).T)
    lo, hi = world.start_radius
    assert np.all((r >= lo) & (r <= hi))
    bound = world.arena_half_size * (1 - START_MARGIN_FRACTION)
    assert np.all(np.abs(starts) <= bound)
    # Uniform in area: with the default arena no candidate is rejected within radius
    # 24.75, so P(r^2 <= (lo^2 + hi^2) / 2) = 1/2 (the outer corners are clipped
    # slightly, so a little more than half).
    frac = np.mean(r**2 <= (lo**2 + hi**2) / 2)
    assert 0.47 < frac < 0.58


def test_sample_starts_keep_their_separation() -> None:
    world = WorldConfig()
    starts = sample_starts(100, np.random.default_rng(3), world, min_separation=2.0)
    d = np.hypot(*(starts[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 2.0


def test_sample_starts_is_deterministic_and_continues_a_generator() -> None:
    world = WorldConfig()
    a = sample_starts(5, 11, world, 0.5)
    b = sample_starts(5, 11, world, 0.5)
    assert a.tobytes() == b.tobytes()
    gen = np.random.default_rng(11)
    c = sample_starts(5, gen, world, 0.5)
    d = sample_starts(5, gen, world, 0.5)
    assert c.tobytes() == a.tobytes() and d.tobytes() != c.tobytes()


def _batch_starts(gen: np.random.Generator, world: WorldConfig) -> np.ndarray | None:
    """One start as the vectorized path draws it: 256 candidates on the shell, the
    first inside the shrunk arena and outside every goal disk."""
    r_in, r_out = world.start_radius
    radius = np.sqrt(gen.uniform(r_in**2, r_out**2, 256))
    angle = gen.uniform(0.0, 2.0 * np.pi, 256)
    cand = np.asarray(world.goal) + radius[:, None] * np.column_stack((np.cos(angle), np.sin(angle)))
    bound = world.arena_half_size * (1.0 - START_MARGIN_FRACTION)
    ok = np.all(np.abs(cand - np.asarray(world.arena_center)) <= bound, axis=1)
    goals = np.asarray(world.goals)
    ok &= np.all(((cand[:, None, :] - goals[None]) ** 2).sum(axis=2) > world.goal_radius**2, axis=1)
    return cand[np.argmax(ok)] if ok.any() else None


@pytest.mark.parametrize(
    "world",
    [
        WorldConfig(),
        WorldConfig(goal=(3.0, -2.0), arena_center=(1.0, 1.0)),
        WorldConfig(extra_goals=((10.0, 10.0), (-14.0, 3.0)), goal_radius=3.0),
        WorldConfig(start_radius=(0.5, 24.0), goal_radius=1.0),  # may start in the goal
        WorldConfig(start_radius=(20.0, 40.0)),  # most candidates outside the arena
    ],
)
def test_one_start_per_call_is_the_batch_path_bit_for_bit(world: WorldConfig) -> None:
    """The learner's per-episode start (:class:`StartSampler`, one at a time in the plane)
    is the vectorized path's, and leaves the generator where that path does."""
    sampler = StartSampler(world)
    for seed in range(40):
        g1, g2 = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(10):
            want = None
            while want is None:
                want = _batch_starts(g2, world)
            got = sampler(1, g1)
            assert got.shape == (1, 2) and got[0].tobytes() == want.tobytes()
        assert g1.random() == g2.random()


class _Scripted:
    """A stand-in generator whose ``uniform`` returns given values (then zeros)."""

    def __init__(self, *batches: np.ndarray) -> None:
        self.batches = list(batches)

    def uniform(self, low: float, high: float, size: int) -> np.ndarray:
        out = np.zeros(size)
        if self.batches:
            b = self.batches.pop(0)
            out[: len(b)] = b
        return out


def test_one_start_on_a_goal_circle_is_decided_as_the_batch_path_decides() -> None:
    """A candidate on a goal's circle where Python's ``x ** 2`` (``pow``) and numpy's
    (``x * x``) round differently, so that the two decide the goal test differently (found
    by a search over 200,000 draws): the one-at-a-time check decides as the batch path."""
    world = WorldConfig(start_radius=(0.5, 24.0), goal_radius=1.5)
    r2 = world.goal_radius**2
    u, angle = 2.25, 1.3631751652185653
    x, y = float(np.sqrt(u) * np.cos(angle)), float(np.sqrt(u) * np.sin(angle))
    assert (x**2 + y**2 > r2) != (x * x + y * y > r2)  # the case is a tricky one
    # the tricky candidate first, then one far from the goal that both paths accept
    us, angles = np.array([u, 100.0]), np.array([angle, 0.3])
    want = _batch_starts(_Scripted(us, angles), world)
    got = StartSampler(world)(1, _Scripted(us, angles))  # type: ignore[arg-type]
    assert want is not None and got[0].tobytes() == want.tobytes()


def test_start_sampler_gives_up_like_sample_starts() -> None:
    world = WorldConfig(arena_half_size=10.0, start_radius=(14.1, 14.1), goal_radius=1.0)
    gen = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="could not place 1 start positions"):
        StartSampler(world)(1, gen)


def test_sample_starts_edge_cases() -> None:
    world = WorldConfig()
    assert sample_starts(0, 0, world).shape == (0, 2)
    for bad_n in (-1, 2.5, True):
        with pytest.raises(ConfigError):
            sample_starts(bad_n, 0, world)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        sample_starts(3, 0, world, min_separation=-1.0)


def test_sample_starts_impossible_separation_is_a_clear_config_error() -> None:
    world = WorldConfig()
    with pytest.raises(ConfigError, match="could not place 50 start positions"):
        sample_starts(50, 0, world, min_separation=40.0)


def test_sample_starts_annulus_outside_the_arena_is_a_config_error() -> None:
    # A circle of radius 14.1 only meets the arena [-10, 10]^2 in its corners
    # (corner distance 14.14), which the margin (arena shrunk to 9.9) cuts off.
    world = WorldConfig(arena_half_size=10.0, start_radius=(14.1, 14.1), goal_radius=1.0)
    with pytest.raises(ConfigError, match="could not place"):
        sample_starts(1, 0, world)


def test_reset_draws_sample_starts_start_from_np_random() -> None:
    """The environment's random start is ``sample_starts(1, np_random, world)``, bit for bit,
    episode after episode (also after its world is replaced)."""
    from gymnasium.utils import seeding

    env = GoalTrackingEnv()
    rng, _ = seeding.np_random(5)
    obs, _ = env.reset(seed=5)
    assert obs[:2].tobytes() == sample_starts(1, rng, env.world)[0].tobytes()
    for _ in range(3):
        obs, _ = env.reset()
        assert obs[:2].tobytes() == sample_starts(1, rng, env.world)[0].tobytes()
    env.world = WorldConfig(goal=(5.0, 5.0))
    obs, _ = env.reset()
    assert obs[:2].tobytes() == sample_starts(1, rng, env.world)[0].tobytes()


# --------------------------------------------------------------------------- a box per axis
#: Wide along x, narrow along y, off the origin: inside the cube of the largest half side
#: is not inside the box.
BOX = WorldConfig(arena_half_size=(25.0, 10.0), arena_center=(3.0, -2.0), goal=(3.0, -2.0))


def test_the_outside_test_follows_each_axis() -> None:
    assert BOX.half_sizes.tolist() == [25.0, 10.0]
    assert classify((27.0, -2.0), 3, BOX) is None  # 24 from the centre along x
    assert classify((3.0, 8.0), 3, BOX) is None  # the border along y is inside
    assert classify((3.0, np.nextafter(8.0, np.inf)), 3, BOX) == "outside"
    assert classify((3.0, 9.0), 3, BOX) == "outside"  # 11 > 10 along y (inside the cube of 25)
    assert classify((29.0, -2.0), 3, BOX) == "outside"
    with pytest.raises(ConfigError, match=r"box of half sides \(25, 10\)"):
        validate_start((3.0, 9.0), BOX)


@settings(max_examples=200, deadline=None)  # the first call compiles the kernel
@given(
    st.lists(st.floats(0.5, 50.0), min_size=3, max_size=3),
    st.lists(st.floats(-80.0, 80.0), min_size=3, max_size=3),
    st.integers(1, 3),
)
def test_compiled_outside_test_equals_its_numpy_twin_on_box_worlds(halves, point, d) -> None:
    world = WorldConfig(
        dim=d, arena_half_size=tuple(halves[:d]), start_radius=(0.0, 0.4), goal_radius=0.1
    )
    params = world_params(world)
    x = np.array(point[:d])
    code = classify_code(x, 0, params)
    assert K.classify(x, 0, params) == code
    inside = all(abs(x[i]) <= halves[i] for i in range(d))
    assert (code != 3) == inside  # 3: outside


def test_starts_are_sampled_inside_the_box_along_each_axis() -> None:
    world = WorldConfig(arena_half_size=(25.0, 10.0), start_radius=(12.0, 22.0))
    starts = sample_starts(400, 0, world)
    bound = world.half_sizes * (1 - START_MARGIN_FRACTION)
    assert np.all(np.abs(starts) <= bound)
    assert np.abs(starts[:, 1]).max() > 9.0 and np.abs(starts[:, 0]).max() > 20.0  # all of the box
    # one start at a time (the plane's fast path) keeps the same bound and the same bits
    sampler, gen, ref = StartSampler(world), np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(50):
        one = sampler(1, gen)
        np.testing.assert_array_equal(one, sample_starts(1, ref, world))
        assert np.all(np.abs(one) <= bound)
    box3 = WorldConfig(dim=3, arena_half_size=(20.0, 20.0, 2.0), start_radius=(0.0, 15.0))
    starts3 = sample_starts(300, 1, box3)
    assert np.abs(starts3[:, 2]).max() <= 2.0 * (1 - START_MARGIN_FRACTION)
    assert np.abs(starts3[:, :2]).max() > 10.0


def test_the_spaces_and_the_picture_of_a_box_world_follow_each_axis() -> None:
    env = GoalTrackingEnv(BOX, render_mode="rgb_array")
    reach = np.array([25.0, 10.0]) + BOX.max_speed * BOX.dt
    np.testing.assert_array_equal(env.observation_space.low[:2], np.array(BOX.arena_center) - reach)
    np.testing.assert_array_equal(env.observation_space.high[:2], np.array(BOX.arena_center) + reach)
    obs, _ = env.reset(options={"start": (27.0, 7.5)})  # inside: 24 and 9.5 from the centre
    obs, *_, info = env.step(np.array([0.0, 1.0]))  # 2 units north: 11.5 > 10
    assert info["outcome"] == "outside" and obs in env.observation_space
    picture = env.render()
    scale = (env.render_size - 1) / (2 * float(reach.max()))  # the square view of the widest axis

    def pixel(x: float, y: float) -> np.ndarray:
        col = round((x - 3.0 + reach.max()) * scale)
        row = round((reach.max() - (y + 2.0)) * scale)
        return picture[row, col]

    white, grey = (255, 255, 255), tuple(pixel(3.0 + 26.5, -2.0 + 11.5))
    assert tuple(pixel(3.0 + 20.0, -2.0 + 5.0)) == white  # inside the box
    assert tuple(pixel(3.0 + 5.0, -2.0 + 12.0)) == grey != white  # inside the cube, not the box
    env3 = GoalTrackingEnv(WorldConfig(dim=3, arena_half_size=(20.0, 20.0, 2.0), start_radius=(0.0, 15.0)))
    np.testing.assert_array_equal(env3.observation_space.high[:3], [22.0, 22.0, 4.0])
