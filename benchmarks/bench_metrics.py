"""Trajectory distances (dbnoil.evaluation.metrics): the compiled cdist against the numpy reference.

The problem: ``--pairs`` x ``--pairs`` pairs (default 300 x 300, the size of the
paper's Table II evaluation) of ``--points``-point 2-D trajectories, made as noisy
random walks toward a goal at the origin from starts on a circle of radius 10 (each
step: 3 % of the way to the goal plus Gaussian noise of 0.15), so that the
trajectories converge and overlap near the goal as goal-reaching behaviour does.
For STED the two sets have different lengths (``--points`` and ``--points`` - 20,
both sampled at k * dt), so the default ``unequal="hold"`` rule is exercised.

Times are wall-clock medians over ``--repeats`` runs. JIT compile time is
excluded: every compiled kernel is compiled (or loaded from numba's cache) and run
once on a small problem before timing. The reference is timed on the first
``--reference-rows`` rows of the problem only (all columns) and extrapolated
linearly to the full problem; the two are checked to agree on that subset.

Usage::

    python benchmarks/bench_metrics.py --pairs 300 --points 100 --repeats 5
"""

from __future__ import annotations

import argparse
import os
import platform

import numpy as np
from _timing import timed

from dbnoil.evaluation.metrics import cdist, paired, sspd, sted


def goal_walks(k: int, n: int, seed: int) -> list[np.ndarray]:
    """``k`` noisy random walks of ``n`` points toward the origin, from radius 10."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(k):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        x = np.empty((n, 2))
        x[0] = 10.0 * np.array([np.cos(angle), np.sin(angle)])
        for t in range(1, n):
            x[t] = x[t - 1] - 0.03 * x[t - 1] + rng.normal(scale=0.15, size=2)
        out.append(x)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=300, help="trajectories per side")
    parser.add_argument("--points", type=int, default=100, help="points per trajectory")
    parser.add_argument("--repeats", type=int, default=5, help="runs; the median is shown")
    parser.add_argument(
        "--reference-rows",
        type=int,
        default=3,
        help="rows of the problem the numpy reference is timed on (then extrapolated)",
    )
    parser.add_argument(
        "--n-jobs", type=int, default=None, help="numba threads (default: numba's setting)"
    )
    args = parser.parse_args(argv)
    if args.pairs < 1 or args.points < 22 or args.repeats < 1 or args.reference_rows < 1:
        parser.error("need --pairs >= 1, --points >= 22, --repeats >= 1, --reference-rows >= 1")
    import numba

    rows = min(args.reference_rows, args.pairs)
    A = goal_walks(args.pairs, args.points, seed=1)
    B = goal_walks(args.pairs, args.points, seed=2)
    B_sted = [b[: args.points - 20] for b in B]

    # compile (or load from cache) and warm up every kernel, excluded from the timings
    cdist(A[:2], B[:2], "sspd", n_jobs=args.n_jobs)
    cdist(A[:2], B_sted[:2], "sted", n_jobs=args.n_jobs)
    threads = args.n_jobs if args.n_jobs is not None else numba.get_num_threads()

    results = []
    for metric, Bs in (("sspd", B), ("sted", B_sted)):
        t_fast, fast = timed(
            lambda Bs=Bs, metric=metric: cdist(A, Bs, metric, n_jobs=args.n_jobs), args.repeats
        )
        t_sub, ref = timed(
            lambda Bs=Bs, metric=metric: cdist(A[:rows], Bs, metric, method="reference"),
            max(1, args.repeats // 2),
        )
        fast = np.asarray(fast)
        ref = np.asarray(ref)
        err = float(np.max(np.abs(fast[:rows] - ref) / np.maximum(np.abs(ref), 1e-300)))
        t_ref = t_sub * args.pairs / rows
        results.append((metric, t_fast, t_ref, err, float(fast.mean())))

    # paired distances (A[i] with B[i]): one compiled call against a loop of the
    # one-pair functions, which is what a user would write
    paired_rows = []
    for metric, Bs, one in (("sspd", B, sspd), ("sted", B_sted, sted)):
        paired(A[:2], Bs[:2], metric, n_jobs=args.n_jobs)
        t_one, got = timed(
            lambda Bs=Bs, metric=metric: paired(A, Bs, metric, n_jobs=args.n_jobs), args.repeats
        )
        t_loop, want = timed(
            lambda Bs=Bs, one=one: [one(a, b) for a, b in zip(A, Bs, strict=True)], args.repeats
        )
        same = np.asarray(got).tobytes() == np.asarray(want).tobytes()
        paired_rows.append((metric, t_one, t_loop, same))

    n_pairs = args.pairs * args.pairs
    print(
        f"{args.pairs} x {args.pairs} = {n_pairs} pairs of {args.points}-point 2-D goal-reaching "
        f"random walks (STED: the second set {args.points - 20} points, unequal='hold')"
    )
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
        f"numba {numba.__version__}, {threads} thread(s), "
        f"threading layer {numba.threading_layer()}; median of {args.repeats} runs; "
        "JIT compilation excluded (warm-up call first)"
    )
    print(
        f"reference: numpy, pair by pair, timed on {rows} x {args.pairs} pairs and "
        "extrapolated linearly\n"
    )
    print(
        "| metric | fast cdist (s) | reference cdist (s, extrapolated) | speed-up "
        "| max rel. diff | mean distance |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for metric, t_fast, t_ref, err, mean in results:
        print(
            f"| {metric.upper()} | {t_fast:.3f} | {t_ref:.1f} | {t_ref / t_fast:.0f}x "
            f"| {err:.1e} | {mean:.4f} |"
        )

    print(f"\n{args.pairs} paired distances (A[i], B[i]), median of {args.repeats} runs:\n")
    print("| metric | paired(As, Bs) (ms) | loop of the one-pair function (ms) | speed-up | same bits |")
    print("|---|---:|---:|---:|---|")
    for metric, t_one, t_loop, same in paired_rows:
        print(
            f"| {metric.upper()} | {1e3 * t_one:.2f} | {1e3 * t_loop:.2f} | "
            f"{t_loop / t_one:.1f}x | {same} |"
        )


if __name__ == "__main__":
    main()
