"""The paper's experiments (Section III), rerunnable, fair and with paired statistics.

This module holds the profiles, the plans and the execution of one run;
:func:`dbnoil.experiments.reproduction.reproduce` runs, in order, each stage resuming from the
files already in ``OUT`` (an interrupted reproduction picks up where it stopped):

1. *Worlds* (:mod:`dbnoil.world.scenarios`): the demonstrations, expert and IRL reward
   of each scenario (``OUT/expert.npz`` and ``OUT/irl_reward.npz`` for the paper's
   world; ``OUT/scenarios/<name>/[seed<k>/]`` for the others).
2. *Tuning* (:mod:`dbnoil.experiments.tuning`): every method's discount and learning rate
   (and OIL's cost scale) from one grid, on tuning seeds and validation starts
   disjoint from the reported ones (``OUT/tuning/``).
3. *Runs*: every independent training run a profile asks for (scenario x method
   x seed, the imitation policies, both readings of eq. (6), the OIL-Q variant and
   the rho sweep) with the tuned values, in parallel through joblib, each written
   to ``OUT/runs/<key>.json`` (and its training log to a CSV) as it finishes.

:func:`dbnoil.experiments.reproduction.aggregate` then aggregates them into every table
(``tables/*.csv``, each with a
``scenario`` column) and figure of the paper, tests every claim of the paper
that the runs can check with a paired Wilcoxon signed-rank test over seeds
(Holm-corrected over the profile's claims, with an effect size,
:mod:`dbnoil.evaluation.stats`), and writes ``OUT/report.md``.

Profiles (:data:`PROFILES`): ``paper`` runs the paper's budgets (4,000
episodes, 300 test starts) over 20 seeds; ``quick`` a smaller version over 5
seeds; ``tiny`` is for tests.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil._core.tables import read_csv, write_csv
from dbnoil.baselines.cloning import fit_cloned_policy
from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.baselines.irl import GridMDP, demonstrations_to_cells, maxent_irl
from dbnoil.baselines.irl_rewards import IRLReward, fit_irl_reward
from dbnoil.baselines.methods import (
    CLONING_METHODS,
    CONTROLS,
    IMITATION_METHODS,
    METHODS,
    VARIANTS,
    default_hyperparameters,
    make_learner,
    method_config,
)
from dbnoil.config import Config, load_config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError
from dbnoil.evaluation.metrics import paired
from dbnoil.experiments.files import (
    grid_reward,
    irl_reward_file,
    read_irl_reward,
    read_profile,
    write_irl_reward,
)
from dbnoil.experiments.results import (
    POLICIES,
    STATE_COSTS,
    CurvePoint,
    RunResult,
    RunSpec,
    TeacherCosts,
    TestSummary,
    TrainingQuarter,
    TrainSummary,
    TuningChoice,
    json_safe,
)
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.fitting import fit_expert
from dbnoil.learner.imitation_cost import trajectory_costs
from dbnoil.learner.oil import EvaluationResult, OILLearner
from dbnoil.learner.rewards import RewardSpec
from dbnoil.world.arena import sample_starts
from dbnoil.world.scenarios import (
    SCENARIOS,
    demonstration_seed,
    get_scenario,
    sample_region_starts,
    scenario_config,
)
from dbnoil.world.teacher import simulate_demonstrations, teacher_paths, teacher_trajectory

__all__ = [
    "PAPER",
    "POLICIES",
    "POLICY_LABEL",
    "PROFILES",
    "RATE",
    "SAMPLE_EFFICIENCY_EPISODES",
    "STATE_COSTS",
    "FitSpec",
    "Profile",
    "RunContext",
    "RunSpec",
    "TrainedRun",
    "execute_run",
    "json_safe",
    "load_run_context",
    "markdown_table",
    "mean_ci",
    "plan_fits",
    "plan_runs",
    "read_csv",
    "read_run_profile",
    "starts_for",
    "train_and_test",
    "write_table",
]

#: The bounds of a rate (success, lost, outside) for :func:`mean_ci`.
RATE = (0.0, 1.0)
POLICY_LABEL = {"global": "R_hat", "action": "P_dot", "state": "P_ddot"}
OUTCOMES = ("success", "lost", "outside")
#: Where test starts come from: the training annulus, or beyond it.
TestRegion = Literal["annulus", "outside_annulus"]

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
        Training episodes of every run (tuning runs included).
    test_starts:
        Greedy test runs per trained learner (new starts).
    seeds:
        Default number of reported seeds.
    rhos:
        The Table I sweep of the Q-table threshold.
    main_rho:
        The ``rho`` of every other experiment (the paper selects 3).
    rho_seeds:
        Seeds of the rho sweep (at most ``seeds``; the sweep's other values of rho
        run on seeds ``0 .. rho_seeds-1`` only).
    variant_seeds:
        Seeds of the variants beside the paper's runs (OIL-Q, and the other reading
        of eq. (6)): ``0 .. variant_seeds-1``. They enter no claim.
    scenarios:
        The worlds (:data:`dbnoil.world.scenarios.SCENARIOS`); ``"paper"`` first. The
        defaults of the fields below make a minimal protocol (the paper's world, a
        one-point grid); the named profiles set them all.
    tuning_seeds:
        Tuning seeds per configuration of the grid.
    validation_starts:
        Validation starts per tuning run.
    grid_gamma, grid_eta, grid_cost_scale:
        The tuning grid (the cost scale for OIL and OIL-Q only).
    grid_neighbours, grid_width, grid_epochs:
        Behaviour cloning's grid: ``k`` of BC-kNN; the width and epochs of BC-MLP.
    edge_steps:
        The most values the tuning adds past one edge of a tuned axis where the choice
        lies on it (:mod:`dbnoil.experiments.grid_search`; 0: the grid as given).
    halving:
        Successive halving over the tuning seeds: every setting of the grid is trained on
        the first tuning seed, and the best ``1 / halving`` of each method's settings (at
        least one), with every setting tied with them on success, on the others too; only
        those can be chosen (1: every setting on every seed).
    check_seeds:
        Fresh seeds on which each chosen setting is trained again, to check the choice
        (0: no check).
    """

    name: str
    episodes: int
    test_starts: int
    seeds: int
    rhos: tuple[float, ...]
    main_rho: float = 3.0
    rho_seeds: int = 5
    variant_seeds: int = 5
    scenarios: tuple[str, ...] = ("paper",)
    tuning_seeds: int = 1
    validation_starts: int = 10
    grid_gamma: tuple[float, ...] = (0.3,)
    grid_eta: tuple[float, ...] = (0.3,)
    grid_cost_scale: tuple[float, ...] = (2.0,)
    grid_neighbours: tuple[int, ...] = (5,)
    grid_width: tuple[int, ...] = (32,)
    grid_epochs: tuple[int, ...] = (200,)
    edge_steps: int = 0
    check_seeds: int = 0
    halving: int = 1

    def grid(self) -> dict[str, tuple[float, ...]]:
        """The tuning grid by hyperparameter."""
        return {
            "gamma": self.grid_gamma,
            "eta": self.grid_eta,
            "cost_scale": self.grid_cost_scale,
            "neighbours": self.grid_neighbours,
            "width": self.grid_width,
            "epochs": self.grid_epochs,
        }


