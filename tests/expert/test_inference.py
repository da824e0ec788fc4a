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

from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.inference import (
    hmm_forward,
    initial_distribution,
    most_likely_next_cluster,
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
    infer = DBNInference(model.to_pgmpy(initial="start"))
    for s in range(4):
        for k in (1, 2, 4):
            ours = model.next_cluster_distribution(s, k)
            theirs = infer.forward_inference([("S", k)], {("S", 0): s})[("S", k)].values
            np.testing.assert_allclose(ours, theirs, atol=1e-10)
            assert most_likely_next_cluster(model.transition_matrix, s, k) == int(
                np.argmax(theirs)
            )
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
    # blocks g_s (position) and g_a (velocity) for eqs. (4) and (6)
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
        from dbnoil.expert.cpds import ConditionalLinearGaussianCPD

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
    infer = DBNInference(model.to_pgmpy(initial="start", emission=E))
    obs = [2, 0, 3, 3, 1]
    res = hmm_forward(model.initial_probabilities, model.transition_matrix, np.log(E[:, obs].T))
    for t in range(len(obs)):
        ev = {("O", i): obs[i] for i in range(t + 1)}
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
    from dbnoil.expert.inference import cluster_logpdf

    le = cluster_logpdf(model.means, model.covariances, gs)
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
    with pytest.raises(ConfigError):
        model.predict(np.zeros(4), 0, k=0)
    with pytest.raises(DataFormatError):
        model.filter_clusters(np.zeros((5, 3)))


# ------------------------------------------------------------------ errors: every bad input
# is a dbnoil error, never a raw numpy ValueError/TypeError/IndexError
BAD_POINTS = [
    "abc",
    b"abc",
    None,
    {},
    [[1.0, 2.0, 3.0, 4.0], [1.0, 2.0]],  # ragged
    np.array([1.0, 2.0, None, 4.0], dtype=object),
    np.array([1.0, 2.0, 3.0, 4.0j]),  # complex: np.asarray(x, float) would drop 4j
    [True, False, True, False],
    np.zeros((2, 2, 4)),
    np.zeros(3),
    np.float64(1.0),
    [np.inf, 0.0, 0.0, 0.0],
]


@pytest.mark.parametrize("x", BAD_POINTS, ids=repr)
@pytest.mark.parametrize("query", ["activated_cluster", "cluster_posterior"])
def test_point_queries_reject_bad_points(query, x) -> None:
    model = random_model(3)
    with pytest.raises(DataFormatError):
        getattr(model, query)(x)


@pytest.mark.parametrize("k", [1.5, -3, -1, True, "2", None, np.float64(2.0)], ids=repr)
@pytest.mark.parametrize("query", ["next_cluster_distribution", "most_likely_next_cluster"])
def test_next_cluster_rejects_bad_k(query, k) -> None:
    from dbnoil.expert import inference

    model = random_model(3)
    with pytest.raises(ConfigError, match="k must be an integer"):
        getattr(inference, query)(model.transition_matrix, 0, k)
    if query == "next_cluster_distribution":
        with pytest.raises(ConfigError, match="k must be an integer"):
            model.next_cluster_distribution(0, k)


@pytest.mark.parametrize(
    "s",
    [
        "a",
        True,
        1.5,
        -1,
        3,
        np.zeros((2, 2), dtype=int),
        np.ones(3) / 3 + 0j,
        [0.5, 0.5],
        [np.nan, 0.5, 0.5],
        [[0, 1], [2]],
    ],
    ids=repr,
)
def test_next_cluster_rejects_bad_clusters(s) -> None:
    model = random_model(3)
    with pytest.raises(DataFormatError):
        model.next_cluster_distribution(s)


def test_huge_k_is_fast_and_equals_the_matrix_power() -> None:
    import time

    model = random_model(6, seed=13)
    T = model.transition_matrix
    t0 = time.perf_counter()
    p = model.next_cluster_distribution(np.arange(6), 10**8)
    best = most_likely_next_cluster(T, 2, 10**8)
    far = model.next_cluster_distribution(model.initial_probabilities, 10**30)
    assert time.perf_counter() - t0 < 1.0
    np.testing.assert_allclose(p, np.linalg.matrix_power(T, 10**8), rtol=1e-6, atol=1e-12)
    assert best == int(np.argmax(np.linalg.matrix_power(T, 10**8)[2]))
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-12)  # no drift
    np.testing.assert_allclose(far, initial_distribution("stationary", model.params), atol=1e-10)
    for k in (0, 1, 2, 7, 64, 1000):
        np.testing.assert_allclose(
            model.next_cluster_distribution(1, k), np.linalg.matrix_power(T, k)[1], atol=1e-12
        )
    np.testing.assert_allclose(model.next_cluster_distribution(1, np.int64(3)), (T @ T @ T)[1])
    from dbnoil.expert.inference import k_step_transition

    np.testing.assert_allclose(k_step_transition(T, 10**8), p, atol=1e-15)
    np.testing.assert_array_equal(k_step_transition(T, 0), np.eye(6))
    for bad in (-1, 2.0, True):
        with pytest.raises(ConfigError):
            k_step_transition(T, bad)


