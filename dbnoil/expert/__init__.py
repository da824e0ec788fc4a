"""The offline phase (Section II-A): the expert model, fitted, queried, saved and drawn.

Null Force Filter (:mod:`~dbnoil.expert.filtering`, eqs. (1)-(3)) -> GNG-U
(:mod:`~dbnoil.expert.gng`) -> vocabulary and transition matrix
(:mod:`~dbnoil.expert.vocabulary`) -> the DBN's CPDs (:mod:`~dbnoil.expert.cpds`) and
the model (:mod:`~dbnoil.expert.dbn`, fitted by :mod:`~dbnoil.expert.fitting`);
its queries (:mod:`~dbnoil.expert.inference`, eq. (5); :mod:`~dbnoil.expert.sequence`;
:mod:`~dbnoil.expert.sampling`; the MJPF of :mod:`~dbnoil.expert.mjpf`), EM
(:mod:`~dbnoil.expert.em`), checks (:mod:`~dbnoil.expert.checks`), its file format
(:mod:`~dbnoil.expert.file_format`) and Fig. 2 (:mod:`~dbnoil.expert.plotting`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "GNGU",
    "ClusterGaussianCPD",
    "ConditionalLinearGaussianCPD",
    "ExpertDBN",
    "FilterResult",
    "GNGResult",
    "InitialCPD",
    "LinearGaussianCPD",
    "MJPFResult",
    "NullForceFilter",
    "Prediction",
    "Refinement",
    "SampledTrajectories",
    "SmoothedClusters",
    "TrainingRecord",
    "TransitionCPD",
    "ViterbiPath",
    "Vocabulary",
    "fit_expert",
    "fit_vocabulary",
    "markov_jump_particle_filter",
    "refine",
    "sample_trajectories",
]

_EXPORTS = {
    "ClusterGaussianCPD": "dbnoil.expert.cpds",
    "ConditionalLinearGaussianCPD": "dbnoil.expert.cpds",
    "ExpertDBN": "dbnoil.expert.dbn",
    "FilterResult": "dbnoil.expert.filtering",
    "GNGResult": "dbnoil.expert.gng",
    "GNGU": "dbnoil.expert.gng",
    "InitialCPD": "dbnoil.expert.cpds",
    "LinearGaussianCPD": "dbnoil.expert.cpds",
    "MJPFResult": "dbnoil.expert.mjpf",
    "NullForceFilter": "dbnoil.expert.filtering",
    "Prediction": "dbnoil.expert.inference",
    "Refinement": "dbnoil.expert.em",
    "SampledTrajectories": "dbnoil.expert.sampling",
    "SmoothedClusters": "dbnoil.expert.sequence",
    "TrainingRecord": "dbnoil.expert.dbn",
    "TransitionCPD": "dbnoil.expert.cpds",
    "ViterbiPath": "dbnoil.expert.sequence",
    "Vocabulary": "dbnoil.expert.vocabulary",
    "fit_expert": "dbnoil.expert.fitting",
    "fit_vocabulary": "dbnoil.expert.vocabulary",
    "markov_jump_particle_filter": "dbnoil.expert.mjpf",
    "refine": "dbnoil.expert.em",
    "sample_trajectories": "dbnoil.expert.sampling",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.expert.cpds import (
        ClusterGaussianCPD,
        ConditionalLinearGaussianCPD,
        InitialCPD,
        LinearGaussianCPD,
        TransitionCPD,
    )
    from dbnoil.expert.dbn import ExpertDBN, TrainingRecord
    from dbnoil.expert.em import Refinement, refine
    from dbnoil.expert.filtering import FilterResult, NullForceFilter
    from dbnoil.expert.fitting import fit_expert
    from dbnoil.expert.gng import GNGU, GNGResult
    from dbnoil.expert.inference import Prediction
    from dbnoil.expert.mjpf import MJPFResult, markov_jump_particle_filter
    from dbnoil.expert.sampling import SampledTrajectories, sample_trajectories
    from dbnoil.expert.sequence import SmoothedClusters, ViterbiPath
    from dbnoil.expert.vocabulary import Vocabulary, fit_vocabulary
