"""The paper's claims that a reproduction's runs can check, each a paired test over seeds.

:func:`claims` tests, per scenario, every claim of Section III that the runs can
check (OIL against each baseline on test and training success, actions and STED;
the imitation policies of Table II; the rho sweep of Table I) with a Wilcoxon
signed-rank test of the per-seed values (:func:`dbnoil.evaluation.stats.paired_comparison`),
Holm-corrected over all the claims of the profile, with the rank-biserial
correlation as its effect size. Every method of one seed is tested from the same
starts, so the seeds pair the methods.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from dbnoil.baselines.methods import METHODS
from dbnoil.evaluation.stats import holm, paired_comparison
from dbnoil.experiments.results import POLICIES, RunResult
from dbnoil.experiments.runs import POLICY_LABEL, Profile
from dbnoil.experiments.selection import rho_sweep, scenario_runs, select_runs
from dbnoil.world.scenarios import get_scenario

__all__ = ["CLAIMS_HEADER", "METHOD_CLAIMS", "claims", "verdict"]

CLAIMS_HEADER = [
    "scenario",
    "claim",
    "figure",
    "statement",
    "metric",
    "a",
    "b",
    "better",
    "n_pairs",
    "mean_a",
    "mean_b",
    "mean_diff",
    "median_diff",
    "rank_biserial",
    "p",
    "p_holm",
    "verdict",
]

#: OIL against each baseline: (claim id, figure, statement, stage, metric, higher is
#: better, a training claim). ``stage`` is ``"train"`` or the test table.
METHOD_CLAIMS: tuple[tuple[str, str, str, str, str, bool, bool], ...] = (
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


def _by_seed(rs: Sequence[RunResult], get: Callable[[RunResult], float]) -> dict[int, float]:
    """Per seed the value ``get`` reads (seeds where it was not measured left out)."""
    vals = {r.spec.seed: float(get(r)) for r in rs}
    return {k: v for k, v in vals.items() if math.isfinite(v)}


def verdict(higher: bool, mean_diff: float, rank_biserial: float, p: float, p_holm: float) -> str:
    """A claim's verdict: ``holds`` or ``reversed`` (by the rank-biserial's side) when the
    Holm p-value is below 0.05, else ``not significant`` with the side of the means, or
    ``no difference`` when every pair is equal."""
    better = mean_diff > 0 if higher else mean_diff < 0
    if p == 1.0 and mean_diff == 0.0:
        return "no difference"
    if p_holm < 0.05:
        # the direction of the test itself: which side wins on more of the ranked pairs
        return "holds" if (rank_biserial > 0 if higher else rank_biserial < 0) else "reversed"
    return "not significant" + (
        " (means in the claimed direction)" if better else " (means against the claim)"
    )


def claims(profile: Profile, results: Sequence[RunResult]) -> list[list[Any]]:
    """Every claim of the paper the runs can check, per scenario, with a paired test over seeds.

    Rows (:data:`CLAIMS_HEADER`): scenario, claim id, figure, statement, metric, a, b,
    direction ("higher" or "lower" is better for ``a``), n_pairs, mean_a, mean_b,
    mean_diff, median_diff, rank_biserial, p, p_holm, verdict. Holm's correction runs
    over all rows of the profile.
    """
    rho0 = profile.main_rho
    raw: list[list[Any]] = []

    def add(
        scenario: str,
        cid: str,
        fig: str,
        text: str,
        metric: str,
        a_name: str,
        b_name: str,
        a: dict[int, float],
        b: dict[int, float],
        higher: bool,
    ) -> None:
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

    for scenario in profile.scenarios:
        trains = get_scenario(scenario).trains
        runs = {}
        for m in METHODS:
            runs[m], sfx = scenario_runs(results, scenario, rho0, method=m)
        for cid, fig, text, stage, metric, higher, training in METHOD_CLAIMS:
            if training and not trains:
                continue  # the same training runs as the scenario it reuses

            def get(
                r: RunResult, stage: str = stage, metric: str = metric, sfx: str = sfx
            ) -> float:
                src = r.train if stage == "train" else r.test(stage, sfx)
                return getattr(src, metric)

            oil = _by_seed(runs["OIL"], get)
            for b in METHODS[1:]:
                add(
                    scenario,
                    f"{cid}:{b}",
                    fig,
                    text.format(b=b),
                    metric,
                    "OIL",
                    b,
                    oil,
                    _by_seed(runs[b], get),
                    higher,
                )
        if scenario != "paper":
            continue

        def per_policy(metric: str) -> dict[str, dict[int, float]]:
            """OIL's per-seed test value of ``metric`` on Q*, per imitation policy."""
            return {
                p: _by_seed(
                    select_runs(
                        results,
                        scenario="paper",
                        method="OIL",
                        policy=p,
                        rho=rho0,
                        state_cost="clg_prediction",
                    ),
                    lambda r: getattr(r.test("qstar"), metric),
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
        rhos = rho_sweep(results, profile)
        if len(rhos) > 1 and rhos.get(rho0):
            t0 = _by_seed(rhos[rho0], lambda r: r.train.time_s)
            s0 = _by_seed(rhos[rho0], lambda r: r.train.success)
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
                    _by_seed(rs, lambda r: r.train.time_s),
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
                        _by_seed(rs, lambda r: r.train.success),
                        True,
                    )
    adjusted = holm([r[-1] for r in raw])
    rows = []
    for r, p_holm in zip(raw, adjusted, strict=True):
        v = verdict(r[7] == "higher", r[11], r[13], r[14], float(p_holm))
        rows.append([*r, float(p_holm), v])
    return rows
