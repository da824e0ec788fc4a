"""Inference queries on the expert DBN, as pure functions of its parameters.

:class:`dbnoil.dbn.ExpertDBN` exposes each of these as a method; they are kept
here, free of the class, so that each equation is easy to find and test. Every
query is vectorized over a leading batch axis.

Notation: ``M`` clusters, ``D = 2d`` generalized-state dimension, ``B`` batch.

=====================================  ===========================================
query                                  function
=====================================  ===========================================
activated cluster, eq. (5)             :func:`nearest_cluster`
posterior ``P(S | X~)``                :func:`cluster_posterior`
``P(S_{t+k} | S_t)``                   :func:`next_cluster_distribution`
``P(X~_{t+k} | X~_t, S_t)``            :func:`predict_generalized_state`
``P(S_t | X~_{1:t})`` (HMM view)       :func:`filter_clusters`, :func:`hmm_forward`
sampling                               :func:`sample_trajectories`
=====================================  ===========================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbnoil.errors import DataFormatError, ModelError
from dbnoil.gaussian import Gaussian, GaussianMixture, gaussian_logpdf
from dbnoil.seeding import SeedLike, as_generator

__all__ = [
    "ClusterFilterResult",
    "Prediction",
    "SampledTrajectories",
    "cluster_posterior",
    "filter_clusters",
    "hmm_forward",
    "k_step_transition",
    "log_emissions",
    "most_likely_next_cluster",
    "nearest_cluster",
    "next_cluster_distribution",
    "predict_generalized_state",
    "sample_trajectories",
]


def _batch_points(x: np.ndarray, D: int, name: str = "x") -> tuple[np.ndarray, bool]:
    x = np.asarray(x, dtype=float)
    single = x.ndim == 1
    x2 = x[None] if single else x
    if x2.ndim != 2 or x2.shape[1] != D:
        raise DataFormatError(f"{name} must be ({D},) or (B, {D}), got shape {x.shape}")
    if not np.all(np.isfinite(x2)):
        raise DataFormatError(f"{name} has NaN or infinite entries")
    return x2, single


# ------------------------------------------------------------- (a) activated cluster
def nearest_cluster(means: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Eq. (5): ``s = argmin_m ||x - xi~_m||^2``, the activated cluster.

    ``x`` is a generalized state ``(D,)`` / ``(B, D)``, or only its position block
    ``(d,)`` / ``(B, d)``, compared with the centroids' positions. Ties go to the
    lowest index. Returns an int (single input) or ``(B,)`` ints.
    """
    means = np.asarray(means, dtype=float)
    D = means.shape[1]
    x = np.asarray(x, dtype=float)
    width = x.shape[-1] if x.ndim else -1
    if width == D // 2 and D % 2 == 0:
        ref = means[:, : D // 2]
    else:
        ref = means
    xb, single = _batch_points(x, ref.shape[1])
    # ||x||^2 - 2 x.m + ||m||^2, the ||x||^2 term is constant per row
    scores = (ref * ref).sum(1)[None, :] - 2.0 * xb @ ref.T
    idx = np.argmin(scores, axis=1)
    return int(idx[0]) if single else idx


def log_emissions(means: np.ndarray, covariances: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``(B, M)`` ``log N(x_b; xi~_m, Sigma~_m)`` for every point and cluster."""
    xb, _ = _batch_points(x, means.shape[1])
    return gaussian_logpdf(xb[:, None, :], means[None], covariances[None])


def cluster_posterior(
    means: np.ndarray, covariances: np.ndarray, prior: np.ndarray, x: np.ndarray
) -> np.ndarray:
    """``P(S = m | X~ = x) ∝ prior_m N(x; xi~_m, Sigma~_m)``, ``(M,)`` or ``(B, M)``."""
    single = np.asarray(x).ndim == 1
    le = log_emissions(means, covariances, x)
    with np.errstate(divide="ignore"):
        a = le + np.log(np.asarray(prior, dtype=float))[None]
    a -= a.max(axis=1, keepdims=True)
    p = np.exp(a)
    p /= p.sum(axis=1, keepdims=True)
    return p[0] if single else p


# ------------------------------------------------------------- (b) next cluster
def k_step_transition(transition: np.ndarray, k: int) -> np.ndarray:
    """``T^k``: ``P(S_{t+k} = j | S_t = i)``."""
    if not isinstance(k, (int, np.integer)) or k < 0:
        raise ModelError(f"k must be a non-negative integer, got {k!r}")
    return np.linalg.matrix_power(np.asarray(transition, dtype=float), int(k))


def _as_cluster_distribution(s: np.ndarray | int, M: int) -> tuple[np.ndarray, bool]:
    s = np.asarray(s)
    if s.dtype.kind in "iu":
        single = s.ndim == 0
        sb = np.atleast_1d(s)
        if sb.ndim != 1 or sb.min(initial=0) < 0 or sb.max(initial=0) >= M:
            raise DataFormatError(f"cluster indices must lie in 0..{M - 1}, got {s!r}")
        return np.eye(M)[sb], single
    p = np.asarray(s, dtype=float)
    single = p.ndim == 1
    pb = p[None] if single else p
    if pb.ndim != 2 or pb.shape[1] != M:
        raise DataFormatError(f"a cluster distribution must be ({M},) or (B, {M}), got {p.shape}")
    if (pb < 0).any() or not np.allclose(pb.sum(1), 1.0, atol=1e-8):
        raise DataFormatError("a cluster distribution must be non-negative and sum to 1")
    return pb, single


def next_cluster_distribution(
    transition: np.ndarray, s: np.ndarray | int, k: int = 1
) -> np.ndarray:
    """``P(S_{t+k} | S_t = s)``: rows of ``T^k``.

    ``s`` is a cluster index, a ``(B,)`` array of them, or distributions ``(M,)`` /
    ``(B, M)`` over the current cluster. Returns ``(M,)`` or ``(B, M)``.
    """
    T = np.asarray(transition, dtype=float)
    p, single = _as_cluster_distribution(s, T.shape[0])
    for _ in range(k):
        p = p @ T
    return p[0] if single else p


def most_likely_next_cluster(transition: np.ndarray, s: np.ndarray | int, k: int = 1) -> np.ndarray:
    """``argmax_j P(S_{t+k} = j | S_t = s)`` (int or ``(B,)``)."""
    p = next_cluster_distribution(transition, s, k)
    return int(np.argmax(p)) if p.ndim == 1 else np.argmax(p, axis=1)


# ------------------------------------------------------------- (c) predicted state
@dataclass(frozen=True)
class Prediction:
    """``P(X~_{t+k} | X~_t, S_t)`` as a mixture over ``S_{t+k}``.

    Attributes
    ----------
    mixture:
        Weights ``(B, M)`` = ``P(S_{t+k} = m | S_t)``, components ``(B, M, D)`` /
        ``(B, M, D, D)``: the exact mean and covariance of ``X~_{t+k}`` given
        ``S_{t+k} = m`` (exactly Gaussian for ``k = 1``).
    gaussian:
        The moment-matched Gaussian ``(B, D)`` / ``(B, D, D)``, with the mixture's
        exact mean and covariance.
    """

    mixture: GaussianMixture
    gaussian: Gaussian

    def action_block(self) -> Gaussian:
        """``g_a`` (velocity) of the moment-matched prediction (eq. 4)."""
        return self.gaussian.action_block()

    def state_block(self) -> Gaussian:
        """``g_s`` (position) of the moment-matched prediction (eq. 6)."""
        return self.gaussian.state_block()

    def __getitem__(self, item: object) -> Prediction:
        mx = self.mixture
        return Prediction(
            GaussianMixture(mx.weights[item], mx.means[item], mx.covs[item], mx.dim),
            self.gaussian[item],
        )


def predict_generalized_state(
    A: np.ndarray,
    offsets: np.ndarray,
    noise: np.ndarray,
    transition: np.ndarray,
    x: np.ndarray,
    s: np.ndarray | int,
    k: int = 1,
    *,
    x_cov: np.ndarray | None = None,
) -> Prediction:
    """Predict ``X~_{t+k}`` from ``X~_t = x`` (optionally ``N(x, x_cov)``) and ``S_t = s``.

    One step is the exact mixture ``sum_m T[s, m] N(A x + B u_m, Q_m)`` of the
    conditional linear Gaussian CPD. For ``k > 1`` the recursion keeps, for each
    cluster ``m``, the mean and covariance of ``X~`` given ``S = m``: it mixes the
    components by the backward weights ``P(S_{t+j} = m | S_{t+j+1} = n)`` (which is
    exact, as ``X~_{t+j}`` is independent of ``S_{t+j+1}`` given ``S_{t+j}``) and
    propagates them through the CLG. The component moments and the mixture's
    overall mean and covariance are therefore exact at every horizon; only the
    component *shapes* beyond ``k = 1`` are Gaussian approximations (the exact
    ``k``-step law has ``M^k`` components).

    Parameters
    ----------
    A, offsets, noise:
        The CLG's ``A (D, D)``, ``B u_m (M, D)``, ``Q_m (M, D, D)``.
    transition:
        ``(M, M)`` transition matrix.
    x:
        ``(D,)`` or ``(B, D)`` current generalized state(s).
    s:
        Current cluster(s): an index, ``(B,)`` indices, or ``(M,)`` / ``(B, M)``
        distributions.
    k:
        Horizon (``k >= 1``).
    x_cov:
        Optional uncertainty of ``x``, ``(D, D)`` or ``(B, D, D)``.
    """
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise ModelError(f"k must be a positive integer, got {k!r}")
    A = np.asarray(A, dtype=float)
    D = A.shape[0]
    M = offsets.shape[0]
    xb, single = _batch_points(x, D)
    w, single_s = _as_cluster_distribution(s, M)
    if w.shape[0] == 1 and xb.shape[0] > 1:
        w = np.repeat(w, xb.shape[0], axis=0)
    if xb.shape[0] == 1 and w.shape[0] > 1:
        xb = np.repeat(xb, w.shape[0], axis=0)
    if w.shape[0] != xb.shape[0]:
        raise DataFormatError(f"{xb.shape[0]} states but {w.shape[0]} cluster inputs")
    B = xb.shape[0]
    T = np.asarray(transition, dtype=float)
    # step 1: all components start from the same X~_t
    w1 = w @ T
    mean = np.einsum("de,be->bd", A, xb)[:, None, :] + offsets[None]  # (B, M, D)
    if x_cov is None:
        cov = np.broadcast_to(noise, (B, M, D, D)).copy()
    else:
        xc = np.broadcast_to(np.asarray(x_cov, dtype=float), (B, D, D))
        cov = (A @ xc @ A.T)[:, None] + noise[None]
    w = w1
    for _ in range(k - 1):
        joint = w[:, :, None] * T[None]  # (B, m, n)
        w_next = joint.sum(axis=1)
        safe = np.where(w_next > 0, w_next, 1.0)
        c = joint / safe[:, None, :]  # P(S=m | S'=n)
        c = np.where(w_next[:, None, :] > 0, c, 1.0 / M)
        mix_mean = np.einsum("bmn,bmd->bnd", c, mean)
        dev = mean[:, :, None, :] - mix_mean[:, None, :, :]  # (B, m, n, D)
        mix_cov = np.einsum("bmn,bmde->bnde", c, cov) + np.einsum(
            "bmn,bmnd,bmne->bnde", c, dev, dev
        )
        mean = np.einsum("de,bne->bnd", A, mix_mean) + offsets[None]
        cov = np.einsum("de,bnef,gf->bndg", A, mix_cov, A) + noise[None]
        w = w_next
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    mixture = GaussianMixture(w, mean, cov, D // 2)
    pred = Prediction(mixture, mixture.moment_match())
    return pred[0] if (single and single_s) else pred


# ------------------------------------------------------------- (d) HMM filtering
@dataclass(frozen=True)
class ClusterFilterResult:
    """Exact discrete filtering ``P(S_t | X~_{1:t})``.

    Attributes
    ----------
    posteriors:
        ``(T, M)`` filtered cluster distributions.
    log_likelihood:
        ``log p(X~_{1:T})`` under the HMM view of the DBN.
    step_log_likelihood:
        ``(T,)`` ``log p(X~_t | X~_{1:t-1})`` (they sum to ``log_likelihood``).
    """

    posteriors: np.ndarray
    log_likelihood: float
    step_log_likelihood: np.ndarray

    @property
    def map_clusters(self) -> np.ndarray:
        """``(T,)`` the most probable cluster at each step."""
        return np.argmax(self.posteriors, axis=1)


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
    """
    L = np.asarray(log_likelihoods, dtype=float)
    if L.ndim != 2:
        raise DataFormatError(f"log-likelihoods must be (T, M), got shape {L.shape}")
    T_len, M = L.shape
    Tm = np.ascontiguousarray(transition, dtype=float)
    if Tm.shape != (M, M) or np.asarray(initial).shape != (M,):
        raise ModelError("initial/transition shapes do not match the emissions")
    if np.isnan(L).any():
        raise DataFormatError("log-likelihoods contain NaN")
    mx = L.max(axis=1)
    if not np.all(np.isfinite(mx)):
        bad = int(np.argmax(~np.isfinite(mx)))
        raise DataFormatError(f"evidence at step {bad} is impossible under every cluster")
    b = np.exp(L - mx[:, None])
    post = np.empty((T_len, M))
    steps = np.empty(T_len)
    a = np.asarray(initial, dtype=float) * b[0]
    c = a.sum()
    if c <= 0:
        raise DataFormatError("evidence at step 0 is impossible under P(S_0)")
    post[0] = a / c
    steps[0] = np.log(c)
    for t in range(1, T_len):
        a = (post[t - 1] @ Tm) * b[t]
        c = a.sum()
        if c <= 0:
            raise DataFormatError(f"evidence at step {t} is impossible given the past")
        post[t] = a / c
        steps[t] = np.log(c)
    steps += mx
    return ClusterFilterResult(post, float(steps.sum()), steps)


def filter_clusters(
    initial: np.ndarray,
    transition: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    gs: np.ndarray,
) -> ClusterFilterResult:
    """``P(S_t | X~_{1:t})`` with the cluster Gaussians as emissions (the HMM view)."""
    gs = np.asarray(gs, dtype=float)
    if gs.ndim != 2 or gs.shape[0] < 1:
        raise DataFormatError(f"generalized states must be (T, D), got shape {gs.shape}")
    return hmm_forward(initial, transition, log_emissions(means, covariances, gs))


# ------------------------------------------------------------- (f) sampling
@dataclass(frozen=True)
class SampledTrajectories:
    """Trajectories generated by the DBN.

    Attributes
    ----------
    clusters:
        ``(n, T)`` sampled ``S_t``.
    states:
        ``(n, T, D)`` sampled ``X~_t``.
    observations:
        ``(n, T, d)`` sampled ``Z_t``.
    """

    clusters: np.ndarray
    states: np.ndarray
    observations: np.ndarray


def sample_trajectories(
    initial: np.ndarray,
    transition: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    A: np.ndarray,
    offsets: np.ndarray,
    noise: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    n_steps: int,
    *,
    n: int = 1,
    start_cluster: int | np.ndarray | None = None,
    start_state: np.ndarray | None = None,
    seed: SeedLike = None,
) -> SampledTrajectories:
    """Ancestral sampling of the unrolled DBN.

    ``S_0 ~ P(S_0)`` (or ``start_cluster``), ``X~_0 ~ N(xi~_{S_0}, Sigma~_{S_0})`` (or
    ``start_state``), then ``S_{t+1} ~ T[S_t]``, ``X~_{t+1} ~ N(A X~_t + B u_{S_{t+1}},
    Q_{S_{t+1}})`` and ``Z_t ~ N(H X~_t, R)``.
    """
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ModelError(f"n_steps must be a positive integer, got {n_steps!r}")
    rng = as_generator(seed)
    M, D = means.shape
    d = H.shape[0]
    T = np.asarray(transition, dtype=float)
    cum = np.cumsum(T, axis=1)
    cum[:, -1] = 1.0
    S = np.empty((n, n_steps), dtype=np.int64)
    X = np.empty((n, n_steps, D))
    if start_cluster is None:
        p0 = np.asarray(initial, dtype=float)
        S[:, 0] = np.minimum(np.searchsorted(np.cumsum(p0), rng.random(n), side="right"), M - 1)
    else:
        S[:, 0] = np.broadcast_to(np.asarray(start_cluster, dtype=np.int64), (n,))
        if S[:, 0].min() < 0 or S[:, 0].max() >= M:
            raise DataFormatError(f"start_cluster must lie in 0..{M - 1}")
    chol_c = np.linalg.cholesky(covariances)
    chol_q = np.linalg.cholesky(noise)
    chol_r = np.linalg.cholesky(R)
    if start_state is None:
        eps = rng.standard_normal((n, D))
        X[:, 0] = means[S[:, 0]] + np.einsum("nde,ne->nd", chol_c[S[:, 0]], eps)
    else:
        X[:, 0] = np.broadcast_to(np.asarray(start_state, dtype=float), (n, D))
    for t in range(1, n_steps):
        u = rng.random(n)
        S[:, t] = np.minimum((u[:, None] > cum[S[:, t - 1]]).sum(axis=1), M - 1)
        eps = rng.standard_normal((n, D))
        X[:, t] = (
            X[:, t - 1] @ A.T + offsets[S[:, t]] + np.einsum("nde,ne->nd", chol_q[S[:, t]], eps)
        )
    Z = X @ H.T + rng.standard_normal((n, n_steps, d)) @ chol_r.T
    return SampledTrajectories(S, X, Z)
