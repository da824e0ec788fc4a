"""Tests of dbnoil.expert.mjpf: the Markov Jump Particle Filter against exact references."""

from __future__ import annotations

import dataclasses
import itertools
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbnoil.errors import ConfigError, DataFormatError, DbnoilError, ModelError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.gaussian import Gaussian, bhattacharyya, gaussian_logpdf
from dbnoil.expert.inference import hmm_forward, initial_distribution
from dbnoil.expert.mjpf import (
    MJPFResult,
    _draw_uniforms,
    _reference_filter,
    markov_jump_particle_filter,
)

HYP = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])

ARRAY_FIELDS = [
    f.name
    for f in dataclasses.fields(MJPFResult)
    if f.name not in ("log_likelihood", "n_particles")
]


def assert_identical(a: MJPFResult, b: MJPFResult) -> None:
    for name in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.log_likelihood == b.log_likelihood


def assert_close(a: MJPFResult, b: MJPFResult, atol: float = 1e-9) -> None:
    for name in ARRAY_FIELDS:
        x = np.asarray(getattr(a, name), dtype=float)
        y = np.asarray(getattr(b, name), dtype=float)
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=atol, err_msg=name)
    assert a.log_likelihood == pytest.approx(b.log_likelihood, rel=1e-10, abs=1e-9)


def three_cluster_model(R: float = 0.01, q: float = 0.05) -> ExpertDBN:
    """Three clusters that move the position in different directions (default CLG)."""
    means = np.array([[0.0, 0.0, 1.0, 0.0], [1.0, 1.0, 0.0, 1.0], [-1.0, 0.5, -1.0, 0.0]])
    covs = np.stack([np.diag([2.0, 2.0, 0.2, 0.2])] * 3)
    T = np.array([[0.7, 0.2, 0.1], [0.1, 0.7, 0.2], [0.2, 0.1, 0.7]])
    return ExpertDBN.from_parameters(means, covs, T, process_noise=q, R=R)


def random_model(rng: np.random.Generator, M: int, d: int = 2, dense: bool = False) -> ExpertDBN:
    D = 2 * d
    means = rng.normal(scale=3.0, size=(M, D))
    L = rng.normal(scale=0.5, size=(M, D, D))
    covs = L @ np.swapaxes(L, 1, 2) + 0.2 * np.eye(D)
    T = rng.dirichlet(np.ones(M), size=M)
    T[rng.random((M, M)) < 0.3] = 0.0
    T[np.arange(M), np.arange(M)] += 0.1
    T /= T.sum(1, keepdims=True)
    Lq = rng.normal(scale=0.3, size=(M, D, D))
    Q = Lq @ np.swapaxes(Lq, 1, 2) + 0.05 * np.eye(D)
    kw = {}
    if dense:
        kw["A"] = 0.9 * np.linalg.qr(rng.normal(size=(D, D)))[0]
        kw["H"] = rng.normal(size=(d, D))
    Lr = rng.normal(scale=0.2, size=(d, d))
    return ExpertDBN.from_parameters(
        means,
        covs,
        T,
        initial_probabilities=rng.dirichlet(np.ones(M)),
        process_noise=Q,
        R=Lr @ Lr.T + 0.02 * np.eye(d),
        **kw,
    )


# (1) with one cluster the MJPF is a Kalman filter -----------------------------


