"""The world that recorded demonstrations imply, and whether demonstrations fit a world."""

from __future__ import annotations

import math
import warnings
from typing import Any, Literal

import numpy as np

from dbnoil.config import WorldConfig
from dbnoil.data.trajectory import DemonstrationsWarning
from dbnoil.errors import ConfigError, DataFormatError

__all__ = [
    "FLAT_AXIS_FRACTION",
    "MAX_GOAL_REGIONS",
    "STOP_FRACTION",
    "STOP_STEPS",
    "world_fits",
    "world_from_demonstrations",
]

#: :func:`world_from_demonstrations`: at most this many goal regions.
MAX_GOAL_REGIONS = 20

#: ``goals="stops"``: a track ends by stopping when its last ``STOP_STEPS`` steps are all
#: slower than ``STOP_FRACTION`` times its median step.
STOP_STEPS = 3
STOP_FRACTION = 0.25


def _ends_by_stopping(z: np.ndarray) -> bool:
    steps = np.linalg.norm(np.diff(z, axis=0), axis=1)
    if steps.size <= STOP_STEPS:
        return False
    median = float(np.median(steps))
    return median > 0 and bool(np.all(steps[-STOP_STEPS:] < STOP_FRACTION * median))


#: :func:`world_from_demonstrations`: an axis along which the data do not move gets this
#: fraction of the largest half side.
FLAT_AXIS_FRACTION = 1e-6


def _half_sides(
    positions: list[np.ndarray], lo: np.ndarray, hi: np.ndarray, margin: float
) -> np.ndarray:
    """The arena's half side along each axis: the data's half extent times ``1 + margin``
    plus the axis's typical step, at least ten typical steps, and for an axis along which
    nothing moves :data:`FLAT_AXIS_FRACTION` of the largest (all at least ``1e-9``)."""
    d = lo.shape[0]
    moves = np.concatenate([np.abs(np.diff(z, axis=0)) for z in positions]).reshape(-1, d)
    moves = moves[np.any(moves > 0, axis=1)]
    pad = np.median(moves, axis=0) if moves.shape[0] else np.zeros(d)
    halves = np.maximum(0.5 * (hi - lo) * (1.0 + margin) + pad, 10.0 * pad)
    largest = max(float(halves.max()), 1e-9)
    return np.maximum(halves, max(FLAT_AXIS_FRACTION * largest, 1e-9))


