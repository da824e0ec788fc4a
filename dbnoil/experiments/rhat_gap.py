"""The R_hat gap measured: the learner's imitation cost against rho and the one-step floor.

The learner's mean imitation cost ``R_hat`` (eq. (7), the quantity eq. (8)'s greedy choice
minimises step by step) is compared, at **one fixed cost scale** for every value, with

* the **one-step greedy floor** (:func:`one_step_floor`): at every state of the learner's
  own test path, the least ``R_hat`` any of its actions (``Psi`` times each actuator
  direction, plus the world's current) would have cost from that state. No policy that
  acts one step at a time from those states can pay less there;
* the **one-step greedy policy** (:func:`greedy_policy_costs`): always take that
  cheapest action, from the same test starts; its own path's ``R_hat`` and success;
* the **teacher's own** ``R_hat`` along its noise-free paths from the same starts (what
  the expert's model charges the behaviour it was fitted on).

``R_hat`` has no fixed unit (``learner.cost_scale`` divides every Mahalanobis distance
before it becomes an abnormality in ``[0, 1]``), so a comparison is only meaningful at one
scale: :func:`path_costs` recomputes every value from the positions, whatever scale the
learner was trained at. :func:`rhat_gap_rows` retrains the reproduction's OIL learners of
Table I's sweep (the same seeds, budget and tuned hyperparameters, so the same learners) at
each ``rho`` and tabulates the lot over seeds with 95% intervals
(``benchmarks/bench_rhat_gap.py`` writes ``tables/rhat_gap.csv``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.experiments.deep import chosen_oil
from dbnoil.experiments.files import read_profile
from dbnoil.experiments.runs import (
    Profile,
    load_run_context,
    mean_ci,
    read_csv,
    starts_for,
    train_and_test,
)
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.inference import nearest_cluster
from dbnoil.learner.imitation_cost import imitation_costs
from dbnoil.world.actions import actuator_directions
from dbnoil.world.arena import classify
from dbnoil.world.teacher import teacher_paths

__all__ = [
    "GAP_HEADER",
    "PathCosts",
    "gap_report_lines",
    "greedy_policy_costs",
    "one_step_floor",
    "path_costs",
    "rhat_gap_rows",
]

CostColumn = Literal["global", "action", "state"]
_COLUMN = {"action": "p_dot", "state": "p_ddot", "global": "r_hat"}


def _costs_of(
    expert: ExpertDBN, config: Config, gs: np.ndarray, action: np.ndarray, reached: np.ndarray
) -> Any:
    lc = config.learner
    return imitation_costs(
        expert,
        gs,
        action,
        reached,
        activation=lc.activation,  # type: ignore[arg-type]
        kind=lc.abnormality,  # type: ignore[arg-type]
        scale=lc.cost_scale,
        reading=lc.state_cost,  # type: ignore[arg-type]
    )


def _states(positions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The generalized states ``[x_t, v_{t-1}]`` (``v_{-1} = 0``) and the velocities ``v_t``
    of a path's steps, as the learner sees them."""
    v = np.diff(positions, axis=0) / float(dt)
    prev_v = np.vstack([np.zeros((1, positions.shape[1])), v[:-1]])
    return np.hstack([positions[:-1], prev_v]), v


def _action_costs(expert: ExpertDBN, config: Config, gs: np.ndarray, column: str) -> np.ndarray:
    """``(T, A)``: the cost of each of the learner's actions from each generalized state."""
    d = expert.dim
    lc = config.learner
    means = np.asarray(expert.params.means)
    act_in = gs[:, :d] if lc.activation == "position" else gs
    m = np.atleast_1d(nearest_cluster(means, act_in))
    psi = np.linalg.norm(means[m, d:], axis=1)  # the activated cluster's speed, Psi
    dirs = actuator_directions(d, lc.action_rotation)
    current = np.asarray(lc.current, dtype=float) if len(lc.current) else np.zeros(d)
    T, A = gs.shape[0], dirs.shape[0]
    v = psi[:, None, None] * dirs[None, :, :] + current  # (T, A, d)
    reached = gs[:, None, :d] + config.world.dt * v
    c = _costs_of(
        expert, config, np.repeat(gs, A, axis=0), v.reshape(T * A, d), reached.reshape(T * A, d)
    )
    return np.asarray(getattr(c, _COLUMN[column])).reshape(T, A)


