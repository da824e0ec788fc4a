"""The expert that keeps learning, measured (issue 20): the teacher-change experiment,
injected abnormalities found and explained, and the update's speed against a refit.

    python benchmarks/bench_online.py [--seeds 5] [--episodes 1500] [--runs 40]

1. ``teacher_change`` (:mod:`dbnoil.experiments.teacher_change`): after every batch of 5
   demonstrations of the swirling teacher, the held-out log-likelihood of its new
   behaviour under the static, the updated and the refitted expert; then the learners
   trained with the static expert and with the one that follows the batches (STED to the
   swirling teacher, success), paired over seeds.
2. Injected abnormalities (:mod:`dbnoil.world.anomalies`): pushes, stops and reversals at a
   known step, found by each score at a threshold calibrated on held-out normal
   demonstrations for 1% false alarms per step: recall, precision, localisation, ROC AUC,
   and how often the avoiding action costs less than the motion taken.
3. One update with one trajectory against a refit on every demonstration (in 1., and on its
   own, interleaved with the refits, for 130 and 330 demonstrations).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import dbnoil
from dbnoil.experiments.teacher_change import run_teacher_change, summarize
from dbnoil.expert.explain import SIGNALS, calibrate, explain
from dbnoil.world.anomalies import ANOMALY_KINDS, anomalous_trajectory
from dbnoil.world.arena import sample_starts


def teacher_change_section(args: argparse.Namespace) -> None:
    t0 = time.perf_counter()
    results = [
        run_teacher_change(s, episodes=args.episodes, forgetting=args.forgetting)
        for s in range(args.seeds)
    ]
    summary = summarize(results)
    print(f"\n## teacher_change ({args.seeds} seeds, forgetting {args.forgetting}, "
          f"{args.episodes} training episodes; {time.perf_counter() - t0:.0f} s)\n")
    print("Held-out log-likelihood of the new behaviour (30 demonstrations of the 60-degree "
          "swirl; the DBN, switching view), mean over seeds after each batch of 5:\n")
    print("| batch | demonstrations | static | updated | refit (all so far) | updated / refit gap |")
    print("|---|---|---|---|---|---|")
    n_b = len(results[0].loglik_static)
    for b in range(n_b):
        st = np.mean([r.loglik_static[b] for r in results])
        up = np.mean([r.loglik_updated[b] for r in results])
        rf = np.mean([r.loglik_refit[b] for r in results])
        gaps = [(r.loglik_updated[b] - r.loglik_refit[b]) / abs(r.loglik_refit[b]) for r in results]
        print(f"| {b + 1} | {5 * (b + 1)} | {st:.0f} | {up:.0f} | {rf:.0f} | "
              f"{100 * np.mean(gaps):+.2f}% (worst {100 * np.min(gaps):+.2f}%) |")
    g, gs = summary["gap_updated_to_refit"], summary["gap_static_to_refit"]
    print(f"\nAfter 30 demonstrations: updated within {100 * np.max(np.abs(g)):.2f}% of the refit "
          f"on every seed (mean {100 * np.mean(g):+.2f}%); static {100 * np.mean(gs):+.2f}% "
          f"(from {100 * np.min(gs):+.2f}% to {100 * np.max(gs):+.2f}%).")
    hs = np.mean([r.hmm_static[-1] for r in results])
    hu = np.mean([r.hmm_updated[-1] for r in results])
    hr = np.mean([r.hmm_refit[-1] for r in results])
    print(f"HMM view: static {hs:.0f}, updated {hu:.0f}, refit {hr:.0f}.")
    print("\nLearners (greedy on the Q-table from 100 new starts, STED to the swirling "
          "teacher's path from the same start):\n")
    print("| | static expert | updated expert |")
    print("|---|---|---|")
    print(f"| STED (mean over seeds) | {np.mean(summary['sted_static']):.3f} | "
          f"{np.mean(summary['sted_updated']):.3f} |")
    print(f"| success | {100 * np.mean(summary['success_static']):.1f}% | "
          f"{100 * np.mean(summary['success_updated']):.1f}% |")
    print("\nPaired over seeds (Wilcoxon signed-rank, two-sided; rank-biserial r):\n")
    print("| comparison | mean difference | p | r |")
    print("|---|---|---|---|")
    for name, t in summary["tests"].items():
        print(f"| {name} | {t['mean_diff']:+.4g} | {t['p_value']:.3g} | {t['rank_biserial']:+.2f} |")
    sp = summary["speedup"]
    print(f"\nOne update with one trajectory: median {1e3 * np.median(summary['update_seconds']):.1f} ms; "
          f"a refit on all 130 demonstrations: median {1e3 * np.median(summary['refit_seconds']):.0f} ms; "
          f"speed-up {np.median(sp):.0f}x (from {np.min(sp):.0f}x to {np.max(sp):.0f}x over seeds).")


def anomaly_section(args: argparse.Namespace) -> None:
    t0 = time.perf_counter()
    expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(100, seed=0), seed=0)
    held = dbnoil.simulate_demonstrations(100, seed=1)
    normal = dbnoil.simulate_demonstrations(100, seed=3)
    rng = np.random.default_rng(7)
    starts = sample_starts(20 * args.runs, rng, dbnoil.Config().world)
    runs, i = [], 0
    for kind in ANOMALY_KINDS:
        for magnitude in ((1.5, 3.0) if kind == "push" else (None,)):
            n = 0
            while n < args.runs:
                s = starts[i]
                i += 1
                kw = {"magnitude": magnitude} if magnitude else {"duration": 2}
                try:
                    r = anomalous_trajectory(s, kind, onset=int(rng.integers(4, 9)),
                                             rng=int(rng.integers(1 << 30)), **kw)
                except dbnoil.ConfigError:  # a run too short for the abnormality
                    continue
                runs.append((f"{kind}" + (f" {magnitude:g}" if magnitude else ""), r))
                n += 1
    print(f"\n## Injected abnormalities ({len(runs)} runs, expert and calibration on 100 "
          f"demonstrations each, 1% false alarms per step; {time.perf_counter() - t0:.0f} s)\n")
    print("| score | threshold | recall | recall by kind | localisation (steps) | precision | "
          "false events per normal run | ROC AUC | avoiding action cheaper |")
    print("|---|---|---|---|---|---|---|---|---|")
    for signal in SIGNALS:
        cal = calibrate(expert, held, false_alarm=0.01, signal=signal)
        found = explain(expert, [r.positions for _, r in runs], calibration=cal)
        normal_found = explain(expert, list(normal.positions), calibration=cal)
        hits, loc, true_events, events, cheaper, n_ev = 0, [], 0, 0, 0, 0
        by_kind: dict[str, list[bool]] = {}
        for (name, r), ex in zip(runs, found, strict=True):
            near = [e for e in ex.events if abs(e.step - r.onset) <= 2]
            span = [e for e in ex.events if r.onset - 2 <= e.step <= r.onset + r.duration + 2]
            events += len(ex.events)
            true_events += len(span)
            by_kind.setdefault(name, []).append(bool(near))
            if near:
                hits += 1
                loc.append(abs(near[0].step - r.onset))
                n_ev += 1
                cheaper += near[0].best_cost < near[0].taken_cost
        normal_scores = np.concatenate([e.scores[1:] for e in normal_found])
        window = [np.nanmax(ex.scores[r.onset : r.onset + r.duration + 1]) for (_, r), ex in
                  zip(runs, found, strict=True)]
        auc = np.mean([(w > normal_scores).mean() + 0.5 * (w == normal_scores).mean() for w in window])
        kinds = ", ".join(f"{k} {np.mean(v):.2f}" for k, v in by_kind.items())
        false_events = sum(len(e.events) for e in normal_found) / len(normal_found)
        print(f"| {signal} | {cal.threshold:.3g} | {hits / len(runs):.3f} | {kinds} | "
              f"mean {np.mean(loc):.2f}, max {np.max(loc)} | {true_events / max(events, 1):.3f} | "
              f"{false_events:.2f} | {auc:.3f} | {cheaper}/{n_ev} ({100 * cheaper / max(n_ev, 1):.0f}%) |")
    print("\nrecall: runs with an event within 2 steps of the onset; precision: events within "
          "[onset - 2, onset + duration + 2] over all events of the abnormal runs; ROC AUC: the "
          "largest score over the abnormal steps against every step of 100 normal runs.")


def speed_section(args: argparse.Namespace) -> None:
    """One update with one new trajectory against a refit on all the data, interleaved
    (each repetition times both, so that both meet the same load), wall and CPU time."""
    from dbnoil.experiments.teacher_change import joined

    cfg = dbnoil.Config()
    swirl = cfg.with_updates(teacher={"swirl": 60.0})
    print("\n## Update against refit (interleaved, medians of 11; wall clock and process CPU time)\n")
    print("| demonstrations refitted | update (ms, wall / CPU) | refit (ms, wall / CPU) "
          "| speed-up (wall / CPU) |")
    print("|---|---|---|---|")
    for n_old in (100, 300):
        old = dbnoil.simulate_demonstrations(n_old, seed=101, config=cfg)
        new = [dbnoil.simulate_demonstrations(5, seed=110 + b, config=swirl) for b in range(6)]
        expert = dbnoil.fit_expert(old, seed=0)
        for b, batch in enumerate(new):
            expert = expert.update(batch, forgetting=args.forgetting, seed=b)
        everything = joined([old, *new])
        one = new[-1][:1]
        wall_u, cpu_u, wall_f, cpu_f = [], [], [], []
        for _ in range(11):
            t, c = time.perf_counter(), time.process_time()
            expert.update(one, forgetting=args.forgetting, seed=0)
            wall_u.append(time.perf_counter() - t)
            cpu_u.append(time.process_time() - c)
            t, c = time.perf_counter(), time.process_time()
            dbnoil.fit_expert(everything, seed=0)
            wall_f.append(time.perf_counter() - t)
            cpu_f.append(time.process_time() - c)
        wu, cu, wf, cf = (1e3 * float(np.median(v)) for v in (wall_u, cpu_u, wall_f, cpu_f))
        print(f"| {len(everything)} | {wu:.1f} / {cu:.1f} | {wf:.0f} / {cf:.0f} | "
              f"{wf / wu:.0f}x / {cf / cu:.0f}x |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--episodes", type=int, default=1500)
    p.add_argument("--forgetting", type=float, default=0.1)
    p.add_argument("--runs", type=int, default=40, help="injected runs per kind (and magnitude)")
    p.add_argument("--only", choices=("teacher_change", "anomalies", "speed"), default=None)
    args = p.parse_args()
    if args.only in (None, "teacher_change"):
        teacher_change_section(args)
    if args.only in (None, "anomalies"):
        anomaly_section(args)
    if args.only in (None, "speed"):
        speed_section(args)


if __name__ == "__main__":
    main()
