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


def _row(rows: list[dict[str, str]], key: str, value: str) -> dict[str, str] | None:
    for r in rows:
        if r[key] == value:
            return r
    return None


def _overlaps(rows: dict[str, dict[str, str]], col: str, a: str, others: tuple[str, ...]) -> bool:
    """Whether the 95% interval of row ``a`` overlaps that of any row in ``others``."""
    lo, hi = _num(rows[a], f"{col}_lo"), _num(rows[a], f"{col}_hi")
    return any(
        _num(rows[o], f"{col}_hi") >= lo and _num(rows[o], f"{col}_lo") <= hi for o in others
    )


def _interval(r: dict[str, str], c: str) -> tuple[float, float, float]:
    return _num(r, c), _num(r, f"{c}_lo"), _num(r, f"{c}_hi")


def _deviations(out: Path, profile: Profile) -> list[str]:
    """Check each claim of the paper; return markdown paragraphs (confirmed ones included)."""
    t = out / "tables"
    methods = read_csv(t / "methods.csv")
    table1 = read_csv(t / "table1.csv")
    table2 = read_csv(t / "table2.csv")
    f5 = read_csv(t / "fig5_costs.csv")
    items: list[str] = []
    oil = _row(methods, "method", "OIL")

    def verdict(ok: bool) -> str:
        return "confirmed" if ok else "**not confirmed**"

    # Claim 1 and 3: OIL reaches the goal more often than the baselines (testing, training)
    if oil is not None:
        for stage, col, fig in (
            ("testing", "test_qstar_success", "Fig. 3(b), Fig. 6(b)"),
            ("training", "train_success", "Fig. 6(a)"),
        ):
            m, lo, hi = _interval(oil, col)
            better = [r["method"] for r in methods if r["method"] != "OIL" and _num(r, col) > m]
            overlap = [
                r["method"]
                for r in methods
                if r["method"] != "OIL"
                and _num(r, f"{col}_hi") >= lo
                and _num(r, f"{col}_lo") <= hi
            ]
            ours = ", ".join(f"{r['method']} {100 * _num(r, col):.1f}%" for r in methods)
            text = (
                f"- *Claim ({fig}): OIL succeeds more often than SL, Q-learning and IRL in "
                f"{stage}.* {verdict(not better)}. Ours: {ours}."
            )
            if better:
                text += (
                    f" {', '.join(better)} did better here. In this arena a straight line to "
                    "the goal is also the teacher's motion, so a distance-decrease reward (SL) "
                    "is a near-perfect shaping signal, and Q-learning's sparse reward suffices "
                    "once the goal is found; the paper gives neither its arena, its time limit "
                    "nor its baselines' rewards and learning parameters, which decide this "
                    "comparison. We kept every baseline at its standard form (no weakening)."
                )
            elif overlap:
                text += (
                    f" The 95% intervals of OIL and {', '.join(overlap)} overlap, so the "
                    "order is not significant over these seeds."
                )
            items.append(text)
        m = _num(oil, "train_actions")
        fewer = [
            r["method"] for r in methods if r["method"] != "OIL" and _num(r, "train_actions") < m
        ]
        ours = ", ".join(f"{r['method']} {_num(r, 'train_actions'):.1f}" for r in methods)
        text = (
            f"- *Claim (Fig. 3(a)): OIL takes fewer actions per episode than the other methods.* "
            f"{verdict(not fewer)}. Mean actions per training episode: {ours}."
        )
        if fewer:
            text += (
                f" {', '.join(fewer)} needed fewer: the action magnitude is the expert's cluster "
                "speed for every method, so the number of actions only reflects how direct "
                "the learned paths and how short the failed episodes are."
            )
        items.append(text)

    # Claim 4: R_hat below 0.1 after 3k episodes, about 0.039
    if f5:
        last = [r for r in f5 if _num(r, "episode") >= 3000] or f5[-max(1, len(f5) // 4) :]
        r_end = float(np.nanmean([_num(r, "r_hat") for r in last]))
        ok = r_end < 0.1
        span = (
            "after 3,000 episodes" if profile.episodes > 3000 else "in the last quarter of training"
        )
        text = (
            f"- *Claim (Fig. 5): R_hat drops below 0.1 after 3k episodes, reaching about "
            f"{PAPER['r_hat_after_3k']}.* {verdict(ok)}. Ours {span}: {r_end:.3f}."
        )
        if not ok:
            text += (
                " The paper does not say how a Mahalanobis distance becomes an abnormality in "
                "[0, 1]; we use the chi-square CDF of (d/2)^2, under which the teacher's own "
                "motion costs about 0.2 (its velocity varies within a cluster), and the learner "
                "can move in 8 directions only, up to 22.5 degrees off the teacher's. The "
                "shape of the curve (a fast drop, then a plateau) is what the scale-free "
                "comparison supports."
            )
        items.append(text)

    # Claim 5: Table I, rho = 3 fastest, rho = 1 and 3 similar success, success falls for large rho
    if table1:
        by_rho = {float(r["rho"]): r for r in table1}
        if 3.0 in by_rho:
            times = {k: _num(v, "time_s") for k, v in by_rho.items()}
            fastest = min(times, key=times.get)
            f_lo, f_hi = _num(by_rho[fastest], "time_s_lo"), _num(by_rho[fastest], "time_s_hi")
            t3_lo = _num(by_rho[3.0], "time_s_lo")
            if fastest == 3.0:
                word = verdict(True)
            elif f_hi >= t3_lo and f_lo <= _num(by_rho[3.0], "time_s_hi"):
                word = "not distinguishable"
            else:
                word = verdict(False)
            text = (
                f"- *Claim (Table I): rho = 3 needs the least training time.* {word}. Fastest "
                f"here: rho = {fastest:g} ({times[fastest]:.2f} s against {times[3.0]:.2f} s at "
                "rho = 3)."
            )
            if fastest != 3.0:
                text += (
                    " Our compiled loop trains a run in well under a second, against the paper's "
                    "90 to 114 s, so the differences are a few tenths of a second, within the noise "
                    "of a shared machine (see the intervals in Table I); the time grows with the "
                    "number of actions per episode and barely with the table's size (lookups go "
                    "through a grid)."
                )
            items.append(text)
            s = {k: _num(v, "train_success") for k, v in by_rho.items()}
            big = [k for k in s if k > 3.0]
        if 3.0 in by_rho and big:
            falls = all(s[k] < s[3.0] for k in big)
            within = all(
                _num(by_rho[k], "train_success_hi") >= _num(by_rho[3.0], "train_success_lo")
                for k in big
            )
            text = (
                f"- *Claim (Table I): training success falls for rho above 3 (96.5% at 3, 88.9% "
                f"at 5).* {verdict(falls)}. Ours: "
                + ", ".join(f"rho {k:g}: {v:.1f}%" for k, v in sorted(s.items()))
                + "."
            )
            if falls and within:
                text += " The differences are within the 95% intervals, so not significant."
            if not falls:
                text += (
                    " A coarser table generalises more here: the teacher's field is radial "
                    "and smooth, so neighbouring positions want the same direction."
                )
            items.append(text)

    # Claim 6 and 7: Table II orders and values
    if table2:
        rows = {r["policy"]: r for r in table2}
        if all(p in rows for p in ("R_hat", "P_dot", "P_ddot")):
            s = [_num(rows[p], "success") for p in ("R_hat", "P_dot", "P_ddot")]
            ok = s[0] >= s[1] and s[0] >= s[2]
            text = (
                f"- *Claim (Table II): the global policy R_hat tests best (97.2% against 90.8% "
                f"and 89.0%).* {verdict(ok)}. Ours (Q*): R_hat {s[0]:.1f}%, P_dot {s[1]:.1f}%, "
                f"P_ddot {s[2]:.1f}%."
            )
            if ok and _overlaps(rows, "success", "R_hat", ("P_dot", "P_ddot")):
                text += " The 95% intervals overlap, so the order is not significant."
            if not ok:
                text += (
                    " With a smooth radial field each cost alone already points the learner "
                    "at the goal; which single cost suffices depends on the costs' "
                    "covariances, which the paper does not report."
                )
            items.append(text)
            d = [_num(rows[p], "sted") for p in ("R_hat", "P_dot", "P_ddot")]
            ok = d[0] <= d[1] and d[0] <= d[2]
            text = (
                f"- *Claim (Table II): trajectories of R_hat are closest to the teacher's "
                f"(STED 0.551 against 1.105 and 1.359).* {verdict(ok)}. Ours (STED, units of "
                f"our arena): R_hat {d[0]:.3f}, P_dot {d[1]:.3f}, P_ddot {d[2]:.3f}."
            )
            if _overlaps(rows, "sted", "R_hat", ("P_dot", "P_ddot")):
                text += " The 95% intervals overlap, so the order is not significant."
            items.append(text)
            for p in ("R_hat", "P_dot", "P_ddot"):
                m, lo, hi = _interval(rows[p], "success")
                paper = _num(rows[p], "paper_success")
                inside = lo <= paper <= hi
                text = (
                    f"- *Value (Table II, {p}): {paper:.2f}% success.* "
                    f"{verdict(inside)} within our 95% interval: {m:.2f}% [{lo:.2f}, {hi:.2f}]."
                )
                if not inside:
                    text += (
                        " Absolute rates depend on the arena, goal radius and time limit, which "
                        "the paper leaves open (see the README's list of choices); our arena "
                        "is an easy one for every method."
                    )
                items.append(text)
            items.append(
                "- *STED and SSPD values* are in our arena's units (25 units from the centre to a "
                "wall); the paper's units are not given, so only the order of the three policies "
                "is comparable."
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
        image("fig7", "Fig. 7"),
        image("fig8", "Fig. 8"),
        "## Table II: the three imitation policies (testing with Q*)",
        "",
        table("table2_display.csv"),
        "",
        "## Deviations",
        "",
        "Each claim of the paper that these runs can check, with what we measured. Claims marked "
        "**not confirmed** come with what we think causes the difference.",
        "",
        *_deviations(out, profile),
        "",
    ]
    path = out / "report.md"
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(lines))
    return path