_ALL_SCENARIOS = (
    "paper", "swirl", "new_starts", "own_demos", "drift", "embodiment", "obstacle",
)  # fmt: skip
#: The tuning grid of the quick and paper profiles.
_GRID_GAMMA = (0.3, 0.6, 0.95)
_GRID_ETA = (0.1, 0.3)
_GRID_COST_SCALE = (1.0, 2.0, 4.0)
#: Behaviour cloning's grid: k of BC-kNN; the width and epochs of BC-MLP.
_GRID_NEIGHBOURS = (1, 3, 5, 9, 15)
_GRID_WIDTH = (16, 32)
_GRID_EPOCHS = (100, 300)

PROFILES: dict[str, Profile] = {
    "tiny": Profile(
        "tiny",
        episodes=120,
        test_starts=8,
        seeds=2,
        rhos=(2.0, 3.0),
        rho_seeds=1,
        scenarios=_ALL_SCENARIOS,
        tuning_seeds=1,
        validation_starts=6,
        grid_gamma=(0.3, 0.95),
        grid_eta=(0.3,),
        grid_cost_scale=(2.0,),
        grid_neighbours=(1, 5),
        grid_width=(16,),
        grid_epochs=(60,),
        edge_steps=1,
        check_seeds=1,
    ),
    "quick": Profile(
        "quick",
        episodes=1500,
        test_starts=100,
        seeds=5,
        rhos=(1.0, 2.0, 3.0, 4.0, 5.0),
        rho_seeds=3,
        scenarios=_ALL_SCENARIOS,
        tuning_seeds=3,
        validation_starts=60,
        grid_gamma=_GRID_GAMMA,
        grid_eta=_GRID_ETA,
        grid_cost_scale=_GRID_COST_SCALE,
        grid_neighbours=_GRID_NEIGHBOURS,
        grid_width=_GRID_WIDTH,
        grid_epochs=_GRID_EPOCHS,
        edge_steps=2,
        check_seeds=3,
        halving=3,
    ),
    "paper": Profile(
        "paper",
        episodes=4000,
        test_starts=300,
        seeds=20,
        rhos=(1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0),
        rho_seeds=3,
        variant_seeds=5,
        scenarios=_ALL_SCENARIOS,
        tuning_seeds=3,
        validation_starts=100,
        grid_gamma=_GRID_GAMMA,
        grid_eta=_GRID_ETA,
        grid_cost_scale=_GRID_COST_SCALE,
        grid_neighbours=_GRID_NEIGHBOURS,
        grid_width=_GRID_WIDTH,
        grid_epochs=_GRID_EPOCHS,
        edge_steps=3,
        check_seeds=5,
        halving=3,
    ),
}