def world_from_demonstrations(
    demos: Any,
    *,
    margin: float = 0.1,
    time_factor: float = 1.5,
    goal_join: float = 0.1,
    dt: float | None = None,
    goals: Literal["ends", "stops"] = "ends",
) -> WorldConfig:
    """The world that recorded demonstrations imply (issue 9's "a world from the data").

    * ``dt``: the demonstrations' sampling time (``demos.dt``);
    * ``dim`` and the arena: a box per axis (``arena_half_size`` one number per axis)
      around the middle of the data's bounding box: along each axis ``i`` the data's
      half extent times ``1 + margin`` plus the typical step along that axis (the median
      ``|z_t+1,i - z_t,i|`` over the steps that move), and at least ten such steps. A
      flight world's vertical extent follows the altitudes, not the horizontal spread: 25
      flights spreading over about 1,000 km while they climb to 11 km get a box about
      1,200 km wide and 13 km high, not a cube of +-600 km. An axis along which nothing moves (a
      constant altitude column) gets a half side of ``1e-6`` of the largest one (any
      motion along it leaves the arena, as the data never did);
    * starts: the demonstrations' first positions (``start_points``), spread by the
      median distance between consecutive samples (the typical step), at most the
      arena's smallest half side;
    * goal regions: the last positions, joined greedily into at most
      :data:`MAX_GOAL_REGIONS` regions (an end within ``goal_join`` of the arena's largest
      half side of a region's first end joins it); the goals are the regions' means and
      ``goal_radius`` the median distance of an end to its region's goal (at least one
      typical step), so that half the demonstrations end inside a goal disk. These
      goals are where the tracks happened to end (a recording's last hour, a vessel
      leaving the receiver's range), not necessarily where anyone was heading: a
      success there does not by itself show imitation (read it beside the baselines of
      :func:`dbnoil.experiments.comparison.compare_with_baselines`). ``goals="stops"``
      takes only the ends of the tracks that end by stopping (their last
      :data:`STOP_STEPS` steps slower than :data:`STOP_FRACTION` of their median speed:
      a berth, a gate), when at least one does; the others still give starts;
    * the time limit: ``time_factor`` times the longest demonstration's duration;
    * ``max_speed`` (the continuous environment's bound): 1.5 times the fastest step.

    Parameters
    ----------
    demos:
        :class:`~dbnoil.data.demonstrations.Demonstrations` (uniformly sampled: resample
        recorded tracks first).
    margin, time_factor, goal_join, goals:
        The choices above.
    dt:
        The sampling time, when not ``demos.dt``.
    """
    positions = [np.asarray(z, dtype=np.float64) for z in demos.positions]
    if not positions:
        raise DataFormatError("a world needs at least one demonstration")
    step_dt = float(demos.dt if dt is None else dt)
    allz = np.concatenate(positions)
    d = allz.shape[1]
    lo, hi = allz.min(axis=0), allz.max(axis=0)
    steps = np.concatenate([np.linalg.norm(np.diff(z, axis=0), axis=1) for z in positions])
    moving = steps[steps > 0]
    typical = float(np.median(moving)) if moving.size else 0.0
    fastest = float(moving.max()) / step_dt if moving.size else 1.0
    center = 0.5 * (lo + hi)
    halves = _half_sides(positions, lo, hi, margin)
    half = float(halves.max())  # the largest half side: goal joins, the start shell
    if goals not in ("ends", "stops"):
        raise ConfigError(f"goals must be 'ends' or 'stops', got {goals!r}")
    ends = np.array([z[-1] for z in positions])
    if goals == "stops":
        stopped = [i for i, z in enumerate(positions) if _ends_by_stopping(z)]
        if stopped:
            ends = ends[stopped]
        else:
            warnings.warn(
                "goals='stops': no track ends by stopping; the goals are every track's end",
                DemonstrationsWarning,
                stacklevel=2,
            )
    join = goal_join * half
    members: list[list[int]] = []
    heads: list[np.ndarray] = []
    for i, e in enumerate(ends):
        dist = [float(np.linalg.norm(e - h)) for h in heads]
        if dist and min(dist) <= join:
            members[int(np.argmin(dist))].append(i)
        elif len(heads) < MAX_GOAL_REGIONS:
            heads.append(e)
            members.append([i])
        else:
            members[int(np.argmin(dist))].append(i)
    centres = [ends[m].mean(axis=0) for m in members]
    to_goal = np.concatenate(
        [np.linalg.norm(ends[m] - g, axis=1) for m, g in zip(members, centres, strict=True)]
    )
    radius = max(float(np.median(to_goal)), typical, 1e-9)
    starts = np.array([z[0] for z in positions])
    durations = np.array([len(z) - 1 for z in positions], dtype=float)
    max_steps = max(math.ceil(time_factor * float(durations.max())), 1)
    return WorldConfig(
        arena_half_size=tuple(float(h) for h in halves),
        goal=tuple(float(v) for v in centres[0]),
        goal_radius=radius,
        dt=step_dt,
        max_steps=max_steps,
        max_speed=max(1.5 * fastest, 1e-9),
        start_radius=(0.0, max(2 * radius, half)),
        dim=d,
        arena_center=tuple(float(v) for v in center),
        extra_goals=tuple(tuple(float(v) for v in g) for g in centres[1:]),
        start_points=tuple(tuple(float(v) for v in s) for s in starts),
        start_spread=min(typical, float(halves.min())),
    )


def world_fits(world: WorldConfig, demos: Any) -> bool:
    """Whether ``demos`` could come from ``world``: the same sampling time (to 1e-6
    relative) and every position inside its arena."""
    try:
        dt = float(demos.dt)
    except Exception:  # non-uniform sampling: not this world's demonstrations
        return False
    if abs(dt - world.dt) > 1e-6 * max(dt, world.dt):
        return False
    allz = np.concatenate([np.asarray(z, dtype=np.float64) for z in demos.positions])
    if allz.shape[1] != world.dim:
        return False
    center = np.asarray(world.arena_center)
    return bool(np.all(np.abs(allz - center) <= world.half_sizes))
