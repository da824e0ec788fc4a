"""How reproducible the IRL baseline's reward is: one table of a reproduction.

MaxEnt IRL learns a reward from one set of demonstrations. If the reward is evidence
about the teacher, two demonstration sets of the same teacher should give rewards
that agree. The ``own_demos`` scenario gives every reported seed its own
demonstration set (demonstration seed ``experiment.demo_seed + 1 + seed``); this
module learns each IRL reward variant (:data:`~dbnoil.baselines.irl_rewards.IRL_REWARDS`)
from each of those sets, with the world's IRL cell and iterations, and reports the
Pearson and Spearman correlations over every pair of sets
(:func:`~dbnoil.baselines.irl_rewards.agreement_table`: over the cells feasible for
both sets, goal cells aside), as ``tables/irl_reproducibility.csv``.

The ``"cells"`` rewards are the ones the ``own_demos`` worlds were fitted with (the
same demonstrations, the same call); the other variants are learned here.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil.baselines.irl_rewards import IRL_REWARDS, agreement_of, comparable, fit_irl_reward
from dbnoil.config import Config, load_config
from dbnoil.world.scenarios import demonstration_seed, scenario_config
from dbnoil.world.teacher import simulate_demonstrations

__all__ = ["AGREEMENT_HEADER", "irl_agreement_rows"]

AGREEMENT_HEADER = [
    "scenario",
    "irl_reward",
    "chosen",
    "n_sets",
    "n_pairs",
    "cells",
    "pearson",
    "pearson_min",
    "pearson_max",
    "spearman",
    "spearman_min",
    "spearman_max",
]


def irl_agreement_rows(
    out: str | os.PathLike[str], seeds: int, chosen: str | None = None, *, n_jobs: int = 1
) -> list[list[Any]]:
    """The rows of ``tables/irl_reproducibility.csv`` for the first ``seeds`` demonstration
    sets of ``own_demos`` (none with fewer than 2); ``chosen`` marks the tuned variant.

    The demonstrations are simulated anew from their seeds (the same bits as the
    ``own_demos`` worlds'), so the table needs no scenario's files. The sets run in
    ``n_jobs`` processes, one job per set (its demonstrations simulated once, every variant
    fitted on them); each fit gives back only its raw reward and the cells it compares
    (feasible, not a goal), which is all the agreement reads.
    """
    n = int(seeds)
    if n < 2:
        return []
    from joblib import Parallel, delayed

    cfg = scenario_config("own_demos", load_config(Path(out) / "config.json"))
    fitted = Parallel(n_jobs=int(n_jobs))(delayed(_fit_set)(cfg, s) for s in range(n))
    by_variant: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for per_set in fitted:
        for variant, got in zip(IRL_REWARDS, per_set, strict=True):
            by_variant.setdefault(variant, []).append(got)
    chosen = chosen or "cells"
    rows: list[list[Any]] = []
    for variant in IRL_REWARDS:
        row = agreement_of(variant, by_variant[variant])
        rows.append(
            [
                "own_demos",
                variant,
                "yes" if variant == chosen else "",
                row.n_sets,
                row.n_pairs,
                row.cells,
                *row.pearson,
                *row.spearman,
            ]
        )
    return rows


def _fit_set(cfg: Config, s: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Set ``s``'s reward of every variant (in :data:`IRL_REWARDS`' order): each one's raw
    reward and the cells it compares."""
    ex = cfg.experiment
    demos = simulate_demonstrations(
        ex.n_demonstrations, seed=demonstration_seed("own_demos", cfg, s), config=cfg
    )
    return [
        comparable(
            fit_irl_reward(demos, cfg.world, variant, cell=ex.irl_cell, iterations=ex.irl_iterations)  # type: ignore[arg-type]
        )
        for variant in IRL_REWARDS
    ]