def checked_profile(profile: Profile) -> Profile:
    """``profile`` if its scenarios, their reuse and its main rho are consistent."""
    for s in profile.scenarios:
        get_scenario(s)
    if not profile.scenarios or profile.scenarios[0] != "paper":
        raise ConfigError("a profile's scenarios start with 'paper'")
    for sc in profile.scenarios:
        like = get_scenario(sc).trains_like
        if like and like not in profile.scenarios:
            raise ConfigError(f"scenario {sc!r} reuses the runs of {like!r}, which is not planned")
    if profile.main_rho not in profile.rhos:
        raise ConfigError(f"main_rho {profile.main_rho:g} must be one of the rhos")
    return profile


# ===================================================================== specs
@dataclass(frozen=True)
class FitSpec:
    """The demonstrations, expert and IRL reward of one world (``seed`` None: shared)."""

    scenario: str
    seed: int | None

    @property
    def key(self) -> str:
        return f"{self.scenario}" + ("" if self.seed is None else f"-seed{self.seed}")

    def directory(self, out: Path) -> Path:
        if self.scenario == "paper" and self.seed is None:
            return out
        d = out / "scenarios" / self.scenario
        return d if self.seed is None else d / f"seed{self.seed}"


def plan_fits(profile: Profile, seeds: int, extra_seeds: Sequence[int] = ()) -> list[FitSpec]:
    """The worlds a reproduction fits: one per scenario that trains, one per seed where
    refitted (the reported seeds ``0 .. seeds-1``, then ``extra_seeds``: the tuning's)."""
    fits = []
    for name in profile.scenarios:
        sc = get_scenario(name)
        if not sc.trains:
            continue
        if sc.own_demonstrations:
            every = dict.fromkeys([*range(seeds), *(int(s) for s in extra_seeds)])
            fits += [FitSpec(name, s) for s in every]
        else:
            fits.append(FitSpec(name, None))
    return fits


def _fit_for(scenario: str, seed: int) -> FitSpec:
    sc = get_scenario(scenario)
    return FitSpec(scenario, seed if sc.own_demonstrations else None)


def plan_runs(
    profile: Profile,
    seeds: int | None = None,
    chosen: Mapping[str, Any] | None = None,
) -> list[RunSpec]:
    """Every run of a reproduction, each over the seeds.

    Per scenario that trains: the methods (Fig. 3, 6). In the paper's world also the
    imitation policies (Fig. 5, 8, Table II) under both readings of eq. (6), the
    OIL-Q variant and the rho sweep (Table I, on ``rho_seeds`` seeds). ``chosen``
    holds the tuned hyperparameters (a :class:`TuningChoice` or :class:`Hyperparameters`)
    per scenario and method, ``chosen[scenario][method]``
    (:func:`dbnoil.experiments.tuning.select`), or per method for every scenario;
    a method or scenario it lacks keeps its untuned defaults.
    """
    n = profile.seeds if seeds is None else seeds
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"seeds must be a positive integer, got {seeds!r}")
    n = int(n)
    base = Config()
    runs: dict[str, RunSpec] = {}

    per_scenario = chosen is not None and all(isinstance(v, Mapping) for v in chosen.values())

    def hyper(scenario: str, method: str) -> Hyperparameters:
        default = default_hyperparameters(method, base)  # type: ignore[arg-type]
        mine = chosen.get(scenario, {}) if chosen is not None and per_scenario else chosen
        if mine is None or method not in mine:
            return default
        c = mine[method]
        h = c.hyper if isinstance(c, TuningChoice) else c
        # the tuned values; a value not tuned (the baselines' cost scale) keeps its default
        irl = {} if h.irl_reward is None else {"irl_reward": h.irl_reward}
        return default.replace(**h.updates(), **h.cloning(), **irl)

    def add(scenario: str, method: str, policy: str, rho: float, seed: int, sc: str) -> None:
        spec = RunSpec(
            method,
            policy,  # type: ignore[arg-type]
            float(rho),
            seed,
            profile.episodes,
            profile.test_starts,
            scenario,
            sc,  # type: ignore[arg-type]
            hyper(scenario, method),
        )
        runs.setdefault(spec.key, spec)

    rho0 = profile.main_rho
    for seed in range(n):
        for scenario in profile.scenarios:
            if not get_scenario(scenario).trains:
                continue
            for method in (*METHODS, *CONTROLS):
                add(scenario, method, "global", rho0, seed, "clg_prediction")
            if scenario != "paper":
                continue
            for policy in POLICIES:
                add(scenario, "OIL", policy, rho0, seed, "clg_prediction")
            if seed < profile.variant_seeds:
                for variant in VARIANTS:
                    add(scenario, variant, "global", rho0, seed, "clg_prediction")
                for policy in ("global", "state"):  # P_dot does not depend on eq. (6)'s reading
                    add(scenario, "OIL", policy, rho0, seed, "predicted_cluster")
            if seed < profile.rho_seeds:
                for rho in profile.rhos:
                    add(scenario, "OIL", "global", rho, seed, "clg_prediction")
    return list(runs.values())