@pytest.mark.parametrize(
    ("x_cov", "match"),
    [
        (np.eye(3), "x_cov must be"),
        (np.stack([np.eye(4)] * 3), "x_cov must be"),  # 3 covariances for one state
        (np.full((4, 4), np.nan), "NaN"),
        (np.diag([1.0, 1, 1, np.inf]), "NaN or infinite"),
        (-np.eye(4), "positive semi-definite"),
        (np.diag([1.0, 1.0, 1.0, -1e-3]), "positive semi-definite"),
        (np.triu(np.ones((4, 4))), "not symmetric"),
        ("abc", "real numbers"),
        (np.eye(4) * 1j, "real numbers"),
    ],
    ids=repr,
)
def test_prediction_validates_x_cov(x_cov, match) -> None:
    model = random_model(3)
    with pytest.raises(DataFormatError, match=match):
        model.predict(np.zeros(4), 0, 2, gs_cov=x_cov)


def test_prediction_accepts_valid_x_cov() -> None:
    model = random_model(3)
    x = np.array([0.5, 1.0, -1.0, 2.0])
    zero = model.predict(x, 1, 2, gs_cov=np.zeros((4, 4)))  # singular but PSD: no uncertainty
    none = model.predict(x, 1, 2)
    np.testing.assert_allclose(zero.gaussian.cov, none.gaussian.cov, atol=1e-12)
    covs = np.stack([0.1 * np.eye(4), 0.2 * np.eye(4)])
    batch = model.predict(np.stack([x, x]), np.array([1, 1]), 2, gs_cov=covs)
    for b in range(2):
        single = model.predict(x, 1, 2, gs_cov=covs[b])
        np.testing.assert_allclose(batch.gaussian.cov[b], single.gaussian.cov)
    with pytest.raises(DataFormatError, match="x_cov"):
        model.predict(np.stack([x, x]), np.array([1, 1]), 2, gs_cov=np.stack([np.eye(4)] * 3))


@pytest.mark.parametrize(
    "kwargs",
    [{"k": 0}, {"k": 1.0}, {"k": True}, {"k": -2}],
    ids=repr,
)
def test_prediction_rejects_bad_k(kwargs) -> None:
    with pytest.raises(ConfigError):
        random_model(3).predict(np.zeros(4), 0, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"n": -1}, ConfigError),
        ({"n": 0}, ConfigError),
        ({"n": 2.0}, ConfigError),
        ({"n": True}, ConfigError),
        ({"n_steps": 0}, ConfigError),
        ({"n_steps": 2.5}, ConfigError),
        ({"n": 2, "start_state": np.zeros(3)}, DataFormatError),
        ({"n": 2, "start_state": np.zeros((3, 4))}, DataFormatError),
        ({"start_state": [np.nan, 0, 0, 0]}, DataFormatError),
        ({"start_state": "abc"}, DataFormatError),
        ({"start_cluster": 3}, DataFormatError),
        ({"start_cluster": -1}, DataFormatError),
        ({"start_cluster": 1.0}, DataFormatError),
        ({"start_cluster": True}, DataFormatError),
        ({"n": 3, "start_cluster": [0, 1]}, DataFormatError),
        ({"seed": "x"}, ConfigError),
    ],
    ids=repr,
)
def test_sampling_rejects_bad_arguments(kwargs, error) -> None:
    kwargs = {"n_steps": 5, **kwargs}
    n_steps = kwargs.pop("n_steps")
    with pytest.raises(error):
        random_model(3).sample(n_steps, **kwargs)


