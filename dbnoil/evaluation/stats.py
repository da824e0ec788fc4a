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

Zero differences (two methods tied on a seed, frequent when both reach 100%) are
handled one of two named ways: Wilcoxon's (``"wilcox"``: dropped before ranking)
or Pratt's (``"pratt"``, Pratt 1959: ranked with the others, so that they push
the non-zero differences to higher ranks, then left out of the statistic); the
exact null distribution is then that of ``W+`` under independent sign flips of the
non-zero differences with their Pratt ranks, checked against
:func:`scipy.stats.permutation_test` in the tests.

Equivalence ("a matches b") is a claim of its own: :func:`tost_paired` is the two
one-sided tests (TOST, Schuirmann 1987) of the paired differences against a stated
margin, each one-sided test a signed-rank test of the shifted differences.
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
    "EquivalenceTest",
    "PairedTest",
    "ZeroMethod",
    "collapsed_seeds",
    "holm",
    "paired_comparison",
    "smallest_p",
    "tost_paired",
    "wilcoxon_signed_rank",
]

#: Largest number of non-zero differences for which the exact null distribution is used.
EXACT_MAX_N = 50

Alternative = Literal["two-sided", "greater", "less"]
#: How zero differences enter the signed-rank test: dropped (Wilcoxon's) or ranked (Pratt's).
ZeroMethod = Literal["wilcox", "pratt"]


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
    x: Sequence[float],
    y: Sequence[float] | None = None,
    *,
    alternative: Alternative = "two-sided",
    zero_method: ZeroMethod = "wilcox",
) -> tuple[float, float, int, str]:
    """The Wilcoxon signed-rank test of the paired differences ``d = x - y``.

    Parameters
    ----------
    x, y:
        Paired samples (``y`` omitted: ``x`` are the differences). Non-finite pairs
        are an error.
    alternative:
        ``"two-sided"``, ``"greater"`` (``x`` tends to exceed ``y``) or ``"less"``.
    zero_method:
        ``"wilcox"``: zero differences are dropped before ranking; ``"pratt"``: they
        are ranked with the others and then left out of the statistic.

    Returns
    -------
    (w_plus, p_value, n, method)
        ``w_plus``: the sum of the ranks of the positive differences; ``n``: the
        number of non-zero differences; ``method``: ``"exact"``, ``"approx"`` or
        ``"none"`` (every difference is zero: ``p = 1``, there is no evidence).
        Two-sided exact p-values are ``min(1, 2 min(P(W <= w), P(W >= w)))``.

    Raises
    ------
    ConfigError
        An unknown ``alternative`` or ``zero_method``, samples of two shapes, or a
        non-finite difference.

    Examples
    --------
    Five differences, one of them zero: Wilcoxon's way ranks the other four 1..4,
    Pratt's ranks them 2..5.

    >>> from dbnoil.evaluation.stats import wilcoxon_signed_rank
    >>> d = [0.0, 0.1, 0.2, 0.3, -0.05]
    >>> wilcoxon_signed_rank(d)
    (9.0, 0.25, 4, 'exact')
    >>> wilcoxon_signed_rank(d, zero_method="pratt")
    (12.0, 0.25, 4, 'exact')
    """
    if alternative not in ("two-sided", "greater", "less"):
        raise ConfigError(f"alternative must be two-sided, greater or less, got {alternative!r}")
    if zero_method not in ("wilcox", "pratt"):
        raise ConfigError(f"zero_method must be 'wilcox' or 'pratt', got {zero_method!r}")
    d = np.asarray(x, dtype=float)
    if y is not None:
        yy = np.asarray(y, dtype=float)
        if yy.shape != d.shape:
            raise ConfigError(f"paired samples differ in shape: {d.shape} and {yy.shape}")
        d = d - yy
    if d.ndim != 1 or not np.all(np.isfinite(d)):
        raise ConfigError("paired differences must be a 1-d array of finite numbers")
    if zero_method == "pratt":
        ranks = _ranks(np.abs(d))[d != 0.0]
    d = d[d != 0.0]
    n = int(d.size)
    if n == 0:
        return (0.0, 1.0, 0, "none")
    if zero_method == "wilcox":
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
    if zero_method == "wilcox":
        mean = n * (n + 1) / 4.0
        _, tie_counts = np.unique(ranks, return_counts=True)
        var = n * (n + 1) * (2 * n + 1) / 24.0 - float(np.sum(tie_counts**3 - tie_counts)) / 48.0
    else:  # W+ = sum of r_i B_i with independent fair signs B_i
        mean = float(ranks.sum()) / 2.0
        var = float(np.sum(ranks**2)) / 4.0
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


