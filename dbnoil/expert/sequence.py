r"""Sequence queries on generalized states: filtering, smoothing, Viterbi, likelihood.

Pure functions of the model's parameters (a :class:`SequenceParams` bundle), in the
style of dynamax: ``smooth_clusters(params, gs) -> SmoothedClusters``. Each takes one ``(T, D)``
sequence of generalized states or a list of them; a list returns a list of results,
equal to separate calls (the list is computed in padded batches: one matrix product
per step for the whole batch).

Two views of the DBN of Fig. 1, given the generalized states ``X~_{1:T}``:

``model="hmm"``
    The *HMM view*: the cluster Gaussian is every step's emission,
    ``P(X~_t | S_t = m) = N(xi~_m, Sigma~_m)``, and the steps are independent given
    the clusters (the view of :func:`dbnoil.expert.inference.filter_clusters`).
``model="switching"``
    The DBN itself given ``X~``: ``P(X~_0 | S_0 = m) = N(xi~_m, Sigma~_m)`` and the
    conditional linear Gaussian CPD ``P(X~_t | X~_{t-1}, S_t = m) = N(A X~_{t-1} + B u_m,
    Q_m)`` for ``t >= 1``, an autoregressive (switching) HMM. Its log-likelihood is the
    DBN's ``log p(X~_{1:T})``.

Both are an HMM over ``S_t`` with per-step log-likelihoods ``(T, M)``
(:func:`log_emissions`); the algorithms below are exact for that HMM:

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
from typing import TYPE_CHECKING, Any

import numpy as np

from dbnoil._kernels.params import kernel_input
from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert._sequence_base import (
    BACKENDS,
    MODELS,
    Backend,
    Model,
    SequenceParams,
    SmoothedClusters,
    ViterbiPath,
    _as_sequences,
    _check_choice,
    _chunks,
    _emissions_of,
    _pad,
)
from dbnoil.expert.inference import ClusterFilterResult, _check_transition, _real_array

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.expert.dbn import ExpertDBN

__all__ = [
    "BACKENDS",
    "MODELS",
    "SequenceParams",
    "SmoothedClusters",
    "ViterbiPath",
    "filter_clusters",
    "hmm_smoother",
    "hmm_viterbi",
    "log_emissions",
    "log_likelihood",
    "most_likely_clusters",
    "params_from_model",
    "smooth_clusters",
]

#: Elements of the ``(B, T, M)`` blocks computed at once for a list of sequences.
_BATCH_ELEMENTS = 1 << 22


def params_from_model(model: ExpertDBN, initial: str | np.ndarray = "model") -> SequenceParams:
    """The :class:`SequenceParams` of an expert, with ``initial`` resolved by
    :meth:`dbnoil.expert.dbn.ExpertDBN.initial_distribution`."""
    dyn = model.dynamics
    return SequenceParams(
        model.initial_distribution(initial),
        np.asarray(model.transition_matrix),
        np.asarray(model.means),
        np.asarray(model.covariances),
        np.asarray(dyn.A),
        np.asarray(dyn.offsets),
        np.asarray(dyn.noise),
    )


def _check_params(params: SequenceParams) -> SequenceParams:
    if not isinstance(params, SequenceParams):
        raise ModelError(f"params must be a SequenceParams, got {type(params).__name__}")
    T = _check_transition(params.transition)
    M = T.shape[0]
    p0 = _real_array(params.initial, "P(S_0)", ModelError)
    if p0.shape != (M,) or not np.all(np.isfinite(p0)) or (p0 < 0).any() or not p0.sum() > 0:
        raise ModelError(f"the initial distribution must be finite, non-negative, ({M},), not 0")
    return params._replace(initial=p0, transition=T)


# ------------------------------------------------------------------ emissions
def log_emissions(params: SequenceParams, gs: np.ndarray, model: Model = "hmm") -> np.ndarray:
    """``(T, M)`` per-step log-likelihoods of one ``(T, D)`` sequence under ``model``.

    ``"hmm"``: ``log N(X~_t; xi~_m, Sigma~_m)``. ``"switching"``: that at ``t = 0`` and
    ``log N(X~_t; A X~_{t-1} + B u_m, Q_m)`` for ``t >= 1`` (the CLG CPD of Fig. 1). Each
    Gaussian is factored once (:func:`dbnoil.expert.gaussian.cholesky_factors`).
    """
    _check_choice(model, "model", MODELS)
    seqs, _ = _as_sequences(gs, np.shape(params.means)[1])
    return _emissions_of(params, seqs, model)[0]


# ------------------------------------------------------------------ batched numpy kernels
def _check_evidence(L: np.ndarray, valid: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The per-step maxima ``(B, T)`` (0 on padding); DataFormatError where a real step is
    impossible under every cluster."""
    if np.isnan(L).any():
        raise DataFormatError("log-likelihoods contain NaN")
    if np.isposinf(L).any():
        raise DataFormatError("log-likelihoods contain +inf")
    mx = np.where(valid, L.max(axis=2), 0.0)
    bad = ~np.isfinite(mx)
    if bad.any():
        b, t = np.argwhere(bad)[0]
        raise DataFormatError(
            f"evidence at step {int(t)} of sequence {int(index[b])} is impossible under "
            "every cluster"
        )
    return mx


