"""The reproduction's orchestration (Section III): run, tune, aggregate, report.

:func:`reproduce` plans a profile's tuning runs and runs (:mod:`dbnoil.experiments.runs`),
runs them through joblib with a lock on ``--out`` (:func:`run_all`), aggregates them into
tables and figures (:func:`aggregate`) and writes ``report.md`` (:mod:`dbnoil.experiments.report`,
:mod:`dbnoil.experiments.figures`); PPO runs through :mod:`dbnoil.experiments.deep`. This is the top of
the experiments' layers: nothing below imports it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.tables import read_csv
from dbnoil.baselines.methods import METHODS, VARIANTS
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.experiments.runs import (
    _RATE,
    CLAIMS_HEADER,
    GAP_HEADER,
    IDLE_WORKER_TIMEOUT_S,
    METHODS_HEADER,
    OUTCOMES,
    PAPER,
    POLICIES,
    POLICY_LABEL,
    PROFILES,
    STATE_COSTS,
    FitSpec,
    Profile,
    _check_world_files,
    _checked_profile,
    _fit_is_done,
    _fit_world,
    _read_profile,
    _write_csv,
    execute_run,
    mean_ci,
    plan_fits,
    plan_runs,
)

__all__ = ["aggregate", "reproduce", "run_all"]


def _run_is_done(spec: Any, out: Path) -> bool:
    """Whether the spec's result file holds this spec's finished run (a damaged one is rerun)."""
    from dbnoil.errors import DataFormatError

    if isinstance(spec, FitSpec):
        return _fit_is_done(spec, out)
    from dbnoil.experiments.tuning import TuningSpec, read_tuning_result

    if isinstance(spec, TuningSpec):
        path = out / "tuning" / f"{spec.key}.json"
        reader: Any = read_tuning_result
    else:
        from dbnoil.experiments.files import read_run_result

        path = out / "runs" / f"{spec.key}.json"
        reader = read_run_result
    if not path.exists():
        return False
    try:
        reader(path, spec.to_dict())
    except DataFormatError:
        return False
    return True


def _execute_in_worker(spec: Any, out: str, parent: int | None) -> dict[str, Any]:
    """Run one job in a worker that ends itself once process ``parent`` is gone."""
    if parent is not None:
        from dbnoil.experiments.files import watch_parent

        watch_parent(parent)
    if isinstance(spec, FitSpec):
        return _fit_world(spec, out)
    from dbnoil.experiments.tuning import TuningSpec, execute_tuning_run

    if isinstance(spec, TuningSpec):
        return execute_tuning_run(spec, out)
    return execute_run(spec, out)


def _prepare(out: Path, profile: Profile, config: Config) -> None:
    """``config.json`` and ``profile.json`` of a reproduction (made once, checked on resume)."""
    from dbnoil._core.atomic import atomic_write

    out.mkdir(parents=True, exist_ok=True)
    cfg_text = json.dumps(config.to_dict(), indent=2) + "\n"
    prof_text = json.dumps(dataclasses.asdict(profile), indent=2) + "\n"
    for name, text in (("config.json", cfg_text), ("profile.json", prof_text)):
        path = out / name
        if path.exists() and path.read_text() != text:
            raise ConfigError(
                f"{out} holds a reproduction with another {name.split('.')[0]}; use another --out"
            )
        with atomic_write(path, "w") as fh:
            fh.write(text)


def run_all(
    specs: Sequence[Any],
    out: str | os.PathLike[str],
    *,
    n_jobs: int = 1,
    backend: str | None = None,
    progress: bool = False,
    desc: str = "runs",
) -> tuple[list[dict[str, Any]], int]:
    """Run the jobs not yet done (in parallel through joblib); return all results and the number run.

    Jobs are :class:`RunSpec` (results read back from ``runs/``),
    :class:`dbnoil.experiments.tuning.TuningSpec` (from ``tuning/``) or :class:`FitSpec`
    (worlds; their results are ``{}``).
    """
    from joblib import Parallel, delayed, parallel_config

    from dbnoil.experiments.files import read_run_result
    from dbnoil.experiments.tuning import TuningSpec, read_tuning_result

    outp = Path(out)
    todo = [s for s in specs if not _run_is_done(s, outp)]
    # local worker processes (loky) watch this process and end with it
    parent = os.getpid() if backend in (None, "loky") else None
    if len(todo) == 1 and backend in (None, "loky"):
        # one job: run it here (a pool would start workers that never get a job, and so
        # never start the watchdog that ends them with this process)
        _execute_in_worker(todo[0], str(outp), None)
    elif todo:
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(todo), desc=desc, unit="job")
        # idle loky workers end after IDLE_WORKER_TIMEOUT_S (busy ones watch this process):
        # a killed reproduction leaves no worker waiting for tasks that never come
        local = backend in (None, "loky")
        with (
            parallel_config(backend="loky", idle_worker_timeout=IDLE_WORKER_TIMEOUT_S)
            if local
            else parallel_config(backend=backend)
        ):
            gen = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                delayed(_execute_in_worker)(s, str(outp), parent) for s in todo
            )
            for _ in gen:
                if bar is not None:
                    bar.update()
        if bar is not None:
            bar.close()
    results = []
    for s in specs:
        if isinstance(s, FitSpec):
            results.append({})
        elif isinstance(s, TuningSpec):
            results.append(read_tuning_result(outp / "tuning" / f"{s.key}.json", s.to_dict()))
        else:
            results.append(read_run_result(outp / "runs" / f"{s.key}.json", s.to_dict()))
    return results, len(todo)


# ===================================================================== aggregation
def _select(results: list[dict[str, Any]], **where: Any) -> list[dict[str, Any]]:
    sel = []
    for r in results:
        s = r["spec"]
        if all(s.get(k) == v for k, v in where.items()):
            sel.append(r)
    return sorted(sel, key=lambda r: r["spec"]["seed"])


def _binned_curves(
    out: Path,
    runs: list[dict[str, Any]],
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
        key = r["key"]
        if key not in logs:
            logs[key] = read_csv(out / "runs" / f"{key}.log.csv")
        log = logs[key]
        if column == "success":
            v = np.array([row["outcome"] == "success" for row in log], dtype=float)
        else:
            v = np.array([float(row[column]) for row in log])
        parts = np.array_split(v, n_bins)
        rows.append([float(np.nanmean(p)) if len(p) else math.nan for p in parts])
    return np.array(rows)


def _scenario_runs(
    results: list[dict[str, Any]], scenario: str, **where: Any
) -> tuple[list[dict[str, Any]], str]:
    """The runs behind a scenario, and the suffix of its test tables (``""`` or ``"_new"``)."""
    from dbnoil.world.scenarios import get_scenario

    sc = get_scenario(scenario)
    if sc.trains:
        return _select(results, scenario=scenario, **where), ""
    return _select(results, scenario=sc.trains_like, **where), "_new"


def _method_rows(
    out: Path,
    profile: Profile,
    results: list[dict[str, Any]],
    logs: dict[str, list[dict[str, str]]],
    n_bins: int,
) -> tuple[list[list[Any]], list[list[Any]]]:
    from dbnoil.evaluation.stats import collapsed_seeds
    from dbnoil.world.scenarios import get_scenario

    rows, fig3 = [], []
    rho0 = profile.main_rho
    for scenario in profile.scenarios:
        trains = get_scenario(scenario).trains
        for method in (*METHODS, *VARIANTS):
            rs, sfx = _scenario_runs(
                results,
                scenario,
                method=method,
                policy="global",
                rho=rho0,
                state_cost="clg_prediction",
            )
            if not rs:
                continue
            if method in VARIANTS and not trains:
                continue
            row: list[Any] = [
                scenario,
                method,
                len(rs),
                rs[0]["spec"]["gamma"],
                rs[0]["spec"]["eta"],
            ]
            row.append(rs[0]["spec"]["cost_scale"] if method in ("OIL", "OIL-Q") else "")
            for stage in ("train", "q", "qstar"):
                src = [r["train"] if stage == "train" else r["test"][stage + sfx] for r in rs]
                for o in OUTCOMES:
                    row += list(mean_ci([s[o] for s in src], bounds=_RATE))
                row += list(mean_ci([s["mean_actions"] for s in src]))
                row.append(collapsed_seeds([s["success"] for s in src]))
            for stage in ("q", "qstar"):
                for metric in ("sted", "sspd", "r_hat"):
                    row += list(mean_ci([r["test"][stage + sfx][metric] for r in rs]))
            row += list(mean_ci([r["train"]["time_s"] for r in rs]))
            rows.append(row)
            if trains:
                a = _binned_curves(out, rs, "n_actions", n_bins, logs)
                s = _binned_curves(out, rs, "success", n_bins, logs)
                for b in range(n_bins):
                    ep = (b + 0.5) * profile.episodes / n_bins
                    fig3.append(
                        [scenario, method, ep, *mean_ci(a[:, b]), *mean_ci(s[:, b], bounds=_RATE)]
                    )
    return rows, fig3


def _gap_rows(results: list[dict[str, Any]], rho0: float) -> list[list[Any]]:
    """What the R_hat gap is made of, for OIL (each policy and reading) and for OIL-Q.

    Greedy tests on Q*: the learner's cost, the best of the 8 actions at each step of
    its own path, how often it took that cheapest action, and the teacher's own cost
    along its paths from the same starts (noise-free and with its noise).
    """
    rows = []
    learners = [("OIL", "eq. (11) (renormalised)", p, sc) for sc in STATE_COSTS for p in POLICIES]
    learners.append(("OIL-Q", "Q-learning", "global", "clg_prediction"))
    for method, update, policy, state_cost in learners:
        rs = _select(
            results, scenario="paper", method=method, policy=policy, rho=rho0, state_cost=state_cost
        )
        if not rs:
            continue
        row: list[Any] = ["paper", method, update, POLICY_LABEL[policy], state_cost, len(rs)]
        row += list(mean_ci([r["test"]["qstar"]["success"] for r in rs], bounds=_RATE))
        for metric in ("r_hat", "best_cost", "picked_best"):
            row += list(mean_ci([r["test"]["qstar"][metric] for r in rs], bounds=_RATE))
        tc = [r["test"].get("teacher", {}) for r in rs]
        for metric in ("r_hat", "r_hat_noisy"):
            row += list(mean_ci([t.get(metric, math.nan) for t in tc], bounds=_RATE))
        rows.append(row)
    return rows


def _claims(profile: Profile, results: list[dict[str, Any]]) -> list[list[Any]]:
    """Every claim of the paper the runs can check, per scenario, with a paired test over seeds.

    Rows: scenario, claim id, figure, statement, metric, a, b, direction ("higher" or
    "lower" is better for ``a``), n_pairs, mean_a, mean_b, mean_diff, median_diff,
    rank_biserial, p, p_holm, verdict. Holm's correction runs over all rows of the profile.
    """
    from dbnoil.evaluation.stats import holm, paired_comparison
    from dbnoil.world.scenarios import get_scenario

    rho0 = profile.main_rho
    raw: list[list[Any]] = []

    def by_seed(rs: list[dict[str, Any]], get: Any) -> dict[int, float]:
        vals = {r["spec"]["seed"]: get(r) for r in rs}
        return {k: float(v) for k, v in vals.items() if v is not None}

    def add(scenario, cid, fig, text, metric, a_name, b_name, a, b, higher):  # type: ignore[no-untyped-def]
        seeds = sorted(set(a) & set(b))
        if len(seeds) < 2:
            return
        x = np.array([a[s] for s in seeds])
        y = np.array([b[s] for s in seeds])
        t = paired_comparison(x, y)
        raw.append(
            [
                scenario,
                cid,
                fig,
                text,
                metric,
                a_name,
                b_name,
                "higher" if higher else "lower",
                t.n_pairs,
                float(x.mean()),
                float(y.mean()),
                t.mean_diff,
                t.median_diff,
                t.rank_biserial,
                t.p_value,
            ]
        )

    method_claims = (
        (
            "test_success_qstar",
            "Fig. 3(b), 6(b)",
            "OIL succeeds more often than {b} (test, Q*)",
            "qstar",
            "success",
            True,
            False,
        ),
        (
            "test_success_q",
            "Fig. 3(b), 6(b)",
            "OIL succeeds more often than {b} (test, Q)",
            "q",
            "success",
            True,
            False,
        ),
        (
            "train_success",
            "Fig. 6(a)",
            "OIL succeeds more often than {b} (training)",
            "train",
            "success",
            True,
            True,
        ),
        (
            "train_actions",
            "Fig. 3(a)",
            "OIL takes fewer actions per episode than {b} (training)",
            "train",
            "mean_actions",
            False,
            True,
        ),
        (
            "test_sted",
            "Sec. III-C",
            "OIL imitates the teacher more closely than {b} (STED, Q*)",
            "qstar",
            "sted",
            False,
            False,
        ),
    )
    for scenario in profile.scenarios:
        trains = get_scenario(scenario).trains
        runs = {
            m: _scenario_runs(
                results,
                scenario,
                method=m,
                policy="global",
                rho=rho0,
                state_cost="clg_prediction",
            )
            for m in METHODS
        }
        sfx = "" if trains else "_new"
        for cid, fig, text, stage, metric, higher, training in method_claims:
            if training and not trains:
                continue  # the same training runs as the scenario it reuses

            def get(
                r: dict[str, Any], stage: str = stage, metric: str = metric, sfx: str = sfx
            ) -> float:
                return r["train"][metric] if stage == "train" else r["test"][stage + sfx][metric]

            oil = by_seed(runs["OIL"][0], get)
            for b in METHODS[1:]:
                other = by_seed(runs[b][0], get)
                add(
                    scenario,
                    f"{cid}:{b}",
                    fig,
                    text.format(b=b),
                    metric,
                    "OIL",
                    b,
                    oil,
                    other,
                    higher,
                )
        if scenario != "paper":
            continue
        def per_policy(metric: str) -> dict[str, Any]:
            """OIL's per-seed test value of ``metric`` on Q*, per imitation policy."""
            return {
                p: by_seed(
                    _select(
                        results,
                        scenario="paper",
                        method="OIL",
                        policy=p,
                        rho=rho0,
                        state_cost="clg_prediction",
                    ),
                    lambda r: r["test"]["qstar"][metric],
                )
                for p in POLICIES
            }

        pol = per_policy("success")
        sted = per_policy("sted")
        for p in ("action", "state"):
            add(
                "paper",
                f"policy_success:{POLICY_LABEL[p]}",
                "Table II",
                f"R_hat tests more successfully than {POLICY_LABEL[p]} (Q*)",
                "success",
                "R_hat",
                POLICY_LABEL[p],
                pol["global"],
                pol[p],
                True,
            )
            add(
                "paper",
                f"policy_sted:{POLICY_LABEL[p]}",
                "Table II",
                f"R_hat's paths are closer to the teacher's than {POLICY_LABEL[p]}'s (STED, Q*)",
                "sted",
                "R_hat",
                POLICY_LABEL[p],
                sted["global"],
                sted[p],
                False,
            )
        rhos = {
            rho: _select(
                results,
                scenario="paper",
                method="OIL",
                policy="global",
                rho=float(rho),
                state_cost="clg_prediction",
            )
            for rho in profile.rhos
        }
        if len(rhos) > 1 and rhos.get(rho0):
            t0 = by_seed(rhos[rho0], lambda r: r["train"]["time_s"])
            s0 = by_seed(rhos[rho0], lambda r: r["train"]["success"])
            for rho, rs in rhos.items():
                if rho == rho0 or not rs:
                    continue
                add(
                    "paper",
                    f"rho_time:{rho:g}",
                    "Table I",
                    f"rho = {rho0:g} trains faster than rho = {rho:g}",
                    "time_s",
                    f"rho {rho0:g}",
                    f"rho {rho:g}",
                    t0,
                    by_seed(rs, lambda r: r["train"]["time_s"]),
                    False,
                )
                if rho > rho0:
                    add(
                        "paper",
                        f"rho_success:{rho:g}",
                        "Table I",
                        f"rho = {rho0:g} trains more successfully than rho = {rho:g}",
                        "success",
                        f"rho {rho0:g}",
                        f"rho {rho:g}",
                        s0,
                        by_seed(rs, lambda r: r["train"]["success"]),
                        True,
                    )
    adjusted = holm([r[-1] for r in raw])
    rows = []
    for r, p_holm in zip(raw, adjusted, strict=True):
        higher = r[7] == "higher"
        diff = r[11]
        better = diff > 0 if higher else diff < 0
        if r[14] == 1.0 and r[11] == 0.0:
            verdict = "no difference"
        elif p_holm < 0.05:
            # the direction of the test itself: which side wins on more of the ranked pairs
            rb = r[13]
            verdict = "holds" if (rb > 0 if higher else rb < 0) else "reversed"
        else:
            verdict = "not significant" + (
                " (means in the claimed direction)" if better else " (means against the claim)"
            )
        rows.append([*r, float(p_holm), verdict])
    return rows


