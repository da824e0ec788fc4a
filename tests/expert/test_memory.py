"""The memory estimate of fitting an expert: an upper bound of the real peak, checked first."""

from __future__ import annotations

import tracemalloc

import pytest

import dbnoil
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.expert.fitting import fit_expert
from dbnoil.expert.memory import check_fit_memory, estimate_fit_memory


@pytest.mark.parametrize("max_nodes", [10, 60])
def test_the_estimate_bounds_the_real_peak_of_a_fit(max_nodes: int) -> None:
    cfg = Config().with_updates(gng={"max_nodes": max_nodes, "passes": 3})
    demos = dbnoil.simulate_demonstrations(20, seed=0, config=cfg)
    est = estimate_fit_memory(demos.n_samples, demos.dim, cfg)
    fit_expert(demos, cfg, seed=0)  # the kernels compiled (the estimate's fixed part covers it)
    tracemalloc.start()
    try:
        fit_expert(demos, cfg, seed=0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= est.total - est.parts["fixed"] + 2**20, (peak, str(est))


def test_the_estimate_grows_with_samples_passes_and_nodes() -> None:
    base = estimate_fit_memory(1_000, 2, Config()).total
    assert estimate_fit_memory(2_000, 2, Config()).total > base
    assert estimate_fit_memory(1_000, 2, Config().with_updates(gng={"passes": 200})).total > base
    big = Config().with_updates(gng={"max_nodes": 10_000})
    assert estimate_fit_memory(1_000, 2, big).parts["GNG edge ages"] == 2 * 8 * 10_000**2
    assert estimate_fit_memory(10**12, 3, Config()).total > 10**15  # exact, no overflow


def test_a_fit_beyond_the_limit_is_refused_with_both_numbers(monkeypatch, capsys) -> None:
    with pytest.raises(ConfigError, match=r"needs an estimated .* more than the 1\.0 MiB"):
        check_fit_memory(100_000, 2, Config(), limit=2**20)
    monkeypatch.setenv("DBNOIL_MEMORY_LIMIT", str(2**20))
    from dbnoil.cli import main

    assert main(["fit-expert", "--n", "30", "--out", "never.npz", "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "DBNOIL_MEMORY_LIMIT" in err[0] and "needs an estimated" in err[0]
