"""The paper's experiments (Section III), rerunnable with honest statistics.

:func:`reproduce` runs every independent training run a profile asks for
(method x seed x rho x imitation policy), in parallel through joblib, each one
written to ``OUT/runs/<key>.json`` (and its training log to a CSV) as soon as it
finishes, so an interrupted reproduction resumes from the runs already done.
It then aggregates them into every table and figure of the paper (each figure a
PNG, each number also in a CSV), and writes ``OUT/report.md``: our numbers as the
mean and a 95% interval over seeds beside the paper's single-run numbers, and a
"Deviations" section for every claim of the paper that our runs do not confirm.

Profiles (:data:`PROFILES`): ``paper`` runs the paper's budgets (4,000 episodes,
300 test starts, 5 seeds, rho = 1 .. 5 by 0.5); ``quick`` a smaller version for a
first look; ``tiny`` is for tests.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil.baselines import METHODS
from dbnoil.config import Config
from dbnoil.errors import ConfigError

__all__ = [
    "PAPER",
    "POLICIES",
    "POLICY_LABEL",
    "PROFILES",
    "Profile",
    "RunSpec",
    "aggregate",
    "execute_run",
    "markdown_table",
    "mean_ci",
    "plan_runs",
    "read_csv",
    "reproduce",
    "run_all",
]

POLICIES = ("global", "action", "state")
_RATE = (0.0, 1.0)
POLICY_LABEL = {"global": "R_hat", "action": "P_dot", "state": "P_ddot"}
OUTCOMES = ("success", "lost", "outside")

#: The paper's reported numbers (single runs).
PAPER: dict[str, Any] = {
    "table1": {
        1.0: (96.74, 110.49),
        1.5: (95.99, 93.71),
        2.0: (96.11, 102.02),
        2.5: (96.04, 99.89),
        3.0: (96.52, 90.24),
        3.5: (94.87, 97.83),
        4.0: (93.01, 100.04),
        4.5: (91.56, 109.33),
        5.0: (88.93, 114.26),
    },
    "table2": {
        "global": {"success": 97.22, "lost": 1.05, "outside": 1.73, "sted": 0.551, "sspd": 0.164},
        "action": {"success": 90.76, "lost": 4.23, "outside": 5.01, "sted": 1.105, "sspd": 0.362},
        "state": {"success": 89.01, "lost": 4.96, "outside": 6.03, "sted": 1.359, "sspd": 0.411},
    },
    "r_hat_after_3k": 0.039,
}


@dataclass(frozen=True)
class Profile:
    """Budgets of a reproduction.

    Attributes
    ----------
    name:
        ``"tiny"``, ``"quick"`` or ``"paper"``.
    episodes:
        Training episodes of every run.
    test_starts:
        Greedy test runs per trained learner (new starts).
    seeds:
        Default number of seeds.
    rhos:
        The Table I sweep of the Q-table threshold.
    main_rho:
        The ``rho`` of every other experiment (the paper selects 3).
    """

    name: str
    episodes: int
    test_starts: int
    seeds: int
    rhos: tuple[float, ...]
    main_rho: float = 3.0


PROFILES: dict[str, Profile] = {
    "tiny": Profile("tiny", episodes=120, test_starts=8, seeds=2, rhos=(2.0, 3.0)),
    "quick": Profile(
        "quick", episodes=1500, test_starts=100, seeds=3, rhos=(1.0, 2.0, 3.0, 4.0, 5.0)
    ),
    "paper": Profile(
        "paper",
        episodes=4000,
        test_starts=300,
        seeds=5,
        rhos=(1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0),
    ),
}


@dataclass(frozen=True)
class RunSpec:
    """One independent training run."""

    method: str
    policy: str
    rho: float
    seed: int
    episodes: int
    test_starts: int

    @property
    def key(self) -> str:
        rho = f"{self.rho:g}".replace(".", "p")
        return f"{self.method}-{self.policy}_rho{rho}_seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def plan_runs(profile: Profile, seeds: int | None = None) -> list[RunSpec]:
    """Every run of a reproduction: the methods (Fig. 3, 6), the imitation policies
    (Fig. 5, 8, Table II) and the rho sweep (Table I), each over ``seeds`` seeds."""
    n = profile.seeds if seeds is None else int(seeds)
    if n < 1:
        raise ConfigError(f"seeds must be a positive integer, got {seeds!r}")
    runs: dict[str, RunSpec] = {}

    def add(method: str, policy: str, rho: float, seed: int) -> None:
        spec = RunSpec(method, policy, float(rho), seed, profile.episodes, profile.test_starts)
        runs.setdefault(spec.key, spec)

    for seed in range(n):
        for method in METHODS:
            add(method, "global", profile.main_rho, seed)
        for policy in POLICIES:
            add("OIL", policy, profile.main_rho, seed)
        for rho in profile.rhos:
            add("OIL", "global", rho, seed)
    return list(runs.values())


# ===================================================================== one run
_CACHE: dict[tuple[str, str, float, int], Any] = {}


def _context_key(out: str) -> tuple[str, str, float, int]:
    """What the cached context depends on: the directory, its config, its expert file."""
    outp = Path(out).resolve()
    cfg = (outp / "config.json").read_text()
    st = (outp / "expert.npz").stat()
    return (str(outp), cfg, st.st_mtime, st.st_size)


def _load_context(out: str) -> tuple[Any, Any, Config]:
    """The expert, the IRL reward and the configuration of a reproduction.

    Cached per process, keyed by the resolved directory, the text of its
    ``config.json`` and the identity of its ``expert.npz`` (a worker that serves
    several reproductions, or a directory made anew, never sees stale inputs).
    """
    from dbnoil.config import load_config
    from dbnoil.reproduction_files import read_irl_reward

    key = _context_key(out)
    if key not in _CACHE:
        from dbnoil.dbn import ExpertDBN
        from dbnoil.rewards import RewardSpec

        outp = Path(out)
        cfg = load_config(outp / "config.json")
        expert = ExpertDBN.load(outp / "expert.npz")
        grid, _, meta = read_irl_reward(outp / "irl_reward.npz")
        irl = RewardSpec(
            kind="grid",
            update="q_learning",
            grid=grid,
            grid_origin=tuple(meta["grid_origin"]),
            grid_cell=float(meta["grid_cell"]),
            grid_shape=tuple(meta["grid_shape"]),
            name="IRL",
        )
        # compile (or load from numba's cache) the episode loop before any run is timed
        from dbnoil.learner import OILLearner

        OILLearner(expert, cfg, seed=0).learn(1)
        _CACHE.clear()
        _CACHE[key] = (expert, irl, cfg)
    return _CACHE[key]


def _outcome_fractions(outcomes: np.ndarray) -> dict[str, float]:
    return {o: float(np.mean(outcomes == o)) for o in OUTCOMES}


def _test_summary(res: Any, teacher: list[np.ndarray], dt: float) -> dict[str, Any]:
    """Outcome rates, actions, cost, and STED / SSPD of each test run against the teacher's."""
    from dbnoil.metrics import sspd, sted

    def two(t: np.ndarray) -> np.ndarray:  # a run has its start and at least one step
        return t if len(t) >= 2 else np.repeat(t, 2, axis=0)

    trajs = [two(t) for t in res.trajectories]
    ref = [two(t) for t in teacher]
    sted_v = [sted(a, b, dt=dt) for a, b in zip(trajs, ref, strict=True)]
    sspd_v = [sspd(a, b) for a, b in zip(trajs, ref, strict=True)]
    return {
        **_outcome_fractions(res.outcomes),
        "mean_actions": float(np.mean(res.n_actions)),
        "r_hat": float(np.nanmean(res.costs[:, 2])),
        "sted": float(np.mean(sted_v)),
        "sspd": float(np.mean(sspd_v)),
    }


