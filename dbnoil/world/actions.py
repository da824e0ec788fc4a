"""The learner's discrete actions (Section II-B.2) and the episode outcomes (Section III-C).

An action is a unit direction times the magnitude ``Psi`` of the expert's activated
cluster: ``a_t = Psi * A[k]`` with ``A`` the 8 cardinal and ordinal directions in the
plane (the paper's ``A = {a_1, ..., a_8}``). :func:`unit_directions` generalises them
to the ``3^d - 1`` directions of a ``d``-dimensional grid neighbourhood.

This module is the one definition of both tables: every other module (the Q-table,
the compiled episode loop, the plots) imports them from here. :func:`classify_code` is
the stop rule of Section III-C in numpy, the readable twin of the compiled loop's.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from dbnoil._kernels.params import COLLISION, LOST, OUTSIDE, RUNNING, SUCCESS, WorldParams
from dbnoil.errors import ConfigError

__all__ = [
    "ACTION_NAMES",
    "COLLISION",
    "DIRECTIONS",
    "LOST",
    "N_ACTIONS",
    "OUTCOME_NAMES",
    "OUTSIDE",
    "RUNNING",
    "SUCCESS",
    "actuator_directions",
    "classify_code",
    "goal_distance",
    "in_obstacle",
    "unit_directions",
]

#: Number of actions in the plane.
N_ACTIONS = 8

#: The learner's 8 cardinal and ordinal unit directions (Section II-B.2), action ``k``
#: at ``k * 45`` degrees: E, NE, N, NW, W, SW, S, SE. An action moves by
#: ``dt * Psi * DIRECTIONS[k]``.
DIRECTIONS = np.array(
    [[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(N_ACTIONS)]
)
DIRECTIONS[np.abs(DIRECTIONS) < 1e-15] = 0.0
DIRECTIONS.setflags(write=False)

#: Compass names of :data:`DIRECTIONS`.
ACTION_NAMES = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")

#: Names of the outcome codes of an episode (:data:`RUNNING` ... :data:`COLLISION`, the
#: compiled loop's, defined in :mod:`dbnoil._kernels.params`), index = code.
#: ``"collision"``: the position entered an obstacle (``world.obstacles``).
OUTCOME_NAMES = ("running", "success", "lost", "outside", "collision")


def unit_directions(dim: int) -> np.ndarray:
    """The ``3^d - 1`` unit directions towards the neighbours of a grid cell in ``d`` dimensions.

    ``dim = 2`` gives :data:`DIRECTIONS` (the paper's 8, counter-clockwise from east);
    ``dim = 1`` gives ``[[1], [-1]]``; ``dim = 3`` the 26 directions of the cube's
    faces, edges and corners, each normalised to length 1.

    >>> unit_directions(3).shape
    (26, 3)
    >>> bool(np.allclose(np.linalg.norm(unit_directions(3), axis=1), 1.0))
    True
    """
    if dim == 2:
        return DIRECTIONS.copy()
    if dim == 1:
        return np.array([[1.0], [-1.0]])
    if dim == 3:
        steps = [s for s in itertools.product((1, 0, -1), repeat=3) if any(s)]
        out = np.array(steps, dtype=float)
        return out / np.linalg.norm(out, axis=1, keepdims=True)
    raise ConfigError(f"positions must have 1, 2 or 3 dimensions, got {dim!r}")


def actuator_directions(dim: int, rotation: float = 0.0) -> np.ndarray:
    """Where the learner's actions move it: :func:`unit_directions` turned by ``rotation``
    degrees counter-clockwise (``learner.action_rotation``; the plane only). No rotation
    gives :func:`unit_directions` itself, the same bits.

    >>> d = actuator_directions(2, 45.0)
    >>> bool(np.allclose(d[0], DIRECTIONS[1]))    # east now moves north-east
    True
    """
    dirs = unit_directions(dim)
    if rotation == 0.0:
        return dirs
    if dim != 2:
        raise ConfigError(
            f"learner.action_rotation is defined in the plane only, world.dim = {dim}"
        )
    a = math.radians(float(rotation))
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return np.ascontiguousarray(dirs @ rot.T)


def goal_distance(world: WorldParams, x: np.ndarray) -> float:
    """Distance from ``x`` to the nearest goal point (squares added in coordinate order)."""
    best = math.inf
    for g in world.goals:
        s = 0.0
        for i in range(x.shape[0]):
            t = float(x[i] - g[i])
            s += t * t
        best = min(best, math.sqrt(s))
    return best


def in_obstacle(world: WorldParams, x: np.ndarray) -> bool:
    """Whether ``x`` lies in one of the world's obstacles: ``sum_i (x_i - c_i)^2 <= r^2``
    for a disk (squares added in coordinate order; the circle belongs to the disk)."""
    for c, r in zip(world.obstacle_centers, world.obstacle_radii, strict=True):
        s = 0.0
        for i in range(x.shape[0]):
            t = float(x[i] - c[i])
            s += t * t
        if s <= float(r) * float(r):
            return True
    return False


def classify_code(x: np.ndarray, step: int, world: WorldParams) -> int:
    """The stop rule (:func:`dbnoil.world.arena.classify`) as an outcome code, in numpy:
    outside, then collision, then success, then lost."""
    if not np.all(np.abs(x - world.center) <= world.half_sizes):
        return OUTSIDE
    if in_obstacle(world, x):
        return COLLISION
    if goal_distance(world, x) <= world.goal_radius:
        return SUCCESS
    if step >= world.max_steps:
        return LOST
    return RUNNING
