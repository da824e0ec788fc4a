"""The online phase: training speed, Q-table lookups at growing sizes, memory.

1. 4,000 training episodes of the OIL learner with the global policy on the
   default expert (``models/expert_default.npz``), compiled loop (numba), against
   a plain Python loop that calls the expert's public queries each step
   (``tests/test_learner.py``'s reference, timed on a few episodes and
   extrapolated, which the table says).
2. Steps per second of the learning loop with the Q-table prefilled to 100,
   1,000 and 10,000 states, and the cost of one nearest-state lookup through the
   grid index against a linear scan at those sizes.
3. Peak memory: the resident set size of the process after the 4,000 episodes
   and the peak of Python-level allocations during training (tracemalloc).

The process pins itself to one core (``--cores 1``). Medians over ``--repeats``.

    python benchmarks/bench_learner.py
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
from _timing import median_time, pin_cores

REPO = Path(__file__).resolve().parents[1]


def _reference_time(expert, n_episodes: int) -> tuple[float, int]:
    sys.path.insert(0, str(REPO / "tests"))
    from test_learner import reference_episode

    from dbnoil.learner.oil import OILLearner
    from dbnoil.world.arena import sample_starts

    learner = OILLearner(expert, seed=0)
    rng = np.random.default_rng(0)
    states: list = []
    values: list = []
    T = learner.config.world.max_steps
    steps = 0
    t0 = time.perf_counter()
    for ep in range(n_episodes):
        start = sample_starts(1, rng, learner.config.world)[0]
        eps = learner.config.learner.epsilon(ep * 4000 // n_episodes)
        u_eps, rand_act, u_tie = rng.random(T), rng.integers(0, 8, T), rng.random(T)
        actions, _ = reference_episode(learner, start, eps, u_eps, rand_act, u_tie, states, values)
        steps += len(actions)
    return time.perf_counter() - t0, steps


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--episodes", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--reference-episodes", type=int, default=40)
    ap.add_argument("--cores", type=int, default=1, help="pin to this many cores (0: no pinning)")
    args = ap.parse_args()
    pin_cores(args.cores)

    from dbnoil._kernels import episode as K
    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.learner.oil import OILLearner
    from dbnoil.learner.qtable import QTable

    expert = ExpertDBN.load(REPO / "models" / "expert_default.npz")
    OILLearner(expert, seed=0).learn(3)  # compile / load the numba cache

    # 1. training speed
    runs = []

    def train() -> None:
        runs.append(OILLearner(expert, seed=0).learn(args.episodes))

    t_train = median_time(train, args.repeats)
    learner = runs[-1]
    n_steps = int(learner.log["n_actions"].sum())
    t_ref, ref_steps = _reference_time(expert, args.reference_episodes)
    ref_per_step = t_ref / ref_steps
    t_ref_total = ref_per_step * n_steps

    tracemalloc.start()
    OILLearner(expert, seed=0).learn(args.episodes)
    _, peak_py = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB -> MiB on Linux

    print(
        f"Online phase on one core ({os.cpu_count()} on the machine), default expert "
        f"(M = {expert.n_clusters}), global policy, rho = {learner.config.learner.rho}\n"
    )
    print(f"| {'training run':<52} | {'time':>9} | {'steps/s':>11} |")
    print(f"|{'-' * 54}|{'-' * 11}|{'-' * 13}|")
    print(
        f"| {f'OILLearner.learn({args.episodes}) (numba loop), median of {args.repeats}':<52} | "
        f"{t_train:>7.2f} s | {n_steps / t_train:>11,.0f} |"
    )
    print(
        f"| {f'plain Python loop on the queries ({args.reference_episodes} eps, extrapolated)':<52} | "
        f"{t_ref_total:>7.1f} s | {1 / ref_per_step:>11,.0f} |"
    )
    print(
        f"\n{args.episodes} episodes = {n_steps:,} steps; final Q-table {learner.n_states} states; "
        f"speed-up {t_ref_total / t_train:.0f}x; target < 10 s"
    )
    print(
        f"peak RSS {rss:.0f} MiB (whole process, numpy/numba included); "
        f"peak Python allocations during training {peak_py / 2**20:.1f} MiB\n"
    )

    # 2. Q-table size
    print(
        f"| {'Q-table states':>14} | {'rho':>6} | {'learning steps/s':>16} | "
        f"{'grid lookup (us)':>16} | {'linear scan (us)':>16} |"
    )
    print(f"|{'-' * 16}|{'-' * 8}|{'-' * 18}|{'-' * 18}|{'-' * 18}|")
    rng = np.random.default_rng(0)
    L = learner.config.world.arena_half_size
    for n in (100, 1000, 10000):
        side = math.ceil(math.sqrt(n))
        spacing = 2 * L / side
        g = (np.arange(side) + 0.5) * spacing - L
        pts = np.array([(x, y) for x in g for y in g])[:n]
        from dbnoil.config import Config

        cfg = Config().with_updates(learner={"rho": spacing * 0.75})
        lrn = OILLearner(expert, cfg, seed=1)
        lrn.table = QTable.from_arrays(
            cfg.learner.rho, L, 1 / 8, pts, np.full((n, 8), 1 / 8), np.zeros(n, dtype=np.int64)
        )
        lrn.episode = 1000  # epsilon already low
        lrn.learn(5)
        steps0 = int(lrn.log["n_actions"].sum())
        t0 = time.perf_counter()
        lrn.learn(300)
        dt = time.perf_counter() - t0
        steps = int(lrn.log["n_actions"].sum()) - steps0
        tab = lrn.table
        q = np.ascontiguousarray(rng.uniform(-L, L, (2000, 2)))

        view = tab.arrays_view()

        def grid(view=view, q=q) -> None:
            for point in q:
                K.nearest_state(view, point)

        def scan(view=view, q=q) -> None:
            for point in q:
                K.nearest_state_global(view, point)

        grid()
        scan()
        tg = median_time(grid, 3) / len(q) * 1e6
        ts = median_time(scan, 3) / len(q) * 1e6
        print(
            f"| {tab.n_states:>14,} | {cfg.learner.rho:>6.2f} | {steps / dt:>16,.0f} | "
            f"{tg:>16.2f} | {ts:>16.2f} |"
        )
    print("\n(lookup times include the Python call into the compiled function, about 0.3 us)")


if __name__ == "__main__":
    main()
