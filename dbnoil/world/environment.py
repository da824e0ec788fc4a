"""The goal-tracking world as a Gymnasium environment, with continuous velocity commands.

:class:`GoalTrackingEnv` steps through the compiled step rule of the learners' episode
loop (``x + dt v``, then the stop rule of :func:`dbnoil.world.arena.classify`), so
that it replays the loop's episodes exactly; :class:`dbnoil.learner.environment.LearnerActionsEnv`
offers the learner's own discrete actions on top of it.
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError
from dbnoil.world.actions import OUTCOME_NAMES, goal_distance
from dbnoil.world.arena import StartSampler, _as_point, _as_world, validate_start, world_params

__all__ = ["GoalTrackingEnv"]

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
    step rule the learners' compiled loop uses (``dbnoil._kernels.episode.advance``).
    Episodes end under :func:`classify`'s Stop condition: ``"outside"``,
    ``"collision"`` (an obstacle entered) and ``"success"`` terminate, ``"lost"``
    (``max_steps`` reached) truncates.

    The reward is the environment's own sparse task reward: ``+1`` on success,
    ``-1`` on going outside or into an obstacle, ``0`` otherwise. dbnoil's learners ignore it and define
    their own rewards; :class:`dbnoil.learner.wrappers.ImitationReward` replaces it by the
    expert's imitation reward.

    Parameters
    ----------
    config:
        A :class:`~dbnoil.config.Config` (its ``world`` section is used), a
        :class:`~dbnoil.config.WorldConfig`, an expert
        (:class:`~dbnoil.expert.dbn.ExpertDBN`: its own world,
        :attr:`~dbnoil.expert.dbn.ExpertDBN.world`, in 1, 2 or 3 dimensions, or the
        paper's arena for a model without one) or ``None`` (the paper's arena).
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

    Raises
    ------
    ConfigError
        If ``config`` or ``render_mode`` is not one of the above.

    Notes
    -----
    ``info`` (from :meth:`reset` and :meth:`step`) always holds ``"distance"``
    (to the nearest goal), ``"position"`` (a copy), ``"velocity"``, ``"step"`` and
    ``"outcome"``.

    Examples
    --------
    Full speed towards the goal from a fixed start, in the paper's arena:

    >>> env = GoalTrackingEnv()
    >>> obs, info = env.reset(seed=0, options={"start": [10.0, 0.0]})
    >>> obs.tolist(), info["distance"]
    ([10.0, 0.0, 0.0, 0.0], 10.0)
    >>> obs, reward, terminated, truncated, info = env.step(np.array([-1.0, 0.0], np.float32))
    >>> info["distance"] < 10.0, reward, terminated
    (True, 0.0, False)

    ``gymnasium.make`` builds it too (``"dbnoil:dbnoil/GoalTracking-v0"`` imports dbnoil
    first), and an expert's own world is passed as ``config=expert``.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 2}  # noqa: RUF012

    #: Side of the rendered square picture in pixels.
    render_size: int = 200

    def __init__(
        self,
        config: Config | WorldConfig | Any = None,
        render_mode: Literal["rgb_array"] | None = None,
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
        #: The world's current (``learner.current`` of a Config; zero otherwise): it moves
        #: the agent whatever it commands.
        flow = config.learner.current if isinstance(config, Config) else ()
        self._flow = np.asarray(flow, dtype=np.float64) if flow else np.zeros(self.world.dim)
        center = np.asarray(self.world.arena_center, dtype=np.float64)
        vmax = self._velocity_bound()
        # per axis: the arena's half side and one step at the largest speed beyond it
        reach = self.world.half_sizes + vmax * self.world.dt
        self._view = float(reach.max())  # half-width of the rendered square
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

    @property
    def current(self) -> np.ndarray:
        """The world's current (``learner.current``; zero without one), added to every move."""
        return self._flow.copy()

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
        from dbnoil._kernels import episode as K

        position = self._require_position()
        if self.outcome is not None:
            raise gymnasium.error.ResetNeeded(
                f"the episode ended ({self.outcome!r}); call reset() before step()"
            )
        velocity = self._velocity_of(action) + self._flow
        new = np.empty_like(position)
        code = K.advance(self._params, position, velocity, self.step_count + 1, new)
        self._position = new
        self._velocity = velocity
        self.step_count += 1
        self._path.append(new.copy())
        self.outcome = None if code == 0 else OUTCOME_NAMES[code]
        terminated = self.outcome in ("success", "outside", "collision")
        truncated = self.outcome == "lost"
        reward = {"success": 1.0, "outside": -1.0, "collision": -1.0}.get(self.outcome or "", 0.0)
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
        hx, hy = (float(h) for h in self.world.half_sizes)
        cx, cy = self.world.arena_center
        xx, yy = xx + cx, yy + cy
        arena = (np.abs(xx - cx) <= hx) & (np.abs(yy - cy) <= hy)
        image[arena] = _ARENA_RGB
        pixel = 2.0 * view / (size - 1)
        edge = arena & ((np.abs(xx - cx) > hx - pixel) | (np.abs(yy - cy) > hy - pixel))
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
