"""A world from the demonstrations: the expert carries it, learners use it, mismatches are refused."""

from __future__ import annotations

import numpy as np
import pytest

import dbnoil
from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.learner.oil import OILLearner, default_config
from dbnoil.world.from_data import world_fits, world_from_demonstrations

OFFSET = np.array([52_000.0, -13_000.0])


@pytest.fixture(scope="module")
def metres():
    """The teacher's tracks in metres, off the origin, sampled every 60 s (own data)."""
    d = dbnoil.simulate_demonstrations(60, seed=2)
    return Demonstrations.from_arrays([z * 1000 + OFFSET for z in d.positions], dt=60.0)


@pytest.fixture(scope="module")
def own_expert(metres):
    return dbnoil.fit_expert(metres, seed=2)


def test_the_world_holds_the_data_and_ends_in_its_goals(metres) -> None:
    w = world_from_demonstrations(metres)
    allz = np.concatenate(metres.positions)
    assert np.all(np.abs(allz - np.array(w.arena_center)) <= w.arena_half_size)
    assert w.dt == 60.0 and w.dim == 2
    assert len(w.start_points) == len(metres)
    longest = max(len(z) for z in metres.positions) - 1
    assert w.max_steps == int(np.ceil(1.5 * longest))
    goals = np.array(w.goals)
    to_goal = np.min(np.linalg.norm(metres.ends[:, None] - goals[None], axis=2), axis=1)
    assert np.mean(to_goal <= w.goal_radius + 1e-9) >= 0.5  # the radius is the median's
    starts = dbnoil.sample_starts(50, 0, w)
    near = np.min(np.linalg.norm(starts[:, None] - np.array(w.start_points)[None], axis=2), 1)
    assert np.all(near <= w.start_spread + 1e-9)
    away = np.min(np.linalg.norm(starts[:, None] - goals[None], axis=2), axis=1)
    assert np.all(away > w.goal_radius)  # no start has already succeeded
    assert world_fits(w, metres) and not world_fits(Config().world, metres)


def test_the_expert_carries_its_world_and_the_learner_uses_it(own_expert, metres, tmp_path):
    assert own_expert.world == world_from_demonstrations(metres)
    own_expert.save(tmp_path / "own.npz")
    loaded = dbnoil.ExpertDBN.load(tmp_path / "own.npz")
    assert loaded.world == own_expert.world  # saved in the expert file
    cfg = default_config(loaded)
    scale = loaded.metadata["data_scale"]
    assert cfg.world == loaded.world
    assert cfg.learner.rho == Config().learner.rho * scale["length"]
    lrn = OILLearner(loaded, seed=0).learn(600)
    assert lrn.config.world == loaded.world
    ev = lrn.evaluate(40, seed=1)
    assert ev.success_rate > 0.8  # in the paper's arena it would be 0: see below
    with pytest.raises(ConfigError, match=r"outside the world's arena.*half side"):
        OILLearner(loaded, Config().with_updates(world={"dt": 60.0}))
    with pytest.raises(ConfigError, match=r"expert's dt \(60 s\).*world\.dt = 0\.5"):
        OILLearner(loaded, Config())


def test_simulated_demonstrations_keep_the_configured_arena() -> None:
    expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    assert expert.world == Config().world
    assert default_config(expert) == Config()


def test_fit_expert_refuses_empty_motionless_and_misfit_data(metres) -> None:
    with pytest.raises(DataFormatError, match="Demonstrations"):
        dbnoil.fit_expert([])
    with pytest.raises(DataFormatError, match="at least one"):
        dbnoil.fit_expert(metres[:0])
    still = Demonstrations.from_arrays([np.zeros((10, 2)) + 3.0] * 3, dt=0.5)
    with pytest.raises(DataFormatError, match="move"):
        dbnoil.fit_expert(still)
    with pytest.raises(ConfigError, match=r"do not fit in config\.world"):
        dbnoil.fit_expert(metres, world="config")
    with pytest.raises(ConfigError, match="world must be"):
        dbnoil.fit_expert(metres, world="elsewhere")


