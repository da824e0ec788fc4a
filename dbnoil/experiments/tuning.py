"""One tuning protocol for every method of the comparison (issue 8).

Each method (OIL, the baselines and the OIL-Q variant) gets its discount
``gamma`` and learning rate ``eta`` from the same grid; OIL also gets its cost
scale ``s`` (``learner.cost_scale``) from it, the only method-specific knob of the
imitation reward. OIL-Q, the same reward with another update, is tuned afterwards
at OIL's chosen scale, so that the two updates are compared on one cost. Every
configuration of the grid is trained with
the same budget as the reported runs (the profile's episodes) on the *tuning
seeds* ``experiment.tuning_seed + i`` and tested greedily, with Q* as the
reported tests are, from *validation starts* drawn with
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

import dataclasses
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil.config import Config
from dbnoil.errors import ConfigError, DataFormatError

__all__ = [
    "TUNED_METHODS",
    "TuningSpec",
    "check_disjoint",
    "plan_tuning",
    "read_tuning_result",
    "select",
    "tuning_seeds",
    "validation_start_seeds",
]

#: The methods tuned, in report order (the comparison's methods and the OIL-Q variant).
TUNED_METHODS = ("OIL", "Q-learning", "IRL", "SL", "OIL-Q")
_FIELDS = ("method", "gamma", "eta", "cost_scale", "seed", "episodes", "validation_starts")


@dataclass(frozen=True)
class TuningSpec:
    """One tuning run: a method with one configuration of the grid, on one tuning seed."""

    method: str
    gamma: float
    eta: float
    cost_scale: float | None
    seed: int
    episodes: int
    validation_starts: int

    @property
    def key(self) -> str:
        s = "" if self.cost_scale is None else f"_s{self.cost_scale:g}"
        return f"{self.method}_g{self.gamma:g}_e{self.eta:g}{s}_seed{self.seed}".replace(".", "p")

    @property
    def hyper(self) -> dict[str, float]:
        """The configuration, as :func:`dbnoil.baselines.methods.make_learner`'s ``hyper``."""
        h = {"gamma": self.gamma, "eta": self.eta}
        if self.cost_scale is not None:
            h["cost_scale"] = self.cost_scale
        return h

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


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
    """
    specs = []
    for method in methods:
        scales: Sequence[float | None] = (
            tuple(grid["cost_scale"]) if method in cost_scaled else (None,)
        )
        for gamma, eta, scale in itertools.product(grid["gamma"], grid["eta"], scales):
            for seed in tuning_seeds(n_tuning_seeds, config):
                specs.append(
                    TuningSpec(
                        method,
                        float(gamma),
                        float(eta),
                        None if scale is None else float(scale),
                        seed,
                        int(episodes),
                        int(validation_starts),
                    )
                )
    return specs


def validation_starts_for(spec: TuningSpec, config: Config) -> np.ndarray:
    """The validation starts of a tuning run (from the training annulus, like test starts)."""
    from dbnoil.world.arena import sample_starts

    i = spec.seed - config.experiment.tuning_seed
    rng = np.random.default_rng(validation_start_seeds(i + 1, config)[i])
    return sample_starts(spec.validation_starts, rng, config.world)


def execute_tuning_run(spec: TuningSpec, out: str) -> dict[str, Any]:
    """Train one configuration on one tuning seed; write ``OUT/tuning/<key>.json``."""
    from dbnoil._core.atomic import atomic_write
    from dbnoil.experiments.runs import _train_and_test, json_safe

    starts_cfg = _base_config(out)
    starts = validation_starts_for(spec, starts_cfg)
    i = spec.seed - starts_cfg.experiment.tuning_seed
    result = _train_and_test(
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
        tables=("qstar",),
    )
    data = {
        "key": spec.key,
        "spec": spec.to_dict(),
        "train_success": result["train"]["success"],
        "validation": result["test"]["validation"]["qstar"],
    }
    d = Path(out) / "tuning"
    d.mkdir(parents=True, exist_ok=True)
    with atomic_write(d / f"{spec.key}.json", "w") as fh:
        fh.write(json.dumps(json_safe(data), indent=1) + "\n")
    return data


def _base_config(out: str) -> Config:
    from dbnoil.config import load_config

    return load_config(Path(out) / "config.json")


def read_tuning_result(path: str | Path, spec: dict[str, Any] | None = None) -> dict[str, Any]:
    """A tuning run's file, its keys checked (and its spec equal to ``spec``)."""
    from dbnoil._core.safe_reading import read_json_file

    data = read_json_file(path, DataFormatError, max_bytes=2**20, expect=dict)

    def bad(msg: str) -> DataFormatError:
        return DataFormatError(msg, path=str(path))

    if set(data) != {"key", "spec", "train_success", "validation"}:
        raise bad("a tuning result has exactly key, spec, train_success and validation")
    if not isinstance(data["spec"], dict) or set(data["spec"]) != set(_FIELDS):
        raise bad(f"a tuning result's spec has exactly {list(_FIELDS)}")
    if spec is not None and data["spec"] != spec:
        raise bad("the tuning run's spec differs from the one planned")
    val = data["validation"]
    if not isinstance(val, dict):
        raise bad("validation must be an object")
    for k in ("success", "sted", "mean_actions"):
        v = val.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise bad(f"validation.{k} must be a finite number")
    return data


