"""dbnoil: probabilistic incremental imitation learning with Dynamic Bayesian Networks.

A teacher's demonstrations become an expert model, an explicit three-level DBN
(observations, generalized states, a vocabulary of clusters learned by a Null Force
Filter and GNG-U, with a learned transition matrix); its inference queries give the
imitation costs from which a learner with an incremental probabilistic Q-table is
trained online.

Importing the package is cheap and silent: the public names below are loaded on
first use, and heavy dependencies (scipy.stats, matplotlib, pgmpy, numba) only by
the functions that need them. Importing registers the Gymnasium environment
``dbnoil/GoalTracking-v0``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# public name -> module that defines it
_LAZY: dict[str, str] = {
    "Config": "dbnoil.config",
    "WorldConfig": "dbnoil.config",
    "TeacherConfig": "dbnoil.config",
    "FilterConfig": "dbnoil.config",
    "GNGUConfig": "dbnoil.config",
    "VocabularyConfig": "dbnoil.config",
    "LearnerConfig": "dbnoil.config",
    "DbnoilError": "dbnoil.errors",
    "ConfigError": "dbnoil.errors",
    "DataFormatError": "dbnoil.errors",
    "ModelError": "dbnoil.errors",
    "ModelFormatError": "dbnoil.errors",
    "GoalTrackingEnv": "dbnoil.world",
    "sample_starts": "dbnoil.world",
    "force_field": "dbnoil.teacher",
    "teacher_trajectory": "dbnoil.teacher",
    "simulate_demonstrations": "dbnoil.teacher",
    "Demonstrations": "dbnoil.demonstrations",
    "DemonstrationsWarning": "dbnoil.demonstrations",
    "NullForceFilter": "dbnoil.filtering",
    "FilterResult": "dbnoil.filtering",
    "GNGU": "dbnoil.gng",
    "GNGResult": "dbnoil.gng",
    "Vocabulary": "dbnoil.vocabulary",
    "fit_vocabulary": "dbnoil.vocabulary",
    "ExpertDBN": "dbnoil.dbn",
    "TrainingRecord": "dbnoil.dbn",
    "fit_expert": "dbnoil.fitting",
    "TeacherTrajectory": "dbnoil.teacher",
    "Trajectory": "dbnoil.demonstrations",
    "classify": "dbnoil.world",
    "MJPFResult": "dbnoil.mjpf",
    "SmoothedClusters": "dbnoil.sequence",
    "ViterbiPath": "dbnoil.sequence",
    "Refinement": "dbnoil.em",
    "markov_jump_particle_filter": "dbnoil.mjpf",
    "OILLearner": "dbnoil.learner",
    "RewardSpec": "dbnoil.rewards",
    "train_learner": "dbnoil.learner",
    "imitation_costs": "dbnoil.imitation_cost",
    "GridMDP": "dbnoil.irl",
    "maxent_irl": "dbnoil.irl",
    "sted": "dbnoil.metrics",
    "sspd": "dbnoil.metrics",
    "cdist": "dbnoil.metrics",
    "reproduce": "dbnoil.reproduction",
    "make_learner": "dbnoil.baselines",
}

__all__ = [
    "GNGU",
    "Config",
    "ConfigError",
    "DataFormatError",
    "DbnoilError",
    "Demonstrations",
    "DemonstrationsWarning",
    "ExpertDBN",
    "FilterConfig",
    "FilterResult",
    "GNGResult",
    "GNGUConfig",
    "GoalTrackingEnv",
    "GridMDP",
    "LearnerConfig",
    "MJPFResult",
    "ModelError",
    "ModelFormatError",
    "NullForceFilter",
    "OILLearner",
    "Refinement",
    "RewardSpec",
    "SmoothedClusters",
    "TeacherConfig",
    "TeacherTrajectory",
    "TrainingRecord",
    "Trajectory",
    "ViterbiPath",
    "Vocabulary",
    "VocabularyConfig",
    "WorldConfig",
    "__version__",
    "cdist",
    "classify",
    "fit_expert",
    "fit_vocabulary",
    "force_field",
    "imitation_costs",
    "make_learner",
    "markov_jump_particle_filter",
    "maxent_irl",
    "reproduce",
    "sample_starts",
    "simulate_demonstrations",
    "sspd",
    "sted",
    "teacher_trajectory",
    "train_learner",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'dbnoil' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def _register_envs() -> None:
    import gymnasium

    if "dbnoil/GoalTracking-v0" not in gymnasium.registry:
        gymnasium.register(id="dbnoil/GoalTracking-v0", entry_point="dbnoil.world:GoalTrackingEnv")


_register_envs()

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.config import (
        Config,
        FilterConfig,
        GNGUConfig,
        LearnerConfig,
        TeacherConfig,
        VocabularyConfig,
        WorldConfig,
    )
    from dbnoil.demonstrations import Demonstrations
    from dbnoil.em import Refinement
    from dbnoil.errors import (
        ConfigError,
        DataFormatError,
        DbnoilError,
        ModelError,
        ModelFormatError,
    )
    from dbnoil.filtering import FilterResult, NullForceFilter
    from dbnoil.fitting import fit_expert
    from dbnoil.gng import GNGU, GNGResult
    from dbnoil.imitation_cost import imitation_costs
    from dbnoil.irl import GridMDP, maxent_irl
    from dbnoil.learner import OILLearner, train_learner
    from dbnoil.metrics import cdist, sspd, sted
    from dbnoil.mjpf import MJPFResult, markov_jump_particle_filter
    from dbnoil.reproduction import reproduce
    from dbnoil.sequence import SmoothedClusters, ViterbiPath
    from dbnoil.teacher import force_field, simulate_demonstrations, teacher_trajectory
    from dbnoil.vocabulary import Vocabulary, fit_vocabulary
    from dbnoil.world import GoalTrackingEnv, sample_starts