def test_goals_only_where_tracks_end_by_stopping() -> None:
    import warnings

    from dbnoil.data.demonstrations import Demonstrations, DemonstrationsWarning
    from dbnoil.world.from_data import world_from_demonstrations

    rng = np.random.default_rng(3)
    berth = np.array([100.0, 50.0])
    tracks = []
    for _ in range(4):  # sail to the berth and stop there
        start = berth + rng.uniform(-60, 60, 2) + np.array([80.0, 0.0])
        frac = np.concatenate([np.linspace(0, 0.97, 20), 0.97 + 0.03 * np.linspace(0, 1, 6)])
        tracks.append(start + frac[:, None] * (berth - start))
    for _ in range(4):  # cut off mid-passage, far from the berth
        start = rng.uniform(-100, 0, 2)
        tracks.append(start + np.arange(26)[:, None] * np.array([3.0, 1.0]))
    demos = Demonstrations.from_arrays(tracks, dt=10.0)
    ends = world_from_demonstrations(demos)
    stops = world_from_demonstrations(demos, goals="stops")
    assert len(ends.goals) > 1
    assert all(np.linalg.norm(np.array(g) - berth) < 5.0 for g in stops.goals)
    assert stops.start_points == ends.start_points  # every track still gives a start
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DemonstrationsWarning)
        none = world_from_demonstrations(demos[4:], goals="stops")
    assert "no track ends by stopping" in str(caught[0].message)
    assert none.goals == world_from_demonstrations(demos[4:]).goals
    with pytest.raises(ConfigError, match="goals"):
        world_from_demonstrations(demos, goals="last")


# ----------------------------------------------------------------- a box per axis
def _flights(tmp_path) -> Demonstrations:
    from tests.data.synthetic_tracks import flights_csv

    path = flights_csv(tmp_path / "flights.csv", n=25)
    return Demonstrations.load(
        path, id_column="flight", position_columns="lon,lat,alt_m", coordinates="lonlat"
    )


def test_a_flight_world_is_a_box_whose_height_follows_the_altitudes(tmp_path) -> None:
    """25 flights over about 1,000 km climbing to 11 km: not a cube of +-600 km."""
    from dbnoil.learner.environment import LearnerActionsEnv
    from dbnoil.world.arena import START_MARGIN_FRACTION, sample_starts

    demos = _flights(tmp_path)
    w = world_from_demonstrations(demos)
    allz = np.concatenate(demos.positions)
    lo, hi = allz.min(axis=0), allz.max(axis=0)
    assert w.dim == 3 and not w.is_cube
    np.testing.assert_allclose(w.arena_center, 0.5 * (lo + hi))
    assert np.all(np.abs(allz - np.array(w.arena_center)) <= w.half_sizes)
    # each axis: half its extent times 1 + margin, plus the typical step along it
    moves = np.concatenate([np.abs(np.diff(z, axis=0)) for z in demos.positions])
    pad = np.median(moves[np.any(moves > 0, axis=1)], axis=0)
    np.testing.assert_allclose(w.half_sizes, 0.5 * (hi - lo) * 1.1 + pad, rtol=1e-12)
    assert w.arena_center[2] == 5500.0 and pad[2] == 540.0  # a climb of 9 m/s, a fix a minute
    assert w.half_sizes[2] == pytest.approx(6590.0)  # -1.09 to 12.09 km of altitude
    assert min(w.half_sizes[:2]) > 500_000.0  # the horizontal spread stays horizontal
    starts = sample_starts(200, 0, w)
    assert np.all(np.abs(starts - np.array(w.arena_center)) <= w.half_sizes * (1 - START_MARGIN_FRACTION))
    assert w.start_spread <= w.half_sizes.min()
    # the expert carries the box; its learner and environment use it
    expert = dbnoil.fit_expert(demos, seed=0)
    assert expert.world == w
    expert.save(tmp_path / "flights.npz")
    assert dbnoil.ExpertDBN.load(tmp_path / "flights.npz").world == w
    env = LearnerActionsEnv(expert)
    reach = w.half_sizes + env._velocity_bound() * w.dt
    np.testing.assert_allclose(env.observation_space.high[:3], np.array(w.arena_center) + reach)
    lrn = OILLearner(expert, seed=0).learn(3)
    assert lrn.table.shape[2] < lrn.table.shape[0] // 10  # few cells high, many wide
    lrn.save(tmp_path / "learner.npz")
    assert OILLearner.load(tmp_path / "learner.npz").config.world == w


def test_an_axis_the_data_never_move_along_is_a_thin_slab() -> None:
    from dbnoil.world.arena import sample_starts
    from dbnoil.world.from_data import FLAT_AXIS_FRACTION

    x = np.arange(30.0)[:, None] * np.array([2.0, 0.0]) + np.array([0.0, 7.0])
    demos = Demonstrations.from_arrays([x, x + np.array([5.0, 0.0])], dt=1.0)
    w = world_from_demonstrations(demos)
    assert w.arena_center[1] == 7.0
    assert w.half_sizes[1] == FLAT_AXIS_FRACTION * w.half_sizes[0]
    assert world_fits(w, demos)
    starts = sample_starts(20, 0, w)  # spread at most the slab's half side: starts still drawn
    assert np.all(np.abs(starts[:, 1] - 7.0) <= w.half_sizes[1])
