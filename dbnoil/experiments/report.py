"""``report.md`` of a reproduction: tuning, one section per scenario, the paper's tables, paired tests.

Each table of the report is rendered from a *display* CSV (``tables/*_display.csv``:
the numbers formatted as "mean [95% interval]"), itself made from the numeric CSV
beside it, so the report, the display tables and the numbers cannot disagree (the
tests check it). Every verdict on a claim of the paper comes from
``tables/claims.csv``: a paired Wilcoxon signed-rank test over seeds,
Holm-corrected over all the claims of the profile, with the rank-biserial
correlation as its effect size (:mod:`dbnoil.evaluation.stats`).
"""

from __future__ import annotations

import json
import math
import os
import statistics
from collections.abc import Sequence
from pathlib import Path

from dbnoil._core.atomic import atomic_write
from dbnoil._version import __version__
from dbnoil.experiments.claims import EQUIVALENCE_MARGINS, FAMILIES, ZERO_METHOD
from dbnoil.experiments.deep import deep_report_lines
from dbnoil.experiments.figures import FIGURES
from dbnoil.experiments.results import RunResult
from dbnoil.experiments.rhat_gap import gap_report_lines
from dbnoil.experiments.runs import PAPER, Profile, markdown_table, read_csv, write_table
from dbnoil.world.scenarios import SCENARIOS

__all__ = ["DISPLAY_TABLES", "format_interval", "write_report"]

