"""Inference queries against brute force, exact Gaussian algebra, pgmpy and hmmlearn."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from dbnoil.dbn import ExpertDBN
from dbnoil.errors import DataFormatError, ModelError
from dbnoil.inference import (
    hmm_forward,
    nearest_cluster,
    next_cluster_distribution,
)


def random_model(M: int = 3, d: int = 2, seed: int = 0, dt: float = 0.5) -> ExpertDBN:
    rng = np.random.default_rng(seed)
    D = 2 * d
    means = rng.normal(0, 5, (M, D))
    G = rng.normal(0, 0.5, (M, D, D))
    covs = G @ np.swapaxes(G, 1, 2) + 0.3 * np.eye(D)
    T = rng.dirichlet(np.ones(M), size=M)
    Gq = rng.normal(0, 0.2, (M, D, D))
    Q = Gq @ np.swapaxes(Gq, 1, 2) + 0.05 * np.eye(D)
    p0 = rng.dirichlet(np.ones(M))
    return ExpertDBN.from_parameters(
        means, covs, T, dt=dt, initial_probabilities=p0, process_noise=Q, R=0.2
    )


def random_stochastic(rng, M):
    return rng.dirichlet(np.ones(M), size=M)


# ------------------------------------------------------------------ (a) activated cluster
@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), M=st.integers(1, 12), B=st.integers(1, 20))
def test_nearest_cluster_is_the_argmin_of_euclidean_distance(seed, M, B) -> None:
    rng = np.random.default_rng(seed)
    means = rng.normal(size=(M, 4))
    x = rng.normal(size=(B, 4))
    brute = np.array([np.argmin([np.sum((xi - m) ** 2) for m in means]) for xi in x])
    np.testing.assert_array_equal(nearest_cluster(means, x), brute)
    pos = np.array([np.argmin([np.sum((xi[:2] - m[:2]) ** 2) for m in means]) for xi in x])
    np.testing.assert_array_equal(nearest_cluster(means, x[:, :2]), pos)
    assert nearest_cluster(means, x[0]) == brute[0]


def test_cluster_posterior_matches_scipy() -> None:
    model = random_model(4, seed=1)
    x = np.random.default_rng(2).normal(0, 5, (7, 4))
    lik = np.stack(
        [
            multivariate_normal(model.means[m], model.covariances[m]).pdf(x)
            for m in range(model.n_clusters)
        ],
        axis=1,
    )
    ref = lik * model.cluster_prior
    ref /= ref.sum(1, keepdims=True)
    np.testing.assert_allclose(model.cluster_posterior(x), ref, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(model.cluster_posterior(x).sum(1), 1.0)


# ------------------------------------------------------------------ (b) next cluster
def test_next_cluster_distribution_is_a_matrix_power() -> None:
    rng = np.random.default_rng(0)
    T = random_stochastic(rng, 5)
    for k in range(0, 5):
        Tk = np.linalg.matrix_power(T, k)
        np.testing.assert_allclose(next_cluster_distribution(T, np.arange(5), k), Tk)
    p = rng.dirichlet(np.ones(5))
    np.testing.assert_allclose(next_cluster_distribution(T, p, 3), p @ np.linalg.matrix_power(T, 3))


def test_next_cluster_agrees_with_pgmpy_single_slice_queries() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pgmpy.inference import DBNInference

    model = random_model(4, seed=3)
    infer = DBNInference(model.to_pgmpy())
    for s in range(4):
        for k in (1, 2, 4):
            ours = model.next_cluster_distribution(s, k)
            theirs = infer.forward_inference([("S", k)], {("S", 0): f"s{s}"})[("S", k)].values
            np.testing.assert_allclose(ours, theirs, atol=1e-10)
            assert model.most_likely_next_cluster(s, k) == int(np.argmax(theirs))
    # the unconditional marginal P(S_k) from P(S_0)
    for k in (1, 3):
        ours = model.next_cluster_distribution(model.initial_probabilities, k)
        theirs = infer.forward_inference([("S", k)])[("S", k)].values
        np.testing.assert_allclose(ours, theirs, atol=1e-10)


# ------------------------------------------------------------------ (c) predicted state
def test_one_step_prediction_is_the_exact_clg_mixture() -> None:
    model = random_model(3, seed=4)
    x = np.array([1.0, -2.0, 0.5, 0.3])
    pred = model.predict(x, 1)
    A, Bu, Q = model.dynamics.A, model.dynamics.offsets, model.dynamics.noise
    np.testing.assert_allclose(pred.mixture.weights, model.transition_matrix[1])
    for m in range(3):
        np.testing.assert_allclose(pred.mixture.means[m], A @ x + Bu[m])
        np.testing.assert_allclose(pred.mixture.covs[m], Q[m])
    # moment match by brute-force sampling-free algebra
    w = model.transition_matrix[1]
    mu = sum(w[m] * (A @ x + Bu[m]) for m in range(3))
    cov = sum(w[m] * (Q[m] + np.outer(A @ x + Bu[m] - mu, A @ x + Bu[m] - mu)) for m in range(3))
    np.testing.assert_allclose(pred.gaussian.mean, mu)
    np.testing.assert_allclose(pred.gaussian.cov, cov)
    # blocks g_s (position) and g_a (velocity) for eqs 4 and 6
    np.testing.assert_allclose(pred.state_block().mean, mu[:2])
    np.testing.assert_allclose(pred.action_block().cov, cov[2:, 2:])


def _brute_force_k_step(model: ExpertDBN, x, s, k, x_cov=None):
    """Enumerate every path S_{t+1..t+k}: each is exactly Gaussian under the linear model."""
    A, Bu, Q, T = (
        model.dynamics.A,
        model.dynamics.offsets,
        model.dynamics.noise,
        model.transition_matrix,
    )
    M, D = model.n_clusters, x.shape[0]
    comp = {m: [] for m in range(M)}
    for path in itertools.product(range(M), repeat=k):
        w, prev = 1.0, s
        mean, cov = x.copy(), np.zeros((D, D)) if x_cov is None else x_cov.copy()
        for m in path:
            w *= T[prev, m]
            mean = A @ mean + Bu[m]
            cov = A @ cov @ A.T + Q[m]
            prev = m
        comp[path[-1]].append((w, mean, cov))
    weights = np.zeros(M)
    means = np.zeros((M, D))
    covs = np.zeros((M, D, D))
    for m, items in comp.items():
        W = sum(w for w, _, _ in items)
        weights[m] = W
        if W == 0:
            continue
        mu = sum(w * mu for w, mu, _ in items) / W
        means[m] = mu
        covs[m] = sum(w * (c + np.outer(mu_i - mu, mu_i - mu)) for w, mu_i, c in items) / W
    mu_all = weights @ means
    cov_all = sum(
        weights[m] * (covs[m] + np.outer(means[m] - mu_all, means[m] - mu_all)) for m in range(M)
    )
    return weights, means, covs, mu_all, cov_all


@pytest.mark.parametrize("k", [1, 2, 3, 4])
@pytest.mark.parametrize("generic_a", [False, True])
def test_k_step_prediction_moments_match_brute_force_enumeration(k, generic_a) -> None:
    model = random_model(3, seed=10 + k)
    if generic_a:  # a dynamics matrix that keeps the velocity too
        rng = np.random.default_rng(k)
        A = np.eye(4) + 0.2 * rng.normal(size=(4, 4))
        dyn = model.dynamics
        from dbnoil.cpds import ConditionalLinearGaussianCPD

        model = ExpertDBN(
            model.initial,
            model.transition,
            model.emission,
            ConditionalLinearGaussianCPD(A, dyn.B, dyn.inputs, dyn.noise),
            model.observation,
            dt=model.dt,
        )
    x = np.array([0.5, 1.0, -1.0, 2.0])
    x_cov = 0.1 * np.eye(4)
    for s in range(3):
        pred = model.predict(x, s, k, gs_cov=x_cov)
        w, means, covs, mu, cov = _brute_force_k_step(model, x, s, k, x_cov)
        np.testing.assert_allclose(pred.mixture.weights, w, atol=1e-12)
        ok = w > 1e-12
        np.testing.assert_allclose(pred.mixture.means[ok], means[ok], atol=1e-9)
        np.testing.assert_allclose(pred.mixture.covs[ok], covs[ok], atol=1e-9)
        np.testing.assert_allclose(pred.gaussian.mean, mu, atol=1e-9)
        np.testing.assert_allclose(pred.gaussian.cov, cov, atol=1e-9)


def test_prediction_is_vectorized_over_a_batch() -> None:
    model = random_model(4, seed=5)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(6, 4))
    s = rng.integers(0, 4, 6)
    batch = model.predict(x, s, 3)
    for b in range(6):
        single = model.predict(x[b], int(s[b]), 3)
        np.testing.assert_allclose(batch.gaussian.mean[b], single.gaussian.mean)
        np.testing.assert_allclose(batch.mixture.covs[b], single.mixture.covs)


# ------------------------------------------------------------------ (d) discrete filtering
def _brute_force_filter(p0, T, lik):
    """P(S_t | e_{0:t}) and log p(e_{0:T-1}) by enumerating every path."""
    n, M = lik.shape
    post = np.zeros((n, M))
    for t in range(n):
        for path in itertools.product(range(M), repeat=t + 1):
            p = p0[path[0]] * lik[0, path[0]]
            for i in range(1, t + 1):
                p *= T[path[i - 1], path[i]] * lik[i, path[i]]
            post[t, path[-1]] += p
    ll = np.log(post[-1].sum())
    return post / post.sum(1, keepdims=True), ll


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), M=st.integers(1, 3), n=st.integers(1, 5))
def test_forward_matches_brute_force_enumeration(seed, M, n) -> None:
    rng = np.random.default_rng(seed)
    p0 = rng.dirichlet(np.ones(M))
    T = random_stochastic(rng, M)
    loglik = rng.normal(-3, 3, (n, M))
    res = hmm_forward(p0, T, loglik)
    post, ll = _brute_force_filter(p0, T, np.exp(loglik))
    np.testing.assert_allclose(res.posteriors, post, atol=1e-10)
    np.testing.assert_allclose(res.log_likelihood, ll, rtol=1e-10)
    np.testing.assert_allclose(res.step_log_likelihood.sum(), res.log_likelihood)


def test_filter_clusters_matches_pgmpy_on_discrete_evidence() -> None:
    """A discrete-evidence HMM: our forward pass vs pgmpy's exact single-slice queries."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pgmpy.inference import DBNInference

    rng = np.random.default_rng(7)
    model = random_model(3, seed=7)
    E = rng.dirichlet(np.ones(4), size=3)  # P(O = k | S = m)
    infer = DBNInference(model.to_pgmpy(emission=E))
    obs = [2, 0, 3, 3, 1]
    res = hmm_forward(model.initial_probabilities, model.transition_matrix, np.log(E[:, obs].T))
    for t in range(len(obs)):
        ev = {("O", i): f"o{obs[i]}" for i in range(t + 1)}
        theirs = infer.forward_inference([("S", t)], ev)[("S", t)].values
        np.testing.assert_allclose(res.posteriors[t], theirs, atol=1e-8)


