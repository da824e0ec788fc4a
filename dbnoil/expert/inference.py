"""Inference queries on the expert DBN, as pure functions of its parameters.

:class:`dbnoil.expert.dbn.ExpertDBN` exposes each of these as a method; they are kept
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
``log N(x; xi~_m, Sigma~_m)``          :func:`cluster_logpdf`
the first step's cluster               :func:`initial_distribution`
=====================================  ===========================================

The sequence queries (filtering, smoothing, Viterbi, likelihood) are in
:mod:`dbnoil.expert.sequence`, the HMM algorithms under them in :mod:`dbnoil.expert.hmm`,
sampling in :mod:`dbnoil.expert.sampling`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dbnoil._core.reprs import dataclass_repr
from dbnoil._core.validation import int_at_least, real_array
from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert._deprecation import UNSET, initial_name, warn
from dbnoil.expert.gaussian import (
    Gaussian,
    GaussianMixture,
    _chol,
    cholesky_factors,
    factored_logpdf,
)
from dbnoil.expert.hmm import ClusterFilterResult, check_transition, hmm_forward
from dbnoil.expert.params import ExpertParams

__all__ = [
    "INITIAL_CHOICES",
    "ClusterFilterResult",
    "Initial",
    "Prediction",
    "cluster_logpdf",
    "cluster_posterior",
    "hmm_forward",
    "initial_distribution",
    "k_step_transition",
    "most_likely_next_cluster",
    "nearest_cluster",
    "next_cluster_distribution",
    "predict_generalized_state",
    "stationary_distribution",
]

#: The named choices of ``initial=`` (see :func:`initial_distribution`).
INITIAL_CHOICES = ("start", "prior", "stationary", "uniform")
#: ``initial=``: one of :data:`INITIAL_CHOICES` or an explicit ``(M,)`` distribution.
Initial = Literal["start", "prior", "stationary", "uniform"] | np.ndarray


# ------------------------------------------------------------- validation helpers
def _check_int(value: Any, name: str, minimum: int) -> int:
    """A Python ``int >= minimum`` (numpy integers accepted; bools and floats refused)."""
    return int_at_least(name, value, minimum)


def _check_means(means: Any) -> np.ndarray:
    m = real_array(means, "the cluster means", ModelError)
    if m.ndim != 2 or m.shape[0] < 1 or m.shape[1] < 1:
        raise ModelError(f"the cluster means must be (M, D), got shape {m.shape}")
    return m


def _batch_points(x: Any, D: int, name: str = "x") -> tuple[np.ndarray, bool]:
    x = real_array(x, name)
    single = x.ndim == 1
    x2 = x[None] if single else x
    if x2.ndim != 2 or x2.shape[1] != D:
        raise DataFormatError(f"{name} must be ({D},) or (B, {D}), got shape {x.shape}")
    if not np.isfinite(x2).all():
        raise DataFormatError(f"{name} has NaN or infinite entries")
    return x2, single


def _pow2_scale(*arrays: np.ndarray) -> float:
    """A power of two that brings the largest magnitude of ``arrays`` to about 1 when it is
    huge (so that squares do not overflow), else 1; scaling by it is exact."""
    big = max((float(np.abs(a).max()) if a.size else 0.0) for a in arrays)
    if big <= 1e150:
        return 1.0
    return math.ldexp(1.0, int(np.frexp(big)[1]) - 1)  # big / scale in [1, 2)


# ------------------------------------------------------------- (a) activated cluster
def nearest_cluster(means: np.ndarray, x: np.ndarray) -> np.ndarray:
    """eq. (5): ``s = argmin_m ||x - xi~_m||^2``, the activated cluster.

    ``x`` is a generalized state ``(D,)`` / ``(B, D)``, or only its position block
    ``(d,)`` / ``(B, d)``, compared with the centroids' positions. Ties go to the
    lowest index. Returns an int (single input) or ``(B,)`` ints.

    Raises :class:`~dbnoil.errors.DataFormatError` when ``x`` is not real numbers of
    one of those shapes or holds NaN or infinite values.
    """
    means = _check_means(means)
    D = means.shape[1]
    x = real_array(x, "x")
    width = x.shape[-1] if x.ndim else -1
    if width == D // 2 and D % 2 == 0:
        ref = means[:, : D // 2]
    else:
        ref = means
    xb, single = _batch_points(x, ref.shape[1])
    # ||x||^2 - 2 x.m + ||m||^2, the ||x||^2 term is constant per row
    with np.errstate(over="ignore", invalid="ignore"):
        scores = (ref * ref).sum(1)[None, :] - 2.0 * xb @ ref.T
    if not np.isfinite(scores).all():  # far-away points: rescale exactly (a power of 2)
        scale = _pow2_scale(xb, ref)
        xs, rs = xb / scale, ref / scale
        scores = (rs * rs).sum(1)[None, :] - 2.0 * xs @ rs.T
    idx = np.argmin(scores, axis=1)
    return int(idx[0]) if single else idx


def cluster_logpdf(means: np.ndarray, covariances: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``(B, M)`` ``log N(x; xi~_m, Sigma~_m)`` for every point ``(B, D)`` and cluster.

    Far from every cluster the densities underflow: an entry is ``-inf`` when the
    log-density is below the floating-point range (never NaN for finite ``x``).

    Examples
    --------
    >>> import numpy as np
    >>> cluster_logpdf(np.zeros((1, 2)), np.eye(2)[None], np.zeros((1, 2))).round(4)
    array([[-1.8379]])
    """
    means = _check_means(means)
    xb, _ = _batch_points(x, means.shape[1])
    covs = real_array(covariances, "the cluster covariances", ModelError)
    if covs.shape != (*means.shape, means.shape[1]):
        raise ModelError(
            f"the cluster covariances must be {(*means.shape, means.shape[1])}, got {covs.shape}"
        )
    # one Cholesky factor per cluster, then one matrix product for all (point, cluster) pairs
    return factored_logpdf(cholesky_factors(means, covs), xb)


