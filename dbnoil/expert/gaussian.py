"""Batched Gaussians and Gaussian mixtures, and the distances between them.

The imitation costs (eqs. (4) and (6)) need the *action block* ``g_a`` (velocity) and
the *state block* ``g_s`` (position) of a generalized-state distribution and a
Mahalanobis distance from it; the Markov Jump Particle Filter needs Bhattacharyya
distances. Everything here is vectorized over leading batch axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dbnoil.errors import ModelError

__all__ = [
    "CholeskyFactors",
    "Gaussian",
    "GaussianMixture",
    "bhattacharyya",
    "cholesky_factors",
    "factored_logpdf",
    "gaussian_logpdf",
    "mahalanobis",
]

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class Gaussian:
    """A batch of multivariate normals ``N(mean, cov)``.

    Attributes
    ----------
    mean:
        ``(..., D)``.
    cov:
        ``(..., D, D)``, symmetric positive (semi-)definite.
    dim:
        ``d`` of the generalized state ``[position (d), velocity (d)]`` when the
        Gaussian is over generalized states (``D = 2d``); used by :meth:`state_block`
        and :meth:`action_block`. ``None`` for other spaces.
    """

    mean: np.ndarray
    cov: np.ndarray
    dim: int | None = None

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=float)
        cov = np.asarray(self.cov, dtype=float)
        if mean.ndim < 1 or cov.shape != (*mean.shape, mean.shape[-1]):
            raise ModelError(
                f"a Gaussian needs mean (..., D) and cov (..., D, D), got {mean.shape} and {cov.shape}"
            )
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return tuple(self.mean.shape[:-1])

    def marginal(self, index: slice | np.ndarray | list[int]) -> Gaussian:
        """The marginal over the coordinates ``index``."""
        if isinstance(index, slice):
            return Gaussian(self.mean[..., index], self.cov[..., index, index])
        idx = np.asarray(index)
        return Gaussian(self.mean[..., idx], self.cov[..., idx[:, None], idx[None, :]])

    def _blocks(self) -> int:
        d = self.dim if self.dim is not None else self.mean.shape[-1] // 2
        if 2 * d != self.mean.shape[-1]:
            raise ModelError(f"not a generalized-state Gaussian: D = {self.mean.shape[-1]}")
        return d

    def state_block(self) -> Gaussian:
        """``g_s``: the position block of a generalized-state distribution (eq. (6))."""
        d = self._blocks()
        return self.marginal(slice(0, d))

    def action_block(self) -> Gaussian:
        """``g_a``: the velocity block of a generalized-state distribution (eq. (4))."""
        d = self._blocks()
        return self.marginal(slice(d, 2 * d))

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        """``log N(x; mean, cov)`` broadcast over the batch."""
        return gaussian_logpdf(x, self.mean, self.cov)

    def mahalanobis(self, x: np.ndarray) -> np.ndarray:
        """``d_M`` between this distribution and the point(s) ``x``."""
        return mahalanobis(x, self.mean, self.cov)

    def __getitem__(self, item: object) -> Gaussian:
        return Gaussian(self.mean[item], self.cov[item], self.dim)


@dataclass(frozen=True)
class GaussianMixture:
    """A batch of Gaussian mixtures ``sum_k w_k N(mean_k, cov_k)``.

    Attributes
    ----------
    weights:
        ``(..., K)`` non-negative, summing to 1 over the last axis.
    means:
        ``(..., K, D)``.
    covs:
        ``(..., K, D, D)``.
    dim:
        As for :class:`Gaussian`.
    """

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    dim: int | None = None

    def moment_match(self) -> Gaussian:
        """The Gaussian with the mixture's mean and covariance (law of total covariance)."""
        w = self.weights
        mean = np.einsum("...k,...kd->...d", w, self.means)
        dev = self.means - mean[..., None, :]
        cov = np.einsum("...k,...kde->...de", w, self.covs) + np.einsum(
            "...k,...kd,...ke->...de", w, dev, dev
        )
        return Gaussian(mean, 0.5 * (cov + np.swapaxes(cov, -1, -2)), self.dim)

    def components(self) -> Gaussian:
        """The components as a batch of Gaussians of shape ``(..., K)``."""
        return Gaussian(self.means, self.covs, self.dim)

    def _blocks(self) -> int:
        return Gaussian(self.means[..., 0, :], self.covs[..., 0, :, :], self.dim)._blocks()

    def state_block(self) -> GaussianMixture:
        """``g_s`` of each component (the mixture of the position marginals)."""
        d = self._blocks()
        return GaussianMixture(self.weights, self.means[..., :d], self.covs[..., :d, :d])

    def action_block(self) -> GaussianMixture:
        """``g_a`` of each component (the mixture of the velocity marginals)."""
        d = self._blocks()
        return GaussianMixture(self.weights, self.means[..., d:], self.covs[..., d:, d:])

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        """``log sum_k w_k N(x; mean_k, cov_k)``; ``x`` is ``(..., D)``."""
        x = np.asarray(x, dtype=float)[..., None, :]
        lp = gaussian_logpdf(x, self.means, self.covs)
        with np.errstate(divide="ignore"):
            lw = np.log(self.weights)
        a = lp + lw
        m = np.max(a, axis=-1, keepdims=True)
        m = np.where(np.isfinite(m), m, 0.0)
        return (m + np.log(np.sum(np.exp(a - m), axis=-1, keepdims=True)))[..., 0]


