"""The tuning protocol: one grid and one budget per method, disjoint from what is reported."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.baselines.irl_rewards import IRL_REWARDS
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.experiments.files import read_run_result
from dbnoil.experiments.results import TestSummary, TuningChoice, TuningResult, TuningSpec
from dbnoil.experiments.runs import PROFILES, plan_runs, read_csv, starts_for
from dbnoil.experiments.tuning import (
    TUNED_METHODS,
    check_disjoint,
    check_rows,
    check_seeds,
    check_start_seeds,
    plan_check,
    plan_tuning,
    select,
    tune,
    tuning_seeds,
    validation_start_seeds,
    validation_starts_for,
)


def _plan(profile="paper", cfg=None):
    prof = PROFILES[profile]
    cfg = Config() if cfg is None else cfg
    return (
        prof,
        cfg,
        plan_tuning(prof.grid(), prof.tuning_seeds, prof.episodes, prof.validation_starts, cfg),
    )


def test_same_grid_and_budget_for_every_method() -> None:
    prof, _, specs = _plan()
    assert {s.method for s in specs} == set(TUNED_METHODS)
    assert {(s.episodes, s.validation_starts) for s in specs} == {(prof.episodes, 100)}
    for m in TUNED_METHODS:
        mine = [s for s in specs if s.method == m]
        if m.startswith("BC"):
            knobs = {tuple(s.hyper.cloning().values()) for s in mine}
            want = (
                {(k,) for k in prof.grid_neighbours}
                if m == "BC-kNN"
                else {(w, e) for w in prof.grid_width for e in prof.grid_epochs}
            )
            assert knobs == want and {s.hyper.gamma for s in mine} == {None}
            continue
        assert {(s.hyper.gamma, s.hyper.eta) for s in mine} == {
            (g, e) for g in prof.grid_gamma for e in prof.grid_eta
        }
        scales = {s.hyper.cost_scale for s in mine}
        assert scales == (set(prof.grid_cost_scale) if m == "OIL" else {None})
        assert len({s.key for s in mine}) == len(mine)


def test_tuning_seeds_and_starts_never_overlap_the_reported_ones() -> None:
    prof, cfg, specs = _plan()
    n = prof.seeds
    reported = set(range(n))
    t_seeds = {s.seed for s in specs}
    assert t_seeds == set(tuning_seeds(prof.tuning_seeds, cfg))
    assert not t_seeds & reported
    test_seeds = {cfg.experiment.test_seed + s for s in reported}
    v_seeds = set(validation_start_seeds(prof.tuning_seeds, cfg))
    assert not v_seeds & test_seeds and not v_seeds & reported and not t_seeds & test_seeds
    # and no validation start is a test start of any reported seed (small budgets for speed)
    tests = np.vstack([starts_for(s, cfg, "annulus", 30) for s in range(n)])
    for spec in {s.seed: s for s in specs}.values():
        val = validation_starts_for(spec, cfg)
        assert len(val) == prof.validation_starts
        d = np.sqrt(((val[:, None, :] - tests[None, :, :]) ** 2).sum(-1))
        assert d.min() > 0
    check_disjoint(n, prof.tuning_seeds, cfg)
    with pytest.raises(ConfigError, match="tuning seeds and reported seeds"):
        check_disjoint(5, 2, cfg.with_updates(experiment={"tuning_seed": 3}))
    with pytest.raises(ConfigError, match="validation starts and test starts"):
        check_disjoint(5, 2, cfg.with_updates(experiment={"validation_seed": 10_004}))
    with pytest.raises(ConfigError):
        check_disjoint(2_000_000, 1, cfg)  # a million reported seeds reach the tuning seeds


def _result(method, gamma, eta, scale, seed, success, sted, scenario="paper", role="tune"):
    spec = TuningSpec(
        method, Hyperparameters(gamma, eta, scale), seed, 100, 10, scenario=scenario, role=role
    )
    nan = float("nan")
    validation = TestSummary(success, 0.0, 1 - success, 30.0, 0.5, nan, nan, sted, 1.0)
    return TuningResult(spec.key, spec, 0.9, validation)


def test_select_takes_the_best_success_then_the_lower_sted() -> None:
    rs = [
        _result("SL", 0.3, 0.3, None, 0, 1.0, 2.0),
        _result("SL", 0.3, 0.3, None, 1, 0.9, 2.0),  # mean 0.95
        _result("SL", 0.95, 0.3, None, 0, 1.0, 3.0),
        _result("SL", 0.95, 0.3, None, 1, 1.0, 3.0),  # mean 1.0: wins
        _result("OIL", 0.3, 0.3, 2.0, 0, 1.0, 1.5),
        _result("OIL", 0.3, 0.3, 4.0, 0, 1.0, 1.2),  # tie on success: lower STED wins
    ]
    chosen, rows = select(rs)
    assert (chosen["paper"]["SL"].hyper.gamma, chosen["paper"]["SL"].success) == (0.95, 1.0)
    assert chosen["paper"]["OIL"].hyper.cost_scale == 4.0
    assert [r[-2] for r in rows] == ["", "yes", "", "yes"]
    assert all(r[0] == "paper" for r in rows) and [r[-1] for r in rows] == [0, 0, 0, 0]


def test_selection_is_per_scenario_on_that_scenario_s_validation() -> None:
    rs = [
        _result("SL", 0.3, 0.3, None, 0, 1.0, 2.0),
        _result("SL", 0.95, 0.3, None, 0, 0.8, 2.0),
        _result("SL", 0.3, 0.3, None, 0, 0.5, 2.0, scenario="drift"),
        _result("SL", 0.95, 0.3, None, 0, 0.9, 2.0, scenario="drift"),
        # a check run (a fresh seed) never enters the selection
        _result("SL", 0.3, 0.3, None, 3_000_000, 1.0, 0.1, scenario="drift", role="check"),
    ]
    chosen, rows = select(rs)
    assert chosen["paper"]["SL"].hyper.gamma == 0.3
    assert chosen["drift"]["SL"].hyper.gamma == 0.95
    assert chosen["drift"]["SL"].success == 0.9
    assert [(r[0], r[2], r[-2]) for r in rows] == [
        ("paper", 0.3, "yes"),
        ("paper", 0.95, ""),
        ("drift", 0.3, ""),
        ("drift", 0.95, "yes"),
    ]
    runs = plan_runs(PROFILES["tiny"], 1, chosen)
    sl = {r.scenario: r.hyper.gamma for r in runs if r.method == "SL"}
    assert sl["paper"] == 0.3 and sl["drift"] == 0.95
    assert sl["swirl"] == Config().experiment.baseline_gamma  # not tuned: the default


def test_fresh_check_seeds_are_disjoint_from_tuning_validation_and_test_seeds() -> None:
    cfg = Config()
    prof = PROFILES["paper"]
    n = prof.seeds
    fresh = set(check_seeds(prof.check_seeds, cfg))
    fresh_starts = set(check_start_seeds(prof.check_seeds, cfg))
    tuning = set(tuning_seeds(prof.tuning_seeds, cfg))
    validation = set(validation_start_seeds(prof.tuning_seeds, cfg))
    tests = {cfg.experiment.test_seed + s for s in range(n)}
    assert len(fresh) == prof.check_seeds >= 3 and prof.tuning_seeds >= 3
    learners, starts = fresh | tuning | set(range(n)), fresh_starts | validation | tests
    assert len(learners) == len(fresh) + len(tuning) + n  # pairwise disjoint
    assert len(starts) == len(fresh_starts) + len(validation) + len(tests)
    assert not learners & starts
    check_disjoint(n, prof.tuning_seeds, cfg, prof.check_seeds)
    with pytest.raises(ConfigError, match="check seeds"):
        check_disjoint(5, 3, cfg.with_updates(experiment={"check_seed": 1_000_002}), 3)
    with pytest.raises(ConfigError, match="check starts"):
        check_disjoint(5, 3, cfg.with_updates(experiment={"check_start_seed": 10_003}), 3)
    chosen = {"paper": {"SL": TuningChoice(Hyperparameters(0.95, 0.3), 1.0, 1.0)}}
    specs = plan_check(chosen, prof, cfg)
    assert {s.seed for s in specs} == fresh and {s.role for s in specs} == {"check"}
    # their starts are neither validation nor test starts
    tune_spec = TuningSpec("SL", Hyperparameters(0.95, 0.3), min(tuning), 1, 30)
    val = validation_starts_for(tune_spec, cfg)
    test = starts_for(0, cfg, "annulus", 30)
    for spec in specs:
        got = validation_starts_for(
            spec.__class__(**{**spec.__dict__, "validation_starts": 30}), cfg
        )
        assert not np.isin(got, val).any() and not np.isin(got, test).any()
    assert len({s.key for s in specs}) == len(specs) and all(
        s.key.startswith("check-") for s in specs
    )


def test_tune_grows_each_scenario_s_grid_and_checks_the_choice_on_fresh_seeds() -> None:
    import dataclasses

    prof = dataclasses.replace(
        PROFILES["tiny"],
        scenarios=("paper", "drift"),
        tuning_seeds=3,
        grid_gamma=(0.3, 0.6, 0.9),
        grid_eta=(0.3,),
        grid_cost_scale=(1.0, 2.0),
        edge_steps=2,
        check_seeds=2,
    )
    cfg = Config()
    best_gamma = {"paper": 0.6, "drift": 0.99}  # inside the grid; past its top
    batches: list[list[TuningSpec]] = []

    def run(specs):
        batches.append(list(specs))
        out = []
        for s in specs:
            h = s.hyper
            if s.method.startswith("BC"):
                success = 1.0 - 0.01 * abs((h.neighbours or h.width or 1) - 5)
            else:
                success = 1.0 - abs(h.gamma - best_gamma[s.scenario])
                success -= 0.001 * (h.cost_scale or 0.0)
            nan = float("nan")
            v = TestSummary(success, 0.0, 1 - success, 30.0, 0.5, nan, nan, 1.0, 1.0)
            out.append(TuningResult(s.key, s, 0.9, v))
        return out

    got = tune(prof, cfg, run, methods=("OIL", "SL", "OIL-Q"))
    assert got.chosen["paper"]["SL"].hyper.gamma == 0.6
    assert got.chosen["drift"]["SL"].hyper.gamma == 0.99  # the grid grew to the range's bound
    paper_sl = [h.gamma for h in got.searches[("paper", "SL")].tried]
    assert paper_sl == [0.3, 0.6, 0.9]  # inside: no growth
    drift_sl = [h.gamma for h in got.searches[("drift", "SL")].tried]
    assert drift_sl == [0.3, 0.6, 0.9, 0.982, 0.99]  # twice past the top, the bound
    # the cost scale's best (the lowest) is on its edge: one lower value tried, it wins, then 0.25
    assert {h.cost_scale for h in got.searches[("paper", "OIL")].tried} >= {0.5, 0.25}
    # OIL-Q at OIL's chosen scale in each scenario
    for sc in ("paper", "drift"):
        assert got.chosen[sc]["OIL-Q"].hyper.cost_scale == got.chosen[sc]["OIL"].hyper.cost_scale
    # every setting on the three tuning seeds; the check on the two fresh seeds only
    tuned = [s for b in batches for s in b if s.role == "tune"]
    assert {s.seed for s in tuned} == set(tuning_seeds(3, cfg))
    assert {r.spec.seed for r in got.check} == set(check_seeds(2, cfg))
    assert {(r.spec.scenario, r.spec.method) for r in got.check} == {
        (sc, m) for sc in ("paper", "drift") for m in ("OIL", "SL", "OIL-Q")
    }
    rows = check_rows(got.chosen, got.check)
    assert len(rows) == 6 and all(r[5] == 2 for r in rows)
    assert all(r[-1] == pytest.approx(0.0) for r in rows)  # the toy score has no seed noise


def test_successive_halving_carries_the_best_third_and_chooses_among_them() -> None:
    """With halving 3, every grid setting trains on the first tuning seed and the best third
    of each method's settings, with those tied with them on success, on the other two; the
    choice is the best mean over three seeds among those, even where a setting left after
    one seed scored higher on it; a setting grown past an edge trains on the other seeds
    only where its first-seed success reaches the grid's cut."""
    import dataclasses

    prof = dataclasses.replace(
        PROFILES["tiny"],
        scenarios=("paper",),
        tuning_seeds=3,
        grid_gamma=(0.3, 0.6, 0.9),
        grid_eta=(0.1, 0.3),
        edge_steps=1,
        check_seeds=0,
        halving=3,
    )
    cfg = Config()
    first, *others = tuning_seeds(3, cfg)
    # seed-0 success by (gamma, eta); on the other seeds A = (0.3, 0.1) collapses; D =
    # (0.6, 0.1) ties with B on the first seed's success (with a worse STED): it goes on too
    seed0 = {(0.3, 0.1): 1.0, (0.9, 0.3): 0.99, (0.6, 0.3): 0.98,
             (0.6, 0.1): 0.99, (0.9, 0.1): 0.4, (0.3, 0.3): 0.3}  # fmt: skip
    later = {(0.3, 0.1): 0.5, (0.9, 0.3): 0.9, (0.6, 0.1): 0.8}
    sted0 = {(0.6, 0.1): 2.0}
    batches: list[list[TuningSpec]] = []

    def run(specs):
        batches.append(list(specs))
        out = []
        for s in specs:
            key = (s.hyper.gamma, s.hyper.eta)
            if key in seed0:
                success = seed0[key] if s.seed == first else later[key]
            elif key[0] > 0.9:  # grown past gamma's edge: makes the cut, then collapses
                success = 0.995 if s.seed == first else 0.5
            else:  # grown past eta's edge: below the cut
                success = 0.2
            nan = float("nan")
            sted = sted0.get(key, 1.0) if s.seed == first else 1.0
            v = TestSummary(success, 0.0, 1 - success, 30.0, 0.5, nan, nan, sted, 1.0)
            out.append(TuningResult(s.key, s, 0.9, v))
        return out

    got = tune(prof, cfg, run, methods=("SL",))
    grid_batch, carried_batch, *grown = batches
    assert [s.seed for s in grid_batch] == [first] * 6
    assert {(s.hyper.gamma, s.hyper.eta) for s in carried_batch} == {
        (0.3, 0.1), (0.9, 0.3), (0.6, 0.1)
    }  # fmt: skip
    assert sorted(s.seed for s in carried_batch) == sorted(others * 3)
    # B: (0.99 + 0.9 + 0.9) / 3 beats A's (1 + 0.5 + 0.5) / 3 and C's 0.98 on one seed
    choice = got.chosen["paper"]["SL"]
    assert (choice.hyper.gamma, choice.hyper.eta) == (0.9, 0.3)
    assert choice.success == pytest.approx((0.99 + 0.9 + 0.9) / 3)
    # gamma 0.9 and eta 0.3 are the grid's top edges: one value past each, on the first
    # seed; the one that reaches the cut (0.995 >= 0.99, the second best) on the others too
    assert len(grown) == 2
    assert len({(s.hyper.gamma, s.hyper.eta) for s in grown[0]}) == 2
    assert [s.seed for s in grown[0]] == [first, first]
    assert [s.hyper.gamma > 0.9 for s in grown[1]] == [True, True]
    assert sorted(s.seed for s in grown[1]) == sorted(others)
    _, rows = select(got.results, got.searches)
    n_seeds = {(r[2], r[3]): r[9] for r in rows}
    assert n_seeds[(0.6, 0.3)] == 1 and n_seeds[(0.3, 0.1)] == 3 and n_seeds[(0.9, 0.3)] == 3
    assert n_seeds[(0.6, 0.1)] == 3


