"""The goal-tracking arena: its parameters, start positions and the stop rule.

The paper's experiments (Section III-A and III-C) move an agent in a bounded plane
towards a fixed goal G. An episode ends under the paper's *Stop condition*:

* ``"outside"``: the agent left the arena, the box of half sides
  ``world.half_sizes`` around ``arena_center`` (the cube ``[-L, L]^d`` for one
  ``arena_half_size``; checked first);
* ``"success"``: the agent is within ``goal_radius`` of G (or of another goal point);
* ``"lost"``: the step count reached ``max_steps``.

:func:`classify` is that rule as a pure function, shared by the teacher
(:mod:`dbnoil.world.teacher`) and the tests; the learners' compiled episode loop and
:class:`GoalTrackingEnv` share one compiled step rule (``x + dt v`` then the stop rule,
``dbnoil._kernels.episode.advance``), so that the environment replays the loop's
episodes exactly. :class:`LearnerActionsEnv` offers the learner's own ``3^d - 1``
discrete actions (a direction times the expert's ``Psi``), for other RL libraries.
Positions have ``world.dim`` = 1, 2 or 3 coordinates.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil._kernels.params import WorldParams
from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError
from dbnoil.world.actions import OUTCOME_NAMES, classify_code, unit_directions

__all__ = [
    "DT_TOLERANCE",
    "OUTCOMES",
    "Outcome",
    "StartSampler",
    "arena_words",
    "check_expert_world",
    "classify",
    "sample_starts",
    "validate_start",
    "world_params",
]

Outcome = Literal["success", "outside", "lost", "collision"]

#: The ways an episode ends, in the order :func:`classify` tests them (``"outside"``
#: before ``"collision"``, entering one of ``world.obstacles``, before ``"success"``
#: before ``"lost"``).
OUTCOMES: tuple[str, ...] = ("outside", "collision", "success", "lost")

#: Starts are kept this fraction of the arena's half side away from its edge (on each
#: axis, of that axis's half side).
START_MARGIN_FRACTION = 0.01

#: :func:`sample_starts` gives up after this many candidates per requested start
#: (plus a fixed allowance), see its documentation.
_TRIES_PER_START = 1000
_TRIES_BASE = 10_000


def _as_world(config: Any) -> WorldConfig:
    """The world of a Config, a WorldConfig, None (the defaults) or an expert (anything with a
    ``world`` attribute that is a WorldConfig or None, as :class:`~dbnoil.expert.dbn.ExpertDBN`)."""
    if config is None:
        return WorldConfig()
    if isinstance(config, Config):
        return config.world
    if isinstance(config, WorldConfig):
        return config
    world = getattr(config, "world", _NO_WORLD)
    if world is None:
        return WorldConfig()
    if isinstance(world, WorldConfig):
        return world
    raise ConfigError(
        f"expected a Config, a WorldConfig, an expert or None, got {type(config).__name__}"
    )


_NO_WORLD = object()


def world_params(
    world: WorldConfig,
    directions: np.ndarray | None = None,
    current: Any = None,
) -> WorldParams:
    """``world`` as the compiled episode loop takes it (:class:`~dbnoil._kernels.params.WorldParams`);
    ``directions`` default to :func:`~dbnoil.world.actions.unit_directions` of ``world.dim``,
    ``current`` (a constant flow added to every learner step, ``learner.current``) to none."""
    if current is None or len(current) == 0:
        flow = np.zeros(world.dim)
    else:
        flow = _as_point(current, "learner.current", world.dim)
    if directions is None and not flow.any():
        return _cached_params(world)
    if directions is None:
        directions = unit_directions(world.dim)
    return WorldParams(
        goals=np.array(world.goals, dtype=np.float64).reshape(-1, world.dim),
        center=np.array(world.arena_center, dtype=np.float64),
        half_sizes=np.array(world.half_sizes, dtype=np.float64),
        goal_radius=float(world.goal_radius),
        max_steps=int(world.max_steps),
        dt=float(world.dt),
        directions=np.ascontiguousarray(directions, dtype=np.float64),
        current=np.ascontiguousarray(flow, dtype=np.float64),
        obstacle_centers=obstacle_centers(world),
        obstacle_radii=np.array([o[-1] for o in world.obstacles], dtype=np.float64),
    )


def obstacle_centers(world: WorldConfig) -> np.ndarray:
    """The centres of ``world.obstacles``, a float64 ``(K, dim)`` array (``(0, dim)`` when
    there are none)."""
    return np.array([o[:-1] for o in world.obstacles], dtype=np.float64).reshape(-1, world.dim)


@lru_cache(maxsize=64)
def _cached_params(world: WorldConfig) -> WorldParams:
    return world_params(world, unit_directions(world.dim))


def _as_point(value: Any, name: str, dim: int = 2) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (dim,), or raise ConfigError."""
    try:
        point = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be {dim} numbers, got {value!r}") from None
    if point.shape != (dim,):
        raise ConfigError(f"{name} must be {dim} numbers, got shape {point.shape}")
    if not np.all(np.isfinite(point)):
        raise ConfigError(f"{name} must be finite, got {point.tolist()!r}")
    return point