def execute_run(spec: RunSpec, out: str) -> dict[str, Any]:
    """Train and test one run; write ``runs/<key>.json`` and its log atomically."""
    from dbnoil.atomic import atomic_write
    from dbnoil.baselines import make_learner
    from dbnoil.teacher import teacher_trajectory
    from dbnoil.world import sample_starts

    expert, irl, cfg = _load_context(out)
    # the epsilon schedule and Q*'s window scale with the budget (the defaults at 4,000 episodes)
    cfg = cfg.with_updates(
        learner={
            "rho": spec.rho,
            "policy": spec.policy,
            "epsilon_decay_episodes": max(1, spec.episodes // 2),
            "qstar_episodes": max(1, spec.episodes // 4),
        }
    )
    learner = make_learner(spec.method, expert, cfg, seed=spec.seed, irl=irl)
    t0 = time.perf_counter()
    learner.learn(spec.episodes)
    train_time = time.perf_counter() - t0
    learner.build_qstar(seed=spec.seed)
    log = learner.log
    outcomes = log["outcome"]
    quarters = []
    for part in np.array_split(np.arange(len(log)), 4):
        quarters.append(
            {
                "epsilon": float(np.mean(log["epsilon"][part])),
                "success": float(np.mean(outcomes[part] == "success")),
                "r_hat": float(np.nanmean(log["r_hat"][part])),
                "p_dot": float(np.nanmean(log["p_dot"][part])),
                "p_ddot": float(np.nanmean(log["p_ddot"][part])),
                "actions": float(np.mean(log["n_actions"][part])),
            }
        )
    test_rng = np.random.default_rng(cfg.experiment.test_seed + spec.seed)
    starts = sample_starts(spec.test_starts, test_rng, cfg.world)
    teacher = [teacher_trajectory(s, cfg, noise=False).true_positions for s in starts]
    tests = {}
    for table in ("q", "qstar"):
        res = learner.evaluate(
            starts=starts, seed=cfg.experiment.test_seed + spec.seed, table=table
        )
        tests[table] = _test_summary(res, teacher, cfg.world.dt)
    result = {
        "key": spec.key,
        "spec": spec.to_dict(),
        "train": {
            **_outcome_fractions(outcomes),
            "mean_actions": float(np.mean(log["n_actions"])),
            "time_s": train_time,
            "n_states": learner.n_states,
            "r_hat_after_3k": float(np.nanmean(log["r_hat"][3000:])) if len(log) > 3000 else None,
            "quarters": quarters,
        },
        "test": tests,
        "qstar_clusters": learner.qstar.n_clusters if learner.qstar is not None else 0,
    }
    runs = Path(out) / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    log.to_csv(runs / f"{spec.key}.log.csv")
    if spec.seed == 0 and spec.method == "OIL" and spec.rho == _main_rho(out):
        learner.save(runs / f"{spec.key}.learner.npz")
    with atomic_write(runs / f"{spec.key}.json", "w") as fh:
        fh.write(json.dumps(result, indent=1) + "\n")
    return result


def _main_rho(out: str) -> float:
    from dbnoil.reproduction_files import read_profile

    return float(read_profile(Path(out) / "profile.json")["main_rho"])


def _run_is_done(spec: RunSpec, out: Path) -> bool:
    """Whether ``runs/<key>.json`` holds this spec's finished run (a damaged one is rerun)."""
    from dbnoil.errors import DataFormatError
    from dbnoil.reproduction_files import read_run_result

    path = out / "runs" / f"{spec.key}.json"
    if not path.exists():
        return False
    try:
        read_run_result(path, spec.to_dict())
    except DataFormatError:
        return False
    return True


def _execute_in_worker(spec: RunSpec, out: str, parent: int | None) -> dict[str, Any]:
    """:func:`execute_run` in a worker that ends itself once process ``parent`` is gone."""
    if parent is not None:
        from dbnoil.reproduction_files import watch_parent

        watch_parent(parent)
    return execute_run(spec, out)


def _prepare(out: Path, profile: Profile, config: Config) -> None:
    """Demonstrations, expert and IRL reward of a reproduction (made once, reused on resume)."""
    from dbnoil.atomic import atomic_write

    out.mkdir(parents=True, exist_ok=True)
    cfg_text = json.dumps(config.to_dict(), indent=2) + "\n"
    prof_text = json.dumps(dataclasses.asdict(profile), indent=2) + "\n"
    for name, text in (("config.json", cfg_text), ("profile.json", prof_text)):
        path = out / name
        if path.exists() and path.read_text() != text:
            raise ConfigError(
                f"{out} holds a reproduction with another {name.split('.')[0]}; use another --out"
            )
        with atomic_write(path, "w") as fh:
            fh.write(text)
    ex = config.experiment
    if not (out / "expert.npz").exists() or not (out / "irl_reward.npz").exists():
        from dbnoil.fitting import fit_expert
        from dbnoil.irl import GridMDP, demonstrations_to_cells, irl_reward_spec, maxent_irl
        from dbnoil.teacher import simulate_demonstrations

        demos = simulate_demonstrations(ex.n_demonstrations, seed=ex.demo_seed, config=config)
        expert = fit_expert(demos, config, seed=ex.demo_seed)
        expert.save(out / "expert.npz")
        mdp = GridMDP.from_world(config.world, ex.irl_cell)
        paths = demonstrations_to_cells(demos, mdp)
        result = maxent_irl(mdp, paths, iterations=ex.irl_iterations)
        spec = irl_reward_spec(result)
        meta = {
            "grid_origin": list(spec.grid_origin),
            "grid_cell": spec.grid_cell,
            "grid_shape": list(spec.grid_shape),
        }
        with atomic_write(out / "irl_reward.npz", "wb") as fh:
            np.savez(
                fh,
                grid=np.asarray(spec.grid),
                raw_reward=np.asarray(result.raw_reward),
                meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
            )


#: Seconds an idle local worker waits for a task before it ends (loky's default is 300).
IDLE_WORKER_TIMEOUT_S = 5


def run_all(
    specs: Sequence[RunSpec],
    out: str | os.PathLike[str],
    *,
    n_jobs: int = 1,
    backend: str | None = None,
    progress: bool = False,
) -> tuple[list[dict[str, Any]], int]:
    """Run the specs not yet done (in parallel through joblib); return all results and the number run."""
    from joblib import Parallel, delayed, parallel_config

    from dbnoil.reproduction_files import read_run_result

    outp = Path(out)
    todo = [s for s in specs if not _run_is_done(s, outp)]
    # local worker processes (loky) watch this process and end with it
    parent = os.getpid() if backend in (None, "loky") else None
    if todo:
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(todo), desc="runs", unit="run")
        # idle loky workers end after IDLE_WORKER_TIMEOUT_S (busy ones watch this process):
        # a killed reproduction leaves no worker waiting for tasks that never come
        local = backend in (None, "loky")
        with (
            parallel_config(backend="loky", idle_worker_timeout=IDLE_WORKER_TIMEOUT_S)
            if local
            else parallel_config(backend=backend)
        ):
            gen = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                delayed(_execute_in_worker)(s, str(outp), parent) for s in todo
            )
            for _ in gen:
                if bar is not None:
                    bar.update()
        if bar is not None:
            bar.close()
    results = [read_run_result(outp / "runs" / f"{s.key}.json", s.to_dict()) for s in specs]
    return results, len(todo)


