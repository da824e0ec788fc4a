"""Paired statistics: Wilcoxon against scipy.stats.wilcoxon, Holm against its definition."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.errors import ConfigError
from dbnoil.evaluation.stats import (
    _exact_cdf_counts,
    collapsed_seeds,
    holm,
    paired_comparison,
    wilcoxon_signed_rank,
)


def _scipy(d, alternative="two-sided"):
    from scipy.stats import wilcoxon

    res = wilcoxon(d, zero_method="wilcox", correction=False, alternative=alternative)
    return float(res.pvalue)


@pytest.mark.parametrize("n", [5, 8, 20, 60])
@pytest.mark.parametrize("alternative", ["two-sided", "greater", "less"])
def test_wilcoxon_matches_scipy_without_ties(n: int, alternative: str) -> None:
    rng = np.random.default_rng(n)
    for _ in range(5):
        d = rng.normal(0.3, 1.0, n)
        w, p, k, method = wilcoxon_signed_rank(d, alternative=alternative)
        assert k == n and method == ("exact" if n <= 50 else "approx")
        np.testing.assert_allclose(p, _scipy(d, alternative), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(w, np.sum(np.argsort(np.argsort(np.abs(d)))[d > 0] + 1))


def test_wilcoxon_with_ties_and_zeros_matches_scipy() -> None:
    # per-seed success rates: bimodal, many exact ties and zero differences
    a = np.array([1.0, 1.0, 0.98, 1.0, 0.2, 1.0, 0.99, 1.0, 1.0, 0.97, 1.0, 1.0])
    b = np.array([1.0, 0.5, 0.98, 0.9, 1.0, 0.5, 0.5, 0.9, 1.0, 0.5, 0.5, 0.97])
    d = a - b
    _, p, k, method = wilcoxon_signed_rank(a, b)
    assert method == "exact" and k == int(np.sum(d != 0)) <= 13  # scipy enumerates all 2^k
    np.testing.assert_allclose(p, _scipy(d[d != 0]), rtol=1e-9)


def test_large_tied_sample_uses_the_normal_approximation() -> None:
    rng = np.random.default_rng(0)
    d = np.round(rng.normal(0.2, 1.0, 80), 1)
    d = d[d != 0]
    assert len(np.unique(np.abs(d))) < len(d)
    _, p, _, method = wilcoxon_signed_rank(d)
    assert method == "approx"
    np.testing.assert_allclose(p, _scipy(d), rtol=1e-9)


def test_exact_distribution_by_brute_force() -> None:
    n = 7
    counts = np.zeros(n * (n + 1) // 2 + 1)
    for signs in itertools.product([0, 1], repeat=n):
        counts[sum(r for r, s in zip(range(1, n + 1), signs, strict=True) if s)] += 1
    np.testing.assert_array_equal(_exact_cdf_counts(n), counts)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-5, 5, allow_nan=False).filter(lambda v: abs(v) > 1e-6), min_size=3,
                max_size=25, unique=True))
def test_wilcoxon_matches_scipy_property(d: list[float]) -> None:
    d_arr = np.array(d)
    if len(np.unique(np.abs(d_arr))) < len(d_arr):
        return
    np.testing.assert_allclose(wilcoxon_signed_rank(d_arr)[1], _scipy(d_arr), rtol=1e-8)


def test_all_zero_differences_are_no_evidence() -> None:
    _, p, n, method = wilcoxon_signed_rank([1.0, 1.0], [1.0, 1.0])
    assert (p, n, method) == (1.0, 0, "none")
    t = paired_comparison([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    assert t.p_value == 1.0 and t.rank_biserial == 0.0
    with pytest.raises(ConfigError):
        wilcoxon_signed_rank([1.0, np.nan])
    with pytest.raises(ConfigError):
        wilcoxon_signed_rank([1.0], alternative="bigger")  # type: ignore[arg-type]


def _holm_rejects(p: np.ndarray, alpha: float) -> np.ndarray:
    """Holm's step-down procedure at level alpha, as Holm (1979) states it."""
    order = np.argsort(p)
    m = len(p)
    rejected = np.zeros(m, dtype=bool)
    for i, idx in enumerate(order):
        if p[idx] > alpha / (m - i):
            break
        rejected[idx] = True
    return rejected


def test_holm_adjusted_p_is_the_smallest_level_that_rejects() -> None:
    rng = np.random.default_rng(3)
    for m in (1, 2, 5, 13):
        p = rng.uniform(0, 0.2, m)
        adjusted = holm(p)
        levels = np.unique(np.concatenate([p * k for k in range(1, m + 1)]))
        levels = levels[levels <= 1.0]
        for i in range(m):
            smallest = min((a for a in levels if _holm_rejects(p, a)[i]), default=1.0)
            np.testing.assert_allclose(adjusted[i], smallest, rtol=1e-12)
    p = np.array([0.01, np.nan, 0.04, 0.03])
    got = holm(p)
    assert np.isnan(got[1])
    np.testing.assert_allclose(got[[0, 2, 3]], holm(p[[0, 2, 3]]))
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])


def test_rank_biserial_and_collapsed_seeds() -> None:
    t = paired_comparison([2.0, 3.0, 4.0, 5.0], [1.0, 1.0, 1.0, 1.0])
    assert t.rank_biserial == 1.0 and t.mean_diff == 2.5 and t.median_diff == 2.5
    t = paired_comparison([0.0, 3.0], [1.0, 1.0])  # ranks: |-1| -> 1, |2| -> 2
    np.testing.assert_allclose(t.rank_biserial, (2 - 1) / 3)
    assert collapsed_seeds([1.0, 0.49, 0.5, 0.0, float("nan")]) == 2


