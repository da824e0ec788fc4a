"""PPO's learning curve on the reproduction's world, to choose ``DEEP_BUDGETS``' timesteps.

    python benchmarks/bench_ppo_curve.py --out OUT [--seeds 1] [--timesteps 20480]
        [--every 4096] [--n-jobs 2]

``OUT`` is a finished reproduction (``dbnoil reproduce --out OUT``). Every reward of
:data:`dbnoil.experiments.deep.REWARDS` at every discount of
:data:`~dbnoil.experiments.deep.GAMMAS`, on seeds ``0 .. seeds-1`` of the paper's world,
R_hat at OIL's tuned cost scale (``tuning/chosen.json``), is trained for ``--timesteps``
steps and tested greedily from the seed's test starts after every ``--every`` steps
(:func:`dbnoil.experiments.deep.run_ppo`: the checkpoints do not change the training).
Prints test success, STED and R_hat per checkpoint (means over seeds) and the wall time.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from dbnoil.experiments.deep import GAMMAS, REWARDS, DeepBudget, chosen_cost_scale, run_ppo
from dbnoil.experiments.files import read_profile
from dbnoil.experiments.runs import load_run_context, starts_for


def one(out: str, reward: str, gamma: float, seed: int, budget: DeepBudget, scale: float) -> dict:
    expert, _, cfg = load_run_context(out, "paper", seed)
    n = int(read_profile(Path(out) / "profile.json")["test_starts"])
    starts = starts_for(seed, cfg, "annulus", n)
    return run_ppo(
        expert, cfg, reward=reward, seed=seed, budget=budget, starts=starts, gamma=gamma,
        cost_scale=scale,
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--timesteps", type=int, default=20_480)
    ap.add_argument("--every", type=int, default=4_096)
    ap.add_argument("--n-jobs", type=int, default=2)
    args = ap.parse_args()
    scale = chosen_cost_scale(args.out)
    budget = DeepBudget(
        timesteps=args.timesteps,
        seeds=args.seeds,
        curve=tuple(range(args.every, args.timesteps, args.every)),
    )
    jobs = [(w, g, s) for s in range(args.seeds) for g in GAMMAS for w in REWARDS]
    t0 = time.perf_counter()
    runs = Parallel(n_jobs=args.n_jobs)(
        delayed(one)(args.out, w, g, s, budget, scale) for w, g, s in jobs
    )
    wall = time.perf_counter() - t0
    print(
        f"PPO learning curve: {args.seeds} seed(s), cost scale {scale:g}, "
        f"{len(runs)} runs in {wall:.0f} s wall ({args.n_jobs} processes); "
        f"training time per run: median {np.median([r['train_time_s'] for r in runs]):.0f} s"
    )
    steps = [p["timesteps"] for p in runs[0]["curve"]]
    for key, fmt in (("success", "{:.1f}"), ("sted", "{:.3f}"), ("r_hat", "{:.3f}")):
        print(f"\n| {key} | " + " | ".join(f"{n:,}" for n in steps) + " |")
        print("|---|" + "---|" * len(steps))
        for g in GAMMAS:
            for w in REWARDS:
                rs = [r for r in runs if r["reward"] == w and r["gamma"] == g]
                vals = [
                    np.mean([r["curve"][i][key] for r in rs]) * (100 if key == "success" else 1)
                    for i in range(len(steps))
                ]
                cells = " | ".join(fmt.format(v) for v in vals)
                print(f"| {w}, gamma {g:g} | {cells} |")


if __name__ == "__main__":
    main()