# ===================================================================== worlds
def fit_world(spec: FitSpec, out: str) -> dict[str, Any]:
    """Simulate the demonstrations of a world and fit its expert and IRL reward (atomically)."""
    outp = Path(out)
    config = scenario_config(spec.scenario, load_config(outp / "config.json"))
    ex = config.experiment
    demo_seed = demonstration_seed(spec.scenario, config, 0 if spec.seed is None else spec.seed)
    d = spec.directory(outp)
    d.mkdir(parents=True, exist_ok=True)
    demos = simulate_demonstrations(ex.n_demonstrations, seed=demo_seed, config=config)
    expert = fit_expert(demos, config, seed=demo_seed)
    mdp = GridMDP.from_world(config.world, ex.irl_cell)
    paths = demonstrations_to_cells(demos, mdp)
    result = maxent_irl(mdp, paths, iterations=ex.irl_iterations)
    write_irl_reward(d / "irl_reward.npz", result)
    expert.save(d / "expert.npz")  # written last: its presence marks the world as done
    return {"key": spec.key, "demo_seed": demo_seed}


def fit_is_done(spec: FitSpec, out: Path) -> bool:
    d = spec.directory(out)
    return (d / "expert.npz").exists() and (d / "irl_reward.npz").exists()


def check_world_files(out: Path, fits: Sequence[FitSpec]) -> None:
    """Validate the worlds' files a resumed reproduction will read (before any run)."""
    for f in fits:
        d = f.directory(out)
        if d == out:
            continue  # checked with the directory's other files
        if os.path.lexists(d / "irl_reward.npz"):
            read_irl_reward(d / "irl_reward.npz")
        if os.path.lexists(d / "expert.npz"):
            ExpertDBN.load(d / "expert.npz")


# ===================================================================== one run
_CACHE: dict[tuple[Any, ...], RunContext] = {}
#: Experts of every world a reproduction has (own_demos has one per reported, tuning and
#: check seed): a worker keeps them all instead of reloading them in turn.
_CACHE_SIZE = 32
_WARM: set[int] = set()


class RunContext(NamedTuple):
    """What a run of a scenario (and seed) trains with: the expert, the IRL reward and the
    configuration (:func:`load_run_context`)."""

    expert: ExpertDBN
    irl: RewardSpec
    config: Config


def _context_key(out: str, fit: FitSpec) -> tuple[Any, ...]:
    """What a cached context depends on: the directory, its config, its expert file."""
    outp = Path(out).resolve()
    cfg = (outp / "config.json").read_text()
    st = (fit.directory(outp) / "expert.npz").stat()
    return (str(outp), fit.key, cfg, st.st_mtime_ns, st.st_size)


def load_run_context(
    out: str | os.PathLike[str], scenario: str = "paper", seed: int = 0
) -> RunContext:
    """The expert, the IRL reward and the configuration of a scenario (and seed) in ``out``.

    Cached per process, keyed by the resolved directory, the world, the text of
    ``config.json`` and the identity of the world's ``expert.npz`` (a worker that
    serves several reproductions, or a directory made anew, never sees stale inputs).
    """
    out = os.fspath(out)
    fit = _fit_for(scenario, seed)
    key = _context_key(out, fit)
    if key not in _CACHE:
        outp = Path(out)
        d = fit.directory(outp)
        cfg = scenario_config(scenario, load_config(outp / "config.json"))
        expert = ExpertDBN.load(d / "expert.npz")
        irl = grid_reward(d / "irl_reward.npz")
        if os.getpid() not in _WARM:
            # compile (or load from numba's cache) the episode loop before any run is timed
            OILLearner(expert, cfg, seed=0).learn(1)
            _WARM.add(os.getpid())
        while len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = RunContext(expert, irl, cfg)
    return _CACHE[key]


_DEMOS: dict[tuple[Any, ...], Demonstrations] = {}


