"""Units: fitting reads the unit-bearing defaults in the data's own units (issue 9, item 2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import dbnoil
from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError
from dbnoil.expert.filtering import NullForceFilter
from dbnoil.expert.vocabulary import (
    REFERENCE_CROSSING_TIME,
    REFERENCE_SPREAD,
    fit_vocabulary,
    measure_scale,
    resolve_scale,
    scaled_config,
)

SMALL = {"gng": {"max_nodes": 16, "passes": 4}}


@pytest.fixture(scope="module")
def arena() -> Demonstrations:
    return dbnoil.simulate_demonstrations(30, seed=3)


def _scaled(demos: Demonstrations, length: float = 1.0, time: float = 1.0) -> Demonstrations:
    """The same tracks with positions in units ``1/length`` and times in units ``1/time``."""
    return Demonstrations.from_arrays(
        [z * length for z in demos.positions],
        times=[t * time for t in demos.times],
        ids=demos.ids,
    )


def _config(scale: str) -> Config:
    return Config().with_updates(vocabulary={"scale": scale}, **SMALL)


def test_arena_data_get_units_of_exactly_one(arena: Demonstrations) -> None:
    s = measure_scale(arena)
    assert s.length == 1.0 and s.time == 1.0 and s.mode == "auto"
    assert (
        0.5 < s.spread / REFERENCE_SPREAD < 2
        and 0.5 < s.crossing_time / REFERENCE_CROSSING_TIME < 2
    )
    cfg, _ = resolve_scale(Config(), arena)
    assert cfg.filter == Config().filter
    assert cfg.vocabulary == Config().vocabulary.__class__(scale="fixed")


def test_auto_is_bit_identical_to_fixed_on_arena_data(arena: Demonstrations) -> None:
    auto = fit_vocabulary(arena, _config("auto"), seed=0)
    fixed = fit_vocabulary(arena, _config("fixed"), seed=0)
    assert np.array_equal(auto.means, fixed.means)
    assert np.array_equal(auto.covariances, fixed.covariances)
    assert np.array_equal(auto.transition_matrix, fixed.transition_matrix)
    assert np.array_equal(auto.feature_weights, fixed.feature_weights)


@pytest.mark.parametrize("mode", ["auto", "data"])
def test_metres_and_kilometres_give_the_same_clusters_up_to_scale(
    arena: Demonstrations, mode: str
) -> None:
    km = arena  # read the arena's units as kilometres
    m = _scaled(arena, length=1000.0)
    voc_km = fit_vocabulary(km, _config(mode), seed=5)
    voc_m = fit_vocabulary(m, _config(mode), seed=5)
    assert voc_m.scale.length == pytest.approx(1000.0 * voc_km.scale.length, rel=1e-12)
    assert voc_m.scale.time == pytest.approx(voc_km.scale.time, rel=1e-12)
    for a, b in zip(voc_km.labels, voc_m.labels, strict=True):
        assert np.array_equal(a, b)
    np.testing.assert_allclose(voc_m.means, 1000.0 * voc_km.means, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(voc_m.covariances, 1e6 * voc_km.covariances, rtol=1e-7, atol=1e-9)
    assert np.array_equal(voc_m.transition_counts, voc_km.transition_counts)


def test_time_units_are_equivariant_in_data_mode(arena: Demonstrations) -> None:
    seconds = fit_vocabulary(arena, _config("data"), seed=2)
    minutes = fit_vocabulary(_scaled(arena, time=1 / 60), _config("data"), seed=2)
    for a, b in zip(seconds.labels, minutes.labels, strict=True):
        assert np.array_equal(a, b)
    d = arena.dim
    np.testing.assert_allclose(minutes.means[:, :d], seconds.means[:, :d], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(
        minutes.means[:, d:], 60 * seconds.means[:, d:], rtol=1e-9, atol=1e-9
    )


def test_filter_likelihoods_shift_by_the_log_of_the_unit(arena: Demonstrations) -> None:
    m = _scaled(arena, length=1000.0)
    cfg_km, _ = resolve_scale(Config(), arena)
    cfg_m, _ = resolve_scale(Config(), m)
    assert cfg_m.filter.r == pytest.approx(1e6 * cfg_km.filter.r)
    km = NullForceFilter.from_config(cfg_km, dt=arena.dt).filter(arena)
    me = NullForceFilter.from_config(cfg_m, dt=arena.dt).filter(m)
    np.testing.assert_allclose(me.means, 1000 * km.means, rtol=1e-9, atol=1e-6)
    # log N(1000 e; 0, 1e6 S) = log N(e; 0, S) - d log 1000 (exact Gaussian algebra)
    np.testing.assert_allclose(
        me.step_log_likelihood, km.step_log_likelihood - arena.dim * np.log(1000.0), atol=1e-8
    )


def _lane(rng: np.random.Generator) -> Demonstrations:
    """Ships in metres on one 30 km lane, half eastbound and half westbound, dt = 60 s."""
    positions = []
    for k in range(24):
        x0 = rng.uniform(0, 3000)
        x = x0 + 600.0 * np.arange(45)  # 10 m/s
        if k % 2:
            x = 30_000.0 - x
        y = rng.normal(0, 30.0, size=x.size)
        positions.append(np.c_[x, y] + rng.normal(0, 10.0, size=(x.size, 2)))
    return Demonstrations.from_arrays(positions, dt=60.0)


def _direction_purity(voc, demos: Demonstrations) -> float:
    """Fraction of samples whose cluster holds mostly samples of their own direction."""
    east = np.concatenate([np.full(len(z), k % 2 == 0) for k, z in enumerate(demos.positions)])
    labels = np.concatenate(voc.labels)
    pure = 0
    for c in np.unique(labels):
        members = east[labels == c]
        pure += max(members.sum(), (~members).sum())
    return pure / labels.size


def test_recorded_scale_keeps_velocities_in_the_clustering() -> None:
    demos = _lane(np.random.default_rng(0))
    scale = measure_scale(demos)
    assert scale.length == 1000.0 and scale.time == 100.0
    auto = fit_vocabulary(demos, _config("auto"), seed=0)
    fixed = fit_vocabulary(demos, _config("fixed"), seed=0)
    # in metres with the arena's fixed weight (4 s) the clustering is purely positional:
    # clusters mix eastbound and westbound ships; the data's time unit keeps them apart
    assert _direction_purity(auto, demos) > 0.97
    assert _direction_purity(fixed, demos) < 0.8


def test_scaled_config_values_and_bounds() -> None:
    cfg = Config()
    s = measure_scale([np.c_[np.arange(50.0), np.zeros(50)] * 1000.0], dt=60.0)
    out = scaled_config(cfg, s)
    assert out.filter.r == cfg.filter.r * s.length**2
    assert out.filter.q_velocity == cfg.filter.q_velocity * (s.length / s.time) ** 2
    assert out.vocabulary.velocity_weight == cfg.vocabulary.velocity_weight * s.time
    assert out.vocabulary.scale == "fixed"
    assert resolve_scale(out, [np.arange(10.0)[:, None]], dt=1.0)[0] is out  # no double scaling
    absurd = measure_scale([np.c_[np.arange(50.0), np.zeros(50)] * 1e12], dt=1.0)
    with pytest.raises(ConfigError, match="out of bounds"):
        scaled_config(cfg, absurd)
    with pytest.raises(ConfigError):
        Config().with_updates(vocabulary={"scale": "metres"})
    with pytest.raises(ConfigError):
        measure_scale([np.zeros((3, 2))])  # no dt


def test_data_mode_is_unrounded() -> None:
    z = [np.c_[np.arange(50.0), np.zeros(50)] * 3.0]  # feet-like factor
    s = measure_scale(z, dt=0.5, mode="data")
    assert s.length == pytest.approx(s.spread / REFERENCE_SPREAD)
    assert s.time == pytest.approx(s.crossing_time / REFERENCE_CROSSING_TIME)
    assert measure_scale(z, dt=0.5, mode="fixed").length == 1.0


# --------------------------------------------------------------------------- exact invariants

TINY = {"gng": {"max_nodes": 8, "passes": 2, "insertion_interval": 50}}


@settings(max_examples=12, deadline=None)
@given(k=st.integers(-20, 16), seed=st.integers(0, 2**16))  # within the config's bounds
@example(k=-1, seed=3732)  # lambda**2 (a pow) was 1 ulp off (lambda/2)**2 * 4 here
def test_power_of_two_units_are_exactly_equivariant(k: int, seed: int) -> None:
    """Scaling by 2**k is exact in floating point, so 'data' mode must give the same bits up
    to the factor: the same labels, centroids times 2**k, covariances times 4**k."""
    rng = np.random.default_rng(seed)
    base = Demonstrations.from_arrays(
        [np.cumsum(rng.normal(size=(12, 2)), axis=0) for _ in range(4)], dt=0.5
    )
    c = 2.0**k
    cfg = Config().with_updates(vocabulary={"scale": "data"}, **TINY)
    a = fit_vocabulary(base, cfg, seed=seed)
    b = fit_vocabulary(_scaled(base, length=c), cfg, seed=seed)
    assert b.scale.length == c * a.scale.length and b.scale.time == a.scale.time
    for la, lb in zip(a.labels, b.labels, strict=True):
        assert np.array_equal(la, lb)
    assert np.array_equal(b.means, c * a.means)
    assert np.array_equal(b.covariances, c * c * a.covariances)


@settings(max_examples=12, deadline=None)
@given(k=st.integers(-30, 30), seed=st.integers(0, 2**16))
def test_gngu_is_exactly_scale_equivariant(k: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(150, 3))
    c = 2.0**k
    w = np.array([1.0, 0.5, 2.0])
    gcfg = Config().with_updates(**TINY).gng
    a = dbnoil.GNGU.from_config(gcfg, weights=w, seed=seed).fit(X)
    b = dbnoil.GNGU.from_config(gcfg, weights=w, seed=seed).fit(c * X)
    assert np.array_equal(a.labels, b.labels)
    assert np.array_equal(b.nodes, c * a.nodes)
    assert sorted(a.edges.edges) == sorted(b.edges.edges)
