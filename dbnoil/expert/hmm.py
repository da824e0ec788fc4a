r"""Exact algorithms of a discrete HMM over the clusters, from per-step log-likelihoods.

Every sequence query of the expert (:mod:`dbnoil.expert.sequence`) and EM's E-step
(:mod:`dbnoil.expert.em`) reduce to a discrete HMM over ``S_t`` with an initial
distribution ``(M,)``, the transition matrix ``(M, M)`` and per-step log-likelihoods
``L[t, m] = log p(evidence_t | S_t = m)`` ``(T, M)``; this module holds those
algorithms, their results and their one input check (:func:`check_hmm_inputs`):

=====================================  ======================================
query                                  function
=====================================  ======================================
``P(S_t | evidence_{1:t})``            :func:`hmm_forward`
``P(S_t | evidence_{1:T})``            :func:`hmm_smoother`
the most probable cluster path         :func:`hmm_viterbi`
=====================================  ======================================

:func:`forward_backward` and :func:`viterbi_batch` run the same recursions on a
padded batch ``(B, T, M)`` in the compiled loops of :mod:`dbnoil._kernels.sequence`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from dbnoil._core.reprs import dataclass_repr
from dbnoil._core.validation import real_array
from dbnoil._kernels.params import kernel_input
from dbnoil.errors import DataFormatError, ModelError

__all__ = [
    "ClusterFilterResult",
    "SmoothedClusters",
    "ViterbiPath",
    "check_hmm_inputs",
    "check_transition",
    "forward_backward",
    "hmm_forward",
    "hmm_smoother",
    "hmm_viterbi",
    "viterbi_batch",
]


# ------------------------------------------------------------------ results
@dataclass(frozen=True, repr=False)
class ClusterFilterResult:
    """Exact discrete filtering ``P(S_t | X~_{1:t})`` of one sequence of ``T`` steps.

    Attributes
    ----------
    posteriors:
        ``(T, M)`` filtered cluster distributions.
    log_likelihood:
        ``log p(X~_{1:T})`` under the view of the DBN the query used (the HMM view,
        the cluster Gaussians as every step's emission, by default; not the full DBN's).
    step_log_likelihood:
        ``(T,)`` ``log p(X~_t | X~_{1:t-1})`` (they sum to ``log_likelihood``).

    Examples
    --------
    >>> import numpy as np
    >>> res = hmm_forward(np.array([0.5, 0.5]), np.eye(2), np.log([[0.9, 0.1], [0.9, 0.1]]))
    >>> res.posteriors[-1].round(4), res.map_clusters
    (array([0.9878, 0.0122]), array([0, 0]))
    """

    __repr__ = dataclass_repr

    posteriors: np.ndarray
    log_likelihood: float
    step_log_likelihood: np.ndarray

    @property
    def map_clusters(self) -> np.ndarray:
        """``(T,)`` the most probable cluster at each step."""
        return np.argmax(self.posteriors, axis=1)


class SmoothedClusters(NamedTuple):
    """Forward-backward smoothing of one sequence of ``T`` steps.

    Attributes
    ----------
    posteriors:
        ``(T, M)`` ``P(S_t | X~_{1:T})``, the smoothed cluster distributions.
    filtered:
        ``(T, M)`` ``P(S_t | X~_{1:t})``.
    log_likelihood:
        ``log p(X~_{1:T})`` under the model the query used.
    step_log_likelihood:
        ``(T,)`` ``log p(X~_t | X~_{1:t-1})``.

    Examples
    --------
    >>> import numpy as np
    >>> T = np.array([[0.9, 0.1], [0.0, 1.0]])
    >>> sm = hmm_smoother(np.array([1.0, 0.0]), T, np.log([[0.5, 0.5], [0.05, 0.95]]))
    >>> sm.posteriors.round(3)
    array([[1.   , 0.   ],
           [0.321, 0.679]])
    """

    posteriors: np.ndarray
    filtered: np.ndarray
    log_likelihood: float
    step_log_likelihood: np.ndarray

    @property
    def map_clusters(self) -> np.ndarray:
        """``(T,)`` the most probable cluster of each step (marginally; see
        :class:`ViterbiPath` for the most probable *path*)."""
        return np.argmax(self.posteriors, axis=1)


class ViterbiPath(NamedTuple):
    """The most probable cluster path (Viterbi).

    Attributes
    ----------
    path:
        ``(T,)`` ``argmax_s P(S_{1:T} = s | X~_{1:T})``.
    log_probability:
        ``log max_s p(S_{1:T} = s, X~_{1:T})``, the joint log-probability of the path
        and the evidence (subtract the log-likelihood for ``log P(path | X~)``).

    Examples
    --------
    >>> import numpy as np
    >>> T = np.array([[0.9, 0.1], [0.0, 1.0]])
    >>> hmm_viterbi(np.array([1.0, 0.0]), T, np.log([[0.5, 0.5], [0.05, 0.95]])).path
    array([0, 1])
    """

    path: np.ndarray
    log_probability: float


# ------------------------------------------------------------------ the one input check
def check_transition(transition: Any) -> np.ndarray:
    """The transition matrix as a finite, square float array (``ModelError`` otherwise)."""
    T = real_array(transition, "the transition matrix", ModelError)
    if T.ndim != 2 or T.shape[0] != T.shape[1] or T.shape[0] < 1:
        raise ModelError(f"the transition matrix must be square (M, M), got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ModelError("the transition matrix has NaN or infinite entries")
    return T


def check_initial(initial: Any, M: int) -> np.ndarray:
    """An initial distribution as a finite, non-negative ``(M,)`` float array, not all 0."""
    p0 = real_array(initial, "P(S_0)", ModelError)
    if p0.shape != (M,) or not np.all(np.isfinite(p0)) or (p0 < 0).any() or not p0.sum() > 0:
        raise ModelError(f"the initial distribution must be finite, non-negative, ({M},), not 0")
    return p0


def check_hmm_inputs(
    initial: Any, transition: Any, log_likelihoods: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An HMM's ``initial (M,)``, ``transition (M, M)`` and ``log_likelihoods (T, M)``
    (``T >= 1``) as float arrays, checked together.

    Raises :class:`~dbnoil.errors.DataFormatError` for log-likelihoods that are not a
    ``(T, M)`` array of reals and :class:`~dbnoil.errors.ModelError` for a transition
    matrix or initial distribution that is not finite, of the emissions' ``M``, or
    (for the initial one) non-negative and not all 0.
    """
    L = real_array(log_likelihoods, "log-likelihoods")
    if L.ndim != 2 or L.shape[0] < 1:
        raise DataFormatError(f"log-likelihoods must be (T, M) with T >= 1, got shape {L.shape}")
    Tm = check_transition(transition)
    p0 = real_array(initial, "P(S_0)", ModelError)
    M = L.shape[1]
    if Tm.shape != (M, M) or p0.shape != (M,):
        raise ModelError(
            f"initial {p0.shape} / transition {Tm.shape} shapes do not match the "
            f"emissions' {M} clusters"
        )
    if not np.all(np.isfinite(p0)) or (p0 < 0).any() or not p0.sum() > 0:
        raise ModelError("the initial distribution must be finite, non-negative and not all 0")
    return p0, Tm, L