def test_tiny_reproduction_runs_with_the_tuned_values(tiny_reproduction: Path) -> None:
    out = tiny_reproduction
    chosen = json.loads((out / "tuning" / "chosen.json").read_text())
    prof = PROFILES["tiny"]
    trained = [s for s in prof.scenarios if s not in ("new_starts",)]
    assert set(chosen) == set(trained)  # one choice per scenario that trains
    assert all(set(by) == set(TUNED_METHODS) for by in chosen.values())
    rows = read_csv(out / "tables" / "tuning.csv")
    knobs = (
        "scenario", "method", "gamma", "eta", "cost_scale", "neighbours", "width", "epochs",
        "irl_reward",
    )  # fmt: skip
    assert len(rows) == len({tuple(r[k] for k in knobs) for r in rows})
    assert {(r["scenario"], r["method"]) for r in rows if r["chosen"] == "yes"} == {
        (sc, m) for sc in trained for m in TUNED_METHODS
    }
    # IRL's grid spans its reward's variants too (the first round: the grid itself)
    for sc in trained:
        irl = [r for r in rows if r["method"] == "IRL" and r["scenario"] == sc]
        assert {r["irl_reward"] for r in irl} == set(IRL_REWARDS)
        grid = [r for r in irl if r["round"] == "0"]
        assert len(grid) == len(prof.grid_gamma) * len(prof.grid_eta) * len(IRL_REWARDS)
    choices = {
        sc: {m: TuningChoice.from_dict(c) for m, c in by.items()} for sc, by in chosen.items()
    }
    for spec in plan_runs(prof, prof.seeds, choices):
        run = read_run_result(out / "runs" / f"{spec.key}.json", spec)
        assert run.spec == spec
        mine = chosen[spec.scenario][spec.method]
        if spec.method.startswith("BC"):  # the classifier's tuned knobs
            got = run.spec.hyper.cloning()
            assert got and all(mine[k] == v for k, v in got.items())
            continue
        assert run.spec.hyper.irl_reward == mine.get("irl_reward")
        assert run.spec.hyper.gamma == mine["gamma"]
        assert run.spec.hyper.eta == mine["eta"]
    for sc in trained:
        # OIL-Q, the same reward with the standard update, is tuned at OIL's chosen cost scale
        oil_q = [r for r in rows if r["method"] == "OIL-Q" and r["scenario"] == sc]
        assert oil_q and {float(r["cost_scale"]) for r in oil_q} == {
            chosen[sc]["OIL"]["cost_scale"]
        }
        assert chosen[sc]["OIL-Q"]["cost_scale"] == chosen[sc]["OIL"]["cost_scale"]
        # tiny's gamma grid has two values, so the choice is on an edge and the grid grew
        assert any(r["round"] == "1" for r in rows if r["scenario"] == sc and r["method"] == "SL")
    check = read_csv(out / "tables" / "tuning_check.csv")
    assert {(r["scenario"], r["method"]) for r in check} == {
        (sc, m) for sc in trained for m in TUNED_METHODS
    }
    report = (out / "report.md").read_text()
    assert "**The check**" in report
    edges = json.loads((out / "tuning" / "edges.json").read_text())
    assert all(set(e) == {"scenario", "method", "edge"} for e in edges)
    assert ("The growth stopped" in report) == bool(edges)
    for sc, by in chosen.items():
        for m, c in by.items():
            if m.startswith("BC"):
                knobs = " / ".join(str(c[k]) for k in ("neighbours", "width", "epochs") if c.get(k))
                assert f"| {sc} | {m} | - | - | - | {knobs} |" in report
            else:
                assert f"| {sc} | {m} | {c['gamma']:g} | {c['eta']:g} |" in report


