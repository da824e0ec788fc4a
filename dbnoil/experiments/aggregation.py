"""A reproduction's tables, from its finished runs: the numbers behind every table and figure.

:func:`aggregate` reads the runs of ``OUT`` (or takes them), writes every table of
the paper as a CSV in ``OUT/tables`` (each with a ``scenario`` column: ``methods``,
``fig3_curves``, ``table1``, ``table2``, ``gap``, ``fig5_costs``, ``fig4_quarters``,
``claims``), draws the figures from them (:mod:`dbnoil.experiments.figures`) and
writes ``OUT/report.md`` (:mod:`dbnoil.experiments.report`). Every number is a mean
over seeds with its 95% Student-t interval (:func:`dbnoil.experiments.runs.mean_ci`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.tables import read_csv
from dbnoil.baselines.methods import (
    CLONING_METHODS,
    CONTROLS,
    IMITATION_METHODS,
    METHODS,
    VARIANTS,
)
from dbnoil.evaluation.stats import collapsed_seeds
from dbnoil.experiments import figures as report_figures
from dbnoil.experiments.claims import CLAIMS_HEADER, claims
from dbnoil.experiments.discrimination import (
    OBSTACLE_HEADER,
    TIES_HEADER,
    obstacle_rows,
    tie_rows,
)
from dbnoil.experiments.files import read_run_result
from dbnoil.experiments.irl_agreement import AGREEMENT_HEADER, irl_agreement_rows
from dbnoil.experiments.report import write_report
from dbnoil.experiments.results import POLICIES, STATE_COSTS, RunResult
from dbnoil.experiments.runs import (
    OUTCOMES,
    PAPER,
    POLICY_LABEL,
    RATE,
    Profile,
    mean_ci,
    read_run_profile,
    write_table,
)
from dbnoil.experiments.selection import rho_sweep, scenario_runs, select_runs
from dbnoil.world.scenarios import get_scenario

__all__ = ["GAP_HEADER", "METHODS_HEADER", "SAMPLE_HEADER", "TABLE1_HEADER", "aggregate"]

METHODS_HEADER = ["scenario", "method", "n_seeds", "gamma", "eta", "cost_scale"]
for _stage in ("train", "test_q", "test_qstar"):
    for _q in (*OUTCOMES, "actions"):
        METHODS_HEADER += [f"{_stage}_{_q}", f"{_stage}_{_q}_lo", f"{_stage}_{_q}_hi"]
    METHODS_HEADER.append(f"{_stage}_collapsed")
for _stage in ("test_q", "test_qstar"):
    for _metric in ("sted", "sspd", "r_hat"):
        METHODS_HEADER += [
            f"{_stage}_{_metric}",
            f"{_stage}_{_metric}_lo",
            f"{_stage}_{_metric}_hi",
        ]
METHODS_HEADER += ["train_time_s", "train_time_s_lo", "train_time_s_hi"]


GAP_HEADER = ["scenario", "learner", "update", "policy", "state_cost", "n_seeds"]
for _metric in (
    "test_success",
    "r_hat",
    "best_cost",
    "picked_best",
    "teacher_r_hat",
    "teacher_r_hat_noisy",
):
    GAP_HEADER += [_metric, f"{_metric}_lo", f"{_metric}_hi"]


def _binned_curves(
    out: Path,
    runs: Sequence[RunResult],
    column: str,
    n_bins: int,
    logs: dict[str, list[dict[str, str]]],
) -> np.ndarray:
    """``(n_runs, n_bins)`` per-run bin means of a log column (success: 1 for a success).

    ``logs`` holds the run logs already read during this aggregation (each CSV is
    read once, however many curves it feeds).
    """
    rows = []
    for r in runs:
        if r.key not in logs:
            logs[r.key] = read_csv(out / "runs" / f"{r.key}.log.csv")
        log = logs[r.key]
        if column == "success":
            v = np.array([row["outcome"] == "success" for row in log], dtype=float)
        else:
            v = np.array([float(row[column]) for row in log])
        parts = np.array_split(v, n_bins)
        rows.append([float(np.nanmean(p)) if len(p) else math.nan for p in parts])
    return np.array(rows)


def _method_rows(
    out: Path,
    profile: Profile,
    results: Sequence[RunResult],
    logs: dict[str, list[dict[str, str]]],
    n_bins: int,
) -> tuple[list[list[Any]], list[list[Any]]]:
    """``methods.csv`` (one row per scenario and method) and ``fig3_curves.csv``."""
    rows, fig3 = [], []
    for scenario in profile.scenarios:
        trains = get_scenario(scenario).trains
        for method in (*METHODS, *CONTROLS, *VARIANTS):
            rs, sfx = scenario_runs(results, scenario, profile.main_rho, method=method)
            if not rs:
                continue
            if method in VARIANTS and not trains:
                continue
            h = rs[0].spec.hyper
            row: list[Any] = [scenario, method, len(rs), h.gamma, h.eta]
            row.append(h.cost_scale if method in IMITATION_METHODS else "")
            for stage in ("train", "q", "qstar"):
                src = [r.train if stage == "train" else r.test(stage, sfx) for r in rs]
                for o in OUTCOMES:
                    row += list(mean_ci([getattr(s, o) for s in src], bounds=RATE))
                row += list(mean_ci([s.mean_actions for s in src]))
                cloned = stage == "train" and method in CLONING_METHODS  # no training episodes
                row.append("" if cloned else collapsed_seeds([s.success for s in src]))
            for stage in ("q", "qstar"):
                for metric in ("sted", "sspd", "r_hat"):
                    row += list(mean_ci([getattr(r.test(stage, sfx), metric) for r in rs]))
            row += list(mean_ci([r.train.time_s for r in rs]))
            rows.append(row)
            if trains and method not in CLONING_METHODS:
                a = _binned_curves(out, rs, "n_actions", n_bins, logs)
                s = _binned_curves(out, rs, "success", n_bins, logs)
                for b in range(n_bins):
                    ep = (b + 0.5) * profile.episodes / n_bins
                    fig3.append(
                        [scenario, method, ep, *mean_ci(a[:, b]), *mean_ci(s[:, b], bounds=RATE)]
                    )
    return rows, fig3


def _teacher_values(rs: Sequence[RunResult], metric: str) -> list[float]:
    return [getattr(r.teacher, metric) if r.teacher is not None else math.nan for r in rs]


def _gap_rows(results: Sequence[RunResult], rho0: float) -> list[list[Any]]:
    """What the R_hat gap is made of, for OIL (each policy and reading) and for OIL-Q.

    Greedy tests on Q*: the learner's cost, the best of the 8 actions at each step of
    its own path, how often it took that cheapest action, and the teacher's own cost
    along its paths from the same starts (noise-free and with its noise).
    """
    rows = []
    learners = [("OIL", "eq. (11) (renormalised)", p, sc) for sc in STATE_COSTS for p in POLICIES]
    learners.append(("OIL-Q", "Q-learning", "global", "clg_prediction"))
    for method, update, policy, state_cost in learners:
        rs = select_runs(
            results, scenario="paper", method=method, policy=policy, rho=rho0, state_cost=state_cost
        )
        if not rs:
            continue
        row: list[Any] = ["paper", method, update, POLICY_LABEL[policy], state_cost, len(rs)]
        row += list(mean_ci([r.test("qstar").success for r in rs], bounds=RATE))
        for metric in ("r_hat", "best_cost", "picked_best"):
            row += list(mean_ci([getattr(r.test("qstar"), metric) for r in rs], bounds=RATE))
        for metric in ("r_hat", "r_hat_noisy"):
            row += list(mean_ci(_teacher_values(rs, metric), bounds=RATE))
        rows.append(row)
    return rows


TABLE1_HEADER = [
    "scenario",
    "rho",
    "n_seeds",
    "train_success",
    "train_success_lo",
    "train_success_hi",
    "test_success",
    "test_success_lo",
    "test_success_hi",
    "time_s",
    "time_s_lo",
    "time_s_hi",
    "n_states",
    "n_states_lo",
    "n_states_hi",
    "paper_success",
    "paper_time_s",
]


def _table1_rows(results: Sequence[RunResult], profile: Profile) -> list[list[Any]]:
    """Table I: the rho sweep in the paper's world."""
    rows = []
    for rho, rs in rho_sweep(results, profile).items():
        if not rs:
            continue
        ps, pt = PAPER["table1"].get(rho, (math.nan, math.nan))
        rows.append(
            [
                "paper",
                f"{rho:g}",
                len(rs),
                *mean_ci([100 * r.train.success for r in rs], bounds=(0.0, 100.0)),
                *mean_ci([100 * r.test("qstar").success for r in rs], bounds=(0.0, 100.0)),
                *mean_ci([r.train.time_s for r in rs]),
                *mean_ci([r.train.n_states for r in rs]),
                ps,
                pt,
            ]
        )
    return rows


