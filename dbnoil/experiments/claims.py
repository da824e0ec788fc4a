"""The paper's claims that a reproduction's runs can check, each a paired test over seeds.

:func:`claims` tests, per scenario, every claim of Section III that the runs can
check (OIL against each baseline on test and training success, actions and STED;
the imitation policies of Table II; the rho sweep of Table I) with a Wilcoxon
signed-rank test of the per-seed values (:func:`dbnoil.evaluation.stats.paired_comparison`,
zero differences ranked by Pratt's method, :data:`ZERO_METHOD`), with the
rank-biserial correlation as its effect size. Every method of one seed is tested
from the same starts, so the seeds pair the methods. Tests are on each method's own
greedy policy (the Q-table of eq. (9); Q* of eq. (10) is a secondary column of the
tables, in no claim).

Verdicts follow the ranks: a claim *holds* or is *reversed* by the sign of its
rank-biserial correlation when its Holm-corrected p-value is below 0.05, else it is
*not significant* with the side the ranks favour. "OIL matches b" claims are
equivalence tests (:func:`dbnoil.evaluation.stats.tost_paired`) with the margins of
:data:`EQUIVALENCE_MARGINS`. Holm's correction runs within each family
(:data:`FAMILIES`): the method claims, the equivalence claims, and Table I's rho
sweep, whose few seeds cannot reach significance (it is reported as descriptive
when even the smallest p its seeds allow is above 0.05).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from dbnoil.baselines.methods import METHODS
from dbnoil.evaluation.stats import holm, paired_comparison, smallest_p, tost_paired
from dbnoil.experiments.results import POLICIES, RunResult
from dbnoil.experiments.runs import POLICY_LABEL, Profile
from dbnoil.experiments.selection import rho_sweep, scenario_runs, select_runs
from dbnoil.world.scenarios import get_scenario

__all__ = [
    "CLAIMS_HEADER",
    "EQUIVALENCE_MARGINS",
    "FAMILIES",
    "MATCH_METHODS",
    "METHOD_CLAIMS",
    "ZERO_METHOD",
    "claims",
    "verdict",
]

#: How zero differences (seeds where both methods tie) enter the signed-rank tests.
ZERO_METHOD = "pratt"
#: The Holm families: the method claims, the equivalence claims, Table I's rho sweep.
FAMILIES = ("methods", "equivalence", "table1")
#: Margins of the "OIL matches b" claims, in the metric's units: 5 points of success,
#: 0.1 of STED (about a tenth of OIL's STED in the paper's world).
EQUIVALENCE_MARGINS = {"success": 0.05, "sted": 0.1}
#: The methods OIL is tested for equivalence with (where "not better" is the question).
MATCH_METHODS = ("SL", "BC-kNN", "BC-MLP")

CLAIMS_HEADER = [
    "scenario",
    "family",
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
#: better, a training claim). ``stage`` is ``"train"`` or the test table (``"q"``: each
#: method's own greedy policy).
METHOD_CLAIMS: tuple[tuple[str, str, str, str, str, bool, bool], ...] = (
    (
        "test_success",
        "Fig. 3(b), 6(b)",
        "OIL succeeds more often than {b} (test, own policy)",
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
        "OIL imitates the teacher more closely than {b} (STED, own policy)",
        "q",
        "sted",
        False,
        False,
    ),
)


def _by_seed(rs: Sequence[RunResult], get: Callable[[RunResult], float]) -> dict[int, float]:
    """Per seed the value ``get`` reads (seeds where it was not measured left out)."""
    vals = {r.spec.seed: float(get(r)) for r in rs}
    return {k: v for k, v in vals.items() if math.isfinite(v)}


def verdict(higher: bool, rank_biserial: float, n_nonzero: int, p_holm: float, n_pairs: int) -> str:
    """A claim's verdict, labelled by the side its ranks favour.

    ``no difference`` when every pair ties; ``holds`` or ``reversed`` (by the sign of
    the rank-biserial correlation) when the Holm p-value is below 0.05; ``descriptive``
    when ``n_pairs`` seeds cannot reach a two-sided p below 0.05 at all; otherwise
    ``not significant`` with the side of the ranks.
    """
    if n_nonzero == 0:
        return "no difference"
    favours_a = rank_biserial > 0 if higher else rank_biserial < 0
    side = (
        "ranks even"
        if rank_biserial == 0
        else "ranks in the claimed direction"
        if favours_a
        else "ranks against the claim"
    )
    if p_holm < 0.05:
        return "holds" if favours_a else "reversed"
    if smallest_p(n_pairs) >= 0.05:
        return f"descriptive ({n_pairs} seeds cannot reach p < 0.05; {side})"
    return f"not significant ({side})"


def equivalence_verdict(p_holm: float) -> str:
    """``equivalent`` when the TOST's Holm p-value is below 0.05, else ``not shown equivalent``."""
    return "equivalent" if p_holm < 0.05 else "not shown equivalent"


