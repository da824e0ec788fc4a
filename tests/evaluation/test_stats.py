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