def _table2_header() -> list[str]:
    header = ["scenario", "policy", "state_cost", "n_seeds"]
    for metric in ("success", "lost", "outside"):
        header += [metric, f"{metric}_lo", f"{metric}_hi"]
    header.append("collapsed")
    for metric in (
        "sted",
        "sspd",
        "q_success",
        "r_hat",
        "best_cost",
        "picked_best",
        "teacher_r_hat",
        "teacher_r_hat_noisy",
    ):
        header += [metric, f"{metric}_lo", f"{metric}_hi"]
    return [*header, "paper_success", "paper_lost", "paper_outside", "paper_sted", "paper_sspd"]


def _table2_rows(
    out: Path,
    results: Sequence[RunResult],
    rho0: float,
    logs: dict[str, list[dict[str, str]]],
    n_bins: int,
) -> tuple[list[list[Any]], dict[str, np.ndarray]]:
    """Table II under both readings of eq. (6), and Fig. 5's binned costs (R_hat, default reading)."""
    rows = []
    fig5: dict[str, np.ndarray] = {}
    for state_cost in STATE_COSTS:
        for policy in POLICIES:
            rs = select_runs(
                results,
                scenario="paper",
                method="OIL",
                policy=policy,
                rho=rho0,
                state_cost=state_cost,
            )
            if not rs:
                continue
            paper = PAPER["table2"][policy]
            qs = [r.test("qstar") for r in rs]
            row: list[Any] = ["paper", POLICY_LABEL[policy], state_cost, len(rs)]
            for metric in ("success", "lost", "outside"):
                row += [100 * v for v in mean_ci([getattr(t, metric) for t in qs], bounds=RATE)]
            row.append(collapsed_seeds([t.success for t in qs]))
            for metric in ("sted", "sspd"):
                row += list(mean_ci([getattr(t, metric) for t in qs]))
            row += [100 * v for v in mean_ci([r.test("q").success for r in rs], bounds=RATE)]
            # the gap: learner's R_hat (test, Q*), best of the 8 actions along its path, the
            # teacher's own R_hat (noise-free, noisy), how often greedy picked the best
            for metric in ("r_hat", "best_cost", "picked_best"):
                row += list(mean_ci([getattr(t, metric) for t in qs], bounds=RATE))
            for metric in ("r_hat", "r_hat_noisy"):
                row += list(mean_ci(_teacher_values(rs, metric), bounds=RATE))
            row += [paper[k] for k in ("success", "lost", "outside", "sted", "sspd")]
            rows.append(row)
            if policy == "global" and state_cost == "clg_prediction":
                for col in ("p_dot", "p_ddot", "r_hat"):
                    fig5[col] = _binned_curves(out, rs, col, n_bins, logs)
    return rows, fig5


