"""Tests of dbnoil.evaluation.metrics: STED and SSPD by hand, their properties, fast == reference."""

from __future__ import annotations

import math
import subprocess
import sys
from decimal import Decimal, localcontext

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from dbnoil.errors import ConfigError, DataFormatError, DbnoilError
from dbnoil.evaluation.metrics import (
    _mean_norm_linear_reference,
    _sspd_reference,
    cdist,
    paired,
    pdist,
    spd,
    sspd,
    sted,
)

HYP = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
METHODS = ["fast", "reference"]


# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def walks(rng: np.random.Generator, k: int, n_range=(2, 40), d: int = 2) -> list[np.ndarray]:
    """Random walks of random lengths (some with repeated points: zero-length segments)."""
    out = []
    for _ in range(k):
        n = int(rng.integers(*n_range))
        steps = rng.normal(size=(n, d)) * rng.choice([0.0, 1.0], size=(n, 1), p=[0.1, 0.9])
        out.append(rng.normal(scale=5.0, size=d) + np.cumsum(steps, axis=0))
    return out


def goal_walks(rng: np.random.Generator, k: int, n: int) -> list[np.ndarray]:
    """Noisy walks toward the origin (the benchmark's data): nearby, overlapping paths."""
    out = []
    for _ in range(k):
        angle = rng.uniform(0, 2 * np.pi)
        x = np.empty((n, 2))
        x[0] = 10 * np.array([np.cos(angle), np.sin(angle)])
        for t in range(1, n):
            x[t] = 0.97 * x[t - 1] + rng.normal(scale=0.15, size=2)
        out.append(x)
    return out


def exact_mean_norm(d0, d1) -> float:
    """∫_0^1 |d0 + s (d1 - d0)| ds by the textbook antiderivative in 80-digit decimals."""
    with localcontext() as ctx:
        ctx.prec = 80
        a = [Decimal(float(x)) for x in d0]
        b = [Decimal(float(x)) for x in d1]
        e = [y - x for x, y in zip(a, b, strict=True)]
        A = sum(x * x for x in e)
        r0 = sum(x * x for x in a).sqrt()
        r1 = sum(x * x for x in b).sqrt()
        if A == 0:
            return float(r0)
        L = A.sqrt()
        p0 = sum(x * y for x, y in zip(a, e, strict=True)) / L
        p1 = sum(x * y for x, y in zip(b, e, strict=True)) / L
        h2 = r0 * r0 - p0 * p0

        def F(p, r):
            out = p * r
            if h2 > 0:
                x = abs(p) / h2.sqrt()
                asinh = (x + (x * x + 1).sqrt()).ln()
                out += h2 * (asinh if p >= 0 else -asinh)
            return out / 2

        return float((F(p1, r1) - F(p0, r0)) / L)


def mean_norm_fast(d0, d1) -> float:
    from dbnoil._kernels import metrics as _metrics_kernel

    return float(_metrics_kernel.mean_norm_linear(np.asarray(d0, float), np.asarray(d1, float)))


def mean_norm_reference(d0, d1) -> float:
    d0 = np.asarray(d0, float)[None]
    d1 = np.asarray(d1, float)[None]
    return float(_mean_norm_linear_reference(d0, d1)[0])


finite = st.floats(-100, 100, allow_nan=False, allow_infinity=False, allow_subnormal=False)


@st.composite
def trajectory_pairs(draw, d_values=(1, 2, 3)):
    d = draw(st.sampled_from(d_values))
    a = draw(hnp.arrays(np.float64, (draw(st.integers(2, 12)), d), elements=finite))
    b = draw(hnp.arrays(np.float64, (draw(st.integers(2, 12)), d), elements=finite))
    return a, b