#: display table -> its numeric source and its columns: (header, column, format, percent).
#: ``format``: ``None`` copies the column as it is; an int: that many decimals (with the
#: ``_lo`` / ``_hi`` interval when the source has one); ``"p"``: a p-value (2 significant
#: digits).
DISPLAY_TABLES: dict[str, tuple[str, list[tuple[str, str, int | str | None, bool]]]] = {
    "methods_display.csv": (
        "methods.csv",
        [
            ("scenario", "scenario", None, False),
            ("method", "method", None, False),
            ("seeds", "n_seeds", None, False),
            ("gamma", "gamma", None, False),
            ("eta", "eta", None, False),
            ("cost scale", "cost_scale", None, False),
            ("training success (%)", "train_success", 1, True),
            ("collapsed (training)", "train_collapsed", None, False),
            ("training actions / episode", "train_actions", 1, False),
            ("test success, own policy (%)", "test_q_success", 1, True),
            ("collapsed (own policy)", "test_q_collapsed", None, False),
            ("outside, own policy (%)", "test_q_outside", 1, True),
            ("test actions, own policy", "test_q_actions", 1, False),
            ("STED, own policy", "test_q_sted", 3, False),
            ("SSPD, own policy", "test_q_sspd", 3, False),
            ("test R_hat, own policy", "test_q_r_hat", 3, False),
            ("test success, Q* (%)", "test_qstar_success", 1, True),
            ("collapsed (Q*)", "test_qstar_collapsed", None, False),
            ("STED, Q*", "test_qstar_sted", 3, False),
            ("training time (s)", "train_time_s", 2, False),
        ],
    ),
    "table1_display.csv": (
        "table1.csv",
        [
            ("scenario", "scenario", None, False),
            ("rho", "rho", None, False),
            ("seeds", "n_seeds", None, False),
            ("training success (%)", "train_success", 2, False),
            ("paper success (%)", "paper_success", None, False),
            ("test success, own policy (%)", "test_success", 1, False),
            ("training time (s)", "time_s", 2, False),
            ("paper time (s)", "paper_time_s", None, False),
            ("Q-table states", "n_states", 0, False),
        ],
    ),
    "table2_display.csv": (
        "table2.csv",
        [
            ("scenario", "scenario", None, False),
            ("imitation policy", "policy", None, False),
            ("reading of eq. (6)", "state_cost", None, False),
            ("seeds", "n_seeds", None, False),
            ("success (%)", "success", 2, False),
            ("collapsed", "collapsed", None, False),
            ("paper", "paper_success", None, False),
            ("lost (%)", "lost", 2, False),
            ("paper", "paper_lost", None, False),
            ("outside (%)", "outside", 2, False),
            ("paper", "paper_outside", None, False),
            ("STED", "sted", 3, False),
            ("paper", "paper_sted", None, False),
            ("SSPD", "sspd", 3, False),
            ("paper", "paper_sspd", None, False),
            ("success with Q (%)", "q_success", 2, False),
        ],
    ),
    "gap_display.csv": (
        "gap.csv",
        [
            ("scenario", "scenario", None, False),
            ("learner", "learner", None, False),
            ("update", "update", None, False),
            ("imitation policy", "policy", None, False),
            ("reading of eq. (6)", "state_cost", None, False),
            ("seeds", "n_seeds", None, False),
            ("test success, Q* (%)", "test_success", 1, True),
            ("learner's cost (test, Q*)", "r_hat", 3, False),
            ("best of the 8 actions along the learner's path", "best_cost", 3, False),
            ("greedy picks the cheapest action (%)", "picked_best", 1, True),
            ("teacher's own R_hat, noise-free", "teacher_r_hat", 3, False),
            ("teacher's own R_hat, with its noise", "teacher_r_hat_noisy", 3, False),
        ],
    ),
    "fig4_display.csv": (
        "fig4_quarters.csv",
        [
            ("scenario", "scenario", None, False),
            ("quarter", "quarter", None, False),
            ("exploration rate", "exploration_rate", 3, False),
            ("learning rate (success)", "learning_rate", 3, False),
            ("imitation cost R_hat", "imitation_cost", 3, False),
        ],
    ),
    "sample_efficiency_display.csv": (
        "sample_efficiency.csv",
        [
            ("scenario", "scenario", None, False),
            ("method", "method", None, False),
            ("training episodes", "episodes", None, False),
            ("seeds", "n_seeds", None, False),
            ("test success, own policy (%)", "test_success", 1, True),
            ("STED, own policy", "test_sted", 3, False),
            ("episodes to 90% training success", "episodes_to_90", 0, False),
            ("seeds reaching it", "seeds_reaching_90", None, False),
        ],
    ),
    "irl_reproducibility_display.csv": (
        "irl_reproducibility.csv",
        [
            ("scenario", "scenario", None, False),
            ("IRL reward", "irl_reward", None, False),
            ("chosen by tuning", "chosen", None, False),
            ("demonstration sets", "n_sets", None, False),
            ("pairs", "n_pairs", None, False),
            ("cells compared", "cells", 0, False),
            ("Pearson (median)", "pearson", 3, False),
            ("Pearson min", "pearson_min", 3, False),
            ("Pearson max", "pearson_max", 3, False),
            ("Spearman (median)", "spearman", 3, False),
            ("Spearman min", "spearman_min", 3, False),
            ("Spearman max", "spearman_max", 3, False),
        ],
    ),
    "tuning_display.csv": (
        "tuning.csv",
        [
            ("scenario", "scenario", None, False),
            ("method", "method", None, False),
            ("gamma", "gamma", None, False),
            ("eta", "eta", None, False),
            ("cost scale", "cost_scale", None, False),
            ("k", "neighbours", None, False),
            ("width", "width", None, False),
            ("epochs", "epochs", None, False),
            ("IRL reward", "irl_reward", None, False),
            ("tuning seeds", "n_seeds", None, False),
            ("validation success (%)", "validation_success", 1, True),
            ("validation STED", "validation_sted", 3, False),
            ("validation actions", "validation_actions", 1, False),
            ("training success (%)", "train_success", 1, True),
            ("chosen", "chosen", None, False),
            ("round (0: the grid)", "round", None, False),
        ],
    ),
    "tuning_check_display.csv": (
        "tuning_check.csv",
        [
            ("scenario", "scenario", None, False),
            ("method", "method", None, False),
            ("chosen setting", "setting", None, False),
            ("grid's best: validation success (%)", "tuning_success", 1, True),
            ("its validation STED", "tuning_sted", 3, False),
            ("fresh seeds", "n_fresh_seeds", None, False),
            ("fresh seeds: success (%)", "fresh_success", 1, True),
            ("fresh seeds: STED", "fresh_sted", 3, False),
            ("drop (points)", "success_drop", 1, True),
        ],
    ),
    "claims_display.csv": (
        "claims.csv",
        [
            ("scenario", "scenario", None, False),
            ("family", "family", None, False),
            ("claim", "figure", None, False),
            ("statement", "statement", None, False),
            ("seeds", "n_pairs", None, False),
            ("mean, a", "mean_a", 3, False),
            ("mean, b", "mean_b", 3, False),
            ("median a - b", "median_diff", 3, False),
            ("rank-biserial", "rank_biserial", 2, False),
            ("p", "p", "p", False),
            ("p (Holm)", "p_holm", "p", False),
            ("verdict", "verdict", None, False),
        ],
    ),
}