def validate_start(start: Any, world: WorldConfig, name: str = "start") -> np.ndarray:
    """Check a start position and return it as a new float64 array of shape (2,).

    Parameters
    ----------
    start:
        ``world.dim`` coordinates.
    world:
        The arena: every coordinate ``i`` within ``half_sizes[i]`` of ``arena_center[i]``.
    name:
        How error messages call the value.

    Raises
    ------
    ConfigError
        If ``start`` is not two finite numbers or lies outside the arena.
    """
    point = _as_point(start, name, world.dim)
    if classify(point, 0, world) == "outside":
        raise ConfigError(
            f"{name} = {point.tolist()} lies outside the arena (the {arena_words(world)} "
            f"around {list(world.arena_center)})"
        )
    return point


#: How much two sampling times may differ, relative to the larger, and still be "the same".
DT_TOLERANCE = 1e-9


def check_expert_world(
    world: WorldConfig, *, dim: int, dt: float, positions: np.ndarray, what: str = "the expert"
) -> None:
    """Check that a model of ``dim``-D motion sampled every ``dt`` s can act in ``world``.

    The one check of an expert against the world a learner or an environment uses: the
    same dimension, the same ``dt`` (within :data:`DT_TOLERANCE`, relative) and every
    cluster position inside the arena.

    Parameters
    ----------
    world:
        The world.
    dim, dt:
        The model's dimension and sampling time (s).
    positions:
        ``(M, dim)`` the model's cluster positions (the position block of its centroids).
    what:
        How the messages name the model.

    Raises
    ------
    ConfigError
        Naming both sides of the first mismatch.

    Examples
    --------
    >>> from dbnoil.config import WorldConfig
    >>> check_expert_world(WorldConfig(), dim=2, dt=0.5, positions=np.zeros((1, 2)))
    >>> check_expert_world(WorldConfig(), dim=2, dt=0.5, positions=np.array([[30.0, 0.0]]))
    Traceback (most recent call last):
    ...
    dbnoil.errors.ConfigError: the expert's clusters lie from [30.0, 0.0] to [30.0, 0.0], ...
    """
    if dim != world.dim:
        raise ConfigError(
            f"{what}'s positions have {dim} dimension(s) but the world has "
            f"world.dim = {world.dim}"
        )
    if abs(dt - world.dt) > DT_TOLERANCE * max(dt, world.dt):
        raise ConfigError(
            f"{what}'s dt ({dt:g} s) and the world's dt (world.dt = "
            f"{world.dt:g} s) differ: the learner would step at another rate than the "
            "expert's dynamics predict"
        )
    pos = np.asarray(positions, dtype=float)
    center = np.asarray(world.arena_center, dtype=float)
    if pos.size and np.any(np.abs(pos - center) > world.half_sizes * (1 + 1e-9)):
        lo, hi = pos.min(axis=0), pos.max(axis=0)
        raise ConfigError(
            f"{what}'s clusters lie from {np.round(lo, 6).tolist()} to "
            f"{np.round(hi, 6).tolist()}, outside the world's arena (the {arena_words(world)}, "
            f"world.arena_half_size, around world.arena_center = {center.tolist()}); "
            "use the expert's own world (OILLearner(expert) or dbnoil.learner.oil.default_config)"
        )