@pytest.mark.parametrize("dense", [False, True])
def test_single_cluster_is_a_kalman_filter(dense):
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(5)
    expert = random_model(rng, 1, dense=dense)
    z = expert.sample(25, seed=6).observations[0] + rng.normal(scale=0.5, size=(25, 2))
    res = markov_jump_particle_filter(expert, z, n_particles=7, seed=0)

    D, d = 4, 2
    kf = KalmanFilter(dim_x=D, dim_z=d)
    kf.x = expert.means[0].copy()
    kf.P = expert.covariances[0].copy()
    kf.F = np.array(expert.dynamics.A)
    kf.Q = np.array(expert.dynamics.noise[0])
    kf.B = np.eye(D)
    kf.H = np.array(expert.observation.H)
    kf.R = np.array(expert.observation.R)
    states, covs, lls, innov, maha, bh = [], [], [], [], [], []
    for t in range(len(z)):
        if t > 0:
            kf.predict(u=expert.dynamics.offsets[0])
        prior = Gaussian(kf.x.copy(), kf.P.copy())
        kf.update(z[t])
        states.append(kf.x.copy())
        covs.append(kf.P.copy())
        lls.append(kf.log_likelihood)
        innov.append(np.linalg.norm(kf.y))
        maha.append(kf.mahalanobis)
        bh.append(bhattacharyya(prior, Gaussian(kf.x.copy(), kf.P.copy())))
    np.testing.assert_allclose(res.filtered_states, states, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res.filtered_covariances, covs, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(res.step_log_likelihood, lls, rtol=1e-10, atol=1e-10)
    assert res.log_likelihood == pytest.approx(sum(lls), rel=1e-10)
    np.testing.assert_allclose(res.innovation, innov, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.innovation_mahalanobis, maha, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.bhattacharyya, bh, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(res.cluster_posteriors, 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.ess, 7.0)
    np.testing.assert_allclose(res.discrete_divergence, 0.0, atol=1e-12)


# (2) the particle filter approaches the exact switching-model filter ----------


def brute_force(expert: ExpertDBN, z: np.ndarray):
    """Exact ``P(S_t | Z_{0:t})``, ``E[X~_t | Z_{0:t}]`` and ``log p(Z)`` by enumerating
    every cluster path (``M^(t+1)`` Kalman filters at step ``t``)."""
    A, off, Q = expert.dynamics.A, expert.dynamics.offsets, expert.dynamics.noise
    H, R = expert.observation.H, expert.observation.R
    T_mat, M = expert.transition_matrix, expert.n_clusters
    post = np.zeros((len(z), M))
    mean = np.zeros((len(z), expert.means.shape[1]))
    nodes: list = []  # (log p(path, z_{0:t}), mean, cov, last cluster)
    log_z = 0.0
    for t in range(len(z)):
        predicted = []
        if t == 0:
            for m in range(M):
                p0 = expert.initial_probabilities[m]
                if p0 > 0:
                    predicted.append((np.log(p0), expert.means[m], expert.covariances[m], m))
        else:
            for lw, mu, P, s in nodes:
                for m in range(M):
                    if T_mat[s, m] > 0:
                        predicted.append(
                            (lw + np.log(T_mat[s, m]), A @ mu + off[m], A @ P @ A.T + Q[m], m)
                        )
        nodes = []
        for lw, mu, P, m in predicted:
            S = H @ P @ H.T + R
            K = P @ H.T @ np.linalg.inv(S)
            lw = lw + gaussian_logpdf(z[t], H @ mu, S)
            nodes.append((lw, mu + K @ (z[t] - H @ mu), P - K @ S @ K.T, m))
        lws = np.array([n[0] for n in nodes])
        log_z = lws.max() + np.log(np.exp(lws - lws.max()).sum())
        w = np.exp(lws - log_z)
        post[t] = np.bincount([n[3] for n in nodes], weights=w, minlength=M)
        mean[t] = w @ np.array([n[1] for n in nodes])
    return post, mean, log_z


def test_brute_force_reference_is_a_kalman_filter_for_one_path():
    """The reference itself: with a deterministic chain it is one Kalman filter."""
    expert = three_cluster_model()
    det = ExpertDBN.from_parameters(
        expert.means,
        expert.covariances,
        np.eye(3)[[1, 2, 0]],
        initial_probabilities=[1.0, 0.0, 0.0],
        process_noise=0.05,
        R=0.01,
    )
    z = det.sample(5, seed=3).observations[0]
    post, _, log_z = brute_force(det, z)
    np.testing.assert_array_equal(post.argmax(1), [0, 1, 2, 0, 1])
    res = markov_jump_particle_filter(det, z, n_particles=3, seed=0)
    assert res.log_likelihood == pytest.approx(log_z, rel=1e-10)


def test_posterior_approaches_brute_force_enumeration():
    expert = three_cluster_model(R=1e-4, q=0.05)
    z = expert.sample(6, seed=13).observations[0]
    post, mean, log_z = brute_force(expert, z)  # 3^6 = 729 paths at the last step
    # the data leave real uncertainty, so the comparison means something
    assert (post.max(1) < 0.8).sum() >= 2
    res = markov_jump_particle_filter(expert, z, n_particles=5000, seed=3)
    # Monte Carlo error over seeds: max |dP| ~ 0.007 (at most 0.01), log-lik sd ~ 0.03
    np.testing.assert_allclose(res.cluster_posteriors, post, atol=0.04)
    np.testing.assert_allclose(res.filtered_states, mean, atol=0.04)
    assert res.log_likelihood == pytest.approx(log_z, abs=0.15)


def test_posterior_approaches_hmm_forward_when_the_model_is_an_hmm():
    """With ``A = 0`` and ``B u_m = xi~_m``, ``Q_m = Sigma~_m`` the switching model is an HMM
    with emissions ``N(z; H xi~_m, H Sigma~_m H^T + R)``: hmm_forward is exact."""
    M, D = 3, 4
    means = np.array([[0.0, 0, 0, 0], [1.5, 0, 0, 0], [0.5, 1.2, 0, 0]])
    covs = np.stack([np.diag([0.5, 0.5, 0.1, 0.1])] * M)
    T = np.array([[0.8, 0.15, 0.05], [0.1, 0.8, 0.1], [0.3, 0.0, 0.7]])
    expert = ExpertDBN.from_parameters(
        means, covs, T, A=np.zeros((D, D)), B=np.eye(D), inputs=means, R=0.05
    )
    z = expert.sample(40, seed=4).observations[0]
    H, R = expert.observation.H, expert.observation.R
    em = gaussian_logpdf(z[:, None, :], (means @ H.T)[None], (H @ covs @ H.T + R)[None])
    exact = hmm_forward(expert.initial_probabilities, T, em)
    res = markov_jump_particle_filter(expert, z, n_particles=20000, seed=1)
    # Monte Carlo error over seeds: max |dP| ~ 0.01, log-lik unbiased with sd ~ 0.05
    np.testing.assert_allclose(res.cluster_posteriors, exact.posteriors, atol=0.04)
    assert res.log_likelihood == pytest.approx(exact.log_likelihood, abs=0.2)
    # and the transition prediction is exact too, given the exact previous posterior
    np.testing.assert_allclose(res.cluster_predictions[1:], exact.posteriors[:-1] @ T, atol=0.04)


# (3) the compiled kernel is the numpy reference; seeds and batches -------------


@pytest.mark.parametrize("threshold", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("dense", [False, True])
def test_kernel_matches_numpy_reference(threshold, dense):
    rng = np.random.default_rng(int(threshold * 10) + 7 * dense)
    expert = random_model(rng, 5, dense=dense)
    zs = [expert.sample(n, seed=n).observations[0] for n in (1, 17, 30)]
    results = markov_jump_particle_filter(expert, zs, n_particles=64, seed=9, resample_threshold=threshold)
    u_trans, u_res = _draw_uniforms(9, np.array([len(x) for x in zs]), 64)
    for k, zk in enumerate(zs):
        assert_close(results[k], _reference_filter(expert, zk, u_trans[k], u_res[k], threshold))
    if threshold == 0.0:
        assert not any(r.resampled.any() for r in results)
    if threshold == 1.0:
        assert results[2].resampled.sum() > 20


def test_same_seed_same_bits_and_different_seed_differs():
    expert = three_cluster_model()
    z = expert.sample(40, seed=1).observations[0]
    a = markov_jump_particle_filter(expert, z, n_particles=50, seed=123)
    b = markov_jump_particle_filter(expert, z, n_particles=50, seed=123)
    assert_identical(a, b)
    c = markov_jump_particle_filter(expert, z, n_particles=50, seed=124)
    assert not np.array_equal(a.cluster_posteriors, c.cluster_posteriors)
    # a SeedSequence works like its integer; a Generator's stream continues
    d = markov_jump_particle_filter(expert, z, n_particles=50, seed=np.random.SeedSequence(123))
    assert_identical(a, d)
    g = np.random.default_rng(5)
    e1 = markov_jump_particle_filter(expert, z, n_particles=50, seed=g)
    e2 = markov_jump_particle_filter(expert, z, n_particles=50, seed=g)
    assert not np.array_equal(e1.cluster_posteriors, e2.cluster_posteriors)
    # ExpertDBN.filter_observations is the same call
    assert_identical(a, expert.filter_observations(z, n_particles=50, seed=123))


def test_trajectory_result_does_not_depend_on_its_batch():
    expert = three_cluster_model()
    z0, z1, z2 = (expert.sample(n, seed=n).observations[0] for n in (12, 30, 7))
    single = markov_jump_particle_filter(expert, z0, n_particles=40, seed=8)
    batch_a = markov_jump_particle_filter(expert, [z0, z1], n_particles=40, seed=8)
    batch_b = markov_jump_particle_filter(expert, [z0, z2, z1], n_particles=40, seed=8)
    batch_c = markov_jump_particle_filter(expert, [z2, z1], n_particles=40, seed=8)
    assert isinstance(single, MJPFResult) and isinstance(batch_a, list) and len(batch_b) == 3
    assert_identical(single, batch_a[0])
    assert_identical(single, batch_b[0])
    assert_identical(batch_a[1], batch_c[1])
    assert batch_b[2].n_steps == 30
    # a (n, T, d) array is a batch too
    stacked = markov_jump_particle_filter(expert, np.stack([z1, z1]), n_particles=40, seed=8)
    assert_identical(stacked[1], batch_a[1])


def test_results_are_read_only():
    expert = three_cluster_model()
    res = markov_jump_particle_filter(expert, expert.sample(5, seed=0).observations[0], seed=0)
    with pytest.raises(ValueError):
        res.cluster_posteriors[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.log_likelihood = 0.0  # type: ignore[misc]
    assert res.map_clusters.shape == (5,) and set(res.signals()) == {
        "innovation",
        "innovation_mahalanobis",
        "bhattacharyya",
        "discrete_divergence",
    }
    assert "MJPFResult(T=5, M=3, N=100" in repr(res)


# (4) invariants on random models and data --------------------------------------


@st.composite
def cases(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    M = draw(st.integers(1, 5))
    d = draw(st.integers(1, 2))
    expert = random_model(rng, M, d=d, dense=draw(st.booleans()))
    T = draw(st.integers(1, 12))
    scale = draw(st.sampled_from([0.0, 1.0, 100.0]))
    z = expert.sample(T, seed=seed).observations[0] + scale * rng.normal(size=(T, d))
    N = draw(st.integers(1, 30))
    thr = draw(st.floats(0.0, 1.0))
    return expert, z, N, thr, seed


@HYP
@given(cases())
def test_invariants(case):
    expert, z, N, thr, seed = case
    res = markov_jump_particle_filter(expert, z, n_particles=N, seed=seed, resample_threshold=thr)
    T, M = len(z), expert.n_clusters
    D = 2 * z.shape[1]
    assert res.cluster_posteriors.shape == (T, M) and res.filtered_covariances.shape == (T, D, D)
    for p in (res.cluster_posteriors, res.cluster_predictions, res.cluster_likelihoods):
        assert (p >= 0).all()
        np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-9)
    assert ((res.ess >= 1.0) & (res.ess <= N)).all()
    for name, sig in res.signals().items():
        assert np.isfinite(sig).all() and (sig >= 0).all(), name
    assert np.isfinite(res.step_log_likelihood).all()
    assert res.log_likelihood == pytest.approx(res.step_log_likelihood.sum())
    assert np.isfinite(res.filtered_states).all()
    fc = res.filtered_covariances
    np.testing.assert_array_equal(fc, np.swapaxes(fc, 1, 2))
    scale = np.abs(fc).max(axis=(1, 2)) + 1.0
    assert (np.linalg.eigvalsh(fc).min(axis=1) > -1e-9 * scale).all()
    # the particles live on the clusters that P(S_0) and T can reach
    reach = expert.initial_probabilities > 0
    for t in range(T):
        assert (res.cluster_posteriors[t][~reach] == 0).all()
        reach = reach | (reach.astype(float) @ expert.transition_matrix > 0)


# (5) abnormality signals -------------------------------------------------------


def staircase_model() -> ExpertDBN:
    """Three clusters along a staircase: +x at y = 0, then +y at x = 5, then +x at y = 5.

    Each cluster's velocity identifies it from the motion and its position block
    from where it is; the transition matrix goes 0 -> 1 -> 2 only.
    """
    means = np.array([[2.5, 0.0, 1.0, 0.0], [5.0, 2.5, 0.0, 1.0], [7.5, 5.0, 1.0, 0.0]])
    covs = np.stack([np.diag([1.0, 1.0, 0.1, 0.1])] * 3)
    T = np.array([[0.9, 0.1, 0.0], [0.0, 0.9, 0.1], [0.0, 0.0, 1.0]])
    return ExpertDBN.from_parameters(
        means, covs, T, initial_probabilities=[1.0, 0, 0], process_noise=0.01, R=0.0025
    )


def staircase_walk(seed: int = 0) -> np.ndarray:
    """The staircase the model describes: 10 steps of each cluster, dt = 0.5."""
    rng = np.random.default_rng(seed)
    vel = np.repeat([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]], 10, axis=0)
    pos = np.vstack([[0.0, 0.0], 0.5 * vel[1:]]).cumsum(0)
    return pos + rng.normal(scale=0.05, size=pos.shape)


def test_sudden_jump_spikes_the_continuous_signals():
    expert = staircase_model()
    z = staircase_walk()
    z_jump = z.copy()
    z_jump[15:, 0] += 4.0  # a sideways jump that stays
    normal = markov_jump_particle_filter(expert, z, n_particles=200, seed=0)
    jump = markov_jump_particle_filter(expert, z_jump, n_particles=200, seed=0)
    for name in ("innovation", "innovation_mahalanobis", "bhattacharyya"):
        base, sig = getattr(normal, name), getattr(jump, name)
        assert int(np.argmax(sig)) == 15, name
        assert sig[15] > 3 * np.max(base[1:]), name
        np.testing.assert_array_equal(sig[:15], base[:15])  # same seed, same data up to the jump


def test_unseen_motion_raises_the_continuous_signals():
    expert = staircase_model()
    z = staircase_walk()
    z_odd = z.copy()
    z_odd[5:, 0] = z[5, 0]
    z_odd[5:, 1] = -0.5 * np.arange(25)  # moves in -y: no cluster does
    normal = markov_jump_particle_filter(expert, z, n_particles=200, seed=0)
    odd = markov_jump_particle_filter(expert, z_odd, n_particles=200, seed=0)
    for name in ("innovation", "bhattacharyya"):
        assert getattr(odd, name)[6:].mean() > 3 * getattr(normal, name)[6:].mean(), name


def test_jump_to_an_unreachable_cluster_spikes_the_discrete_divergence():
    expert = staircase_model()
    z = staircase_walk()
    z_skip = z.copy()
    z_skip[5:10] += [5.0, 5.0]  # from cluster 0 straight into cluster 2: T forbids it
    normal = markov_jump_particle_filter(expert, z, n_particles=200, seed=0)
    skip = markov_jump_particle_filter(expert, z_skip, n_particles=200, seed=0)
    np.testing.assert_array_equal(normal.map_clusters, np.repeat([0, 1, 2], 10))
    # normal: small, with a bump where the cluster changes (the prediction lags a step)
    assert np.max(normal.discrete_divergence) < 1.5
    assert skip.cluster_likelihoods[5].argmax() == 2
    assert skip.cluster_predictions[5, 2] < 1e-3
    assert (skip.discrete_divergence[5:10] > 3 * np.max(normal.discrete_divergence)).all()
    np.testing.assert_array_equal(skip.discrete_divergence[:5], normal.discrete_divergence[:5])


# (6) bad input -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("z", "match"),
    [
        (np.zeros((5, 3)), r"\(T, 2\)"),
        (np.zeros(5), r"\(T, 2\)"),
        (np.zeros((0, 2)), "T >= 1"),
        (np.array([[0.0, 1.0], [np.nan, 0.0]]), "row 1.*NaN"),
        (np.array([[0.0, np.inf]]), "row 0.*infinite"),
        ([], "empty"),
        (np.zeros((0, 4, 2)), "empty"),
        ([np.zeros((3, 2)), np.zeros((2, 3))], r"trajectory 1.*\(T, 2\)"),
        ([[0.0, 1.0], [1.0, 2.0]], "a list is a batch"),
        (np.array([["a", "b"]]), "numeric"),
        ("abc", "numeric"),
        (np.zeros((3, 2)) + 1j, "complex"),  # not silently cast to the real part
        (np.zeros((3, 2), dtype=bool), "booleans"),
        ([np.zeros((3, 2)), np.zeros((2, 2)) + 1j], "trajectory 1.*complex"),
    ],
)
def test_bad_observations(z, match):
    expert = three_cluster_model()
    with pytest.raises(DataFormatError, match=match) as info:
        markov_jump_particle_filter(expert, z, n_particles=5, seed=0)
    assert isinstance(info.value, DbnoilError)


def test_bad_observation_reports_trajectory_and_row():
    expert = three_cluster_model()
    bad = np.zeros((4, 2))
    bad[2, 1] = np.nan
    with pytest.raises(DataFormatError) as info:
        markov_jump_particle_filter(expert, [np.zeros((3, 2)), bad], seed=0)
    assert (info.value.trajectory, info.value.row, info.value.field) == (1, 2, "z")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_particles": 0},
        {"n_particles": 2.5},
        {"n_particles": True},
        {"resample_threshold": -0.1},
        {"resample_threshold": 1.5},
        {"resample_threshold": float("nan")},
        {"resample_threshold": "half"},
        {"seed": -1},
    ],
)
def test_bad_settings(kwargs):
    expert = three_cluster_model()
    with pytest.raises(ConfigError):
        markov_jump_particle_filter(expert, np.zeros((3, 2)), **kwargs)


