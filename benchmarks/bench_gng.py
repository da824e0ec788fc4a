"""Signals per second of GNG-U: the numba kernel against the plain numpy loop.

The problem: D = 4 features, a mixture of 20 Gaussians, ``max_nodes = 50`` and the
default GNGUConfig otherwise (lambda = 200, so the network has grown to 50 nodes
after about 10,000 signals and stays near 50 afterwards), one pass over
``--signals`` inputs in random order. Both loops get the same arrays
(:func:`dbnoil.expert.gng._kernel_args`, a GNGParams bundle) and produce the same result, which is checked.

Times are wall-clock medians over ``--repeats`` runs on one core. JIT compile time
is excluded: the kernel is compiled (or loaded from numba's cache) and run once on
a small problem before timing, and so is ``fit()``. ``fit()`` adds validation, the
final labels and the networkx graph to the kernel's time.

Usage::

    python benchmarks/bench_gng.py --signals 200000 --repeats 5
"""

from __future__ import annotations

import argparse
import platform

import numpy as np
from _timing import timed

from dbnoil.config import GNGUConfig
from dbnoil.expert.gng import GNGU, _compiled_kernel, _gngu_reference, _kernel_args


def problem(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=10.0, size=(20, 4))
    return centres[rng.integers(20, size=n)] + rng.normal(size=(n, 4))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--signals", type=int, default=200_000, help="input signals per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per loop; the median is shown")
    parser.add_argument(
        "--reference-signals",
        type=int,
        default=None,
        help="signals for the numpy reference (default: --signals); it is about 80x slower",
    )
    args = parser.parse_args(argv)
    if args.signals < 2 or args.repeats < 1:
        parser.error("--signals must be >= 2 and --repeats >= 1")
    n_ref = args.signals if args.reference_signals is None else args.reference_signals
    if n_ref < 2:
        parser.error("--reference-signals must be >= 2")

    cfg = GNGUConfig(max_nodes=50, passes=1)
    X = problem(max(args.signals, n_ref))
    rng = np.random.default_rng(1)
    order = rng.permutation(args.signals)[None, :]
    w = np.ones(4)
    kernel_args = _kernel_args(X[: args.signals], w, order, 0, 1, 1, cfg)
    ref_args = _kernel_args(X[:n_ref], w, rng.permutation(n_ref)[None, :], 0, 1, 1, cfg)

    kernel = _compiled_kernel()
    kernel(*_kernel_args(X[:1000], w, np.arange(1000)[None, :], 0, 1, 1, cfg))  # warm-up

    gngu = GNGU.from_config(cfg, seed=2)
    gngu.fit(X[:1000])  # warm-up of fit()'s compiled labelling loop too
    t_kernel, out = timed(lambda: kernel(*kernel_args), args.repeats)
    t_fit, result = timed(lambda: gngu.fit(X[: args.signals]), args.repeats)
    t_ref, _ = timed(lambda: _gngu_reference(*ref_args), args.repeats)

    # the two loops agree (on the reference's problem)
    check = kernel(*ref_args)
    same = all(np.array_equal(a, b) for a, b in zip(check, _gngu_reference(*ref_args), strict=True))

    rows = [
        ("numba kernel (_gngu_loops)", args.signals, t_kernel),
        ("GNGU.fit end-to-end", args.signals, t_fit),
        ("numpy reference (_gngu_reference)", n_ref, t_ref),
    ]
    rate_kernel = args.signals / t_kernel
    rate_ref = n_ref / t_ref
    print(
        f"GNG-U, D = 4, max_nodes = 50, lambda = {cfg.insertion_interval}, "
        f"median of {args.repeats}, JIT compile excluded (warmed up first)"
    )
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print()
    print(f"| {'loop':<34} | {'signals':>9} | {'median s':>9} | {'signals/s':>11} |")
    print(f"|{'-' * 36}|{'-' * 11}|{'-' * 11}|{'-' * 13}|")
    for name, n, t in rows:
        print(f"| {name:<34} | {n:>9,} | {t:>9.4f} | {n / t:>11,.0f} |")
    print()
    print(f"kernel / reference speed ratio: {rate_kernel / rate_ref:,.1f}x")
    n_nodes = int(out[1].sum())
    print(
        f"kernel run: {n_nodes} nodes at the end, {out[5]} inserted, "
        f"{out[6]} removed by utility, {out[7]} removed as isolated; "
        f"fit(): {result.n_nodes} nodes"
    )
    print(f"kernel == reference on the reference's problem: {same}")


if __name__ == "__main__":
    main()