def load_run_demonstrations(
    out: str | os.PathLike[str], scenario: str = "paper", seed: int = 0
) -> Demonstrations:
    """The demonstrations behind a scenario's (and seed's) expert in ``out``: simulated anew
    with the seed :func:`fit_world` used, so the same bits (cached per process)."""
    out = os.fspath(out)
    fit = _fit_for(scenario, seed)
    key = _context_key(out, fit)
    if key not in _DEMOS:
        cfg = load_run_context(out, scenario, seed).config
        demo_seed = demonstration_seed(scenario, cfg, 0 if fit.seed is None else fit.seed)
        while len(_DEMOS) >= _CACHE_SIZE:
            _DEMOS.pop(next(iter(_DEMOS)))
        _DEMOS[key] = simulate_demonstrations(
            cfg.experiment.n_demonstrations, seed=demo_seed, config=cfg
        )
    return _DEMOS[key]


_IRL: dict[tuple[Any, ...], RewardSpec] = {}
#: Rewards are small (a grid of floats): a worker keeps every world's variants.
_IRL_CACHE_SIZE = 256


def load_irl_reward(
    out: str | os.PathLike[str], scenario: str, seed: int, variant: IRLReward | None
) -> RewardSpec:
    """IRL's reward of a scenario's (and seed's) world in ``out`` for the reward ``variant``.

    ``None`` and ``"cells"`` read the world's ``irl_reward.npz`` (what :func:`fit_world`
    learned); another variant (:mod:`dbnoil.baselines.irl_rewards`) is learned from the
    world's demonstrations (:func:`load_run_demonstrations`, the same bits) with the
    world's IRL cell and iterations the first time any run asks for it, and kept beside
    it (:func:`irl_reward_file`; two workers that fit it at once write the same bits),
    then cached per process.
    """
    ctx = load_run_context(out, scenario, seed)
    if variant is None or variant == "cells":
        return ctx.irl
    key = (*_context_key(os.fspath(out), _fit_for(scenario, seed)), variant)
    if key not in _IRL:
        path = irl_reward_file(_fit_for(scenario, seed).directory(Path(out)), variant)
        if not path.exists():
            demos = load_run_demonstrations(out, scenario, seed)
            ex = ctx.config.experiment
            result = fit_irl_reward(
                demos, ctx.config.world, variant, cell=ex.irl_cell, iterations=ex.irl_iterations
            )
            write_irl_reward(path, result)
        while len(_IRL) >= _IRL_CACHE_SIZE:
            _IRL.pop(next(iter(_IRL)))
        _IRL[key] = grid_reward(path)
    return _IRL[key]


def _outcome_fractions(outcomes: np.ndarray) -> dict[str, float]:
    return {o: float(np.mean(outcomes == o)) for o in OUTCOMES}


def _two(t: np.ndarray) -> np.ndarray:  # a run has its start and at least one step
    return t if len(t) >= 2 else np.repeat(t, 2, axis=0)


def summarize_test(
    res: EvaluationResult, teacher: list[np.ndarray], dt: float, shapes: bool = True
) -> TestSummary:
    """Outcome rates, actions, cost, STED (and SSPD with ``shapes``) against the teacher's
    paths ``teacher`` from the same starts, and the R_hat gap (with diagnostics)."""
    trajs = [_two(t) for t in res.trajectories]
    ref = [_two(t) for t in teacher]
    sted_v = paired(trajs, ref, "sted", dt=dt)
    sspd_v = paired(trajs, ref, "sspd") if shapes else [math.nan]
    best_cost = picked_best = math.nan
    if res.best_costs is not None:
        steps = [b for b in res.best_costs if len(b)]
        if steps:
            best_cost = float(np.mean(np.concatenate(steps)))
            picked_best = float(np.nanmean(res.picked_best))
    return TestSummary(
        **_outcome_fractions(res.outcomes),
        mean_actions=float(np.mean(res.n_actions)),
        r_hat=float(np.nanmean(res.costs[:, 2])),
        best_cost=best_cost,
        picked_best=picked_best,
        sted=float(np.mean(sted_v)),
        sspd=float(np.mean(sspd_v)),
    )


def _teacher_costs(expert: ExpertDBN, starts: np.ndarray, cfg: Config, seed: int) -> TeacherCosts:
    """The teacher's own R_hat along its noise-free and noisy paths."""
    rng = np.random.default_rng(seed)
    clean, noisy = [], []
    for s, t0 in zip(starts, _teacher_paths(starts, cfg), strict=True):
        t1 = teacher_trajectory(s, cfg, rng).positions
        for t, acc in ((t0, clean), (t1, noisy)):
            if len(t) >= 2:
                acc.append(trajectory_costs(expert, t, cfg.world.dt, config=cfg).r_hat)
    return TeacherCosts(
        r_hat=float(np.mean(np.concatenate(clean))) if clean else math.nan,
        r_hat_noisy=float(np.mean(np.concatenate(noisy))) if noisy else math.nan,
    )