def format_interval(m: float, lo: float, hi: float, digits: int, pct: bool = False) -> str:
    """``"m [lo, hi]"`` with ``digits`` decimals (times 100 with ``pct``); ``"m"`` when
    ``lo == hi``; ``"n/a"`` when ``m`` is not finite."""
    k = 100.0 if pct else 1.0
    if not math.isfinite(m):
        return "n/a"
    if lo == hi:
        return f"{m * k:.{digits}f}"
    return f"{m * k:.{digits}f} [{lo * k:.{digits}f}, {hi * k:.{digits}f}]"


def _num(row: dict[str, str], name: str) -> float:
    v = row.get(name, "")
    return float(v) if v not in ("", "nan", None) else math.nan


def _p(v: float) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.2g}" if v < 0.01 else f"{v:.2f}"


def _display(
    numeric: Path, display: Path, columns: list[tuple[str, str, int | str | None, bool]]
) -> None:
    rows = read_csv(numeric)
    out = []
    for r in rows:
        line = []
        for _, c, digits, pct in columns:
            if digits is None:
                line.append(r.get(c, ""))  # a column an earlier version did not write
            elif digits == "p":
                line.append(_p(_num(r, c)))
            elif f"{c}_lo" in r:
                line.append(
                    format_interval(_num(r, c), _num(r, f"{c}_lo"), _num(r, f"{c}_hi"), digits, pct)
                )
            else:
                m = _num(r, c)
                line.append(format_interval(m, m, m, int(digits), pct))
        out.append(line)
    write_table(display, [c for _, c, _, _ in columns], out)


_WHY = {
    "SL": (
        "SL's distance-decrease reward is a near-perfect shaping signal wherever the straight "
        "line to the goal is also the teacher's motion"
    ),
    "Q-learning": "Q-learning's sparse reward suffices once the goal has been found often enough",
    "IRL": "the IRL reward, a cost per step toward the goal, acts like a shortest-path reward",
    "BC-kNN": (
        "behaviour cloning copies the teacher's demonstrated actions, which is exactly right "
        "where the learner's world and actuators are the teacher's"
    ),
    "BC-MLP": (
        "behaviour cloning copies the teacher's demonstrated actions, which is exactly right "
        "where the learner's world and actuators are the teacher's"
    ),
}


def _summary(claims: list[dict[str, str]]) -> str:
    groups: dict[str, list[str]] = {}
    for c in claims:
        v = c["verdict"].split(" (")[0]
        groups.setdefault(v, []).append(c["statement"])
    parts = []
    for v in (
        "holds",
        "reversed",
        "equivalent",
        "not significant",
        "not shown equivalent",
        "descriptive",
        "no difference",
    ):
        if v in groups:
            parts.append(f"**{v}** ({len(groups[v])}): " + "; ".join(groups[v]))
    return " ".join(f"{p}." for p in parts)


def _scenario_title(name: str) -> str:
    return SCENARIOS[name].title if name in SCENARIOS else name