def test_forward_log_likelihood_matches_hmmlearn() -> None:
    from hmmlearn.hmm import CategoricalHMM

    rng = np.random.default_rng(11)
    M, K, n = 6, 5, 300
    p0, T, E = rng.dirichlet(np.ones(M)), random_stochastic(rng, M), rng.dirichlet(np.ones(K), M)
    obs = rng.integers(0, K, n)
    hmm = CategoricalHMM(n_components=M, init_params="", params="")
    hmm.startprob_, hmm.transmat_, hmm.emissionprob_ = p0, T, E
    res = hmm_forward(p0, T, np.log(E[:, obs].T))
    np.testing.assert_allclose(res.log_likelihood, hmm.score(obs[:, None]), rtol=1e-10)


def test_filter_clusters_is_stable_at_ten_thousand_steps() -> None:
    model = random_model(5, seed=8)
    gs = model.sample(10_000, seed=3).states[0]
    res = model.filter_clusters(gs)
    assert np.all(np.isfinite(res.posteriors)) and np.isfinite(res.log_likelihood)
    np.testing.assert_allclose(res.posteriors.sum(1), 1.0)
    # reference: the same recursion done entirely in log space
    from dbnoil.inference import log_emissions

    le = log_emissions(model.means, model.covariances, gs)
    logT = np.log(model.transition_matrix)
    la = np.log(model.initial_probabilities) + le[0]
    for t in range(1, len(gs)):
        la = logsumexp(la[:, None] + logT, axis=0) + le[t]
    np.testing.assert_allclose(res.log_likelihood, logsumexp(la), rtol=1e-9)
    np.testing.assert_allclose(res.posteriors[-1], np.exp(la - logsumexp(la)), atol=1e-9)