def test_sampling_with_start_state_and_clusters() -> None:
    model = random_model(3)
    smp = model.sample(4, n=3, start_cluster=[0, 1, 2], start_state=np.ones((3, 4)), seed=0)
    np.testing.assert_array_equal(smp.clusters[:, 0], [0, 1, 2])
    np.testing.assert_array_equal(smp.states[:, 0], np.ones((3, 4)))


# ------------------------------------------------------------------ far from every cluster
def test_cluster_posterior_is_finite_far_from_every_cluster() -> None:
    from dbnoil.expert.gaussian import mahalanobis

    model = random_model(4, seed=1)
    for scale in (1e10, 1e100, 1e200, 1e300):
        x = np.array([scale, 0.0, 0.0, 0.0])
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            post = model.cluster_posterior(x)
            act = model.activated_cluster(x)
        assert np.all(np.isfinite(post)) and post.sum() == pytest.approx(1.0)
        # all the mass on the cluster with the smallest Mahalanobis distance
        d = mahalanobis(x, model.means, model.covariances)
        assert int(np.argmax(post)) == int(np.argmin(d)) and post.max() == pytest.approx(1.0)
        # ||x - m||^2 = s^2 - 2 s m_0 + ||m||^2: the largest first coordinate wins
        assert act == int(np.argmax(model.means[:, 0]))
    # the log-space computation agrees with the direct one where both work
    x = np.random.default_rng(0).normal(0, 5, (5, 4))
    le = np.stack(
        [multivariate_normal(model.means[m], model.covariances[m]).logpdf(x) for m in range(4)],
        axis=1,
    )
    ref = np.exp(le - logsumexp(le + np.log(model.cluster_prior), axis=1, keepdims=True))
    np.testing.assert_allclose(model.cluster_posterior(x), ref * model.cluster_prior, rtol=1e-9)


def test_cluster_posterior_raises_when_the_distances_overflow() -> None:
    means = np.array([[0.0, 0, 0, 0], [1.0, 0, 0, 0]])
    model = ExpertDBN.from_parameters(means, np.stack([1e-6 * np.eye(4)] * 2), np.eye(2))
    with pytest.raises(DataFormatError, match="too far from every cluster"):
        model.cluster_posterior([1e307, -1e307, 1e307, 0.0])


def test_cluster_posterior_respects_zero_prior_far_away() -> None:
    means = np.array([[0.0, 0, 0, 0], [1.0, 0, 0, 0]])
    covs = np.stack([np.eye(4)] * 2)
    model = ExpertDBN.from_parameters(means, covs, np.eye(2), cluster_prior=[0.0, 1.0])
    np.testing.assert_array_equal(model.cluster_posterior([-1e200, 0, 0, 0]), [0.0, 1.0])


def test_cli_query_far_away_state_prints_no_nan(tmp_path) -> None:
    import json
    import subprocess
    import sys
    from pathlib import Path

    path = tmp_path / "m.npz"
    random_model(4, seed=2).save(path)
    root = Path(__file__).resolve().parents[2]

    def flags(state: str) -> list[str]:
        return [f"--state={state}", "--json"]

    for state in ("1e200,0,0,0", "0,-1e300,0,1e300"):
        out = subprocess.run(
            [sys.executable, "-W", "error", "-m", "dbnoil", "query", str(path), *flags(state)],
            capture_output=True,
            text=True,
            cwd=root,
            check=True,
        )
        assert "nan" not in out.stdout.lower() and "Warning" not in out.stderr
        res = json.loads(out.stdout)
        assert sum(p for _, p in res[0]["posterior_top"]) == pytest.approx(1.0)