def _forward_backward(
    p0: np.ndarray,
    Tm: np.ndarray,
    L: np.ndarray,
    valid: np.ndarray,
    index: np.ndarray,
    *,
    backward: bool = True,
    transitions: bool = False,
) -> dict[str, np.ndarray]:
    """Scaled forward(-backward) on a padded batch ``L (B, T, M)``.

    ``alpha_t ∝ (alpha_{t-1} T) ⊙ b_t`` with ``b_t = exp(L_t - max_m L_t)``, normalised by
    ``c_t``; ``beta_t = T (b_{t+1} ⊙ beta_{t+1}) / c_{t+1}`` (Bishop 13.59-13.62), so that
    ``gamma_t = alpha_t ⊙ beta_t`` and ``xi_t = alpha_t^T ⊙ T ⊙ (b_{t+1} beta_{t+1}) / c_{t+1}``.
    Returns ``alpha``, ``log_c`` (per-step log-likelihoods, 0 on padding) and, as asked,
    ``gamma`` and ``xi`` (the ``(M, M)`` expected transition counts summed over the batch).
    """
    from dbnoil._kernels import sequence as kernel

    M = L.shape[2]
    mx = _check_evidence(L, valid, index)
    # time-major inside the compiled loops: each step's (B, M) block is contiguous
    bt = np.exp(L - mx[:, :, None]).transpose(1, 0, 2).copy()
    vt = np.ascontiguousarray(valid.T)
    alpha_t, c_t, bad_t, bad_i = kernel.forward(kernel_input(p0), kernel_input(Tm), bt, vt)
    if bad_t >= 0:
        where = "under P(S_0)" if bad_t == 0 else "given the past"
        raise DataFormatError(
            f"evidence at step {bad_t} of sequence {int(index[bad_i])} is impossible {where}"
        )
    alpha = alpha_t.transpose(1, 0, 2)
    c = c_t.T
    out = {"alpha": alpha, "log_c": np.where(valid, np.log(c) + mx, 0.0)}
    if not backward:
        return out
    beta_t, g_t = kernel.backward(kernel_input(Tm), bt, c_t, vt)
    gamma = alpha_t * beta_t
    gamma /= gamma.sum(axis=2, keepdims=True)  # exact up to rounding; renormalised
    out["gamma"] = gamma.transpose(1, 0, 2)
    if transitions:
        lhs = alpha_t[:-1].reshape(-1, M)
        rhs = g_t[1:].reshape(-1, M)
        out["xi"] = (lhs.T @ rhs) * Tm
    return out