def test_filter_clusters_recovers_the_sampled_clusters() -> None:
    model = random_model(4, seed=9)
    # make the clusters well separated and sticky
    sticky = 0.9 * np.eye(4) + 0.1 * model.transition_matrix
    model = ExpertDBN.from_parameters(
        model.means * 4, model.covariances, sticky, process_noise=model.dynamics.noise
    )
    smp = model.sample(400, seed=1)
    # evidence: X~ drawn from the cluster Gaussians of the sampled path (the HMM view)
    rng = np.random.default_rng(2)
    S = smp.clusters[0]
    L = np.linalg.cholesky(model.covariances[S])
    gs = model.means[S] + np.einsum("tde,te->td", L, rng.normal(size=(400, 4)))
    res = model.filter_clusters(gs)
    assert (res.map_clusters == S).mean() > 0.95


# ------------------------------------------------------------------ (f) sampling
def test_sampling_follows_the_cpds() -> None:
    model = random_model(3, seed=12)
    smp = model.sample(200, n=200, seed=0)
    S, X, Z = smp.clusters, smp.states, smp.observations
    assert S.shape == (200, 200) and X.shape == (200, 200, 4) and Z.shape == (200, 200, 2)
    counts = np.zeros((3, 3))
    np.add.at(counts, (S[:, :-1].ravel(), S[:, 1:].ravel()), 1)
    emp = counts / counts.sum(1, keepdims=True)
    np.testing.assert_allclose(emp, model.transition_matrix, atol=0.02)
    resid = (Z - X @ model.observation.H.T).reshape(-1, 2)
    np.testing.assert_allclose(np.cov(resid.T), model.observation.R, atol=0.01)
    m = 1
    sel = S[:, 1:] == m
    r = (X[:, 1:] - X[:, :-1] @ model.dynamics.A.T - model.dynamics.offsets[m])[sel]
    np.testing.assert_allclose(np.cov(r.T), model.dynamics.noise[m], atol=0.02)
    same = model.sample(20, n=3, seed=5)
    again = model.sample(20, n=3, seed=5)
    np.testing.assert_array_equal(same.states, again.states)


# ------------------------------------------------------------------ errors
def test_queries_reject_bad_input() -> None:
    model = random_model(3)
    with pytest.raises(DataFormatError):
        model.activated_cluster(np.zeros(3))
    with pytest.raises(DataFormatError):
        model.activated_cluster([np.nan, 0, 0, 0])
    with pytest.raises(DataFormatError):
        model.next_cluster_distribution(5)
    with pytest.raises(DataFormatError):
        model.next_cluster_distribution(np.array([0.5, 0.2, 0.2]))
    with pytest.raises(ModelError):
        model.predict(np.zeros(4), 0, k=0)
    with pytest.raises(DataFormatError):
        model.filter_clusters(np.zeros((5, 3)))
