r"""The expert's parameters as one typed bundle, and what the expert saw when it was fitted.

:class:`ExpertParams` is the ``NamedTuple`` every algorithm of :mod:`dbnoil.expert` reads
(dynamax's way: the learned parameters as a typed, immutable container; the algorithms
as pure functions of it): the sequence queries (:mod:`~dbnoil.expert.sequence`), EM
(:mod:`~dbnoil.expert.em`), the Markov Jump Particle Filter (:mod:`~dbnoil.expert.mjpf`),
sampling (:mod:`~dbnoil.expert.sampling`), the plots (:mod:`~dbnoil.expert.plotting`) and the file
format (:mod:`~dbnoil.expert.file_format`). :class:`~dbnoil.expert.dbn.ExpertDBN` is the
thin object on top, ``expert.params`` its bundle; those modules take the bundle (or any
object with a ``params`` attribute holding one, :func:`as_params`) and never name the class.

:class:`TrainingRecord` holds what a fitted expert saw (its training generalized
states, labels and counts), for inspection, the plots and the online update.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from dbnoil.errors import ModelError

__all__ = ["ExpertLike", "ExpertParams", "HasParams", "TrainingRecord", "as_params"]


class ExpertParams(NamedTuple):
    r"""The parameters of the expert DBN of Fig. 1: ``M`` clusters, generalized states
    of dimension ``D = 2d``, ``k`` inputs per cluster.

    .. math::

        P(S_0 = m) &= \text{initial}_m \\
        P(S_{t+1} = j \mid S_t = i) &= \text{transition}_{ij} \\
        P(\tilde X_t \mid S_t = m) &= N(\text{means}_m, \text{covariances}_m) \\
        P(\tilde X_{t+1} \mid \tilde X_t, S_{t+1} = m) &= N(A \tilde X_t + B\,\text{inputs}_m,
            \text{noise}_m) \\
        P(Z_t \mid \tilde X_t) &= N(H \tilde X_t, R) \quad \text{eq. (1)}

    Attributes
    ----------
    initial:
        ``(M,)`` ``P(S_0)``, the clusters in which the demonstrations started.
    transition:
        ``(M, M)`` the transition matrix, ``transition[i, j] = P(S_{t+1} = j | S_t = i)``.
    means:
        ``(M, D)`` the cluster centroids ``xi~_m = [xi_m, xidot_m]``.
    covariances:
        ``(M, D, D)`` the cluster covariances ``Sigma~_m``.
    A:
        ``(D, D)`` the dynamics of the conditional linear Gaussian (CLG) CPD.
    B:
        ``(D, k)`` its input matrix.
    inputs:
        ``(M, k)`` each cluster's input ``u_m`` (:attr:`offsets` is ``B u_m``).
    noise:
        ``(M, D, D)`` each cluster's process noise ``Q_m``.
    H:
        ``(d, D)`` the observation matrix of eq. (1), ``[I_d 0]``.
    R:
        ``(d, d)`` the observation noise of eq. (1).
    cluster_prior:
        ``(M,)`` the prior of the posterior query ``P(S | X~)`` (the clusters' training
        frequencies for a fitted model).
    dt:
        The sampling time (s).

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(
    ...     np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]), np.stack([np.eye(4)] * 2),
    ...     [[0.9, 0.1], [0.0, 1.0]])
    >>> params = model.params
    >>> params.n_clusters, params.dim, params.offsets.shape
    (2, 2, (2, 4))
    >>> params.offsets[1]  # B u_1 = [dt * xidot_1, xidot_1]
    array([0. , 0.5, 0. , 1. ])
    """

    initial: np.ndarray
    transition: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    A: np.ndarray
    B: np.ndarray
    inputs: np.ndarray
    noise: np.ndarray
    H: np.ndarray
    R: np.ndarray
    cluster_prior: np.ndarray
    dt: float

    @property
    def n_clusters(self) -> int:
        """``M``, the vocabulary size."""
        return int(np.shape(self.means)[0])

    @property
    def dim(self) -> int:
        """``d``, the observation (position) dimension; ``X~`` has ``2d`` components."""
        return int(np.shape(self.H)[0])

    @property
    def offsets(self) -> np.ndarray:
        """``(M, D)`` ``B u_m``, the CLG's mean offset of every cluster."""
        return np.asarray(self.inputs) @ np.asarray(self.B).T

    @property
    def mean_velocities(self) -> np.ndarray:
        """``(M, d)`` the velocity block ``xidot_m`` of every centroid."""
        return np.asarray(self.means)[:, self.dim :]

    @property
    def expected_dwell_time(self) -> np.ndarray:
        """``(M,)`` ``1 / (1 - T_mm)``, the Markov chain's mean stay in each cluster
        (steps; ``inf`` for an absorbing cluster)."""
        stay = np.diag(np.asarray(self.transition))
        with np.errstate(divide="ignore"):
            return np.where(stay < 1.0, 1.0 / (1.0 - stay), np.inf)