def classify(position: Any, step: int, world: WorldConfig) -> str | None:
    """Apply the paper's Stop condition (Section III-C) to one state.

    Parameters
    ----------
    position:
        The agent's position (``world.dim`` coordinates) after ``step`` steps.
    step:
        The number of steps taken so far (0 at the start of an episode).
    world:
        The arena, goal and limits.

    Returns
    -------
    str or None
        ``"outside"`` if any coordinate ``i`` is farther than ``half_sizes[i]`` from the
        arena's centre (a non-finite position counts as outside), else ``"collision"``
        if it lies in one of ``world.obstacles`` (its circle included), else ``"success"``
        if the distance to a goal is at most ``world.goal_radius``, else ``"lost"`` if
        ``step >= world.max_steps``, else ``None`` (the episode goes on). The arena's
        border itself and the goal disk's circle belong to the inside. The same rule
        as the compiled loop's (:func:`dbnoil.world.actions.classify_code`).

    Raises
    ------
    ConfigError
        If ``position`` does not have ``world.dim`` coordinates.

    Examples
    --------
    In the paper's arena (half side 25, goal radius 1.5 around the origin, 200 steps):

    >>> from dbnoil.config import WorldConfig
    >>> world = WorldConfig()
    >>> classify([0.5, 0.0], 3, world), classify([30.0, 0.0], 3, world)
    ('success', 'outside')
    >>> classify([10.0, 0.0], 200, world), classify([10.0, 0.0], 3, world) is None
    ('lost', True)
    >>> classify([7.0, 1.0], 3, WorldConfig(obstacles=[(7.0, 0.0, 3.0)]))
    'collision'
    """
    x = np.asarray(position, dtype=np.float64).ravel()
    if x.shape != (world.dim,):
        raise ConfigError(f"position must have {world.dim} coordinates, got {x.shape}")
    code = classify_code(x, int(step), world_params(world))
    return None if code == 0 else OUTCOME_NAMES[code]


