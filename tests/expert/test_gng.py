"""Tests of dbnoil.expert.gng: GNG-U (Fritzke 1997) against its reference loop and its promises."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbnoil.expert.gng
from dbnoil.config import GNGUConfig
from dbnoil.errors import ConfigError, DataFormatError, DbnoilError
from dbnoil.expert.gng import GNGU, GNGResult, _gngu_reference

HYP = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def edge_set(result: GNGResult) -> dict[tuple[int, int], int]:
    return {(min(a, b), max(a, b)): d["age"] for a, b, d in result.edges.edges(data=True)}


def assert_same(a: GNGResult, b: GNGResult, atol: float = 0.0) -> None:
    np.testing.assert_allclose(a.nodes, b.nodes, rtol=0, atol=atol)
    np.testing.assert_allclose(a.errors, b.errors, rtol=0, atol=atol)
    np.testing.assert_allclose(a.utilities, b.utilities, rtol=0, atol=atol)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert edge_set(a) == edge_set(b)
    assert (a.n_signals, a.n_inserted, a.n_removed_utility, a.n_removed_isolated) == (
        b.n_signals,
        b.n_inserted,
        b.n_removed_utility,
        b.n_removed_isolated,
    )


@st.composite
def problems(draw):
    """A small data set (integer grids give exact distance ties) and a GNGU."""
    n = draw(st.integers(2, 40))
    d = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if draw(st.booleans()):
        X = rng.integers(-2, 3, size=(n, d)).astype(float)  # duplicates and ties
    else:
        X = rng.normal(size=(n, d)) * draw(st.sampled_from([0.1, 1.0, 30.0]))
    weights = None
    if draw(st.booleans()):
        weights = rng.choice([0.0, 0.5, 1.0, 3.0], size=d)
        if not (weights > 0).any():
            weights[0] = 1.0
    gng = GNGU(
        max_nodes=draw(st.integers(2, 8)),
        eps_b=draw(st.floats(0.0, 1.0)),
        eps_n=draw(st.floats(0.0, 0.2)),
        insertion_interval=draw(st.integers(1, 20)),
        alpha=draw(st.floats(0.0, 1.0)),
        decay=draw(st.floats(0.0, 0.1)),
        age_max=draw(st.integers(1, 30)),
        utility_k=draw(st.one_of(st.none(), st.floats(0.5, 50.0))),
        passes=draw(st.integers(1, 4)),
        weights=weights,
        shuffle=draw(st.booleans()),
        seed=seed,
    )
    return X, gng


# (1) the compiled kernel is the reference loop ------------------------------


@HYP
@given(problems())
def test_kernel_matches_reference(problem):
    X, gng = problem
    assert_same(gng.fit(X), gng.fit(X, method="reference"), atol=1e-12)


def test_kernel_matches_reference_with_removals():
    """A run where insertion, ageing and utility removals all happen."""
    rng = np.random.default_rng(3)
    X = np.vstack([rng.normal(size=(400, 2)) + c for c in (0.0, 6.0, -6.0, 12.0)])
    gng = GNGU(
        max_nodes=8, insertion_interval=10, age_max=5, decay=0.005, passes=2, shuffle=False, seed=0
    )
    fast, slow = gng.fit(X), gng.fit(X, method="reference")
    assert fast.n_inserted > 20 and fast.n_removed_utility > 5 and fast.n_removed_isolated > 5
    assert_same(fast, slow, atol=1e-12)


@pytest.mark.parametrize("utility_k", [None, 1.5])
def test_kernel_is_the_reference_bit_for_bit_under_frequent_removals(utility_k):
    """Edges older than 1 to 3 signals: edges and isolated nodes go all the time, and the
    kernel's one sweep over the winner's edges (age, move, remove) gives the reference's
    bits, the plain GNG of Q* (no utility) included."""
    rng = np.random.default_rng(11)
    removed = 0
    for trial in range(12):
        X = rng.normal(size=(int(rng.integers(20, 120)), int(rng.integers(1, 5))))
        gng = GNGU(
            max_nodes=int(rng.integers(3, 20)),
            insertion_interval=int(rng.integers(2, 8)),
            age_max=int(rng.integers(1, 4)),
            utility_k=utility_k,
            passes=2,
            seed=trial,
        )
        fast, slow = gng.fit(X), gng.fit(X, method="reference")
        for name in ("nodes", "errors", "utilities", "labels"):
            assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), name
        assert sorted(fast.edges.edges) == sorted(slow.edges.edges)
        removed += fast.n_removed_isolated
    assert removed > 20


@pytest.mark.parametrize("loop", ["kernel", "reference"])
def test_hand_computed_steps(loop):
    """Two signals, one insertion and one utility removal, worked out by hand.

    Nodes start at 0 and 10; the signal 2 comes twice (eps_b 0.5, eps_n 0.1,
    decay 0.1). Signal 1: d1 = 4, d2 = 64, E0 = 4, U0 = 60, w0 = 1, edge 0-1;
    decayed E0 = 3.6, U0 = 54. Signal 2: d1 = 1, d2 = 64, E0 = 4.6, U0 = 117,
    w0 = 1.5, neighbour w1 = 10 + 0.1 (2 - 10) = 9.2. Insertion (lambda = 2):
    q = 0, f = 1, w2 = 5.35, E0 = E2 = 2.3, U2 = 58.5. Utility: U1 = 0 < E_max / k,
    node 1 goes (node 2 keeps its edge to 0). Decay: E = 2.07, U0 = 105.3, U2 = 52.65.
    """
    run = dbnoil.expert.gng._compiled_kernel() if loop == "kernel" else _gngu_reference
    X = np.array([[0.0], [10.0], [2.0]])
    order = np.array([[2, 2]])
    from dbnoil._kernels.params import GNGParams

    common = (X, np.ones(1), order, 0, 1, 1)
    params = GNGParams(3, 0.5, 0.1, 2, 0.5, 0.1, 100, True, 1e9)
    nodes, active, ages, E, U, n_ins, n_util, n_iso = run(*common, params)
    np.testing.assert_array_equal(active, [True, False, True])
    np.testing.assert_allclose(nodes[[0, 2], 0], [1.5, 5.35], rtol=0, atol=1e-12)
    np.testing.assert_allclose(E[[0, 2]], [2.07, 2.07], rtol=0, atol=1e-12)
    np.testing.assert_allclose(U[[0, 2]], [105.3, 52.65], rtol=0, atol=1e-12)
    assert ages[0, 2] == ages[2, 0] == 0 and (ages[1] == -1).all()
    assert (n_ins, n_util, n_iso) == (1, 1, 0)
    # plain GNG: the same without the removal
    plain = params._replace(use_utility=False, k=0.0)
    nodes, active, ages, E, U, n_ins, n_util, n_iso = run(*common, plain)
    assert active.all() and (n_ins, n_util, n_iso) == (1, 0, 0)
    np.testing.assert_allclose(nodes[:, 0], [1.5, 9.2, 5.35], rtol=0, atol=1e-12)
    np.testing.assert_allclose(U, [105.3, 0.0, 52.65], rtol=0, atol=1e-12)
    assert ages[0, 1] == -1 and ages[0, 2] == 0 and ages[1, 2] == 0


# (2) seeding ---------------------------------------------------------------


def test_same_seed_same_bits_other_seed_other_result():
    X = np.random.default_rng(0).normal(size=(500, 3))
    kw = dict(max_nodes=12, insertion_interval=50, passes=3)
    a, b = GNGU(seed=7, **kw).fit(X), GNGU(seed=7, **kw).fit(X)
    assert_same(a, b)
    c = GNGU(seed=8, **kw).fit(X)
    assert not np.array_equal(a.nodes, c.nodes)
    # an int seed restarts on every fit; a generator continues its stream
    g = GNGU(seed=7, **kw)
    assert_same(g.fit(X), g.fit(X))
    g = GNGU(seed=np.random.default_rng(7), **kw)
    assert not np.array_equal(g.fit(X).nodes, g.fit(X).nodes)
    s = GNGU(seed=np.random.SeedSequence(7), **kw)
    assert_same(s.fit(X), s.fit(X))


# (3) a Gaussian mixture is recovered ---------------------------------------

MEANS = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0], [5.0, 20.0]])


def mixture(seed: int, n: int = 2000, scale: float = 0.5):
    rng = np.random.default_rng(seed)
    z = rng.integers(len(MEANS), size=n)
    return MEANS[z] + rng.normal(scale=scale, size=(n, 2)), z


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_gaussian_mixture(seed):
    X, z = mixture(seed)
    r = GNGU(max_nodes=10, insertion_interval=100, passes=10, seed=seed).fit(X)
    dist = np.linalg.norm(MEANS[:, None, :] - r.nodes[None, :, :], axis=2)  # (5, K)
    assert dist.min(axis=1).max() < 1.0  # every component has a node near its mean
    assert dist.min(axis=0).max() < 2.0  # no node in the empty space between them (4 sigma)
    purity = sum(np.bincount(z[r.labels == k]).max() for k in np.unique(r.labels)) / len(z)
    assert purity > 0.95


# (4) a non-stationary stream: Fritzke's central claim ----------------------


def test_utility_follows_non_stationary_stream_plain_gng_does_not():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5000, 2))  # distribution A around the origin ...
    b = rng.normal(size=(30000, 2)) + 30.0  # ... then B, far away, for much longer
    stream = np.vstack([a, b])
    kw = dict(max_nodes=10, insertion_interval=100, passes=1, shuffle=False, seed=0)
    gngu = GNGU(utility_k=20.0, **kw).fit(stream)
    gng = GNGU(utility_k=None, **kw).fit(stream)
    # GNG-U: every node has gone to B (moved there or removed and reinserted)
    assert np.linalg.norm(gngu.nodes - 30.0, axis=1).max() < 5.0
    assert np.linalg.norm(gngu.nodes, axis=1).min() > 20.0
    assert gngu.n_removed_utility > 0
    # plain GNG: the nodes at A never win again, their edges never age: they stay
    assert (np.linalg.norm(gng.nodes, axis=1) < 3.0).sum() >= 2
    assert gng.n_removed_utility == 0


# (5) feature weights -------------------------------------------------------


def four_clusters(seed: int = 0, n: int = 2000):
    rng = np.random.default_rng(seed)
    signs = rng.choice([-5.0, 5.0], size=(n, 2))
    return signs + rng.normal(scale=0.5, size=(n, 2)), signs


def test_zero_weight_ignores_a_feature():
    X, signs = four_clusters()
    quadrant = (signs[:, 0] > 0) * 2 + (signs[:, 1] > 0)
    kw = dict(max_nodes=4, insertion_interval=100, passes=10, seed=1)
    both = GNGU(**kw).fit(X)
    only_x = GNGU(weights=[1.0, 0.0], **kw).fit(X)

    def purity(labels, truth):
        return sum(np.bincount(truth[labels == k]).max() for k in np.unique(labels)) / len(truth)

    assert purity(both.labels, quadrant) > 0.95
    assert purity(only_x.labels, quadrant) < 0.7  # feature 1 no longer separates
    assert purity(only_x.labels, quadrant // 2) > 0.95  # feature 0 still does
    # the label of a point does not depend on its ignored coordinate
    probe = np.column_stack(
        [np.repeat(np.linspace(-7, 7, 15), 9), np.tile(np.linspace(-50, 50, 9), 15)]
    )
    labels = only_x.predict(probe).reshape(15, 9)
    assert (labels == labels[:, :1]).all()
    # nodes live in the original space: the ignored coordinate follows the inputs' mean
    assert np.abs(only_x.nodes[:, 1]).max() < 2.0
    np.testing.assert_array_equal(only_x.weights, [1.0, 0.0])


def test_weights_act_on_the_distance_and_nodes_stay_unweighted():
    """Training on X with weights 2 is training on 2 X with the nodes scaled back: exactly."""
    X = np.random.default_rng(5).normal(size=(300, 3))
    kw = dict(max_nodes=8, insertion_interval=30, passes=3, seed=2)
    weighted = GNGU(weights=[2.0, 2.0, 2.0], **kw).fit(X)
    scaled = GNGU(**kw).fit(2.0 * X)
    np.testing.assert_array_equal(weighted.nodes * 2.0, scaled.nodes)
    np.testing.assert_array_equal(weighted.labels, scaled.labels)
    np.testing.assert_array_equal(weighted.errors, scaled.errors)
    assert edge_set(weighted) == edge_set(scaled)


# (6) invariants ------------------------------------------------------------


@HYP
@given(problems())
def test_invariants(problem):
    X, gng = problem
    r = gng.fit(X)
    c = gng.config
    K = r.n_nodes
    assert 2 <= K <= c.max_nodes
    assert r.nodes.shape == (K, X.shape[1]) and np.isfinite(r.nodes).all()
    assert r.errors.shape == r.utilities.shape == (K,)
    assert (r.errors >= 0).all() and (r.utilities >= 0).all()
    assert r.labels.shape == (X.shape[0],) and r.labels.dtype == np.int64
    assert ((0 <= r.labels) & (r.labels < K)).all()
    assert sorted(r.edges.nodes) == list(range(K))
    for a, b, data in r.edges.edges(data=True):
        assert a != b and 0 <= data["age"] <= c.age_max
    assert all(deg >= 1 for _, deg in r.edges.degree())  # no node without edges
    assert r.n_signals == X.shape[0] * c.passes
    assert K == 2 + r.n_inserted - r.n_removed_utility - r.n_removed_isolated
    if c.utility_k is None:
        assert r.n_removed_utility == 0
    # labels are nearest nodes (brute force) and predict() agrees
    w = np.ones(X.shape[1]) if gng.weights is None else gng.weights
    d = (((X[:, None, :] - r.nodes[None, :, :]) * w) ** 2).sum(axis=2)
    np.testing.assert_allclose(d[np.arange(len(X)), r.labels], d.min(axis=1), rtol=1e-12)
    np.testing.assert_array_equal(r.predict(X), r.labels)
    np.testing.assert_array_equal(dbnoil.expert.gng._nearest_reference(X, r.nodes, w), r.labels)


def test_result_is_immutable():
    r = GNGU(max_nodes=4, passes=1, seed=0).fit(np.random.default_rng(0).normal(size=(50, 2)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.n_signals = 0
    with pytest.raises(ValueError):
        r.nodes[0, 0] = 1.0


def test_from_config():
    cfg = GNGUConfig(max_nodes=6, insertion_interval=40, passes=2)
    X = np.random.default_rng(1).normal(size=(200, 2))
    a = GNGU.from_config(cfg, weights=[1.0, 2.0], seed=3).fit(X)
    b = GNGU(max_nodes=6, insertion_interval=40, passes=2, weights=[1.0, 2.0], seed=3).fit(X)
    assert_same(a, b)
    assert GNGU.from_config(cfg).config == cfg
    with pytest.raises(ConfigError):
        GNGU.from_config({"max_nodes": 6})


def test_import_is_light():
    code = "import sys, dbnoil.expert.gng; assert 'numba' not in sys.modules, 'numba imported'"
    subprocess.run([sys.executable, "-c", code], check=True)




# (7) bad input -------------------------------------------------------------


@pytest.mark.parametrize(
    "X",
    [
        [[0.0, 1.0], [np.nan, 2.0], [3.0, 4.0]],
        [[0.0, np.inf], [1.0, 2.0]],
        [0.0, 1.0, 2.0],  # 1-D
        np.zeros((3, 2, 2)),  # 3-D
        [[1.0, 2.0]],  # one sample
        np.zeros((0, 2)),
        np.zeros((5, 0)),  # no features
        [["a", "b"], ["c", "d"]],
        np.ones((3, 2), dtype=complex),
        np.array([[1.0, None], [2.0, 3.0]], dtype=object),
        [[1.0, 2.0], [3.0]],  # ragged
        [[1e300, 0.0], [-1e300, 0.0]],  # squared distances overflow
    ],
)
def test_bad_data(X):
    with pytest.raises(DataFormatError):
        GNGU(passes=1, seed=0).fit(X)


def test_bad_data_names_the_row():
    X = np.zeros((10, 2))
    X[6, 1] = np.nan
    with pytest.raises(DataFormatError, match="row 6"):
        GNGU(seed=0).fit(X)


def test_bad_weights():
    X = np.random.default_rng(0).normal(size=(20, 3))
    with pytest.raises(ConfigError, match="3 features"):
        GNGU(weights=[1.0, 1.0], seed=0).fit(X)
    for w in ([1.0, -1.0, 1.0], [0.0, 0.0, 0.0], [1.0, np.nan, 1.0], [[1.0, 1.0, 1.0]], [], "abc"):
        with pytest.raises(ConfigError):
            GNGU(weights=w)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_nodes": 1},
        {"eps_b": 1.5},
        {"eps_n": -0.1},
        {"insertion_interval": 0},
        {"alpha": 2.0},
        {"decay": -1e-3},
        {"age_max": 0},
        {"utility_k": 0.0},
        {"utility_k": float("nan")},
        {"passes": 0},
        {"shuffle": "yes"},
        {"seed": -1},
        {"seed": "abc"},
    ],
)
def test_bad_parameters(kwargs):
    with pytest.raises(ConfigError):
        GNGU(**kwargs)


def test_predict_checks_its_input():
    r = GNGU(max_nodes=4, passes=1, seed=0).fit(np.random.default_rng(0).normal(size=(50, 2)))
    assert r.predict(np.zeros((0, 2))).shape == (0,)
    for bad in (np.zeros((3, 3)), [[np.nan, 0.0]], [1.0, 2.0]):
        with pytest.raises(DataFormatError):
            r.predict(bad)
    assert issubclass(DataFormatError, DbnoilError) and issubclass(ConfigError, DbnoilError)


def test_identical_inputs_are_allowed():
    """All inputs equal: a degenerate but well-defined run (two coinciding nodes)."""
    r = GNGU(max_nodes=5, insertion_interval=3, passes=2, seed=0).fit(np.ones((10, 2)))
    assert np.allclose(r.nodes, 1.0)
    assert r.n_nodes >= 2


# (7) going on from a trained network (online GNG-U) --------------------------


@HYP
@given(problems(), st.integers(0, 2**32 - 1))
def test_resume_kernel_matches_reference(problem, seed):
    X, gng = problem
    first = gng.fit(X)
    if first.n_nodes < 2:
        return
    Y = np.random.default_rng(seed).normal(size=(15, X.shape[1])) * 3.0
    fast = gng.resume(first.state(), Y)
    slow = gng.resume(first.state(), Y, method="reference")
    assert_same(fast, slow, atol=0.0)
    np.testing.assert_array_equal(fast.origin, slow.origin)
    assert fast.total_signals == first.n_signals + fast.n_signals


def test_resume_is_one_long_run_split_in_two():
    """The kernel run over A then B is the run over A, then resumed over B, from the same
    two initial nodes (every slot of the network kept as it is)."""
    from dbnoil._kernels import gng as kernel
    from dbnoil.expert.gng import _gngu_reference_resume, _kernel_args

    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(300, 2)), rng.normal(size=(200, 2)) + 4.0
    ab = np.vstack([a, b])
    cfg = GNGUConfig(max_nodes=9, insertion_interval=17, passes=1, age_max=8, decay=0.01)
    w = np.ones(2)
    X, w_, order, i0, i1, passes, params = _kernel_args(ab, w, np.arange(500)[None], 3, 7, 1, cfg)
    whole = kernel.gngu_loops(X, w_, order, i0, i1, passes, params)
    Xa, _, order_a, *_ = _kernel_args(a, w, np.arange(300)[None], 3, 7, 1, cfg)
    part = kernel.gngu_loops(Xa, w_, order_a, i0, i1, passes, params)
    Xb, _, order_b, *_ = _kernel_args(b, w, np.arange(200)[None], 0, 0, 1, cfg)
    nodes, active, ages, E, U = part[:5]
    for resume in (kernel.gngu_resume, _gngu_reference_resume):
        out = resume(Xb, w_, order_b, passes, params, nodes, active, ages, E, U, 300)
        for got, want in zip(out[:5], whole[:5], strict=True):
            np.testing.assert_array_equal(got, want)
        assert out[6] == 500 and tuple(out[7:]) == tuple(
            np.subtract(whole[5:], part[5:])
        )
    assert whole[6] + whole[7] > 0  # removals happened on the way


def test_resume_follows_the_new_distribution_and_names_the_origin():
    rng = np.random.default_rng(0)
    kw = dict(max_nodes=10, insertion_interval=100, passes=1, shuffle=False, seed=0)
    first = GNGU(utility_k=20.0, **kw).fit(rng.normal(size=(5000, 2)))
    later = GNGU(utility_k=20.0, **kw).resume(first.state(), rng.normal(size=(30000, 2)) + 30.0)
    assert later.n_removed_utility > 0 and later.n_inserted > 0
    assert np.linalg.norm(later.nodes - 30.0, axis=1).max() < 5.0
    inserted = later.origin < 0
    assert inserted.any()
    kept = later.origin[~inserted]
    assert len(set(kept)) == len(kept) and (kept < first.n_nodes).all()
    with pytest.raises(ConfigError, match="features"):
        GNGU(**kw).resume(first.state(), np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="max_nodes"):
        GNGU(**{**kw, "max_nodes": 3}).resume(first.state(), np.zeros((3, 2)))
