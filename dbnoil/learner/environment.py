"""The goal-tracking environment with the OIL learner's own discrete actions.

:class:`LearnerActionsEnv` is :class:`dbnoil.world.environment.GoalTrackingEnv` whose
action ``k`` is the learner's direction ``k`` at the speed of the expert's activated
cluster (Section II-B.2), so that other RL libraries act in the learner's action space
and a learner's episodes replay here step for step.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.imitation_cost import CostModel
from dbnoil.learner.oil import default_config
from dbnoil.world.actions import actuator_directions, unit_directions
from dbnoil.world.arena import check_expert_world
from dbnoil.world.environment import GoalTrackingEnv

__all__ = ["LearnerActionsEnv"]


class LearnerActionsEnv(GoalTrackingEnv):
    """:class:`GoalTrackingEnv` with the OIL learner's own discrete actions.

    Action ``k`` of ``Discrete(3^d - 1)`` moves along the unit direction
    ``unit_directions(d)[k]`` (the paper's 8 in the plane, E, NE, N, ...) at the speed
    ``Psi = ||xidot_m||`` of the expert's cluster activated for the current generalized
    state (eq. (5) and Section II-B.2), exactly as the learner's episode loop does, so
    that a learner's episodes replay here step for step and other RL libraries act in
    the learner's action space.

    Parameters
    ----------
    expert:
        The expert DBN (its cluster speeds and centroids; ``config.learner.activation``
        chooses how eq. (5) activates).
    config:
        A :class:`~dbnoil.config.Config` (world and learner sections), or ``None``: the
        configuration a learner of ``expert`` uses by default
        (:func:`dbnoil.learner.oil.default_config`: the expert's own world, in 1, 2 or 3
        dimensions, and the paper's arena for the simulated teacher).
    render_mode:
        As :class:`GoalTrackingEnv`.

    Raises
    ------
    ConfigError
        If the world's dimension or ``dt`` is not the expert's, or its arena does not
        hold the expert's clusters (:func:`dbnoil.world.arena.check_expert_world`).

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
    >>> env = LearnerActionsEnv(expert)
    >>> env.action_space
    Discrete(8)
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(0)
    >>> obs.shape, info["step"]
    ((4,), 1)
    """

    def __init__(
        self, expert: ExpertDBN, config: Config | None = None, render_mode: Literal["rgb_array"] | None = None
    ) -> None:
        if not isinstance(expert, ExpertDBN):
            raise ConfigError(f"expert must be an ExpertDBN, got {type(expert).__name__}")
        cfg = default_config(expert) if config is None else config
        if not isinstance(cfg, Config):
            raise ConfigError(f"config must be a dbnoil.Config, got {type(cfg).__name__}")
        check_expert_world(
            cfg.world, dim=expert.dim, dt=expert.dt, positions=expert.means[:, : expert.dim]
        )
        self.expert = expert
        self.directions = unit_directions(cfg.world.dim)
        #: Where the actions move the learner (its actuators; the world's current is added
        #: by the step rule of :class:`~dbnoil.world.environment.GoalTrackingEnv`).
        self._actuators = actuator_directions(cfg.world.dim, cfg.learner.action_rotation)
        lc = cfg.learner
        self.costs = CostModel.from_expert(
            expert, activation=lc.activation, kind=lc.abnormality, scale=lc.cost_scale
        )
        super().__init__(cfg, render_mode)

    @property
    def actuators(self) -> np.ndarray:
        """``(A, d)`` where each action moves the learner (its directions, turned by
        ``learner.action_rotation``)."""
        return self._actuators.copy()

    def _make_action_space(self) -> spaces.Space:
        return spaces.Discrete(self.directions.shape[0])

    def _velocity_bound(self) -> float:
        return float(np.max(self.costs.speeds)) if self.costs.speeds.size else 0.0

    def activated_cluster(self) -> int:
        """eq. (5) for the current generalized state, as the learner's loop finds it."""
        from dbnoil._kernels import episode as K

        return int(K.nearest_center(self.costs.centers, self._observation()))

    def _velocity_of(self, action: Any) -> np.ndarray:
        if not self.action_space.contains(action) and not (
            isinstance(action, (int, np.integer)) and 0 <= int(action) < self.action_space.n
        ):
            raise ConfigError(
                f"action must be an integer in 0..{self.action_space.n - 1}, got {action!r}"
            )
        psi = self.costs.speeds[self.activated_cluster()]
        return psi * self._actuators[int(action)]
