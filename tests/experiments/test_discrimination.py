"""Where success discriminates: the obstacle world's references and the ties at 100%, against
hand counts on the tiny reproduction's runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dbnoil._core.tables import read_csv
from dbnoil.baselines.methods import METHODS
from dbnoil.config import Config
from dbnoil.experiments.discrimination import (
    reference_outcomes,
    straight_walk_outcomes,
    tie_rows,
)
from dbnoil.experiments.files import read_run_result
from dbnoil.experiments.runs import read_run_profile
from dbnoil.world.arena import sample_starts
from dbnoil.world.scenarios import scenario_config


def test_the_straight_walk_fails_where_the_teacher_goes_around() -> None:
    cfg = scenario_config("obstacle", Config())
    starts = sample_starts(120, 4, cfg.world)
    ref = reference_outcomes(cfg, starts)
    assert np.all(ref["teacher"] == "success")
    walk = ref["nearest goal"]
    assert 0.3 < np.mean(walk == "collision") < 0.7
    assert set(walk) <= {"success", "collision"}
    # in the open world the same walk always arrives
    assert np.all(straight_walk_outcomes(Config(), starts) == "success")


def test_the_straight_walk_uses_the_learners_dynamics() -> None:
    drift = Config().with_updates(learner={"current": (3.0, 0.0)})  # faster than the walk
    out = straight_walk_outcomes(drift, [[12.0, 0.0], [0.0, 12.0]])
    assert out.tolist() == ["outside", "outside"]


def test_ties_and_the_obstacle_table_match_the_runs(tiny_reproduction: Path) -> None:
    profile = read_run_profile(tiny_reproduction)
    results = [read_run_result(p) for p in sorted((tiny_reproduction / "runs").glob("*.json"))]
    rows = {r[0]: r for r in tie_rows(profile, results)}
    assert set(rows) == set(profile.scenarios)
    for sc in ("paper", "obstacle"):
        main = [r for r in results if r.spec.scenario == sc and r.spec.policy == "global"
                and r.spec.rho == profile.main_rho and r.spec.state_cost == "clg_prediction"]  # fmt: skip
        succ: dict[str, dict[int, float]] = {}
        for r in main:
            if r.spec.method in METHODS:
                succ.setdefault(r.spec.method, {})[r.spec.seed] = r.test("q").success
        means = {m: np.mean(list(v.values())) for m, v in succ.items()}
        best = sorted(means, key=lambda m: (-means[m], METHODS.index(m)))[:2]
        tied = sum(succ[best[0]][s] == 1.0 and succ[best[1]][s] == 1.0 for s in succ[best[0]])
        _, a, b, *_, n, got, fewer = rows[sc]
        assert [a, b] == best and got == tied and fewer == (2 * tied < n)
    table = read_csv(tiny_reproduction / "tables" / "obstacle.csv")
    assert [r["policy"] for r in table] == [*METHODS, "teacher", "nearest goal"]
    teacher = next(r for r in table if r["policy"] == "teacher")
    assert float(teacher["success"]) == 1.0
    report = (tiny_reproduction / "report.md").read_text()
    assert "## Where test success discriminates" in report and "| nearest goal |" in report
