"""The reproduction: baselines, a tiny profile end to end, resume, report consistency."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.baselines.methods import CONTROLS, METHODS, make_learner, method_config
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.experiments.report import DISPLAY_TABLES
from dbnoil.experiments.reproduction import aggregate, reproduce
from dbnoil.experiments.runs import PROFILES, Profile, markdown_table, mean_ci, plan_runs, read_csv

REPO = Path(__file__).resolve().parents[2]
#: A minimal protocol (the paper's world, a one-point tuning grid) for tests that need a
#: reproduction of their own.
MICRO = Profile("micro", episodes=30, test_starts=3, seeds=1, rhos=(3.0,))


@pytest.fixture(scope="module")
def tiny(tiny_reproduction) -> Path:
    return tiny_reproduction


def test_baselines_differ_only_in_reward(expert) -> None:
    from dbnoil.baselines.irl import GridMDP, demonstrations_to_cells, maxent_irl
    from dbnoil.world.teacher import simulate_demonstrations

    cfg = Config()
    demos = simulate_demonstrations(20, seed=0)
    mdp = GridMDP.from_world(cfg.world, 2.0)
    irl = maxent_irl(mdp, demonstrations_to_cells(demos, mdp), iterations=20)
    learners = {
        m: make_learner(m, expert, cfg, seed=0, irl=irl) for m in METHODS if not m.startswith("BC")
    }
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
    with pytest.raises(ConfigError, match="behaviour cloning"):
        make_learner("BC-kNN", expert, cfg)
    with pytest.raises(ConfigError):
        method_config("DQN", cfg)


def test_tuned_hyperparameters_and_the_oil_q_variant(expert) -> None:
    cfg = Config()
    hyper = {"gamma": 0.6, "eta": 0.1, "cost_scale": 4.0}
    for m in (*METHODS, "OIL-Q"):
        c = method_config(m, cfg, hyper)
        assert (c.learner.gamma, c.learner.eta, c.learner.cost_scale) == (0.6, 0.1, 4.0)
    lrn = make_learner("OIL-Q", expert, cfg, seed=0, hyper=hyper)
    assert lrn.reward.kind == "imitation" and lrn.reward.update == "q_learning"
    assert lrn.costs.scale == 4.0
    lrn.learn(20)
    assert len(lrn.log) == 20
    with pytest.raises(ConfigError, match="unknown hyperparameter"):
        method_config("SL", cfg, {"rho": 2.0})


def test_self_learning_reward_is_the_distance_decrease(expert) -> None:
    """One greedy step straight at the goal earns exactly +1 per unit step under SL."""
    from dbnoil.learner.rewards import RewardSpec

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
    assert prof.seeds == 20 and PROFILES["quick"].seeds == 5
    specs = plan_runs(prof, 6)
    keys = {s.key for s in specs}
    assert len(keys) == len(specs)
    assert {s.method for s in specs} == {*METHODS, *CONTROLS, "OIL-Q"}
    assert {s.policy for s in specs if s.method == "OIL"} == {"global", "action", "state"}
    assert {s.state_cost for s in specs} == {"clg_prediction", "predicted_cluster"}
    assert {s.rho for s in specs} == set(prof.rhos)
    assert {s.seed for s in specs} == set(range(6))
    assert {s.scenario for s in specs} == {
        "paper", "swirl", "own_demos", "drift", "embodiment", "obstacle"
    }
    assert all(s.episodes == 4000 and s.test_starts == 300 for s in specs)
    # per seed: paper 6 methods (the paper's 4 and 2 behaviour clonings) and IRL's 2 controls
    # + 2 policies; swirl, own_demos, drift, embodiment and obstacle 8 methods each (new_starts
    # reuses the paper's runs); OIL-Q and 2 runs under the other reading of eq. (6) on
    # variant_seeds seeds, the 8 other rho values on rho_seeds seeds
    assert len(METHODS) == 6 and len(CONTROLS) == 2
    n = 6 * (8 + 2 + 5 * 8) + prof.variant_seeds * 3 + prof.rho_seeds * 8
    assert len(specs) == n
    # tuned values reach every run of their method
    chosen = {m: Hyperparameters(0.6, 0.1) for m in ("Q-learning", "SL")}
    chosen["OIL"] = Hyperparameters(0.3, 0.3, 4.0)
    tuned = plan_runs(prof, 2, chosen)
    default_scale = Config().learner.cost_scale
    for s in tuned:
        if s.method in ("Q-learning", "SL"):
            assert s.hyper == Hyperparameters(0.6, 0.1, default_scale)
        if s.method == "OIL":
            assert s.hyper.cost_scale == 4.0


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
                    "Deviations", "## Tuning", "Scenario `paper`", "Scenario `swirl`",
                    "Scenario `new_starts`", "Scenario `own_demos`", "Scenario `drift`",
                    "Scenario `embodiment`", "Holm", "Deep-RL"):
        assert section in report, section
    for png in ("fig3_methods.png", "fig4_quarters.png", "fig5_costs.png", "fig6_outcomes.png",
                "fig7_qstar_global.png", "fig8_qstar_policies.png", "table1_rho.png"):
        data = (tiny / "figures" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"figures/{png}" in report
    runs = sorted((tiny / "runs").glob("*.json"))
    assert len(runs) == len(plan_runs(PROFILES["tiny"]))
    # every table carries the scenario column
    for csv_path in sorted((tiny / "tables").glob("*.csv")):
        assert read_csv(csv_path) and "scenario" in read_csv(csv_path)[0], csv_path.name
    scenarios = {r["scenario"] for r in read_csv(tiny / "tables" / "methods.csv")}
    assert scenarios == {
        "paper", "swirl", "new_starts", "own_demos", "drift", "embodiment", "obstacle"
    }
    claims = read_csv(tiny / "tables" / "claims.csv")
    assert {c["scenario"] for c in claims} == scenarios
    for c in claims:  # p-values and their Holm correction are printed in the report
        assert 0 < float(c["p"]) <= float(c["p_holm"]) <= 1
        assert c["family"] in ("methods", "equivalence", "table1")
        # every label agrees with the sign of its rank-biserial correlation
        rb, higher = float(c["rank_biserial"]), c["better"] == "higher"
        favours_a = rb > 0 if higher else rb < 0
        if c["verdict"] == "holds" or "ranks in the claimed direction" in c["verdict"]:
            assert favours_a, c
        if c["verdict"] == "reversed" or "ranks against the claim" in c["verdict"]:
            assert rb != 0 and not favours_a, c
    assert {c["b"] for c in claims if c["family"] == "equivalence"} == {"SL", "BC-kNN", "BC-MLP"}
    assert all(c["family"] == "table1" for c in claims if c["claim"].startswith("rho_"))
    # the R_hat gap: best of 8 and the teacher's own cost beside the learner's
    (row,) = [r for r in read_csv(tiny / "tables" / "table2.csv")
              if r["policy"] == "R_hat" and r["state_cost"] == "clg_prediction"]
    for col in ("r_hat", "best_cost", "picked_best", "teacher_r_hat", "teacher_r_hat_noisy"):
        assert 0 <= float(row[col]) <= 1, col
    assert float(row["best_cost"]) <= float(row["r_hat"]) + 1e-12
    gap = {r["learner"]: r for r in read_csv(tiny / "tables" / "gap.csv")
           if r["policy"] == "R_hat" and r["state_cost"] == "clg_prediction"}
    assert set(gap) == {"OIL", "OIL-Q"} and gap["OIL-Q"]["update"] == "Q-learning"
    assert 0 <= float(gap["OIL-Q"]["picked_best"]) <= 1
    for p in runs:
        r = json.loads(p.read_text())
        cloned = r["spec"]["method"].startswith("BC")
        for stage in ("q",) if cloned else ("q", "qstar"):
            t = r["test"][stage]
            rest = 1 - t["success"] - t["lost"] - t["outside"]  # collisions, with obstacles only
            assert rest > -1e-9 and (r["spec"]["scenario"] == "obstacle" or abs(rest) < 1e-9)
            assert t["sted"] >= 0 and t["sspd"] >= 0  # SSPD on each method's own policy
        assert cloned == ("qstar" not in r["test"])  # behaviour cloning has no Q*
    methods = {r["method"] for r in read_csv(tiny / "tables" / "methods.csv")}
    assert {"BC-kNN", "BC-MLP"} <= methods


def test_report_tables_match_their_csvs(tiny: Path) -> None:
    report = (tiny / "report.md").read_text()
    tables = tiny / "tables"
    per_scenario = {"methods_display.csv", "claims_display.csv"}
    for display, (source, columns) in DISPLAY_TABLES.items():
        if display in per_scenario:
            for sc in {r["scenario"] for r in read_csv(tables / display)}:
                cols = [(h, c) for h, c, _, _ in columns if c != "scenario"]
                md = markdown_table(tables / display, cols, {"scenario": sc})
                assert md in report, (display, sc)
        else:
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
                if digits == "p":
                    np.testing.assert_allclose(float(srow[col]), float(nrow[col]), rtol=0.05)
                    continue
                if nrow[col] in ("", "nan"):
                    assert srow[col] == "n/a"
                    continue
                k = 100.0 if pct else 1.0
                vals = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", srow[col])]
                expect = [float(nrow[col]) * k]
                if f"{col}_lo" in nrow and nrow[f"{col}_lo"] != nrow[f"{col}_hi"]:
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
    for name in ("table2.csv", "fig5_costs.csv", "fig4_quarters.csv", "tuning.csv"):
        assert (tiny / "tables" / name).read_text() == (again / "tables" / name).read_text()
    tuning_files = {p: p.stat().st_mtime_ns for p in (again / "tuning").glob("*.json")}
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
    # the tuning runs are reused, not rerun (the choice and its edges are written again)
    tuning_files.pop(again / "tuning" / "chosen.json")
    tuning_files.pop(again / "tuning" / "edges.json")
    assert {p: p.stat().st_mtime_ns for p in tuning_files} == tuning_files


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
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True) as cluster, \
            distributed.Client(cluster):
        out = tmp_path / "dask"
        reproduce(MICRO, out=out, backend="dask")
    runs = list((out / "runs").glob("*.json"))
    assert len(runs) == len(plan_runs(MICRO))


def test_a_directory_made_anew_is_not_served_from_a_stale_cache(tmp_path) -> None:
    out = tmp_path / "fresh"
    reproduce(MICRO, out=out)
    shutil.rmtree(out)
    cfg = Config().with_updates(world={"goal_radius": 3.0})
    reproduce(MICRO, out=out, config=cfg)
    from dbnoil.experiments.runs import load_run_context

    _, _, used = load_run_context(out)
    assert used.world.goal_radius == 3.0
    on_disk = Config.from_dict(json.loads((out / "config.json").read_text()))
    assert on_disk.world.goal_radius == 3.0


def test_aggregate_reads_a_tuning_table_of_an_earlier_version(tiny: Path, tmp_path) -> None:
    """A reproduction written before a column existed (``irl_reward``, ``round`` of
    ``tables/tuning.csv``) is aggregated again: the display shows the column empty (it was
    a KeyError)."""
    old = tmp_path / "old"
    shutil.copytree(tiny, old)
    path = old / "tables" / "tuning.csv"
    rows = list(csv.DictReader(path.open()))
    dropped = [c for c in ("irl_reward", "round") if c in rows[0]]
    assert dropped, "the tuning table has the columns this test drops"
    keep = [c for c in rows[0] if c not in dropped]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keep, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    assert aggregate(old) == old / "report.md"
    shown = list(csv.DictReader((old / "tables" / "tuning_display.csv").open()))
    assert len(shown) == len(rows)
    for c in dropped:
        if c in shown[0]:
            assert {r[c] for r in shown} == {""}


def test_figures_drawn_by_two_workers_are_the_figures_drawn_in_one(tiny: Path, tmp_path) -> None:
    """draw_all(n_jobs=2) writes the same PNG bytes and the same Q* tables as in one process
    (each figure reads only the tables and learners, and writes only its own files)."""
    import shutil

    from dbnoil.experiments.figures import draw_all
    from dbnoil.experiments.runs import read_run_profile

    one, two = tmp_path / "one", tmp_path / "two"
    for d in (one, two):
        shutil.copytree(tiny, d, ignore=shutil.ignore_patterns("figures"))
    profile = read_run_profile(one)
    a = draw_all(one, profile, n_jobs=1)
    b = draw_all(two, profile, n_jobs=2)
    assert [p.name for p in a] == [p.name for p in b] and len(a) >= 8
    for p, q in zip(a, b, strict=True):
        assert p.read_bytes() == q.read_bytes(), p.name
    for t in sorted((one / "tables").glob("*.csv")):
        assert t.read_bytes() == (two / "tables" / t.name).read_bytes(), t.name