# ------------------------------------------------------------------ batched kernels
def check_evidence(L: np.ndarray, valid: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The per-step maxima ``(B, T)`` (0 on padding); DataFormatError where a real step is
    impossible under every cluster (``index`` names the sequences of the batch)."""
    if np.isnan(L).any():
        raise DataFormatError("log-likelihoods contain NaN")
    if np.isposinf(L).any():
        raise DataFormatError("log-likelihoods contain +inf")
    mx = np.where(valid, L.max(axis=2), 0.0)
    bad = ~np.isfinite(mx)
    if bad.any():
        b, t = np.argwhere(bad)[0]
        raise DataFormatError(
            f"evidence at step {int(t)}{_of(index, b)} is impossible under every cluster"
        )
    return mx


def _of(index: np.ndarray, b: Any) -> str:
    """`` of sequence i`` for sequence ``index[b]`` of a batch (nothing for ``-1``, the
    one sequence of :func:`hmm_forward` and its siblings)."""
    i = int(index[b])
    return f" of sequence {i}" if i >= 0 else ""


def forward_backward(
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
    mx = check_evidence(L, valid, index)
    # time-major inside the compiled loops: each step's (B, M) block is contiguous
    bt = np.exp(L - mx[:, :, None]).transpose(1, 0, 2).copy()
    vt = np.ascontiguousarray(valid.T)
    alpha_t, c_t, bad_t, bad_i = kernel.forward(kernel_input(p0), kernel_input(Tm), bt, vt)
    if bad_t >= 0:
        where = "under P(S_0)" if bad_t == 0 else "given the past"
        raise DataFormatError(f"evidence at step {bad_t}{_of(index, bad_i)} is impossible {where}")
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


def viterbi_batch(
    p0: np.ndarray, Tm: np.ndarray, L: np.ndarray, valid: np.ndarray, index: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Max-product on a padded batch: ``delta_t(j) = max_i delta_{t-1}(i) + log T_ij + L_t(j)``;
    padded steps keep ``delta`` (identity back-pointers). Returns paths ``(B, T)`` and the
    ``(B,)`` log-probabilities."""
    from dbnoil._kernels import sequence as kernel

    check_evidence(L, valid, index)
    with np.errstate(divide="ignore"):
        logT = np.log(np.asarray(Tm, dtype=float))
        logp0 = np.log(np.asarray(p0, dtype=float))
    paths, logp = kernel.viterbi(
        kernel_input(logp0), kernel_input(logT), L.transpose(1, 0, 2).copy(),
        np.ascontiguousarray(valid.T),
    )
    if not np.all(np.isfinite(logp)):
        i = int(np.argmax(~np.isfinite(logp)))
        what = f"sequence {int(index[i])}" if index[i] >= 0 else "the sequence"
        raise DataFormatError(f"{what} has probability 0 under every path")
    return paths, logp


# ------------------------------------------------------------------ one sequence
def _one(L: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return L[None], np.ones((1, len(L)), dtype=bool), np.full(1, -1, dtype=np.int64)


def hmm_forward(
    initial: np.ndarray, transition: np.ndarray, log_likelihoods: np.ndarray
) -> ClusterFilterResult:
    """The scaled forward algorithm of a discrete HMM.

    ``alpha_t ∝ (alpha_{t-1} T) ⊙ b_t``, normalised every step; emissions enter as
    ``b_t = exp(log_lik_t - max_m log_lik_t)`` and the removed maxima and scaling
    constants are added back in log space, so the recursion is stable at any
    length (tested at ``T = 10,000``) and for emissions far in the tails.

    Parameters
    ----------
    initial:
        ``(M,)`` ``P(S_0)``.
    transition:
        ``(M, M)`` ``T[i, j] = P(S_{t+1} = j | S_t = i)``.
    log_likelihoods:
        ``(T, M)`` ``log p(evidence_t | S_t = m)``.

    Returns
    -------
    ClusterFilterResult
        The filtered distributions and the log-likelihood.

    Raises
    ------
    DataFormatError
        The log-likelihoods are not ``(T, M)`` reals, hold NaN or ``+inf``, or some
        step's evidence is impossible (under every cluster, ``P(S_0)`` or the past).
    ModelError
        ``initial`` or ``transition`` is not a valid distribution / matrix of ``M``.

    Examples
    --------
    >>> import numpy as np
    >>> res = hmm_forward(np.array([0.5, 0.5]), np.eye(2), np.log([[0.9, 0.1]]))
    >>> res.posteriors, round(res.log_likelihood, 6)
    (array([[0.9, 0.1]]), -0.693147)
    """
    p0, Tm, L = check_hmm_inputs(initial, transition, log_likelihoods)
    fb = forward_backward(p0, np.ascontiguousarray(Tm), *_one(L), backward=False)
    steps = fb["log_c"][0]
    return ClusterFilterResult(fb["alpha"][0], float(steps.sum()), steps)


def hmm_smoother(
    initial: np.ndarray, transition: np.ndarray, log_likelihoods: np.ndarray
) -> SmoothedClusters:
    """Forward-backward for a discrete HMM with ``(T, M)`` per-step log-likelihoods
    (scaled, stable at any length; the smoothing counterpart of :func:`hmm_forward`,
    with its arguments and errors)."""
    p0, Tm, L = check_hmm_inputs(initial, transition, log_likelihoods)
    fb = forward_backward(p0, Tm, *_one(L))
    steps = fb["log_c"][0]
    return SmoothedClusters(fb["gamma"][0], fb["alpha"][0], float(steps.sum()), steps)


def hmm_viterbi(
    initial: np.ndarray, transition: np.ndarray, log_likelihoods: np.ndarray
) -> ViterbiPath:
    """Viterbi for a discrete HMM with ``(T, M)`` per-step log-likelihoods (the arguments
    and errors of :func:`hmm_forward`). Ties go to the lowest cluster index."""
    p0, Tm, L = check_hmm_inputs(initial, transition, log_likelihoods)
    paths, logp = viterbi_batch(p0, Tm, *_one(L))
    return ViterbiPath(paths[0], float(logp[0]))