def claims(profile: Profile, results: Sequence[RunResult]) -> list[list[Any]]:
    """Every claim of the paper the runs can check, per scenario, with a paired test over seeds.

    Rows (:data:`CLAIMS_HEADER`): scenario, claim id, figure, statement, metric, a, b,
    direction ("higher" or "lower" is better for ``a``), n_pairs, mean_a, mean_b,
    mean_diff, median_diff, rank_biserial, p, p_holm, verdict. Holm's correction runs
    over all rows of the profile.
    """
    rho0 = profile.main_rho
    raw: list[list[Any]] = []
    extra: list[tuple[int, int]] = []  # per raw row: (n_nonzero, 1 for an equivalence claim)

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
        family: str = "methods",
    ) -> None:
        seeds = sorted(set(a) & set(b))
        if len(seeds) < 2:
            return
        x = np.array([a[s] for s in seeds])
        y = np.array([b[s] for s in seeds])
        t = paired_comparison(x, y, zero_method=ZERO_METHOD)
        p = t.p_value
        if family == "equivalence":
            p = tost_paired(x, y, EQUIVALENCE_MARGINS[metric], zero_method=ZERO_METHOD).p_value
        extra.append((t.n_nonzero, family == "equivalence"))
        raw.append(
            [
                scenario,
                family,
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
                p,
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
                if cid in ("test_success", "test_sted") and b in MATCH_METHODS:
                    m = EQUIVALENCE_MARGINS[metric]
                    what = "success" if metric == "success" else "STED"
                    add(
                        scenario,
                        f"match_{cid}:{b}",
                        fig,
                        f"OIL matches {b}'s test {what} within {m:g} (own policy; TOST)",
                        metric,
                        "OIL",
                        b,
                        oil,
                        _by_seed(runs[b], get),
                        higher,
                        family="equivalence",
                    )
        if scenario != "paper":
            continue

        def per_policy(metric: str) -> dict[str, dict[int, float]]:
            """OIL's per-seed test value of ``metric`` on its Q-table, per imitation policy."""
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
                    lambda r: getattr(r.test("q"), metric),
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
                f"R_hat tests more successfully than {POLICY_LABEL[p]} (own policy)",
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
                f"R_hat's paths are closer to the teacher's than {POLICY_LABEL[p]}'s (STED, own policy)",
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
                    family="table1",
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
                        family="table1",
                    )
    adjusted = np.full(len(raw), np.nan)
    for fam in FAMILIES:
        idx = [i for i, r in enumerate(raw) if r[1] == fam]
        if idx:
            adjusted[idx] = holm([raw[i][-1] for i in idx])
    rows = []
    for r, p_holm, (n_nonzero, equivalence) in zip(raw, adjusted, extra, strict=True):
        if equivalence:
            v = equivalence_verdict(float(p_holm))
        else:
            v = verdict(r[8] == "higher", r[14], n_nonzero, float(p_holm), r[9])
        rows.append([*r, float(p_holm), v])
    return rows