# ---------------------------------------------------------------------------
# Hand-computed cases
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_collinear_resampled_copy_has_sspd_zero(method):
    a = [[0.0, 0.0], [4.0, 0.0]]
    b = [[0.0, 0.0], [1.0, 0.0], [2.5, 0.0], [4.0, 0.0]]
    assert sspd(a, b, method=method) == 0.0
    # diagonal, with dyadic fractions: still exactly on the segment
    a = [[0.0, 0.0], [4.0, 4.0]]
    b = [[0.0, 0.0], [0.5, 0.5], [3.0, 3.0], [4.0, 4.0]]
    assert sspd(a, b, method=method) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("method", METHODS)
def test_parallel_offset_gives_the_offset(method):
    a = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [6.0, 0.0]])
    b = a + np.array([0.0, 2.5])
    assert sspd(a, b, method=method) == pytest.approx(2.5, rel=1e-15)
    assert sted(a, b, method=method) == pytest.approx(2.5, rel=1e-15)
    assert sted(a, b, dt=0.1, method=method) == pytest.approx(2.5, rel=1e-15)
    # any offset direction, in 3-D
    c = np.array([1.0, -2.0, 2.0])  # |c| = 3
    a3 = np.column_stack([np.arange(5.0), np.arange(5.0) ** 2, np.zeros(5)])
    assert sted(a3, a3 + c, method=method) == pytest.approx(3.0, rel=1e-15)


@pytest.mark.parametrize("method", METHODS)
def test_reversed_segment(method):
    a = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    b = a[::-1]
    # a(t) - b(t) = (2t - 2, 0) on [0, 2]: the mean of |2t - 2| is 1
    assert sted(a, b, method=method) == pytest.approx(1.0, rel=1e-15)
    # same shape: SSPD 0
    assert sspd(a, b, method=method) == 0.0
    # two points crossing, with a perpendicular offset: a(t) - b(t) = (4t - 2, -1),
    # ∫_0^1 sqrt((4t - 2)^2 + 1) dt = (2 sqrt 5 + asinh 2) / 4
    got = sted([[0, 0], [2, 0]], [[2, 1], [0, 1]], method=method)
    assert got == pytest.approx((2 * math.sqrt(5) + math.asinh(2)) / 4, rel=1e-15)


@pytest.mark.parametrize("method", METHODS)
def test_different_lengths_hold_and_common(method):
    a = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]  # ends at t = 2
    b = [[0.0, 1.0], [1.0, 1.0]]  # ends at t = 1, then held at (1, 1)
    # [0, 1]: a - b = (0, -1), norm 1; [1, 2]: a - b = (t - 1, -1),
    # ∫_0^1 sqrt(u^2 + 1) du = (sqrt 2 + asinh 1) / 2
    hold = (1.0 + (math.sqrt(2) + math.asinh(1)) / 2) / 2
    assert sted(a, b, method=method) == pytest.approx(hold, rel=1e-15)
    assert sted(b, a, method=method) == pytest.approx(hold, rel=1e-15)
    assert sted(a, b, unequal="common", method=method) == pytest.approx(1.0, rel=1e-15)
    # the default is "hold"
    assert sted(a, b, unequal="hold", method=method) == sted(a, b, method=method)


@pytest.mark.parametrize("method", METHODS)
def test_point_segment_distance_clamped_at_an_endpoint(method):
    seg = [[0.0, 0.0], [1.0, 0.0]]
    # beyond the end: distance to (1, 0), not to the line (which would be 1)
    assert spd([[3.0, 1.0], [3.0, 1.0]], seg, method=method) == pytest.approx(math.sqrt(5))
    # before the start: distance to (0, 0)
    assert spd([[-2.0, 1.0], [-2.0, -1.0]], seg, method=method) == pytest.approx(math.sqrt(5))
    # projection inside: the perpendicular distance
    assert spd([[0.5, 2.0], [0.25, -2.0]], seg, method=method) == pytest.approx(2.0)
    # SPD is directed: the segment's points to the (degenerate) trajectory at (3, 1)
    assert spd(seg, [[3.0, 1.0], [3.0, 1.0]], method=method) == pytest.approx(
        (math.sqrt(10) + math.sqrt(5)) / 2
    )


