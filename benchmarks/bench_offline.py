"""The offline phase: Null Force Filter and the whole fit, against plain alternatives.

* the filter over 100 trajectories of 200 steps: ``NullForceFilter.filter`` (one
  batched call) vs filterpy's ``KalmanFilter`` stepped in a Python loop;
* the whole fit from 100 demonstrations to the vocabulary and transition matrix
  (``fit_vocabulary``: filter, GNG-U, Gaussians, counts) and to the expert DBN
  (``fit_expert``), cold (first call in the process, numba's on-disk cache warm)
  and warm.

Medians over ``--repeats``; run with ``taskset -c 0`` to pin one core.

    python benchmarks/bench_offline.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _timing import median_time, pin_cores


def main() -> None:
    pin_cores(1)  # one core, as the targets are stated
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--n-demos", type=int, default=100)
    args = ap.parse_args()

    import dbnoil
    from dbnoil.expert.filtering import NullForceFilter

    t0 = time.perf_counter()
    demos = dbnoil.simulate_demonstrations(args.n_demos, seed=0)
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    dbnoil.fit_vocabulary(demos, seed=0)
    t_cold = time.perf_counter() - t0
    t_voc = median_time(lambda: dbnoil.fit_vocabulary(demos, seed=0), args.repeats)
    t_exp = median_time(lambda: dbnoil.fit_expert(demos, seed=0), args.repeats)

    rng = np.random.default_rng(0)
    trajs = [np.cumsum(rng.normal(0.5, 0.3, (200, 2)), axis=0) for _ in range(100)]
    nff = NullForceFilter(dim=2, dt=0.5)
    t_nff = median_time(lambda: nff.filter(trajs), args.repeats)

    from filterpy.kalman import KalmanFilter

    def filterpy_loop() -> None:
        for z in trajs:
            kf = KalmanFilter(dim_x=4, dim_z=2)
            kf.F, kf.H, kf.Q, kf.R, kf.P = nff.A, nff.H, nff.Q, nff.R, nff.P0.copy()
            kf.x = np.r_[z[0], 0.0, 0.0]
            for t in range(z.shape[0]):
                if t > 0:
                    kf.predict()
                kf.update(z[t])

    t_fp = median_time(filterpy_loop, max(1, args.repeats // 3))

    n_samples = demos.n_samples
    print(
        f"Offline phase ({args.n_demos} demonstrations, {n_samples} samples; medians of {args.repeats})\n"
    )
    print(f"| {'step':<58} | {'time':>10} | {'target':>8} |")
    print(f"|{'-' * 60}|{'-' * 12}|{'-' * 10}|")
    rows = [
        ("simulate_demonstrations(100)", t_sim, ""),
        ("fit_vocabulary, first call in process (numba cache load)", t_cold, ""),
        ("fit_vocabulary: NFF + GNG-U + Gaussians + transitions", t_voc, "< 2 s"),
        ("fit_expert: the above + CLG dynamics", t_exp, ""),
        ("NullForceFilter.filter, 100 x 200 steps (one batched call)", t_nff, "< 50 ms"),
        ("filterpy KalmanFilter, same data, Python loop", t_fp, ""),
    ]
    for name, t, target in rows:
        shown = f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.2f} s"
        print(f"| {name:<58} | {shown:>10} | {target:>8} |")
    print(f"\nfilter speed-up over the filterpy loop: {t_fp / t_nff:.0f}x")
    print("GNG-U signal throughput: see benchmarks/bench_gng.py")


if __name__ == "__main__":
    main()
