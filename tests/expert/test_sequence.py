"""Sequence queries (dbnoil.expert.sequence) against hmmlearn and brute-force enumeration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

import dbnoil
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert import sequence


def random_model(M: int = 3, d: int = 2, seed: int = 0, generic_a: bool = True) -> dbnoil.ExpertDBN:
    rng = np.random.default_rng(seed)
    D = 2 * d
    means = rng.normal(0, 2, (M, D))
    G = rng.normal(0, 0.5, (M, D, D))
    covs = G @ np.swapaxes(G, 1, 2) + 0.5 * np.eye(D)
    T = rng.dirichlet(np.ones(M), size=M)
    Gq = rng.normal(0, 0.3, (M, D, D))
    Q = Gq @ np.swapaxes(Gq, 1, 2) + 0.2 * np.eye(D)
    return dbnoil.ExpertDBN.from_parameters(
        means,
        covs,
        T,
        initial_probabilities=rng.dirichlet(np.ones(M)),
        process_noise=Q,
        A=np.eye(D) + 0.1 * rng.normal(size=(D, D)) if generic_a else None,
    )


def hmm_sample(model, n: int, seed: int) -> np.ndarray:
    """X~ drawn from the cluster Gaussians along a sampled cluster path (the HMM view)."""
    S = model.sample(n, seed=seed).clusters[0]
    L = np.linalg.cholesky(model.covariances[S])
    eps = np.random.default_rng(seed).normal(size=(n, model.means.shape[1]))
    return model.means[S] + np.einsum("tde,te->td", L, eps)


def sample_for(model, kind: str, n: int, seed: int) -> np.ndarray:
    return hmm_sample(model, n, seed) if kind == "hmm" else model.sample(n, seed=seed).states[0]


def gaussian_hmm(model):
    from hmmlearn.hmm import GaussianHMM

    h = GaussianHMM(model.n_clusters, covariance_type="full", init_params="", params="")
    h.startprob_ = model.initial_probabilities
    h.transmat_ = model.transition_matrix
    h.means_ = model.means
    h.covars_ = model.covariances
    return h


def brute_force(model, gs, kind):
    """Enumerate every cluster path: joint p(path, X~) under the HMM view or the DBN."""
    M, n = model.n_clusters, len(gs)
    p0, T = model.initial_probabilities, model.transition_matrix
    A, off, Q = model.dynamics.A, model.dynamics.offsets, model.dynamics.noise
    em0 = np.array(
        [multivariate_normal(model.means[m], model.covariances[m]).pdf(gs) for m in range(M)]
    )
    em0 = em0.reshape(M, n)
    if kind == "switching":
        emt = np.ones((M, n))
        for t in range(1, n):
            for m in range(M):
                emt[m, t] = multivariate_normal(A @ gs[t - 1] + off[m], Q[m]).pdf(gs[t])
        em = np.concatenate([em0[:, :1], emt[:, 1:]], axis=1)
    else:
        em = em0
    joint = {}
    for path in itertools.product(range(M), repeat=n):
        p = p0[path[0]] * em[path[0], 0]
        for t in range(1, n):
            p *= T[path[t - 1], path[t]] * em[path[t], t]
        joint[path] = p
    total = sum(joint.values())
    smoothed = np.zeros((n, M))
    filtered = np.zeros((n, M))
    for path, p in joint.items():
        for t in range(n):
            smoothed[t, path[t]] += p
    for t in range(n):  # filtered: the prefix paths up to t
        for prefix in itertools.product(range(M), repeat=t + 1):
            q = p0[prefix[0]] * em[prefix[0], 0]
            for s in range(1, t + 1):
                q *= T[prefix[s - 1], prefix[s]] * em[prefix[s], s]
            filtered[t, prefix[-1]] += q
    best = max(joint, key=joint.get)
    return {
        "loglik": np.log(total),
        "smoothed": smoothed / total,
        "filtered": filtered / filtered.sum(1, keepdims=True),
        "path": np.array(best),
        "logp": np.log(joint[best]),
    }


# ------------------------------------------------------------------ against hmmlearn
def test_hmm_queries_match_hmmlearn_gaussian_hmm() -> None:
    model = random_model(5, seed=1)
    h = gaussian_hmm(model)
    gs = hmm_sample(model, 120, seed=2)
    sm = model.smooth_clusters(gs)
    np.testing.assert_allclose(sm.log_likelihood, h.score(gs), rtol=1e-10)
    np.testing.assert_allclose(sm.posteriors, h.predict_proba(gs), atol=1e-9)
    np.testing.assert_allclose(sm.posteriors.sum(1), 1.0)
    np.testing.assert_allclose(model.log_likelihood(gs), h.score(gs), rtol=1e-10)
    vit = model.most_likely_clusters(gs)
    logp, path = h.decode(gs, algorithm="viterbi")
    np.testing.assert_array_equal(vit.path, path)
    np.testing.assert_allclose(vit.log_probability, logp, rtol=1e-10)
    # the filtered half of the smoother is filter_clusters
    np.testing.assert_allclose(sm.filtered, model.filter_clusters(gs).posteriors, atol=1e-12)


def test_smoother_and_viterbi_are_stable_at_ten_thousand_steps() -> None:
    model = random_model(4, seed=3, generic_a=False)
    h = gaussian_hmm(model)
    gs = hmm_sample(model, 10_000, seed=4)
    sm = model.smooth_clusters(gs)
    assert np.all(np.isfinite(sm.posteriors))
    np.testing.assert_allclose(sm.log_likelihood, h.score(gs), rtol=1e-9)
    logp, path = h.decode(gs)
    vit = model.most_likely_clusters(gs)
    np.testing.assert_allclose(vit.log_probability, logp, rtol=1e-9)
    assert (vit.path == path).mean() == 1.0


# ------------------------------------------------------------------ against brute force
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), M=st.integers(1, 3), n=st.integers(1, 4))
@pytest.mark.parametrize("kind", ["hmm", "switching"])
def test_every_query_matches_enumeration_of_the_unrolled_model(kind, seed, M, n) -> None:
    model = random_model(M, seed=seed)
    gs = sample_for(model, kind, n, seed + 1)
    ref = brute_force(model, gs, kind)
    sm = model.smooth_clusters(gs, view=kind)
    np.testing.assert_allclose(sm.log_likelihood, ref["loglik"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(sm.posteriors, ref["smoothed"], atol=1e-9)
    np.testing.assert_allclose(sm.filtered, ref["filtered"], atol=1e-9)
    np.testing.assert_allclose(sm.step_log_likelihood.sum(), sm.log_likelihood)
    f = model.filter_clusters(gs, view=kind)
    np.testing.assert_allclose(f.posteriors, ref["filtered"], atol=1e-9)
    np.testing.assert_allclose(model.log_likelihood(gs, view=kind), ref["loglik"], rtol=1e-9)
    vit = model.most_likely_clusters(gs, view=kind)
    np.testing.assert_allclose(vit.log_probability, ref["logp"], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(vit.path, ref["path"])


def test_switching_likelihood_is_the_dbn_density_of_a_sampled_path() -> None:
    """With a deterministic chain the switching likelihood is the product of the CLG CPDs."""
    model = random_model(3, seed=5)
    T = np.roll(np.eye(3), 1, axis=1)  # 0 -> 1 -> 2 -> 0, no uncertainty about S
    det = dbnoil.ExpertDBN.from_parameters(
        model.means,
        model.covariances,
        T,
        initial_probabilities=[1.0, 0.0, 0.0],
        A=model.dynamics.A,
        process_noise=model.dynamics.noise,
    )
    smp = det.sample(7, seed=1, start_cluster=0)
    gs, S = smp.states[0], smp.clusters[0]
    ref = multivariate_normal(det.means[0], det.covariances[0]).logpdf(gs[0])
    for t in range(1, 7):
        mean = det.dynamics.A @ gs[t - 1] + det.dynamics.offsets[S[t]]
        ref += multivariate_normal(mean, det.dynamics.noise[S[t]]).logpdf(gs[t])
    np.testing.assert_allclose(det.log_likelihood(gs, view="switching"), ref, rtol=1e-12)
    # the sampler follows the DBN, so the switching view explains its samples far better
    assert det.log_likelihood(gs, view="switching") > det.log_likelihood(gs, view="hmm")


def test_one_step_sequences_are_the_same_under_both_models() -> None:
    model = random_model(4, seed=6)
    x = model.sample(1, seed=0).states[0]
    assert model.log_likelihood(x, view="switching") == pytest.approx(model.log_likelihood(x))


# ------------------------------------------------------------------ batches
@pytest.mark.parametrize("kind", ["hmm", "switching"])
def test_a_list_returns_the_results_of_separate_calls(kind) -> None:
    model = random_model(4, seed=7)
    seqs = [sample_for(model, kind, n, n) for n in (1, 9, 3, 25, 9)]
    for query in ("smooth_clusters", "most_likely_clusters", "filter_clusters", "log_likelihood"):
        batch = getattr(model, query)(seqs, view=kind, initial="prior")
        assert isinstance(batch, list) and len(batch) == len(seqs)
        for got, x in zip(batch, seqs, strict=True):
            one = getattr(model, query)(x, view=kind, initial="prior")
            if query == "log_likelihood":
                np.testing.assert_allclose(got, one, rtol=1e-12)
            elif query == "most_likely_clusters":
                np.testing.assert_array_equal(got.path, one.path)
                np.testing.assert_allclose(got.log_probability, one.log_probability, rtol=1e-12)
            else:
                np.testing.assert_allclose(got.posteriors, one.posteriors, atol=1e-12)
                np.testing.assert_allclose(got.log_likelihood, one.log_likelihood, rtol=1e-12)


def test_many_sequences_are_cut_into_batches(monkeypatch) -> None:
    model = random_model(3, seed=8)
    seqs = [hmm_sample(model, n, n) for n in range(1, 30)]
    whole = model.smooth_clusters(seqs)
    monkeypatch.setattr(sequence, "_BATCH_ELEMENTS", 64)  # one or two sequences per batch
    cut = model.smooth_clusters(seqs)
    for a, b in zip(whole, cut, strict=True):
        np.testing.assert_allclose(a.posteriors, b.posteriors, atol=1e-12)


def test_pure_functions_on_log_likelihoods() -> None:
    rng = np.random.default_rng(0)
    p0, T = rng.dirichlet(np.ones(3)), rng.dirichlet(np.ones(3), size=3)
    L = rng.normal(-2, 2, (6, 3))
    sm = sequence.hmm_smoother(p0, T, L)
    from dbnoil.expert.inference import hmm_forward

    fw = hmm_forward(p0, T, L)
    np.testing.assert_allclose(sm.filtered, fw.posteriors, atol=1e-13)
    np.testing.assert_allclose(sm.log_likelihood, fw.log_likelihood, rtol=1e-13)
    np.testing.assert_array_equal(sm.map_clusters, sm.posteriors.argmax(1))
    vit = sequence.hmm_viterbi(p0, T, L)
    best = max(
        itertools.product(range(3), repeat=6),
        key=lambda s: (
            np.log(p0[s[0]])
            + L[0, s[0]]
            + sum(np.log(T[s[t - 1], s[t]]) + L[t, s[t]] for t in range(1, 6))
        ),
    )
    np.testing.assert_array_equal(vit.path, best)


# ------------------------------------------------------------------ bad input
def test_sequence_queries_reject_bad_input() -> None:
    model = random_model(3)
    with pytest.raises(DataFormatError, match="empty"):
        model.smooth_clusters([])
    with pytest.raises(DataFormatError, match=r"\[1\]"):
        model.smooth_clusters([np.zeros((3, 4)), np.zeros((3, 3))])
    with pytest.raises(DataFormatError, match="NaN"):
        model.most_likely_clusters(np.full((3, 4), np.nan))
    with pytest.raises(DataFormatError):
        model.log_likelihood(np.zeros((0, 4)))
    with pytest.raises(ConfigError, match="view"):
        model.log_likelihood(np.zeros((3, 4)), view="dbn")
    with pytest.raises(ConfigError, match="backend"):
        model.smooth_clusters(np.zeros((3, 4)), backend="jax")
    with pytest.raises(DataFormatError, match="impossible"):
        model.smooth_clusters(np.full((2, 4), 1e200))  # every density underflows


def test_k_step_prediction_in_blocks_equals_one_block(monkeypatch) -> None:
    """predict(k > 1) runs in blocks of states; the blocks do not change the answer."""
    from dbnoil.expert import inference

    model = random_model(4, seed=9)
    rng = np.random.default_rng(0)
    x, s = rng.normal(size=(37, 4)), rng.integers(0, 4, 37)
    whole = model.predict(x, s, 4, gs_cov=0.1 * np.eye(4))
    monkeypatch.setattr(inference, "_PREDICT_BLOCK", 4 * 16 * 5)  # 5 states per block
    blocks = model.predict(x, s, 4, gs_cov=0.1 * np.eye(4))
    np.testing.assert_allclose(blocks.mixture.covs, whole.mixture.covs, atol=1e-12)
    np.testing.assert_allclose(blocks.gaussian.mean, whole.gaussian.mean, atol=1e-12)
    np.testing.assert_array_equal(blocks.mixture.covs, np.swapaxes(blocks.mixture.covs, -1, -2))
