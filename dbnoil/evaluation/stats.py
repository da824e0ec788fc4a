"""Paired statistics over seeds: Wilcoxon signed-rank, Holm's correction, effect sizes.

A reproduction runs every method of one seed from the same test starts, so two
methods' per-seed values are *paired*; a verdict rests on the Wilcoxon
signed-rank test of the per-seed differences (:func:`wilcoxon_signed_rank`),
Holm-corrected over the claims of one profile (:func:`holm`), with an effect size
beside it (the matched-pairs rank-biserial correlation and the mean and median
difference, :func:`paired_comparison`), in the manner of rliable's per-seed
reporting.

The test is implemented here, readably, and checked against
:func:`scipy.stats.wilcoxon` in the tests (``zero_method="wilcox"``: zero
differences are dropped; with at most :data:`EXACT_MAX_N` non-zero differences
the exact null distribution of ``W+`` given the (mid-)ranks, which is what
scipy's exact test (no ties) and its sign-flip permutation test (ties, all
``2^n`` patterns for ``n <= 13``) compute; beyond, the normal approximation with
the tie correction of the variance and no continuity correction).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dbnoil.errors import ConfigError

__all__ = [
    "EXACT_MAX_N",
    "PairedTest",
    "collapsed_seeds",
    "holm",
    "paired_comparison",
    "wilcoxon_signed_rank",
]

#: Largest number of non-zero differences for which the exact null distribution is used.
EXACT_MAX_N = 50

Alternative = Literal["two-sided", "greater", "less"]


def _ranks(values: np.ndarray) -> np.ndarray:
    """Average ranks (1-based) of ``values``, ties sharing the mean of their ranks."""
    order = np.argsort(values, kind="mergesort")
    ranks = np.empty(len(values), dtype=float)
    sorted_v = values[order]
    i = 0
    n = len(values)
    while i < n:
        j = i
        while j + 1 < n and sorted_v[j + 1] == sorted_v[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def _exact_cdf_counts(n: int) -> np.ndarray:
    """``counts[w]``: how many of the ``2^n`` sign patterns give ``W+ = w`` (ranks 1..n)."""
    return _sign_flip_counts(np.arange(1, n + 1, dtype=np.int64))


def _sign_flip_counts(weights: np.ndarray) -> np.ndarray:
    """``counts[w]``: how many of the ``2^n`` subsets of the integer ``weights`` sum to ``w``."""
    total = int(weights.sum())
    counts = np.zeros(total + 1, dtype=float)
    counts[0] = 1.0
    for k in weights:
        k = int(k)
        counts[k:] = counts[k:] + counts[: total + 1 - k].copy()
    return counts


def wilcoxon_signed_rank(
    x: Sequence[float], y: Sequence[float] | None = None, *, alternative: Alternative = "two-sided"
) -> tuple[float, float, int, str]:
    """The Wilcoxon signed-rank test of the paired differences ``d = x - y``.

    Parameters
    ----------
    x, y:
        Paired samples (``y`` omitted: ``x`` are the differences). Non-finite pairs
        are an error.
    alternative:
        ``"two-sided"``, ``"greater"`` (``x`` tends to exceed ``y``) or ``"less"``.

    Returns
    -------
    (w_plus, p_value, n, method)
        ``w_plus``: the sum of the ranks of the positive differences; ``n``: the
        number of non-zero differences; ``method``: ``"exact"``, ``"approx"`` or
        ``"none"`` (every difference is zero: ``p = 1``, there is no evidence).
        Two-sided exact p-values are ``min(1, 2 min(P(W <= w), P(W >= w)))``.
    """
    if alternative not in ("two-sided", "greater", "less"):
        raise ConfigError(f"alternative must be two-sided, greater or less, got {alternative!r}")
    d = np.asarray(x, dtype=float)
    if y is not None:
        yy = np.asarray(y, dtype=float)
        if yy.shape != d.shape:
            raise ConfigError(f"paired samples differ in shape: {d.shape} and {yy.shape}")
        d = d - yy
    if d.ndim != 1 or not np.all(np.isfinite(d)):
        raise ConfigError("paired differences must be a 1-d array of finite numbers")
    d = d[d != 0.0]
    n = int(d.size)
    if n == 0:
        return (0.0, 1.0, 0, "none")
    ranks = _ranks(np.abs(d))
    w_plus = float(ranks[d > 0].sum())
    if n <= EXACT_MAX_N:
        # the exact null distribution of W+ given these (mid-)ranks: every sign pattern
        # equally likely; ranks are multiples of 1/2, so 2 * rank are integer weights
        counts = _sign_flip_counts(np.rint(2.0 * ranks).astype(np.int64))
        pmf = counts / counts.sum()
        w = int(np.rint(2.0 * w_plus))
        p_le = float(pmf[: w + 1].sum())
        p_ge = float(pmf[w:].sum())
        if alternative == "greater":
            p = p_ge
        elif alternative == "less":
            p = p_le
        else:
            p = min(1.0, 2.0 * min(p_le, p_ge))
        return (w_plus, p, n, "exact")
    mean = n * (n + 1) / 4.0
    _, tie_counts = np.unique(ranks, return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float(np.sum(tie_counts**3 - tie_counts)) / 48.0
    if var <= 0:
        return (w_plus, 1.0, n, "approx")
    z = (w_plus - mean) / math.sqrt(var)
    from scipy.stats import norm

    if alternative == "greater":
        p = float(norm.sf(z))
    elif alternative == "less":
        p = float(norm.cdf(z))
    else:
        p = float(min(1.0, 2.0 * norm.sf(abs(z))))
    return (w_plus, p, n, "approx")


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error over the claims of a profile).

    The ``i``-th smallest p-value becomes ``max_{j <= i} min(1, (m - j + 1) p_(j))``;
    a NaN (a claim that could not be tested) stays NaN and does not count in ``m``.
    """
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, math.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="mergesort")]
    running = 0.0
    for i, idx in enumerate(order):
        running = max(running, min(1.0, (m - i) * p[idx]))
        out[idx] = running
    return out