def _tuning_lines(t: Path, halving: int = 1) -> list[str]:
    rows = read_csv(t / "tuning.csv")
    if not rows:
        return ["No tuning runs."]
    chosen = [r for r in rows if r["chosen"] == "yes"]
    seeds = sorted({r["n_seeds"] for r in rows})
    grown = [r for r in rows if r.get("round") not in ("", "0", None)]
    most = max(int(float(r["n_seeds"])) for r in rows)
    stopped = sum(1 for r in rows if int(float(r["n_seeds"])) < most)
    halved = (
        f"Successive halving over the tuning seeds (`profile.halving` = {halving}): every "
        f"setting of the grid trains on the first tuning seed and each method's best "
        f"1/{halving} of its settings, with every setting tied with them on success, on all "
        f"{most}; a setting grown past an edge trains on the others when its first-seed "
        "success reaches that cut; only settings trained "
        f"on every seed can be chosen ({stopped} of {len(rows)} settings stopped after the "
        "first seed, `n_seeds` in `tables/tuning.csv`). "
        if halving > 1 and most > 1
        else ""
    )
    lines = [
        "Every method gets its discount gamma and learning rate eta from the same grid "
        "(OIL also its cost scale; OIL-Q is tuned afterwards at OIL's chosen scale; behaviour "
        "cloning its classifier's k, or its network's width and epochs; IRL its reward's "
        "variant, `dbnoil/baselines/irl_rewards.py`), **in each scenario "
        "that trains, in that scenario's world**: each configuration trained with the "
        "reported runs' budget on "
        f"{' or '.join(seeds)} tuning seed(s) and tested greedily on its own policy (the "
        "Q-table) from validation starts, neither "
        "of which overlaps the reported seeds or their test starts "
        f"(`dbnoil/experiments/tuning.py`). {halved}The highest mean validation success wins; ties go "
        "to the lower STED to the teacher. Where the choice lies on an edge of the grid, one "
        "more value past that edge is tried (the other knobs at the choice's), again while it "
        "keeps winning, within the profile's bound and the knob's range "
        f"(`dbnoil/experiments/grid_search.py`; {len(grown)} setting(s) added this way, "
        "`round` > 0 below). A scenario that tests another's runs (new_starts) uses its "
        "choice. Chosen:",
        "",
        "| scenario | method | gamma | eta | cost scale | BC: k / width / epochs; IRL: reward "
        "| validation success (%) | validation STED |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in chosen:
        bc = " / ".join(r[k] for k in ("neighbours", "width", "epochs") if r.get(k))
        bc = bc or r.get("irl_reward", "")
        lines.append(
            f"| {r['scenario']} | {r['method']} | {r['gamma'] or '-'} | {r['eta'] or '-'} | "
            f"{r['cost_scale'] or '-'} | {bc or '-'} | "
            f"{100 * _num(r, 'validation_success'):.1f} | {_num(r, 'validation_sted'):.3f} |"
        )
    check = read_csv(t / "tuning_check.csv") if (t / "tuning_check.csv").exists() else []
    if check:
        drops = [100 * _num(r, "success_drop") for r in check]
        lines += [
            "",
            "**The check**: each chosen setting trained again on fresh seeds (never used by the "
            "tuning nor by the reported numbers; `experiment.check_seed + i`, starts "
            "`experiment.check_start_seed + i`), beside the grid's best (the same setting's "
            "score on the tuning seeds, which chose it and so flatters it). Success drops by "
            f"{statistics.median(drops):.1f} points in the median (from {min(drops):.1f} to "
            f"{max(drops):.1f}; `tables/tuning_check.csv`):",
            "",
            markdown_table(
                t / "tuning_check_display.csv",
                [(h, c) for h, c, _, _ in DISPLAY_TABLES["tuning_check_display.csv"][1]],
            ),
        ]
    edges_path = t.parent / "tuning" / "edges.json"
    edges = json.loads(edges_path.read_text()) if edges_path.exists() else []
    if edges:
        lines += [
            "",
            f"The growth stopped with the choice still on an edge {len(edges)} time(s) (the "
            "best may lie beyond; `tuning/edges.json`): "
            + "; ".join(f"{e['scenario']} {e['method']}, {e['edge']}" for e in edges)
            + ".",
        ]
    lines += ["", "The whole grid (`tables/tuning.csv`):", ""]
    cols = DISPLAY_TABLES["tuning_display.csv"][1]
    lines.append(markdown_table(t / "tuning_display.csv", [(h, c) for h, c, _, _ in cols]))
    return lines


def write_report(
    out: Path, profile: Profile, results: Sequence[RunResult], seeds: list[int]
) -> Path:
    """Write the display tables and ``report.md``; return the report's path."""
    t = out / "tables"
    for disp, (src, cols) in DISPLAY_TABLES.items():
        if (t / src).exists():
            _display(t / src, t / disp, cols)

    timing = []
    if (out / "timing.json").exists():
        timing = json.loads((out / "timing.json").read_text())
    total = sum(x["wall_time_s"] for x in timing)
    jobs = timing[-1]["n_jobs"] if timing else 1

    def table(name: str, where: dict[str, str] | None = None) -> str:
        cols = [(h, c) for h, c, _, _ in DISPLAY_TABLES[name][1]]
        if where:
            cols = [(h, c) for h, c in cols if c not in where]
        return markdown_table(t / name, cols, where)

    def image(key: str, caption: str) -> str:
        path = out / "figures" / FIGURES[key]
        return f"![{caption}](figures/{FIGURES[key]})\n" if path.exists() else ""

    claims = read_csv(t / "claims.csv")
    family_counts = ", ".join(f"{f}: {sum(c['family'] == f for c in claims)}" for f in FAMILIES)
    n = len(seeds)
    floor = 2.0 / 2**n if n else math.nan
    lines = [
        "# dbnoil reproduction report",
        "",
        f"Profile **{profile.name}**: {profile.episodes} training episodes per run, "
        f"{profile.test_starts} test starts, {n} seeds, rho = {profile.main_rho:g} unless "
        f"stated (the rho sweep on {min(profile.rho_seeds, n)} seeds), scenarios "
        f"{', '.join(profile.scenarios)}; {len(results)} runs; dbnoil {__version__}.",
        f"Preparing, tuning and running the experiments took {total:.1f} s of wall time in "
        f"{len(timing)} invocation(s) of `reproduce`, {jobs} parallel job(s) on a machine with "
        f"{os.cpu_count()} cores (tables and figures not included).",
        "",
        "Numbers are the mean over seeds with a 95% Student-t interval in brackets; the paper "
        "reports single runs. Every method of one seed is tested from the same starts, so "
        "each verdict rests on a paired Wilcoxon signed-rank test of the per-seed values "
        "(two-sided; seeds where both methods tie ranked by Pratt's method, `zero_method="
        f"'{ZERO_METHOD}'`), with the rank-biserial correlation as effect size (+1: a beats b "
        "on every seed that differs), Holm-corrected within each family of claims "
        f"({family_counts} "
        "claims). Every label follows the ranks: a claim *holds* (or is *reversed*) when its "
        "Holm p-value is below 0.05 and its rank-biserial correlation is on the claimed (or "
        "the other) side; a claim that is not significant says which side its ranks favour. "
        '"OIL matches b" claims are equivalence tests (TOST: two one-sided signed-rank '
        "tests) with margins of "
        + ", ".join(f"{v:g} in {k}" for k, v in EQUIVALENCE_MARGINS.items())
        + "; *not shown equivalent* is not a difference either. "
        f"With {n} seeds the smallest two-sided p-value possible is {floor:.2g}"
        + (
            ", so no claim can be significant before Holm's correction even raises it"
            if floor >= 0.05
            else ""
        )
        + "; Table I's rho sweep, on fewer seeds, is its own family and *descriptive* where "
        "its seeds cannot reach p < 0.05. *Collapsed* counts the seeds whose success rate is "
        "below 50% (per-seed success is bimodal: a seed reaches the goal from nearly every "
        "start or collapses). Testing is greedy (epsilon = 0) from new starts, on each "
        "method's own policy (the Q-table of eq. (9)): every claim uses it. Q* (eq. (10)), "
        "the paper's testing table, is a secondary column; it is built from the learner's "
        "own state-action pairs and costs the baselines more than OIL. STED and SSPD compare "
        "each test trajectory with the teacher's (noise-free) trajectory from the same start. "
        "Every number is in `tables/*.csv` (each with a `scenario` column), every figure in "
        "`figures/`.",
        "",
        "## Tuning",
        "",
        *_tuning_lines(t, profile.halving),
        "",
        "## Scenarios",
        "",
        "The same methods, tuned once in the paper's world, in each world "
        "(`dbnoil/world/scenarios.py`). OIL-Q (OIL's reward with the standard Q-learning update) "
        "is a documented variant, reported beside the methods but in no claim.",
        "",
    ]
    for sc in profile.scenarios:
        cl = [c for c in claims if c["scenario"] == sc]
        lines += [
            f"### Scenario `{sc}`: {_scenario_title(sc)}",
            "",
            table("methods_display.csv", {"scenario": sc}),
            "",
            "Which of the paper's claims hold here: " + (_summary(cl) or "none could be tested."),
            "",
            "Paired tests (a is the first named, b the other; means over seeds):",
            "",
            table("claims_display.csv", {"scenario": sc}) if cl else "",
            "",
        ]
        if sc == "paper":
            lines += [image("fig3", "Fig. 3"), image("fig6", "Fig. 6")]
        lines.append("")
    lines += [*_discrimination_lines(t), ""]
    lines += [
        "## IRL's reward: its controls and its reproducibility",
        "",
        *_irl_lines(t),
        "",
        "## Sample efficiency",
        "",
        "Each method's own greedy policy tested from the same starts after 100, 300 and 1,000 "
        "training episodes (those below the profile's budget) and after the budget; episodes to "
        "90% training success are the first episode at which the last 50 training episodes "
        "succeeded 90% of the time (a mean over the seeds that reach it). Behaviour cloning "
        "does not train in the world: one row, at 0 episodes.",
        "",
        table("sample_efficiency_display.csv") if (t / "sample_efficiency.csv").exists() else "",
        "",
        image("sample", "Sample efficiency"),
        "## Table I: the Q-table threshold rho",
        "",
        table("table1_display.csv"),
        "",
        image("table1", "Table I"),
        "## Fig. 4: exploration, learning rate and imitation cost per training quarter",
        "",
        "The paper does not define its 'learning rate'; we show the success rate of each quarter.",
        "",
        table("fig4_display.csv"),
        "",
        image("fig4", "Fig. 4"),
        "## Fig. 5: imitation loss during training, and what the R_hat gap is made of",
        "",
        *_gap_lines(t),
        "",
        image("fig5", "Fig. 5"),
        "## Fig. 7 and Fig. 8: Q* clusters and the learner's transition matrix",
        "",
        "The clusters' positions, mean actions and P(a | S^) are in `tables/qstar_<policy>.csv`, "
        "the learners' transition matrices in `tables/tm_learner_<policy>.csv` and the expert's "
        "in `tables/tm_expert.csv`.",
        "",
        image("fig7", "Fig. 7"),
        image("fig8", "Fig. 8"),
        "## Table II: the three imitation policies, under both readings of eq. (6) (testing with Q*)",
        "",
        "eq. (6) compares the reached position with g_s(s_t|t-1), which can be read as the CLG "
        "one-step prediction of the expert's dynamics (`clg_prediction`, our default) or as the "
        "position Gaussian of the most probable next cluster (`predicted_cluster`); "
        "`learner.state_cost` chooses. P_dot does not depend on it.",
        "",
        table("table2_display.csv"),
        "",
        "## Deep-RL reference (PPO)",
        "",
        _deep_line(out),
        "",
        "## Deviations",
        "",
        *_deviations(t, profile),
        "",
    ]
    path = out / "report.md"
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(lines))
    return path


