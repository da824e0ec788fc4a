"""The goal-tracking world: start positions, the stop rule and a Gymnasium environment.

The paper's experiments (Section III-A and III-C) move an agent in a bounded plane
towards a fixed goal G. An episode ends under the paper's *Stop condition*:

* ``"outside"``: the agent left the arena, the cube ``[-L, L]^d`` around
  ``arena_center`` (checked first);
* ``"success"``: the agent is within ``goal_radius`` of G (or of another goal point);
* ``"lost"``: the step count reached ``max_steps``.

:func:`classify` is that rule as a pure function, shared by the teacher
(:mod:`dbnoil.teacher`) and the tests; the learners' compiled episode loop and
:class:`GoalTrackingEnv` share one compiled step rule (``x + dt v`` then the stop rule,
``dbnoil._episode_kernel.advance``), so that the environment replays the loop's
episodes exactly. :class:`LearnerActionsEnv` offers the learner's own ``3^d - 1``
discrete actions (a direction times the expert's ``Psi``), for other RL libraries.
Positions have ``world.dim`` = 1, 2 or 3 coordinates.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from dbnoil.actions import OUTCOME_NAMES, classify_code, unit_directions
from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError
from dbnoil.kernel_params import WorldParams
from dbnoil.seeding import SeedLike, as_generator

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.dbn import ExpertDBN

__all__ = [
    "OUTCOMES",
    "GoalTrackingEnv",
    "LearnerActionsEnv",
    "Outcome",
    "StartSampler",
    "classify",
    "sample_starts",
    "validate_start",
    "world_fits",
    "world_from_demonstrations",
    "world_params",
]

Outcome = Literal["success", "outside", "lost"]

#: The three ways an episode ends, in the order :func:`classify` tests them
#: (``"outside"`` before ``"success"`` before ``"lost"``).
OUTCOMES: tuple[str, ...] = ("outside", "success", "lost")

#: Starts are kept this fraction of ``arena_half_size`` away from the arena's edge.
START_MARGIN_FRACTION = 0.01

#: :func:`sample_starts` gives up after this many candidates per requested start
#: (plus a fixed allowance), see its documentation.
_TRIES_PER_START = 1000
_TRIES_BASE = 10_000


def _as_world(config: Config | WorldConfig | None) -> WorldConfig:
    if config is None:
        return WorldConfig()
    if isinstance(config, Config):
        return config.world
    if isinstance(config, WorldConfig):
        return config
    raise ConfigError(f"expected a Config, a WorldConfig or None, got {type(config).__name__}")


def world_params(world: WorldConfig, directions: np.ndarray | None = None) -> WorldParams:
    """``world`` as the compiled episode loop takes it (:class:`~dbnoil.kernel_params.WorldParams`);
    ``directions`` default to :func:`~dbnoil.actions.unit_directions` of ``world.dim``."""
    if directions is None:
        return _cached_params(world)
    return WorldParams(
        goals=np.array(world.goals, dtype=np.float64).reshape(-1, world.dim),
        center=np.array(world.arena_center, dtype=np.float64),
        half_size=float(world.arena_half_size),
        goal_radius=float(world.goal_radius),
        max_steps=int(world.max_steps),
        dt=float(world.dt),
        directions=np.ascontiguousarray(directions, dtype=np.float64),
    )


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
        The arena: every coordinate within ``arena_half_size`` of ``arena_center``.
    name:
        How error messages call the value.

    Raises
    ------
    ConfigError
        If ``start`` is not two finite numbers or lies outside the arena.
    """
    point = _as_point(start, name, world.dim)
    if classify(point, 0, world) == "outside":
        half = world.arena_half_size
        raise ConfigError(
            f"{name} = {point.tolist()} lies outside the arena (the cube of half side {half:g} "
            f"around {list(world.arena_center)})"
        )
    return point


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
        ``"outside"`` if any coordinate is farther than ``arena_half_size`` from the
        arena's centre (a non-finite position counts as outside), else ``"success"``
        if the distance to a goal is at most ``world.goal_radius``, else ``"lost"`` if
        ``step >= world.max_steps``, else ``None`` (the episode goes on). The arena's
        border itself and the goal disk's circle belong to the inside. The same rule
        as the compiled loop's (:func:`dbnoil.actions.classify_code`).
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
    ``START_MARGIN_FRACTION * arena_half_size`` on every side, or closer than
    ``min_separation`` to a start already accepted, are rejected.

    Parameters
    ----------
    n:
        Number of starts (``>= 0``).
    rng:
        A :class:`numpy.random.Generator` (its stream continues) or anything that
        :func:`dbnoil.seeding.as_generator` accepts.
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
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ConfigError(f"n must be a non-negative integer, got {n!r}")
    n = int(n)
    if not (isinstance(min_separation, (int, float)) and math.isfinite(min_separation)) or (
        min_separation < 0
    ):
        raise ConfigError(f"min_separation must be a finite number >= 0, got {min_separation!r}")
    return StartSampler(world)(n, as_generator(rng), min_separation)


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
        self._bound = world.arena_half_size * (1.0 - START_MARGIN_FRACTION)
        # the shell around the one goal lies outside its disk when its inner radius does
        self._may_reach_goal = bool(
            world.start_points or world.extra_goals or world.start_radius[0] <= world.goal_radius
        )
        self._plane_shell = world.dim == 2 and not world.start_points

    def __call__(
        self, n: int, gen: np.random.Generator, min_separation: float = 0.0
    ) -> np.ndarray:
        world = self.world
        out = np.empty((n, world.dim), dtype=np.float64)
        if n == 0:
            return out
        sep2 = float(min_separation) ** 2
        max_tries = _TRIES_BASE + _TRIES_PER_START * n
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
            where = (
                f"around the {len(world.start_points)} start points (spread {world.start_spread:g})"
                if world.start_points
                else f"on the shell start_radius={world.start_radius} around goal={world.goal}"
            )
            raise ConfigError(
                f"could not place {n} start positions at least {min_separation} units apart "
                f"{where} inside the arena (half side {self._bound:g} around "
                f"{list(world.arena_center)}): only {accepted} placed after {tried} "
                "candidates. Lower n or min_separation, or widen the start region."
            )
        return out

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
        bound = self._bound
        r2 = self.world.goal_radius**2
        for i in range(size):
            r = radius[i]
            x = float(g0 + r * cos[i])
            y = float(g1 + r * sin[i])
            if abs(x - c0) > bound or abs(y - c1) > bound:
                continue
            # squares as products: numpy's ** 2 is x * x, Python's float ** 2 is pow()
            if self._may_reach_goal and not all(
                (x - gx) * (x - gx) + (y - gy) * (y - gy) > r2 for gx, gy in self._goals_t
            ):
                continue
            return x, y
        return None


