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

__all__ = [
    "DEEP_BUDGETS",
    "DeepBudget",
    "deep_available",
    "reproduce_deep",
    "reward_form_returns",
    "run_ppo",
]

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


def _walk(env: Any, start: np.ndarray, mode: str, gamma: float) -> tuple[float, str, int]:
    """The discounted return of a scripted walk in ``env`` from ``start``.

    ``"goal"`` takes the action pointing most nearly at the goal; ``"cheapest"`` the
    action of least imitation cost (the wrapper's policy column: eqs. (4), (6), (7)) among
    those that stay in the arena and out of the goal disk, so it never arrives.
    """
    from dbnoil._kernels import episode as K

    base = env.unwrapped
    tables = base.costs.tables()
    actuators, flow = base.actuators, base.current
    dt, d = base.world.dt, base.world.dim
    obs, info = env.reset(seed=0, options={"start": start})
    goal = np.asarray(base.goal, dtype=float)
    total, k, done = 0.0, 0, False
    while not done:
        x = np.asarray(info["position"], dtype=float)
        if mode == "goal":
            aim = (goal - x) / np.linalg.norm(goal - x)
            action = int(np.argmax(actuators @ aim))
        else:
            gs = np.ascontiguousarray(obs, dtype=np.float64)
            m = int(K.nearest_center(tables.centers, gs))
            best, action = np.inf, 0
            for a, u in enumerate(actuators):
                v = np.ascontiguousarray(tables.speeds[m] * u + flow)
                x1 = np.ascontiguousarray(x + dt * v)
                inside = np.all(np.abs(x1 - base.world.arena_center) <= base.world.half_sizes)
                if not inside or np.linalg.norm(x1 - goal) <= base.world.goal_radius:
                    continue
                pc = np.zeros(3)
                K.step_costs(tables, gs, m, v, x1, np.zeros(d), pc)
                if pc[env.cost_column] < best:
                    best, action = pc[env.cost_column], a
        obs, reward, terminated, truncated, info = env.step(action)
        total += gamma**k * float(reward)
        k += 1
        done = terminated or truncated
    return total, info["outcome"], k


def reward_form_returns(
    expert: Any, config: Any, *, gamma: float = 0.99, start: Any = (15.0, 0.0)
) -> dict[str, dict[str, float | str | int]]:
    """What each reward form of :class:`~dbnoil.learner.wrappers.ImitationReward` pays a
    goal-reaching walk and a cheapest-but-never-arriving one (the learner's 8 actions,
    :class:`~dbnoil.learner.environment.LearnerActionsEnv`, R_hat at ``config``'s cost scale).

    Returns ``{f"{form}/{walk}": {"return", "outcome", "steps"}}`` for ``form`` in
    ``"paper"`` (``1 - cost`` per step) and ``"cost"`` (``-cost``, and leaving costs the
    steps left) and ``walk`` in ``"goal"`` (head for the goal) and ``"cheapest"`` (the
    cheapest action that neither arrives nor leaves, until the time limit), discounted by
    ``gamma`` (PPO's default 0.99).
    """
    out: dict[str, dict[str, float | str | int]] = {}
    for form in ("paper", "cost"):
        for walk in ("goal", "cheapest"):
            env = ImitationReward(
                LearnerActionsEnv(expert, config), expert, config=config, form=form
            )
            ret, outcome, steps = _walk(env, np.asarray(start, dtype=float), walk, gamma)
            out[f"{form}/{walk}"] = {"return": ret, "outcome": outcome, "steps": steps}
    return out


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