def sample_starts(
    n: int,
    rng: SeedLike,
    world: WorldConfig,
    min_separation: float = 0.0,
) -> np.ndarray:
    """Draw start positions uniformly on the start annulus (shell) around the goal.

    In the plane a candidate is ``goal + r (cos a, sin a)`` with ``a ~ U[0, 2 pi)`` and
    ``r = sqrt(U[r_in^2, r_out^2])`` (uniform in area on the annulus
    ``world.start_radius``); in ``d`` dimensions ``r = U[r_in^d, r_out^d]^(1/d)`` in a
    uniform direction. With ``world.start_points`` a candidate is one of them, chosen
    uniformly, moved uniformly within ``world.start_spread``. Candidates inside a goal disk,
    outside the arena shrunk by
    ``START_MARGIN_FRACTION * half_sizes[i]`` on the sides of each axis ``i``, inside an
    obstacle (``world.obstacles``), or closer than
    ``min_separation`` to a start already accepted, are rejected.

    Parameters
    ----------
    n:
        Number of starts (``>= 0``).
    rng:
        A :class:`numpy.random.Generator` (its stream continues) or anything that
        :func:`dbnoil._core.seeding.as_generator` accepts.
    world:
        The arena, goal and start annulus.
    min_separation:
        Smallest allowed distance between any two starts (units, ``>= 0``).

    Returns
    -------
    numpy.ndarray
        Float64 array of shape ``(n, world.dim)``, in the order accepted.

    Raises
    ------
    ConfigError
        If ``n`` or ``min_separation`` is invalid, or if ``n`` starts could not be
        placed within ``10_000 + 1000 n`` candidates (the annulus inside the arena
        is too small for ``n`` starts that far apart).

    Examples
    --------
    >>> from dbnoil.config import WorldConfig
    >>> world = WorldConfig()                  # the paper's arena, starts 12 to 22 from G
    >>> starts = sample_starts(3, 0, world)
    >>> starts.shape
    (3, 2)
    >>> r = np.linalg.norm(starts - np.array(world.goal), axis=1)
    >>> bool(np.all((r >= 12) & (r <= 22)))
    True
    >>> bool(np.array_equal(starts, sample_starts(3, 0, world)))  # same seed, same bits
    True
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ConfigError(f"n must be a non-negative integer, got {n!r}")
    n = int(n)
    if not (isinstance(min_separation, (int, float)) and math.isfinite(min_separation)) or (
        min_separation < 0
    ):
        raise ConfigError(f"min_separation must be a finite number >= 0, got {min_separation!r}")
    return StartSampler(world)(n, as_generator(rng), min_separation)


class PlaneShell(NamedTuple):
    """What a compiled loop needs to draw single starts on the plane's start shell as
    :class:`StartSampler` does (:meth:`StartSampler.plane_shell`).

    Attributes
    ----------
    params:
        The kernel's floats, in this order: ``r_in^2, r_out^2``, the goal ``(x, y)``, the
        arena's centre ``(x, y)``, the start region's half sides ``(x, y)``, whether a start
        may reach a goal (1.0 or 0.0), the candidates of one draw, the most candidates.
    goals:
        ``(G, 2)`` the goals.
    goal_r2:
        The goal radius squared.
    obstacles:
        ``(K, 3)`` the obstacle disks ``(x, y, radius)``.
    """

    params: np.ndarray
    goals: np.ndarray
    goal_r2: float
    obstacles: np.ndarray


class StartSampler:
    """:func:`sample_starts` for one world, its constants computed once.

    ``StartSampler(world)(n, gen, min_separation)`` is ``sample_starts(n, gen, world,
    min_separation)`` without the argument checks: the same draws from ``gen`` and the
    same bits. A learner keeps one and draws a start per episode. One start in the
    plane's shell (the paper's case) skips the array work on the 255 candidates that
    follow the first accepted one; they are still drawn, so the stream continues
    where :func:`sample_starts` leaves it.
    """

    def __init__(self, world: WorldConfig) -> None:
        self.world = world
        self._goal = np.asarray(world.goal, dtype=np.float64)
        self._center = np.asarray(world.arena_center, dtype=np.float64)
        self._center_t = tuple(float(c) for c in world.arena_center)
        self._goals_t = tuple(tuple(float(c) for c in g) for g in world.goals)
        #: the start region's half sides, per axis
        self._bound = world.half_sizes * (1.0 - START_MARGIN_FRACTION)
        # the shell around the one goal lies outside its disk when its inner radius does
        self._may_reach_goal = bool(
            world.start_points or world.extra_goals or world.start_radius[0] <= world.goal_radius
        )
        self._plane_shell = world.dim == 2 and not world.start_points and not world.obstacles

    def __call__(
        self, n: int, gen: np.random.Generator, min_separation: float = 0.0
    ) -> np.ndarray:
        world = self.world
        out = np.empty((n, world.dim), dtype=np.float64)
        if n == 0:
            return out
        sep2 = float(min_separation) ** 2
        max_tries = self.max_tries(n)
        batch = max(256, 4 * n)
        accepted = 0
        tried = 0
        while accepted < n and tried < max_tries:
            size = min(batch, max_tries - tried)
            tried += size
            if n == 1 and self._plane_shell:
                point = self._first_in_plane_shell(gen, size)
                if point is not None:
                    out[0] = point
                    accepted = 1
                continue
            cand = _candidates(gen, size, world, self._goal)
            inside = np.all(np.abs(cand - self._center) <= self._bound, axis=1)
            if self._may_reach_goal:
                inside &= _farther_than_goals(cand, world)
            if world.obstacles:
                inside &= _clear_of_obstacles(cand, world)
            for point in cand[inside]:
                if sep2 > 0.0 and accepted > 0:
                    d2 = np.sum((out[:accepted] - point) ** 2, axis=1)
                    if np.min(d2) < sep2:
                        continue
                out[accepted] = point
                accepted += 1
                if accepted == n:
                    break
        if accepted < n:
            raise self.placement_error(n, min_separation, accepted, tried)
        return out

    @staticmethod
    def max_tries(n: int) -> int:
        """The most candidates drawn for ``n`` starts before giving up."""
        return _TRIES_BASE + _TRIES_PER_START * int(n)

    def plane_shell(self) -> PlaneShell | None:
        """What a compiled loop needs to draw single starts as :meth:`__call__` does
        (``dbnoil._kernels.batch.draw_shell_batch``), or None where the world's starts
        are not drawn on the plane's shell (3-D, 1-D, ``start_points``)."""
        world = self.world
        if world.dim != 2 or world.start_points:
            return None
        r_in, r_out = world.start_radius
        shell = np.array(
            [
                r_in**2,
                r_out**2,
                *self._goal,
                *self._center,
                *self._bound,
                float(self._may_reach_goal),
                256.0,  # the candidates of one draw for one start: max(256, 4 n)
                float(self.max_tries(1)),
            ]
        )
        goals = np.asarray(world.goals, dtype=np.float64).reshape(-1, 2)
        obstacles = np.asarray(world.obstacles, dtype=np.float64).reshape(-1, 3)
        return PlaneShell(shell, goals, float(world.goal_radius**2), obstacles)

    def placement_error(
        self, n: int, min_separation: float, accepted: int, tried: int
    ) -> ConfigError:
        """The error of ``n`` starts that could not be placed (``accepted`` of them were,
        after ``tried`` candidates)."""
        world = self.world
        where = (
            f"around the {len(world.start_points)} start points (spread {world.start_spread:g})"
            if world.start_points
            else f"on the shell start_radius={world.start_radius} around goal={world.goal}"
        )
        return ConfigError(
            f"could not place {n} start positions at least {min_separation} units apart "
            f"{where} inside the arena (half sides {_fmt(self._bound)} around "
            f"{list(world.arena_center)}): only {accepted} placed after {tried} "
            "candidates. Lower n or min_separation, or widen the start region."
        )

    def _first_in_plane_shell(
        self, gen: np.random.Generator, size: int
    ) -> tuple[float, float] | None:
        """The first accepted of ``size`` candidates of :func:`_candidates` in the plane,
        computed one by one with the same floating-point operations (the whole batch is
        drawn, and its trigonometry done on whole arrays, as there)."""
        r_in, r_out = self.world.start_radius
        radius = np.sqrt(gen.uniform(r_in**2, r_out**2, size))
        angle = gen.uniform(0.0, 2.0 * np.pi, size)
        cos, sin = np.cos(angle), np.sin(angle)
        g0, g1 = float(self._goal[0]), float(self._goal[1])
        c0, c1 = self._center_t
        b0, b1 = float(self._bound[0]), float(self._bound[1])
        r2 = self.world.goal_radius**2
        for i in range(size):
            r = radius[i]
            x = float(g0 + r * cos[i])
            y = float(g1 + r * sin[i])
            if abs(x - c0) > b0 or abs(y - c1) > b1:
                continue
            # squares as products: numpy's ** 2 is x * x, Python's float ** 2 is pow()
            if self._may_reach_goal and not all(
                (x - gx) * (x - gx) + (y - gy) * (y - gy) > r2 for gx, gy in self._goals_t
            ):
                continue
            return x, y
        return None