# ------------------------------------------------------------------ initial distributions
def _default_expert() -> ExpertDBN:
    from pathlib import Path

    return ExpertDBN.load(Path(__file__).resolve().parents[2] / "models" / "expert_default.npz")


def test_initial_prior_gets_mid_trajectory_windows_right() -> None:
    """P(S_0) only holds the demonstrations' first clusters; a window cut from the middle
    of a trajectory needs the cluster prior (the reviewer's 29 of 50 wrong)."""
    expert = _default_expert()
    tr = expert.training
    off = np.concatenate([[0], np.cumsum(tr.lengths)])
    rng = np.random.default_rng(0)
    hits = dict.fromkeys(("start", "prior", "stationary", "uniform"), 0)
    n = 50
    for i in rng.choice(len(tr.lengths), n, replace=False):
        start = int(off[i] + rng.integers(3, tr.lengths[i] - 8))
        window = tr.generalized_states[start : start + 8]
        for initial in hits:
            res = expert.filter_clusters(window, initial=initial)
            hits[initial] += int(res.map_clusters[0] == tr.labels[start])
    assert hits["prior"] >= 0.9 * n, hits
    assert hits["prior"] >= hits["start"] + 20, hits
    assert hits["start"] <= 0.5 * n, hits  # the bug: P(S_0) rules the true cluster out


def test_initial_choices_resolve_to_the_documented_distributions() -> None:
    model = random_model(4, seed=6)
    gs = model.sample(6, seed=1).states[0]
    M = model.n_clusters
    p = model.params
    np.testing.assert_array_equal(initial_distribution("start", p), model.initial_probabilities)
    np.testing.assert_array_equal(initial_distribution("prior", p), model.cluster_prior)
    np.testing.assert_array_equal(initial_distribution("uniform", p), np.full(M, 1 / M))
    pi = initial_distribution("stationary", model.params)
    np.testing.assert_allclose(pi @ model.transition_matrix, pi, atol=1e-14)
    default = model.filter_clusters(gs)
    same = model.filter_clusters(gs, initial="start")
    with pytest.warns(DeprecationWarning, match="initial='start'"):
        old = model.filter_clusters(gs, initial="model")  # the former name, for one release
    explicit = model.filter_clusters(gs, initial=model.initial_probabilities.copy())
    np.testing.assert_array_equal(default.posteriors, same.posteriors)
    np.testing.assert_array_equal(default.posteriors, old.posteriors)
    np.testing.assert_allclose(default.posteriors, explicit.posteriors, rtol=1e-12)
    from dbnoil.expert import sequence
    from dbnoil.expert.inference import filter_clusters

    with pytest.warns(DeprecationWarning, match="sequence.filter_clusters"):
        pure = filter_clusters(
            "prior",
            model.transition_matrix,
            model.means,
            model.covariances,
            gs,
            cluster_prior=model.cluster_prior,
        )
    one = sequence.filter_clusters(model.params, gs, initial="prior")
    np.testing.assert_array_equal(pure.posteriors, one.posteriors)
    np.testing.assert_array_equal(
        pure.posteriors, model.filter_clusters(gs, initial="prior").posteriors
    )
    with pytest.warns(DeprecationWarning), pytest.raises(ConfigError, match="P\\(S_0\\)"):
        filter_clusters("start", model.transition_matrix, model.means, model.covariances, gs)
    with pytest.warns(DeprecationWarning), pytest.raises(ConfigError, match="cluster prior"):
        filter_clusters("prior", model.transition_matrix, model.means, model.covariances, gs)
    with pytest.warns(DeprecationWarning, match="start="):
        np.testing.assert_array_equal(
            initial_distribution("start", model=p.initial), initial_distribution("start", p)
        )


