"""The tuning protocol: one grid and one budget per method, disjoint from what is reported."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.experiments.files import read_run_result
from dbnoil.experiments.results import TestSummary, TuningChoice, TuningResult, TuningSpec
from dbnoil.experiments.runs import PROFILES, plan_runs, read_csv, starts_for
from dbnoil.experiments.tuning import (
    TUNED_METHODS,
    check_disjoint,
    plan_tuning,
    select,
    tuning_seeds,
    validation_start_seeds,
    validation_starts_for,
)


def _plan(profile="paper", cfg=None):
    prof = PROFILES[profile]
    cfg = Config() if cfg is None else cfg
    return prof, cfg, plan_tuning(
        prof.grid(), prof.tuning_seeds, prof.episodes, prof.validation_starts, cfg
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


def _result(method, gamma, eta, scale, seed, success, sted):
    spec = TuningSpec(method, Hyperparameters(gamma, eta, scale), seed, 100, 10)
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
    assert (chosen["SL"].hyper.gamma, chosen["SL"].success) == (0.95, 1.0)
    assert chosen["OIL"].hyper.cost_scale == 4.0
    assert [r[-1] for r in rows] == ["", "yes", "", "yes"]
    assert all(r[0] == "paper" for r in rows)


def test_tiny_reproduction_runs_with_the_tuned_values(tiny_reproduction: Path) -> None:
    out = tiny_reproduction
    chosen = json.loads((out / "tuning" / "chosen.json").read_text())
    assert set(chosen) == set(TUNED_METHODS)
    rows = read_csv(out / "tables" / "tuning.csv")
    prof = PROFILES["tiny"]
    knobs = ("method", "gamma", "eta", "cost_scale", "neighbours", "width", "epochs")
    assert len(rows) == len({tuple(r[k] for k in knobs) for r in rows})
    assert {r["method"] for r in rows if r["chosen"] == "yes"} == set(TUNED_METHODS)
    choices = {m: TuningChoice.from_dict(c) for m, c in chosen.items()}
    for spec in plan_runs(prof, prof.seeds, choices):
        run = read_run_result(out / "runs" / f"{spec.key}.json", spec)
        assert run.spec == spec
        if spec.method.startswith("BC"):  # the classifier's tuned knobs
            got = run.spec.hyper.cloning()
            assert got and all(chosen[spec.method][k] == v for k, v in got.items())
            continue
        assert run.spec.hyper.gamma == chosen[spec.method]["gamma"]
        assert run.spec.hyper.eta == chosen[spec.method]["eta"]
    # OIL-Q, the same reward with the standard update, is tuned at OIL's chosen cost scale
    oil_q = [r for r in rows if r["method"] == "OIL-Q"]
    assert oil_q and {float(r["cost_scale"]) for r in oil_q} == {chosen["OIL"]["cost_scale"]}
    assert chosen["OIL-Q"]["cost_scale"] == chosen["OIL"]["cost_scale"]
    report = (out / "report.md").read_text()
    for m, c in chosen.items():
        if m.startswith("BC"):
            knobs = " / ".join(str(c[k]) for k in ("neighbours", "width", "epochs") if c.get(k))
            assert f"| {m} | - | - | - | {knobs} |" in report
        else:
            assert f"| {m} | {c['gamma']:g} | {c['eta']:g} |" in report