def test_not_an_expert():
    with pytest.raises(ModelError, match="ExpertDBN"):
        markov_jump_particle_filter(object(), np.zeros((3, 2)))  # type: ignore[arg-type]


# the fitted expert on the teacher's own trajectories ----------------------------


def test_smoke_on_a_fitted_expert():
    from dbnoil.expert.fitting import fit_expert
    from dbnoil.world.teacher import simulate_demonstrations

    demos = simulate_demonstrations(30, seed=0)
    expert = fit_expert(demos, seed=0)
    zs = [traj.z for traj in demos]
    results = expert.filter_observations(zs, n_particles=100, seed=0)
    assert len(results) == len(zs)
    for res, zk in zip(results, zs, strict=True):
        assert res.n_steps == len(zk)
        np.testing.assert_allclose(res.cluster_posteriors.sum(1), 1.0, atol=1e-9)
        assert all(np.isfinite(s).all() and (s >= 0).all() for s in res.signals().values())
        assert np.isfinite(res.log_likelihood)
        # the filter follows the observations
        err = np.linalg.norm(res.filtered_states[:, :2] - zk, axis=1)
        assert np.median(err) < 0.25
    # the teacher's motion played backwards is abnormal for the expert
    backwards = expert.filter_observations([zk[::-1].copy() for zk in zs], n_particles=100, seed=0)
    for name in ("innovation", "bhattacharyya", "discrete_divergence"):
        fwd = np.mean([getattr(r, name)[1:].mean() for r in results])
        bwd = np.mean([getattr(r, name)[1:].mean() for r in backwards])
        assert bwd > 1.5 * fwd, name
    ll_fwd = sum(r.log_likelihood for r in results)
    ll_bwd = sum(r.log_likelihood for r in backwards)
    assert ll_fwd > ll_bwd