def _irl_lines(t: Path) -> list[str]:
    """IRL beside its two controls (no demonstrations) and its reward's reproducibility."""
    lines = [
        "IRL learns a reward from the demonstrations by MaxEnt IRL on a grid of cells; its "
        "reward's variant (a free reward per cell, the same smoothed by a Gaussian kernel of "
        "1 or 2 cells, or three features of the distance to the goal: "
        "`dbnoil/baselines/irl_rewards.py`) is tuned with its discount and rate. Two controls "
        "use no demonstration at all: *Step-cost* (-1 per step, leaving the arena "
        "-1/(1 - gamma)) and *Shaping* (Q-learning's task reward plus the potential-based "
        "shaping gamma phi(s') - phi(s), phi the negative distance to the goal's rim; Ng et "
        "al. 1999). Where IRL does no better than its controls, its reward adds nothing the "
        "demonstrations taught.",
        "",
    ]
    methods = read_csv(t / "methods.csv") if (t / "methods.csv").exists() else []
    for sc in dict.fromkeys(r["scenario"] for r in methods):
        got = {
            r["method"]: r for r in methods if r["scenario"] == sc and r["method"] in _IRL_ROWS
        }
        if len(got) == len(_IRL_ROWS):
            lines.append(
                f"- `{sc}`: test success (own policy) "
                + ", ".join(
                    f"{m} {100 * _num(got[m], 'test_q_success'):.1f}%" for m in _IRL_ROWS
                )
                + "."
            )
    rows = read_csv(t / "irl_reproducibility.csv") if (t / "irl_reproducibility.csv").exists() else []
    if rows:
        r0 = rows[0]
        lines += [
            "",
            f"Reproducibility: the reward learned from each of {r0['n_sets']} demonstration "
            f"sets of the same teacher (those of `own_demos`), correlated over its "
            f"{r0['n_pairs']} pairs on the cells where both are evidence (feasible, goal cells "
            "aside; `tables/irl_reproducibility.csv`): median Pearson "
            + ", ".join(
                f"{r['irl_reward']}{' (chosen)' if r['chosen'] == 'yes' else ''} "
                f"{_num(r, 'pearson'):.3f} (Spearman {_num(r, 'spearman'):.3f})"
                for r in rows
            )
            + ".",
            "",
        ]
        cols = DISPLAY_TABLES["irl_reproducibility_display.csv"][1]
        lines.append(
            markdown_table(t / "irl_reproducibility_display.csv", [(h, c) for h, c, _, _ in cols])
        )
    return lines