def _check_column(policy: str) -> str:
    if policy not in _COLUMN:
        raise ConfigError(f"policy must be one of {sorted(_COLUMN)}, got {policy!r}")
    return policy


def one_step_floor(
    expert: ExpertDBN, config: Config, positions: Any, *, policy: CostColumn = "global"
) -> np.ndarray:
    """The one-step greedy floor along a path: per step, the least cost any action had.

    Step ``t`` of ``positions`` ``(T + 1, d)`` starts from the generalized state
    ``[x_t, v_{t-1}]`` (``v_{-1} = 0``, the learner's first step); each of the learner's
    actions ``a`` moves it by ``v = Psi_m u_a + c`` (``Psi_m`` the activated cluster's speed,
    eq. (5); ``u_a`` the actuator directions, ``c`` the world's current) to ``x_t + dt v``;
    its cost is eq. (4) (``policy="action"``), eq. (6) (``"state"``) or eq. (7)
    (``"global"``) with ``config.learner``'s scale, abnormality, activation and reading.

    Parameters
    ----------
    expert:
        The expert DBN.
    config:
        The world (``dt``) and the cost settings (``config.learner``).
    positions:
        ``(T + 1, d)`` the path, ``T >= 1``.
    policy:
        Which cost: ``"global"`` (R_hat), ``"action"`` (P_dot) or ``"state"`` (P_ddot).

    Returns
    -------
    numpy.ndarray
        ``(T,)`` the least cost per step.

    Raises
    ------
    ConfigError
        A path of the wrong shape, or an unknown policy.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
    >>> path = np.array([[10.0, 0.0], [9.0, 0.0], [8.0, 0.0]])
    >>> floor = one_step_floor(expert, dbnoil.Config(), path)
    >>> floor.shape, bool(np.all((0 <= floor) & (floor <= 1)))
    ((2,), True)
    """
    column = _check_column(policy)
    x = np.asarray(positions, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] != expert.dim:
        raise ConfigError(f"positions must be (T + 1, {expert.dim}) with T >= 1, got {x.shape}")
    gs, _ = _states(x, config.world.dt)
    return _action_costs(expert, config, gs, column).min(axis=1)


class PathCosts(NamedTuple):
    """A path's costs at one scale (:func:`path_costs`): per step, the cost of the motion
    taken, the one-step floor, and whether the motion taken was (within 1e-9) the cheapest."""

    cost: np.ndarray
    floor: np.ndarray
    cheapest: np.ndarray


def path_costs(
    expert: ExpertDBN, config: Config, positions: Any, *, policy: CostColumn = "global"
) -> PathCosts:
    """The cost of each step of a path and the one-step floor from the same states
    (:func:`one_step_floor`), both with ``config.learner``'s scale."""
    column = _check_column(policy)
    x = np.asarray(positions, dtype=float)
    floor = one_step_floor(expert, config, x, policy=column)  # type: ignore[arg-type]
    gs, v = _states(x, config.world.dt)
    cost = np.asarray(getattr(_costs_of(expert, config, gs, v, x[1:]), _COLUMN[column]))
    return PathCosts(cost, floor, cost <= floor + 1e-9)