SAMPLE_HEADER = [
    "scenario",
    "method",
    "episodes",
    "n_seeds",
    "test_success",
    "test_success_lo",
    "test_success_hi",
    "test_sted",
    "test_sted_lo",
    "test_sted_hi",
    "episodes_to_90",
    "episodes_to_90_lo",
    "episodes_to_90_hi",
    "seeds_reaching_90",
]


def _episodes_to(log: list[dict[str, str]], level: float = 0.9, window: int = 50) -> float:
    """The first episode at which the success rate of the last ``window`` training episodes
    reaches ``level`` (nan if it never does)."""
    ok = np.array([row["outcome"] == "success" for row in log], dtype=float)
    if ok.size < window:
        return math.nan
    rolling = np.convolve(ok, np.ones(window) / window, mode="valid")
    hit = np.flatnonzero(rolling >= level - 1e-12)
    return float(hit[0] + window) if hit.size else math.nan


def _sample_efficiency_rows(
    out: Path,
    profile: Profile,
    results: Sequence[RunResult],
    logs: dict[str, list[dict[str, str]]],
) -> list[list[Any]]:
    """Per scenario and method: the own policy's test success and STED after each checkpoint
    of training, and the episodes to 90% training success (behaviour cloning: one row, at 0
    episodes: it does not train in the world)."""
    rows = []
    for scenario in profile.scenarios:
        if not get_scenario(scenario).trains:
            continue
        for method in METHODS:
            rs, _ = scenario_runs(results, scenario, profile.main_rho, method=method)
            if not rs:
                continue
            if method in CLONING_METHODS:
                t = [r.test("q") for r in rs]
                rows.append(
                    [scenario, method, 0, len(rs),
                     *mean_ci([x.success for x in t], bounds=RATE),
                     *mean_ci([x.sted for x in t]), *[math.nan] * 3, ""]
                )  # fmt: skip
                continue
            to90 = []
            for r in rs:
                if r.key not in logs:
                    logs[r.key] = read_csv(out / "runs" / f"{r.key}.log.csv")
                to90.append(_episodes_to(logs[r.key]))
            reached = sum(math.isfinite(v) for v in to90)
            points = sorted({c.episodes for r in rs for c in r.curve})
            for ep in points:
                at = [c for r in rs for c in r.curve if c.episodes == ep]
                rows.append(
                    [scenario, method, ep, len(at),
                     *mean_ci([c.success for c in at], bounds=RATE),
                     *mean_ci([c.sted for c in at]), *mean_ci(to90), reached]
                )  # fmt: skip
    return rows