_IRL_ROWS = ("IRL", "Step-cost", "Shaping")


def _discrimination_lines(t: Path) -> list[str]:
    """The section on where test success tells the methods apart (``tables/obstacle.csv``,
    ``tables/ties.csv``)."""
    lines = ["## Where test success discriminates", ""]
    if (t / "obstacle.csv").exists():
        rows = read_csv(t / "obstacle.csv")
        lines += [
            "In the `obstacle` world two disks block the straight line to the goal from about "
            "half of the starts; entering one ends a run as a *collision*. Test success and "
            "collisions on each method's own policy, beside the teacher (who goes around the "
            "disks) and the straight nearest-goal walk, from the same test starts:",
            "",
            "| policy | seeds | test success (%) | collision (%) | seeds at 100% |",
            "|---|---|---|---|---|",
        ]
        for r in rows:
            s3 = [_num(r, k) for k in ("success", "success_lo", "success_hi")]
            c3 = [_num(r, k) for k in ("collision", "collision_lo", "collision_hi")]
            lines.append(
                f"| {r['policy']} | {r['n_seeds']} | {format_interval(*s3, 1, pct=True)} | "
                f"{format_interval(*c3, 1, pct=True)} | {r['seeds_at_100']} |"
            )
        lines.append("")
    if (t / "ties.csv").exists():
        rows = read_csv(t / "ties.csv")
        lines += [
            "Seeds at which the two methods with the highest mean test success both reach "
            "100% (no paired test can separate them there):",
            "",
            "| scenario | best | second | tied at 100% | fewer than half tied |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['scenario']} | {r['best']} | {r['second']} | {r['tied_at_100']} of "
            f"{r['n_seeds']} | {'yes' if r['fewer_than_half_tied'] == 'True' else 'no'} |"
            for r in rows
        ]
    return lines