def smallest_p(n_pairs: int) -> float:
    """The smallest two-sided signed-rank p-value ``n_pairs`` pairs can reach: ``2 / 2^n``
    (every difference non-zero and of one sign); a claim on fewer pairs than it takes to
    go below 0.05 (5) is descriptive only."""
    return min(1.0, 2.0 / 2.0 ** int(n_pairs)) if n_pairs > 0 else 1.0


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
    zero_method:
        How zero differences were ranked (``"wilcox"`` or ``"pratt"``).
    """

    n_pairs: int
    mean_diff: float
    median_diff: float
    w_plus: float
    n_nonzero: int
    p_value: float
    rank_biserial: float
    method: str
    zero_method: ZeroMethod = "wilcox"


def paired_comparison(
    a: Sequence[float], b: Sequence[float], *, zero_method: ZeroMethod = "wilcox"
) -> PairedTest:
    """Wilcoxon signed-rank test and effect sizes of the paired per-seed values ``a`` and ``b``.

    Pairs with a non-finite value are left out. The rank-biserial correlation is
    ``(W+ - W-) / (W+ + W-)`` over the non-zero differences, with the ranks of
    ``zero_method``.

    Examples
    --------
    >>> from dbnoil.evaluation.stats import paired_comparison
    >>> t = paired_comparison([1.0, 1.0, 0.9, 0.8], [1.0, 0.7, 0.95, 0.6], zero_method="pratt")
    >>> t.n_pairs, t.n_nonzero, round(t.rank_biserial, 3)
    (4, 3, 0.556)
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ConfigError(
            f"paired values must be two 1-d arrays of one length, got {x.shape}, {y.shape}"
        )
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size == 0:
        return PairedTest(0, math.nan, math.nan, 0.0, 0, math.nan, math.nan, "none", zero_method)
    d = x - y
    w_plus, p, n, method = wilcoxon_signed_rank(d, zero_method=zero_method)
    if zero_method == "wilcox":
        total = n * (n + 1) / 2.0
    else:
        total = float(_ranks(np.abs(d))[d != 0.0].sum())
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
        zero_method=zero_method,
    )


@dataclass(frozen=True)
class EquivalenceTest:
    """The two one-sided tests (TOST) of "``a`` matches ``b`` within ``margin``" over paired seeds.

    Attributes
    ----------
    margin:
        The equivalence margin ``delta > 0``: ``a`` matches ``b`` when the
        differences ``a - b`` lie within ``(-delta, delta)``.
    n_pairs:
        Seeds with both values.
    mean_diff:
        Mean of ``a - b``.
    p_lower:
        One-sided signed-rank p-value against ``H0: a - b <= -delta`` (the test of
        ``a - b + delta > 0``).
    p_upper:
        One-sided signed-rank p-value against ``H0: a - b >= delta`` (the test of
        ``a - b - delta < 0``).
    p_value:
        ``max(p_lower, p_upper)``: equivalence is shown at level ``alpha`` when it is
        below ``alpha``.
    zero_method:
        How zero shifted differences were ranked.
    """

    margin: float
    n_pairs: int
    mean_diff: float
    p_lower: float
    p_upper: float
    p_value: float
    zero_method: ZeroMethod = "pratt"


def tost_paired(
    a: Sequence[float],
    b: Sequence[float],
    margin: float,
    *,
    zero_method: ZeroMethod = "pratt",
) -> EquivalenceTest:
    """Equivalence of paired per-seed values within ``margin``: two one-sided signed-rank tests.

    Parameters
    ----------
    a, b:
        Paired values (pairs with a non-finite value are left out).
    margin:
        The equivalence margin ``delta > 0``, in the values' units.
    zero_method:
        How zero shifted differences are ranked (:func:`wilcoxon_signed_rank`).

    Returns
    -------
    EquivalenceTest
        ``p_value = max(p_lower, p_upper)``.

    Raises
    ------
    ConfigError
        A margin that is not a finite positive number, or samples of two shapes.

    Examples
    --------
    Five seeds tied at 100% match within 5 points as well as five seeds can show:
    each one-sided test has ``p = 1/32``.

    >>> from dbnoil.evaluation.stats import tost_paired
    >>> t = tost_paired([1.0] * 5, [1.0] * 5, margin=0.05)
    >>> t.p_lower, t.p_upper, t.p_value
    (0.03125, 0.03125, 0.03125)
    >>> tost_paired([1.0] * 5, [0.8] * 5, margin=0.05).p_value   # 20 points apart
    1.0
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not margin > 0:
        raise ConfigError(f"the equivalence margin must be a positive number, got {margin!r}")
    if not math.isfinite(margin):
        raise ConfigError(f"the equivalence margin must be finite, got {margin!r}")
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ConfigError(
            f"paired values must be two 1-d arrays of one length, got {x.shape}, {y.shape}"
        )
    keep = np.isfinite(x) & np.isfinite(y)
    d = x[keep] - y[keep]
    if d.size == 0:
        return EquivalenceTest(float(margin), 0, math.nan, 1.0, 1.0, 1.0, zero_method)
    _, p_lo, _, _ = wilcoxon_signed_rank(d + margin, alternative="greater", zero_method=zero_method)
    _, p_hi, _, _ = wilcoxon_signed_rank(d - margin, alternative="less", zero_method=zero_method)
    return EquivalenceTest(
        margin=float(margin),
        n_pairs=int(d.size),
        mean_diff=float(d.mean()),
        p_lower=p_lo,
        p_upper=p_hi,
        p_value=max(p_lo, p_hi),
        zero_method=zero_method,
    )