def aggregate(
    out: str | os.PathLike[str], results: Sequence[RunResult] | None = None, *, n_jobs: int = 1
) -> Path:
    """Tables (CSV), figures (PNG) and ``report.md`` from the finished runs in ``out``.

    ``results``: the runs (all of ``out/runs`` by default); ``n_jobs``: processes for the
    IRL reproducibility's fits and the figures. Returns the report's path.
    """
    outp = Path(out)
    profile = read_run_profile(outp)
    if results is None:
        results = [read_run_result(p) for p in sorted((outp / "runs").glob("*.json"))]
    seeds = sorted({r.spec.seed for r in results})
    tables = outp / "tables"
    (outp / "figures").mkdir(exist_ok=True)
    tables.mkdir(exist_ok=True)
    rho0 = profile.main_rho
    n_bins = min(40, max(4, profile.episodes // 25))
    logs: dict[str, list[dict[str, str]]] = {}

    # -- methods: Fig. 3 and Fig. 6, per scenario
    method_rows, fig3_rows = _method_rows(outp, profile, results, logs, n_bins)
    write_table(tables / "methods.csv", METHODS_HEADER, method_rows)
    write_table(
        tables / "fig3_curves.csv",
        [
            "scenario",
            "method",
            "episode",
            "actions",
            "actions_lo",
            "actions_hi",
            "success",
            "success_lo",
            "success_hi",
        ],
        fig3_rows,
    )

    # -- where success discriminates: the obstacle world, the ties at 100%
    if "obstacle" in profile.scenarios:
        write_table(tables / "obstacle.csv", OBSTACLE_HEADER, obstacle_rows(outp, profile, results))
    write_table(tables / "ties.csv", TIES_HEADER, tie_rows(profile, results))

    # -- Table I: the rho sweep (paper's world)
    write_table(tables / "table1.csv", TABLE1_HEADER, _table1_rows(results, profile))

    # -- Table II and Fig. 5: the imitation policies under both readings of eq. (6),
    #    and what the R_hat gap is made of
    t2_rows, fig5 = _table2_rows(outp, results, rho0, logs, n_bins)
    write_table(tables / "table2.csv", _table2_header(), t2_rows)
    write_table(tables / "gap.csv", GAP_HEADER, _gap_rows(results, rho0))
    f5_rows = []
    for b in range(n_bins):
        ep = (b + 0.5) * profile.episodes / n_bins
        row: list[Any] = ["paper", ep]
        for col in ("p_dot", "p_ddot", "r_hat"):
            row += list(mean_ci(fig5[col][:, b], bounds=RATE)) if col in fig5 else [math.nan] * 3
        f5_rows.append(row)
    write_table(
        tables / "fig5_costs.csv",
        [
            "scenario",
            "episode",
            "p_dot",
            "p_dot_lo",
            "p_dot_hi",
            "p_ddot",
            "p_ddot_lo",
            "p_ddot_hi",
            "r_hat",
            "r_hat_lo",
            "r_hat_hi",
        ],
        f5_rows,
    )

    # -- Fig. 4: per training quarter
    rs = select_runs(
        results,
        scenario="paper",
        method="OIL",
        policy="global",
        rho=rho0,
        state_cost="clg_prediction",
    )
    f4_rows = []
    for q in range(4):
        row = ["paper", q + 1]
        for key in ("epsilon", "success", "r_hat"):
            row += list(mean_ci([getattr(r.train.quarters[q], key) for r in rs], bounds=RATE))
        f4_rows.append(row)
    write_table(
        tables / "fig4_quarters.csv",
        [
            "scenario",
            "quarter",
            "exploration_rate",
            "exploration_rate_lo",
            "exploration_rate_hi",
            "learning_rate",
            "learning_rate_lo",
            "learning_rate_hi",
            "imitation_cost",
            "imitation_cost_lo",
            "imitation_cost_hi",
        ],
        f4_rows,
    )

    # -- sample efficiency: the own policy after 100, 300, 1,000 (and 4,000) episodes
    write_table(
        tables / "sample_efficiency.csv",
        SAMPLE_HEADER,
        _sample_efficiency_rows(outp, profile, results, logs),
    )

    # -- how reproducible IRL's reward is across demonstration sets
    irl = [r.spec.hyper.irl_reward for r in results if r.spec.method == "IRL"]
    write_table(
        tables / "irl_reproducibility.csv",
        AGREEMENT_HEADER,
        irl_agreement_rows(outp, len(seeds), irl[0] if irl else None, n_jobs=n_jobs),
    )

    # -- the paired tests of the paper's claims
    write_table(tables / "claims.csv", CLAIMS_HEADER, claims(profile, results))

    report_figures.draw_all(outp, profile, n_jobs=n_jobs)
    return write_report(outp, profile, results, seeds)