# the initial distribution (initial=) ---------------------------------------------


def _default_expert() -> ExpertDBN:
    from pathlib import Path

    return ExpertDBN.load(Path(__file__).resolve().parents[2] / "models" / "expert_default.npz")


def _mid_trajectory_windows(expert: ExpertDBN, n: int = 50, length: int = 8, seed: int = 0):
    """``(start, window)`` pairs cut from the middle of the expert's training trajectories."""
    tr = expert.training
    off = np.concatenate([[0], np.cumsum(tr.lengths)])
    rng = np.random.default_rng(seed)
    out = []
    for i in rng.choice(len(tr.lengths), n, replace=False):
        start = int(off[i] + rng.integers(3, tr.lengths[i] - length))
        out.append((start, tr.generalized_states[start : start + length]))
    return out


def test_initial_prior_fixes_mid_trajectory_windows():
    """P(S_0) holds the demonstrations' first clusters only: windows cut mid-trajectory
    start in clusters it rules out; the cluster prior does not."""
    expert = _default_expert()
    windows = _mid_trajectory_windows(expert)
    zs = [np.ascontiguousarray(gs[:, : expert.dim]) for _, gs in windows]
    truth = np.array([expert.training.labels[start] for start, _ in windows])
    hits = {}
    for initial in ("start", "prior"):
        res = expert.filter_observations(zs, n_particles=200, seed=1, initial=initial)
        hits[initial] = int((np.array([r.map_clusters[0] for r in res]) == truth).sum())
        np.testing.assert_allclose(
            res[0].cluster_predictions[0], initial_distribution(initial, expert.params)
        )
    assert hits["prior"] >= hits["start"] + 10, hits