@pytest.mark.parametrize("method", METHODS)
def test_tiny_and_zero_length_segments(method):
    p = [[1.0, 1.0], [1.0, 1.0]]
    # 1 / |v|^2 overflows for this segment; the distance is still right
    assert spd(p, [[0.0, 0.0], [1e-160, 0.0]], method=method) == pytest.approx(math.sqrt(2))
    # repeated points: a zero-length segment is its point
    assert spd(p, [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]], method=method) == pytest.approx(
        math.sqrt(2)
    )
    assert sspd([[0.0, 0.0], [0.0, 0.0]], [[3.0, 4.0], [3.0, 4.0]], method=method) == 5.0


@pytest.mark.parametrize("method", METHODS)
def test_sted_with_explicit_times(method):
    a = [[0.0, 0.0], [2.0, 0.0]]
    # the same path sampled at t = 0, 0.5, 2 at its interpolated positions: STED 0
    a_resampled = [[0.0, 0.0], [0.5, 0.0], [2.0, 0.0]]
    got = sted(a, a_resampled, times_a=[0, 2], times_b=[0, 0.5, 2], method=method)
    assert got == pytest.approx(0.0, abs=1e-15)
    # the same path, twice as slow: a(t) - b(t) = (t/2, 0) on [0, 2], held b after
    # t = 2 is not needed; mean of t/2 over [0, 2] is 1/2
    got = sted(a, a, times_a=[0, 2], times_b=[0, 4], unequal="common", method=method)
    assert got == pytest.approx(0.5, rel=1e-15)
    # with hold on [0, 4]: a is at (2, 0) after t = 2, b reaches it at t = 4:
    # ∫_0^2 t/2 dt + ∫_2^4 (2 - t/2) dt = 1 + 1, over 4
    got = sted(a, a, times_a=[0, 2], times_b=[0, 4], method=method)
    assert got == pytest.approx(0.5, rel=1e-15)
    # a later start: b = a shifted by 1 in time, both held outside their spans
    got = sted(a, a, times_a=[0, 2], times_b=[1, 3], method=method)
    # |a(t) - b(t)| = 1 on [1, 2] (both moving), t on [0, 1] (b held at 0), 3 - t on [2, 3]
    assert got == pytest.approx((0.5 + 1.0 + 0.5) / 3, rel=1e-15)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scale", [2.0**-460, 2.0**460])
def test_scale_equivariance_far_from_one(method, scale):
    # both distances are homogeneous of degree 1; powers of 2 scale exactly
    rng = np.random.default_rng(4)
    a, b = walks(rng, 2, (10, 30))
    for fn in (sspd, sted):
        assert fn(scale * a, scale * b, method=method) == pytest.approx(
            scale * fn(a, b, method=method), rel=1e-13
        )


def test_sted_dt_scales_time_only():
    rng = np.random.default_rng(3)
    a, b = walks(rng, 2, (5, 20))
    assert sted(a, b, dt=0.25) == pytest.approx(sted(a, b), rel=1e-13)
    assert sted(a, b, dt=0.25) == pytest.approx(
        sted(a, b, times_a=0.25 * np.arange(len(a)), times_b=0.25 * np.arange(len(b))), rel=1e-14
    )


# ---------------------------------------------------------------------------
# The closed form of ∫ |linear|
# ---------------------------------------------------------------------------


