"""Gymnasium wrappers that let any agent learn from the expert DBN.

:class:`ImitationReward` replaces the environment's reward by the OIL reward ``1 - cost``
of an imitation policy (eqs. (4), (6), (7)), computed exactly as the learner's compiled
episode loop computes it, so that an agent of another library (Stable-Baselines3's PPO,
for instance) is trained on the same signal as OIL::

    import dbnoil
    from dbnoil.world.arena import LearnerActionsEnv
    from dbnoil.learner.wrappers import ImitationReward

    expert = dbnoil.ExpertDBN.load("models/expert_default.npz")
    env = ImitationReward(LearnerActionsEnv(expert), expert, policy="global")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(3)
    info["r_hat"], info["task_reward"]
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium
import numpy as np

from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.imitation_cost import CostModel
from dbnoil.learner.rewards import POLICY_COST_COLUMN

__all__ = ["ImitationReward"]


class ImitationReward(gymnasium.Wrapper):
    """The imitation reward of an expert DBN on a goal-tracking environment.

    After each step from generalized state ``x~_{t-1}`` (the previous observation) with
    the applied velocity ``v`` reaching ``x_t`` (the new observation's two blocks), the
    reward is ``1 - cost`` where the cost is ``P_dot`` (eq. (4), ``policy="action"``),
    ``P_ddot`` (eq. (6), ``"state"``) or ``R_hat`` (eq. (7), ``"global"``), with the
    learner's abnormality settings (``config.learner``). ``info`` gains ``"p_dot"``,
    ``"p_ddot"``, ``"r_hat"``, ``"activated_cluster"`` and ``"task_reward"`` (the
    wrapped environment's own reward).

    Parameters
    ----------
    env:
        A :class:`~dbnoil.world.environment.GoalTrackingEnv` or
        :class:`~dbnoil.learner.environment.LearnerActionsEnv`
        (observations ``[x, v]`` of ``2 d`` numbers), possibly wrapped.
    expert:
        The expert DBN.
    policy:
        ``"global"``, ``"action"`` or ``"state"`` (Section III-C.2).
    config:
        The learner's cost settings (``config.learner``); the defaults when ``None``.
    """

    def __init__(
        self,
        env: gymnasium.Env,
        expert: ExpertDBN,
        policy: Literal["global", "action", "state"] = "global",
        config: Config | None = None,
    ) -> None:
        super().__init__(env)
        cfg = Config() if config is None else config
        if not isinstance(cfg, Config):
            raise ConfigError(f"config must be a dbnoil.Config, got {type(cfg).__name__}")
        if policy not in POLICY_COST_COLUMN:
            raise ConfigError(
                f"policy must be one of {sorted(POLICY_COST_COLUMN)}, got {policy!r}"
            )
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
        self._column = POLICY_COST_COLUMN[policy]
        self._tables = CostModel.from_expert(
            expert,
            activation=lc.activation,
            kind=lc.abnormality,
            scale=lc.cost_scale,
            reading=lc.state_cost,
        ).tables()
        self._last: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last = np.array(obs, dtype=np.float64)
        return obs, info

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
        info = {
            **info,
            "p_dot": float(pc[0]),
            "p_ddot": float(pc[1]),
            "r_hat": float(pc[2]),
            "activated_cluster": m,
            "task_reward": float(task_reward),
        }
        return obs, 1.0 - float(pc[self._column]), terminated, truncated, info