def collapsed_seeds(success: Sequence[float], threshold: float = 0.5) -> int:
    """The number of seeds whose success rate is below ``threshold`` (a collapsed run)."""
    s = np.asarray([v for v in success if v is not None and np.isfinite(v)], dtype=float)
    return int(np.sum(s < threshold))


@dataclass(frozen=True)
class PairedTest:
    """The paired comparison of ``a`` against ``b`` over the same seeds.

    Attributes
    ----------
    n_pairs:
        Seeds with both values.
    mean_diff, median_diff:
        Mean and median of ``a - b``.
    w_plus:
        Wilcoxon's statistic, the rank sum of the positive differences.
    n_nonzero:
        Non-zero differences (the test's sample size).
    p_value:
        Two-sided Wilcoxon signed-rank p-value (uncorrected).
    rank_biserial:
        The matched-pairs rank-biserial correlation ``(W+ - W-) / (W+ + W-)`` in
        ``[-1, 1]``: +1 when ``a`` exceeds ``b`` on every seed that differs (0 when
        none differs).
    method:
        ``"exact"``, ``"approx"`` or ``"none"`` (see :func:`wilcoxon_signed_rank`).
    """

    n_pairs: int
    mean_diff: float
    median_diff: float
    w_plus: float
    n_nonzero: int
    p_value: float
    rank_biserial: float
    method: str


def paired_comparison(a: Sequence[float], b: Sequence[float]) -> PairedTest:
    """Wilcoxon signed-rank test and effect sizes of the paired per-seed values ``a`` and ``b``."""
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ConfigError(
            f"paired values must be two 1-d arrays of one length, got {x.shape}, {y.shape}"
        )
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size == 0:
        return PairedTest(0, math.nan, math.nan, 0.0, 0, math.nan, math.nan, "none")
    d = x - y
    w_plus, p, n, method = wilcoxon_signed_rank(d)
    total = n * (n + 1) / 2.0
    w_minus = total - w_plus
    rb = (w_plus - w_minus) / total if total > 0 else 0.0
    return PairedTest(
        n_pairs=int(x.size),
        mean_diff=float(d.mean()),
        median_diff=float(np.median(d)),
        w_plus=w_plus,
        n_nonzero=n,
        p_value=p,
        rank_biserial=float(rb),
        method=method,
    )
