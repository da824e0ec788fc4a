"""The methods the paper compares OIL with (Section III-C), on equal terms.

Q-learning, self-learning, IRL's two controls (a constant step cost and potential-based
distance shaping) and the OIL-Q variant as reward choices of one learner
(:mod:`~dbnoil.baselines.methods`), Maximum Entropy IRL (:mod:`~dbnoil.baselines.irl`)
and its reward variants (:mod:`~dbnoil.baselines.irl_rewards`), and the hyperparameters
every method is tuned on (:mod:`~dbnoil.baselines.hyperparameters`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "CONTROLS",
    "HYPERPARAMETERS",
    "IRL_REWARDS",
    "METHODS",
    "VARIANTS",
    "GridMDP",
    "Hyperparameters",
    "IRLResult",
    "fit_irl_reward",
    "make_learner",
    "maxent_irl",
    "method_config",
    "oil_q_reward",
    "oil_reward",
    "q_learning_reward",
    "reward_agreement",
    "self_learning_reward",
    "shaping_reward",
    "step_cost_reward",
]

_EXPORTS = {
    "CONTROLS": "dbnoil.baselines.methods",
    "IRL_REWARDS": "dbnoil.baselines.irl_rewards",
    "fit_irl_reward": "dbnoil.baselines.irl_rewards",
    "reward_agreement": "dbnoil.baselines.irl_rewards",
    "shaping_reward": "dbnoil.baselines.methods",
    "step_cost_reward": "dbnoil.baselines.methods",
    "GridMDP": "dbnoil.baselines.irl",
    "HYPERPARAMETERS": "dbnoil.baselines.hyperparameters",
    "Hyperparameters": "dbnoil.baselines.hyperparameters",
    "IRLResult": "dbnoil.baselines.irl",
    "METHODS": "dbnoil.baselines.methods",
    "VARIANTS": "dbnoil.baselines.methods",
    "make_learner": "dbnoil.baselines.methods",
    "maxent_irl": "dbnoil.baselines.irl",
    "method_config": "dbnoil.baselines.methods",
    "oil_q_reward": "dbnoil.baselines.methods",
    "oil_reward": "dbnoil.baselines.methods",
    "q_learning_reward": "dbnoil.baselines.methods",
    "self_learning_reward": "dbnoil.baselines.methods",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.baselines.hyperparameters import HYPERPARAMETERS, Hyperparameters
    from dbnoil.baselines.irl import GridMDP, IRLResult, maxent_irl
    from dbnoil.baselines.irl_rewards import IRL_REWARDS, fit_irl_reward, reward_agreement
    from dbnoil.baselines.methods import (
        CONTROLS,
        METHODS,
        VARIANTS,
        make_learner,
        method_config,
        oil_q_reward,
        oil_reward,
        q_learning_reward,
        self_learning_reward,
        shaping_reward,
        step_cost_reward,
    )