class _single_thread:
    """numba's kernels on one thread: a reproduction runs one process per core."""

    def __enter__(self) -> None:
        import numba

        self._n = numba.get_num_threads()
        numba.set_num_threads(1)

    def __exit__(self, *exc: object) -> None:
        import numba

        numba.set_num_threads(self._n)


_TEACHER_CACHE: dict[tuple[str, str, bytes], list[np.ndarray]] = {}


#: Every world's tuning, check and test starts (a few hundred paths each, small): a worker
#: that serves the whole tuning keeps them all.
_TEACHER_CACHE_SIZE = 128


def _teacher_paths(starts: np.ndarray, cfg: Config) -> list[np.ndarray]:
    """The teacher's noise-free paths from ``starts`` (cached per process: every method of a
    seed is tested from the same starts)."""
    key = (repr(cfg.world), repr(cfg.teacher), np.ascontiguousarray(starts).tobytes())
    if key not in _TEACHER_CACHE:
        while len(_TEACHER_CACHE) >= _TEACHER_CACHE_SIZE:
            _TEACHER_CACHE.pop(next(iter(_TEACHER_CACHE)))
        _TEACHER_CACHE[key] = teacher_paths(starts, cfg)
    return _TEACHER_CACHE[key]


class TrainedRun(NamedTuple):
    """A trained and tested learner (:func:`train_and_test`).

    ``tests[set][table]``: the :class:`TestSummary` of each set of starts and each table
    (behaviour cloning: ``"q"``, its own policy, only). ``learner``: None for behaviour
    cloning, whose ``policy`` it is.
    """

    train: TrainSummary
    tests: dict[str, dict[str, TestSummary]]
    learner: OILLearner | None
    expert: ExpertDBN
    config: Config
    policy: Any = None
    curve: tuple[CurvePoint, ...] = ()


def _clone_and_test(
    out: str | os.PathLike[str],
    scenario: str,
    method: str,
    seed: int,
    hyper: Hyperparameters,
    cfg: Config,
    expert: ExpertDBN,
    world_seed: int,
    test_sets: Mapping[str, np.ndarray],
) -> TrainedRun:
    """Behaviour cloning: fit the classifier on the world's demonstrations, test its policy."""
    demos = load_run_demonstrations(out, scenario, world_seed)
    cfg = method_config(method, cfg, hyper)  # type: ignore[arg-type]
    c = hyper.cloning()
    t0 = time.perf_counter()
    policy = fit_cloned_policy(
        demos,
        cfg,
        kind=CLONING_METHODS[method],  # type: ignore[arg-type]
        k=c.get("neighbours", 5),
        width=c.get("width", 32),
        epochs=c.get("epochs", 200),
        seed=seed,
    )
    fit_time = time.perf_counter() - t0
    tests: dict[str, dict[str, TestSummary]] = {}
    with _single_thread():
        for name, starts in test_sets.items():
            res = policy.evaluate(expert, cfg, starts)
            teacher = _teacher_paths(starts, cfg)
            tests[name] = {"q": summarize_test(res, teacher, cfg.world.dt, shapes=True)}
    nan = math.nan
    train = TrainSummary(nan, nan, nan, nan, fit_time, int(policy.points.shape[0]), nan, ())
    return TrainedRun(train, tests, None, expert, cfg, policy)


def _train_summary(learner: OILLearner, train_time: float) -> TrainSummary:
    log = learner.log
    outcomes = log["outcome"]
    quarters = []
    for part in np.array_split(np.arange(len(log)), 4):
        quarters.append(
            TrainingQuarter(
                epsilon=float(np.mean(log["epsilon"][part])),
                success=float(np.mean(outcomes[part] == "success")),
                r_hat=float(np.nanmean(log["r_hat"][part])),
                p_dot=float(np.nanmean(log["p_dot"][part])),
                p_ddot=float(np.nanmean(log["p_ddot"][part])),
                actions=float(np.mean(log["n_actions"][part])),
            )
        )
    return TrainSummary(
        **_outcome_fractions(outcomes),
        mean_actions=float(np.mean(log["n_actions"])),
        time_s=train_time,
        n_states=learner.n_states,
        r_hat_after_3k=float(np.nanmean(log["r_hat"][3000:])) if len(log) > 3000 else math.nan,
        quarters=tuple(quarters),
    )


