"""The reproduction: baselines, a tiny profile end to end, resume, report consistency."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from dbnoil.baselines import METHODS, make_learner, method_config
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.experiments import (
    PROFILES,
    aggregate,
    markdown_table,
    mean_ci,
    plan_runs,
    read_csv,
    reproduce,
)
from dbnoil.report import DISPLAY_TABLES

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny(tiny_reproduction) -> Path:
    return tiny_reproduction


def test_baselines_differ_only_in_reward(expert) -> None:
    from dbnoil.irl import GridMDP, demonstrations_to_cells, maxent_irl
    from dbnoil.teacher import simulate_demonstrations

    cfg = Config()
    demos = simulate_demonstrations(20, seed=0)
    mdp = GridMDP.from_world(cfg.world, 2.0)
    irl = maxent_irl(mdp, demonstrations_to_cells(demos, mdp), iterations=20)
    learners = {m: make_learner(m, expert, cfg, seed=0, irl=irl) for m in METHODS}
    oil = learners["OIL"]
    for m, lrn in learners.items():
        assert lrn.config.world == oil.config.world
        assert lrn.config.learner.rho == oil.config.learner.rho
        assert lrn.config.learner.epsilon_start == oil.config.learner.epsilon_start
        assert lrn.config.learner.epsilon_decay_episodes == oil.config.learner.epsilon_decay_episodes
        np.testing.assert_array_equal(lrn.costs.speeds, oil.costs.speeds)  # same actions
        if m != "OIL":
            assert lrn.reward.update == "q_learning"
            assert lrn.config.learner.gamma == cfg.experiment.baseline_gamma
    assert {lrn.reward.kind for lrn in learners.values()} == {"imitation", "sparse", "grid", "distance"}
    for lrn in learners.values():
        lrn.learn(60)
        assert len(lrn.log) == 60
    with pytest.raises(ConfigError):
        make_learner("IRL", expert, cfg)  # needs its reward
    with pytest.raises(ConfigError):
        method_config("DQN", cfg)


def test_self_learning_reward_is_the_distance_decrease(expert) -> None:
    """One greedy step straight at the goal earns exactly +1 per unit step under SL."""
    from dbnoil.rewards import RewardSpec

    cfg = Config().with_updates(world={"goal": (0.0, 0.0)})
    lrn = make_learner("SL", expert, cfg, seed=0)
    assert lrn.reward == RewardSpec(kind="distance", update="q_learning", name="SL")
    # start due east of the goal: action W (index 4) reduces the distance by one full step
    lrn.table.lookup_or_add(np.array([10.0, 0.0]))
    lrn.table.values[0] = [0, 0, 0, 0, 1, 0, 0, 0]
    cfg2 = cfg.with_updates(learner={"eta": 1.0, "gamma": 0.0})
    lrn.config = cfg2
    _, _, out = lrn._run(np.array([10.0, 0.0]), lrn.table, 0.0, True, np.random.default_rng(0))
    assert out.actions[0] == 4
    np.testing.assert_allclose(lrn.table.values[0, 4], 1.0, atol=1e-12)


def test_plan_covers_every_experiment() -> None:
    prof = PROFILES["paper"]
    specs = plan_runs(prof, 5)
    keys = {s.key for s in specs}
    assert len(keys) == len(specs)
    assert {s.method for s in specs} == set(METHODS)
    assert {s.policy for s in specs if s.method == "OIL"} == {"global", "action", "state"}
    assert {s.rho for s in specs} == set(prof.rhos)
    assert {s.seed for s in specs} == set(range(5))
    assert all(s.episodes == 4000 and s.test_starts == 300 for s in specs)
    # 4 methods + 2 extra policies + 8 extra rho values, per seed
    assert len(specs) == 5 * (4 + 2 + 8)


def test_mean_ci() -> None:
    from scipy.stats import t

    x = [1.0, 2.0, 4.0]
    m, lo, hi = mean_ci(x, bounds=(None, None))
    half = t.ppf(0.975, 2) * np.std(x, ddof=1) / np.sqrt(3)
    np.testing.assert_allclose([m, lo, hi], [7 / 3, 7 / 3 - half, 7 / 3 + half])
    # clipped to the quantity's range
    assert mean_ci(x)[1] == 0.0
    assert mean_ci([0.9, 1.0, 0.5], bounds=(0.0, 1.0))[2] == 1.0
    assert mean_ci([5.0]) == (5.0, 5.0, 5.0)
    assert all(np.isnan(mean_ci([])))


def test_tiny_profile_end_to_end(tiny: Path) -> None:
    report = (tiny / "report.md").read_text()
    for section in ("Table I", "Table II", "Fig. 3", "Fig. 4", "Fig. 5", "Fig. 6", "Fig. 7",
                    "Deviations"):
        assert section in report
    for png in ("fig3_methods.png", "fig4_quarters.png", "fig5_costs.png", "fig6_outcomes.png",
                "fig7_qstar_global.png", "fig8_qstar_policies.png", "table1_rho.png"):
        data = (tiny / "figures" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"figures/{png}" in report
    runs = sorted((tiny / "runs").glob("*.json"))
    assert len(runs) == len(plan_runs(PROFILES["tiny"]))
    for p in runs:
        r = json.loads(p.read_text())
        for stage in ("q", "qstar"):
            t = r["test"][stage]
            assert abs(t["success"] + t["lost"] + t["outside"] - 1) < 1e-9
            assert t["sted"] >= 0 and t["sspd"] >= 0


def test_report_tables_match_their_csvs(tiny: Path) -> None:
    report = (tiny / "report.md").read_text()
    tables = tiny / "tables"
    for display, (source, columns) in DISPLAY_TABLES.items():
        md = markdown_table(tables / display, [(h, c) for h, c, _, _ in columns])
        assert md in report, display
        shown = read_csv(tables / display)
        numbers = read_csv(tables / source)
        assert len(shown) == len(numbers)
        for srow, nrow in zip(shown, numbers, strict=True):
            for _, col, digits, pct in columns:
                if digits is None:
                    assert srow[col] == nrow[col]
                    continue
                k = 100.0 if pct else 1.0
                vals = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", srow[col])]
                expect = [float(nrow[col]) * k]
                if nrow[f"{col}_lo"] != nrow[f"{col}_hi"]:
                    expect += [float(nrow[f"{col}_lo"]) * k, float(nrow[f"{col}_hi"]) * k]
                np.testing.assert_allclose(vals, expect, atol=0.51 * 10.0**-digits, rtol=1e-5)


def test_tiny_profile_is_the_same_twice_and_resumes(tiny: Path, tmp_path) -> None:
    again = tmp_path / "again"
    reproduce("tiny", out=again, n_jobs=2)
    for p in sorted((tiny / "runs").glob("*.json")):
        a = json.loads(p.read_text())
        b = json.loads((again / "runs" / p.name).read_text())
        a["train"].pop("time_s")
        b["train"].pop("time_s")
        assert a == b, p.name
    for name in ("table2.csv", "fig5_costs.csv", "fig4_quarters.csv"):
        assert (tiny / "tables" / name).read_text() == (again / "tables" / name).read_text()
    # interrupted: two runs lost; resuming runs only those two
    victims = sorted((again / "runs").glob("*.json"))[:2]
    before = {p.name: json.loads(p.read_text()) for p in victims}
    for p in victims:
        p.unlink()
    reproduce("tiny", out=again, n_jobs=1)
    timing = json.loads((again / "timing.json").read_text())
    assert timing[-1]["runs_executed"] == 2
    for p in victims:
        after = json.loads(p.read_text())
        after["train"].pop("time_s")
        before[p.name]["train"].pop("time_s")
        assert after == before[p.name]
    reproduce("tiny", out=again, n_jobs=1)
    assert json.loads((again / "timing.json").read_text())[-1]["runs_executed"] == 0


def test_reproduce_refuses_a_directory_of_another_profile(tiny: Path, tmp_path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(tiny, copy)
    with pytest.raises(ConfigError, match="another profile"):
        reproduce("quick", out=copy)
    with pytest.raises(ConfigError):
        reproduce("huge", out=tmp_path / "x")  # type: ignore[arg-type]


def test_aggregate_rebuilds_the_report(tiny: Path) -> None:
    before = (tiny / "tables" / "table2.csv").read_text()
    path = aggregate(tiny)
    assert path == tiny / "report.md"
    assert (tiny / "tables" / "table2.csv").read_text() == before


def test_dask_backend_with_a_local_cluster(tmp_path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster, \
            distributed.Client(cluster):
        out = tmp_path / "dask"
        reproduce("tiny", out=out, seeds=1, backend="dask")
    runs = list((out / "runs").glob("*.json"))
    assert len(runs) == len(plan_runs(PROFILES["tiny"], 1))


def test_a_directory_made_anew_is_not_served_from_a_stale_cache(tmp_path) -> None:
    out = tmp_path / "fresh"
    reproduce("tiny", out=out, seeds=1)
    shutil.rmtree(out)
    cfg = Config().with_updates(world={"goal_radius": 3.0})
    reproduce("tiny", out=out, seeds=1, config=cfg)
    from dbnoil.experiments import _load_context

    _, _, used = _load_context(str(out))
    assert used.world.goal_radius == 3.0
    on_disk = Config.from_dict(json.loads((out / "config.json").read_text()))
    assert on_disk.world.goal_radius == 3.0