def hard_pieces() -> list[tuple[np.ndarray, np.ndarray]]:
    cases = []
    for eps in [1e-3, 1e-6, 1e-9, 1e-12, 1e-15]:
        far = np.array([100.0, 3.0])
        cases.append((far, far + eps * np.array([1.0, 0.3])))  # nearly constant, far from 0
        cases.append((far, far + eps * np.array([-1.0, 0.3])))
        cases.append((np.array([-1.0, eps]), np.array([1.0, eps])))  # nearly through 0
        cases.append((np.array([1e-8, eps]), np.array([1.0, eps])))  # starts near 0
        cases.append((np.array([3.0, 4.0]), np.array([3.0, 4.0]) * (1 + eps)))  # radial
        cases.append((np.array([3.0, 4.0]), -eps * np.array([3.0, 4.0])))  # radial, past 0
    cases.append((np.array([0.0, 0.0]), np.array([1.0, 1.0])))  # from 0
    cases.append((np.array([-1.0, -1.0]), np.array([0.0, 0.0])))  # to 0
    cases.append((np.array([-1.0, -3.0]), np.array([0.0, 0.0])))
    cases.append((np.array([1.0, 0.0]), np.array([-1.0, 0.0])))  # |linear|, through 0
    cases.append((np.array([1e-300, 0.0]), np.array([-1.0, 1e-300])))
    cases.append((np.array([2.0, -1.0, 0.5]), np.array([2.0, -1.0, 0.5])))  # zero slope
    return cases


@pytest.mark.parametrize("impl", [mean_norm_fast, mean_norm_reference])
def test_mean_norm_of_a_linear_function_matches_high_precision(impl):
    rng = np.random.default_rng(0)
    cases = hard_pieces()
    for _ in range(200):
        scale = 10.0 ** rng.uniform(-5, 5, size=2)
        d = int(rng.integers(1, 4))
        cases.append((rng.normal(size=d) * scale[0], rng.normal(size=d) * scale[1]))
    for d0, d1 in cases:
        exact = exact_mean_norm(d0, d1)
        assert impl(d0, d1) == pytest.approx(exact, rel=2e-15, abs=1e-300), (d0, d1)


def test_zero_discriminant_is_the_integral_of_abs_linear():
    # d(s) = (1 - 3 s) (2, 1): norm sqrt 5 |1 - 3 s|, ∫_0^1 = sqrt 5 (1/6 + 2/3)
    d0 = np.array([2.0, 1.0])
    got = mean_norm_fast(d0, -2.0 * d0)
    assert got == pytest.approx(math.sqrt(5) * 5 / 6, rel=1e-15)
    assert mean_norm_fast(d0, d0) == pytest.approx(math.sqrt(5), rel=1e-16)


# ---------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------


@HYP
@given(trajectory_pairs())
def test_properties_zero_symmetric_nonnegative(pair):
    a, b = pair
    assert sspd(a, a) == 0.0
    assert sted(a, a) == 0.0
    s_ab, s_ba = sspd(a, b), sspd(b, a)
    assert s_ab == s_ba
    assert s_ab >= 0.0
    for unequal in ("hold", "common"):
        t_ab = sted(a, b, unequal=unequal)
        assert t_ab >= 0.0
        assert t_ab == pytest.approx(sted(b, a, unequal=unequal), rel=1e-13, abs=1e-300)
    # each SPD is at most the largest distance between a point of a and one of b
    assert s_ab <= np.max(np.linalg.norm(a[:, None] - b[None], axis=2)) + 1e-9


@HYP
@given(trajectory_pairs(d_values=(2, 3)), st.lists(st.floats(0.01, 0.99), min_size=1, max_size=6))
def test_sspd_invariant_under_resampling_a_straight_segment(pair, fractions):
    b, seg = pair
    seg = seg[:2]
    f = np.sort(np.array(fractions))[:, None]
    resampled = np.vstack([seg[:1], seg[0] + f * (seg[1] - seg[0]), seg[1:]])
    scale = 1.0 + np.abs(seg).max() + np.abs(b).max()
    assert sspd(seg, resampled) == pytest.approx(0.0, abs=1e-12 * scale)
    # the distance *to* the segment does not depend on how it is sampled
    assert spd(b, resampled) == pytest.approx(spd(b, seg), rel=1e-12, abs=1e-12 * scale)