def greedy_policy_costs(
    expert: ExpertDBN, config: Config, starts: Any, *, policy: CostColumn = "global"
) -> tuple[list[np.ndarray], np.ndarray]:
    """The one-step greedy policy from every start: always the action of least cost
    (ties: the lowest index), until it arrives, leaves or reaches the time limit
    (the learner's stop rule, :func:`dbnoil.world.actions.classify`).

    Returns ``(paths, outcomes)``: each path's positions ``(T + 1, d)`` and its outcome.
    """
    column = _check_column(policy)
    d = expert.dim
    lc = config.learner
    means = np.asarray(expert.params.means)
    dirs = actuator_directions(d, lc.action_rotation)
    current = np.asarray(lc.current, dtype=float) if len(lc.current) else np.zeros(d)
    paths, outcomes = [], []
    for s in np.atleast_2d(np.asarray(starts, dtype=float)):
        x, prev_v, path, outcome, t = s.copy(), np.zeros(d), [s.copy()], None, 0
        while outcome is None:
            gs = np.r_[x, prev_v][None, :]
            a = int(np.argmin(_action_costs(expert, config, gs, column)[0]))
            m = int(nearest_cluster(means, gs[0, :d] if lc.activation == "position" else gs[0]))
            prev_v = float(np.linalg.norm(means[m, d:])) * dirs[a] + current
            x = x + config.world.dt * prev_v
            t += 1
            path.append(x.copy())
            outcome = classify(x, t, config.world)
        paths.append(np.array(path))
        outcomes.append(outcome)
    return paths, np.array(outcomes, dtype=object)


#: The columns of ``tables/rhat_gap.csv`` (each value with its 95% interval over seeds).
GAP_HEADER = [
    "rho",
    "table",
    "cost_scale",
    "n_seeds",
    *[
        f"{k}{suffix}"
        for k in (
            "test_success",
            "r_hat",
            "floor",
            "picked_cheapest",
            "greedy_r_hat",
            "greedy_success",
            "teacher_r_hat",
            "r_hat_training_scale",
        )
        for suffix in ("", "_lo", "_hi")
    ],
]


def _pooled(values: Sequence[np.ndarray]) -> float:
    """The mean over episodes of each episode's mean per step (how the reproduction and
    :meth:`dbnoil.learner.oil.OILLearner.evaluate` average ``R_hat``)."""
    means = [float(np.mean(v)) for v in values if len(v)]
    return float(np.mean(means)) if means else math.nan


def rhat_gap_rows(
    out: str | Path,
    *,
    rhos: Sequence[float] = (1.0, 2.0, 3.0),
    seeds: int | None = None,
    cost_scale: float | None = None,
    tables: Sequence[Literal["q", "qstar"]] = ("q", "qstar"),
) -> list[list[Any]]:
    """The R_hat gap of the reproduction in ``out``, per ``rho`` and testing table.

    For each ``rho`` and seed ``0 .. seeds-1`` (default: the profile's ``rho_seeds``), OIL
    (R_hat policy, the default reading of eq. (6)) is trained as the reproduction trains it
    (:func:`dbnoil.experiments.runs.train_and_test` with OIL's tuned hyperparameters,
    ``tuning/chosen.json``) and tested greedily from the seed's test starts on each of
    ``tables``. At ``cost_scale`` (default: OIL's tuned scale) every value is recomputed
    from the paths (each an episode's mean per step, averaged over the episodes, as the
    reproduction averages): the learner's ``R_hat`` along its test paths, the one-step
    floor along them, how often it took the cheapest action, the one-step greedy policy's
    own ``R_hat`` and success, and the teacher's ``R_hat`` along its noise-free paths;
    ``r_hat_training_scale`` is the learner's own test ``R_hat`` as the reproduction
    reports it (at the scale it was trained with). Rows follow :data:`GAP_HEADER`.
    """
    outp = Path(out)
    profile = Profile(**read_profile(outp / "profile.json"))
    n_seeds = profile.rho_seeds if seeds is None else int(seeds)
    if n_seeds < 1:
        raise ConfigError(f"seeds must be a positive integer, got {seeds!r}")
    hyper = chosen_oil(outp).hyper
    scale = float(hyper.cost_scale) if cost_scale is None else float(cost_scale)
    if not (math.isfinite(scale) and scale > 0):
        raise ConfigError(f"cost_scale must be a positive number, got {cost_scale!r}")
    per: dict[tuple[float, str], dict[str, list[float]]] = {}
    for rho in rhos:
        for seed in range(n_seeds):
            expert, _, base = load_run_context(outp, "paper", seed)
            starts = starts_for(seed, base, "annulus", profile.test_starts)
            eval_seed = base.experiment.test_seed + seed
            run = train_and_test(
                outp, scenario="paper", method="OIL", policy="global", rho=float(rho),
                seed=seed, episodes=profile.episodes, hyper=hyper, state_cost="clg_prediction",
                test_sets={"main": starts}, eval_seed=eval_seed, tables=tables,
            )  # fmt: skip
            at = run.config.with_updates(learner={"cost_scale": scale})
            greedy_paths, greedy_out = greedy_policy_costs(expert, at, starts)
            greedy = _pooled([path_costs(expert, at, p).cost for p in greedy_paths if len(p) >= 2])
            teacher = _pooled(
                [path_costs(expert, at, p).cost for p in teacher_paths(starts, at) if len(p) >= 2]
            )
            for table in tables:
                res = run.learner.evaluate(starts=starts, seed=eval_seed, table=table)
                pcs = [path_costs(expert, at, p) for p in res.trajectories if len(p) >= 2]
                acc = per.setdefault((float(rho), table), {})
                values = {
                    "test_success": float(np.mean(res.outcomes == "success")),
                    "r_hat": _pooled([c.cost for c in pcs]),
                    "floor": _pooled([c.floor for c in pcs]),
                    "picked_cheapest": _pooled([c.cheapest.astype(float) for c in pcs]),
                    "greedy_r_hat": greedy,
                    "greedy_success": float(np.mean(greedy_out == "success")),
                    "teacher_r_hat": teacher,
                    "r_hat_training_scale": run.tests["main"][table].r_hat,
                }
                for k, v in values.items():
                    acc.setdefault(k, []).append(v)
    rows = []
    for (rho, table), acc in per.items():
        row: list[Any] = [rho, table, scale, len(acc["r_hat"])]
        for k in GAP_HEADER[4::3]:
            rate = k in ("test_success", "picked_cheapest", "greedy_success")
            row += list(mean_ci(acc[k], bounds=(0.0, 1.0) if rate else (0.0, None)))
        rows.append(row)
    return rows


