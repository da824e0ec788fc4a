"""Where test success tells the methods apart: the obstacle world's reference policies and
the seeds at which the two best methods tie at 100%.

In the paper's radial world any policy with a net inward drift reaches the goal, so
success saturates and the paired tests on it have no power. The ``obstacle`` scenario
(:mod:`dbnoil.world.scenarios`) puts two disks across the straight line to the goal;
:func:`reference_outcomes` measures, from a seed's test starts, how the teacher (who goes
around them) and the straight "nearest goal" walk fare there, and
:func:`tie_rows` counts, per scenario, the seeds at which the two methods with the
highest mean test success both reach 100% (a tie no paired test can break).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil.baselines.methods import METHODS
from dbnoil.config import Config
from dbnoil.experiments.results import RunResult
from dbnoil.experiments.runs import RATE, Profile, load_run_context, mean_ci, starts_for
from dbnoil.experiments.selection import scenario_runs
from dbnoil.world.actions import OUTCOME_NAMES, RUNNING, actuator_directions, classify_code
from dbnoil.world.arena import world_params
from dbnoil.world.scenarios import get_scenario
from dbnoil.world.teacher import teacher_paths

__all__ = [
    "OBSTACLE_HEADER",
    "TIES_HEADER",
    "obstacle_rows",
    "reference_outcomes",
    "straight_walk_outcomes",
    "tie_rows",
]

OBSTACLE_HEADER = ["scenario", "policy", "n_seeds", "success", "success_lo", "success_hi",
                   "collision", "collision_lo", "collision_hi", "seeds_at_100"]  # fmt: skip
TIES_HEADER = ["scenario", "best", "second", "best_success", "second_success", "n_seeds",
               "tied_at_100", "fewer_than_half_tied"]  # fmt: skip


def straight_walk_outcomes(config: Config, starts: Any, speed: float | None = None) -> np.ndarray:
    """Outcome names of the straight "nearest goal" walk from each start.

    Every step takes the learner's direction (its actuators, ``learner.action_rotation``
    included, plus ``learner.current``) that points most nearly at the nearest goal
    (ties: the lowest index) and moves ``dt * (speed * direction + current)``, until the
    stop rule (:func:`dbnoil.world.arena.classify`) ends the run. ``speed`` defaults to
    the teacher's cruise speed ``teacher.beta``.

    Examples
    --------
    >>> from dbnoil.world.scenarios import scenario_config
    >>> cfg = scenario_config("obstacle", Config())
    >>> straight_walk_outcomes(cfg, [[16.0, 0.5], [0.0, 16.0]]).tolist()
    ['collision', 'success']
    """
    world, lc = config.world, config.learner
    params = world_params(world, actuator_directions(world.dim, lc.action_rotation), lc.current)
    v_speed = float(config.teacher.beta if speed is None else speed)
    goals = params.goals
    out = []
    for s in np.asarray(starts, dtype=np.float64).reshape(-1, world.dim):
        x, code = s.copy(), RUNNING
        for t in range(1, world.max_steps + 1):
            g = goals[int(np.argmin(np.linalg.norm(goals - x, axis=1)))]
            a = int(np.argmax(params.directions @ (g - x)))
            x = x + params.dt * (v_speed * params.directions[a] + params.current)
            code = classify_code(x, t, params)
            if code != RUNNING:
                break
        out.append(OUTCOME_NAMES[code])
    return np.array(out, dtype=object)


def reference_outcomes(config: Config, starts: Any) -> dict[str, np.ndarray]:
    """Outcome names from ``starts`` of the teacher (its noise-free paths,
    :func:`dbnoil.world.teacher.teacher_paths`) and of the straight walk
    (:func:`straight_walk_outcomes`)."""
    world = config.world
    params = world_params(world)
    teacher = [
        OUTCOME_NAMES[classify_code(p[-1], len(p) - 1, params)]
        for p in teacher_paths(starts, config)
    ]
    return {
        "teacher": np.array(teacher, dtype=object),
        "nearest goal": straight_walk_outcomes(config, starts),
    }


def _collision(s: Any) -> float:
    """The collision rate of a test summary: what success, lost and outside leave (rounded
    to 12 decimals, so that no rounding residue of ``1 - ...`` shows as a rate)."""
    return max(0.0, round(float(1.0 - s.success - s.lost - s.outside), 12))


def obstacle_rows(
    out: Path, profile: Profile, results: Sequence[RunResult], scenario: str = "obstacle"
) -> list[list[Any]]:
    """``tables/obstacle.csv``: per method (its own policy) and for the teacher and the
    straight walk, test success and collisions over seeds (mean, 95% interval) and the
    number of seeds at 100% success. Empty if the profile lacks the scenario."""
    if scenario not in profile.scenarios:
        return []
    rows: list[list[Any]] = []
    seeds = sorted({r.spec.seed for r in results if r.spec.scenario == scenario})
    for method in METHODS:
        rs, sfx = scenario_runs(results, scenario, profile.main_rho, method=method)
        if not rs:
            continue
        tests = [r.test("q", sfx) for r in rs]
        succ = [t.success for t in tests]
        rows.append([scenario, method, len(rs), *mean_ci(succ, bounds=RATE),
                     *mean_ci([_collision(t) for t in tests], bounds=RATE),
                     int(np.sum(np.asarray(succ) >= 1.0))])  # fmt: skip
    per_policy: dict[str, list[tuple[float, float]]] = {"teacher": [], "nearest goal": []}
    for seed in seeds:
        cfg = load_run_context(out, scenario, seed).config
        starts = starts_for(seed, cfg, get_scenario(scenario).test_region, profile.test_starts)
        for name, outcomes in reference_outcomes(cfg, starts).items():
            per_policy[name].append(
                (float(np.mean(outcomes == "success")), float(np.mean(outcomes == "collision")))
            )
    for name, vals in per_policy.items():
        if not vals:
            continue
        succ = [v[0] for v in vals]
        rows.append([scenario, name, len(vals), *mean_ci(succ, bounds=RATE),
                     *mean_ci([v[1] for v in vals], bounds=RATE),
                     int(np.sum(np.asarray(succ) >= 1.0))])  # fmt: skip
    return rows


def tie_rows(profile: Profile, results: Sequence[RunResult]) -> list[list[Any]]:
    """``tables/ties.csv``: per scenario, the two methods with the highest mean test success
    (their own policies), the number of seeds they share, and at how many both reach 100%;
    ``fewer_than_half_tied`` is whether that is under half the seeds."""
    rows: list[list[Any]] = []
    for scenario in profile.scenarios:
        by_method: dict[str, dict[int, float]] = {}
        for method in METHODS:
            rs, sfx = scenario_runs(results, scenario, profile.main_rho, method=method)
            vals = {r.spec.seed: r.test("q", sfx).success for r in rs}
            vals = {s: v for s, v in vals.items() if np.isfinite(v)}
            if vals:
                by_method[method] = vals
        if len(by_method) < 2:
            continue
        ranked = sorted(by_method, key=lambda m: (-float(np.mean(list(by_method[m].values()))),
                                                  METHODS.index(m)))  # fmt: skip
        a, b = ranked[:2]
        shared = sorted(set(by_method[a]) & set(by_method[b]))
        tied = sum(1 for s in shared if by_method[a][s] >= 1.0 and by_method[b][s] >= 1.0)
        rows.append([scenario, a, b, float(np.mean(list(by_method[a].values()))),
                     float(np.mean(list(by_method[b].values()))), len(shared), tied,
                     bool(2 * tied < len(shared))])  # fmt: skip
    return rows