def select(results: Sequence[dict[str, Any]]) -> tuple[dict[str, dict[str, Any]], list[list[Any]]]:
    """The chosen configuration per method, and the grid's rows for ``tables/tuning.csv``.

    Returns ``(chosen, rows)``: ``chosen[method]`` holds ``gamma``, ``eta``,
    ``cost_scale`` (None where not tuned), ``success`` and ``sted`` (means over
    the tuning seeds); each row is ``[scenario, method, gamma, eta, cost_scale,
    n_seeds, validation success, validation STED, validation actions, training
    success, chosen]``.
    """
    groups: dict[tuple[str, float, float, float | None], list[dict[str, Any]]] = {}
    order: list[tuple[str, float, float, float | None]] = []
    for r in results:
        s = r["spec"]
        k = (s["method"], s["gamma"], s["eta"], s["cost_scale"])
        if k not in groups:
            groups[k] = []
            order.append(k)
        groups[k].append(r)
    scores = {}
    for k, rs in groups.items():
        scores[k] = (
            float(np.mean([r["validation"]["success"] for r in rs])),
            float(np.mean([r["validation"]["sted"] for r in rs])),
            float(np.mean([r["validation"]["mean_actions"] for r in rs])),
            float(np.mean([r["train_success"] for r in rs])),
            len(rs),
        )
    chosen: dict[str, dict[str, Any]] = {}
    for method in dict.fromkeys(k[0] for k in order):
        cands = [k for k in order if k[0] == method]
        # highest success, then lowest STED, then the grid's order
        best = min(cands, key=lambda k: (-scores[k][0], scores[k][1], cands.index(k)))
        chosen[method] = {
            "gamma": best[1],
            "eta": best[2],
            "cost_scale": best[3],
            "success": scores[best][0],
            "sted": scores[best][1],
        }
    rows = []
    for k in order:
        succ, sted, acts, train, n = scores[k]
        c = chosen[k[0]]
        is_chosen = (c["gamma"], c["eta"], c["cost_scale"]) == k[1:]
        rows.append(
            [
                "paper",
                k[0],
                k[1],
                k[2],
                "" if k[3] is None else k[3],
                n,
                succ,
                sted,
                acts,
                train,
                "yes" if is_chosen else "",
            ]
        )
    return chosen, rows


TUNING_HEADER = [
    "scenario",
    "method",
    "gamma",
    "eta",
    "cost_scale",
    "n_seeds",
    "validation_success",
    "validation_sted",
    "validation_actions",
    "train_success",
    "chosen",
]