_DISPLAY = (
    ("test success (%)", "test_success", 100.0, 1),
    ("learner's R_hat", "r_hat", 1.0, 3),
    ("one-step floor, same states", "floor", 1.0, 3),
    ("took the cheapest action (%)", "picked_cheapest", 100.0, 1),
    ("one-step greedy policy: R_hat", "greedy_r_hat", 1.0, 3),
    ("its success (%)", "greedy_success", 100.0, 1),
    ("teacher's R_hat, noise-free", "teacher_r_hat", 1.0, 3),
)


def _interval(row: dict[str, str], name: str, scale: float, digits: int) -> str:
    try:
        m, lo, hi = (scale * float(row[k]) for k in (name, f"{name}_lo", f"{name}_hi"))
    except (KeyError, ValueError):
        return "n/a"
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def gap_report_lines(path: str | Path) -> list[str]:
    """The R_hat gap table of ``tables/rhat_gap.csv`` (:data:`GAP_HEADER`) as markdown lines
    (mean [95% interval] over seeds), with the one cost scale every value is at."""
    rows = read_csv(path)
    if not rows:
        return []
    scale = float(rows[0]["cost_scale"])
    head = ["rho", "testing table", "seeds", *(h for h, _, _, _ in _DISPLAY)]
    lines = [
        f"Every value at cost scale {scale:g} (`learner.cost_scale`), recomputed from the test "
        "paths (each episode's mean per step, averaged over the episodes; mean [95% interval] "
        "over seeds). The floor is the least R_hat any of the learner's 8 actions would have "
        "cost from each state of its own path; the one-step greedy policy always takes that "
        "action, from the same starts.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [f"{float(r['rho']):g}", "Q-table" if r["table"] == "q" else "Q*", r["n_seeds"]]
        cells += [_interval(r, c, s, d) for _, c, s, d in _DISPLAY]
        lines.append("| " + " | ".join(cells) + " |")
    return lines