def _chol(cov: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ModelError("covariance matrix is not positive definite") from None


def mahalanobis(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Mahalanobis distance ``sqrt((x - mean)^T cov^{-1} (x - mean))``, broadcast.

    Uses a Cholesky solve (no explicit inverse). Far-away points do not overflow
    the squares: a distance that fits in a float is returned (rescaled where
    ``sum y^2`` would overflow), one beyond the float range is ``inf``.
    """
    x = np.asarray(x, dtype=float)
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    with np.errstate(over="ignore"):
        diff = x - mean
    L = _chol(cov)
    shape = np.broadcast_shapes(diff.shape, L.shape[:-1])
    diff = np.broadcast_to(diff, shape)
    L = np.broadcast_to(L, (*shape, shape[-1]))
    y = np.linalg.solve(L, diff[..., None])[..., 0]
    with np.errstate(over="ignore", invalid="ignore"):
        ss = np.sum(y * y, axis=-1)
        finite_y = np.all(np.isfinite(y), axis=-1)
        big = np.isinf(ss) & finite_y
        if np.any(big):  # sqrt(sum y^2) = s sqrt(sum (y / s)^2), s = max |y|
            s = np.abs(y).max(axis=-1, keepdims=True)
            s = np.where(s > 0, s, 1.0)
            scaled = s[..., 0] * np.sqrt(np.sum((y / s) ** 2, axis=-1))
            ss = np.where(big, scaled * scaled, ss)  # inf again only if the distance overflows
            dist = np.where(big, scaled, np.sqrt(ss))
        else:
            dist = np.sqrt(ss)
    if not np.all(finite_y):
        # finite points whose whitened residual overflowed: the distance is beyond the
        # float range (+inf), not NaN (the solve turns inf - inf into NaN)
        finite_in = np.isfinite(x).all(axis=-1) & np.isfinite(mean).all(axis=-1)
        dist = np.where(~finite_y & np.broadcast_to(finite_in, dist.shape), np.inf, dist)
    return dist


def gaussian_logpdf(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``log N(x; mean, cov)`` broadcast over leading axes."""
    cov = np.asarray(cov, dtype=float)
    L = _chol(cov)
    logdet = 2.0 * np.sum(np.log(np.diagonal(L, axis1=-2, axis2=-1)), axis=-1)
    d = mahalanobis(x, mean, cov)
    D = cov.shape[-1]
    with np.errstate(over="ignore"):  # beyond the float range the log-density is -inf
        return -0.5 * (d * d + logdet + D * _LOG_2PI)


def bhattacharyya(a: Gaussian, b: Gaussian) -> np.ndarray:
    """Bhattacharyya distance between two (batches of) Gaussians.

    ``D_B = 1/8 dmu^T S^{-1} dmu + 1/2 log(det S / sqrt(det S_a det S_b))`` with
    ``S = (S_a + S_b) / 2``.
    """
    S = 0.5 * (a.cov + b.cov)
    d = mahalanobis(a.mean, b.mean, S)
    _, ld = np.linalg.slogdet(S)
    _, la = np.linalg.slogdet(a.cov)
    _, lb = np.linalg.slogdet(b.cov)
    return 0.125 * d * d + 0.5 * (ld - 0.5 * (la + lb))


# ------------------------------------------------------------------ many points, M Gaussians
class CholeskyFactors(NamedTuple):
    """``M`` Gaussians ``N(mean_m, cov_m)`` prepared for many log-density evaluations.

    One Cholesky factor per Gaussian, ``cov_m = L_m L_m^T``, computed once; the
    squared Mahalanobis distance of a point is then ``||L_m^{-1} (x - mean_m)||^2``,
    a matrix product (no linear solve per point and Gaussian).

    Attributes
    ----------
    means:
        ``(M, D)``.
    inv_chol:
        ``(M, D, D)`` the lower-triangular ``L_m^{-1}``.
    log_norm:
        ``(M,)`` ``-(log det cov_m + D log 2 pi) / 2``.
    covs:
        ``(M, D, D)`` the covariances (for the exact fallback far from every Gaussian).
    """

    means: np.ndarray
    inv_chol: np.ndarray
    log_norm: np.ndarray
    covs: np.ndarray


def cholesky_factors(means: np.ndarray, covs: np.ndarray) -> CholeskyFactors:
    """Factor ``M`` Gaussians once (see :class:`CholeskyFactors`).

    Raises :class:`~dbnoil.errors.ModelError` when a covariance is not positive definite.
    """
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    if means.ndim != 2 or covs.shape != (*means.shape, means.shape[1]):
        raise ModelError(
            f"cholesky_factors needs means (M, D) and covs (M, D, D), got {means.shape} and "
            f"{covs.shape}"
        )
    M, D = means.shape
    L = _chol(covs)
    from scipy.linalg import solve_triangular

    eye = np.eye(D)
    inv = np.stack([solve_triangular(L[m], eye, lower=True, check_finite=False) for m in range(M)])
    logdet = 2.0 * np.sum(np.log(np.diagonal(L, axis1=-2, axis2=-1)), axis=-1)
    return CholeskyFactors(means, inv, -0.5 * (logdet + D * _LOG_2PI), covs)


#: Elements of the ``(B, M, D)`` whitened block computed at once by :func:`factored_logpdf`
#: (small enough to stay in cache: 256 KiB).
_BLOCK = 1 << 15


def factored_logpdf(factors: CholeskyFactors, x: np.ndarray) -> np.ndarray:
    """``(B, M)`` ``log N(x_b; mean_m, cov_m)`` for ``(B, D)`` points ``x``.

    The whitened residuals ``L_m^{-1} (x_b - mean_m)`` of all ``M`` Gaussians come from
    one matrix product ``(B, D) @ (D, M D)`` per block of points (the points and means
    are first centred on the means' average, which keeps the rounding of the product
    at the scale of the data's spread). Rows whose residuals overflow (points near the
    float range) are recomputed by :func:`gaussian_logpdf`, so that far from every
    Gaussian the result is the same: ``-inf`` where the log-density is below the float
    range, never NaN for finite ``x``.
    """
    means, inv, log_norm, covs = factors
    x = np.asarray(x, dtype=float)
    M, D = means.shape
    center = means.mean(axis=0)
    W = inv.reshape(M * D, D)  # row (m, i) is row i of L_m^{-1}
    shift = np.einsum("mij,mj->mi", inv, means - center).reshape(M * D)
    out = np.empty((x.shape[0], M))
    step = max(1, _BLOCK // max(M * D, 1))
    with np.errstate(over="ignore", invalid="ignore"):
        for start in range(0, x.shape[0], step):
            xb = x[start : start + step] - center
            y = xb @ W.T - shift
            q = np.einsum("bmd,bmd->bm", y.reshape(-1, M, D), y.reshape(-1, M, D))
            out[start : start + step] = log_norm[None] - 0.5 * q
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():  # overflow somewhere: the exact, rescaling path of gaussian_logpdf
        out[bad] = gaussian_logpdf(x[bad][:, None, :], means[None], covs[None])
    return out
