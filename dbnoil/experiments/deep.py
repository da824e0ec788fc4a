"""A deep-RL reference beside the paper's methods: PPO (Stable-Baselines3), optional.

PPO learns on :class:`dbnoil.learner.environment.LearnerActionsEnv` (the learner's own 8
discrete actions at the expert's cluster speed, observations ``[x, v]``) with one of three
rewards (:data:`REWARDS`):

* ``"task"``: the environment's own reward (+1 at the goal, -1 outside), the reference that
  uses no demonstration;
* ``"paper"``: :class:`dbnoil.learner.wrappers.ImitationReward` with ``form="paper"``,
  ``1 - R_hat`` per step (the reward of eq. (11)): every step pays, and arriving ends the
  payments;
* ``"cost"``: ``ImitationReward(form="cost")``, ``-R_hat`` per step and, on leaving the
  arena, the largest cost for every step left, so that arriving pays most.

``R_hat`` (eq. (7)) is charged at OIL's tuned cost scale (``tuning/chosen.json`` of the
reproduction), every run is made at each discount of :data:`GAMMAS` and for each seed, and
the trained policy is tested greedily (``deterministic=True``) from the reproduction's
test starts of that seed: success, STED to the teacher, the discounted return of the reward
it learned from, and ``R_hat`` along its paths. It is **not** the paper's setting: its
policy is a neural network over the continuous observation, not a probabilistic Q-table over
recorded states, and it learns from environment steps, not episodes, so its budget is its
own (:data:`DEEP_BUDGETS`), chosen from a measured learning curve
(``benchmarks/bench_ppo_curve.py``).

A reproduction's PPO runs are resumable per run: each writes ``OUT/deep/runs/<key>.json``
atomically, with the full specification of the run; a rerun reuses every file whose
specification matches and trains only the rest (a killed run starts again from its
beginning). ``OUT/deep/summary.json`` (atomic too) aggregates them over the seeds, with
95% Student-t intervals.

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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import gymnasium
import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil._core.safe_reading import read_json_file
from dbnoil.config import Config
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.evaluation.metrics import paired
from dbnoil.experiments.files import read_profile
from dbnoil.experiments.results import TuningChoice
from dbnoil.experiments.runs import load_run_context, mean_ci, starts_for
from dbnoil.learner.environment import LearnerActionsEnv
from dbnoil.learner.wrappers import ImitationReward
from dbnoil.world.teacher import teacher_paths

__all__ = [
    "DEEP_BUDGETS",
    "GAMMAS",
    "REWARDS",
    "WALKS",
    "DeepBudget",
    "PPOSpec",
    "Walk",
    "chosen_cost_scale",
    "chosen_oil",
    "deep_available",
    "deep_report_lines",
    "reproduce_deep",
    "reward_form_returns",
    "run_ppo",
    "scripted_walk",
]

#: PPO's rewards: the task's, and the two forms of :class:`ImitationReward`.
Reward = Literal["task", "paper", "cost"]
REWARDS: tuple[str, ...] = ("task", "paper", "cost")
#: The discounts every reward is trained with (PPO's default 0.99, and 0.9).
GAMMAS: tuple[float, ...] = (0.9, 0.99)
#: What a run's greedy test reports per checkpoint (means over the test starts).
TEST_KEYS = ("success", "lost", "outside", "mean_actions", "sted", "return", "r_hat")


@dataclass(frozen=True)
class DeepBudget:
    """PPO's own budget.

    Attributes
    ----------
    timesteps:
        Environment steps per run.
    seeds:
        Seeds ``0 .. seeds-1`` (each with that seed's expert and test starts).
    n_steps, batch_size:
        PPO's rollout length and minibatch size.
    gammas:
        The discounts every reward is trained with.
    curve:
        Step counts below ``timesteps`` after which the policy is also tested (the
        learning curve; multiples of ``n_steps`` keep the training the same).
    """

    timesteps: int
    seeds: int
    n_steps: int = 2048
    batch_size: int = 64
    gammas: tuple[float, ...] = GAMMAS
    curve: tuple[int, ...] = ()


#: PPO's budget per reproduction profile: 16,384 steps (8 rollouts of 2,048), tested after
#: 4,096, 8,192 and 12,288 too. Chosen from the learning curve of
#: ``benchmarks/bench_ppo_curve.py`` (README): every reward and discount has reached its
#: success plateau by 16,384 steps, and the paper form at gamma 0.99 has turned from heading
#: for the goal to wandering (100% success at 12,288 steps, 2% at 16,384); STED still falls
#: slowly at gamma 0.99. One run trained in about 190 s of a shared core here.
DEEP_BUDGETS = {
    "tiny": DeepBudget(timesteps=256, seeds=1, n_steps=128, batch_size=32, curve=(128,)),
    "quick": DeepBudget(timesteps=16_384, seeds=5, curve=(4_096, 8_192, 12_288)),
    "paper": DeepBudget(timesteps=16_384, seeds=5, curve=(4_096, 8_192, 12_288)),
}


@dataclass(frozen=True)
class PPOSpec:
    """One PPO run of a reproduction: what :func:`run_ppo` trains and tests."""

    reward: str
    gamma: float
    seed: int
    cost_scale: float
    timesteps: int
    n_steps: int
    batch_size: int
    test_starts: int
    curve: tuple[int, ...] = field(default=())

    @property
    def key(self) -> str:
        """The run's file name stem, ``<reward>_gamma<g>_seed<k>``."""
        return f"{self.reward}_gamma{self.gamma:g}_seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        """The JSON layout of the specification (``curve`` as a list)."""
        d = asdict(self)
        d["curve"] = list(self.curve)
        return d


def _check_reward(reward: str) -> None:
    if reward not in REWARDS:
        raise ConfigError(f"reward must be one of {list(REWARDS)}, got {reward!r}")


def _check_gamma(gamma: float) -> float:
    g = float(gamma)
    if not (math.isfinite(g) and 0.0 < g < 1.0):
        raise ConfigError(f"gamma must be in (0, 1), got {gamma!r}")
    return g


def ppo_environment(expert: Any, config: Config, reward: str) -> Any:
    """The learner's 8-action environment with ``reward``; an imitation reward's ``R_hat``
    (eq. (7)) at ``config.learner.cost_scale``. Every environment is an
    :class:`ImitationReward`, so that ``info["r_hat"]`` is there; with ``"task"`` the
    agent is paid ``info["task_reward"]``."""
    _check_reward(reward)
    env = LearnerActionsEnv(expert, config)
    wrapped = ImitationReward(
        env, expert, policy="global", config=config, form="paper" if reward == "task" else reward
    )
    return _TaskReward(wrapped) if reward == "task" else wrapped


class _TaskReward(gymnasium.Wrapper):
    """Pays the wrapped environment's own reward (``info["task_reward"]``) again."""

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, float(info["task_reward"]), terminated, truncated, info


def _greedy_test(
    model: Any,
    envs: list[Any],
    starts: np.ndarray,
    config: Config,
    gamma: float,
    seed: int,
    ref: list,
) -> dict[str, float]:
    """PPO's deterministic policy from every start (one environment per start, stepped in
    lockstep, one batched ``predict`` per step): outcome rates, actions, STED against the
    teacher's noise-free paths ``ref``, the discounted return of the environments' reward and
    ``R_hat`` (each episode's mean per step, averaged over the episodes)."""
    n = len(starts)
    obs = np.zeros((n, envs[0].observation_space.shape[0]), dtype=np.float32)
    paths: list[list[np.ndarray]] = []
    for i, (env, s) in enumerate(zip(envs, starts, strict=True)):
        obs[i], info = env.reset(seed=int(seed), options={"start": s})
        paths.append([np.asarray(info["position"], dtype=float)])
    running = np.ones(n, dtype=bool)
    returns, costs = np.zeros(n), [[] for _ in range(n)]
    outcomes: list[str] = [""] * n
    k = 0
    while running.any():
        idx = np.flatnonzero(running)
        actions, _ = model.predict(obs[idx], deterministic=True)
        for i, a in zip(idx, np.atleast_1d(actions), strict=True):
            o, reward, terminated, truncated, info = envs[i].step(int(a))
            obs[i] = o
            paths[i].append(np.asarray(info["position"], dtype=float))
            costs[i].append(float(info["r_hat"]))
            returns[i] += gamma**k * float(reward)
            if terminated or truncated:
                running[i] = False
                outcomes[i] = info["outcome"]
        k += 1
    out = np.array(outcomes, dtype=object)
    two = [t if len(t) >= 2 else np.repeat(t, 2, axis=0) for t in ref]
    steds = paired([np.array(p) for p in paths], two, "sted", dt=config.world.dt)
    return {
        "success": float(np.mean(out == "success")),
        "lost": float(np.mean(out == "lost")),
        "outside": float(np.mean(out == "outside")),
        "mean_actions": float(np.mean([len(p) - 1 for p in paths])),
        "sted": float(np.mean(steds)),
        "return": float(np.mean(returns)),
        "r_hat": float(np.mean([np.mean(c) for c in costs])),
    }


def run_ppo(
    expert: Any,
    config: Config,
    *,
    reward: str,
    seed: int,
    budget: DeepBudget,
    starts: np.ndarray,
    gamma: float = 0.99,
    cost_scale: float | None = None,
) -> dict[str, Any]:
    """Train PPO with ``reward`` and discount ``gamma``; test it greedily from ``starts``.

    Parameters
    ----------
    expert, config:
        The expert DBN and the world's configuration (the learner's actions and costs).
    reward:
        ``"task"``, ``"paper"`` (``1 - R_hat``) or ``"cost"`` (``-R_hat``, exit penalty).
    seed:
        PPO's seed (and the test resets').
    budget:
        Steps, rollout, minibatch and the learning curve's checkpoints.
    starts:
        ``(n, d)`` test starts.
    gamma:
        PPO's discount, also the discount of the reported test return.
    cost_scale:
        ``learner.cost_scale`` of ``R_hat`` (``None``: ``config``'s).

    Returns
    -------
    dict
        ``reward``, ``gamma``, ``seed``, ``cost_scale``, ``timesteps``, ``train_time_s``, the
        final test (:data:`TEST_KEYS`) and ``curve``: ``[{"timesteps": n, **test}]`` at every
        checkpoint and at the end.

    Raises
    ------
    ConfigError
        An unknown reward, or a discount outside ``(0, 1)``.
    """
    _check_reward(reward)
    g = _check_gamma(gamma)
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    cfg = (
        config
        if cost_scale is None
        else config.with_updates(learner={"cost_scale": float(cost_scale)})
    )
    torch.set_num_threads(1)
    env = ppo_environment(expert, cfg, reward)
    model = PPO(
        "MlpPolicy",
        env,
        gamma=g,
        seed=int(seed),
        n_steps=budget.n_steps,
        batch_size=budget.batch_size,
        device="cpu",
        verbose=0,
    )
    # a logger with no output: SB3's default makes an empty /tmp/SB3-<time> folder per run
    model.set_logger(Logger(folder=None, output_formats=[]))
    test_envs = [ppo_environment(expert, cfg, reward) for _ in range(len(starts))]
    ref = teacher_paths(starts, cfg)
    stops = [*sorted(c for c in set(budget.curve) if 0 < c < budget.timesteps), budget.timesteps]
    curve, train_time = [], 0.0
    for stop in stops:
        t0 = time.perf_counter()
        # resumes the same rollout (SB3 resets nothing when reset_num_timesteps is False)
        model.learn(total_timesteps=stop - model.num_timesteps, reset_num_timesteps=False)
        train_time += time.perf_counter() - t0
        curve.append(
            {
                "timesteps": int(model.num_timesteps),
                **_greedy_test(model, test_envs, starts, cfg, g, seed, ref),
            }
        )
    return {
        "reward": reward,
        "gamma": g,
        "seed": int(seed),
        "cost_scale": float(cfg.learner.cost_scale),
        "timesteps": budget.timesteps,
        "train_time_s": train_time,
        **{k: curve[-1][k] for k in TEST_KEYS},
        "curve": curve,
    }


class Walk(NamedTuple):
    """A scripted walk (:func:`scripted_walk`): its discounted return, how it ended, and
    per step the reward paid and ``R_hat`` (eq. (7)); ``positions`` ``(steps + 1, d)``."""

    ret: float
    outcome: str
    steps: int
    positions: np.ndarray
    rewards: np.ndarray
    r_hat: np.ndarray


#: The scripted walks: head for the goal, take the cheapest action that neither arrives nor
#: leaves, head straight away from the goal (until it leaves the arena).
WalkMode = Literal["goal", "cheapest", "away"]
WALKS: tuple[str, ...] = ("goal", "cheapest", "away")


def scripted_walk(env: Any, start: Any, mode: str, gamma: float) -> Walk:
    """Walk ``env`` (an :class:`ImitationReward` around a ``LearnerActionsEnv``) from ``start``.

    ``"goal"`` takes the action pointing most nearly at the goal; ``"cheapest"`` the
    action of least imitation cost (the wrapper's policy column: eqs. (4), (6), (7)) among
    those that stay in the arena and out of the goal disk, so it never arrives; ``"away"``
    the action pointing most nearly away from the goal. The return is discounted by
    ``gamma``: ``sum_k gamma^k r_k``.
    """
    from dbnoil._kernels import episode as K

    if mode not in WALKS:
        raise ConfigError(f"mode must be one of {list(WALKS)}, got {mode!r}")
    base = env.unwrapped
    tables = base.costs.tables()
    actuators, flow = base.actuators, base.current
    dt, d = base.world.dt, base.world.dim
    obs, info = env.reset(seed=0, options={"start": np.asarray(start, dtype=float)})
    goal = np.asarray(base.goal, dtype=float)
    positions = [np.asarray(info["position"], dtype=float)]
    rewards, costs, total, k, done = [], [], 0.0, 0, False
    while not done:
        x = np.asarray(info["position"], dtype=float)
        if mode in ("goal", "away"):
            aim = (goal - x) / np.linalg.norm(goal - x)
            action = int(np.argmax(actuators @ (aim if mode == "goal" else -aim)))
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
        positions.append(np.asarray(info["position"], dtype=float))
        rewards.append(float(reward))
        costs.append(float(info["r_hat"]))
        total += gamma**k * float(reward)
        k += 1
        done = terminated or truncated
    return Walk(total, info["outcome"], k, np.array(positions), np.array(rewards), np.array(costs))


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
    ``gamma`` (PPO's default 0.99): :func:`scripted_walk`.
    """
    out: dict[str, dict[str, float | str | int]] = {}
    for form in ("paper", "cost"):
        for walk in ("goal", "cheapest"):
            env = ImitationReward(
                LearnerActionsEnv(expert, config), expert, config=config, form=form
            )
            w = scripted_walk(env, start, walk, gamma)
            out[f"{form}/{walk}"] = {"return": w.ret, "outcome": w.outcome, "steps": w.steps}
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


def chosen_oil(out: str | Path, scenario: str = "paper") -> TuningChoice:
    """OIL's tuning choice in the reproduction ``out`` (``tuning/chosen.json``).

    Reads one choice per method (``{"OIL": {...}}``) or one per scenario
    (``{"paper": {"OIL": {...}}}``, then ``scenario``'s).

    Raises
    ------
    DataFormatError
        The file is missing or malformed, or holds no choice for OIL with a cost scale.
    """
    path = Path(out) / "tuning" / "chosen.json"
    data = read_json_file(path, DataFormatError, expect=dict)
    entry = data.get("OIL")
    if entry is None and isinstance(data.get(scenario), dict):
        entry = data[scenario].get("OIL")
    if entry is None:
        raise DataFormatError(f"{path}: no tuning choice for OIL")
    choice = TuningChoice.from_dict(entry, str(path))
    if choice.hyper.cost_scale is None:
        raise DataFormatError(f"{path}: OIL's tuning choice has no cost_scale")
    return choice


def chosen_cost_scale(out: str | Path, scenario: str = "paper") -> float:
    """OIL's tuned cost scale in the reproduction ``out`` (:func:`chosen_oil`)."""
    return float(chosen_oil(out, scenario).hyper.cost_scale)  # type: ignore[arg-type]


def _plan(budget: DeepBudget, cost_scale: float, test_starts: int) -> list[PPOSpec]:
    return [
        PPOSpec(
            reward,
            float(g),
            seed,
            float(cost_scale),
            budget.timesteps,
            budget.n_steps,
            budget.batch_size,
            int(test_starts),
            tuple(budget.curve),
        )
        for seed in range(budget.seeds)
        for g in budget.gammas
        for reward in REWARDS
    ]


def _read_done(path: Path, spec: PPOSpec) -> dict[str, Any] | None:
    """A finished run's result if ``path`` holds one of exactly ``spec`` (else None: rerun)."""
    if not path.is_file():
        return None
    try:
        r = read_json_file(path, DataFormatError, expect=dict)
    except DataFormatError:
        return None
    if r.get("spec") != spec.to_dict() or not all(k in r for k in (*TEST_KEYS, "curve")):
        return None
    return r


#: The range of each reported value (rates in [0, 1], returns of either sign).
_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "success": (0.0, 1.0),
    "lost": (0.0, 1.0),
    "outside": (0.0, 1.0),
    "return": (None, None),
}


def _aggregate(runs: list[dict[str, Any]], key: str) -> list[float]:
    return list(mean_ci([r[key] for r in runs], bounds=_BOUNDS.get(key, (0.0, None))))


def _summary_rows(runs: list[dict[str, Any]], budget: DeepBudget) -> list[dict[str, Any]]:
    """Per reward and discount: the mean and 95% interval over seeds of every test value,
    at the end and at each checkpoint of the curve."""
    rows = []
    for g in budget.gammas:
        for reward in REWARDS:
            rs = [r for r in runs if r["reward"] == reward and r["gamma"] == float(g)]
            if not rs:
                continue
            row: dict[str, Any] = {"reward": reward, "gamma": float(g), "n_seeds": len(rs)}
            for k in (*TEST_KEYS, "train_time_s"):
                row[k] = _aggregate(rs, k)
            row["curve"] = [
                {
                    "timesteps": point["timesteps"],
                    **{k: _aggregate([r["curve"][i] for r in rs], k) for k in ("success", "sted")},
                }
                for i, point in enumerate(rs[0]["curve"])
            ]
            rows.append(row)
    return rows


def _run_path(out: Path, spec: PPOSpec) -> Path:
    return out / "deep" / "runs" / f"{spec.key}.json"


def _train_one(out: str, spec: PPOSpec) -> None:
    """Train and test the run ``spec`` of the reproduction ``out``; write its file atomically."""
    outp = Path(out)
    expert, _, cfg = load_run_context(outp, "paper", spec.seed)
    starts = starts_for(spec.seed, cfg, "annulus", spec.test_starts)
    budget = DeepBudget(spec.timesteps, 1, spec.n_steps, spec.batch_size, curve=spec.curve)
    r = run_ppo(
        expert, cfg, reward=spec.reward, seed=spec.seed, budget=budget, starts=starts,
        gamma=spec.gamma, cost_scale=spec.cost_scale,
    )  # fmt: skip
    r["spec"] = spec.to_dict()
    with atomic_write(_run_path(outp, spec), "w") as fh:
        fh.write(json.dumps(r, indent=1) + "\n")


def reproduce_deep(out: str | Path, profile: str = "quick", *, n_jobs: int = 1) -> Path:
    """PPO on the paper's world of the reproduction in ``out`` (after :func:`dbnoil.reproduce`).

    Every reward of :data:`REWARDS` at every discount of the profile's budget on every seed,
    at OIL's tuned cost scale (:func:`chosen_cost_scale`), tested from the reproduction's
    test starts of the seed. Writes ``OUT/deep/runs/<key>.json`` per run (reused on a rerun
    when its specification matches) and ``OUT/deep/summary.json``: the budget, the cost
    scale, the runs, ``rows`` (:func:`_summary_rows`: mean and 95% interval over the seeds
    per reward and discount), what each reward form pays a goal-reaching and a wandering
    walk at each discount (:func:`reward_form_returns`), and the wall time; or
    ``{"skipped": reason}`` when the extra is missing. Returns the summary's path.
    ``n_jobs`` runs train side by side in local processes (joblib; each on one thread).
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
        t_start = time.perf_counter()
        test_starts = int(read_profile(outp / "profile.json")["test_starts"])
        scale = chosen_cost_scale(outp)
        (d / "runs").mkdir(exist_ok=True)
        plan = _plan(budget, scale, test_starts)
        todo = [spec for spec in plan if _read_done(_run_path(outp, spec), spec) is None]
        if n_jobs == 1 or len(todo) <= 1:
            for spec in todo:
                _train_one(str(outp), spec)
        else:
            from joblib import Parallel, delayed

            Parallel(n_jobs=n_jobs)(delayed(_train_one)(str(outp), spec) for spec in todo)
        runs = []
        for spec in plan:
            r = _read_done(_run_path(outp, spec), spec)
            if r is None:
                raise DataFormatError(f"{_run_path(outp, spec)}: the run did not write its result")
            runs.append(r)
        trained = len(todo)
        expert, _, cfg = load_run_context(outp, "paper", 0)
        cfg = cfg.with_updates(learner={"cost_scale": scale})
        walks = {f"{g:g}": reward_form_returns(expert, cfg, gamma=float(g)) for g in budget.gammas}
        summary = {
            "budget": {
                **asdict(budget),
                "gammas": list(budget.gammas),
                "curve": list(budget.curve),
            },
            "cost_scale": scale,
            "test_starts": test_starts,
            "rows": _summary_rows(runs, budget),
            "walks": walks,
            "trained_now": trained,
            "wall_time_s": time.perf_counter() - t_start,
            "runs": runs,
        }
    path = d / "summary.json"
    with atomic_write(path, "w") as fh:
        fh.write(json.dumps(summary, indent=1) + "\n")
    return path


_REWARD_LABEL = {
    "task": "task (+1 goal, -1 outside)",
    "paper": '`form="paper"`: 1 - R_hat',
    "cost": '`form="cost"`: -R_hat, exit penalty',
}


def _ci(v: list[float], scale: float = 1.0, digits: int = 1) -> str:
    m, lo, hi = (scale * x for x in v)
    if not math.isfinite(m):
        return "n/a"
    if lo == hi:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ({lo:.{digits}f} to {hi:.{digits}f})"


def deep_report_lines(summary: dict[str, Any]) -> list[str]:
    """The PPO table of the report from ``summary.json``'s content (:func:`reproduce_deep`)."""
    if "skipped" in summary:
        return [f"Asked for with `--deep` but skipped: {summary['skipped']}."]
    b = summary["budget"]
    lines = [
        "PPO (Stable-Baselines3, `dbnoil/experiments/deep.py`) is **not one of the paper's "
        "methods and not in any claim**: it acts with the same 8 discrete actions at the "
        "expert's cluster speed (`LearnerActionsEnv`), but through a neural policy on the "
        "continuous observation [x, v] rather than a probabilistic Q-table over recorded "
        f"states, and it learns from environment steps with its own budget: {b['timesteps']:,} "
        f"steps per run, {b['seeds']} seed(s), each reward at gamma "
        f"{' and '.join(f'{g:g}' for g in b['gammas'])}, R_hat at OIL's tuned cost scale "
        f"{summary['cost_scale']:g}; tested greedily from the reproduction's test starts of the "
        "same seeds (mean over seeds, 95% interval). Its time is not counted in the profile's.",
        "",
        "| PPO reward | gamma | seeds | test success (%) | outside (%) | STED | test return "
        "| R_hat per step | training time (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        lines.append(
            f"| {_REWARD_LABEL.get(row['reward'], row['reward'])} | {row['gamma']:g} | "
            f"{row['n_seeds']} | {_ci(row['success'], 100)} | {_ci(row['outside'], 100)} | "
            f"{_ci(row['sted'], digits=3)} | {_ci(row['return'], digits=2)} | "
            f"{_ci(row['r_hat'], digits=3)} | {_ci(row['train_time_s'])} |"
        )
    walks = summary.get("walks", {})
    if walks:
        lines += [
            "",
            "What each reward pays two scripted walks from (15, 0) (`reward_form_returns`: head "
            "for the goal; the cheapest action that neither arrives nor leaves, until the time "
            "limit), discounted:",
            "",
            "| gamma | paper form: goal | paper form: wander | cost form: goal | cost form: wander |",
            "|---|---|---|---|---|",
        ]
        for g, w in walks.items():
            lines.append(
                f"| {g} | {w['paper/goal']['return']:.2f} | {w['paper/cheapest']['return']:.2f} | "
                f"{w['cost/goal']['return']:.2f} | {w['cost/cheapest']['return']:.2f} |"
            )
    return lines
