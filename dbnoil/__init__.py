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

from typing import TYPE_CHECKING

from dbnoil._core import compat
from dbnoil._core.lazy import lazy_exports
from dbnoil._version import __version__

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
    "GoalTrackingEnv": "dbnoil.world.environment",
    "sample_starts": "dbnoil.world.arena",
    "force_field": "dbnoil.world.teacher",
    "teacher_trajectory": "dbnoil.world.teacher",
    "simulate_demonstrations": "dbnoil.world.teacher",
    "Demonstrations": "dbnoil.data.demonstrations",
    "DemonstrationsWarning": "dbnoil.data.demonstrations",
    "NullForceFilter": "dbnoil.expert.filtering",
    "FilterResult": "dbnoil.expert.filtering",
    "GNGU": "dbnoil.expert.gng",
    "GNGResult": "dbnoil.expert.gng",
    "Vocabulary": "dbnoil.expert.vocabulary",
    "fit_vocabulary": "dbnoil.expert.vocabulary",
    "ExpertDBN": "dbnoil.expert.dbn",
    "ExpertParams": "dbnoil.expert.params",
    "TrainingRecord": "dbnoil.expert.params",
    "fit_expert": "dbnoil.expert.fitting",
    "TeacherTrajectory": "dbnoil.world.teacher",
    "Trajectory": "dbnoil.data.demonstrations",
    "classify": "dbnoil.world.arena",
    "MJPFResult": "dbnoil.expert.mjpf",
    "SmoothedClusters": "dbnoil.expert.hmm",
    "ViterbiPath": "dbnoil.expert.hmm",
    "Refinement": "dbnoil.expert.fitting",
    "markov_jump_particle_filter": "dbnoil.expert.mjpf",
    "OILLearner": "dbnoil.learner.oil",
    "RewardSpec": "dbnoil.learner.rewards",
    "train_learner": "dbnoil.learner.oil",
    "imitation_costs": "dbnoil.learner.imitation_cost",
    "GridMDP": "dbnoil.baselines.irl",
    "maxent_irl": "dbnoil.baselines.irl",
    "sted": "dbnoil.evaluation.metrics",
    "sspd": "dbnoil.evaluation.metrics",
    "cdist": "dbnoil.evaluation.metrics",
    "reproduce": "dbnoil.experiments.reproduction",
    "make_learner": "dbnoil.baselines.methods",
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
    "ExpertParams",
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


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)


def _register_envs() -> None:
    """``gymnasium.make("dbnoil/GoalTracking-v0")`` and ``make("dbnoil/LearnerActions-v0",
    expert=...)``; without importing dbnoil first, ``make("dbnoil:dbnoil/GoalTracking-v0")``
    (Gymnasium 1.x imports the module named before the colon)."""
    import gymnasium

    for env_id, entry_point in (
        ("dbnoil/GoalTracking-v0", "dbnoil.world.environment:GoalTrackingEnv"),
        ("dbnoil/LearnerActions-v0", "dbnoil.learner.environment:LearnerActionsEnv"),
    ):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


_register_envs()
compat.install()  # the flat layout's module paths (dbnoil.gng, ...), deprecated

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.baselines.irl import GridMDP, maxent_irl
    from dbnoil.config import (
        Config,
        FilterConfig,
        GNGUConfig,
        LearnerConfig,
        TeacherConfig,
        VocabularyConfig,
        WorldConfig,
    )
    from dbnoil.data.demonstrations import Demonstrations
    from dbnoil.errors import (
        ConfigError,
        DataFormatError,
        DbnoilError,
        ModelError,
        ModelFormatError,
    )
    from dbnoil.evaluation.metrics import cdist, sspd, sted
    from dbnoil.experiments.reproduction import reproduce
    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.expert.filtering import FilterResult, NullForceFilter
    from dbnoil.expert.fitting import Refinement, fit_expert
    from dbnoil.expert.gng import GNGU, GNGResult
    from dbnoil.expert.hmm import SmoothedClusters, ViterbiPath
    from dbnoil.expert.mjpf import MJPFResult, markov_jump_particle_filter
    from dbnoil.expert.params import ExpertParams, TrainingRecord
    from dbnoil.expert.vocabulary import Vocabulary, fit_vocabulary
    from dbnoil.learner.imitation_cost import imitation_costs
    from dbnoil.learner.oil import OILLearner, train_learner
    from dbnoil.world.arena import sample_starts
    from dbnoil.world.environment import GoalTrackingEnv
    from dbnoil.world.teacher import force_field, simulate_demonstrations, teacher_trajectory