@pytest.mark.parametrize("initial", ["prior", "stationary", "uniform", "explicit"])
def test_kernel_matches_numpy_reference_for_every_initial(initial):
    rng = np.random.default_rng(3)
    expert = random_model(rng, 4)
    if initial == "explicit":
        initial = np.array([0.0, 0.5, 0.0, 0.5])
    zs = [expert.sample(n, seed=n).observations[0] for n in (1, 12)]
    results = markov_jump_particle_filter(expert, zs, n_particles=32, seed=4, initial=initial)
    u_trans, u_res = _draw_uniforms(4, np.array([len(x) for x in zs]), 32)
    for k, zk in enumerate(zs):
        ref = _reference_filter(expert, zk, u_trans[k], u_res[k], 0.5, initial=initial)
        assert_close(results[k], ref)
        np.testing.assert_allclose(
            results[k].cluster_predictions[0], initial_distribution(initial, expert.params)
        )
    if isinstance(initial, np.ndarray):  # no particle starts where pi_0 is 0
        assert results[1].cluster_posteriors[0][[0, 2]].sum() == 0.0


def test_default_initial_is_the_model():
    expert = three_cluster_model()
    z = expert.sample(10, seed=2).observations[0]
    a = markov_jump_particle_filter(expert.params, z, seed=0)
    b = markov_jump_particle_filter(expert, z, seed=0, initial=expert.initial_probabilities)
    c = expert.filter_observations(z, seed=0, initial="start")
    with pytest.warns(DeprecationWarning, match="initial='start'"):
        d = expert.filter_observations(z, seed=0, initial="model")
    assert_identical(a, b)
    assert_identical(a, c)
    assert_identical(a, d)