@HYP
@given(
    hnp.arrays(np.float64, st.tuples(st.just(3), st.integers(2, 10), st.just(2)), elements=finite)
)
def test_sted_triangle_inequality_on_a_common_time_grid(abc):
    a, b, c = abc
    assert sted(a, c) <= sted(a, b) + sted(b, c) + 1e-9 * (1 + np.abs(abc).max())


# ---------------------------------------------------------------------------
# Fast == reference
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("d", [1, 2, 3])
def test_fast_equals_reference_on_random_trajectories(d):
    rng = np.random.default_rng(d)
    A = walks(rng, 12, (2, 60), d)
    B = walks(rng, 9, (2, 60), d)
    for metric in ("sspd", "sted"):
        fast = cdist(A, B, metric)
        ref = cdist(A, B, metric, method="reference")
        np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=0)
    for unequal in ("hold", "common"):
        fast = cdist(A, B, "sted", unequal=unequal)
        ref = cdist(A, B, "sted", unequal=unequal, method="reference")
        np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=0)


def test_fast_equals_reference_on_integer_walks():
    # rounded walks: exact zeros, ties and pieces that end exactly at a zero difference
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        A = [np.round(a) for a in walks(rng, 8, (2, 80))]
        B = [np.round(b) for b in walks(rng, 7, (2, 80))]
        for metric in ("sspd", "sted"):
            fast = cdist(A, B, metric)
            ref = cdist(A, B, metric, method="reference")
            np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=0)


def test_fast_equals_reference_with_pruning_on_overlapping_paths():
    # long, converging paths: the chunk boxes overlap and many chunks are pruned
    rng = np.random.default_rng(7)
    A = goal_walks(rng, 6, 150)
    B = goal_walks(rng, 5, 97)
    np.testing.assert_allclose(
        cdist(A, B, "sspd"), cdist(A, B, "sspd", method="reference"), rtol=1e-12, atol=0
    )
    for a in A[:2]:
        for b in B[:2]:
            assert spd(a, b) == pytest.approx(spd(a, b, method="reference"), rel=1e-12)


def test_fast_equals_reference_with_random_times():
    rng = np.random.default_rng(11)
    A = walks(rng, 6, (2, 30))
    B = walks(rng, 5, (2, 30))
    TA = [np.cumsum(rng.uniform(0.1, 2.0, size=len(a))) for a in A]
    TB = [np.cumsum(rng.uniform(0.1, 2.0, size=len(b))) - 1.0 for b in B]
    for unequal in ("hold", "common"):
        kw = {"times_a": TA, "times_b": TB, "unequal": unequal}
        try:
            fast = cdist(A, B, "sted", **kw)
        except DataFormatError:  # a pair without common span
            assert unequal == "common"
            continue
        ref = cdist(A, B, "sted", method="reference", **kw)
        np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=0)
        for i, j in [(0, 0), (5, 4), (2, 3)]:
            single = sted(A[i], B[j], times_a=TA[i], times_b=TB[j], unequal=unequal)
            assert single == pytest.approx(fast[i, j], rel=1e-14)


# ---------------------------------------------------------------------------
# cdist / pdist
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("metric", ["sspd", "sted"])
def test_cdist_shape_and_per_pair_equality(metric):
    rng = np.random.default_rng(5)
    A = walks(rng, 4, (2, 25))
    B = walks(rng, 3, (2, 25))
    D = cdist(A, B, metric)
    assert D.shape == (4, 3)
    assert D.dtype == np.float64
    one = sspd if metric == "sspd" else sted
    for i, a in enumerate(A):
        for j, b in enumerate(B):
            assert D[i, j] == pytest.approx(one(a, b), rel=1e-15)
    assert cdist([], B, metric).shape == (0, 3)
    assert cdist(A, [], metric).shape == (4, 0)
    # a 3-D array is a stack of equal-length trajectories
    stack = np.stack([a[:2] for a in A])
    np.testing.assert_allclose(cdist(stack, B, metric), cdist(list(stack), B, metric), rtol=0)


