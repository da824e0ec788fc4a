"""The IRL reproducibility table: its fits in worker processes give the in-process table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dbnoil.baselines.irl_rewards import IRL_REWARDS, agreement_table, fit_irl_reward
from dbnoil.config import Config, load_config
from dbnoil.experiments.irl_agreement import irl_agreement_rows
from dbnoil.world.scenarios import demonstration_seed, scenario_config
from dbnoil.world.teacher import simulate_demonstrations


def test_the_table_in_two_processes_is_agreement_table_of_the_whole_fits(tmp_path: Path) -> None:
    """Rows from two worker processes (each sending back its raw reward and cells) equal
    agreement_table on the whole fits computed here, for every variant; the tuned variant
    is marked."""
    small = Config().with_updates(experiment={"n_demonstrations": 8, "irl_iterations": 20})
    (tmp_path / "config.json").write_text(json.dumps(small.to_dict()))
    rows = irl_agreement_rows(tmp_path, 3, "goal", n_jobs=2)
    cfg = scenario_config("own_demos", load_config(tmp_path / "config.json"))
    ex = cfg.experiment
    sets = [
        simulate_demonstrations(
            ex.n_demonstrations, seed=demonstration_seed("own_demos", cfg, s), config=cfg
        )
        for s in range(3)
    ]
    assert [r[1] for r in rows] == list(IRL_REWARDS)
    assert [r[2] for r in rows] == ["yes" if v == "goal" else "" for v in IRL_REWARDS]
    for row, variant in zip(rows, IRL_REWARDS, strict=True):
        fits = [
            fit_irl_reward(d, cfg.world, variant, cell=ex.irl_cell, iterations=ex.irl_iterations)  # type: ignore[arg-type]
            for d in sets
        ]
        want = agreement_table(variant, fits)
        got = (row[3], row[4], row[5], tuple(row[6:9]), tuple(row[9:12]))
        expect = (want.n_sets, want.n_pairs, want.cells, want.pearson, want.spearman)
        assert got[:3] == expect[:3]
        np.testing.assert_array_equal(np.array(got[3:]), np.array(expect[3:]))
    assert irl_agreement_rows(tmp_path, 1) == []


def test_a_worlds_irl_variant_is_fitted_once_and_kept_beside_it(
    tmp_path: Path, tiny_reproduction: Path
) -> None:
    """load_irl_reward fits a variant the first time, writes irl_reward_<variant>.npz
    beside the world's irl_reward.npz, and later (in a process whose memory cache is
    empty) reads it back: the same reward as irl_reward_spec of the fit itself."""
    import shutil

    import dbnoil.experiments.runs as R
    from dbnoil.baselines.irl import irl_reward_spec

    out = tmp_path / "tiny"
    shutil.copytree(tiny_reproduction, out)
    for f in out.glob("irl_reward_*.npz"):
        f.unlink()
    spec = R.load_irl_reward(out, "paper", 0, "smoothed1")
    assert (out / "irl_reward_smoothed1.npz").exists()
    ctx = R.load_run_context(out, "paper", 0)
    ex = ctx.config.experiment
    fit = fit_irl_reward(
        R.load_run_demonstrations(out, "paper", 0), ctx.config.world, "smoothed1",
        cell=ex.irl_cell, iterations=ex.irl_iterations,
    )  # fmt: skip
    want = irl_reward_spec(fit)
    R._IRL.clear()
    again = R.load_irl_reward(out, "paper", 0, "smoothed1")
    for got in (spec, again):
        np.testing.assert_array_equal(got.grid, want.grid)
        assert (got.grid_origin, got.grid_cell, got.grid_shape) == (
            tuple(want.grid_origin), want.grid_cell, tuple(want.grid_shape)
        )
        assert (got.kind, got.update, got.name) == (want.kind, want.update, want.name)
    assert R.load_irl_reward(out, "paper", 0, "cells") is ctx.irl