@pytest.mark.parametrize(
    "initial",
    ["posterior", "", None, True, 3, [0.5, 0.5], [0.5, 0.6, -0.1], [np.nan, 0.5, 0.5], "abc"],
)
def test_bad_initial(initial):
    expert = three_cluster_model()
    with pytest.raises(ConfigError, match="initial"):
        markov_jump_particle_filter(expert, np.zeros((3, 2)), initial=initial)


# import cost and documentation ---------------------------------------------------


def test_import_does_not_load_numba():
    code = "import sys, dbnoil.expert.mjpf; assert 'numba' not in sys.modules, 'numba imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_uniform_streams_are_per_trajectory():
    a_t, a_r = _draw_uniforms(3, np.array([4, 6]), 5)
    b_t, b_r = _draw_uniforms(3, np.array([4, 6, 2]), 5)
    for x, y in itertools.chain(zip(a_t, b_t[:2], strict=True), zip(a_r, b_r[:2], strict=True)):
        np.testing.assert_array_equal(x, y)
    assert a_t[1].shape == (6, 5) and a_r[1].shape == (6,)


def test_the_public_reference_method_gives_the_kernels_result() -> None:
    means = np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]])
    model = ExpertDBN.from_parameters(means, np.stack([np.eye(4)] * 2), [[0.9, 0.1], [0.2, 0.8]])
    z = model.sample(25, n=2, seed=3).observations
    fast = markov_jump_particle_filter(model, z, n_particles=40, seed=5)
    ref = markov_jump_particle_filter(model, z, n_particles=40, seed=5, method="reference")
    for a, b in zip(fast, ref, strict=True):
        np.testing.assert_allclose(a.cluster_posteriors, b.cluster_posteriors, atol=1e-9)
        np.testing.assert_allclose(a.filtered_states, b.filtered_states, atol=1e-9)
        np.testing.assert_array_equal(a.resampled, b.resampled)
    with pytest.raises(ConfigError, match="method"):
        markov_jump_particle_filter(model, z[0], method="slow")
