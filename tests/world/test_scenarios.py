"""The scenarios of a reproduction: the swirl teacher, new test starts, per-seed refits."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import dbnoil
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.experiments.runs import PROFILES, FitSpec, plan_fits, read_csv, starts_for
from dbnoil.world.scenarios import (
    SCENARIOS,
    SWIRL_DEGREES,
    demonstration_seed,
    region_inner_radius,
    sample_region_starts,
    scenario_config,
)
from dbnoil.world.teacher import force_field, teacher_trajectory


# ----------------------------------------------------------------- (a) the swirl teacher
def test_swirl_rotates_the_field_and_keeps_its_speed() -> None:
    rng = np.random.default_rng(0)
    p = rng.uniform(-20, 20, size=(50, 2))
    goal = np.array([1.0, -2.0])
    radial = force_field(p, goal, 2.0, 1.5, 30.0)
    for deg in (-60.0, 30.0, 60.0, 85.0):
        v = force_field(p, goal, 2.0, 1.5, 30.0, swirl=deg)
        np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 1]), np.hypot(*radial.T), rtol=1e-12)
        # signed angle from the radial direction to the swirled one is the swirl
        ang = np.degrees(
            np.arctan2(
                radial[:, 0] * v[:, 1] - radial[:, 1] * v[:, 0],
                (radial * v).sum(axis=1),
            )
        )
        np.testing.assert_allclose(ang, deg, atol=1e-9)
    np.testing.assert_array_equal(force_field(p, goal, 2.0, 1.5, 30.0, swirl=0.0), radial)
    with pytest.raises(ConfigError):
        force_field(p, goal, 2.0, 1.5, 30.0, swirl=90.0)
    with pytest.raises(ConfigError):
        Config().with_updates(teacher={"swirl": 120.0})


def test_swirl_scenario_teacher_spirals_into_the_goal() -> None:
    cfg = scenario_config("swirl", Config())
    assert cfg.teacher.swirl == SWIRL_DEGREES == 60.0
    assert scenario_config("paper", Config()) == Config()
    straight = teacher_trajectory((15.0, 0.0), Config(), noise=False)
    spiral = teacher_trajectory((15.0, 0.0), cfg, noise=False)
    assert straight.outcome == spiral.outcome == "success"
    # the radial teacher stays on its ray; the swirling one turns about the goal
    assert np.max(np.abs(straight.true_positions[:, 1])) < 1e-9
    angles = np.unwrap(np.arctan2(spiral.true_positions[:, 1], spiral.true_positions[:, 0]))
    assert abs(angles[-1] - angles[0]) > np.pi / 2
    assert len(spiral) > len(straight)


# ----------------------------------------------------------------- (b) new test starts
def test_new_starts_lie_where_no_training_episode_started(expert) -> None:
    cfg = Config()
    gap = cfg.experiment.new_start_gap
    starts = sample_region_starts(400, 3, cfg.world, gap)
    r = np.hypot(starts[:, 0] - cfg.world.goal[0], starts[:, 1] - cfg.world.goal[1])
    assert np.all(r > cfg.world.start_radius[1] + gap)
    assert np.all(np.abs(starts) <= cfg.world.arena_half_size)
    assert region_inner_radius(cfg.world, gap) == cfg.world.start_radius[1] + gap
    # the learner's own training starts (first pair of each episode) never come there
    lrn = dbnoil.OILLearner(expert, cfg, seed=0).learn(200)
    pos, _, ep = lrn.pairs()
    first = pos[np.r_[0, np.flatnonzero(np.diff(ep)) + 1]]
    assert len(first) == 200
    d = np.sqrt(((starts[:, None, :] - first[None, :, :]) ** 2).sum(-1))
    assert d.min() >= gap
    # the teacher's demonstrations do not start there either
    demos = dbnoil.simulate_demonstrations(100, seed=0, config=cfg)
    d0 = np.array([p[0] for p in demos.true_positions])
    assert np.hypot(d0[:, 0], d0[:, 1]).max() <= cfg.world.start_radius[1]
    # the scenario's test starts are these, seeded per reported seed
    np.testing.assert_array_equal(
        starts_for(2, cfg, "outside_annulus", 5),
        sample_region_starts(5, np.random.default_rng(cfg.experiment.test_seed + 2), cfg.world, gap),
    )
    assert SCENARIOS["new_starts"].trains_like == "paper"
    with pytest.raises(ConfigError, match="no room"):
        sample_region_starts(3, 0, cfg.world, 100.0)


# ----------------------------------------------------------------- (c) per-seed refits
def test_own_demonstrations_per_seed() -> None:
    cfg = Config()
    base = cfg.experiment.demo_seed
    seeds = [demonstration_seed("own_demos", cfg, s) for s in range(20)]
    assert len(set(seeds)) == 20 and base not in seeds
    assert {demonstration_seed(s, cfg, 7) for s in ("paper", "swirl", "new_starts")} == {base}
    fits = plan_fits(PROFILES["paper"], 20)
    assert FitSpec("paper", None) in fits and FitSpec("swirl", None) in fits
    assert sorted(f.seed for f in fits if f.scenario == "own_demos") == list(range(20))
    assert not [f for f in fits if f.scenario == "new_starts"]


def test_tiny_reproduction_fits_each_world(tiny_reproduction: Path) -> None:
    out = tiny_reproduction
    paper = dbnoil.ExpertDBN.load(out / "expert.npz")
    swirl = dbnoil.ExpertDBN.load(out / "scenarios" / "swirl" / "expert.npz")
    own = [dbnoil.ExpertDBN.load(out / "scenarios" / "own_demos" / f"seed{s}" / "expert.npz")
           for s in range(2)]  # fmt: skip
    assert not paper.equals(swirl)
    assert not own[0].equals(own[1]) and not own[0].equals(paper)
    # the new-start scenario's numbers come from the paper's runs, tested from other starts
    run = json.loads((out / "runs" / "OIL-global_rho3_seed0.json").read_text())
    assert {"q", "qstar", "q_new", "qstar_new", "teacher"} <= set(run["test"])
    rows = {(r["scenario"], r["method"]): r for r in read_csv(out / "tables" / "methods.csv")}
    assert rows["new_starts", "OIL"]["train_success"] == rows["paper", "OIL"]["train_success"]
    assert ("new_starts", "OIL-Q") not in rows


def test_teacher_paths_match_the_one_start_teacher() -> None:
    from dbnoil.world.teacher import teacher_paths

    for cfg in (Config(), scenario_config("swirl", Config())):
        starts = np.vstack(
            [starts_for(0, cfg, "annulus", 40), starts_for(0, cfg, "outside_annulus", 20)]
        )
        paths = teacher_paths(starts, cfg)
        for s, p in zip(starts, paths, strict=True):
            ref = teacher_trajectory(s, cfg, noise=False).true_positions
            assert p.shape == ref.shape
            np.testing.assert_allclose(p, ref, rtol=0, atol=1e-12)