def _deep_line(out: Path) -> str:
    p = out / "deep" / "summary.json"
    if not p.exists():
        return (
            "Not run: PPO runs only with `dbnoil reproduce --deep` and the optional `deep` extra "
            "(Stable-Baselines3 and the CPU build of torch); it is not part of this profile's time."
        )
    return "\n".join(deep_report_lines(json.loads(p.read_text())))


def _gap_lines(t: Path) -> list[str]:
    rows = read_csv(t / "gap.csv")
    lines = [
        "The learner's test R_hat beside references from the same test starts, each at the "
        "learner's own (tuned) cost scale: the best of the 8 actions at every step of the "
        "learner's own path (the one-step floor: no one-step choice from those states costs "
        "less), and the teacher's own R_hat along its noise-free and its noisy paths (what the "
        "expert's model charges the behaviour it was fitted on); the greedy-picks-cheapest rate "
        "says how often the learned policy took the action of least cost (the policy's own "
        "cost: R_hat, P_dot or P_ddot). These are measurements, not a decomposition into "
        "causes. OIL-Q is OIL's reward with the standard Q-learning update, the documented "
        "variant that has no renormalisation fixed point.",
        "",
        markdown_table(
            t / "gap_display.csv",
            [(h, c) for h, c, _, _ in DISPLAY_TABLES["gap_display.csv"][1]],
        ),
    ]
    r = next(
        (
            x
            for x in rows
            if x["learner"] == "OIL"
            and x["policy"] == "R_hat"
            and x["state_cost"] == "clg_prediction"
        ),
        None,
    )
    q = next((x for x in rows if x["learner"] == "OIL-Q"), None)
    if r is not None and math.isfinite(_num(r, "best_cost")):
        lines += [
            "",
            f"With R_hat and the default reading: the learner's R_hat is "
            f"{_num(r, 'r_hat'):.3f}; the best of the 8 actions along its path costs "
            f"{_num(r, 'best_cost'):.3f}, the teacher itself "
            f"{_num(r, 'teacher_r_hat'):.3f} noise-free and {_num(r, 'teacher_r_hat_noisy'):.3f} "
            f"with its noise; greedy picked the cheapest action at "
            f"{100 * _num(r, 'picked_best'):.1f}% of the steps. The paper's "
            f"{PAPER['r_hat_after_3k']} is at a cost scale the paper does not give, so it is "
            "not comparable with these values: R_hat has no fixed unit.",
        ]
        if q is not None:
            lines[-1] += (
                f" OIL-Q, the same reward with the standard Q-learning update instead of the "
                f"renormalised eq. (11) (`RewardSpec(kind='imitation', update='q_learning')`, "
                f"method `OIL-Q` in `dbnoil.baselines.methods`), picked it at "
                f"{100 * _num(q, 'picked_best'):.1f}% of its steps, with a test cost of "
                f"{_num(q, 'r_hat'):.3f} and {100 * _num(q, 'test_success'):.1f}% test success "
                f"(OIL: {100 * _num(r, 'test_success'):.1f}%)."
            )
    lines += ["", "R_hat against rho (Table I's learners), at one cost scale:", ""]
    if (t / "rhat_gap.csv").exists():
        lines += gap_report_lines(t / "rhat_gap.csv")
    else:
        lines.append(
            "Not measured in this directory: `python benchmarks/bench_rhat_gap.py --out OUT` "
            "retrains Table I's learners and writes `tables/rhat_gap.csv`."
        )
    return lines


