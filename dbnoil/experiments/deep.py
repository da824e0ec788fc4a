"""A deep-RL reference beside the paper's methods: PPO (Stable-Baselines3), optional.

PPO learns on :class:`dbnoil.learner.environment.LearnerActionsEnv` (the learner's own 8 discrete
actions at the expert's cluster speed, observations ``[x, v]``), once with the
environment's task reward (+1 at the goal, -1 outside) and once with the OIL
reward ``1 - R_hat`` (:class:`dbnoil.learner.wrappers.ImitationReward`), then is tested
greedily (``deterministic=True``) from the same test starts as the reproduction's
seed. It is **not** the paper's setting: its policy is a neural network over the
continuous observation, not a probabilistic Q-table over recorded states, and it
learns from environment steps, not episodes, so its budget is its own
(:data:`DEEP_BUDGETS`).

It needs the optional extra: the CPU build of torch, installed first
(``pip install torch==2.13.0`` on this project's machines: a plain ``torch``
requirement pulls several GB of CUDA packages), then ``pip install -e ".[deep]"``
(Stable-Baselines3). Without them :func:`deep_available` says why and
:func:`reproduce_deep` writes that reason instead of results.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil.errors import ConfigError
from dbnoil.evaluation.metrics import sted
from dbnoil.experiments.files import read_profile
from dbnoil.experiments.runs import load_run_context, starts_for
from dbnoil.learner.environment import LearnerActionsEnv
from dbnoil.learner.wrappers import ImitationReward
from dbnoil.world.teacher import teacher_trajectory

__all__ = ["DEEP_BUDGETS", "DeepBudget", "deep_available", "reproduce_deep", "run_ppo"]

REWARDS = ("task", "imitation")


@dataclass(frozen=True)
class DeepBudget:
    """PPO's own budget: environment steps per run, seeds, PPO's rollout length."""

    timesteps: int
    seeds: int
    n_steps: int = 2048
    batch_size: int = 64


#: PPO's budget per reproduction profile (one 20k-step run took 162 s here).
DEEP_BUDGETS = {
    "tiny": DeepBudget(timesteps=256, seeds=1, n_steps=128, batch_size=32),
    "quick": DeepBudget(timesteps=20_000, seeds=2),
    "paper": DeepBudget(timesteps=20_000, seeds=5),
}


def deep_available() -> tuple[bool, str]:
    """Whether Stable-Baselines3 and torch import here, and if not, why."""
    try:
        import torch  # noqa: F401
    except ImportError:
        return False, (
            "torch is not installed (install its CPU build first: pip install torch==2.13.0, "
            "then pip install -e '.[deep]')"
        )
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False, "Stable-Baselines3 is not installed (pip install -e '.[deep]')"
    return True, ""


def run_ppo(
    expert: Any,
    config: Any,
    *,
    reward: str,
    seed: int,
    budget: DeepBudget,
    starts: np.ndarray,
) -> dict[str, Any]:
    """Train PPO with ``reward`` (``"task"`` or ``"imitation"``) and test it greedily from ``starts``."""
    if reward not in REWARDS:
        raise ConfigError(f"reward must be one of {REWARDS}, got {reward!r}")
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    torch.set_num_threads(1)
    env: Any = LearnerActionsEnv(expert, config)
    if reward == "imitation":
        env = ImitationReward(env, expert, policy="global", config=config)
    model = PPO(
        "MlpPolicy",
        env,
        seed=int(seed),
        n_steps=budget.n_steps,
        batch_size=budget.batch_size,
        device="cpu",
        verbose=0,
    )
    # a logger with no output: SB3's default makes an empty /tmp/SB3-<time> folder per run
    model.set_logger(Logger(folder=None, output_formats=[]))
    t0 = time.perf_counter()
    model.learn(total_timesteps=budget.timesteps)
    train_time = time.perf_counter() - t0
    test_env = LearnerActionsEnv(expert, config)
    outcomes, n_actions, steds = [], [], []
    for s in starts:
        obs, info = test_env.reset(seed=int(seed), options={"start": s})
        done = False
        path = [info["position"]]
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = test_env.step(int(action))
            path.append(info["position"])
            done = terminated or truncated
        outcomes.append(info["outcome"])
        n_actions.append(len(path) - 1)
        teacher = teacher_trajectory(s, config, noise=False).true_positions
        steds.append(sted(np.array(path), teacher, dt=config.world.dt))
    o = np.array(outcomes, dtype=object)
    return {
        "reward": reward,
        "seed": int(seed),
        "timesteps": budget.timesteps,
        "train_time_s": train_time,
        "success": float(np.mean(o == "success")),
        "lost": float(np.mean(o == "lost")),
        "outside": float(np.mean(o == "outside")),
        "mean_actions": float(np.mean(n_actions)),
        "sted": float(np.mean(steds)),
    }


def reproduce_deep(out: str | Path, profile: str = "quick") -> Path:
    """PPO on the paper's world of the reproduction in ``out`` (after :func:`dbnoil.reproduce`).

    Writes ``OUT/deep/<reward>_seed<k>.json`` per run (reused on a rerun) and
    ``OUT/deep/summary.json``: the results, or ``{"skipped": reason}`` when the extra
    is missing. Returns the summary's path.
    """
    outp = Path(out)
    d = outp / "deep"
    d.mkdir(parents=True, exist_ok=True)
    ok, why = deep_available()
    if not ok:
        summary: dict[str, Any] = {"skipped": why}
    else:
        if profile not in DEEP_BUDGETS:
            raise ConfigError(f"unknown profile {profile!r}; known: {', '.join(DEEP_BUDGETS)}")
        budget = DEEP_BUDGETS[profile]
        test_starts = int(read_profile(outp / "profile.json")["test_starts"])
        runs = []
        for seed in range(budget.seeds):
            expert, _, cfg = load_run_context(outp, "paper", seed)
            starts = starts_for(seed, cfg, "annulus", test_starts)
            for reward in REWARDS:
                path = d / f"{reward}_seed{seed}.json"
                if path.exists():
                    r = json.loads(path.read_text())
                    if r.get("timesteps") == budget.timesteps:
                        runs.append(r)
                        continue
                r = run_ppo(expert, cfg, reward=reward, seed=seed, budget=budget, starts=starts)
                with atomic_write(path, "w") as fh:
                    fh.write(json.dumps(r, indent=1) + "\n")
                runs.append(r)
        summary = {"budget": budget.__dict__, "runs": runs}
        for reward in REWARDS:
            rs = [r for r in runs if r["reward"] == reward]
            summary[reward] = {
                k: float(np.mean([r[k] for r in rs])) if rs else math.nan
                for k in ("success", "outside", "mean_actions", "sted", "train_time_s")
            }
    path = d / "summary.json"
    with atomic_write(path, "w") as fh:
        fh.write(json.dumps(summary, indent=1) + "\n")
    return path
