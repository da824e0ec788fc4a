"""The R_hat gap measured: OIL's test R_hat against rho, the one-step greedy floor, the
one-step greedy policy and the teacher, every value at one cost scale.

    python benchmarks/bench_rhat_gap.py --out OUT [--rhos 1,2,3] [--seeds N]
        [--cost-scale S] [--tables q,qstar]

``OUT`` is a finished reproduction (``dbnoil reproduce --out OUT``). OIL's learners of
Table I's sweep are retrained as the reproduction trained them (same seeds, budget and
tuned hyperparameters; :func:`dbnoil.experiments.rhat_gap.rhat_gap_rows`), tested greedily
on each table, and every cost is recomputed from the paths at ``--cost-scale`` (default:
OIL's tuned scale). Writes ``OUT/tables/rhat_gap.csv`` (atomically, under the reproduction's
lock) and prints it as a markdown table with 95% intervals over the seeds.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dbnoil.experiments.files import out_lock
from dbnoil.experiments.rhat_gap import GAP_HEADER, rhat_gap_rows
from dbnoil.experiments.runs import write_table


def _cell(row: list, name: str, scale: float = 1.0, digits: int = 3) -> str:
    i = GAP_HEADER.index(name)
    m, lo, hi = (scale * float(v) for v in row[i : i + 3])
    return f"{m:.{digits}f} ({lo:.{digits}f}-{hi:.{digits}f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--rhos", default="1,2,3")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--cost-scale", type=float, default=None)
    ap.add_argument("--tables", default="q,qstar")
    ap.add_argument(
        "--csv", default=None, help="where to write the table (default OUT/tables/rhat_gap.csv)"
    )
    args = ap.parse_args()
    rhos = tuple(float(r) for r in args.rhos.split(","))
    tables = tuple(t.strip() for t in args.tables.split(","))
    t0 = time.perf_counter()
    rows = rhat_gap_rows(
        args.out, rhos=rhos, seeds=args.seeds, cost_scale=args.cost_scale, tables=tables
    )
    wall = time.perf_counter() - t0
    csv = Path(args.csv) if args.csv else Path(args.out) / "tables" / "rhat_gap.csv"
    with out_lock(args.out):
        write_table(csv, GAP_HEADER, rows)
    scale = rows[0][GAP_HEADER.index("cost_scale")]
    print(
        f"R_hat gap at cost scale {scale:g} ({rows[0][3]} seeds, {wall:.0f} s); wrote {csv}\n\n"
        "| rho | table | test success (%) | learner R_hat | one-step floor (same states) | "
        "picks the cheapest (%) | one-step greedy policy: R_hat | its success (%) | "
        "teacher R_hat | learner R_hat at its training scale |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    for r in rows:
        print(
            f"| {r[0]:g} | {r[1]} | {_cell(r, 'test_success', 100, 1)} | {_cell(r, 'r_hat')} | "
            f"{_cell(r, 'floor')} | {_cell(r, 'picked_cheapest', 100, 1)} | "
            f"{_cell(r, 'greedy_r_hat')} | {_cell(r, 'greedy_success', 100, 1)} | "
            f"{_cell(r, 'teacher_r_hat')} | {_cell(r, 'r_hat_training_scale')} |"
        )


if __name__ == "__main__":
    main()