class _nullcontext:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


# ===================================================================== statistics
def mean_ci(
    values: Sequence[float],
    level: float = 0.95,
    bounds: tuple[float | None, float | None] = (0.0, None),
) -> tuple[float, float, float]:
    """Mean and the two-sided Student-t interval over independent seeds ((m, m, m) for one value).

    The interval is clipped to ``bounds``, the quantity's possible range (every
    quantity reported is non-negative; rates are also at most 1).
    """
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if x.size == 1:
        return (m, m, m)
    from scipy.stats import t

    half = float(t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    lo, hi = m - half, m + half
    if bounds[0] is not None:
        lo = max(lo, bounds[0])
    if bounds[1] is not None:
        hi = min(hi, bounds[1])
    return (m, lo, hi)


def _fmt(m: float, lo: float, hi: float, digits: int, pct: bool = False) -> str:
    k = 100.0 if pct else 1.0
    if not np.isfinite(m):
        return "n/a"
    if lo == hi:
        return f"{m * k:.{digits}f}"
    return f"{m * k:.{digits}f} [{lo * k:.{digits}f}, {hi * k:.{digits}f}]"


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    from dbnoil.atomic import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])
    with atomic_write(path, "w") as fh:
        fh.write(buf.getvalue())


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """Rows of a CSV written by :func:`aggregate`."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def markdown_table(path: str | os.PathLike[str], columns: Sequence[tuple[str, str]]) -> str:
    """A markdown table of the CSV at ``path``: ``columns`` are (header, CSV column) pairs."""
    rows = read_csv(path)
    out = ["| " + " | ".join(h for h, _ in columns) + " |"]
    out.append("|" + "|".join("---" for _ in columns) + "|")
    for r in rows:
        out.append("| " + " | ".join(r[c] for _, c in columns) + " |")
    return "\n".join(out)


# ===================================================================== aggregation
def _select(results: list[dict[str, Any]], **where: Any) -> list[dict[str, Any]]:
    sel = []
    for r in results:
        s = r["spec"]
        if all(s[k] == v for k, v in where.items()):
            sel.append(r)
    return sorted(sel, key=lambda r: r["spec"]["seed"])


def _binned_curves(
    out: Path,
    runs: list[dict[str, Any]],
    column: str,
    n_bins: int,
    logs: dict[str, list[dict[str, str]]],
) -> np.ndarray:
    """``(n_runs, n_bins)`` per-run bin means of a log column (success: 1 for a success).

    ``logs`` holds the run logs already read during this aggregation (each CSV is
    read once, however many curves it feeds).
    """
    rows = []
    for r in runs:
        key = r["key"]
        if key not in logs:
            logs[key] = read_csv(out / "runs" / f"{key}.log.csv")
        log = logs[key]
        if column == "success":
            v = np.array([row["outcome"] == "success" for row in log], dtype=float)
        else:
            v = np.array([float(row[column]) for row in log])
        parts = np.array_split(v, n_bins)
        rows.append([float(np.nanmean(p)) if len(p) else math.nan for p in parts])
    return np.array(rows)


def aggregate(out: str | os.PathLike[str], results: list[dict[str, Any]] | None = None) -> Path:
    """Tables (CSV), figures (PNG) and ``report.md`` from the finished runs in ``out``."""
    from dbnoil.reproduction_files import read_profile, read_run_result

    outp = Path(out)
    profile = Profile(**read_profile(outp / "profile.json"))
    if results is None:
        results = [read_run_result(p) for p in sorted((outp / "runs").glob("*.json"))]
    seeds = sorted({r["spec"]["seed"] for r in results})
    tables = outp / "tables"
    figs = outp / "figures"
    tables.mkdir(exist_ok=True)
    figs.mkdir(exist_ok=True)
    rho0 = profile.main_rho
    n_bins = min(40, max(4, profile.episodes // 25))
    logs: dict[str, list[dict[str, str]]] = {}

    # -- methods: Fig. 3 and Fig. 6
    method_rows = []
    curves: dict[str, dict[str, np.ndarray]] = {}
    for method in METHODS:
        rs = _select(results, method=method, policy="global", rho=rho0)
        if not rs:
            continue
        row = [method, len(rs)]
        for stage in ("train", "q", "qstar"):
            src = [r["train"] if stage == "train" else r["test"][stage] for r in rs]
            for o in OUTCOMES:
                row += list(mean_ci([s[o] for s in src], bounds=_RATE))
            row += list(mean_ci([s["mean_actions"] for s in src]))
        for stage in ("q", "qstar"):
            for metric in ("sted", "sspd", "r_hat"):
                row += list(mean_ci([r["test"][stage][metric] for r in rs]))
        row += list(mean_ci([r["train"]["time_s"] for r in rs]))
        method_rows.append(row)
        curves[method] = {
            "actions": _binned_curves(outp, rs, "n_actions", n_bins, logs),
            "success": _binned_curves(outp, rs, "success", n_bins, logs),
        }
    header = ["method", "n_seeds"]
    for stage in ("train", "test_q", "test_qstar"):
        for q in (*OUTCOMES, "actions"):
            header += [f"{stage}_{q}", f"{stage}_{q}_lo", f"{stage}_{q}_hi"]
    for stage in ("test_q", "test_qstar"):
        for metric in ("sted", "sspd", "r_hat"):
            header += [f"{stage}_{metric}", f"{stage}_{metric}_lo", f"{stage}_{metric}_hi"]
    header += ["train_time_s", "train_time_s_lo", "train_time_s_hi"]
    _write_csv(tables / "methods.csv", header, method_rows)
    fig3_rows = []
    for method, c in curves.items():
        for b in range(n_bins):
            a = mean_ci(c["actions"][:, b])
            s = mean_ci(c["success"][:, b], bounds=_RATE)
            ep = (b + 0.5) * profile.episodes / n_bins
            fig3_rows.append([method, ep, *a, *s])
    _write_csv(
        tables / "fig3_curves.csv",
        [
            "method",
            "episode",
            "actions",
            "actions_lo",
            "actions_hi",
            "success",
            "success_lo",
            "success_hi",
        ],
        fig3_rows,
    )

    # -- Table I: the rho sweep
    t1_rows = []
    for rho in profile.rhos:
        rs = _select(results, method="OIL", policy="global", rho=float(rho))
        if not rs:
            continue
        ps, pt = PAPER["table1"].get(float(rho), (math.nan, math.nan))
        t1_rows.append(
            [
                f"{rho:g}",
                len(rs),
                *mean_ci([100 * r["train"]["success"] for r in rs], bounds=(0.0, 100.0)),
                *mean_ci([100 * r["test"]["qstar"]["success"] for r in rs], bounds=(0.0, 100.0)),
                *mean_ci([r["train"]["time_s"] for r in rs]),
                *mean_ci([r["train"]["n_states"] for r in rs]),
                ps,
                pt,
            ]
        )
    _write_csv(
        tables / "table1.csv",
        [
            "rho",
            "n_seeds",
            "train_success",
            "train_success_lo",
            "train_success_hi",
            "test_success",
            "test_success_lo",
            "test_success_hi",
            "time_s",
            "time_s_lo",
            "time_s_hi",
            "n_states",
            "n_states_lo",
            "n_states_hi",
            "paper_success",
            "paper_time_s",
        ],
        t1_rows,
    )

    # -- Table II and Fig. 5: the imitation policies
    t2_rows = []
    fig5: dict[str, np.ndarray] = {}
    for policy in POLICIES:
        rs = _select(results, method="OIL", policy=policy, rho=rho0)
        if not rs:
            continue
        paper = PAPER["table2"][policy]
        row = [POLICY_LABEL[policy], len(rs)]
        for metric in ("success", "lost", "outside"):
            row += [
                100 * v for v in mean_ci([r["test"]["qstar"][metric] for r in rs], bounds=_RATE)
            ]
        for metric in ("sted", "sspd"):
            row += list(mean_ci([r["test"]["qstar"][metric] for r in rs]))
        row += [100 * v for v in mean_ci([r["test"]["q"]["success"] for r in rs], bounds=_RATE)]
        row += [paper[k] for k in ("success", "lost", "outside", "sted", "sspd")]
        t2_rows.append(row)
        if policy == "global":
            for col in ("p_dot", "p_ddot", "r_hat"):
                fig5[col] = _binned_curves(outp, rs, col, n_bins, logs)
    t2_header = ["policy", "n_seeds"]
    for metric in ("success", "lost", "outside", "sted", "sspd"):
        t2_header += [metric, f"{metric}_lo", f"{metric}_hi"]
    t2_header += ["q_success", "q_success_lo", "q_success_hi"]
    t2_header += ["paper_success", "paper_lost", "paper_outside", "paper_sted", "paper_sspd"]
    _write_csv(tables / "table2.csv", t2_header, t2_rows)
    f5_rows = []
    for b in range(n_bins):
        ep = (b + 0.5) * profile.episodes / n_bins
        row = [ep]
        for col in ("p_dot", "p_ddot", "r_hat"):
            row += list(mean_ci(fig5[col][:, b], bounds=_RATE)) if col in fig5 else [math.nan] * 3
        f5_rows.append(row)
    _write_csv(
        tables / "fig5_costs.csv",
        [
            "episode",
            "p_dot",
            "p_dot_lo",
            "p_dot_hi",
            "p_ddot",
            "p_ddot_lo",
            "p_ddot_hi",
            "r_hat",
            "r_hat_lo",
            "r_hat_hi",
        ],
        f5_rows,
    )

    # -- Fig. 4: per training quarter
    rs = _select(results, method="OIL", policy="global", rho=rho0)
    f4_rows = []
    for q in range(4):
        row = [q + 1]
        for key in ("epsilon", "success", "r_hat"):
            row += list(mean_ci([r["train"]["quarters"][q][key] for r in rs], bounds=_RATE))
        f4_rows.append(row)
    _write_csv(
        tables / "fig4_quarters.csv",
        [
            "quarter",
            "exploration_rate",
            "exploration_rate_lo",
            "exploration_rate_hi",
            "learning_rate",
            "learning_rate_lo",
            "learning_rate_hi",
            "imitation_cost",
            "imitation_cost_lo",
            "imitation_cost_hi",
        ],
        f4_rows,
    )

    from dbnoil import report_figures

    report_figures.draw_all(outp, profile)
    from dbnoil.report import write_report

    return write_report(outp, profile, results, seeds)


def reproduce(
    profile: str | Profile = "quick",
    *,
    seeds: int | None = None,
    n_jobs: int = 1,
    out: str | os.PathLike[str] = "out/reproduce",
    config: Config | None = None,
    backend: str | None = None,
    progress: bool = False,
) -> Path:
    """Run (or resume) a whole reproduction and write ``out/report.md``; returns its path."""
    if isinstance(profile, str) and profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    if n_jobs == 0 or n_jobs < -1:
        raise ConfigError(f"n_jobs must be a positive integer or -1, got {n_jobs}")
    cfg = Config() if config is None else config
    outp = Path(out)
    from dbnoil.reproduction_files import append_timing, check_reproduction_files, out_lock

    if outp.exists() and not outp.is_dir():
        raise ConfigError(f"{outp} is not a directory")
    # one reproduction per directory; its files are checked before any run
    with out_lock(outp):
        t0 = time.perf_counter()
        check_reproduction_files(outp)
        _prepare(outp, prof, cfg)
        specs = plan_runs(prof, seeds)
        results, n_run = run_all(specs, outp, n_jobs=n_jobs, backend=backend, progress=progress)
        elapsed = time.perf_counter() - t0
        append_timing(
            outp / "timing.json",
            {
                "runs_total": len(specs),
                "runs_executed": n_run,
                "wall_time_s": elapsed,
                "n_jobs": n_jobs,
                "cores": os.cpu_count(),
            },
        )
        return aggregate(outp, results)
