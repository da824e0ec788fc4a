"""``report.md`` of a reproduction: every table beside the paper's, the figures, and the deviations.

Each table of the report is rendered from a *display* CSV (``tables/*_display.csv``:
the numbers formatted as "mean [95% interval]"), itself made from the numeric CSV
beside it, so the report, the display tables and the numbers cannot disagree (the
tests check it). The "Deviations" section tests every claim of the paper that a
reproduction can check and, for each one our runs do not confirm, says what we
measured and what we think causes the difference.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil.experiments import (
    PAPER,
    Profile,
    _fmt,
    _write_csv,
    markdown_table,
    read_csv,
)
from dbnoil.report_figures import FIGURES

__all__ = ["DISPLAY_TABLES", "write_report"]

#: display table -> its numeric source and its columns: (header, column, digits, percent).
#: ``digits is None`` copies the column as it is.
DISPLAY_TABLES: dict[str, tuple[str, list[tuple[str, str, int | None, bool]]]] = {
    "methods_display.csv": (
        "methods.csv",
        [
            ("method", "method", None, False),
            ("seeds", "n_seeds", None, False),
            ("training success (%)", "train_success", 1, True),
            ("training actions / episode", "train_actions", 1, False),
            ("test success, Q* (%)", "test_qstar_success", 1, True),
            ("test success, Q (%)", "test_q_success", 1, True),
            ("test actions, Q", "test_q_actions", 1, False),
            ("STED, Q*", "test_qstar_sted", 3, False),
            ("SSPD, Q*", "test_qstar_sspd", 3, False),
            ("test R_hat, Q", "test_q_r_hat", 3, False),
            ("training time (s)", "train_time_s", 2, False),
        ],
    ),
    "table1_display.csv": (
        "table1.csv",
        [
            ("rho", "rho", None, False),
            ("seeds", "n_seeds", None, False),
            ("training success (%)", "train_success", 2, False),
            ("paper success (%)", "paper_success", None, False),
            ("test success, Q* (%)", "test_success", 1, False),
            ("training time (s)", "time_s", 2, False),
            ("paper time (s)", "paper_time_s", None, False),
            ("Q-table states", "n_states", 0, False),
        ],
    ),
    "table2_display.csv": (
        "table2.csv",
        [
            ("imitation policy", "policy", None, False),
            ("seeds", "n_seeds", None, False),
            ("success (%)", "success", 2, False),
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
    "fig4_display.csv": (
        "fig4_quarters.csv",
        [
            ("quarter", "quarter", None, False),
            ("exploration rate", "exploration_rate", 3, False),
            ("learning rate (success)", "learning_rate", 3, False),
            ("imitation cost R_hat", "imitation_cost", 3, False),
        ],
    ),
}


def _num(row: dict[str, str], name: str) -> float:
    v = row.get(name, "")
    return float(v) if v not in ("", "nan") else math.nan


def _display(
    numeric: Path, display: Path, columns: list[tuple[str, str, int | None, bool]]
) -> None:
    rows = read_csv(numeric)
    out = []
    for r in rows:
        line = []
        for _, c, digits, pct in columns:
            if digits is None:
                line.append(r[c])
            else:
                line.append(_fmt(_num(r, c), _num(r, f"{c}_lo"), _num(r, f"{c}_hi"), digits, pct))
        out.append(line)
    _write_csv(display, [c for _, c, _, _ in columns], out)


def _interval(r: dict[str, str], c: str) -> tuple[float, float, float]:
    return _num(r, c), _num(r, f"{c}_lo"), _num(r, f"{c}_hi")


CONFIRMED = "confirmed"
CONSISTENT = "consistent, not significant"
NOT_CONFIRMED = "**not confirmed**"

_WHY_BETTER = {
    "SL": (
        "SL's distance-decrease reward is a near-perfect shaping signal in this arena, where the "
        "straight line to the goal is also the teacher's motion"
    ),
    "Q-learning": "Q-learning's sparse reward suffices once the goal has been found often enough",
    "IRL": "the IRL reward, a cost per step toward the goal, acts like a shortest-path reward",
}


def _order(
    rows: dict[str, dict[str, str]], col: str, best: str, others: list[str], higher: bool = True
) -> str:
    """Verdict on "``best`` beats every one of ``others`` in ``col``" from means and 95% intervals.

    Confirmed: better in mean than each, with no interval overlapping ``best``'s. Consistent,
    not significant: better or equal in mean, but an interval overlaps (or a tie). Not
    confirmed: some other row is better in mean.
    """
    sign = 1.0 if higher else -1.0
    m = sign * _num(rows[best], col)
    lo, hi = _num(rows[best], f"{col}_lo"), _num(rows[best], f"{col}_hi")
    worse = [o for o in others if sign * _num(rows[o], col) > m]
    if worse:
        return NOT_CONFIRMED
    tie = any(sign * _num(rows[o], col) == m for o in others)
    overlap = any(
        _num(rows[o], f"{col}_hi") >= lo and _num(rows[o], f"{col}_lo") <= hi for o in others
    )
    return CONSISTENT if (tie or overlap) else CONFIRMED


def _threshold(m: float, lo: float, hi: float, below: float) -> str:
    """Verdict on "the quantity is below ``below``"."""
    if hi < below:
        return CONFIRMED
    if lo >= below:
        return NOT_CONFIRMED
    return CONSISTENT if m < below else NOT_CONFIRMED


def _deviations(out: Path, profile: Profile) -> list[str]:
    """Check each claim of the paper; return markdown paragraphs (confirmed ones included)."""
    t = out / "tables"
    methods = {r["method"]: r for r in read_csv(t / "methods.csv")}
    table1 = read_csv(t / "table1.csv")
    table2 = {r["policy"]: r for r in read_csv(t / "table2.csv")}
    f5 = read_csv(t / "fig5_costs.csv")
    items: list[str] = []

    if "OIL" in methods and len(methods) > 1:
        others = [m for m in methods if m != "OIL"]
        claims = (
            (
                "test_qstar_success",
                "Fig. 3(b), Fig. 6(b)",
                "testing on Q* (as the paper tests)",
                True,
            ),
            ("test_q_success", "Fig. 3(b), Fig. 6(b)", "testing on the Q-table (eq. 9)", True),
            ("train_success", "Fig. 6(a)", "training", True),
        )
        for col, fig, stage, higher in claims:
            v = _order(methods, col, "OIL", others, higher)
            ours = ", ".join(f"{k} {100 * _num(r, col):.1f}%" for k, r in methods.items())
            text = (
                f"- *Claim ({fig}): OIL succeeds more often than SL, Q-learning and IRL; {stage}.* "
                f"{v}. Ours: {ours}."
            )
            better = [o for o in others if _num(methods[o], col) > _num(methods["OIL"], col)]
            if better:
                why = "; ".join(_WHY_BETTER.get(o, o) for o in better)
                text += (
                    f" {', '.join(better)} did better: {why}. The paper gives neither its arena "
                    "nor its baselines' rewards and parameters, which decide this comparison; "
                    "every baseline here keeps its standard form."
                )
            elif v == CONSISTENT:
                text += " Some 95% intervals overlap OIL's, so the order is not significant."
            items.append(text)
        v = _order(methods, "train_actions", "OIL", others, higher=False)
        ours = ", ".join(f"{k} {_num(r, 'train_actions'):.1f}" for k, r in methods.items())
        text = (
            "- *Claim (Fig. 3(a)): OIL takes fewer actions per episode than the other methods.* "
            f"{v}. Mean actions per training episode: {ours}."
        )
        fewer = [
            o
            for o in others
            if _num(methods[o], "train_actions") < _num(methods["OIL"], "train_actions")
        ]
        if fewer:
            text += (
                f" {', '.join(fewer)} needed fewer: every method moves by the expert's cluster "
                "speed, so the number of actions reflects how direct the learned paths are and how "
                "soon failed episodes end (leaving the arena ends an episode early)."
            )
        items.append(text)

    if f5:
        last = [r for r in f5 if _num(r, "episode") >= 3000] or f5[-max(1, len(f5) // 4) :]
        r_end = float(np.nanmean([_num(r, "r_hat") for r in last]))
        lo = float(np.nanmean([_num(r, "r_hat_lo") for r in last]))
        hi = float(np.nanmean([_num(r, "r_hat_hi") for r in last]))
        v = _threshold(r_end, lo, hi, 0.1)
        span = (
            "after 3,000 episodes" if profile.episodes > 3000 else "in the last quarter of training"
        )
        text = (
            "- *Claim (Fig. 5): R_hat drops below 0.1 after 3k episodes, reaching about "
            f"{PAPER['r_hat_after_3k']}.* {v}. Ours {span}: {r_end:.3f}."
        )
        if v == NOT_CONFIRMED:
            text += (
                " The paper does not say how a Mahalanobis distance becomes an abnormality in "
                "[0, 1]; under ours (the chi-square CDF of (d/2)^2) the teacher's own motion costs "
                "about 0.2, as its velocity varies within a cluster, and the learner moves in 8 "
                "directions only, up to 22.5 degrees off the teacher's. Only the curve's shape (a "
                "fast drop, then a plateau) is comparable."
            )
        items.append(text)

    by_rho = {float(r["rho"]): r for r in table1}
    if 3.0 in by_rho and len(by_rho) > 1:
        keyed = {f"{k:g}": r for k, r in by_rho.items()}
        v = _order(keyed, "time_s", "3", [k for k in keyed if k != "3"], higher=False)
        times = {k: _num(r, "time_s") for k, r in keyed.items()}
        fastest = min(times, key=times.get)
        text = (
            f"- *Claim (Table I): rho = 3 needs the least training time.* {v}. Fastest here: "
            f"rho = {fastest} ({times[fastest]:.2f} s against {times['3']:.2f} s at rho = 3)."
        )
        if v != CONFIRMED:
            text += (
                " A run trains in well under a second here (a compiled loop) against the paper's "
                "90 to 114 s, so the differences are tenths of a second, within the noise of a "
                "shared machine; the time grows with the actions per episode and barely with the "
                "table's size (lookups go through a grid)."
            )
        items.append(text)
        bigger = [k for k in keyed if float(k) > 3.0]
        if bigger:
            v = _order(keyed, "train_success", "3", bigger, higher=True)
            text = (
                "- *Claim (Table I): training success falls for rho above 3 (96.5% at 3, 88.9% at "
                f"5).* {v}. Ours: "
                + ", ".join(f"rho {k}: {_num(r, 'train_success'):.1f}%" for k, r in keyed.items())
                + "."
            )
            if v == NOT_CONFIRMED:
                text += (
                    " A coarser table generalises more here: the teacher's field is radial and "
                    "smooth, so neighbouring positions want the same direction."
                )
            items.append(text)

    if all(p in table2 for p in ("R_hat", "P_dot", "P_ddot")):
        v = _order(table2, "success", "R_hat", ["P_dot", "P_ddot"], higher=True)
        s = {p: _num(table2[p], "success") for p in table2}
        text = (
            "- *Claim (Table II): the global policy R_hat tests best (97.2% against 90.8% and "
            f"89.0%).* {v}. Ours (Q*): R_hat {s['R_hat']:.1f}%, P_dot {s['P_dot']:.1f}%, "
            f"P_ddot {s['P_ddot']:.1f}%."
        )
        if v == NOT_CONFIRMED:
            text += (
                " In a smooth radial field each cost alone already points the learner at the "
                "goal; which single cost suffices depends on the costs' covariances, which the "
                "paper does not report."
            )
        items.append(text)
        v = _order(table2, "sted", "R_hat", ["P_dot", "P_ddot"], higher=False)
        d = {p: _num(table2[p], "sted") for p in table2}
        items.append(
            "- *Claim (Table II): trajectories of R_hat are the closest to the teacher's (STED "
            f"0.551 against 1.105 and 1.359).* {v}. Ours (STED in our arena's units): R_hat "
            f"{d['R_hat']:.3f}, P_dot {d['P_dot']:.3f}, P_ddot {d['P_ddot']:.3f}."
        )
        for p in ("R_hat", "P_dot", "P_ddot"):
            m, lo, hi = _interval(table2[p], "success")
            paper = _num(table2[p], "paper_success")
            inside = lo <= paper <= hi
            text = (
                f"- *Value (Table II, {p}): {paper:.2f}% success.* "
                + ("consistent: it lies in our 95% interval" if inside else f"{NOT_CONFIRMED}")
                + f", ours {m:.2f}% [{lo:.2f}, {hi:.2f}]."
            )
            if not inside:
                easier = "easier" if m > paper else "harder"
                text += (
                    f" Our arena is {easier} for this policy; absolute rates depend on the arena, "
                    "goal radius and time limit, which the paper leaves open (see the README's "
                    "list of choices)."
                )
            items.append(text)
        items.append(
            "- *STED and SSPD values* are in our arena's units (25 units from the centre to a "
            "wall); the paper's units are not given, so only the order of the policies compares."
        )
    return items


def write_report(
    out: Path, profile: Profile, results: list[dict[str, Any]], seeds: list[int]
) -> Path:
    """Write the display tables and ``report.md``; return the report's path."""
    from dbnoil import __version__
    from dbnoil.atomic import atomic_write

    t = out / "tables"
    for disp, (src, cols) in DISPLAY_TABLES.items():
        _display(t / src, t / disp, cols)

    timing = []
    if (out / "timing.json").exists():
        timing = json.loads((out / "timing.json").read_text())
    total = sum(x["wall_time_s"] for x in timing)
    jobs = timing[-1]["n_jobs"] if timing else 1

    def table(name: str) -> str:
        return markdown_table(t / name, [(h, c) for h, c, _, _ in DISPLAY_TABLES[name][1]])

    def image(key: str, caption: str) -> str:
        path = out / "figures" / FIGURES[key]
        return f"![{caption}](figures/{FIGURES[key]})\n" if path.exists() else ""

    lines = [
        "# dbnoil reproduction report",
        "",
        f"Profile **{profile.name}**: {profile.episodes} training episodes per run, "
        f"{profile.test_starts} test starts, {len(seeds)} seeds ({', '.join(map(str, seeds))}), "
        f"rho = {profile.main_rho:g} unless stated, rho sweep {', '.join(f'{r:g}' for r in profile.rhos)}; "
        f"{len(results)} runs; dbnoil {__version__}.",
        f"Preparing and running the experiments took {total:.1f} s of wall time in "
        f"{len(timing)} invocation(s) of `reproduce`, {jobs} parallel job(s) on a machine with "
        f"{os.cpu_count()} cores (tables and figures not included).",
        "",
        "Numbers are the mean over seeds with a 95% Student-t interval in brackets; the paper "
        "reports single runs. Every number is also in `tables/*.csv`, every figure in `figures/`. "
        "Success, lost and outside are the paper's three stop conditions (III-C). Testing is "
        "greedy (epsilon = 0) from new starts, with Q* (eq. 10) as in the paper and, for reference, "
        "with the Q-table itself (eq. 9). STED and SSPD compare each test trajectory with the "
        "teacher's (noise-free) trajectory from the same start.",
        "",
        "## Methods compared (Fig. 3, Fig. 6)",
        "",
        "OIL is trained by R_hat; the baselines share its world, "
        "actions, state table, epsilon schedule and budget (see `dbnoil/baselines.py`).",
        "",
        table("methods_display.csv"),
        "",
        image("fig3", "Fig. 3"),
        image("fig6", "Fig. 6"),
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
        "## Fig. 5: imitation loss during training",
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
        "## Table II: the three imitation policies (testing with Q*)",
        "",
        table("table2_display.csv"),
        "",
        "## Deviations",
        "",
        "Each claim of the paper that these runs can check, with what we measured: *confirmed* "
        "(the order holds and the 95% intervals do not overlap), *consistent, not significant* "
        "(the order holds in the means, or the paper's value lies in our interval, but the "
        "intervals overlap), or **not confirmed**, with what we think causes the difference.",
        "",
        *_deviations(out, profile),
        "",
    ]
    path = out / "report.md"
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(lines))
    return path