@pytest.mark.parametrize("metric", ["sspd", "sted"])
def test_pdist_condensed_and_square(metric):
    from scipy.spatial.distance import squareform

    rng = np.random.default_rng(6)
    A = walks(rng, 6, (2, 25))
    cond = pdist(A, metric)
    assert cond.shape == (15,)
    full = pdist(A, metric, square=True)
    assert full.shape == (6, 6)
    np.testing.assert_array_equal(full, full.T)
    np.testing.assert_array_equal(np.diag(full), 0.0)
    np.testing.assert_array_equal(squareform(cond), full)
    np.testing.assert_allclose(full, cdist(A, A, metric) * (1 - np.eye(6)), rtol=1e-14)
    ref = pdist(A, metric, method="reference")
    np.testing.assert_allclose(cond, ref, rtol=1e-10)
    assert pdist(A[:1], metric).shape == (0,)
    assert pdist([], metric, square=True).shape == (0, 0)


@pytest.mark.parametrize("metric", ["sspd", "sted"])
def test_paired_is_each_pair_bit_for_bit_and_the_cdist_diagonal(metric):
    rng = np.random.default_rng(15)
    A = walks(rng, 70, (2, 30))  # above PARALLEL_MIN_PAIRS: the parallel region runs
    B = walks(rng, 70, (2, 30))
    one = sspd if metric == "sspd" else sted
    got = paired(A, B, metric)
    assert got.shape == (70,)
    assert got.tobytes() == np.array([one(a, b) for a, b in zip(A, B, strict=True)]).tobytes()
    assert got.tobytes() == np.diag(cdist(A, B, metric)).copy().tobytes()
    np.testing.assert_allclose(paired(A, B, metric, method="reference"), got, rtol=1e-10)
    np.testing.assert_array_equal(paired(A[:3], B[:3], metric, n_jobs=1), got[:3])
    assert paired([], [], metric).shape == (0,)
    if metric == "sted":
        TA = [np.arange(len(a)) ** 1.5 for a in A[:4]]
        want = [sted(a, b, dt=0.5, times_a=t) for a, b, t in zip(A, B, TA, strict=False)]
        np.testing.assert_array_equal(paired(A[:4], B[:4], "sted", dt=0.5, times_a=TA), want)


def test_paired_needs_as_many_on_each_side():
    rng = np.random.default_rng(16)
    A = walks(rng, 3, (2, 10))
    with pytest.raises(DataFormatError, match="as many trajectories in Bs as in As, got 2 and 3"):
        paired(A, A[:2])
    with pytest.raises(DataFormatError, match=r"Bs\[1\]"):
        paired(A[:2], [A[0], [[0.0, np.nan], [1.0, 1.0]]])
    with pytest.raises(ConfigError):
        paired(A, A, "sspd", dt=2.0)  # dt is STED's


def test_cdist_sted_options_pass_through():
    rng = np.random.default_rng(8)
    A = walks(rng, 3, (2, 10))
    B = walks(rng, 2, (2, 10))
    D = cdist(A, B, "sted", dt=0.5, unequal="common")
    assert D[1, 0] == pytest.approx(sted(A[1], B[0], dt=0.5, unequal="common"), rel=1e-15)
    TA = [np.arange(len(a)) ** 1.5 for a in A]
    D = cdist(A, B, "sted", times_a=TA)
    assert D[2, 1] == pytest.approx(sted(A[2], B[1], times_a=TA[2]), rel=1e-15)
    P = pdist(A, "sted", times=TA, square=True)
    assert P[0, 2] == pytest.approx(sted(A[0], A[2], times_a=TA[0], times_b=TA[2]), rel=1e-15)