def train_and_test(
    out: str | os.PathLike[str],
    *,
    scenario: str,
    method: str,
    policy: str,
    rho: float | None,
    seed: int,
    episodes: int,
    hyper: Hyperparameters,
    state_cost: str | None,
    test_sets: Mapping[str, np.ndarray],
    eval_seed: int,
    tables: Sequence[Literal["q", "qstar"]] = ("q", "qstar"),
    diagnostics: bool = False,
    world_seed: int | None = None,
    shapes: Sequence[str] = ("qstar",),
    checkpoints: Sequence[int] = (),
) -> TrainedRun:
    """Train one learner and test it greedily from each set of starts.

    The shared core of reported and tuning runs: the learner of ``method`` in
    ``scenario``'s world of ``out`` (:func:`load_run_context`, with the world of seed
    ``world_seed``, by default ``seed``), trained for ``episodes`` episodes with
    ``hyper`` and the imitation ``policy`` (``rho`` and ``state_cost`` when given),
    its Q* built when a test acts on it, then tested from every set of ``test_sets`` on
    every table of ``tables`` with the tie-breaking seed ``eval_seed`` (SSPD computed on
    the tables of ``shapes``). ``checkpoints``: episode counts below ``episodes`` after which
    the own policy is also tested from the first set of starts (sample efficiency; the
    training is the same, its pieces run one after the other).
    """
    wseed = seed if world_seed is None else world_seed
    expert, irl, cfg = load_run_context(out, scenario, wseed)
    if method in CLONING_METHODS:
        return _clone_and_test(out, scenario, method, seed, hyper, cfg, expert, wseed, test_sets)
    learner_updates: dict[str, Any] = {
        "policy": policy,
        # the epsilon schedule and Q*'s window scale with the budget (the defaults at 4,000)
        "epsilon_decay_episodes": max(1, episodes // 2),
        "qstar_episodes": max(1, episodes // 4),
    }
    if rho is not None:
        learner_updates["rho"] = rho
    if state_cost is not None:
        learner_updates["state_cost"] = state_cost
    cfg = cfg.with_updates(learner=learner_updates)
    if method == "IRL":
        irl = load_irl_reward(out, scenario, wseed, hyper.irl_reward)  # type: ignore[arg-type]
    with _single_thread():
        learner = make_learner(method, expert, cfg, seed=seed, irl=irl, hyper=hyper)  # type: ignore[arg-type]
        first = next(iter(test_sets.values()), None)
        curve: list[CurvePoint] = []
        train_time = 0.0
        for stop in [*sorted(c for c in set(checkpoints) if 0 < c < episodes), episodes]:
            t0 = time.perf_counter()
            learner.learn(stop - learner.episode)
            train_time += time.perf_counter() - t0
            if stop < episodes and first is not None:
                res = learner.evaluate(starts=first, seed=eval_seed, table="q")
                got = summarize_test(res, _teacher_paths(first, cfg), cfg.world.dt, shapes=False)
                curve.append(CurvePoint(stop, got.success, got.sted))
        if "qstar" in tables:
            learner.build_qstar(seed=seed)
        tests: dict[str, dict[str, TestSummary]] = {}
        for name, starts in test_sets.items():
            teacher = _teacher_paths(starts, cfg)
            tests[name] = {}
            for table in tables:
                res = learner.evaluate(
                    starts=starts, seed=eval_seed, table=table, diagnostics=diagnostics
                )
                tests[name][table] = summarize_test(
                    res, teacher, cfg.world.dt, shapes=table in shapes
                )
    if first is not None and checkpoints:
        main = tests[next(iter(test_sets))]["q"] if "q" in tables else None
        if main is not None:
            curve.append(CurvePoint(episodes, main.success, main.sted))
    return TrainedRun(
        _train_summary(learner, train_time), tests, learner, expert, cfg, None, tuple(curve)
    )


def starts_for(
    spec: RunSpec | int, config: Config, region: TestRegion = "annulus", n: int = 0
) -> np.ndarray:
    """The test starts of a seed: from the training annulus, or beyond it (``"outside_annulus"``).

    Seed ``s`` draws with ``experiment.test_seed + s`` (every method of one seed is
    tested from the same starts).
    """
    seed = spec.seed if isinstance(spec, RunSpec) else int(spec)
    count = spec.test_starts if isinstance(spec, RunSpec) else int(n)
    rng = np.random.default_rng(config.experiment.test_seed + seed)
    if region == "annulus":
        return sample_starts(count, rng, config.world)
    if region == "outside_annulus":
        return sample_region_starts(count, rng, config.world, config.experiment.new_start_gap)
    raise ConfigError(f"unknown test region {region!r}")


def execute_run(spec: RunSpec, out: str | os.PathLike[str]) -> RunResult:
    """Train and test one run; write ``runs/<key>.json`` and its log atomically."""
    cfg = load_run_context(out, spec.scenario, spec.seed).config
    sets = {"main": starts_for(spec, cfg)}
    profile = read_run_profile(out)
    reused_by = [
        s.name
        for s in SCENARIOS.values()
        if s.trains_like == spec.scenario and s.name in profile.scenarios
    ]
    reported = spec.method in METHODS or spec.method in CONTROLS
    if reused_by and reported and spec.policy == "global" and _is_main(spec, profile):
        sets["new"] = starts_for(spec, cfg, SCENARIOS[reused_by[0]].test_region)  # type: ignore[arg-type]
    r = train_and_test(
        out,
        scenario=spec.scenario,
        method=spec.method,
        policy=spec.policy,
        rho=spec.rho,
        seed=spec.seed,
        episodes=spec.episodes,
        hyper=spec.hyper,
        state_cost=spec.state_cost,
        test_sets=sets,
        eval_seed=cfg.experiment.test_seed + spec.seed,
        # every action's cost at every test step: the R_hat gap (OIL and OIL-Q only)
        diagnostics=spec.method in IMITATION_METHODS,
        shapes=("q", "qstar"),
        checkpoints=SAMPLE_EFFICIENCY_EPISODES if _is_main(spec, profile) else (),
    )
    learner = r.learner
    tests = {f"{t}": v for t, v in r.tests["main"].items()}
    if "new" in r.tests:
        tests.update({f"{t}_new": v for t, v in r.tests["new"].items()})
    teacher = None
    if spec.scenario == "paper" and spec.method == "OIL" and _is_main(spec, profile):
        # the R_hat gap: the teacher's own cost along its paths from the same starts, at the
        # learner's own cost scale (its tuned one), so that both columns share one unit
        with _single_thread():
            at = r.config.with_updates(learner={"cost_scale": learner.config.learner.cost_scale})
            teacher = _teacher_costs(
                r.expert, sets["main"], at, cfg.experiment.test_seed + spec.seed
            )
    result = RunResult(
        key=spec.key,
        spec=spec,
        train=r.train,
        tests=tests,
        teacher=teacher,
        qstar_clusters=learner.qstar.n_clusters
        if learner is not None and learner.qstar is not None
        else 0,
        curve=r.curve,
    )
    runs = Path(out) / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    if learner is not None:
        learner.log.to_csv(runs / f"{spec.key}.log.csv")
        if spec.seed == 0 and spec.method == "OIL" and _is_main(spec, profile):
            learner.save(runs / f"{spec.key}.learner.npz")
    with atomic_write(runs / f"{spec.key}.json", "w") as fh:
        fh.write(json.dumps(json_safe(result.to_dict()), indent=1) + "\n")
    return result


def _is_main(spec: RunSpec, profile: Profile) -> bool:
    """A run of the main comparison: the main rho and the default reading of eq. (6)."""
    return spec.rho == profile.main_rho and spec.state_cost == "clg_prediction"


def read_run_profile(out: str | os.PathLike[str]) -> Profile:
    """The :class:`Profile` of the reproduction in ``out`` (its validated ``profile.json``)."""
    return Profile(**read_profile(Path(out) / "profile.json"))


#: Sample efficiency: the own policy is tested after these many training episodes too
#: (those below the profile's budget; the budget itself is the run's main test).
SAMPLE_EFFICIENCY_EPISODES = (100, 300, 1000, 4000)

#: Seconds an idle local worker waits for a task before it ends (loky's default is 300).
IDLE_WORKER_TIMEOUT_S = 5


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
    half = float(_t_quantile(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    lo, hi = m - half, m + half
    if bounds[0] is not None:
        lo = max(lo, bounds[0])
    if bounds[1] is not None:
        hi = min(hi, bounds[1])
    return (m, lo, hi)


@functools.lru_cache(maxsize=256)
def _t_quantile(q: float, df: int) -> float:
    """Student's t quantile (cached: an aggregation asks for a few values hundreds of times)."""
    from scipy.stats import t

    return float(t.ppf(q, df))


def write_table(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """The reproduction's tables: :func:`dbnoil._core.tables.write_csv` with 6 significant digits."""
    write_csv(path, header, rows, float_format=".6g")


def markdown_table(
    path: str | os.PathLike[str],
    columns: Sequence[tuple[str, str]],
    where: dict[str, str] | None = None,
) -> str:
    """A markdown table of the CSV at ``path``: ``columns`` are (header, CSV column) pairs.

    ``where``: only the rows whose columns have these values.
    """
    rows = read_csv(path)
    if where:
        rows = [r for r in rows if all(r.get(k) == v for k, v in where.items())]
    out = ["| " + " | ".join(h for h, _ in columns) + " |"]
    out.append("|" + "|".join("---" for _ in columns) + "|")
    for r in rows:
        out.append("| " + " | ".join(r[c] for _, c in columns) + " |")
    return "\n".join(out)