@pytest.mark.parametrize(
    "initial",
    [
        "posterior",
        "",
        None,
        True,
        3,
        b"prior",
        [0.5, 0.5],
        [0.25, 0.25, 0.25, 0.5],
        [0.5, 0.75, -0.25, 0.0],
        [np.nan, 0.5, 0.25, 0.25],
        np.full(4, 0.25) + 0j,
        [[0.25] * 4],
    ],
    ids=repr,
)
def test_explicit_initial_distributions_are_validated(initial) -> None:
    model = random_model(4, seed=6)
    with pytest.raises(ConfigError, match="initial"):
        model.filter_clusters(np.zeros((3, 4)), initial=initial)


def _cesaro_limit(T: np.ndarray) -> np.ndarray:
    """lim u L^n for the lazy chain L = (I + T) / 2 from the uniform u, by squaring."""
    L = 0.5 * (np.eye(len(T)) + T)
    for _ in range(200):
        L = L @ L
        L /= L.sum(axis=1, keepdims=True)
    return np.full(len(T), 1 / len(T)) @ L


@pytest.mark.parametrize(
    "T",
    [
        [[0.0, 1.0], [1.0, 0.0]],  # periodic
        [[0.5, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],  # two absorbing, one transient
        np.eye(3),  # every cluster absorbing
        [[0.2, 0.8, 0.0, 0.0], [0.6, 0.4, 0.0, 0.0], [0.1, 0.0, 0.4, 0.5], [0, 0, 0.3, 0.7]],
        [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]],  # a 3-cycle
    ],
)
def test_stationary_distribution_of_structured_chains(T) -> None:
    from dbnoil.expert.inference import stationary_distribution

    T = np.asarray(T, dtype=float)
    pi = stationary_distribution(T)
    assert np.all(pi >= 0) and pi.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(pi @ T, pi, atol=1e-12)
    np.testing.assert_allclose(pi, _cesaro_limit(T), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), M=st.integers(1, 12), sparsity=st.floats(0.0, 0.8))
def test_stationary_distribution_is_stationary(seed, M, sparsity) -> None:
    from dbnoil.expert.inference import stationary_distribution

    rng = np.random.default_rng(seed)
    T = rng.dirichlet(np.ones(M), size=M)
    T[rng.random((M, M)) < sparsity] = 0.0
    empty = T.sum(1) == 0
    T[empty, empty] = 1.0
    T /= T.sum(1, keepdims=True)
    pi = stationary_distribution(T)
    assert np.all(pi >= 0) and pi.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(pi @ T, pi, atol=1e-10)
    np.testing.assert_allclose(pi, _cesaro_limit(T), atol=1e-7)


def test_stationary_distribution_of_the_default_expert() -> None:
    expert = _default_expert()
    pi = initial_distribution("stationary", expert.params)
    np.testing.assert_allclose(pi @ expert.transition_matrix, pi, atol=1e-14)
    np.testing.assert_allclose(pi, expert.next_cluster_distribution(0, 10**9), atol=1e-10)


def test_stationary_distribution_rejects_non_stochastic_matrices() -> None:
    from dbnoil.expert.inference import stationary_distribution

    for bad in ([[0.5, 0.6], [0.5, 0.5]], [[1.5, -0.5], [0.0, 1.0]], np.zeros((2, 3)), "x"):
        with pytest.raises(ModelError):
            stationary_distribution(bad)


def test_filter_clusters_docstring_describes_the_hmm_view() -> None:
    doc = " ".join(ExpertDBN.filter_clusters.__doc__.split())
    assert "not of the full DBN" in doc and "every" in doc


def test_each_public_name_has_one_meaning() -> None:
    """filter_clusters and log_emissions are public in sequence only (params, gs); the
    inference names of the arrays' versions are deprecated (cluster_logpdf is the
    per-point density)."""
    from dbnoil.expert import inference, sequence

    for name in ("filter_clusters", "log_emissions"):
        assert name in sequence.__all__ and name not in inference.__all__
    model = random_model(3, seed=2)
    x = model.sample(5, seed=0).states[0]
    with pytest.warns(DeprecationWarning, match="cluster_logpdf"):
        old = inference.log_emissions(model.means, model.covariances, x)
    np.testing.assert_array_equal(old, inference.cluster_logpdf(model.means, model.covariances, x))
    np.testing.assert_array_equal(old, sequence.log_emissions(model.params, x))