def _farther_than_goals(points: np.ndarray, world: WorldConfig) -> np.ndarray:
    """Whether each point lies outside every goal disk (a start must not have succeeded)."""
    goals = np.asarray(world.goals, dtype=np.float64)
    d2 = ((points[:, None, :] - goals[None, :, :]) ** 2).sum(axis=2)
    return np.all(d2 > world.goal_radius**2, axis=1)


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


# Colours of the rgb_array rendering.
_OUTSIDE_RGB = (205, 205, 205)
_ARENA_RGB = (255, 255, 255)
_BORDER_RGB = (0, 0, 0)
_GOAL_RGB = (60, 170, 60)
_PATH_RGB = (40, 90, 220)
_AGENT_RGB = (220, 40, 40)


class GoalTrackingEnv(gymnasium.Env):
    """Reach a fixed goal in a cubic arena with continuous velocity commands.

    The observation is the generalized state ``[x, v]`` (float64, ``2 d`` numbers) of
    the paper's eq. (1): the position and the last velocity (zero after
    :meth:`reset`). The action is a velocity command as a fraction of
    ``world.max_speed`` per axis, a float32 box ``[-1, 1]^d`` (the normalised,
    symmetric box that Gymnasium's and Stable-Baselines3's checkers ask for); each
    step moves the position by ``dt * max_speed * clip(action, -1, 1)`` through the
    step rule the learners' compiled loop uses (``dbnoil._episode_kernel.advance``).
    Episodes end under :func:`classify`'s Stop condition: ``"outside"`` and
    ``"success"`` terminate, ``"lost"`` (``max_steps`` reached) truncates.

    The reward is the environment's own sparse task reward: ``+1`` on success,
    ``-1`` on going outside, ``0`` otherwise. dbnoil's learners ignore it and define
    their own rewards; :class:`dbnoil.wrappers.ImitationReward` replaces it by the
    expert's imitation reward.

    Parameters
    ----------
    config:
        A :class:`~dbnoil.config.Config` (its ``world`` section is used), a
        :class:`~dbnoil.config.WorldConfig` or ``None`` (the defaults).
    render_mode:
        ``None`` or ``"rgb_array"`` (in the plane only: a 200 x 200 x 3 ``uint8``
        picture of the arena, the goal disk, the path so far and the agent).

    Attributes
    ----------
    world : WorldConfig
        The arena, goal and limits.
    goal : numpy.ndarray
        The goal, shape (d,), read-only.
    position : numpy.ndarray
        A copy of the current position, shape (d,).
    path : numpy.ndarray
        A copy of the positions visited this episode, start included, shape (k+1, d).
    step_count : int
        Steps taken this episode.
    outcome : str or None
        ``None`` while the episode runs, else how it ended.

    Notes
    -----
    ``info`` (from :meth:`reset` and :meth:`step`) always holds ``"distance"``
    (to the nearest goal), ``"position"`` (a copy), ``"velocity"``, ``"step"`` and
    ``"outcome"``.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 2}  # noqa: RUF012

    #: Side of the rendered square picture in pixels.
    render_size: int = 200

    def __init__(
        self,
        config: Config | WorldConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        self.world: WorldConfig = _as_world(config)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if render_mode is not None and self.world.dim != 2:
            raise ConfigError(f"rendering is for the plane only; world.dim = {self.world.dim}")
        self.render_mode = render_mode
        # Real-time playback: one frame per step of dt seconds.
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.world.dt}
        d = self.world.dim
        goal = np.array(self.world.goal, dtype=np.float64)
        goal.setflags(write=False)
        self.goal: np.ndarray = goal
        self._params = world_params(self.world)
        speed = float(self.world.max_speed)
        reach = self.world.arena_half_size + speed * self.world.dt
        self._view = float(reach)  # half-width of the rendered square
        center = np.asarray(self.world.arena_center, dtype=np.float64)
        vmax = self._velocity_bound()
        reach = self.world.arena_half_size + vmax * self.world.dt
        self._view = float(reach)
        low = np.concatenate([center - reach, np.full(d, -vmax)])
        high = np.concatenate([center + reach, np.full(d, vmax)])
        self.observation_space = spaces.Box(low, high, shape=(2 * d,), dtype=np.float64)
        self.action_space = self._make_action_space()
        self._position: np.ndarray | None = None
        self._velocity = np.zeros(d, dtype=np.float64)
        self._path: list[np.ndarray] = []
        self.step_count: int = 0
        self.outcome: str | None = None
        self._background: np.ndarray | None = None

    def _make_action_space(self) -> spaces.Space:
        d = self.world.dim
        return spaces.Box(-1.0, 1.0, shape=(d,), dtype=np.float32)

    def _velocity_bound(self) -> float:
        """The largest velocity component an action can command."""
        return float(self.world.max_speed)

    def _velocity_of(self, action: Any) -> np.ndarray:
        """The velocity an action commands (a fraction of ``max_speed`` per axis)."""
        command = _as_point(action, "action", self.world.dim)
        return self.world.max_speed * np.clip(command, -1.0, 1.0)

    # ------------------------------------------------------------------ state
    @property
    def position(self) -> np.ndarray:
        """A copy of the current position (shape (d,)); needs :meth:`reset` first."""
        return self._require_position().copy()

    @property
    def path(self) -> np.ndarray:
        """A copy of this episode's positions so far, start included (shape (k+1, d))."""
        self._require_position()
        return np.array(self._path, dtype=np.float64)

    def _require_position(self) -> np.ndarray:
        if self._position is None:
            raise gymnasium.error.ResetNeeded("call reset() before using the environment")
        return self._position

    def _observation(self) -> np.ndarray:
        return np.concatenate((self._require_position(), self._velocity))

    def _info(self) -> dict[str, Any]:
        from dbnoil.actions import goal_distance

        position = self._require_position()
        return {
            "distance": goal_distance(self._params, position),
            "position": position.copy(),
            "velocity": self._velocity.copy(),
            "step": self.step_count,
            "outcome": self.outcome,
        }

    # ------------------------------------------------------------------- API
    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        Parameters
        ----------
        seed:
            Reseeds :attr:`np_random` (Gymnasium's convention); ``None`` keeps its stream.
        options:
            ``{"start": point}`` fixes the start (``world.dim`` coordinates), which must
            lie inside the arena. Without it (or with ``None``) the start comes from
            :func:`sample_starts` with :attr:`np_random`. Other keys are an error.

        Returns
        -------
        observation, info
            ``[x, 0]`` and the info dict (``outcome`` is ``None``).

        Raises
        ------
        ConfigError
            On an unknown option or an invalid start.
        """
        super().reset(seed=seed)
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise ConfigError(f"options must be a dict or None, got {type(options).__name__}")
        unknown = set(options) - {"start"}
        if unknown:
            raise ConfigError(f"unknown reset option(s) {sorted(unknown)}; known: ['start']")
        if options.get("start") is not None:
            start = validate_start(options["start"], self.world, "options['start']")
        else:
            sampler = getattr(self, "_start_sampler", None)
            if sampler is None or sampler.world is not self.world:
                sampler = self._start_sampler = StartSampler(self.world)
            start = sampler(1, self.np_random)[0]  # sample_starts(1, ...)'s start and bits
        self._position = start
        self._velocity = np.zeros(self.world.dim, dtype=np.float64)
        self._path = [start.copy()]
        self.step_count = 0
        self.outcome = None
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move by ``dt`` times the commanded velocity and apply the Stop condition.

        Parameters
        ----------
        action:
            See :attr:`action_space` (the class documentation).

        Returns
        -------
        observation, reward, terminated, truncated, info
            See the class documentation.

        Raises
        ------
        gymnasium.error.ResetNeeded
            Before the first :meth:`reset` or after the episode ended.
        ConfigError
            If ``action`` is not a valid action.
        """
        from dbnoil import _episode_kernel as K

        position = self._require_position()
        if self.outcome is not None:
            raise gymnasium.error.ResetNeeded(
                f"the episode ended ({self.outcome!r}); call reset() before step()"
            )
        velocity = self._velocity_of(action)
        new = np.empty_like(position)
        code = K.advance(self._params, position, velocity, self.step_count + 1, new)
        self._position = new
        self._velocity = velocity
        self.step_count += 1
        self._path.append(new.copy())
        self.outcome = None if code == 0 else OUTCOME_NAMES[code]
        terminated = self.outcome in ("success", "outside")
        truncated = self.outcome == "lost"
        reward = {"success": 1.0, "outside": -1.0}.get(self.outcome or "", 0.0)
        return self._observation(), reward, bool(terminated), bool(truncated), self._info()

    # ---------------------------------------------------------------- render
    def _to_pixels(self, points: np.ndarray) -> np.ndarray:
        """World coordinates (k, 2) -> integer pixel (row, col) pairs (k, 2), clipped."""
        size = self.render_size
        view = self._view
        scale = (size - 1) / (2.0 * view)
        cx, cy = self.world.arena_center
        col = np.rint((points[:, 0] - cx + view) * scale)
        row = np.rint((view - (points[:, 1] - cy)) * scale)
        return np.clip(np.column_stack((row, col)), 0, size - 1).astype(np.intp)

    def _draw_background(self) -> np.ndarray:
        size = self.render_size
        view = self._view
        centres = (np.arange(size) + 0.0) * (2.0 * view / (size - 1)) - view
        xx, yy = np.meshgrid(centres, centres[::-1])
        image = np.empty((size, size, 3), dtype=np.uint8)
        image[:] = _OUTSIDE_RGB
        half = self.world.arena_half_size
        cx, cy = self.world.arena_center
        xx, yy = xx + cx, yy + cy
        arena = (np.abs(xx - cx) <= half) & (np.abs(yy - cy) <= half)
        image[arena] = _ARENA_RGB
        pixel = 2.0 * view / (size - 1)
        edge = arena & ((np.abs(xx - cx) > half - pixel) | (np.abs(yy - cy) > half - pixel))
        image[edge] = _BORDER_RGB
        goal_disk = np.zeros_like(arena)
        for gx, gy in self.world.goals:
            goal_disk |= (xx - gx) ** 2 + (yy - gy) ** 2 <= max(self.world.goal_radius, pixel) ** 2
        image[goal_disk] = _GOAL_RGB
        image.setflags(write=False)
        return image

    def render(self) -> np.ndarray | None:
        """Return an RGB picture (``render_size`` square, ``uint8``) or ``None``.

        Grey outside the arena, white inside with a black border, the goal disk in
        green, the path so far in blue and the agent in red. Returns ``None`` when
        ``render_mode`` is ``None``.
        """
        if self.render_mode is None:
            return None
        if self._background is None:
            self._background = self._draw_background()
        image = self._background.copy()
        if self._position is None:
            return image
        path = np.array(self._path, dtype=np.float64)
        path = np.where(np.isfinite(path), path, 0.0)
        if len(path) > 1:
            a, b = path[:-1], path[1:]
            view = self._view
            pixels_per_unit = (self.render_size - 1) / (2.0 * view)
            counts = np.ceil(np.max(np.abs(b - a), axis=1) * pixels_per_unit).astype(np.intp) + 1
            seg = np.repeat(np.arange(len(a)), counts)
            offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            frac = offsets / np.maximum(counts[seg] - 1, 1)
            points = a[seg] + frac[:, None] * (b[seg] - a[seg])
            rc = self._to_pixels(points)
            image[rc[:, 0], rc[:, 1]] = _PATH_RGB
        r, c = self._to_pixels(path[-1:])[0]
        image[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = _AGENT_RGB
        return image

    def close(self) -> None:
        """Release nothing (no window is ever opened); safe to call twice."""
        self._background = None


class LearnerActionsEnv(GoalTrackingEnv):
    """:class:`GoalTrackingEnv` with the OIL learner's own discrete actions.

    Action ``k`` of ``Discrete(3^d - 1)`` moves along the unit direction
    ``unit_directions(d)[k]`` (the paper's 8 in the plane, E, NE, N, ...) at the speed
    ``Psi = ||xidot_m||`` of the expert's cluster activated for the current generalized
    state (eqs. 5 and Section II-B.2), exactly as the learner's episode loop does, so
    that a learner's episodes replay here step for step and other RL libraries act in
    the learner's action space.

    Parameters
    ----------
    expert:
        The expert DBN (its cluster speeds and centroids; ``config.learner.activation``
        chooses how eq. 5 activates).
    config:
        A :class:`~dbnoil.config.Config` (world and learner sections) or ``None``.
    render_mode:
        As :class:`GoalTrackingEnv`.
    """

    def __init__(
        self, expert: ExpertDBN, config: Config | None = None, render_mode: str | None = None
    ) -> None:
        from dbnoil.imitation_cost import CostModel

        cfg = Config() if config is None else config
        if not isinstance(cfg, Config):
            raise ConfigError(f"config must be a dbnoil.Config, got {type(cfg).__name__}")
        if expert.dim != cfg.world.dim:
            raise ConfigError(
                f"the expert's positions have {expert.dim} dimension(s) but the world has "
                f"world.dim = {cfg.world.dim}"
            )
        self.expert = expert
        self.directions = unit_directions(cfg.world.dim)
        lc = cfg.learner
        self.costs = CostModel.from_expert(
            expert, activation=lc.activation, kind=lc.abnormality, scale=lc.cost_scale
        )
        super().__init__(cfg, render_mode)

    def _make_action_space(self) -> spaces.Space:
        return spaces.Discrete(self.directions.shape[0])

    def _velocity_bound(self) -> float:
        return float(np.max(self.costs.speeds)) if self.costs.speeds.size else 0.0

    def activated_cluster(self) -> int:
        """Eq. (5) for the current generalized state, as the learner's loop finds it."""
        from dbnoil import _episode_kernel as K

        return int(K.nearest_center(self.costs.centers, self._observation()))

    def _velocity_of(self, action: Any) -> np.ndarray:
        if not self.action_space.contains(action) and not (
            isinstance(action, (int, np.integer)) and 0 <= int(action) < self.action_space.n
        ):
            raise ConfigError(
                f"action must be an integer in 0..{self.action_space.n - 1}, got {action!r}"
            )
        psi = self.costs.speeds[self.activated_cluster()]
        return psi * self.directions[int(action)]


#: :func:`world_from_demonstrations`: at most this many goal regions.
MAX_GOAL_REGIONS = 20


def world_from_demonstrations(
    demos: Any,
    *,
    margin: float = 0.1,
    time_factor: float = 1.5,
    goal_join: float = 0.1,
    dt: float | None = None,
) -> WorldConfig:
    """The world that recorded demonstrations imply (issue 9's "a world from the data").

    * ``dt``: the demonstrations' sampling time (``demos.dt``);
    * ``dim`` and the arena: the cube around the middle of the data's bounding box whose
      half side is the box's largest half side times ``1 + margin``, plus one typical
      step;
    * starts: the demonstrations' first positions (``start_points``), spread by the
      median distance between consecutive samples;
    * goal regions: the last positions, joined greedily into at most
      :data:`MAX_GOAL_REGIONS` regions (an end within ``goal_join`` of the arena's half
      side of a region's first end joins it); the goals are the regions' means and
      ``goal_radius`` the median distance of an end to its region's goal (at least one
      typical step), so that half the demonstrations end inside a goal disk;
    * the time limit: ``time_factor`` times the longest demonstration's duration;
    * ``max_speed`` (the continuous environment's bound): 1.5 times the fastest step.

    Parameters
    ----------
    demos:
        :class:`~dbnoil.demonstrations.Demonstrations` (uniformly sampled: resample
        recorded tracks first).
    margin, time_factor, goal_join:
        The choices above.
    dt:
        The sampling time, when not ``demos.dt``.
    """
    positions = [np.asarray(z, dtype=np.float64) for z in demos.positions]
    if not positions:
        from dbnoil.errors import DataFormatError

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
    half = float(np.max(0.5 * (hi - lo))) * (1.0 + margin) + typical
    half = max(half, 10 * typical, 1e-9)
    ends = np.array([z[-1] for z in positions])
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
    goals = [ends[m].mean(axis=0) for m in members]
    to_goal = np.concatenate(
        [np.linalg.norm(ends[m] - g, axis=1) for m, g in zip(members, goals, strict=True)]
    )
    radius = max(float(np.median(to_goal)), typical, 1e-9)
    starts = np.array([z[0] for z in positions])
    durations = np.array([len(z) - 1 for z in positions], dtype=float)
    max_steps = max(math.ceil(time_factor * float(durations.max())), 1)
    return WorldConfig(
        arena_half_size=half,
        goal=tuple(float(v) for v in goals[0]),
        goal_radius=radius,
        dt=step_dt,
        max_steps=max_steps,
        max_speed=max(1.5 * fastest, 1e-9),
        start_radius=(0.0, max(2 * radius, half)),
        dim=d,
        arena_center=tuple(float(v) for v in center),
        extra_goals=tuple(tuple(float(v) for v in g) for g in goals[1:]),
        start_points=tuple(tuple(float(v) for v in s) for s in starts),
        start_spread=typical,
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
    return bool(np.all(np.abs(allz - center) <= world.arena_half_size))