def test_n_jobs():
    import numba

    rng = np.random.default_rng(9)
    A = walks(rng, 5, (2, 30))
    before = numba.get_num_threads()
    base = cdist(A, A)
    np.testing.assert_array_equal(cdist(A, A, n_jobs=1), base)
    np.testing.assert_array_equal(cdist(A, A, n_jobs=-1), base)
    np.testing.assert_array_equal(pdist(A, "sted", n_jobs=1), pdist(A, "sted"))
    assert numba.get_num_threads() == before
    for bad in (0, -2, numba.config.NUMBA_NUM_THREADS + 1, 1.5, "2", True):
        with pytest.raises(ConfigError, match="n_jobs"):
            cdist(A, A, n_jobs=bad)
    assert numba.get_num_threads() == before


def test_options_are_checked():
    a = [[0, 0], [1, 1]]
    with pytest.raises(ConfigError, match="method"):
        sspd(a, a, method="cython")
    with pytest.raises(ConfigError, match="unequal"):
        sted(a, a, unequal="pad")
    with pytest.raises(ConfigError, match="metric"):
        cdist([a], [a], "dtw")
    with pytest.raises(ConfigError, match="sted"):
        cdist([a], [a], "sspd", dt=0.5)
    with pytest.raises(ConfigError, match="sted"):
        pdist([a], "sspd", times=[[0, 1]])


# ---------------------------------------------------------------------------
# Bad inputs
# ---------------------------------------------------------------------------

GOOD = [[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.array([[0, 0], [1, 1]], dtype=object), "Python objects"),
        ([["0", "0"], ["1", "1"]], "text"),
        ("0,0;1,1", "string"),
        ([[0, 0j], [1, 1]], "complex"),
        ([[True, False], [False, True]], "booleans"),
        ([[0.0, np.nan], [1.0, 1.0]], "row 0 is not finite"),
        ([[0.0, 0.0], [1.0, np.inf]], "row 1 is not finite"),
        ([[0.0, 0.0]], "1 sample; need at least 2"),
        (np.zeros((0, 2)), "0 samples"),
        (np.zeros((3, 2, 2)), "3-D"),
        ([0.0, 1.0, 2.0], r"x\[:, None\]"),
        (np.zeros((3, 0)), "d >= 1"),
        ([[0, 0], [1]], "rectangular"),
        ([[0.0, 0.0], [1e200, 0.0]], "overflow"),
    ],
)
@pytest.mark.parametrize("fn", [sspd, sted, spd])
def test_bad_trajectory_raises_data_format_error(fn, bad, match):
    with pytest.raises(DataFormatError, match=match) as info:
        fn(GOOD, bad)
    assert str(info.value).startswith("b ")
    assert info.value.field == "b"
    assert isinstance(info.value, DbnoilError)
    assert isinstance(info.value, ValueError)
    with pytest.raises(DataFormatError, match=r"^a "):
        fn(bad, GOOD)


@pytest.mark.parametrize("method", METHODS)
def test_row_of_the_bad_value_is_reported(method):
    with pytest.raises(DataFormatError) as info:
        sspd(GOOD, [[0, 0], [1, 1], [2, np.nan]], method=method)
    assert info.value.row == 2


def test_mismatched_dimensions():
    with pytest.raises(DataFormatError, match=r"b has d = 3 .* a has d = 2"):
        sspd(GOOD, np.zeros((4, 3)))
    with pytest.raises(DataFormatError, match=r"Bs\[1\] has d = 3 .* As\[0\] has d = 2"):
        cdist([GOOD], [GOOD, np.zeros((4, 3))])


def test_bad_collections():
    with pytest.raises(DataFormatError, match=r"As\[1\] has 1 sample") as info:
        cdist([GOOD, [[0, 0]]], [GOOD])
    assert info.value.trajectory == 1
    assert info.value.field == "As"
    with pytest.raises(DataFormatError, match="single 2-D array"):
        cdist(np.array(GOOD), [GOOD])
    with pytest.raises(DataFormatError, match="sequence of trajectories"):
        pdist(3.0)
    with pytest.raises(DataFormatError, match=r"Bs\[0\] .*Python objects"):
        cdist([GOOD], [np.array(GOOD, dtype=object)])



