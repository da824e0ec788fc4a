"""The goal-tracking world: start positions, the stop rule and a Gymnasium environment.

The paper's experiments (Section III-A and III-C) move an agent in a bounded plane
towards a fixed goal G. An episode ends under the paper's *Stop condition*:

* ``"outside"``: the agent left the arena ``[-L, L]^2`` (checked first);
* ``"success"``: the agent is within ``goal_radius`` of G;
* ``"lost"``: the step count reached ``max_steps``.

:func:`classify` is that rule as a pure function, shared by
:class:`GoalTrackingEnv`, the teacher (:mod:`dbnoil.teacher`) and the learners, so
that every part of dbnoil ends episodes in the same way.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError
from dbnoil.seeding import SeedLike, as_generator

__all__ = [
    "OUTCOMES",
    "GoalTrackingEnv",
    "Outcome",
    "classify",
    "sample_starts",
    "validate_start",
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


def _as_point(value: Any, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (2,), or raise ConfigError."""
    try:
        point = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a pair of numbers (x, y), got {value!r}") from None
    if point.shape != (2,):
        raise ConfigError(f"{name} must be a pair of numbers (x, y), got shape {point.shape}")
    if not np.all(np.isfinite(point)):
        raise ConfigError(f"{name} must be finite, got {point.tolist()!r}")
    return point


def validate_start(start: Any, world: WorldConfig, name: str = "start") -> np.ndarray:
    """Check a start position and return it as a new float64 array of shape (2,).

    Parameters
    ----------
    start:
        ``(x, y)``.
    world:
        The arena: the start must satisfy ``|x|, |y| <= arena_half_size``.
    name:
        How error messages call the value.

    Raises
    ------
    ConfigError
        If ``start`` is not two finite numbers or lies outside the arena.
    """
    point = _as_point(start, name)
    if classify(point, 0, world) == "outside":
        half = world.arena_half_size
        raise ConfigError(f"{name} = {point.tolist()} lies outside the arena [-{half}, {half}]^2")
    return point


def classify(position: Any, step: int, world: WorldConfig) -> str | None:
    """Apply the paper's Stop condition (Section III-C) to one state.

    Parameters
    ----------
    position:
        The agent's position ``(x, y)`` after ``step`` steps.
    step:
        The number of steps taken so far (0 at the start of an episode).
    world:
        The arena, goal and limits.

    Returns
    -------
    str or None
        ``"outside"`` if any coordinate of ``position`` is outside ``[-L, L]``
        (a non-finite position counts as outside), else ``"success"`` if the
        distance to the goal is at most ``world.goal_radius``, else ``"lost"`` if
        ``step >= world.max_steps``, else ``None`` (the episode goes on). The
        arena's border itself and the goal disk's circle belong to the inside.
    """
    x, y = float(position[0]), float(position[1])
    half = world.arena_half_size
    if not (abs(x) <= half and abs(y) <= half):  # also catches NaN
        return "outside"
    gx, gy = world.goal
    if math.hypot(x - gx, y - gy) <= world.goal_radius:
        return "success"
    if step >= world.max_steps:
        return "lost"
    return None


