"""Tests of dbnoil.world.teacher: the force field, teacher runs and simulated demonstrations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError
from dbnoil.world.arena import classify, sample_starts
from dbnoil.world.teacher import force_field, simulate_demonstrations, teacher_trajectory

DEFAULT = Config()
T = DEFAULT.teacher
W = DEFAULT.world


def _field(p, goal=(0.0, 0.0), beta=T.beta, lam=T.lam, psi=T.psi):
    return force_field(p, goal, beta, lam, psi)


# --------------------------------------------------------------------------- force field


def test_force_field_hand_computed_values() -> None:
    # (3, 4) is 5 from the origin: speed 2 - 1.5 exp(-25/30), direction (-0.6, -0.8).
    speed = 2.0 - 1.5 * math.exp(-25.0 / 30.0)
    assert speed == pytest.approx(1.3481027, abs=1e-7)
    np.testing.assert_allclose(_field([3.0, 4.0]), [-0.6 * speed, -0.8 * speed], rtol=1e-14)
    # Goal elsewhere: from (1, 1) to the goal (1, 3) is r = 2 straight up.
    speed = 3.0 - 1.0 * math.exp(-4.0 / 10.0)
    np.testing.assert_allclose(
        force_field([1.0, 1.0], (1.0, 3.0), 3.0, 1.0, 10.0), [0.0, speed], rtol=1e-14
    )
    # Far away the speed is beta.
    np.testing.assert_allclose(_field([-1e3, 0.0]), [2.0, 0.0], rtol=1e-14)


def test_force_field_is_zero_exactly_at_the_goal() -> None:
    v = _field([0.0, 0.0])
    assert v.tolist() == [0.0, 0.0]
    v = force_field([[2.0, -1.0], [5.0, 5.0]], (2.0, -1.0), 2.0, 2.0, 30.0)
    assert v[0].tolist() == [0.0, 0.0]
    assert np.all(np.isfinite(v))


def test_force_field_is_vectorized() -> None:
    rng = np.random.default_rng(0)
    p = rng.uniform(-20, 20, size=(5, 3, 2))
    v = _field(p)
    assert v.shape == (5, 3, 2)
    for idx in np.ndindex(5, 3):
        np.testing.assert_allclose(v[idx], _field(p[idx]), rtol=1e-15)
    # Points at the goal's direction: v is parallel to goal - p with the right norm.
    r = np.linalg.norm(p, axis=-1)
    np.testing.assert_allclose(
        np.linalg.norm(v, axis=-1), T.beta - T.lam * np.exp(-(r**2) / T.psi), rtol=1e-12
    )
    cos = np.sum(v * -p, axis=-1) / (np.linalg.norm(v, axis=-1) * r)
    np.testing.assert_allclose(cos, 1.0, rtol=1e-12)


def test_force_field_lam_equal_beta_slows_to_a_stop_at_the_goal() -> None:
    beta = lam = 2.0
    psi = 30.0
    # Near the goal the speed is beta (1 - exp(-r^2/psi)) ~ beta r^2 / psi.
    r = 1e-3
    v = force_field([r, 0.0], (0.0, 0.0), beta, lam, psi)
    assert v[0] == pytest.approx(-beta * r**2 / psi, rel=1e-6)
    # Euler steps of the noiseless field approach the goal monotonically and never
    # overshoot it: the teacher comes to a stop at the goal.
    x = np.array([2.0, 0.0])
    dist = []
    for _ in range(2000):
        x = x + 0.5 * force_field(x, (0.0, 0.0), beta, lam, psi)
        dist.append(x[0])
    dist = np.array(dist)
    assert np.all(dist > 0) and np.all(np.diff(dist) < 0)
    assert dist[-1] < 0.05
    # ... and the teacher itself still reaches the goal disk.
    cfg = Config().with_updates(teacher={"beta": 2.0, "lam": 2.0})
    run = teacher_trajectory((15.0, 0.0), cfg, noise=False)
    assert run.outcome == "success"


def test_force_field_lam_above_beta_and_bad_arguments_raise() -> None:
    with pytest.raises(ConfigError, match="lam must not exceed beta"):
        force_field([1.0, 1.0], (0.0, 0.0), 1.0, 1.5, 30.0)
    for beta, lam, psi in ((0.0, 0.0, 1.0), (1.0, -0.1, 1.0), (1.0, 0.5, 0.0), (np.nan, 0, 1)):
        with pytest.raises(ConfigError):
            force_field([1.0, 1.0], (0.0, 0.0), beta, lam, psi)
    with pytest.raises(ConfigError, match="length 1, 2 or 3"):
        force_field([1.0, 1.0, 1.0], (0.0, 0.0), 2.0, 1.0, 30.0)
    with pytest.raises(ConfigError, match="broadcast"):
        force_field(np.zeros((3, 2)), np.zeros((4, 2)), 2.0, 1.0, 30.0)


# --------------------------------------------------------------------------- teacher runs


def test_noiseless_teacher_reaches_the_goal_from_every_start() -> None:
    half = W.arena_half_size
    grid = np.linspace(-half, half, 11)
    starts = np.concatenate(
        [
            sample_starts(300, 0, W),
            np.array([(x, y) for x in grid for y in grid]),
        ]
    )
    for start in starts:
        run = teacher_trajectory(start, noise=False)
        assert run.outcome == "success", start
        assert len(run) - 1 < W.max_steps
        np.testing.assert_array_equal(run.positions, run.true_positions)


def test_teacher_run_structure() -> None:
    run = teacher_trajectory((12.0, -9.0), rng=1)
    k = len(run)
    assert run.true_positions.shape == run.positions.shape == (k, 2)
    assert run.times.shape == (k,)
    np.testing.assert_array_equal(run.times, np.arange(k) * W.dt)
    assert run.true_positions[0].tolist() == [12.0, -9.0]  # the start is included
    # The final point is the first one the stop rule classifies, and it is kept.
    assert classify(run.true_positions[-1], k - 1, W) == run.outcome == "success"
    for j in range(1, k - 1):
        assert classify(run.true_positions[j], j, W) is None
    for arr in (run.true_positions, run.positions, run.times):
        assert not arr.flags.writeable


def test_noiseless_velocities_equal_the_force_field() -> None:
    run = teacher_trajectory((-7.0, 16.0), noise=False)
    x = run.true_positions
    v = np.diff(x, axis=0) / W.dt
    np.testing.assert_allclose(v, _field(x[:-1]), rtol=1e-9, atol=1e-12)


def test_noisy_velocities_are_the_force_field_plus_motion_noise() -> None:
    rng = np.random.default_rng(2)
    residuals, odometry = [], []
    for start in sample_starts(20, rng, W):
        run = teacher_trajectory(start, rng=rng)
        x = run.true_positions
        residuals.append(np.diff(x, axis=0) / W.dt - _field(x[:-1]))
        odometry.append(run.positions - x)
    res = np.concatenate(residuals)
    odo = np.concatenate(odometry)
    assert len(res) > 300
    np.testing.assert_allclose(res.mean(axis=0), 0.0, atol=0.03)
    np.testing.assert_allclose(res.std(axis=0), T.motion_noise / W.dt, rtol=0.15)
    np.testing.assert_allclose(odo.mean(axis=0), 0.0, atol=0.03)
    np.testing.assert_allclose(odo.std(axis=0), T.odometry_noise, rtol=0.15)


def test_teacher_is_reproducible_and_rejects_bad_input() -> None:
    a = teacher_trajectory((10.0, 10.0), rng=5)
    b = teacher_trajectory((10.0, 10.0), rng=5)
    assert a.positions.tobytes() == b.positions.tobytes()
    assert a.true_positions.tobytes() == b.true_positions.tobytes()
    with pytest.raises(ConfigError, match="outside the arena"):
        teacher_trajectory((30.0, 0.0))
    with pytest.raises(ConfigError):
        teacher_trajectory((np.nan, 0.0))
    with pytest.raises(ConfigError):
        teacher_trajectory((1.0, 1.0), W)  # type: ignore[arg-type]


def test_a_teacher_that_cannot_reach_the_goal_is_lost() -> None:
    cfg = Config().with_updates(world={"max_steps": 5})
    run = teacher_trajectory((20.0, 0.0), cfg, noise=False)
    assert run.outcome == "lost" and len(run) == 6


# --------------------------------------------------------------------------- demonstrations


def test_simulated_demonstrations_have_distinct_starts_and_ids() -> None:
    demos = simulate_demonstrations(40, seed=0)
    assert isinstance(demos, Demonstrations)
    assert len(demos) == 40 and demos.ids == tuple(range(40))
    true_starts = np.array([z[0] for z in demos.true_positions])
    d = np.linalg.norm(true_starts[:, None] - true_starts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min() >= T.min_start_separation
    assert len({s.tobytes() for s in demos.starts}) == 40
    assert demos.dt == W.dt
    assert demos.true_positions is not None
    for traj in demos:
        assert traj.true_z is not None and traj.true_z.shape == traj.z.shape
        assert classify(traj.true_z[-1], len(traj) - 1, W) == "success"


def test_same_seed_same_bits_different_seed_different_bits() -> None:
    a = simulate_demonstrations(10, seed=42)
    b = simulate_demonstrations(10, seed=42)
    c = simulate_demonstrations(10, seed=43)
    assert a == b
    for x, y in zip(a.positions, b.positions, strict=True):
        assert x.tobytes() == y.tobytes()
    for x, y in zip(a.true_positions, b.true_positions, strict=True):
        assert x.tobytes() == y.tobytes()
    assert a != c


def test_simulate_demonstrations_uses_the_config() -> None:
    cfg = Config().with_updates(world={"dt": 0.25}, teacher={"odometry_noise": 0.0})
    demos = simulate_demonstrations(3, seed=1, config=cfg)
    assert demos.dt == 0.25
    for z, true_z in zip(demos.positions, demos.true_positions, strict=True):
        np.testing.assert_array_equal(z, true_z)
    quiet = simulate_demonstrations(3, seed=1, noise=False)
    for z, true_z in zip(quiet.positions, quiet.true_positions, strict=True):
        np.testing.assert_array_equal(z, true_z)


def test_simulate_demonstrations_rejects_bad_arguments() -> None:
    for n in (0, -3, 1.5):
        with pytest.raises(ConfigError):
            simulate_demonstrations(n)  # type: ignore[arg-type]
    # A start annulus reaching into the goal disk gives one-step runs.
    cfg = Config().with_updates(world={"start_radius": (0.0, 1.6)})
    with pytest.raises(ConfigError, match="at least 3 points"):
        simulate_demonstrations(5, seed=0, config=cfg)
