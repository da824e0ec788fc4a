"""Exact discrete forward pass: dbnoil vs pgmpy's DBNInference vs hmmlearn.

The same discrete model (M hidden states, K observed symbols, random CPDs) and the
same evidence sequence of T steps are given to

* ``dbnoil.inference.hmm_forward`` (numpy, scaled forward pass, all T posteriors);
* pgmpy 1.x ``DBNInference.forward_inference`` on the model exported by
  ``ExpertDBN.to_pgmpy(emission=...)``, asked for the last slice given all evidence
  (pgmpy runs the same forward pass internally; it is exact for one variable per call);
* hmmlearn's compiled ``_hmmc.forward_scaling`` and ``forward_log`` (C++).

Emission likelihoods are computed outside the timed region for dbnoil and hmmlearn.
Times are medians over ``--repeats``; the posteriors of all three are checked to agree.

    python benchmarks/bench_inference.py            # M = 100, T = 200
    python benchmarks/bench_inference.py --M 30 --T 100
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from _timing import median_time


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--M", type=int, default=100, help="hidden states")
    ap.add_argument("--K", type=int, default=20, help="observed symbols")
    ap.add_argument("--T", type=int, default=200, help="time steps")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--pgmpy-repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from hmmlearn import _hmmc

    from dbnoil.dbn import ExpertDBN
    from dbnoil.inference import hmm_forward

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
        evidence = {("O", t): f"o{obs[t]}" for t in range(T)}

        def pg():
            return infer.forward_inference([("S", T - 1)], evidence)[("S", T - 1)].values

        theirs = pg()
        t_pg = median_time(pg, args.pgmpy_repeats)
    assert np.allclose(theirs, ours.posteriors[-1], atol=1e-6)

    rows = [
        ("dbnoil hmm_forward (numpy)", t_ours),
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


if __name__ == "__main__":
    main()
