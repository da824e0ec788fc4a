"""The offline phase (Section II-A): the expert model, fitted, queried, saved and drawn.

Null Force Filter (:mod:`~dbnoil.expert.filtering`, eqs. (1)-(3)) -> GNG-U
(:mod:`~dbnoil.expert.gng`) -> vocabulary and transition matrix
(:mod:`~dbnoil.expert.vocabulary`) -> the DBN's CPDs (:mod:`~dbnoil.expert.cpds`), their
parameters as one bundle (:mod:`~dbnoil.expert.params`) and the model
(:mod:`~dbnoil.expert.dbn`, fitted and refined by :mod:`~dbnoil.expert.fitting`); its
queries, pure functions of the bundle (:mod:`~dbnoil.expert.inference`, eq. (5);
:mod:`~dbnoil.expert.sequence` over the HMM algorithms of :mod:`~dbnoil.expert.hmm`;
:mod:`~dbnoil.expert.sampling`; the MJPF of :mod:`~dbnoil.expert.mjpf`), EM
(:mod:`~dbnoil.expert.em`), checks (:mod:`~dbnoil.expert.checks`), its file format
(:mod:`~dbnoil.expert.file_format`), its summary (:mod:`~dbnoil.expert.inspection`), the
pgmpy export (:mod:`~dbnoil.expert.interop`) and Fig. 2 (:mod:`~dbnoil.expert.plotting`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "GNGU",
    "ClusterGaussianCPD",
    "ConditionalLinearGaussianCPD",
    "ExpertDBN",
    "ExpertParams",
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
    "run_em",
    "sample_trajectories",
]

_EXPORTS = {
    "ClusterGaussianCPD": "dbnoil.expert.cpds",
    "ConditionalLinearGaussianCPD": "dbnoil.expert.cpds",
    "ExpertDBN": "dbnoil.expert.dbn",
    "ExpertParams": "dbnoil.expert.params",
    "FilterResult": "dbnoil.expert.filtering",
    "GNGResult": "dbnoil.expert.gng",
    "GNGU": "dbnoil.expert.gng",
    "InitialCPD": "dbnoil.expert.cpds",
    "LinearGaussianCPD": "dbnoil.expert.cpds",
    "MJPFResult": "dbnoil.expert.mjpf",
    "NullForceFilter": "dbnoil.expert.filtering",
    "Prediction": "dbnoil.expert.inference",
    "Refinement": "dbnoil.expert.fitting",
    "SampledTrajectories": "dbnoil.expert.sampling",
    "SmoothedClusters": "dbnoil.expert.hmm",
    "TrainingRecord": "dbnoil.expert.params",
    "TransitionCPD": "dbnoil.expert.cpds",
    "ViterbiPath": "dbnoil.expert.hmm",
    "Vocabulary": "dbnoil.expert.vocabulary",
    "fit_expert": "dbnoil.expert.fitting",
    "fit_vocabulary": "dbnoil.expert.vocabulary",
    "markov_jump_particle_filter": "dbnoil.expert.mjpf",
    "refine": "dbnoil.expert.fitting",
    "run_em": "dbnoil.expert.em",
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
    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.expert.em import run_em
    from dbnoil.expert.filtering import FilterResult, NullForceFilter
    from dbnoil.expert.fitting import Refinement, fit_expert, refine
    from dbnoil.expert.gng import GNGU, GNGResult
    from dbnoil.expert.hmm import SmoothedClusters, ViterbiPath
    from dbnoil.expert.inference import Prediction
    from dbnoil.expert.mjpf import MJPFResult, markov_jump_particle_filter
    from dbnoil.expert.params import ExpertParams, TrainingRecord
    from dbnoil.expert.sampling import SampledTrajectories, sample_trajectories
    from dbnoil.expert.vocabulary import Vocabulary, fit_vocabulary
