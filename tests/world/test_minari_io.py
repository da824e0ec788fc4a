"""Demonstrations exported as a Minari dataset of the goal-tracking environment."""

from __future__ import annotations

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import DataFormatError
from dbnoil.world.environment import GoalTrackingEnv
from dbnoil.world.minari_io import from_minari, to_minari

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")


def test_demonstrations_round_trip_through_minari(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    # noise-free: the teacher stops where the environment's rule stops (its odometry noise
    # could enter the goal disk a step earlier, and the episode would end there)
    demos = dbnoil.simulate_demonstrations(5, seed=3, noise=False)
    ds = to_minari(demos, "dbnoil/teacher-v0")
    assert ds.total_episodes == 5 and ds.total_steps == sum(len(z) - 1 for z in demos.positions)
    back = from_minari("dbnoil/teacher-v0", dt=demos.dt)
    for a, b in zip(back.positions, demos.positions, strict=True):
        np.testing.assert_array_equal(a, b)
    # every episode is the environment's own: replaying its actions from its start
    env = GoalTrackingEnv()
    for ep, z in zip(ds.iterate_episodes(), demos.positions, strict=True):
        assert ep.terminations[-1] or ep.truncations[-1]
        assert env.observation_space.contains(ep.observations[0])
        obs, _ = env.reset(options={"start": z[0]})
        for k, a in enumerate(ep.actions):
            obs, reward, terminated, truncated, _ = env.step(a)
            np.testing.assert_allclose(obs[:2], z[k + 1], atol=1e-5)  # float32 commands
            assert reward == ep.rewards[k]
            if terminated or truncated:
                break
        assert terminated == bool(ep.terminations[-1])


def test_the_world_must_match(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    demos = dbnoil.simulate_demonstrations(2, seed=1)
    with pytest.raises(DataFormatError, match="dt"):
        to_minari(demos, "dbnoil/bad-v0", dbnoil.Config().with_updates(world={"dt": 1.0}).world)


def test_a_recorded_path_is_cut_where_the_environment_would_stop(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    through = np.column_stack([np.linspace(10.0, -10.0, 21), np.zeros(21)])  # crosses G
    demos = dbnoil.Demonstrations.from_arrays([through], dt=0.5)
    ds = to_minari(demos, "dbnoil/through-v0")
    (ep,) = list(ds.iterate_episodes())
    assert len(ep.actions) == 9 and ep.terminations[-1] and ep.rewards[-1] == 1.0  # x = 1 < 1.5