def test_the_largest_networks_are_handed_out_first_the_rest_as_planned() -> None:
    from dbnoil.experiments.reproduction import _longest_first

    def spec(method, **h):
        return TuningSpec(method, Hyperparameters(**h), 1_000_000, 100, 10)

    plan = [
        spec("OIL", gamma=0.3, eta=0.1),
        spec("BC-MLP", width=16, epochs=100),
        spec("SL", gamma=0.3, eta=0.1),
        spec("BC-MLP", width=32, epochs=900),
        spec("BC-kNN", neighbours=5),
        spec("BC-MLP", width=64, epochs=100),
    ]
    got = _longest_first(plan)
    assert [(s.method, s.hyper.width, s.hyper.epochs) for s in got[:3]] == [
        ("BC-MLP", 32, 900), ("BC-MLP", 64, 100), ("BC-MLP", 16, 100)
    ]  # fmt: skip  (width^2 x epochs: 921,600 > 409,600 > 25,600)
    assert [s.method for s in got[3:]] == ["OIL", "SL", "BC-kNN"]


def test_the_report_states_the_halving_and_how_many_settings_stopped(tmp_path: Path) -> None:
    """The report's tuning section names the halving and counts the settings that stopped
    after the first seed (from tables/tuning.csv's n_seeds); without halving it says nothing
    of it."""
    from dbnoil.experiments.report import _tuning_lines
    from dbnoil.experiments.runs import write_table
    from dbnoil.experiments.tuning import TUNING_HEADER

    def row(gamma, n, chosen=""):
        return ["paper", "SL", gamma, 0.3, "", "", "", "", "", n, 1.0, 0.9, 20.0, 0.9, chosen, 0]

    write_table(
        tmp_path / "tuning.csv",
        TUNING_HEADER,
        [row(0.3, 1), row(0.6, 3, "yes"), row(0.95, 1), row(0.99, 1)],
    )
    from dbnoil.experiments.report import DISPLAY_TABLES

    cols = [c for _, c, _, _ in DISPLAY_TABLES["tuning_display.csv"][1]]
    write_table(tmp_path / "tuning_display.csv", cols, [["x"] * len(cols)])
    text = " ".join(_tuning_lines(tmp_path, 3))
    assert "`profile.halving` = 3" in text and "best 1/3" in text and "on all 3" in text
    assert "3 of 4 settings stopped after the first seed" in text
    assert "halving" not in " ".join(_tuning_lines(tmp_path, 1))