def aggregate(out: str | os.PathLike[str], results: list[dict[str, Any]] | None = None) -> Path:
    """Tables (CSV), figures (PNG) and ``report.md`` from the finished runs in ``out``."""
    from dbnoil.experiments.files import read_run_result

    outp = Path(out)
    profile = _read_profile(outp)
    if results is None:
        results = [read_run_result(p) for p in sorted((outp / "runs").glob("*.json"))]
    seeds = sorted({r["spec"]["seed"] for r in results})
    tables = outp / "tables"
    figs = outp / "figures"
    tables.mkdir(exist_ok=True)
    figs.mkdir(exist_ok=True)
    rho0 = profile.main_rho
    n_bins = min(40, max(4, profile.episodes // 25))
    logs: dict[str, list[dict[str, str]]] = {}

    # -- methods: Fig. 3 and Fig. 6, per scenario
    method_rows, fig3_rows = _method_rows(outp, profile, results, logs, n_bins)
    _write_csv(tables / "methods.csv", METHODS_HEADER, method_rows)
    _write_csv(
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

    # -- Table I: the rho sweep (paper's world)
    t1_rows = []
    for rho in profile.rhos:
        rs = _select(
            results,
            scenario="paper",
            method="OIL",
            policy="global",
            rho=float(rho),
            state_cost="clg_prediction",
        )
        if not rs:
            continue
        ps, pt = PAPER["table1"].get(float(rho), (math.nan, math.nan))
        t1_rows.append(
            [
                "paper",
                f"{rho:g}",
                len(rs),
                *mean_ci([100 * r["train"]["success"] for r in rs], bounds=(0.0, 100.0)),
                *mean_ci([100 * r["test"]["qstar"]["success"] for r in rs], bounds=(0.0, 100.0)),
                *mean_ci([r["train"]["time_s"] for r in rs]),
                *mean_ci([r["train"]["n_states"] for r in rs]),
                ps,
                pt,
            ]
        )
    _write_csv(
        tables / "table1.csv",
        [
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
        ],
        t1_rows,
    )

    # -- Table II and Fig. 5: the imitation policies under both readings of eq. (6),
    #    and what the R_hat gap is made of
    from dbnoil.evaluation.stats import collapsed_seeds

    t2_rows = []
    fig5: dict[str, np.ndarray] = {}
    for state_cost in STATE_COSTS:
        for policy in POLICIES:
            rs = _select(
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
            row: list[Any] = ["paper", POLICY_LABEL[policy], state_cost, len(rs)]
            for metric in ("success", "lost", "outside"):
                row += [
                    100 * v for v in mean_ci([r["test"]["qstar"][metric] for r in rs], bounds=_RATE)
                ]
            row.append(collapsed_seeds([r["test"]["qstar"]["success"] for r in rs]))
            for metric in ("sted", "sspd"):
                row += list(mean_ci([r["test"]["qstar"][metric] for r in rs]))
            row += [100 * v for v in mean_ci([r["test"]["q"]["success"] for r in rs], bounds=_RATE)]
            # the gap: learner's R_hat (test, Q*), best of the 8 actions along its path, the
            # teacher's own R_hat (noise-free, noisy), how often greedy picked the best
            row += list(mean_ci([r["test"]["qstar"]["r_hat"] for r in rs], bounds=_RATE))
            row += list(mean_ci([r["test"]["qstar"]["best_cost"] for r in rs], bounds=_RATE))
            row += list(mean_ci([r["test"]["qstar"]["picked_best"] for r in rs], bounds=_RATE))
            tc = [r["test"].get("teacher", {}) for r in rs]
            row += list(mean_ci([t.get("r_hat", math.nan) for t in tc], bounds=_RATE))
            row += list(mean_ci([t.get("r_hat_noisy", math.nan) for t in tc], bounds=_RATE))
            row += [paper[k] for k in ("success", "lost", "outside", "sted", "sspd")]
            t2_rows.append(row)
            if policy == "global" and state_cost == "clg_prediction":
                for col in ("p_dot", "p_ddot", "r_hat"):
                    fig5[col] = _binned_curves(outp, rs, col, n_bins, logs)
    t2_header = ["scenario", "policy", "state_cost", "n_seeds"]
    for metric in ("success", "lost", "outside"):
        t2_header += [metric, f"{metric}_lo", f"{metric}_hi"]
    t2_header.append("collapsed")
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
        t2_header += [metric, f"{metric}_lo", f"{metric}_hi"]
    t2_header += ["paper_success", "paper_lost", "paper_outside", "paper_sted", "paper_sspd"]
    _write_csv(tables / "table2.csv", t2_header, t2_rows)
    _write_csv(tables / "gap.csv", GAP_HEADER, _gap_rows(results, rho0))
    f5_rows = []
    for b in range(n_bins):
        ep = (b + 0.5) * profile.episodes / n_bins
        row = ["paper", ep]
        for col in ("p_dot", "p_ddot", "r_hat"):
            row += list(mean_ci(fig5[col][:, b], bounds=_RATE)) if col in fig5 else [math.nan] * 3
        f5_rows.append(row)
    _write_csv(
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
    rs = _select(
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
            row += list(mean_ci([r["train"]["quarters"][q][key] for r in rs], bounds=_RATE))
        f4_rows.append(row)
    _write_csv(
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

    # -- the paired tests of the paper's claims
    _write_csv(tables / "claims.csv", CLAIMS_HEADER, _claims(profile, results))

    from dbnoil.experiments import figures as report_figures

    report_figures.draw_all(outp, profile)
    from dbnoil.experiments.report import write_report

    return write_report(outp, profile, results, seeds)


def _tuning_stage(
    outp: Path,
    prof: Profile,
    cfg: Config,
    seeds: int,
    n_jobs: int,
    backend: str | None,
    progress: bool,
) -> tuple[dict[str, dict[str, Any]], int]:
    """Run (or reuse) the tuning runs; write ``tuning/chosen.json`` and ``tables/tuning.csv``."""
    from dbnoil._core.atomic import atomic_write
    from dbnoil.experiments.tuning import (
        TUNED_METHODS,
        TUNING_HEADER,
        check_disjoint,
        plan_tuning,
        select,
    )

    check_disjoint(seeds, prof.tuning_seeds, cfg)
    # the methods first; then OIL-Q at OIL's chosen cost scale (the same reward, so the two
    # updates are compared on one cost)
    budget = (prof.tuning_seeds, prof.episodes, prof.validation_starts, cfg)
    first = [m for m in TUNED_METHODS if m != "OIL-Q"]
    specs = plan_tuning(prof.grid(), *budget, methods=first)
    results, n_run = run_all(
        specs, outp, n_jobs=n_jobs, backend=backend, progress=progress, desc="tuning"
    )
    if "OIL-Q" in TUNED_METHODS:
        scale = select(results)[0]["OIL"]["cost_scale"]
        grid = {**prof.grid(), "cost_scale": (scale,)}
        more = plan_tuning(grid, *budget, methods=("OIL-Q",), cost_scaled=("OIL-Q",))
        r2, n2 = run_all(
            more, outp, n_jobs=n_jobs, backend=backend, progress=progress, desc="tuning"
        )
        results, n_run = results + r2, n_run + n2
    chosen, rows = select(results)
    (outp / "tables").mkdir(exist_ok=True)
    _write_csv(outp / "tables" / "tuning.csv", TUNING_HEADER, rows)
    with atomic_write(outp / "tuning" / "chosen.json", "w") as fh:
        fh.write(json.dumps(chosen, indent=1) + "\n")
    return chosen, n_run


def reproduce(
    profile: str | Profile = "quick",
    *,
    seeds: int | None = None,
    n_jobs: int = 1,
    out: str | os.PathLike[str] = "out/reproduce",
    config: Config | None = None,
    backend: str | None = None,
    progress: bool = False,
    deep: bool = False,
) -> Path:
    """Run (or resume) a whole reproduction and write ``out/report.md``; returns its path.

    ``deep``: also train PPO (:mod:`dbnoil.experiments.deep`, the optional ``deep`` extra) with its own
    budget after the runs, outside the profile's timing; without the extra the report
    says it skipped PPO and why.
    """
    if isinstance(profile, str) and profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    prof = _checked_profile(PROFILES[profile] if isinstance(profile, str) else profile)
    if n_jobs == 0 or n_jobs < -1:
        raise ConfigError(f"n_jobs must be a positive integer or -1, got {n_jobs}")
    cfg = Config() if config is None else config
    n_seeds = prof.seeds if seeds is None else seeds
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, (int, np.integer)) or n_seeds < 1:
        raise ConfigError(f"seeds must be a positive integer, got {seeds!r}")
    outp = Path(out)
    from dbnoil.experiments.files import append_timing, check_reproduction_files, out_lock

    if outp.exists() and not outp.is_dir():
        raise ConfigError(f"{outp} is not a directory")
    # one reproduction per directory; its files are checked before any run
    with out_lock(outp):
        t0 = time.perf_counter()
        check_reproduction_files(outp)
        fits = plan_fits(prof, int(n_seeds))
        _check_world_files(outp, fits)
        _prepare(outp, prof, cfg)
        _, n_fit = run_all(
            fits, outp, n_jobs=n_jobs, backend=backend, progress=progress, desc="worlds"
        )
        chosen, n_tune = _tuning_stage(outp, prof, cfg, int(n_seeds), n_jobs, backend, progress)
        specs = plan_runs(prof, int(n_seeds), chosen)
        results, n_run = run_all(specs, outp, n_jobs=n_jobs, backend=backend, progress=progress)
        elapsed = time.perf_counter() - t0
        append_timing(
            outp / "timing.json",
            {
                "runs_total": len(specs),
                "runs_executed": n_run,
                "wall_time_s": elapsed,
                "n_jobs": n_jobs,
                "cores": os.cpu_count(),
            },
        )
        _ = (n_fit, n_tune)
        if deep:
            from dbnoil.experiments.deep import DEEP_BUDGETS, reproduce_deep

            reproduce_deep(outp, prof.name if prof.name in DEEP_BUDGETS else "tiny")
        return aggregate(outp, results)
