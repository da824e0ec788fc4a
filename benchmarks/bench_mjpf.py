"""Time of the Markov Jump Particle Filter: the numba kernel against a plain numpy loop.

The problem: an expert fitted by ``fit_expert(simulate_demonstrations(30, seed=0),
seed=0)`` (about 40 clusters, D = 4), or with ``--model synthetic`` a hand-built
model with ``--clusters`` clusters; ``--trajectories`` observation sequences of
``--steps`` steps sampled from that model (seed 1); ``--particles`` particles.

* ``markov_jump_particle_filter``: the whole public call on the batch (validation,
  drawing the uniforms, the one kernel call, splitting the results);
* ``kernel only``: the compiled kernel on the prepared arrays;
* ``numpy reference``: :func:`dbnoil.expert.mjpf._reference_filter`, the same algorithm
  vectorised over particles with one Python iteration per step, timed on the first
  ``--reference-trajectories`` trajectories and **extrapolated** linearly to the
  whole batch (its cost is proportional to the number of steps). It is checked to
  give the kernel's result.

Times are wall-clock medians over ``--repeats`` runs, on one core (the kernel is
serial). JIT compile time is excluded: the kernel is compiled (or loaded from
numba's cache) and run once on a small batch before timing.

Usage::

    python benchmarks/bench_mjpf.py --trajectories 300 --steps 200 --particles 100
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from _timing import pin_cores, timed

from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.mjpf import (
    _compiled_kernel,
    _draw_uniforms,
    _model_arrays,
    _reference_filter,
    _run_kernel,
    markov_jump_particle_filter,
)


def synthetic_model(M: int) -> ExpertDBN:
    """``M`` clusters on a ring of radius 15, each moving along the ring, D = 4."""
    ang = 2 * np.pi * np.arange(M) / M
    pos = 15.0 * np.stack([np.cos(ang), np.sin(ang)], 1)
    vel = 1.5 * np.stack([-np.sin(ang), np.cos(ang)], 1)
    means = np.hstack([pos, vel])
    covs = np.stack([np.diag([1.0, 1.0, 0.1, 0.1])] * M)
    T = np.full((M, M), 0.02 / M)
    for m in range(M):
        T[m, m] += 0.7
        T[m, (m + 1) % M] += 0.25
        T[m, (m + 2) % M] += 0.05
    T /= T.sum(1, keepdims=True)
    return ExpertDBN.from_parameters(means, covs, T, process_noise=0.05, R=0.01)


def fitted_model() -> ExpertDBN:
    from dbnoil.expert.fitting import fit_expert
    from dbnoil.world.teacher import simulate_demonstrations

    return fit_expert(simulate_demonstrations(30, seed=0), seed=0)


def main(argv: list[str] | None = None) -> None:
    pin_cores(1)  # one core, as the target is stated
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trajectories", type=int, default=300)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--particles", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3, help="runs per row; the median is shown")
    parser.add_argument(
        "--reference-trajectories",
        type=int,
        default=3,
        help="trajectories the numpy reference is timed on (then extrapolated)",
    )
    parser.add_argument("--model", choices=["fitted", "synthetic"], default="fitted")
    parser.add_argument("--clusters", type=int, default=36, help="clusters of --model synthetic")
    args = parser.parse_args(argv)
    if min(args.trajectories, args.steps, args.particles, args.repeats) < 1:
        parser.error("--trajectories, --steps, --particles and --repeats must be >= 1")
    n_ref = min(max(args.reference_trajectories, 1), args.trajectories)

    if args.model == "fitted":
        try:
            expert = fitted_model()
            source = "fit_expert(simulate_demonstrations(30, seed=0), seed=0)"
        except Exception as exc:  # the fitting pipeline is not this benchmark's subject
            print(f"fitting failed ({type(exc).__name__}: {exc}); using the synthetic model")
            expert = synthetic_model(args.clusters)
            source = f"synthetic ring, {args.clusters} clusters"
    else:
        expert = synthetic_model(args.clusters)
        source = f"synthetic ring, {args.clusters} clusters"
    z = list(expert.sample(args.steps, n=args.trajectories, seed=1).observations)
    N = args.particles

    # warm-up: compile (or load from numba's cache) and run once on a small batch
    t0 = time.perf_counter()
    markov_jump_particle_filter(expert, z[:2], n_particles=N, seed=0)
    t_warm = time.perf_counter() - t0

    t_call, results = timed(
        lambda: markov_jump_particle_filter(expert, z, n_particles=N, seed=0), args.repeats
    )
    model = _model_arrays(expert)
    lengths = np.array([len(zk) for zk in z], dtype=np.int64)
    u_trans, u_res = _draw_uniforms(0, lengths, N)
    kernel = _compiled_kernel()
    t_kernel, _ = timed(
        lambda: _run_kernel(model, z, lengths, u_trans, u_res, 0.5, kernel), args.repeats
    )
    t_ref_sub, refs = timed(
        lambda: [_reference_filter(expert, z[k], u_trans[k], u_res[k]) for k in range(n_ref)],
        args.repeats,
    )
    for k in range(n_ref):
        np.testing.assert_allclose(refs[k].filtered_states, results[k].filtered_states, atol=1e-8)
        np.testing.assert_allclose(refs[k].bhattacharyya, results[k].bhattacharyya, atol=1e-8)
    t_ref = t_ref_sub * args.trajectories / n_ref

    steps = int(lengths.sum())
    ps = steps * N
    print(f"model: {source}: M = {expert.n_clusters}, D = {expert.means.shape[1]}")
    print(
        f"batch: {args.trajectories} trajectories x {args.steps} steps, {N} particles "
        f"({ps:,} particle-steps); median of {args.repeats} runs, one core"
    )
    print(f"warm-up call (JIT compile or numba cache load, excluded below): {t_warm:.2f} s")
    print(
        f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}"
    )
    print()
    print(f"{'implementation':<44} {'time (s)':>10} {'ns / particle-step':>20} {'speed-up':>9}")
    print("-" * 86)
    rows = [
        ("markov_jump_particle_filter (whole call)", t_call),
        ("kernel only (numba, _run_kernel)", t_kernel),
        (f"numpy reference (timed on {n_ref}, extrapolated)", t_ref),
    ]
    for name, t in rows:
        print(f"{name:<44} {t:>10.3f} {1e9 * t / ps:>20.1f} {t_ref / t:>8.1f}x")
    print()
    print("target: the whole call under 5 s:", "met" if t_call < 5.0 else "NOT met")


if __name__ == "__main__":
    main()
