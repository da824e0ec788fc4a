"""Gymnasium wrappers that let any agent learn from the expert DBN.

:class:`ImitationReward` replaces the environment's reward by the imitation cost of an
imitation policy (eqs. (4), (6), (7)), computed exactly as the learner's compiled
episode loop computes it, so that an agent of another library (Stable-Baselines3's PPO,
for instance) is trained on the same signal as OIL. Two reward forms:
``form="paper"`` is ``1 - cost`` per step (the reward of eq. (11)); ``form="cost"`` is
``-cost`` per step and, on leaving the arena, a penalty of the largest cost (1) for
every step left until the time limit, so that neither wandering nor leaving pays more
than reaching the goal.
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium
import numpy as np

from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.imitation_cost import CostModel
from dbnoil.learner.oil import default_config
from dbnoil.learner.rewards import POLICY_COST_COLUMN

__all__ = ["REWARD_FORMS", "ImitationReward", "RewardForm"]

#: ``"paper"``: ``1 - cost`` per step; ``"cost"``: ``-cost`` per step and an exit penalty.
RewardForm = Literal["paper", "cost"]
REWARD_FORMS: tuple[str, ...] = ("paper", "cost")


class ImitationReward(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """The imitation reward of an expert DBN on a goal-tracking environment.

    After each step from generalized state ``x~_{t-1}`` (the previous observation) with
    the applied velocity ``v`` reaching ``x_t`` (the new observation's two blocks), the
    cost is ``P_dot`` (eq. (4), ``policy="action"``), ``P_ddot`` (eq. (6), ``"state"``)
    or ``R_hat`` (eq. (7), ``"global"``), with the learner's abnormality settings
    (``config.learner``), and the reward is

    * ``form="paper"``: ``1 - cost`` (eq. (11)'s reward, in ``[0, 1]``): what OIL
      learns from. It is positive at every step, so an agent that maximises its sum
      may prefer wandering until the time limit to arriving.
    * ``form="cost"``: ``-cost`` (in ``[-1, 0]``), and on the step that leaves the arena
      or enters an obstacle (``info["outcome"]`` ``"outside"`` or ``"collision"``) also
      ``-(max_steps - step)``: the largest
      cost for every step left, so that leaving is never cheaper than staying. Reaching
      the goal ends the costs; the sum is then the negative cost of the path.

    ``info`` gains ``"p_dot"``, ``"p_ddot"``, ``"r_hat"``, ``"activated_cluster"``,
    ``"exit_penalty"`` and ``"task_reward"`` (the wrapped environment's own reward).
    The wrapper records its constructor's arguments
    (:class:`gymnasium.utils.RecordConstructorArgs`), so that Gymnasium's ``check_env``
    and ``env.spec`` can rebuild it around a ``gymnasium.make`` environment.

    Parameters
    ----------
    env:
        A :class:`~dbnoil.world.environment.GoalTrackingEnv` or
        :class:`~dbnoil.learner.environment.LearnerActionsEnv`
        (observations ``[x, v]`` of ``2 d`` numbers), possibly wrapped or made by
        ``gymnasium.make``.
    expert:
        The expert DBN.
    policy:
        ``"global"``, ``"action"`` or ``"state"`` (Section III-C.2).
    config:
        The learner's cost settings (``config.learner``); ``None``: those a learner of
        ``expert`` uses (:func:`dbnoil.learner.oil.default_config`).
    form:
        ``"paper"`` or ``"cost"``, above.

    Raises
    ------
    ConfigError
        If an option is not one of the above, or the observations are not the
        expert's generalized states.

    Examples
    --------
    >>> import gymnasium
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
    >>> env = ImitationReward(gymnasium.make("dbnoil/GoalTracking-v0"), expert, form="cost")
    >>> obs, info = env.reset(seed=0, options={"start": [10.0, 0.0]})
    >>> obs, reward, terminated, truncated, info = env.step(np.array([-1, 0], np.float32))
    >>> bool(-1.0 <= reward <= 0.0), reward == -info["r_hat"], info["task_reward"]
    (True, True, 0.0)
    """

    def __init__(
        self,
        env: gymnasium.Env,
        expert: ExpertDBN,
        policy: Literal["global", "action", "state"] = "global",
        config: Config | None = None,
        form: RewardForm = "paper",
    ) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(
            self, expert=expert, policy=policy, config=config, form=form
        )
        gymnasium.Wrapper.__init__(self, env)
        if not isinstance(expert, ExpertDBN):
            raise ConfigError(f"expert must be an ExpertDBN, got {type(expert).__name__}")
        cfg = default_config(expert) if config is None else config
        if not isinstance(cfg, Config):
            raise ConfigError(f"config must be a dbnoil.Config, got {type(cfg).__name__}")
        if policy not in POLICY_COST_COLUMN:
            raise ConfigError(
                f"policy must be one of {sorted(POLICY_COST_COLUMN)}, got {policy!r}"
            )
        if form not in REWARD_FORMS:
            raise ConfigError(f"form must be one of {list(REWARD_FORMS)}, got {form!r}")
        shape = getattr(env.observation_space, "shape", None)
        if shape != (2 * expert.dim,):
            raise ConfigError(
                f"the environment's observations must be generalized states of "
                f"{2 * expert.dim} numbers (the expert's dimension is {expert.dim}), got "
                f"shape {shape}"
            )
        lc = cfg.learner
        self.expert = expert
        self.policy = policy
        self.form: RewardForm = form
        self._column = POLICY_COST_COLUMN[policy]
        self._tables = CostModel.from_expert(
            expert,
            activation=lc.activation,
            kind=lc.abnormality,
            scale=lc.cost_scale,
            reading=lc.state_cost,
        ).tables()
        world = getattr(env.unwrapped, "world", None)
        self._max_steps = int(world.max_steps) if world is not None else cfg.world.max_steps
        self._last: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last = np.array(obs, dtype=np.float64)
        return obs, info

    @property
    def cost_column(self) -> int:
        """The column of ``(P_dot, P_ddot, R_hat)`` the reward charges (the policy's cost)."""
        return self._column

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        from dbnoil._kernels import episode as K

        if self._last is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        obs, task_reward, terminated, truncated, info = self.env.step(action)
        d = self.expert.dim
        now = np.array(obs, dtype=np.float64)
        gs = self._last
        m = int(K.nearest_center(self._tables.centers, gs))
        pc = np.zeros(3)
        K.step_costs(
            self._tables, gs, m, np.ascontiguousarray(now[d:]), np.ascontiguousarray(now[:d]),
            np.zeros(d), pc,
        )  # fmt: skip
        self._last = now
        cost = float(pc[self._column])
        penalty = 0.0
        if self.form == "paper":
            reward = 1.0 - cost
        else:
            if info.get("outcome") in ("outside", "collision"):  # a collision ends it too
                step = int(info.get("step", self._max_steps))
                penalty = float(max(self._max_steps - step, 0))
            reward = -cost - penalty
        info = {
            **info,
            "p_dot": float(pc[0]),
            "p_ddot": float(pc[1]),
            "r_hat": float(pc[2]),
            "activated_cluster": m,
            "exit_penalty": penalty,
            "task_reward": float(task_reward),
        }
        return obs, reward, terminated, truncated, info