@dataclass(frozen=True)
class TrainingRecord:
    """What the expert saw when it was fitted (kept for inspection, Fig. 2 and updates).

    Attributes
    ----------
    generalized_states:
        ``(N, D)`` the training generalized states, concatenated over trajectories.
    generalized_errors:
        ``(N, D + d)`` the generalized errors that GNG-U clustered.
    labels:
        ``(N,)`` each step's cluster.
    lengths:
        ``(n,)`` trajectory lengths (to split the arrays above).
    counts:
        ``(M,)`` members per cluster.
    transition_counts:
        ``(M, M)`` the counts behind the transition matrix.
    dwell_time:
        ``(M,)`` measured mean run length per cluster (steps).
    edges:
        ``(E, 2)`` GNG-U's topology between clusters.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
    >>> record = expert.training
    >>> int(record.lengths.sum()) == len(record.labels) == len(record.generalized_states)
    True
    """

    generalized_states: np.ndarray
    generalized_errors: np.ndarray
    labels: np.ndarray
    lengths: np.ndarray
    counts: np.ndarray
    transition_counts: np.ndarray
    dwell_time: np.ndarray
    edges: np.ndarray

    def split(self, field: str = "generalized_states") -> list[np.ndarray]:
        """One array per training trajectory of ``field`` (a per-step field: the
        generalized states, the generalized errors or the labels).

        >>> import dbnoil
        >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
        >>> [len(x) for x in expert.training.split()] == expert.training.lengths.tolist()
        True
        """
        if field not in ("generalized_states", "generalized_errors", "labels"):
            raise ModelError(
                f"split() takes a per-step field (generalized_states, generalized_errors, "
                f"labels), got {field!r}"
            )
        bounds = np.cumsum(self.lengths)[:-1]
        return np.split(getattr(self, field), bounds)

    def arrays(self) -> dict[str, np.ndarray]:
        """The record's fields by name (how it is saved)."""
        return {
            "generalized_states": self.generalized_states,
            "generalized_errors": self.generalized_errors,
            "labels": self.labels,
            "lengths": self.lengths,
            "counts": self.counts,
            "transition_counts": self.transition_counts,
            "dwell_time": self.dwell_time,
            "edges": self.edges,
        }


class HasParams(Protocol):
    """Anything that carries an :class:`ExpertParams` as ``params`` (an
    :class:`~dbnoil.expert.dbn.ExpertDBN` does)."""

    @property
    def params(self) -> ExpertParams: ...  # pragma: no cover - a protocol


class ExpertLike(HasParams, Protocol):
    """A model as the plots and the file format read it: its parameters, its training
    record (or None) and its JSON-ready metadata (an :class:`~dbnoil.expert.dbn.ExpertDBN`)."""

    @property
    def training(self) -> TrainingRecord | None: ...  # pragma: no cover - a protocol

    @property
    def metadata(self) -> dict[str, Any]: ...  # pragma: no cover - a protocol


def as_params(expert: ExpertParams | HasParams) -> ExpertParams:
    """The :class:`ExpertParams` of ``expert``: the bundle itself, or its ``params``.

    Raises :class:`~dbnoil.errors.ModelError` for anything else.

    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(np.zeros((1, 2)), np.eye(2)[None], [[1.0]])
    >>> as_params(model) is model.params, as_params(model.params) is model.params
    (True, True)
    """
    if isinstance(expert, ExpertParams):
        return expert
    params = getattr(expert, "params", None)
    if isinstance(params, ExpertParams):
        return params
    raise ModelError(
        f"expected an ExpertDBN or its ExpertParams, got {type(expert).__name__}"
    )
