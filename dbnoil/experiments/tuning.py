"""One tuning protocol for every method of the comparison.

Each method (OIL, the baselines and the OIL-Q variant) gets its discount
``gamma`` and learning rate ``eta`` from the same grid; OIL also gets its cost
scale ``s`` (``learner.cost_scale``) from it, the only method-specific knob of the
imitation reward. OIL-Q, the same reward with another update, is tuned afterwards
at OIL's chosen scale, so that the two updates are compared on one cost. Every
configuration of the grid is trained with
the same budget as the reported runs (the profile's episodes) on the *tuning
seeds* ``experiment.tuning_seed + i`` and tested greedily on its own policy (the
Q-table of eq. (9)), as the reported claims test it, from *validation starts* drawn with
``experiment.validation_seed + i``. Neither overlaps the reported seeds
``0 .. n-1`` nor their test starts (``experiment.test_seed + s``):
:func:`check_disjoint` refuses a reproduction where they would.

Selection (:func:`select`): the configuration with the highest mean validation
success; ties (frequent: many reach 100%) go to the lower mean STED to the
teacher's trajectories from the same starts, then to the grid's order. Each
tuning run is a file ``OUT/tuning/<key>.json``; a rerun with the same ``--out``
reuses them, and the choice is written to ``OUT/tuning/chosen.json`` and
``tables/tuning.csv`` (every configuration's scores).
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.baselines.methods import CLONING_METHODS
from dbnoil.config import Config, load_config
from dbnoil.errors import ConfigError
from dbnoil.experiments.files import read_tuning_result
from dbnoil.experiments.results import TuningChoice, TuningResult, TuningSpec, json_safe
from dbnoil.experiments.runs import train_and_test
from dbnoil.world.arena import sample_starts

__all__ = [
    "TUNED_METHODS",
    "TUNING_HEADER",
    "TuningChoice",
    "TuningResult",
    "TuningSpec",
    "check_disjoint",
    "execute_tuning_run",
    "plan_tuning",
    "read_tuning_result",
    "select",
    "tuning_seeds",
    "validation_start_seeds",
    "validation_starts_for",
]

#: The methods tuned, in report order (the comparison's methods and the OIL-Q variant).
TUNED_METHODS = ("OIL", "Q-learning", "IRL", "SL", "BC-kNN", "BC-MLP", "OIL-Q")


def tuning_seeds(n: int, config: Config) -> list[int]:
    """The learner seeds of the tuning runs: ``experiment.tuning_seed + i``."""
    return [config.experiment.tuning_seed + i for i in range(int(n))]


def validation_start_seeds(n: int, config: Config) -> list[int]:
    """The seeds of the validation starts of tuning seed ``i``: ``experiment.validation_seed + i``."""
    return [config.experiment.validation_seed + i for i in range(int(n))]


def check_disjoint(n_seeds: int, n_tuning_seeds: int, config: Config) -> None:
    """Refuse tuning seeds or validation-start seeds that overlap the reported ones.

    Reported runs train with seeds ``0 .. n_seeds-1`` and test from starts seeded
    ``test_seed + s``; the validation starts' seeds must differ from all of those
    and from every learner seed, and the tuning seeds from the reported seeds.
    """
    reported = set(range(int(n_seeds)))
    tests = {config.experiment.test_seed + s for s in reported}
    tuning = set(tuning_seeds(n_tuning_seeds, config))
    validation = set(validation_start_seeds(n_tuning_seeds, config))
    clashes = []
    if tuning & reported:
        clashes.append("tuning seeds and reported seeds")
    if validation & tests:
        clashes.append("validation starts and test starts")
    if tuning & tests or validation & reported:
        clashes.append("learner seeds and start seeds")
    if clashes:
        raise ConfigError(
            "the tuning protocol would reuse what it must not ("
            + "; ".join(clashes)
            + "): choose experiment.tuning_seed and experiment.validation_seed far from "
            f"0 .. {n_seeds - 1} and experiment.test_seed = {config.experiment.test_seed}"
        )


def plan_tuning(
    grid: dict[str, Sequence[float]],
    n_tuning_seeds: int,
    episodes: int,
    validation_starts: int,
    config: Config,
    methods: Sequence[str] = TUNED_METHODS,
    cost_scaled: Sequence[str] = ("OIL",),
) -> list[TuningSpec]:
    """Every tuning run: each method x its grid x each tuning seed, with one budget.

    The methods in ``cost_scaled`` also span ``grid["cost_scale"]``; the others keep
    the default scale. A reproduction tunes OIL-Q after OIL, at OIL's chosen scale.
    Behaviour cloning spans its classifier's grid instead (``neighbours`` for BC-kNN,
    ``width`` x ``epochs`` for BC-MLP).
    """
    specs = []
    for method in methods:
        if method in CLONING_METHODS:
            if CLONING_METHODS[method] == "knn":
                settings = [Hyperparameters(neighbours=int(k)) for k in grid["neighbours"]]
            else:
                settings = [
                    Hyperparameters(width=int(w), epochs=int(e))
                    for w, e in itertools.product(grid["width"], grid["epochs"])
                ]
            for hyper in settings:
                for seed in tuning_seeds(n_tuning_seeds, config):
                    specs.append(
                        TuningSpec(method, hyper, seed, int(episodes), int(validation_starts))
                    )
            continue
        scales: Sequence[float | None] = (
            tuple(grid["cost_scale"]) if method in cost_scaled else (None,)
        )
        for gamma, eta, scale in itertools.product(grid["gamma"], grid["eta"], scales):
            hyper = Hyperparameters(gamma=gamma, eta=eta, cost_scale=scale)
            for seed in tuning_seeds(n_tuning_seeds, config):
                specs.append(TuningSpec(method, hyper, seed, int(episodes), int(validation_starts)))
    return specs


def validation_starts_for(spec: TuningSpec, config: Config) -> np.ndarray:
    """The validation starts of a tuning run (from the training annulus, like test starts)."""
    i = spec.seed - config.experiment.tuning_seed
    rng = np.random.default_rng(validation_start_seeds(i + 1, config)[i])
    return sample_starts(spec.validation_starts, rng, config.world)


def execute_tuning_run(spec: TuningSpec, out: str | os.PathLike[str]) -> TuningResult:
    """Train one configuration on one tuning seed; write ``OUT/tuning/<key>.json``."""
    starts_cfg = load_config(Path(out) / "config.json")
    starts = validation_starts_for(spec, starts_cfg)
    i = spec.seed - starts_cfg.experiment.tuning_seed
    run = train_and_test(
        out,
        scenario="paper",
        method=spec.method,
        policy="global",
        rho=None,
        seed=spec.seed,
        episodes=spec.episodes,
        hyper=spec.hyper,
        state_cost=None,
        test_sets={"validation": starts},
        eval_seed=validation_start_seeds(i + 1, starts_cfg)[i],
        tables=("q",),  # each method's own greedy policy, as the reported claims test it
        shapes=(),
    )
    result = TuningResult(
        key=spec.key,
        spec=spec,
        train_success=run.train.success,
        validation=run.tests["validation"]["q"],
    )
    d = Path(out) / "tuning"
    d.mkdir(parents=True, exist_ok=True)
    with atomic_write(d / f"{spec.key}.json", "w") as fh:
        fh.write(json.dumps(json_safe(result.to_dict()), indent=1) + "\n")
    return result


def select(
    results: Sequence[TuningResult],
) -> tuple[dict[str, TuningChoice], list[list[Any]]]:
    """The chosen configuration per method, and the grid's rows for ``tables/tuning.csv``.

    Returns ``(chosen, rows)``: ``chosen[method]`` holds the hyperparameters
    (``cost_scale`` None where not tuned) and their mean validation ``success`` and
    ``sted`` over the tuning seeds; each row is ``[scenario, method, gamma, eta,
    cost_scale, neighbours, width, epochs, n_seeds, validation success, validation STED,
    validation actions, training success, chosen]`` (a hyperparameter a method does not
    have is empty).
    """
    groups: dict[tuple[str, Hyperparameters], list[TuningResult]] = {}
    for r in results:
        groups.setdefault((r.spec.method, r.spec.hyper), []).append(r)
    order = list(groups)
    scores = {}
    for k, rs in groups.items():
        scores[k] = (
            float(np.mean([r.validation.success for r in rs])),
            float(np.mean([r.validation.sted for r in rs])),
            float(np.mean([r.validation.mean_actions for r in rs])),
            float(np.mean([r.train_success for r in rs])),
            len(rs),
        )
    chosen: dict[str, TuningChoice] = {}
    for method in dict.fromkeys(k[0] for k in order):
        cands = [k for k in order if k[0] == method]
        # highest success, then lowest STED, then the grid's order
        best = min(cands, key=lambda k: (-scores[k][0], scores[k][1], cands.index(k)))
        chosen[method] = TuningChoice(best[1], scores[best][0], scores[best][1])
    rows = []
    for k in order:
        succ, sted, acts, train, n = scores[k]
        h = k[1]
        rows.append(
            [
                "paper",
                k[0],
                *("" if v is None else v for v in h.to_dict().values()),
                n,
                succ,
                sted,
                acts,
                train,
                "yes" if chosen[k[0]].hyper == h else "",
            ]
        )
    return chosen, rows


TUNING_HEADER = [
    "scenario",
    "method",
    "gamma",
    "eta",
    "cost_scale",
    "neighbours",
    "width",
    "epochs",
    "n_seeds",
    "validation_success",
    "validation_sted",
    "validation_actions",
    "train_success",
    "chosen",
]
