"""Inference end to end: dbnoil against hmmlearn (and pgmpy), and numpy against torch.

1. Exact discrete forward pass (M = 100 states, K = 20 symbols, T = 200): dbnoil's
   ``hmm_forward``, hmmlearn's compiled ``_hmmc.forward_scaling`` / ``forward_log`` and
   pgmpy's ``DBNInference.forward_inference`` on the model exported by
   ``ExpertDBN.to_pgmpy(emission=...)``; emission likelihoods precomputed.
2. The same full-covariance Gaussian HMM given to dbnoil and to hmmlearn's
   ``GaussianHMM`` (M = 100, D = 4, T = 2000), emissions included: filtering vs
   ``score``, smoothing vs ``predict_proba``, Viterbi vs ``decode``, one EM iteration
   (E-step + closed-form M-step) vs one ``fit`` iteration; the answers are checked
   equal first. Also the old per-(step, cluster) solve for the emissions, and the
   machine's GEMM rate and copy bandwidth for scale.
3. ``predict`` at k = 1 and k = 5 on 18,000 states of the default expert.
4. numpy against torch (CPU) on a batch of sequences (default 10,000 x T = 200, M = 100).

Times are medians over ``--repeats``, on ``--cores`` cores (default one: the process is
pinned, and numpy's BLAS and torch use that many threads).

    python benchmarks/bench_inference.py
    python benchmarks/bench_inference.py --batch-n 2000 --repeats 3
    python benchmarks/bench_inference.py --cores 2     # BLAS and torch on two threads
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from _timing import median_time, pin_cores


def discrete_section(args: argparse.Namespace) -> None:
    from hmmlearn import _hmmc

    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.expert.inference import hmm_forward

    rng = np.random.default_rng(args.seed)
    M, K, T = args.M, args.K, args.T
    p0 = rng.dirichlet(np.ones(M))
    trans = rng.dirichlet(np.ones(M) * 0.3, size=M)
    E = rng.dirichlet(np.ones(K), size=M)
    obs = rng.integers(0, K, T)
    lik = E[:, obs].T.copy()  # (T, M)
    loglik = np.log(lik)

    ours = hmm_forward(p0, trans, loglik)
    t_ours = median_time(lambda: hmm_forward(p0, trans, loglik), args.repeats)

    ll_s, fwd_s = _hmmc.forward_scaling(p0, trans, lik)[:2]
    t_hs = median_time(lambda: _hmmc.forward_scaling(p0, trans, lik), args.repeats)
    logp0, logtrans = np.log(p0), np.log(trans)
    t_hl = median_time(lambda: _hmmc.forward_log(logp0, logtrans, loglik), args.repeats)
    fwd_s = np.asarray(fwd_s)
    assert np.allclose(fwd_s / fwd_s.sum(1, keepdims=True), ours.posteriors, atol=1e-8)
    assert np.isclose(ll_s, ours.log_likelihood, rtol=1e-9)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pgmpy.inference import DBNInference

        # a model with these discrete CPDs; the continuous CPDs are placeholders
        D = 4
        model = ExpertDBN.from_parameters(
            np.zeros((M, D)), np.broadcast_to(np.eye(D), (M, D, D)), trans, initial_probabilities=p0
        )
        infer = DBNInference(model.to_pgmpy(emission=E))
        evidence = {("O", t): int(obs[t]) for t in range(T)}

        def pg():
            return infer.forward_inference([("S", T - 1)], evidence)[("S", T - 1)].values

        theirs = pg()
        t_pg = median_time(pg, args.pgmpy_repeats)
    assert np.allclose(theirs, ours.posteriors[-1], atol=1e-6)

    rows = [
        ("dbnoil hmm_forward (numba)", t_ours),
        ("hmmlearn _hmmc.forward_scaling (C++)", t_hs),
        ("hmmlearn _hmmc.forward_log (C++)", t_hl),
        ("pgmpy DBNInference.forward_inference", t_pg),
    ]
    print(f"Exact discrete forward pass, M = {M} states, K = {K} symbols, T = {T} steps")
    print(f"(median of {args.repeats} runs; pgmpy median of {args.pgmpy_repeats})\n")
    print(f"| {'implementation':<40} | {'time (ms)':>10} | {'vs dbnoil':>10} |")
    print(f"|{'-' * 42}|{'-' * 12}|{'-' * 12}|")
    for name, t in rows:
        print(f"| {name:<40} | {t * 1e3:>10.3f} | {t / t_ours:>9.2f}x |")
    print("\nall posteriors agree (atol 1e-6)")


# ---------------------------------------------------------------------- Gaussian HMM, end to end
def machine_limits() -> tuple[float, float]:
    """Measured GEMM rate (GFLOP/s, float64) and copy bandwidth (GB/s, read + write)."""
    rng = np.random.default_rng(0)
    a, b = rng.random((1500, 1500)), rng.random((1500, 1500))
    t = median_time(lambda: a @ b, 3)
    x = rng.random(25_000_000)
    y = np.empty_like(x)
    tc = median_time(lambda: np.copyto(y, x), 3)
    return 2 * 1500**3 / t / 1e9, 2 * x.nbytes / tc / 1e9


def gaussian_hmm_section(args: argparse.Namespace) -> None:
    from hmmlearn.hmm import GaussianHMM

    from dbnoil.expert import em
    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.expert.gaussian import gaussian_logpdf
    from dbnoil.expert.inference import cluster_logpdf

    rng = np.random.default_rng(args.seed)
    M, T, D = args.gauss_M, args.gauss_T, 4
    means = rng.normal(0, 5, (M, D))
    G = rng.normal(0, 0.5, (M, D, D))
    covs = G @ np.swapaxes(G, 1, 2) + 0.3 * np.eye(D)
    trans = rng.dirichlet(np.ones(M) * 0.3, size=M)
    p0 = rng.dirichlet(np.ones(M))
    model = ExpertDBN.from_parameters(means, covs, trans, initial_probabilities=p0)
    S = model.sample(T, seed=args.seed).clusters[0]
    X = means[S] + np.einsum("tde,te->td", np.linalg.cholesky(covs[S]), rng.normal(size=(T, D)))

    def hmm() -> GaussianHMM:
        h = GaussianHMM(M, "full", init_params="", params="stmc", n_iter=1, covars_prior=0.0)
        h.startprob_, h.transmat_, h.means_, h.covars_ = p0, trans, means, covs
        return h

    h = hmm()
    # the answers agree before anything is timed
    sm = model.smooth_clusters(X)
    assert np.isclose(sm.log_likelihood, h.score(X), rtol=1e-9)
    assert np.allclose(sm.posteriors, h.predict_proba(X), atol=1e-6)
    logp, path = h.decode(X)
    vit = model.most_likely_clusters(X)
    assert np.isclose(vit.log_probability, logp, rtol=1e-9) and (vit.path == path).all()
    params = model.params
    center = means.mean(axis=0)

    def em_iteration() -> None:
        stats = em.expected_statistics(params, [X], "hmm", center)
        em.maximization(stats, params, "hmm", center, _ML, "none")

    def hmm_fit() -> None:
        hmm().fit(X)

    r = args.repeats
    old = median_time(lambda: gaussian_logpdf(X[:, None], means[None], covs[None]), 3)
    rows = [
        ("emissions (T, M)", cluster_logpdf, h._compute_log_likelihood, 1),
        ("filtering (incl. emissions)", model.filter_clusters, h.score, 1),
        ("smoothing, P(S_t | X~_1:T)", model.smooth_clusters, h.predict_proba, 2),
        ("Viterbi", model.most_likely_clusters, h.decode, 1),
    ]
    print(f"\nFull-covariance Gaussian HMM, M = {M}, D = {D}, T = {T} (one sequence; answers")
    print("checked equal to hmmlearn's first; medians of", r, "runs)\n")
    print(f"| {'query':<30} | {'dbnoil (ms)':>11} | {'hmmlearn (ms)':>13} | {'speed-up':>8} |")
    print(f"|{'-' * 32}|{'-' * 13}|{'-' * 15}|{'-' * 10}|")
    times = {}
    for name, ours, theirs, _ in rows:
        arg = (means, covs, X) if name.startswith("emissions") else (X,)
        t_o = median_time(lambda ours=ours, arg=arg: ours(*arg), r)
        t_h = median_time(lambda theirs=theirs: theirs(X), r)
        times[name] = t_o
        print(f"| {name:<30} | {t_o * 1e3:>11.2f} | {t_h * 1e3:>13.2f} | {t_h / t_o:>7.1f}x |")
    t_o = median_time(em_iteration, r)
    t_h = median_time(hmm_fit, r)
    times["em"] = t_o
    print(
        f"| {'one EM iteration (E + M)':<30} | {t_o * 1e3:>11.2f} | {t_h * 1e3:>13.2f} | {t_h / t_o:>7.1f}x |"
    )
    print(
        f"\nemissions the old way (a linear solve per step and cluster): {old * 1e3:.1f} ms, "
        f"{old / times['emissions (T, M)']:.0f}x the one-Cholesky-per-cluster product"
    )
    gflops, gbs = machine_limits()
    fwd_flops = 2 * T * M * M
    em_flops = fwd_flops * 3 + 2 * T * M * M  # forward, backward, xi, plus the M-step products
    emis_flops = 2 * T * M * D * D
    print(f"machine: {gflops:.1f} GFLOP/s (float64 GEMM), {gbs:.1f} GB/s (copy); achieved:")
    print(
        f"  emissions {emis_flops / times['emissions (T, M)'] / 1e9:.2f} GFLOP/s, "
        f"filtering {fwd_flops / times['filtering (incl. emissions)'] / 1e9:.2f} GFLOP/s, "
        f"one EM iteration {em_flops / times['em'] / 1e9:.2f} GFLOP/s "
        f"(each step is a {M}-vector times a {M}x{M} matrix, a latency-bound BLAS call)"
    )


_ML = {"transition_prior": 0.0, "covariance_shrinkage": 0.0, "covariance_floor": 0.0}


def predict_section(args: argparse.Namespace) -> None:
    from pathlib import Path

    from dbnoil.expert.dbn import ExpertDBN

    path = Path(__file__).resolve().parents[1] / "models" / "expert_default.npz"
    expert = ExpertDBN.load(path)
    gs = expert.training.generalized_states
    x = np.tile(gs, (1 + args.predict_states // len(gs), 1))[: args.predict_states]
    s = expert.activated_cluster(x)
    t1 = median_time(lambda: expert.predict(x, s, 1), args.repeats)
    t5 = median_time(lambda: expert.predict(x, s, 5), args.repeats)
    print(f"\npredict on {len(x):,} states of the default expert (M = {expert.n_clusters}):")
    print("| k | time (s) | vs k = 1 |\n|---|---|---|")
    print(f"| 1 | {t1:.3f} | 1x |\n| 5 | {t5:.3f} | {t5 / t1:.1f}x |")


def torch_section(args: argparse.Namespace) -> None:
    try:
        import torch
    except ImportError:
        print("\ntorch is not installed: pip install torch==2.13.0 for the numpy vs torch table")
        return
    from dbnoil.expert import _torch_backend, em, sequence
    from dbnoil.expert.dbn import ExpertDBN

    rng = np.random.default_rng(args.seed)
    M, D, T, N = args.gauss_M, 4, args.batch_T, args.batch_n
    means = rng.normal(0, 5, (M, D))
    G = rng.normal(0, 0.5, (M, D, D))
    covs = G @ np.swapaxes(G, 1, 2) + 0.3 * np.eye(D)
    trans = rng.dirichlet(np.ones(M) * 0.3, size=M)
    model = ExpertDBN.from_parameters(means, covs, trans)
    S = model.sample(T, n=N, seed=args.seed).clusters
    L = np.linalg.cholesky(covs)
    X = means[S] + np.einsum("ntde,nte->ntd", L[S], rng.normal(size=(N, T, D)))
    seqs = list(X)
    params = model.params
    center = means.mean(axis=0)
    rows = []
    for label, kw in (("numpy", {}), ("torch (CPU)", {"backend": "torch", "device": "cpu"})):
        t_ll = median_time(lambda kw=kw: sequence.log_likelihood(params, seqs, **kw), 1)
        if kw:
            t_e = median_time(
                lambda: _torch_backend.expected_statistics(params, seqs, "hmm", center), 1
            )
        else:
            t_e = median_time(lambda: em.expected_statistics(params, seqs, "hmm", center), 1)
        rows.append((label, t_ll, t_e))
    a = sequence.log_likelihood(params, seqs[:50])
    b = sequence.log_likelihood(params, seqs[:50], backend="torch")
    assert np.allclose(a, b, rtol=1e-9)
    print(
        f"\nA batch of {N:,} sequences x T = {T}, M = {M} (threads: torch {torch.get_num_threads()}):"
    )
    print("| backend | log_likelihood (s) | EM E-step (s) |\n|---|---|---|")
    for label, t_ll, t_e in rows:
        print(f"| {label} | {t_ll:.2f} | {t_e:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--M", type=int, default=100, help="hidden states (discrete table)")
    ap.add_argument("--K", type=int, default=20, help="observed symbols")
    ap.add_argument("--T", type=int, default=200, help="time steps (discrete table)")
    ap.add_argument("--gauss-M", type=int, default=100, help="clusters of the Gaussian HMM")
    ap.add_argument("--gauss-T", type=int, default=2000, help="steps of the Gaussian HMM")
    ap.add_argument("--predict-states", type=int, default=18_000)
    ap.add_argument("--batch-n", type=int, default=10_000, help="sequences, numpy vs torch")
    ap.add_argument("--batch-T", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--pgmpy-repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", choices=["discrete", "gaussian", "predict", "torch"], action="append")
    ap.add_argument("--cores", type=int, default=1, help="cores (BLAS and torch threads)")
    args = ap.parse_args()
    pin_cores(args.cores)
    from threadpoolctl import threadpool_limits

    threadpool_limits(args.cores)  # numpy's BLAS
    try:
        import torch

        torch.set_num_threads(args.cores)
    except ImportError:
        pass
    sections = {
        "discrete": discrete_section,
        "gaussian": gaussian_hmm_section,
        "predict": predict_section,
        "torch": torch_section,
    }
    for name in args.only or sections:
        sections[name](args)


if __name__ == "__main__":
    main()
