r"""Sequence queries on generalized states: filtering, smoothing, Viterbi, likelihood.

Pure functions of the model's parameters (an :class:`~dbnoil.expert.params.ExpertParams`
bundle, ``expert.params``), in the style of dynamax: ``smooth_clusters(params, gs) ->
SmoothedClusters``. Each takes one ``(T, D)`` sequence of generalized states or a list of
them; a list returns a list of results, equal to separate calls (the list is computed in
padded batches: one matrix product per step for the whole batch). ``initial=`` picks the
first step's cluster distribution (:func:`~dbnoil.expert.inference.initial_distribution`:
``"start"``, ``P(S_0)``, by default; ``"prior"`` for windows cut from a trajectory).

Two views of the DBN of Fig. 1, given the generalized states ``X~_{1:T}`` (``view=``;
``model=``, its former name, works for one release with a DeprecationWarning):

``view="hmm"``
    The *HMM view*: the cluster Gaussian is every step's emission,
    ``P(X~_t | S_t = m) = N(xi~_m, Sigma~_m)``, and the steps are independent given
    the clusters.
``view="switching"``
    The DBN itself given ``X~``: ``P(X~_0 | S_0 = m) = N(xi~_m, Sigma~_m)`` and the
    conditional linear Gaussian CPD ``P(X~_t | X~_{t-1}, S_t = m) = N(A X~_{t-1} + B u_m,
    Q_m)`` for ``t >= 1``, an autoregressive (switching) HMM. Its log-likelihood is the
    DBN's ``log p(X~_{1:T})``.

Both are an HMM over ``S_t`` with per-step log-likelihoods ``(T, M)``
(:func:`log_emissions`); the algorithms below (:mod:`dbnoil.expert.hmm`) are exact for
that HMM:

=====================================  ======================================
query                                  function
=====================================  ======================================
``P(S_t | X~_{1:t})``                  :func:`filter_clusters`
``P(S_t | X~_{1:T})``, forward-backward  :func:`smooth_clusters`, :func:`hmm_smoother`
``argmax P(S_{1:T} | X~_{1:T})``       :func:`most_likely_clusters`, :func:`hmm_viterbi`
``log p(X~_{1:T})``                    :func:`log_likelihood`
=====================================  ======================================

``backend="torch"`` runs the batched queries with PyTorch (the ``torch`` extra,
float64 by default, on the ``device`` given); see :mod:`dbnoil.expert._torch_backend`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dbnoil.errors import ConfigError
from dbnoil.expert._deprecation import UNSET, warn
from dbnoil.expert._sequence_base import (
    BACKENDS,
    VIEWS,
    Backend,
    SequenceParams,
    View,
    _as_sequences,
    _check_choice,
    _chunks,
    _emissions_of,
    _pad,
    query_params,
    view_of,
)
from dbnoil.expert.hmm import (
    ClusterFilterResult,
    SmoothedClusters,
    ViterbiPath,
    forward_backward,
    hmm_smoother,
    hmm_viterbi,
    viterbi_batch,
)
from dbnoil.expert.inference import Initial
from dbnoil.expert.params import ExpertParams, HasParams, as_params

__all__ = [
    "BACKENDS",
    "VIEWS",
    "SmoothedClusters",
    "ViterbiPath",
    "filter_clusters",
    "hmm_smoother",
    "hmm_viterbi",
    "log_emissions",
    "log_likelihood",
    "most_likely_clusters",
    "smooth_clusters",
]

#: Elements of the ``(B, T, M)`` blocks computed at once for a list of sequences.
BATCH_ELEMENTS = 1 << 22
_BATCH_ELEMENTS = BATCH_ELEMENTS

#: The former names (``MODELS`` is :data:`VIEWS`).
MODELS = VIEWS

ParamsLike = ExpertParams | HasParams


def __getattr__(name: str) -> Any:
    if name == "SequenceParams":
        warn(
            "dbnoil.expert.sequence.SequenceParams is deprecated: the queries take an "
            "ExpertParams (expert.params) and initial=",
        )
        return SequenceParams
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def params_from_model(expert: Any, initial: Initial = "start") -> ExpertParams:
    """Deprecated: ``expert.params`` is the bundle every query takes (with ``initial=``).

    Returns ``expert.params`` with ``initial`` replaced by the resolved distribution."""
    warn(
        "params_from_model(expert, initial) is deprecated: pass expert.params and initial= "
        "to the queries"
    )
    params = as_params(expert)
    return query_params(params, initial)


# ------------------------------------------------------------------ emissions
def log_emissions(
    params: ParamsLike, gs: np.ndarray, view: View = "hmm", *, model: Any = UNSET
) -> np.ndarray:
    """``(T, M)`` per-step log-likelihoods of one ``(T, D)`` sequence under ``view``.

    ``"hmm"``: ``log N(X~_t; xi~_m, Sigma~_m)``. ``"switching"``: that at ``t = 0`` and
    ``log N(X~_t; A X~_{t-1} + B u_m, Q_m)`` for ``t >= 1`` (the CLG CPD of Fig. 1). Each
    Gaussian is factored once (:func:`dbnoil.expert.gaussian.cholesky_factors`).

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(np.zeros((1, 2)), np.eye(2)[None], [[1.0]])
    >>> log_emissions(model.params, np.zeros((3, 2))).shape
    (3, 1)
    """
    view = view_of(view, model, "log_emissions")
    p = as_params(params)
    seqs, _ = _as_sequences(gs, np.shape(p.means)[1])
    return _emissions_of(p, seqs, view)[0]


# ------------------------------------------------------------------ dispatch over a list
def _run(
    params: ParamsLike,
    gs: Any,
    initial: Initial,
    view: str,
    what: str,
    backend: str,
    device: Any,
    dtype: Any,
) -> tuple[list[Any], bool]:
    """Compute ``what`` (``"filter"``, ``"smooth"``, ``"viterbi"``, ``"loglik"``) for every
    sequence of ``gs``; returns the per-sequence results and whether ``gs`` was one array."""
    _check_choice(backend, "backend", BACKENDS)
    params = query_params(params, initial)
    M, D = np.shape(params.means)
    seqs, single = _as_sequences(gs, D)
    if backend == "torch":
        from dbnoil.expert import _torch_backend

        return _torch_backend.run(params, seqs, view, what, device=device, dtype=dtype), single
    if device is not None or dtype is not None:
        raise ConfigError("device= and dtype= are options of backend='torch'")
    L_all = _emissions_of(params, seqs, view)
    lengths = np.array([len(x) for x in seqs])
    results: list[Any] = [None] * len(seqs)
    p0, Tm = params.initial, params.transition
    per_step = M * (M if what == "viterbi" else 3)
    for idx in _chunks(lengths, per_step, _BATCH_ELEMENTS):
        L, valid = _pad([L_all[i] for i in idx])
        if what == "viterbi":
            paths, logp = viterbi_batch(p0, Tm, L, valid, idx)
            for j, i in enumerate(idx):
                results[i] = ViterbiPath(paths[j, : lengths[i]].copy(), float(logp[j]))
            continue
        fb = forward_backward(p0, Tm, L, valid, idx, backward=what == "smooth")
        for j, i in enumerate(idx):
            n = lengths[i]
            steps = fb["log_c"][j, :n].copy()
            ll = float(steps.sum())
            if what == "loglik":
                results[i] = ll
            elif what == "filter":
                results[i] = ClusterFilterResult(fb["alpha"][j, :n].copy(), ll, steps)
            else:
                results[i] = SmoothedClusters(
                    fb["gamma"][j, :n].copy(), fb["alpha"][j, :n].copy(), ll, steps
                )
    return results, single


def _one_or_list(results: list[Any], single: bool) -> Any:
    return results[0] if single else results


# ------------------------------------------------------------------ public queries
_QUERY_DOC = """
    Parameters
    ----------
    params:
        The expert's :class:`~dbnoil.expert.params.ExpertParams` (``expert.params``; an
        :class:`~dbnoil.expert.dbn.ExpertDBN` is taken for its ``params``).
    gs:
        One ``(T, D)`` sequence of generalized states (one result) or a list of them (a
        list of results, equal to separate calls).
    initial:
        The first step's cluster distribution (see
        :func:`~dbnoil.expert.inference.initial_distribution`): ``"start"`` (``P(S_0)``,
        for sequences that start where demonstrations start), ``"prior"`` (for windows
        cut from a trajectory), ``"stationary"``, ``"uniform"`` or an ``(M,)`` array.
    view:
        ``"hmm"`` (the cluster Gaussians as every step's emission) or ``"switching"``
        (the DBN of Fig. 1 given ``X~``, with the CLG dynamics); see the module docstring.
    backend, device, dtype:
        ``"torch"`` runs the batches with PyTorch on ``device`` in ``dtype``
        (:mod:`dbnoil.expert._torch_backend`).
    model:
        Deprecated name of ``view``.

    Raises
    ------
    DataFormatError
        A sequence is not ``(T, D)`` finite reals, or its evidence is impossible.
    ConfigError
        An unknown ``view``, ``backend`` or ``initial``, or torch options without torch.
    ModelError
        ``params`` is not an expert's parameters.
"""


def filter_clusters(
    params: ParamsLike,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    initial: Initial = "start",
    view: View = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
    model: Any = UNSET,
) -> ClusterFilterResult | list[ClusterFilterResult]:
    """``P(S_t | X~_{1:t})`` and ``log p(X~_{1:T})`` under ``view``: one
    :class:`~dbnoil.expert.hmm.ClusterFilterResult` per sequence.
    """
    view = view_of(view, model, "filter_clusters")
    return _one_or_list(*_run(params, gs, initial, view, "filter", backend, device, dtype))


def smooth_clusters(
    params: ParamsLike,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    initial: Initial = "start",
    view: View = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
    model: Any = UNSET,
) -> SmoothedClusters | list[SmoothedClusters]:
    """Forward-backward smoothing ``P(S_t | X~_{1:T})`` under ``view``: one
    :class:`~dbnoil.expert.hmm.SmoothedClusters` per sequence.
    """
    view = view_of(view, model, "smooth_clusters")
    return _one_or_list(*_run(params, gs, initial, view, "smooth", backend, device, dtype))


def most_likely_clusters(
    params: ParamsLike,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    initial: Initial = "start",
    view: View = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
    model: Any = UNSET,
) -> ViterbiPath | list[ViterbiPath]:
    """The most probable cluster path under ``view``: one
    :class:`~dbnoil.expert.hmm.ViterbiPath` per sequence (ties to the lowest cluster index).
    """
    view = view_of(view, model, "most_likely_clusters")
    return _one_or_list(*_run(params, gs, initial, view, "viterbi", backend, device, dtype))


def log_likelihood(
    params: ParamsLike,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    initial: Initial = "start",
    view: View = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
    model: Any = UNSET,
) -> float | list[float]:
    """``log p(X~_{1:T})`` under ``view``: a float per sequence.
    """
    view = view_of(view, model, "log_likelihood")
    return _one_or_list(*_run(params, gs, initial, view, "loglik", backend, device, dtype))


for _query in (filter_clusters, smooth_clusters, most_likely_clusters, log_likelihood):
    _query.__doc__ = (_query.__doc__ or "") + _QUERY_DOC