def _whitened(means: np.ndarray, covariances: Any, xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``y[b, m] = L_m^{-1} (x_b - xi~_m)`` (``Sigma~_m = L_m L_m^T``) and ``log det Sigma~_m``."""
    M, D = means.shape
    covs = real_array(covariances, "the cluster covariances", ModelError)
    if covs.shape != (M, D, D):
        raise ModelError(f"the cluster covariances must be {(M, D, D)}, got shape {covs.shape}")
    L = _chol(covs)
    logdet = 2.0 * np.sum(np.log(np.diagonal(L, axis1=-2, axis2=-1)), axis=-1)
    with np.errstate(over="ignore", invalid="ignore"):
        diff = xb[:, None, :] - means[None]
        y = np.linalg.solve(L[None], diff[..., None])[..., 0]
    return y, logdet


def cluster_posterior(
    means: np.ndarray, covariances: np.ndarray, prior: np.ndarray, x: np.ndarray
) -> np.ndarray:
    """``P(S = m | X~ = x) ∝ prior_m N(x; xi~_m, Sigma~_m)``, ``(M,)`` or ``(B, M)``.

    Computed in log space from the squared Mahalanobis distances *relative to the
    smallest one* (after an exact rescaling of the whitened residuals), so that it
    stays finite where every density underflows: far from every cluster (say a
    state at ``1e200``) the posterior concentrates on the cluster(s) with the
    smallest Mahalanobis distance, as it does in exact arithmetic, instead of
    ``0 / 0 = NaN``. Only when the whitened residuals themselves overflow (a state
    near the largest float) is there no answer: then
    :class:`~dbnoil.errors.DataFormatError` says the state is too far from every cluster.

    Beyond :data:`dbnoil.expert.checks.FAR_MAHALANOBIS` (37.6) from every cluster
    every density underflows relative to its peak and the model holds no
    information: the posterior's mode (the smallest Mahalanobis distance) and the
    activated cluster of eq. (5) (:func:`nearest_cluster`, the nearest centroid) may
    then name different clusters, as they do in exact arithmetic.
    :func:`dbnoil.expert.checks.far_state_note` says so in words, and ``dbnoil query``
    prints it (``far_from_every_cluster`` in its JSON).
    """
    means = _check_means(means)
    M = means.shape[0]
    xb, single = _batch_points(x, means.shape[1])
    p_prior = real_array(prior, "the cluster prior", ModelError)
    if p_prior.shape != (M,) or not np.all(np.isfinite(p_prior)) or (p_prior < 0).any():
        raise ModelError(f"the cluster prior must be a distribution over {M} clusters")
    if not p_prior.sum() > 0:
        raise ModelError("the cluster prior is zero everywhere")
    y, logdet = _whitened(means, covariances, xb)
    if not np.all(np.isfinite(y)):
        bad = int(np.argmax(~np.isfinite(y).reshape(len(xb), -1).all(axis=1)))
        raise DataFormatError(
            f"x[{bad}] is too far from every cluster to compute P(S | X~) "
            "(its Mahalanobis distances overflow)"
        )
    s = np.abs(y).max(axis=(1, 2))
    s = np.where(s > 0, s, 1.0)[:, None]  # (B, 1)
    yn = y / s[:, :, None]
    q = np.einsum("bmd,bmd->bm", yn, yn)  # squared Mahalanobis / s^2, in [0, M D]
    allowed = (p_prior > 0)[None, :]
    q_min = np.where(allowed, q, np.inf).min(axis=1, keepdims=True)
    dq = np.where(allowed, q - q_min, 0.0)
    with np.errstate(over="ignore", divide="ignore"):
        quad = -0.5 * s * (s * dq)  # -(d2_m - d2_min) / 2, -inf where it overflows
        a = np.log(p_prior)[None] - 0.5 * logdet[None] + quad
    a -= a.max(axis=1, keepdims=True)
    p = np.exp(a)
    p /= p.sum(axis=1, keepdims=True)
    return p[0] if single else p


# ------------------------------------------------------------- (b) next cluster
def _is_stochastic(T: np.ndarray) -> bool:
    return bool((T >= 0).all() and np.abs(T.sum(axis=1) - 1.0).max() <= 1e-6)


def _propagate(p: np.ndarray, T: np.ndarray, k: int) -> np.ndarray:
    """``p T^k`` for ``(B, M)`` rows ``p``: ``k`` vector-matrix products when that is
    cheaper, else through :func:`_power`."""
    B, M = p.shape
    if k * B * M <= 2 * k.bit_length() * M * M + B * M:
        for _ in range(k):
            p = p @ T
        return p
    return p @ _power(T, k)


def _power(T: np.ndarray, k: int) -> np.ndarray:
    """``T^k`` by repeated squaring (``O(M^3 log k)``, like ``np.linalg.matrix_power``).

    For a stochastic ``T`` every product is renormalised to rows summing to 1, so
    the rounding drift of the row sums (which grows like ``k * eps`` otherwise)
    does not build up at large ``k``.
    """
    if k <= 1:
        return np.eye(T.shape[0]) if k == 0 else T.copy()
    if not _is_stochastic(T):
        return np.linalg.matrix_power(T, k)

    def renorm(P: np.ndarray) -> np.ndarray:
        P = np.clip(P, 0.0, None)
        return P / P.sum(axis=1, keepdims=True)

    result: np.ndarray | None = None
    base = renorm(T)
    while k:
        if k & 1:
            result = base if result is None else renorm(result @ base)
        k >>= 1
        if k:
            base = renorm(base @ base)
    return np.eye(T.shape[0]) if result is None else result


def k_step_transition(transition: np.ndarray, k: int) -> np.ndarray:
    """``T^k``: ``P(S_{t+k} = j | S_t = i)``, by repeated squaring (``O(M^3 log k)``).

    ``k`` is an integer ``>= 0`` (:class:`~dbnoil.errors.ConfigError` otherwise).
    """
    k = _check_int(k, "k", 0)
    return _power(check_transition(transition), k)


def _as_cluster_distribution(s: np.ndarray | int, M: int) -> tuple[np.ndarray, bool]:
    """Cluster input ``s`` as ``(B, M)`` distributions, and whether it was a single one.

    Integer input (a scalar or ``(B,)``) are indices; real input ``(M,)`` / ``(B, M)``
    are distributions. Anything else raises :class:`~dbnoil.errors.DataFormatError`.
    """
    what = f"a cluster must be an index in 0..{M - 1} or a distribution over the {M} clusters"
    if isinstance(s, (str, bytes, bool, np.bool_)):
        raise DataFormatError(f"{what}, got {s!r}")
    try:
        raw = np.asarray(s)
    except (ValueError, TypeError) as exc:
        raise DataFormatError(f"{what} ({exc})") from None
    if raw.dtype.kind == "b":
        raise DataFormatError(f"{what}, got booleans")
    if raw.dtype.kind in "iu":
        single = raw.ndim == 0
        sb = np.atleast_1d(raw)
        if sb.ndim != 1:
            raise DataFormatError(
                f"cluster indices must be a scalar or a (B,) array, got shape {raw.shape}"
            )
        if sb.min(initial=0) < 0 or sb.max(initial=0) >= M:
            raise DataFormatError(f"cluster indices must lie in 0..{M - 1}, got {s!r}")
        return np.eye(M)[sb], single
    p = real_array(raw, "a cluster distribution")
    single = p.ndim == 1
    pb = p[None] if single else p
    if pb.ndim != 2 or pb.shape[1] != M:
        raise DataFormatError(
            f"a cluster must be an index, (B,) indices or a distribution (M,) / (B, M) "
            f"with M = {M}, got shape {p.shape}"
        )
    if not np.all(np.isfinite(pb)):
        raise DataFormatError("a cluster distribution has NaN or infinite entries")
    if (pb < 0).any() or not np.allclose(pb.sum(1), 1.0, atol=1e-8):
        raise DataFormatError("a cluster distribution must be non-negative and sum to 1")
    return pb, single


def next_cluster_distribution(
    transition: np.ndarray, s: np.ndarray | int, k: int = 1
) -> np.ndarray:
    """``P(S_{t+k} | S_t = s)``: rows of ``T^k``.

    ``s`` is a cluster index, a ``(B,)`` array of them, or distributions ``(M,)`` /
    ``(B, M)`` over the current cluster. Returns ``(M,)`` or ``(B, M)``. ``k`` is an
    integer ``>= 0`` (``k = 0`` gives ``s`` itself); ``T^k`` comes by repeated
    squaring, so any ``k`` (``10**8`` or more) costs ``O(M^3 log k)``.

    Raises :class:`~dbnoil.errors.ConfigError` for a bad ``k`` and
    :class:`~dbnoil.errors.DataFormatError` for a bad ``s``.
    """
    T = check_transition(transition)
    k = _check_int(k, "k", 0)
    p, single = _as_cluster_distribution(s, T.shape[0])
    if k:
        p = _propagate(p, T, k)
    return p[0] if single else p


def most_likely_next_cluster(transition: np.ndarray, s: np.ndarray | int, k: int = 1) -> np.ndarray:
    """``argmax_j P(S_{t+k} = j | S_t = s)`` (int or ``(B,)``); ``k`` as in
    :func:`next_cluster_distribution`."""
    p = next_cluster_distribution(transition, s, k)
    return int(np.argmax(p)) if p.ndim == 1 else np.argmax(p, axis=1)


# ------------------------------------------------------------- (c) predicted state
@dataclass(frozen=True, repr=False)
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

    __repr__ = dataclass_repr

    mixture: GaussianMixture
    gaussian: Gaussian

    def action_block(self) -> Gaussian:
        """``g_a`` (velocity) of the moment-matched prediction (eq. (4))."""
        return self.gaussian.action_block()

    def state_block(self) -> Gaussian:
        """``g_s`` (position) of the moment-matched prediction (eq. (6))."""
        return self.gaussian.state_block()

    def __getitem__(self, item: object) -> Prediction:
        mx = self.mixture
        return Prediction(
            GaussianMixture(mx.weights[item], mx.means[item], mx.covs[item], mx.dim),
            self.gaussian[item],
        )


def _check_x_cov(x_cov: Any, B: int, D: int) -> np.ndarray:
    """``x_cov`` as ``(B, D, D)``: finite, symmetric and positive semi-definite."""
    c = real_array(x_cov, "x_cov")
    if c.shape == (D, D):
        c = c[None]
    if c.ndim != 3 or c.shape[1:] != (D, D) or c.shape[0] not in (1, B):
        want = f"({D}, {D})" + (f" or ({B}, {D}, {D})" if B > 1 else "")
        raise DataFormatError(f"x_cov must be {want}, got shape {np.shape(x_cov)}")
    if not np.all(np.isfinite(c)):
        raise DataFormatError("x_cov has NaN or infinite entries")
    scale = np.abs(c).max(axis=(1, 2)) + 1.0
    asym = np.abs(c - np.swapaxes(c, 1, 2)).max(axis=(1, 2))
    if (asym > 1e-9 * scale).any():
        i = int(np.argmax(asym > 1e-9 * scale))
        label = f"x_cov[{i}]" if c.shape[0] > 1 else "x_cov"
        raise DataFormatError(f"{label} is not symmetric")
    c = 0.5 * (c + np.swapaxes(c, 1, 2))
    low = np.linalg.eigvalsh(c).min(axis=1)
    if (low < -1e-10 * scale).any():
        i = int(np.argmax(low < -1e-10 * scale))
        label = f"x_cov[{i}]" if c.shape[0] > 1 else "x_cov"
        raise DataFormatError(
            f"{label} is not positive semi-definite (smallest eigenvalue {low[i]:.3g})"
        )
    return np.broadcast_to(c, (B, D, D))


#: Elements of the ``(P, M, B)`` blocks of one call of :func:`_predict_further`.
_PREDICT_BLOCK = 1 << 16


def _predict_further(
    A: np.ndarray,
    offsets: np.ndarray,
    noise: np.ndarray,
    T: np.ndarray,
    w: np.ndarray,
    Ax: np.ndarray,
    start_cov: np.ndarray | None,
    steps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The per-cluster moment recursion of :func:`predict_generalized_state` from the
    one-step components ``N(A x + B u_m, A x_cov A^T + Q_m)`` (``Ax (B, D)``,
    ``start_cov (B, D, D)`` or ``None``) with weights ``w (B, M)``, ``steps`` more steps.

    Each step costs ``O(B M^2 D^2)`` in a few matrix products, so the total is linear
    in ``steps`` (no ``(B, M, M, ...)`` array is formed). The work is done entry-major,
    ``(D or P, M, B)`` with the covariances kept as their ``P = D (D + 1) / 2`` upper
    entries: every elementwise operation then runs over long contiguous rows, and mixing
    over the clusters with ``P(S = m | S' = n) = w_m T_mn / w'_n`` is one product with
    ``T^T`` per entry. The mixed covariance is the mixed second moment about each state's
    overall mean minus the outer product of the mixed mean offset (centring keeps the
    rounding at the scale of the spread), and ``A Sigma A^T`` is one product with the
    packed ``A (x) A``. Returns ``w (B, M)``, ``mean (B, M, D)``, ``cov (B, M, D, D)``.
    """
    B, M = w.shape
    D = A.shape[0]
    iu, ju = np.triu_indices(D)
    P = iu.size
    # (A S A^T)_ij = sum_{k <= l} (A_ik A_jl + [k != l] A_il A_jk) S_kl on the packed entries
    AA = A[iu][:, iu] * A[ju][:, ju] + np.where(iu != ju, 1.0, 0.0)[None] * (
        A[iu][:, ju] * A[ju][:, iu]
    )
    TT = np.ascontiguousarray(T.T)
    wc = np.ascontiguousarray(w.T)  # (M, B)
    mc = Ax.T[:, None, :] + offsets.T[:, :, None]  # (D, M, B)
    cc = np.empty((P, M, B))
    for p in range(P):
        cc[p] = noise[:, iu[p], ju[p]][:, None]
        if start_cov is not None:
            cc[p] += start_cov[:, iu[p], ju[p]][None, :]
    off = offsets.T[:, :, None]  # (D, M, 1)
    q = noise[:, iu, ju].T[:, :, None]  # (P, M, 1)
    mix_cov = np.empty_like(cc)  # buffers reused by every step
    outer = np.empty_like(cc)
    dm = np.empty_like(mc)
    mix_dm = np.empty_like(mc)

    def packed_outer(v: np.ndarray) -> np.ndarray:
        for p in range(P):
            np.multiply(v[iu[p]], v[ju[p]], out=outer[p])
        return outer

    for _ in range(steps):
        w_next = TT @ wc  # (n, B)
        ref = np.einsum("mb,dmb->db", wc, mc)[:, None, :]  # (D, 1, B)
        np.subtract(mc, ref, out=dm)
        cc += packed_outer(dm)
        empty = w_next <= 0
        if empty.any():  # unreachable next clusters: uniform P(S = m | S' = n) = 1 / M
            nb = np.nonzero(empty)
            uniform_cov = cc.mean(axis=1)[:, nb[1]]
            uniform_dm = dm.mean(axis=1)[:, nb[1]]
        cc *= wc
        dm *= wc
        safe = np.where(empty, 1.0, w_next)
        np.matmul(TT, cc, out=mix_cov)  # (P, n, B): one product with T^T per entry
        mix_cov /= safe
        np.matmul(TT, dm, out=mix_dm)
        mix_dm /= safe
        if empty.any():
            mix_cov[:, nb[0], nb[1]] = uniform_cov
            mix_dm[:, nb[0], nb[1]] = uniform_dm
        mix_cov -= packed_outer(mix_dm)
        mix_dm += ref
        mc = (A @ mix_dm.reshape(D, M * B)).reshape(D, M, B) + off
        np.matmul(AA, mix_cov.reshape(P, M * B), out=cc.reshape(P, M * B))
        cc += q
        wc = w_next
    # back to (B, M, ...), entry by entry (exactly symmetric by construction)
    cov = np.empty((B, M, D, D))
    for p in range(P):
        v = cc[p].T
        cov[:, :, iu[p], ju[p]] = v
        if iu[p] != ju[p]:
            cov[:, :, ju[p], iu[p]] = v
    mean = np.empty((B, M, D))
    for i in range(D):
        mean[:, :, i] = mc[i].T
    return np.ascontiguousarray(wc.T), mean, cov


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
        Optional uncertainty of ``x``: a finite, symmetric, positive semi-definite
        ``(D, D)`` matrix, or ``(B, D, D)`` (one per state).

    Raises
    ------
    ConfigError
        ``k`` is not an integer ``>= 1``.
    DataFormatError
        ``x``, ``s`` or ``x_cov`` has the wrong shape or type, holds NaN or infinite
        values, or ``x_cov`` is not symmetric positive semi-definite.
    ModelError
        The CLG's or the transition matrix's shapes disagree.
    """
    k = _check_int(k, "k", 1)
    A = real_array(A, "A", ModelError)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
        raise ModelError(f"A must be a square (D, D) matrix, got shape {A.shape}")
    D = A.shape[0]
    offsets = real_array(offsets, "the CLG offsets B u_m", ModelError)
    if offsets.ndim != 2 or offsets.shape[1] != D:
        raise ModelError(f"the CLG offsets must be (M, {D}), got shape {offsets.shape}")
    M = offsets.shape[0]
    noise = real_array(noise, "the process noise", ModelError)
    if noise.shape != (M, D, D):
        raise ModelError(f"the process noise must be {(M, D, D)}, got shape {noise.shape}")
    T = check_transition(transition)
    if T.shape != (M, M):
        raise ModelError(f"the transition matrix is {T.shape}, the CLG has {M} clusters")
    xb, single = _batch_points(x, D)
    w, single_s = _as_cluster_distribution(s, M)
    if w.shape[0] == 1 and xb.shape[0] > 1:
        w = np.repeat(w, xb.shape[0], axis=0)
    if xb.shape[0] == 1 and w.shape[0] > 1:
        xb = np.repeat(xb, w.shape[0], axis=0)
    if w.shape[0] != xb.shape[0]:
        raise DataFormatError(f"{xb.shape[0]} states but {w.shape[0]} cluster inputs")
    B = xb.shape[0]
    xc = None if x_cov is None else _check_x_cov(x_cov, B, D)
    # step 1: all components start from the same X~_t
    w1 = w @ T
    Ax = np.einsum("de,be->bd", A, xb)  # (B, D)
    start_cov = None if xc is None else A @ xc @ A.T  # (B, D, D)
    if k > 1:  # in blocks of states that stay in cache (symmetric by construction)
        w = np.empty((B, M))
        mean = np.empty((B, M, D))
        cov = np.empty((B, M, D, D))
        step = max(1, _PREDICT_BLOCK // (M * D * D))
        for lo in range(0, B, step):
            blk = slice(lo, lo + step)
            sc = None if start_cov is None else start_cov[blk]
            w[blk], mean[blk], cov[blk] = _predict_further(
                A, offsets, noise, T, w1[blk], Ax[blk], sc, k - 1
            )
    else:
        w = w1
        mean = Ax[:, None, :] + offsets[None]  # (B, M, D)
        if start_cov is None:
            cov = np.broadcast_to(noise, (B, M, D, D)).copy()
        else:
            cov = start_cov[:, None] + noise[None]
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    mixture = GaussianMixture(w, mean, cov, D // 2)
    pred = Prediction(mixture, mixture.moment_match())
    return pred[0] if (single and single_s) else pred


# ------------------------------------------------------------- (d) the first cluster
def stationary_distribution(transition: np.ndarray) -> np.ndarray:
    r"""A stationary distribution ``pi`` of the Markov chain ``T`` (``pi T = pi``).

    Exact linear algebra on the chain's structure, not an eigen-solver or a power
    iteration: the closed communicating classes are found from the non-zero pattern
    of ``T`` (strongly connected components with no transition leaving them), each
    closed class gets its own stationary distribution (the unique solution of
    ``pi_C (I - T_CC) = 0``, ``sum pi_C = 1``, as the chain is irreducible there;
    periodic classes are fine), and the classes are weighted by the probability
    that the chain *started from the uniform distribution* ends up in them
    (absorption probabilities through the transient clusters, ``(I - Q)^{-1}``).

    * **Irreducible chain** (one class, e.g. the default expert): the unique
      stationary distribution.
    * **Reducible chain** (several closed classes, absorbing clusters or transient
      ones): the stationary distribution is not unique; the one returned is the
      long-run (Cesàro) average ``lim (1/n) sum_{t<n} u T^t`` of the chain started
      from the uniform ``u``. Transient clusters get probability 0 and all the
      mass sits in the closed classes: for a chain that ends in absorbing clusters
      (trajectories that stop at a goal) that is the goal clusters only, which is
      rarely what a filter of a window cut from a trajectory wants (use the
      cluster prior there, ``initial="prior"``).

    Raises :class:`~dbnoil.errors.ModelError` when ``T`` is not a square stochastic matrix.
    """
    T = check_transition(transition)
    M = T.shape[0]
    if (T < 0).any() or not np.allclose(T.sum(axis=1), 1.0, atol=1e-6):
        raise ModelError("the transition matrix must be stochastic (rows of non-negative sums 1)")
    from scipy.sparse.csgraph import connected_components

    edges = T > 0
    n_comp, comp = connected_components(edges, directed=True, connection="strong")
    rows, cols = np.nonzero(edges)
    leaving = comp[rows] != comp[cols]
    closed = np.ones(n_comp, dtype=bool)
    closed[comp[rows[leaving]]] = False
    recurrent = closed[comp]
    start = np.full(M, 1.0 / M)
    mass = np.where(recurrent, start, 0.0)  # where the uniform start ends, per cluster
    transient = np.nonzero(~recurrent)[0]
    if transient.size:
        rec = np.nonzero(recurrent)[0]
        Q = T[np.ix_(transient, transient)]
        visits = np.linalg.solve((np.eye(transient.size) - Q).T, start[transient])
        mass[rec] += visits @ T[np.ix_(transient, rec)]
    pi = np.zeros(M)
    for c in np.nonzero(closed)[0]:
        idx = np.nonzero(comp == c)[0]
        weight = mass[idx].sum()
        if idx.size == 1:
            pi[idx] = weight
            continue
        P = T[np.ix_(idx, idx)]
        P = P / P.sum(axis=1, keepdims=True)
        n = idx.size
        lhs = (np.eye(n) - P).T
        lhs[-1] = 1.0  # replace one (redundant) balance equation by sum(pi_C) = 1
        rhs = np.zeros(n)
        rhs[-1] = 1.0
        try:
            pc = np.linalg.solve(lhs, rhs)
        except np.linalg.LinAlgError:  # pragma: no cover - irreducible classes are regular
            pc = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        pc = np.clip(pc, 0.0, None)
        pi[idx] = weight * pc / pc.sum()
    pi = np.clip(pi, 0.0, None)
    return pi / pi.sum()


def _check_distribution(p: Any, M: int | None, name: str) -> np.ndarray:
    arr = real_array(p, name, ConfigError)
    if arr.ndim != 1 or (M is not None and arr.shape != (M,)):
        want = f"({M},)" if M is not None else "(M,)"
        raise ConfigError(f"{name} must be a distribution of shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} has NaN or infinite entries")
    if (arr < 0).any():
        raise ConfigError(f"{name} has negative probabilities")
    total = float(arr.sum())
    if abs(total - 1.0) > 1e-6:
        raise ConfigError(f"{name} must sum to 1, sums to {total:.6g}")
    return arr


def initial_distribution(
    initial: Initial,
    params: ExpertParams | None = None,
    *,
    start: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    transition: np.ndarray | None = None,
    n_clusters: int | None = None,
    model: Any = UNSET,
) -> np.ndarray:
    """The ``(M,)`` distribution of the first step's cluster that a filter starts from.

    Parameters
    ----------
    initial:
        One of

        ``"start"``
            ``P(S_0)`` of the DBN (``start``): the clusters in which the demonstrations
            *started*. Right for sequences that start where a demonstration starts;
            wrong for a window cut from the middle of a trajectory (most clusters have
            ``P(S_0) = 0`` and the filter cannot start in them). (``"model"``, its
            former name, still works for one release, with a DeprecationWarning.)
        ``"prior"``
            The cluster prior (``prior``): the clusters' training frequencies, i.e. the
            cluster of a random step of a random demonstration. Use it for sequences
            that start at an unknown point of a trajectory (windows, streams joined
            late).
        ``"stationary"``
            The Markov chain's stationary distribution
            (:func:`stationary_distribution` of ``transition``): the long-run
            distribution of a chain that has been running for a long time. It differs
            from the training frequencies because demonstrations are finite; for a
            reducible chain see :func:`stationary_distribution` for which one is
            returned.
        ``"uniform"``
            ``1 / M`` for every cluster: no information.
        an ``(M,)`` array
            An explicit distribution: finite, non-negative, summing to 1 (within
            ``1e-6``).
    params:
        An expert's :class:`~dbnoil.expert.params.ExpertParams`: the sources of the named
        choices (its ``initial``, ``cluster_prior``, ``transition`` and ``M``).
    start, prior, transition, n_clusters:
        The sources one by one, without ``params``: ``P(S_0)``, the cluster prior, the
        transition matrix, ``M``.

    Returns
    -------
    numpy.ndarray
        ``(M,)``, finite, non-negative, summing to 1.

    Raises
    ------
    ConfigError
        An unknown name, a named choice whose source was not given, or an invalid
        explicit distribution.

    Examples
    --------
    >>> import numpy as np
    >>> T = np.array([[0.5, 0.5], [0.0, 1.0]])
    >>> initial_distribution("start", start=np.array([1.0, 0.0]))
    array([1., 0.])
    >>> initial_distribution("stationary", transition=T)
    array([0., 1.])
    """
    if model is not UNSET:
        warn("initial_distribution(model=...) is deprecated: the keyword is start=")
        start = model
    if params is not None:
        start = params.initial if start is None else start
        prior = params.cluster_prior if prior is None else prior
        transition = params.transition if transition is None else transition
        n_clusters = params.n_clusters if n_clusters is None else n_clusters
    initial = initial_name(initial)
    M = n_clusters
    if isinstance(initial, str):
        if initial not in INITIAL_CHOICES:
            raise ConfigError(
                f"initial must be one of {', '.join(map(repr, INITIAL_CHOICES))} or an (M,) "
                f"distribution, got {initial!r}"
            )
        if initial == "uniform":
            if M is None and transition is not None:
                M = check_transition(transition).shape[0]
            if M is None:
                raise ConfigError("initial='uniform' needs the number of clusters")
            return np.full(M, 1.0 / M)
        if initial == "stationary":
            if transition is None:
                raise ConfigError("initial='stationary' needs the transition matrix")
            return stationary_distribution(transition)
        source = start if initial == "start" else prior
        what = "the model's P(S_0)" if initial == "start" else "the cluster prior"
        if source is None:
            raise ConfigError(f"initial={initial!r} needs {what}; pass it as an (M,) array")
        return _check_distribution(source, M, what)
    if isinstance(initial, (bytes, bool, np.bool_)) or initial is None:
        raise ConfigError(
            f"initial must be one of {', '.join(map(repr, INITIAL_CHOICES))} or an (M,) "
            f"distribution, got {initial!r}"
        )
    return _check_distribution(initial, M, "initial")


def filter_clusters(
    initial: Initial,
    transition: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    gs: np.ndarray,
    *,
    cluster_prior: np.ndarray | None = None,
) -> ClusterFilterResult:
    """Deprecated: :func:`dbnoil.expert.sequence.filter_clusters` (``params``, ``gs``) is
    the one public filter (``expert.filter_clusters(gs)`` on a model).

    ``P(S_t | X~_{1:t})`` with the cluster Gaussians as emissions (the HMM view), from
    the arrays: the same numbers as ``sequence.filter_clusters(params, gs)``.
    """
    warn(
        "dbnoil.expert.inference.filter_clusters is deprecated: use "
        "dbnoil.expert.sequence.filter_clusters(params, gs) or expert.filter_clusters(gs)"
    )
    means = _check_means(means)
    p0 = initial_distribution(
        initial, prior=cluster_prior, transition=transition, n_clusters=means.shape[0]
    )
    gs = real_array(gs, "generalized states")
    if gs.ndim != 2 or gs.shape[0] < 1:
        raise DataFormatError(f"generalized states must be (T, D), got shape {gs.shape}")
    return hmm_forward(p0, transition, cluster_logpdf(means, covariances, gs))


def log_emissions(means: np.ndarray, covariances: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Deprecated name of :func:`cluster_logpdf` (``log_emissions`` is
    :func:`dbnoil.expert.sequence.log_emissions`, of a sequence under a view)."""
    warn(
        "dbnoil.expert.inference.log_emissions is deprecated: it is called cluster_logpdf "
        "(dbnoil.expert.sequence.log_emissions is the emissions of a sequence)"
    )
    return cluster_logpdf(means, covariances, x)