def _fmt(values: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(v):g}" for v in values) + ")"


def arena_words(world: WorldConfig) -> str:
    """How messages name the arena: ``"cube of half side 25"`` or ``"box of half sides
    (500, 500, 8)"``."""
    if world.is_cube:
        return f"cube of half side {float(world.half_sizes[0]):g}"
    return f"box of half sides {_fmt(world.half_sizes)}"


def _farther_than_goals(points: np.ndarray, world: WorldConfig) -> np.ndarray:
    """Whether each point lies outside every goal disk (a start must not have succeeded)."""
    goals = np.asarray(world.goals, dtype=np.float64)
    d2 = ((points[:, None, :] - goals[None, :, :]) ** 2).sum(axis=2)
    return np.all(d2 > world.goal_radius**2, axis=1)


def _clear_of_obstacles(points: np.ndarray, world: WorldConfig) -> np.ndarray:
    """Whether each point lies outside every obstacle (a start must not have collided)."""
    disks = np.asarray(world.obstacles, dtype=np.float64)
    d2 = ((points[:, None, :] - disks[None, :, :-1]) ** 2).sum(axis=2)
    return np.all(d2 > disks[None, :, -1] ** 2, axis=1)


def _candidates(
    gen: np.random.Generator, size: int, world: WorldConfig, goal: np.ndarray
) -> np.ndarray:
    """``size`` candidate starts: uniform on the shell around the goal (in area in the
    plane, in volume in 3-D, in length in 1-D), or around the world's start points."""
    d = world.dim
    if world.start_points:
        pts = np.asarray(world.start_points, dtype=np.float64)
        pick = pts[gen.integers(0, len(pts), size)]
        if world.start_spread == 0:
            return pick
        direction = gen.normal(size=(size, d))
        norm = np.linalg.norm(direction, axis=1, keepdims=True)
        direction = direction / np.where(norm > 0, norm, 1.0)
        radius = world.start_spread * gen.random(size) ** (1.0 / d)
        return pick + radius[:, None] * direction
    r_in, r_out = world.start_radius
    if d == 2:  # the paper's plane: these draws, in this order, since dbnoil 0.1
        radius = np.sqrt(gen.uniform(r_in**2, r_out**2, size))
        angle = gen.uniform(0.0, 2.0 * np.pi, size)
        return goal + radius[:, None] * np.column_stack((np.cos(angle), np.sin(angle)))
    radius = gen.uniform(r_in**d, r_out**d, size) ** (1.0 / d)
    if d == 1:
        direction = np.where(gen.random(size) < 0.5, -1.0, 1.0)[:, None]
    else:
        direction = gen.normal(size=(size, d))
        norm = np.linalg.norm(direction, axis=1, keepdims=True)
        direction = direction / np.where(norm > 0, norm, 1.0)
    return goal + radius[:, None] * direction