def _deviations(t: Path, profile: Profile) -> list[str]:
    """What the paper's world does not confirm, and what we think causes it."""
    claims = [c for c in read_csv(t / "claims.csv") if c["scenario"] == "paper"]
    items = []
    rho = [c for c in claims if c["claim"].startswith("rho_")]
    if rho:
        held = [c for c in rho if c["verdict"] == "holds"]
        n = min(int(c["n_pairs"]) for c in rho)
        items.append(
            f"- *Table I: rho = {profile.main_rho:g} trains fastest, and training success falls "
            f"for larger rho*: {len(held)} of {len(rho)} paired tests hold, on {n} seeds (the "
            f"smallest two-sided p-value {n} seeds allow is {2.0 / 2**n:.2g}, so the sweep is "
            "descriptive where that is above 0.05; its tests are a Holm family of their own). "
            "A run trains in "
            "about a second here (a compiled loop) against the paper's 90 to 114 s, so timing "
            "differences are within the noise of a shared machine."
        )
    for c in claims:
        if c["verdict"] == "holds" or c["claim"].startswith("rho_"):
            continue
        text = f"- *{c['statement']}* ({c['figure']}): {c['verdict']}."
        b = c["b"]
        if c["claim"].startswith("test_success") and b in _WHY:
            text += f" {_WHY[b]}."
        items.append(text)
    f5 = read_csv(t / "fig5_costs.csv")
    if f5:
        last = [r for r in f5 if _num(r, "episode") >= 3000] or f5[-max(1, len(f5) // 4) :]
        r_end = sum(_num(r, "r_hat") for r in last) / len(last)
        items.append(
            f"- *R_hat drops below 0.1 after 3k episodes, to about {PAPER['r_hat_after_3k']}* "
            f"(Fig. 5): ours ends at {r_end:.3f}, at the tuned cost scale. R_hat has no fixed "
            "unit (the cost scale divides every Mahalanobis distance before it becomes an "
            "abnormality in [0, 1]; the paper gives neither its scale nor that mapping), so the "
            "two values are not a comparison; the R_hat gap above gives, at one scale, the "
            "floor a one-step choice can reach from the learner's own states and the teacher's "
            "own cost."
        )
    items.append(
        "- *STED and SSPD values* are in our arena's units (25 units from the centre to a "
        "wall); the paper's units are not given, so only orders compare."
    )
    return items or ["- Every claim tested in the paper's world holds."]