def _viterbi_batch(
    p0: np.ndarray, Tm: np.ndarray, L: np.ndarray, valid: np.ndarray, index: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Max-product on a padded batch: ``delta_t(j) = max_i delta_{t-1}(i) + log T_ij + L_t(j)``;
    padded steps keep ``delta`` (identity back-pointers). Returns paths ``(B, T)`` and the
    ``(B,)`` log-probabilities."""
    from dbnoil._kernels import sequence as kernel

    _check_evidence(L, valid, index)
    with np.errstate(divide="ignore"):
        logT = np.log(np.asarray(Tm, dtype=float))
        logp0 = np.log(np.asarray(p0, dtype=float))
    paths, logp = kernel.viterbi(
        kernel_input(logp0), kernel_input(logT), L.transpose(1, 0, 2).copy(),
        np.ascontiguousarray(valid.T),
    )
    if not np.all(np.isfinite(logp)):
        i = int(np.argmax(~np.isfinite(logp)))
        raise DataFormatError(f"sequence {int(index[i])} has probability 0 under every path")
    return paths, logp


# ------------------------------------------------------------------ dispatch over a list
def _run(
    params: SequenceParams,
    gs: Any,
    model: str,
    what: str,
    backend: str,
    device: Any,
    dtype: Any,
) -> tuple[list[Any], bool]:
    """Compute ``what`` (``"filter"``, ``"smooth"``, ``"viterbi"``, ``"loglik"``) for every
    sequence of ``gs``; returns the per-sequence results and whether ``gs`` was one array."""
    _check_choice(model, "model", MODELS)
    _check_choice(backend, "backend", BACKENDS)
    params = _check_params(params)
    M, D = np.shape(params.means)
    seqs, single = _as_sequences(gs, D)
    if backend == "torch":
        from dbnoil.expert import _torch_backend

        return _torch_backend.run(params, seqs, model, what, device=device, dtype=dtype), single
    if device is not None or dtype is not None:
        raise ConfigError("device= and dtype= are options of backend='torch'")
    L_all = _emissions_of(params, seqs, model)
    lengths = np.array([len(x) for x in seqs])
    results: list[Any] = [None] * len(seqs)
    p0, Tm = params.initial, params.transition
    per_step = M * (M if what == "viterbi" else 3)
    for idx in _chunks(lengths, per_step, _BATCH_ELEMENTS):
        L, valid = _pad([L_all[i] for i in idx])
        if what == "viterbi":
            paths, logp = _viterbi_batch(p0, Tm, L, valid, idx)
            for j, i in enumerate(idx):
                results[i] = ViterbiPath(paths[j, : lengths[i]].copy(), float(logp[j]))
            continue
        fb = _forward_backward(p0, Tm, L, valid, idx, backward=what == "smooth")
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
def filter_clusters(
    params: SequenceParams,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    model: Model = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
) -> ClusterFilterResult | list[ClusterFilterResult]:
    """``P(S_t | X~_{1:t})`` and ``log p(X~_{1:T})`` under ``model``, for one ``(T, D)``
    sequence (one :class:`~dbnoil.expert.inference.ClusterFilterResult`) or a list (a list)."""
    return _one_or_list(*_run(params, gs, model, "filter", backend, device, dtype))


def smooth_clusters(
    params: SequenceParams,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    model: Model = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
) -> SmoothedClusters | list[SmoothedClusters]:
    """Forward-backward smoothing ``P(S_t | X~_{1:T})`` under ``model`` (one
    :class:`SmoothedClusters` per sequence)."""
    return _one_or_list(*_run(params, gs, model, "smooth", backend, device, dtype))


def most_likely_clusters(
    params: SequenceParams,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    model: Model = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
) -> ViterbiPath | list[ViterbiPath]:
    """The most probable cluster path under ``model`` (one :class:`ViterbiPath` per
    sequence). Ties go to the lowest cluster index."""
    return _one_or_list(*_run(params, gs, model, "viterbi", backend, device, dtype))


def log_likelihood(
    params: SequenceParams,
    gs: np.ndarray | Sequence[np.ndarray],
    *,
    model: Model = "hmm",
    backend: Backend = "numpy",
    device: Any = None,
    dtype: Any = None,
) -> float | list[float]:
    """``log p(X~_{1:T})`` under ``model``: a float per sequence."""
    return _one_or_list(*_run(params, gs, model, "loglik", backend, device, dtype))


def hmm_smoother(
    initial: np.ndarray, transition: np.ndarray, log_likelihoods: np.ndarray
) -> SmoothedClusters:
    """Forward-backward for a discrete HMM with ``(T, M)`` per-step log-likelihoods
    (scaled, stable at any length; the smoothing counterpart of
    :func:`dbnoil.expert.inference.hmm_forward`)."""
    L = _prepare_loglik(initial, transition, log_likelihoods)
    p0, Tm, L = L
    fb = _forward_backward(p0, Tm, L[None], np.ones((1, len(L)), dtype=bool), np.zeros(1, int))
    steps = fb["log_c"][0]
    return SmoothedClusters(fb["gamma"][0], fb["alpha"][0], float(steps.sum()), steps)


def hmm_viterbi(
    initial: np.ndarray, transition: np.ndarray, log_likelihoods: np.ndarray
) -> ViterbiPath:
    """Viterbi for a discrete HMM with ``(T, M)`` per-step log-likelihoods."""
    p0, Tm, L = _prepare_loglik(initial, transition, log_likelihoods)
    paths, logp = _viterbi_batch(
        p0, Tm, L[None], np.ones((1, len(L)), dtype=bool), np.zeros(1, int)
    )
    return ViterbiPath(paths[0], float(logp[0]))


def _prepare_loglik(
    initial: Any, transition: Any, log_likelihoods: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    L = _real_array(log_likelihoods, "log-likelihoods")
    if L.ndim != 2 or L.shape[0] < 1:
        raise DataFormatError(f"log-likelihoods must be (T, M) with T >= 1, got shape {L.shape}")
    Tm = _check_transition(transition)
    p0 = _real_array(initial, "P(S_0)", ModelError)
    M = L.shape[1]
    if Tm.shape != (M, M) or p0.shape != (M,):
        raise ModelError(
            f"initial {p0.shape} / transition {Tm.shape} shapes do not match the "
            f"emissions' {M} clusters"
        )
    if not np.all(np.isfinite(p0)) or (p0 < 0).any() or not p0.sum() > 0:
        raise ModelError("the initial distribution must be finite, non-negative and not all 0")
    return p0, Tm, L
