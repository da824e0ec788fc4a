"""EM refinement (dbnoil.expert.em) against hmmlearn's Baum-Welch, and its guarantees."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st

import dbnoil
from dbnoil.errors import ConfigError, ModelError
from dbnoil.expert.fitting import refine


def random_model(M: int = 3, seed: int = 0, generic_a: bool = False) -> dbnoil.ExpertDBN:
    rng = np.random.default_rng(seed)
    D = 4
    means = rng.normal(0, 3, (M, D))
    G = rng.normal(0, 0.5, (M, D, D))
    covs = G @ np.swapaxes(G, 1, 2) + 0.5 * np.eye(D)
    T = rng.dirichlet(np.ones(M) * 2, size=M)
    Gq = rng.normal(0, 0.3, (M, D, D))
    Q = Gq @ np.swapaxes(Gq, 1, 2) + 0.2 * np.eye(D)
    A = 0.9 * np.eye(D) + 0.05 * rng.normal(size=(D, D)) if generic_a else None
    return dbnoil.ExpertDBN.from_parameters(
        means, covs, T, initial_probabilities=rng.dirichlet(np.ones(M) * 2), process_noise=Q, A=A
    )


def hmm_sequences(model, lengths, seed):
    rng = np.random.default_rng(seed)
    out = []
    for i, n in enumerate(lengths):
        S = model.sample(n, seed=seed + i).clusters[0]
        L = np.linalg.cholesky(model.covariances[S])
        out.append(model.means[S] + np.einsum("tde,te->td", L, rng.normal(size=(n, 4))))
    return out


def perturbed(model, seed):
    """A start away from the generating parameters (EM has something to do)."""
    rng = np.random.default_rng(seed)
    M = model.n_clusters
    return dbnoil.ExpertDBN.from_parameters(
        model.means + rng.normal(0, 0.7, model.means.shape),
        model.covariances * 1.5,
        rng.dirichlet(np.ones(M) * 3, size=M),
        initial_probabilities=rng.dirichlet(np.ones(M) * 3),
        A=model.dynamics.A,
        process_noise=model.dynamics.noise * 2.0,
    )


def test_plain_em_agrees_with_hmmlearn_baum_welch_from_the_same_start() -> None:
    from hmmlearn.hmm import GaussianHMM

    truth = random_model(3, seed=1)
    seqs = hmm_sequences(truth, [40, 25, 60, 33], seed=2)
    start = perturbed(truth, seed=3)
    n_iter = 6
    ours = refine(start, seqs, iterations=n_iter, regularization="none", validation=None, tol=None)
    h = GaussianHMM(
        3,
        covariance_type="full",
        init_params="",
        params="stmc",
        n_iter=n_iter,
        tol=-np.inf,
        covars_prior=0.0,
        covars_weight=1.0,
    )
    h.startprob_ = start.initial_probabilities.copy()
    h.transmat_ = start.transition_matrix.copy()
    h.means_ = start.means.copy()
    h.covars_ = start.covariances.copy()
    h.fit(np.concatenate(seqs), [len(s) for s in seqs])
    np.testing.assert_allclose(ours.log_likelihood[:n_iter], list(h.monitor_.history), rtol=1e-9)
    new = ours.expert
    np.testing.assert_allclose(new.initial_probabilities, h.startprob_, atol=1e-9)
    np.testing.assert_allclose(new.transition_matrix, h.transmat_, atol=1e-9)
    np.testing.assert_allclose(new.means, h.means_, atol=1e-8)
    np.testing.assert_allclose(new.covariances, h.covars_, atol=1e-8)
    assert ours.log_likelihood[-1] == pytest.approx(
        h.score(np.concatenate(seqs), [len(s) for s in seqs])
    )


@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 1000))
@pytest.mark.parametrize("kind", ["hmm", "switching"])
def test_plain_em_never_decreases_the_likelihood(kind, seed) -> None:
    truth = random_model(3, seed=seed, generic_a=True)
    if kind == "hmm":
        seqs = hmm_sequences(truth, [30, 20, 45], seed=seed)
    else:
        seqs = [truth.sample(n, seed=seed + n).states[0] for n in (30, 20, 45)]
    start = perturbed(truth, seed=seed + 1)
    try:
        res = refine(
            start, seqs, iterations=8, view=kind, regularization="none", validation=None, tol=None
        )
    except ModelError as exc:
        # plain EM may collapse a cluster onto too few steps (seed 434 of the switching
        # model does): a documented, named error, not a decrease of the likelihood
        assert "singular" in str(exc)
        reject()
    ll = res.log_likelihood
    assert len(ll) == 9 and res.stopped == "iterations"
    assert np.all(np.diff(ll) >= -1e-8 * np.abs(ll[:-1])), ll
    assert ll[-1] > ll[0]
    # the reported likelihood is the refined model's
    assert sum(res.expert.log_likelihood(seqs, view=kind)) == pytest.approx(ll[-1], rel=1e-10)


def test_switching_em_moves_only_the_discrete_layer_and_the_clg() -> None:
    truth = random_model(3, seed=4, generic_a=True)
    seqs = [truth.sample(n, seed=n).states[0] for n in (40, 30)]
    start = perturbed(truth, seed=5)
    new = refine(start, seqs, iterations=3, view="switching", validation=None).expert
    np.testing.assert_array_equal(new.means, start.means)
    np.testing.assert_array_equal(new.covariances, start.covariances)
    np.testing.assert_array_equal(new.dynamics.A, start.dynamics.A)
    np.testing.assert_array_equal(new.dynamics.B, start.dynamics.B)
    assert not np.allclose(new.dynamics.inputs, start.dynamics.inputs)
    assert new.check_model()


def test_map_refinement_is_never_worse_on_held_out_sequences() -> None:
    truth = random_model(3, seed=6)
    seqs = hmm_sequences(truth, [25] * 8, seed=7)
    held = hmm_sequences(truth, [25] * 4, seed=70)
    start = perturbed(truth, seed=8)
    res = refine(start, seqs, iterations=10, validation=held)
    assert res.n_validation == 4 and res.n_train == 8
    v = res.validation_log_likelihood
    assert v[res.best_iteration] == v.max() >= v[0]
    assert sum(res.expert.log_likelihood(held)) == pytest.approx(v.max(), rel=1e-10)
    report = res.expert.metadata["refinement"]
    assert report["best_iteration"] == res.best_iteration
    assert report["regularization"] == "map" and len(report["log_likelihood"]) == len(v)
    # a fraction of the given sequences held out, evenly spaced or drawn with a seed
    frac = refine(start, seqs, iterations=2, validation=0.25)
    assert (frac.n_train, frac.n_validation) == (6, 2)
    drawn = refine(start, seqs, iterations=2, validation=0.25, seed=1)
    assert (drawn.n_train, drawn.n_validation) == (6, 2)


def test_a_start_that_overfits_is_kept() -> None:
    """When every iteration lowers the held-out likelihood, the start comes back unchanged."""
    truth = random_model(3, seed=9)
    seqs = hmm_sequences(truth, [6, 5], seed=10)  # tiny training set
    held = hmm_sequences(truth, [50] * 3, seed=11)
    res = refine(truth, seqs, iterations=6, validation=held)
    if res.best_iteration == 0:
        np.testing.assert_array_equal(res.expert.means, truth.means)
        np.testing.assert_array_equal(res.expert.transition_matrix, truth.transition_matrix)
    assert sum(res.expert.log_likelihood(held)) >= sum(truth.log_likelihood(held)) - 1e-9


def test_refine_on_demonstrations_and_the_fitted_training_record() -> None:
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "models" / "expert_default.npz"
    expert = dbnoil.ExpertDBN.load(path)
    refined = refine(expert, iterations=1).expert  # the model's own training sequences
    with pytest.warns(DeprecationWarning, match="ExpertDBN.refine"):
        old = expert.refine(iterations=1)  # dbnoil 0.1's method, for one release
    assert old.equals(refined)
    report = refined.metadata["refinement"]
    assert refined.check_model() and refined.n_clusters == expert.n_clusters
    assert report["n_train"] + report["n_validation"] == expert.training.lengths.size
    # Demonstrations go through the model's Null Force Filter
    demos = dbnoil.simulate_demonstrations(8, seed=5)
    new = refine(expert, demos, iterations=1, validation=None).expert
    assert new.metadata["refinement"]["n_train"] == 8
    assert sum(new.log_likelihood(_filtered(expert, demos))) >= sum(
        expert.log_likelihood(_filtered(expert, demos))
    )


def _filtered(expert, demos):
    from dbnoil.expert.fitting import _sequences_of

    return _sequences_of(expert, demos)


def test_refine_rejects_bad_options() -> None:
    model = random_model(3)
    seqs = hmm_sequences(model, [10, 10], seed=0)
    for kwargs in (
        {"regularization": "ridge"},
        {"view": "dbn"},
        {"validation": 1.5},
        {"validation": "half"},
        {"iterations": -1},
        {"iterations": 2.5},
        {"tol": "small"},
        {"covariance_shrinkage": -1.0},
        {"backend": "jax"},
    ):
        with pytest.raises(ConfigError):
            refine(model, seqs, **kwargs)
    with pytest.raises(ConfigError, match="training record"):
        refine(model)
    with pytest.raises(ModelError):
        refine("not a model", seqs)


def test_fit_expert_refine_holds_out_demonstrations_from_gngu_and_em() -> None:
    demos = dbnoil.simulate_demonstrations(12, seed=4)
    refined = dbnoil.fit_expert(demos, seed=4, refine={"iterations": 2, "validation": 0.25})
    report = refined.metadata["refinement"]
    assert (report["n_train"], report["n_validation"]) == (9, 3)
    assert refined.metadata["n_trajectories"] == 9  # GNG-U saw only the training part
    v = report["validation_log_likelihood"]
    assert v[report["best_iteration"]] == max(v) >= v[0]
    with pytest.raises(ConfigError):
        dbnoil.fit_expert(demos, seed=4, refine="yes")


def test_one_switching_em_step_matches_enumeration_and_weighted_least_squares() -> None:
    """Posteriors by enumerating every cluster path of a tiny model, then the closed-form
    M-step written out independently: P(S_0), T, the GLS inputs u_m and the noise Q_m."""
    import itertools

    from scipy.stats import multivariate_normal

    start = random_model(2, seed=12, generic_a=True)
    seqs = [start.sample(n, seed=20 + n).states[0] for n in (7, 6)]
    A, Bm = start.dynamics.A, start.dynamics.B
    off, Q, T, p0 = (
        start.dynamics.offsets,
        start.dynamics.noise,
        start.transition_matrix,
        start.initial_probabilities,
    )
    M = 2
    first, xi = np.zeros(M), np.zeros((M, M))
    w, sr, resid_terms = np.zeros(M), np.zeros((M, 4)), []
    for x in seqs:
        n = len(x)
        em = np.ones((M, n))
        for m in range(M):
            em[m, 0] = multivariate_normal(start.means[m], start.covariances[m]).pdf(x[0])
            for t in range(1, n):
                em[m, t] = multivariate_normal(A @ x[t - 1] + off[m], Q[m]).pdf(x[t])
        joint = {}
        for path in itertools.product(range(M), repeat=n):
            p = p0[path[0]] * em[path[0], 0]
            for t in range(1, n):
                p *= T[path[t - 1], path[t]] * em[path[t], t]
            joint[path] = p
        Z = sum(joint.values())
        for path, p in joint.items():
            first[path[0]] += p / Z
            for t in range(1, n):
                xi[path[t - 1], path[t]] += p / Z
                r = x[t] - A @ x[t - 1]
                w[path[t]] += p / Z
                sr[path[t]] += p / Z * r
                resid_terms.append((path[t], p / Z, r))
    u = np.zeros((M, Bm.shape[1]))
    Qn = np.zeros((M, 4, 4))
    for m in range(M):
        Qi = np.linalg.inv(Q[m])
        u[m] = np.linalg.solve(Bm.T @ Qi @ Bm, Bm.T @ Qi @ (sr[m] / w[m]))
        c = Bm @ u[m]
        Qn[m] = sum(g * np.outer(r - c, r - c) for k, g, r in resid_terms if k == m) / w[m]
    new = refine(
        start,
        seqs,
        iterations=1,
        view="switching",
        regularization="none",
        validation=None,
        tol=None,
    ).expert
    np.testing.assert_allclose(new.initial_probabilities, first / len(seqs), atol=1e-10)
    np.testing.assert_allclose(new.transition_matrix, xi / xi.sum(1, keepdims=True), atol=1e-10)
    np.testing.assert_allclose(new.dynamics.inputs, u, atol=1e-8)
    np.testing.assert_allclose(new.dynamics.noise, Qn, atol=1e-8)


def test_the_old_names_of_em_still_work_with_a_deprecation_warning() -> None:
    """em.refine (EM on a model) moved to fitting, model= became view=."""
    from dbnoil.expert import em, fitting

    with pytest.warns(DeprecationWarning, match="dbnoil.expert.fitting"):
        old_refine = em.refine
    assert old_refine is fitting.refine
    model = random_model(3)
    seqs = [model.sample(30, seed=s).states[0] for s in range(4)]
    new = refine(model, seqs, iterations=2, view="switching", validation=None)
    with pytest.warns(DeprecationWarning, match="view="):
        old = refine(model, seqs, iterations=2, model="switching", validation=None)
    assert old.expert.equals(new.expert)
    assert new.expert.metadata["refinement"]["view"] == "switching"


def test_run_em_is_refine_on_the_parameters() -> None:
    """fitting.refine is run_em on expert.params plus the model's priors and report."""
    from dbnoil.expert.em import map_priors, run_em

    model = random_model(3)
    seqs = [model.sample(30, seed=s).states[0] for s in range(5)]
    res = run_em(
        model.params, seqs[:4], seqs[4:], iterations=3, priors=map_priors(None, "map")
    )
    ref = refine(model, seqs[:4], iterations=3, validation=seqs[4:])
    assert dbnoil.ExpertDBN(res.params).equals(ref.expert)
    np.testing.assert_array_equal(res.log_likelihood, ref.log_likelihood)