# ----------------------------------------------------------------- Pratt's zeros and TOST
def _pratt_reference(d, alternative="two-sided"):
    """W+ with Pratt's ranks and its exact p by scipy's sign-flip permutation test (an
    independent computation: scipy ranks, scipy enumerates the 2^n sign patterns)."""
    from scipy.stats import permutation_test, rankdata

    d = np.asarray(d, dtype=float)
    ranks = rankdata(np.abs(d))

    def w_plus(x):
        x = np.asarray(x)
        return np.sum(np.where(x > 0, ranks, 0.0), axis=-1)

    nz = d != 0
    if not nz.any():
        return 0.0, 1.0
    ranks = ranks[nz]
    res = permutation_test(
        (d[nz],), w_plus, permutation_type="samples", n_resamples=np.inf, alternative=alternative
    )
    return float(w_plus(d[nz])), float(res.pvalue)


@pytest.mark.parametrize(
    "d",
    [
        [0.0, 0.0, 0.1, -0.05, 0.2, 0.3, 0.15, 0.0, 0.4],
        [0.0, 0.0, 0.0, 0.0, 0.02, 0.02, -0.01, 0.3, 0.31, 0.02],
        [0.0, -0.2, -0.2, 0.1, -0.4, 0.0, -0.05],
        [0.5, 0.5, 0.5, -0.5, 0.0],
    ],
)
@pytest.mark.parametrize("alternative", ["two-sided", "greater", "less"])
def test_pratt_matches_a_permutation_test(d, alternative) -> None:
    w, p, n, method = wilcoxon_signed_rank(d, alternative=alternative, zero_method="pratt")
    w_ref, p_ref = _pratt_reference(d, alternative)
    assert method == "exact" and n == int(np.count_nonzero(d))
    assert w == w_ref
    np.testing.assert_allclose(p, p_ref, rtol=1e-12)


def test_pratt_counts_the_zeros_that_wilcoxon_drops() -> None:
    """Hand-computed: four zeros take Pratt's ranks 1-4 (mean 2.5), so the eight non-zero
    differences rank 5..12 instead of Wilcoxon's 1..8; the one positive difference (0.02)
    shares a tie with a -0.02."""
    d = [0.0] * 4 + [-0.02, -0.05, -0.1, -0.3, -0.01, 0.02, -0.4, -0.03]
    w_w, _, n_w, _ = wilcoxon_signed_rank(d)
    w_p, _, n_p, _ = wilcoxon_signed_rank(d, zero_method="pratt")
    assert n_w == n_p == 8
    assert (w_w, w_p) == (2.5, 6.5)
    t = paired_comparison(np.array(d), np.zeros(len(d)), zero_method="pratt")
    total = sum(range(5, 13))
    assert t.zero_method == "pratt" and t.rank_biserial == pytest.approx((2 * 6.5 - total) / total)
    assert paired_comparison(np.array(d), np.zeros(len(d))).rank_biserial == pytest.approx(
        (2 * 2.5 - 36) / 36
    )
    with pytest.raises(ConfigError):
        wilcoxon_signed_rank(d, zero_method="zsplit")


def _tost_reference(a, b, margin):
    """TOST by scipy: the two one-sided signed-rank tests of the shifted differences (Pratt)."""
    d = np.asarray(a) - np.asarray(b)
    _, p_lo = _pratt_reference(d + margin, "greater")
    _, p_hi = _pratt_reference(d - margin, "less")
    return p_lo, p_hi


@pytest.mark.parametrize(
    ("a", "b", "margin"),
    [
        ([1.0, 1.0, 0.98, 1.0, 0.97, 1.0], [1.0, 0.99, 1.0, 1.0, 1.0, 0.96], 0.05),
        ([0.9, 0.7, 0.95, 1.0, 0.6], [1.0, 1.0, 1.0, 1.0, 1.0], 0.05),
        ([1.2, 1.1, 1.4, 0.9, 1.3, 1.0, 1.25], [1.0, 1.05, 1.1, 1.0, 1.2, 0.95, 1.3], 0.1),
    ],
)
def test_tost_matches_a_reference_computation(a, b, margin) -> None:
    from dbnoil.evaluation.stats import tost_paired

    t = tost_paired(a, b, margin)
    p_lo, p_hi = _tost_reference(a, b, margin)
    np.testing.assert_allclose([t.p_lower, t.p_upper], [p_lo, p_hi], rtol=1e-12)
    assert t.p_value == max(t.p_lower, t.p_upper) and t.n_pairs == len(a)
    np.testing.assert_allclose(t.mean_diff, np.mean(np.subtract(a, b)))


def test_tost_on_identical_seeds_and_far_apart_ones() -> None:
    from dbnoil.evaluation.stats import smallest_p, tost_paired

    same = tost_paired([1.0] * 6, [1.0] * 6, 0.05)
    assert same.p_value == pytest.approx(1 / 64)  # every shifted difference on the safe side
    far = tost_paired([1.0] * 6, [0.5] * 6, 0.05)
    assert far.p_value == 1.0 and far.p_lower < 0.05  # clearly not below, clearly not within
    assert smallest_p(3) == 0.25 and smallest_p(5) == 0.0625 and smallest_p(0) == 1.0
    with pytest.raises(ConfigError):
        tost_paired([1.0], [1.0], 0.0)