def sample_starts(
    n: int,
    rng: SeedLike,
    world: WorldConfig,
    min_separation: float = 0.0,
) -> np.ndarray:
    """Draw start positions uniformly in area on the start annulus around the goal.

    A candidate is ``goal + r (cos a, sin a)`` with ``a ~ U[0, 2 pi)`` and
    ``r = sqrt(U[r_in^2, r_out^2])`` (uniform in area on the annulus
    ``world.start_radius``). Candidates outside the arena shrunk by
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
        Float64 array of shape ``(n, 2)``, in the order accepted.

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
    gen = as_generator(rng)
    out = np.empty((n, 2), dtype=np.float64)
    if n == 0:
        return out
    goal = np.asarray(world.goal, dtype=np.float64)
    r_in, r_out = world.start_radius
    bound = world.arena_half_size * (1.0 - START_MARGIN_FRACTION)
    sep2 = float(min_separation) ** 2
    max_tries = _TRIES_BASE + _TRIES_PER_START * n
    batch = max(256, 4 * n)
    accepted = 0
    tried = 0
    while accepted < n and tried < max_tries:
        size = min(batch, max_tries - tried)
        tried += size
        radius = np.sqrt(gen.uniform(r_in**2, r_out**2, size))
        angle = gen.uniform(0.0, 2.0 * np.pi, size)
        cand = goal + radius[:, None] * np.column_stack((np.cos(angle), np.sin(angle)))
        inside = np.all(np.abs(cand) <= bound, axis=1)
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
        raise ConfigError(
            f"could not place {n} start positions at least {min_separation} units apart on the "
            f"annulus start_radius={world.start_radius} around goal={world.goal} inside the arena "
            f"[-{bound:g}, {bound:g}]^2: only {accepted} placed after {tried} candidates. Lower n "
            f"or min_separation, or widen world.start_radius."
        )
    return out


# Colours of the rgb_array rendering.
_OUTSIDE_RGB = (205, 205, 205)
_ARENA_RGB = (255, 255, 255)
_BORDER_RGB = (0, 0, 0)
_GOAL_RGB = (60, 170, 60)
_PATH_RGB = (40, 90, 220)
_AGENT_RGB = (220, 40, 40)


class GoalTrackingEnv(gymnasium.Env):
    """Reach a fixed goal in a square arena with continuous velocity commands.

    The observation is the generalized state ``[x, y, vx, vy]`` (float64) of the
    paper's eq. (1): the position and the last commanded velocity after clipping
    (zero after :meth:`reset`). The action is a velocity command ``(vx, vy)`` in
    ``[-max_speed, max_speed]^2``; each step moves the position by
    ``dt * clip(action)``. Episodes end under :func:`classify`'s Stop condition:
    ``"outside"`` and ``"success"`` terminate, ``"lost"`` (``max_steps`` reached)
    truncates.

    The reward is the environment's own sparse task reward: ``+1`` on success,
    ``-1`` on going outside, ``0`` otherwise. dbnoil's learners ignore it and define
    their own rewards (imitation costs, distances, ...).

    Parameters
    ----------
    config:
        A :class:`~dbnoil.config.Config` (its ``world`` section is used), a
        :class:`~dbnoil.config.WorldConfig` or ``None`` (the defaults).
    render_mode:
        ``None`` or ``"rgb_array"`` (a 200 x 200 x 3 ``uint8`` picture of the arena,
        the goal disk, the path so far and the agent).

    Attributes
    ----------
    world : WorldConfig
        The arena, goal and limits.
    goal : numpy.ndarray
        The goal, shape (2,), read-only.
    position : numpy.ndarray
        A copy of the current position, shape (2,).
    path : numpy.ndarray
        A copy of the positions visited this episode, start included, shape (k+1, 2).
    step_count : int
        Steps taken this episode.
    outcome : str or None
        ``None`` while the episode runs, else how it ended.

    Notes
    -----
    ``info`` (from :meth:`reset` and :meth:`step`) always holds ``"distance"``
    (to the goal), ``"position"`` (a copy), ``"step"`` and ``"outcome"``.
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
        self.render_mode = render_mode
        # Real-time playback: one frame per step of dt seconds.
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.world.dt}
        goal = np.array(self.world.goal, dtype=np.float64)
        goal.setflags(write=False)
        self.goal: np.ndarray = goal
        speed = float(self.world.max_speed)
        reach = self.world.arena_half_size + speed * self.world.dt
        self._view = float(reach)  # half-width of the rendered square
        high = np.array([reach, reach, speed, speed], dtype=np.float64)
        self.observation_space = spaces.Box(-high, high, shape=(4,), dtype=np.float64)
        self.action_space = spaces.Box(-speed, speed, shape=(2,), dtype=np.float64)
        self._position: np.ndarray | None = None
        self._velocity = np.zeros(2, dtype=np.float64)
        self._path: list[np.ndarray] = []
        self.step_count: int = 0
        self.outcome: str | None = None
        self._background: np.ndarray | None = None

    # ------------------------------------------------------------------ state
    @property
    def position(self) -> np.ndarray:
        """A copy of the current position (shape (2,)); needs :meth:`reset` first."""
        return self._require_position().copy()

    @property
    def path(self) -> np.ndarray:
        """A copy of this episode's positions so far, start included (shape (k+1, 2))."""
        self._require_position()
        return np.array(self._path, dtype=np.float64)

    def _require_position(self) -> np.ndarray:
        if self._position is None:
            raise gymnasium.error.ResetNeeded("call reset() before using the environment")
        return self._position

    def _observation(self) -> np.ndarray:
        return np.concatenate((self._require_position(), self._velocity))

    def _info(self) -> dict[str, Any]:
        position = self._require_position()
        return {
            "distance": float(np.hypot(*(position - self.goal))),
            "position": position.copy(),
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
            ``{"start": (x, y)}`` fixes the start, which must lie inside the arena
            (``|x|, |y| <= arena_half_size``). Without it (or with ``None``) the start comes
            from :func:`sample_starts` with :attr:`np_random`. Other keys are an error.

        Returns
        -------
        observation, info
            ``[x, y, 0, 0]`` and the info dict (``outcome`` is ``None``).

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
            start = sample_starts(1, self.np_random, self.world)[0]
        self._position = start
        self._velocity = np.zeros(2, dtype=np.float64)
        self._path = [start.copy()]
        self.step_count = 0
        self.outcome = None
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move by ``dt * clip(action)`` and apply the Stop condition.

        Parameters
        ----------
        action:
            Velocity command ``(vx, vy)``; each component is clipped to
            ``[-max_speed, max_speed]``.

        Returns
        -------
        observation, reward, terminated, truncated, info
            See the class documentation.

        Raises
        ------
        gymnasium.error.ResetNeeded
            Before the first :meth:`reset` or after the episode ended.
        ConfigError
            If ``action`` is not two finite numbers.
        """
        position = self._require_position()
        if self.outcome is not None:
            raise gymnasium.error.ResetNeeded(
                f"the episode ended ({self.outcome!r}); call reset() before step()"
            )
        command = _as_point(action, "action")
        speed = self.world.max_speed
        velocity = np.clip(command, -speed, speed)
        self._position = position + self.world.dt * velocity
        self._velocity = velocity
        self.step_count += 1
        self._path.append(self._position.copy())
        self.outcome = classify(self._position, self.step_count, self.world)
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
        col = np.rint((points[:, 0] + view) * scale)
        row = np.rint((view - points[:, 1]) * scale)
        return np.clip(np.column_stack((row, col)), 0, size - 1).astype(np.intp)

    def _draw_background(self) -> np.ndarray:
        size = self.render_size
        view = self._view
        centres = (np.arange(size) + 0.0) * (2.0 * view / (size - 1)) - view
        xx, yy = np.meshgrid(centres, centres[::-1])
        image = np.empty((size, size, 3), dtype=np.uint8)
        image[:] = _OUTSIDE_RGB
        half = self.world.arena_half_size
        arena = (np.abs(xx) <= half) & (np.abs(yy) <= half)
        image[arena] = _ARENA_RGB
        pixel = 2.0 * view / (size - 1)
        edge = arena & ((np.abs(xx) > half - pixel) | (np.abs(yy) > half - pixel))
        image[edge] = _BORDER_RGB
        gx, gy = self.world.goal
        goal_disk = (xx - gx) ** 2 + (yy - gy) ** 2 <= max(self.world.goal_radius, pixel) ** 2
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
