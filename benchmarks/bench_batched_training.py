"""Training several episodes per compiled call against one call per episode.

``OILLearner.learn`` without callbacks runs ``OILLearner.TRAINING_BATCH`` episodes per
call of the compiled loop (``dbnoil/_kernels/batch.py``); with a callback (or a
checkpoint, or a progress bar) it runs one episode per call, as every version before
it did. Both give the same bits (``tests/learner/test_episode.py``); this prints how
long each takes to train the reproduction's budgets (1,500 episodes, the quick profile;
4,000, the paper's) on the default expert, per method's reward, as wall time and CPU
time (medians over ``--repeats``, the ratio per-episode / batched), with the load
average beside it (the machine may be shared).

    python benchmarks/bench_batched_training.py [--episodes 1500 4000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import pin_cores

from dbnoil.baselines.methods import oil_q_reward, q_learning_reward
from dbnoil.config import Config
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.oil import OILLearner

REPO = Path(__file__).resolve().parents[1]


def _noop(learner: OILLearner, row: dict) -> None:
    """A callback that looks at nothing: it makes ``learn`` take one episode per call."""


def _time(
    expert: ExpertDBN, cfg: Config, reward, episodes: int, batched: bool
) -> tuple[float, float]:
    lrn = OILLearner(expert, cfg, seed=0, reward=reward)
    w0, c0 = time.perf_counter(), time.process_time()
    lrn.learn(episodes, callback=None if batched else _noop)
    return time.perf_counter() - w0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, nargs="+", default=[1500, 4000])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    pin_cores(1)
    expert = ExpertDBN.load(REPO / "models" / "expert_default.npz")
    rewards = {"OIL": None, "OIL-Q": oil_q_reward(), "Q-learning": q_learning_reward()}
    print(f"load average before: {os.getloadavg()[0]:.2f} (1 min), pinned to one core")
    for reward in rewards.values():  # compile (or load from the cache) both paths
        for batched in (False, True):
            _time(expert, Config(), reward, 70, batched)
    head = (
        f"{'reward':<11} {'episodes':>8} {'per-episode wall s':>19} {'batched wall s':>15} "
        f"{'ratio':>6} {'per-episode CPU s':>18} {'batched CPU s':>14} {'ratio':>6}"
    )
    print(head)
    print("-" * len(head))
    for episodes in args.episodes:
        cfg = Config().with_updates(
            learner={"epsilon_decay_episodes": max(1, episodes // 2)}  # as the reproduction does
        )
        for name, reward in rewards.items():
            one, many = [], []
            for _ in range(args.repeats):  # interleaved, so that a load change hits both
                one.append(_time(expert, cfg, reward, episodes, batched=False))
                many.append(_time(expert, cfg, reward, episodes, batched=True))
            w1 = statistics.median(t[0] for t in one)
            wb = statistics.median(t[0] for t in many)
            c1 = statistics.median(t[1] for t in one)
            cb = statistics.median(t[1] for t in many)
            print(
                f"{name:<11} {episodes:>8} {w1:>19.3f} {wb:>15.3f} {w1 / wb:>6.2f} "
                f"{c1:>18.3f} {cb:>14.3f} {c1 / cb:>6.2f}"
            )
    print(f"load average after: {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()
