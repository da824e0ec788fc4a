"""The online phase (Section II-B): the OIL learner and what it is made of.

The imitation costs (:mod:`~dbnoil.learner.imitation_cost`, eqs. (4), (6), (7)), the
rewards (:mod:`~dbnoil.learner.rewards`), the Q-table and its update
(:mod:`~dbnoil.learner.qtable`, eqs. (9), (11)), one episode
(:mod:`~dbnoil.learner.episode`), the learner (:mod:`~dbnoil.learner.oil`, eq. (8)),
Q* (:mod:`~dbnoil.learner.qstar`, eq. (10)), callbacks, the training log, the file
format, the memory estimate, and the Gymnasium pieces for other RL libraries
(:mod:`~dbnoil.learner.environment`, :mod:`~dbnoil.learner.wrappers`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "ACTION_NAMES",
    "DIRECTIONS",
    "OUTCOME_NAMES",
    "Callback",
    "CostModel",
    "EvaluationResult",
    "ImitationCosts",
    "ImitationReward",
    "LearnerActionsEnv",
    "MemoryEstimate",
    "OILLearner",
    "QStar",
    "QTable",
    "RewardSpec",
    "StopOnSuccessRate",
    "TrainingLog",
    "build_qstar",
    "check_learner_memory",
    "default_config",
    "estimate_learner_memory",
    "imitation_costs",
    "train_learner",
    "trajectory_costs",
]

_EXPORTS = {
    "ACTION_NAMES": "dbnoil.learner.oil",
    "Callback": "dbnoil.learner.callbacks",
    "CostModel": "dbnoil.learner.imitation_cost",
    "DIRECTIONS": "dbnoil.learner.oil",
    "EvaluationResult": "dbnoil.learner.oil",
    "ImitationCosts": "dbnoil.learner.imitation_cost",
    "ImitationReward": "dbnoil.learner.wrappers",
    "LearnerActionsEnv": "dbnoil.learner.environment",
    "MemoryEstimate": "dbnoil.learner.memory",
    "OILLearner": "dbnoil.learner.oil",
    "OUTCOME_NAMES": "dbnoil.learner.oil",
    "QStar": "dbnoil.learner.qstar",
    "QTable": "dbnoil.learner.qtable",
    "RewardSpec": "dbnoil.learner.rewards",
    "StopOnSuccessRate": "dbnoil.learner.callbacks",
    "TrainingLog": "dbnoil.learner.training_log",
    "build_qstar": "dbnoil.learner.qstar",
    "check_learner_memory": "dbnoil.learner.memory",
    "default_config": "dbnoil.learner.oil",
    "estimate_learner_memory": "dbnoil.learner.memory",
    "imitation_costs": "dbnoil.learner.imitation_cost",
    "train_learner": "dbnoil.learner.oil",
    "trajectory_costs": "dbnoil.learner.imitation_cost",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.learner.callbacks import Callback, StopOnSuccessRate
    from dbnoil.learner.environment import LearnerActionsEnv
    from dbnoil.learner.imitation_cost import (
        CostModel,
        ImitationCosts,
        imitation_costs,
        trajectory_costs,
    )
    from dbnoil.learner.memory import MemoryEstimate, check_learner_memory, estimate_learner_memory
    from dbnoil.learner.oil import (
        ACTION_NAMES,
        DIRECTIONS,
        OUTCOME_NAMES,
        EvaluationResult,
        OILLearner,
        default_config,
        train_learner,
    )
    from dbnoil.learner.qstar import QStar, build_qstar
    from dbnoil.learner.qtable import QTable
    from dbnoil.learner.rewards import RewardSpec
    from dbnoil.learner.training_log import TrainingLog
    from dbnoil.learner.wrappers import ImitationReward
