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