@given(
    k=st.integers(1, 12),
    bad=st.sampled_from([np.nan, np.inf, -np.inf, 1e151, None]),
    where=st.integers(0, 10_000),
    seed=st.integers(0, 2**16),
)
@HYP
def test_a_bad_value_among_many_checked_arrays_is_named_as_one_by_one(k, bad, where, seed):
    """The collection's one-pass check of float64 arrays (the fast path) names the same
    trajectory and row as the check of each array: the first bad one, wherever it lies; and
    a good collection comes back as the very arrays passed."""
    from dbnoil.evaluation.trajectory_input import _as_collection, _as_trajectory

    rng = np.random.default_rng(seed)
    As = walks(rng, k)
    assert all(a is b for a, b in zip(_as_collection(As, "As"), As, strict=True))
    if bad is None:  # a short or differently shaped array among the good ones
        As[where % k] = np.zeros((1, 2)) if where % 2 else np.zeros((3, 3))
    else:
        i = where % k
        As[i] = As[i].copy()
        As[i][(where // k) % len(As[i]), where % 2] = bad
    want = None
    for i, a in enumerate(As):
        try:
            _as_trajectory(a, "As", i)
        except DataFormatError as exc:
            want = exc
            break
    if want is None:  # only a d mismatch: every array is good alone
        assert len(_as_collection(As, "As")) == k
        return
    with pytest.raises(DataFormatError) as got:
        _as_collection(As, "As")
    assert (str(got.value), got.value.trajectory, got.value.row) == (
        str(want),
        want.trajectory,
        want.row,
    )

@pytest.mark.parametrize(
    ("times", "match"),
    [
        ([0.0, 1.0, 1.0], r"strictly increasing, but times_b\[2\] = 1 <= times_b\[1\] = 1"),
        ([0.0, 2.0, 1.0], "strictly increasing"),
        ([0.0, 1.0], r"one time per sample \(3\)"),
        ([[0.0, 1.0, 2.0]], "1-D"),
        ([0.0, np.nan, 2.0], r"times_b\[1\] is not finite"),
        (["0", "1", "2"], "real numbers"),
    ],
)
def test_bad_times(times, match):
    with pytest.raises(DataFormatError, match=match):
        sted(GOOD, GOOD, times_b=times)


def test_bad_sted_arguments():
    for dt in (0.0, -1.0, np.nan, np.inf, "1", None, True):
        with pytest.raises(DataFormatError, match="dt must be"):
            sted(GOOD, GOOD, dt=dt)
    with pytest.raises(DataFormatError, match="overlapping time spans"):
        sted(GOOD, GOOD, times_a=[0, 1, 2], times_b=[2, 3, 4], unequal="common")
    with pytest.raises(DataFormatError, match=r"As\[0\] covers \[0, 2\] and Bs\[0\]"):
        cdist([GOOD], [GOOD], "sted", times_b=[[5, 6, 7]], unequal="common")
    with pytest.raises(DataFormatError, match="2 times arrays for 1 trajectories"):
        cdist([GOOD], [GOOD], "sted", times_a=[[0, 1, 2], [0, 1, 2]])
    with pytest.raises(DataFormatError, match=r"times_a\[0\] must be strictly"):
        cdist([GOOD], [GOOD], "sted", times_a=[[0, 0, 1]])


# ---------------------------------------------------------------------------
# Packaging
# ---------------------------------------------------------------------------


def test_import_is_cheap():
    code = (
        "import sys, dbnoil, dbnoil.evaluation.metrics; "
        "assert 'numba' not in sys.modules, 'numba imported'; "
        "assert 'dbnoil._kernels.metrics' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_reference_helpers_agree_with_the_public_functions():
    a = np.array(GOOD)
    b = np.array([[0.0, 1.0], [2.0, 2.0]])
    assert _sspd_reference(a, b) == pytest.approx(sspd(a, b), rel=1e-14)
