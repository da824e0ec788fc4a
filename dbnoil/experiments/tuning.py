"""One tuning protocol for every method of the comparison, per scenario, checked on fresh seeds.

Each method (OIL, the baselines and the OIL-Q variant) gets its discount
``gamma`` and learning rate ``eta`` from the same grid; OIL also gets its cost
scale ``s`` (``learner.cost_scale``) from it, the only method-specific knob of the
imitation reward; behaviour cloning its classifier's ``k``, or its network's width and
epochs. OIL-Q, the same reward with another update, is tuned afterwards at OIL's chosen
scale, so that the two updates are compared on one cost.

*Per scenario.* Every scenario that trains (:data:`dbnoil.world.scenarios.SCENARIOS`)
is tuned in its own world: each configuration is trained there with the same budget
as the reported runs (the profile's episodes) on the *tuning seeds*
``experiment.tuning_seed + i`` (at least three in the quick and paper profiles; a scenario
that refits its expert per seed uses each tuning seed's own demonstrations) and tested
greedily on its own policy (the Q-table of eq. (9)), as the reported claims test it,
from *validation starts* drawn with ``experiment.validation_seed + i``. A scenario that
reuses another's runs (``new_starts`` tests the paper world's runs from other starts)
reuses its choice: its runs are those runs, and tuning on its own starts would tune on
the shift that the scenario exists to measure.

*Successive halving over the tuning seeds* (``profile.halving``, :func:`_halving`;
Jamieson and Talwalkar 2016): every setting of the grid trains on the first tuning seed;
each method's best ``1 / halving`` of its settings, and every setting tied with them on
success, train on the other tuning seeds as well; a setting grown past an edge goes on
where its first-seed success reaches that cut. Only settings trained on every seed are
candidates.

*Selection* (:func:`select`): per scenario and method, the configuration with the
highest mean validation success; ties (frequent: many reach 100%) go to the lower mean
STED to the teacher's trajectories from the same starts, then to the order tried.

*A grid that grows past its edges* (:mod:`dbnoil.experiments.grid_search`): where the
choice lies on the grid's edge of a tuned axis, one more value beyond that edge is
tried (the other knobs at the choice's), again while it keeps winning, at most
``profile.edge_steps`` values per edge and never outside the knob's range.

*The check* (:func:`plan_check`): each chosen setting is trained anew on
``profile.check_seeds`` fresh seeds (``experiment.check_seed + i``, from starts drawn with
``experiment.check_start_seed + i``), which neither tune nor are reported, and its
success and STED there stand beside the grid's best (its tuning score) in
``tables/tuning_check.csv``: a choice that won by luck on the tuning seeds shows as a
drop.

Neither the tuning nor the check seeds overlap the reported seeds ``0 .. n-1`` nor
their test starts (``experiment.test_seed + s``): :func:`check_disjoint` refuses a
reproduction where they would. Each run is a file ``OUT/tuning/<key>.json``; a rerun
with the same ``--out`` reuses them; the choice is written to ``OUT/tuning/chosen.json``
(by scenario, then method) and ``tables/tuning.csv`` (every configuration tried).
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.baselines.irl_rewards import IRL_REWARDS
from dbnoil.baselines.methods import CLONING_METHODS
from dbnoil.config import Config, load_config
from dbnoil.errors import ConfigError
from dbnoil.experiments.files import read_tuning_result
from dbnoil.experiments.grid_search import SearchResult, grid_search
from dbnoil.experiments.results import TuningChoice, TuningResult, TuningSpec, json_safe
from dbnoil.experiments.runs import RATE, Profile, mean_ci, train_and_test
from dbnoil.world.arena import sample_starts
from dbnoil.world.scenarios import get_scenario

__all__ = [
    "CHECK_HEADER",
    "TUNED_METHODS",
    "TUNING_HEADER",
    "Tuning",
    "TuningChoice",
    "TuningResult",
    "TuningSpec",
    "check_disjoint",
    "check_rows",
    "check_seeds",
    "check_start_seeds",
    "execute_tuning_run",
    "grid_settings",
    "plan_check",
    "plan_tuning",
    "read_tuning_result",
    "select",
    "setting_label",
    "tune",
    "tuned_scenarios",
    "tuning_seeds",
    "validation_start_seeds",
    "validation_starts_for",
]

#: The methods tuned, in report order (the comparison's methods and the OIL-Q variant).
TUNED_METHODS = (
    "OIL", "Q-learning", "IRL", "SL", "BC-kNN", "BC-MLP", "Step-cost", "Shaping", "OIL-Q"
)


def tuning_seeds(n: int, config: Config) -> list[int]:
    """The learner seeds of the tuning runs: ``experiment.tuning_seed + i``."""
    return [config.experiment.tuning_seed + i for i in range(int(n))]


def validation_start_seeds(n: int, config: Config) -> list[int]:
    """The seeds of the validation starts of tuning seed ``i``: ``experiment.validation_seed + i``."""
    return [config.experiment.validation_seed + i for i in range(int(n))]


def check_seeds(n: int, config: Config) -> list[int]:
    """The fresh learner seeds of the check: ``experiment.check_seed + i``."""
    return [config.experiment.check_seed + i for i in range(int(n))]


def check_start_seeds(n: int, config: Config) -> list[int]:
    """The seeds of the check's starts of fresh seed ``i``: ``experiment.check_start_seed + i``."""
    return [config.experiment.check_start_seed + i for i in range(int(n))]


def check_disjoint(
    n_seeds: int, n_tuning_seeds: int, config: Config, n_check_seeds: int = 0
) -> None:
    """Refuse tuning, check or start seeds that overlap one another or the reported ones.

    Reported runs train with seeds ``0 .. n_seeds-1`` and test from starts seeded
    ``test_seed + s``. The learner seeds (reported, tuning, check) must be pairwise
    disjoint, and so must the start seeds (test, validation, check starts); no learner
    seed may equal a start seed either.
    """
    reported = set(range(int(n_seeds)))
    tests = {config.experiment.test_seed + s for s in reported}
    tuning = set(tuning_seeds(n_tuning_seeds, config))
    validation = set(validation_start_seeds(n_tuning_seeds, config))
    fresh = set(check_seeds(n_check_seeds, config))
    fresh_starts = set(check_start_seeds(n_check_seeds, config))
    clashes = []
    if tuning & reported:
        clashes.append("tuning seeds and reported seeds")
    if validation & tests:
        clashes.append("validation starts and test starts")
    if fresh & (reported | tuning):
        clashes.append("check seeds and reported or tuning seeds")
    if fresh_starts & (tests | validation):
        clashes.append("check starts and test or validation starts")
    if (reported | tuning | fresh) & (tests | validation | fresh_starts):
        clashes.append("learner seeds and start seeds")
    if clashes:
        raise ConfigError(
            "the tuning protocol would reuse what it must not ("
            + "; ".join(clashes)
            + "): choose experiment.tuning_seed, validation_seed, check_seed and "
            f"check_start_seed far from 0 .. {n_seeds - 1} and experiment.test_seed = "
            f"{config.experiment.test_seed}"
        )


def grid_settings(
    method: str, grid: Mapping[str, Sequence[Any]], cost_scaled: Sequence[str] = ("OIL",)
) -> list[Hyperparameters]:
    """A method's settings of the grid, in the grid's order.

    The methods in ``cost_scaled`` also span ``grid["cost_scale"]``; the others keep
    the default scale. Behaviour cloning spans its classifier's grid instead
    (``neighbours`` for BC-kNN, ``width`` x ``epochs`` for BC-MLP). IRL also spans its
    reward's variants (``grid["irl_reward"]``, by default every one of
    :data:`~dbnoil.baselines.irl_rewards.IRL_REWARDS`; a choice, so no grid grows past it).
    """
    if method in CLONING_METHODS:
        if CLONING_METHODS[method] == "knn":
            return [Hyperparameters(neighbours=int(k)) for k in grid["neighbours"]]
        return [
            Hyperparameters(width=int(w), epochs=int(e))
            for w, e in itertools.product(grid["width"], grid["epochs"])
        ]
    scales: Sequence[float | None] = tuple(grid["cost_scale"]) if method in cost_scaled else (None,)
    variants: Sequence[str | None] = (
        tuple(grid.get("irl_reward", IRL_REWARDS)) if method == "IRL" else (None,)
    )
    return [
        Hyperparameters(gamma=gamma, eta=eta, cost_scale=scale, irl_reward=variant)
        for gamma, eta, scale, variant in itertools.product(
            grid["gamma"], grid["eta"], scales, variants
        )
    ]


def plan_tuning(
    grid: Mapping[str, Sequence[Any]],
    n_tuning_seeds: int,
    episodes: int,
    validation_starts: int,
    config: Config,
    methods: Sequence[str] = TUNED_METHODS,
    cost_scaled: Sequence[str] = ("OIL",),
    scenario: str = "paper",
) -> list[TuningSpec]:
    """Every tuning run of the grid in one scenario: each method x its settings
    (:func:`grid_settings`) x each tuning seed, with one budget."""
    return [
        TuningSpec(method, hyper, seed, int(episodes), int(validation_starts), scenario=scenario)
        for method in methods
        for hyper in grid_settings(method, grid, cost_scaled)
        for seed in tuning_seeds(n_tuning_seeds, config)
    ]


def tuned_scenarios(profile: Profile) -> tuple[str, ...]:
    """The scenarios tuned in their own world: those of ``profile`` that train."""
    return tuple(s for s in profile.scenarios if get_scenario(s).trains)


def validation_starts_for(spec: TuningSpec, config: Config) -> np.ndarray:
    """The starts a tuning or check run is tested from (from the training annulus, like
    test starts): seeded ``validation_seed + i`` for tuning seed ``i``, ``check_start_seed +
    i`` for fresh seed ``i``."""
    rng = np.random.default_rng(_start_seed(spec, config))
    return sample_starts(spec.validation_starts, rng, config.world)


def _start_seed(spec: TuningSpec, config: Config) -> int:
    """The seed of a tuning or check run's starts (and of its greedy tie-breaks)."""
    ex = config.experiment
    if spec.role == "check":
        return ex.check_start_seed + (spec.seed - ex.check_seed)
    return ex.validation_seed + (spec.seed - ex.tuning_seed)


def execute_tuning_run(spec: TuningSpec, out: str | os.PathLike[str]) -> TuningResult:
    """Train one configuration on one tuning (or fresh) seed in its scenario's world;
    write ``OUT/tuning/<key>.json``."""
    starts_cfg = load_config(Path(out) / "config.json")
    starts = validation_starts_for(spec, starts_cfg)
    run = train_and_test(
        out,
        scenario=spec.scenario,
        method=spec.method,
        policy="global",
        rho=None,
        seed=spec.seed,
        episodes=spec.episodes,
        hyper=spec.hyper,
        state_cost=None,
        test_sets={"validation": starts},
        eval_seed=_start_seed(spec, starts_cfg),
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


#: A setting's score in the search: ``(0, -success, STED)`` for a setting trained on every
#: tuning seed, ``(1, -success, STED)`` for one the halving stopped after the first.
Score = tuple[float, float, float]


#: A group of the search: ``(scenario, method)``.
Group = tuple[str, str]
#: Runs tuning specs (in parallel where it can) and gives their results, in order.
Runner = Callable[[Sequence[TuningSpec]], Sequence[TuningResult]]


def _mean_scores(results: Sequence[TuningResult]) -> tuple[float, float, float, float]:
    """Mean validation success, STED, actions and training success over seeds."""
    return (
        float(np.mean([r.validation.success for r in results])),
        float(np.mean([r.validation.sted for r in results])),
        float(np.mean([r.validation.mean_actions for r in results])),
        float(np.mean([r.train_success for r in results])),
    )


@dataclass
class Tuning:
    """A finished tuning stage.

    Attributes
    ----------
    chosen:
        ``chosen[scenario][method]``: the chosen setting and its mean validation scores.
    searches:
        Each ``(scenario, method)``'s :class:`~dbnoil.experiments.grid_search.SearchResult`.
    results:
        Every tuning run's result (the check's excluded).
    check:
        The check's results (the chosen settings on the fresh seeds).
    """

    chosen: dict[str, dict[str, TuningChoice]]
    searches: dict[Group, SearchResult[Group]]
    results: list[TuningResult]
    check: list[TuningResult] = field(default_factory=list)


def tune(
    profile: Profile,
    config: Config,
    run: Runner,
    *,
    scenarios: Sequence[str] | None = None,
    methods: Sequence[str] = TUNED_METHODS,
) -> Tuning:
    """Tune every method in every scenario that trains, growing the grid past its edges.

    ``run`` executes a batch of :class:`TuningSpec` (the reproduction runs them through
    joblib and reuses finished files); each round of the search is one batch. OIL-Q is
    searched after the others, at OIL's chosen cost scale in each scenario. The check
    (:func:`plan_check`) runs last when ``profile.check_seeds`` is positive.
    """
    scen = tuned_scenarios(profile) if scenarios is None else tuple(scenarios)
    grid = profile.grid()
    seeds = tuning_seeds(profile.tuning_seeds, config)
    results: list[TuningResult] = []

    def train(pairs: Sequence[tuple[Group, Hyperparameters]], on: Sequence[int]) -> list[Any]:
        """Each pair's results on the seeds ``on``, in order."""
        specs = [
            TuningSpec(m, h, seed, profile.episodes, profile.validation_starts, scenario=sc)
            for (sc, m), h in pairs
            for seed in on
        ]
        got = list(run(specs))
        results.extend(got)
        n = len(on)
        return [got[i * n : (i + 1) * n] for i in range(len(pairs))]

    def evaluator() -> Callable[[list[tuple[Group, Hyperparameters]]], list[Score]]:
        # each group's cut: minus the first-seed success a setting must reach to go on
        cuts: dict[Group, float] = {}

        def evaluate(batch: list[tuple[Group, Hyperparameters]]) -> list[Score]:
            if profile.halving <= 1 or len(seeds) == 1:
                return [(0.0, *_score(rs)) for rs in train(batch, seeds)]
            return _halving(batch, seeds, profile.halving, train, cuts)

        return evaluate

    first = [m for m in methods if m != "OIL-Q"]
    groups = {(sc, m): grid_settings(m, grid) for sc in scen for m in first}
    searches = grid_search(groups, evaluator(), max_steps=profile.edge_steps)
    if "OIL-Q" in methods:
        later: dict[Group, list[Hyperparameters]] = {}
        for sc in scen:
            scale = searches[(sc, "OIL")].best.cost_scale if (sc, "OIL") in searches else None
            g = {**grid, "cost_scale": (scale,)} if scale is not None else grid
            later[(sc, "OIL-Q")] = grid_settings("OIL-Q", g, cost_scaled=("OIL-Q",))
        searches.update(grid_search(later, evaluator(), max_steps=profile.edge_steps))
    chosen, _ = select(results, searches)
    outcome = Tuning(chosen, searches, results)
    if profile.check_seeds > 0:
        outcome.check = list(run(plan_check(chosen, profile, config)))
    return outcome


def _score(rs: Sequence[TuningResult]) -> tuple[float, float]:
    success, sted, _, _ = _mean_scores(rs)
    return -success, sted


def _halving(
    batch: list[tuple[Group, Hyperparameters]],
    seeds: Sequence[int],
    keep: int,
    train: Callable[[Sequence[tuple[Group, Hyperparameters]], Sequence[int]], list[Any]],
    cuts: dict[Group, float],
) -> list[Score]:
    """Successive halving over the tuning seeds, one round of the search.

    Every setting of ``batch`` trains on the first tuning seed. In the grid's round (a
    group not yet in ``cuts``) the group's cut is the first-seed success of its
    ``ceil(n / keep)``-th best of its ``n`` settings, and every setting that reaches the cut
    trains on the other seeds too: the best ``1 / keep`` and every setting tied with them on
    success (one seed's STED, which only breaks ties in the final choice, eliminates
    nothing; where many settings reach 100% on the first seed, all of them go on). A
    setting grown past an edge later trains on the other seeds when its first-seed success
    reaches its group's cut. A setting trained on every seed outranks one that was not (its
    score's first element is 0, not 1), so only those can be chosen.
    """
    first = train(batch, seeds[:1])
    one = [_score(rs) for rs in first]
    by_group: dict[Group, list[int]] = {}
    for i, (group, _) in enumerate(batch):
        by_group.setdefault(group, []).append(i)
    carried: list[int] = []
    for group, members in by_group.items():
        if group not in cuts:
            ranked = sorted(members, key=lambda i: (one[i], members.index(i)))
            cuts[group] = one[ranked[-(-len(members) // keep) - 1]][0]  # minus its success
        carried += [i for i in members if one[i][0] <= cuts[group]]
    scores: list[Score] = [(1.0, *sc) for sc in one]
    rest = train([batch[i] for i in carried], seeds[1:]) if carried else []
    for i, rs in zip(carried, rest, strict=True):
        scores[i] = (0.0, *_score([*first[i], *rs]))
    return scores


def plan_check(
    chosen: Mapping[str, Mapping[str, TuningChoice]], profile: Profile, config: Config
) -> list[TuningSpec]:
    """The check: each chosen setting of each scenario on each fresh seed (``role="check"``)."""
    return [
        TuningSpec(
            method,
            choice.hyper,
            seed,
            profile.episodes,
            profile.validation_starts,
            scenario=scenario,
            role="check",
        )
        for scenario, by_method in chosen.items()
        for method, choice in by_method.items()
        for seed in check_seeds(profile.check_seeds, config)
    ]


def select(
    results: Sequence[TuningResult],
    searches: Mapping[Group, SearchResult[Group]] | None = None,
) -> tuple[dict[str, dict[str, TuningChoice]], list[list[Any]]]:
    """The chosen configuration per scenario and method, and the rows of ``tables/tuning.csv``.

    Returns ``(chosen, rows)``: ``chosen[scenario][method]`` holds the hyperparameters
    (``cost_scale`` None where not tuned) and their mean validation ``success`` and
    ``sted`` over the tuning seeds: among the settings trained on the most seeds (those
    the halving carried), the highest success, then the lowest STED, then the
    order tried. Each row is ``[scenario, method, gamma, eta, cost_scale, neighbours,
    width, epochs, irl_reward, n_seeds, validation success, validation STED, validation actions,
    training success, chosen, round]`` (a hyperparameter a method does not have is
    empty; ``round`` is 0 for the grid, ``k`` for the ``k``-th extension past its edge,
    from ``searches``). Check runs (``role="check"``) are left out.
    """
    groups: dict[tuple[str, str, Hyperparameters], list[TuningResult]] = {}
    for r in results:
        if r.spec.role != "tune":
            continue
        groups.setdefault((r.spec.scenario, r.spec.method, r.spec.hyper), []).append(r)
    order = list(groups)
    scores = {k: _mean_scores(rs) for k, rs in groups.items()}
    chosen: dict[str, dict[str, TuningChoice]] = {}
    for sc, method in dict.fromkeys(k[:2] for k in order):
        cands = [k for k in order if k[:2] == (sc, method)]
        # a setting the halving stopped after fewer seeds is not a candidate
        most = max(len(groups[k]) for k in cands)
        cands = [k for k in cands if len(groups[k]) == most]
        # highest success, then lowest STED, then the order tried
        best = min(cands, key=lambda k: (-scores[k][0], scores[k][1], cands.index(k)))
        chosen.setdefault(sc, {})[method] = TuningChoice(best[2], scores[best][0], scores[best][1])
    rows = []
    for k in order:
        succ, sted, acts, train = scores[k]
        sc, method, h = k
        search = (searches or {}).get((sc, method))
        rnd = search.rounds.get(h, 0) if search is not None else 0
        rows.append(
            [
                sc,
                method,
                *("" if v is None else v for v in h.to_dict().values()),
                len(groups[k]),
                succ,
                sted,
                acts,
                train,
                "yes" if chosen[sc][method].hyper == h else "",
                rnd,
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
    "irl_reward",
    "n_seeds",
    "validation_success",
    "validation_sted",
    "validation_actions",
    "train_success",
    "chosen",
    "round",
]


def check_rows(
    chosen: Mapping[str, Mapping[str, TuningChoice]], check: Sequence[TuningResult]
) -> list[list[Any]]:
    """The rows of ``tables/tuning_check.csv``: each chosen setting's score on the tuning
    seeds (the grid's best) beside its score on the fresh seeds.

    Each row is ``[scenario, method, setting, tuning success, tuning STED, n fresh seeds,
    fresh success, its 95% interval (low, high), fresh STED, success drop]`` (the drop is the
    tuning success minus the fresh one: positive where the choice did worse on fresh seeds).
    """
    by: dict[tuple[str, str], list[TuningResult]] = {}
    for r in check:
        by.setdefault((r.spec.scenario, r.spec.method), []).append(r)
    rows = []
    for sc, methods in chosen.items():
        for method, choice in methods.items():
            fresh = by.get((sc, method), [])
            if not fresh:
                continue
            m, lo, hi = mean_ci([r.validation.success for r in fresh], bounds=RATE)
            sted = float(np.mean([r.validation.sted for r in fresh]))
            rows.append(
                [
                    sc,
                    method,
                    setting_label(choice.hyper),
                    choice.success,
                    choice.sted,
                    len(fresh),
                    m,
                    lo,
                    hi,
                    sted,
                    choice.success - m,
                ]
            )
    return rows


CHECK_HEADER = [
    "scenario",
    "method",
    "setting",
    "tuning_success",
    "tuning_sted",
    "n_fresh_seeds",
    "fresh_success",
    "fresh_success_lo",
    "fresh_success_hi",
    "fresh_sted",
    "success_drop",
]


def setting_label(h: Hyperparameters) -> str:
    """A setting in words: ``"gamma 0.95, eta 0.3, cost scale 2"``, ``"k 5"``.

    >>> setting_label(Hyperparameters(gamma=0.95, eta=0.3))
    'gamma 0.95, eta 0.3'
    >>> setting_label(Hyperparameters(width=32, epochs=300))
    'width 32, epochs 300'
    >>> setting_label(Hyperparameters(gamma=0.6, eta=0.1, irl_reward="goal"))
    'gamma 0.6, eta 0.1, IRL reward goal'
    """
    names = {"cost_scale": "cost scale", "neighbours": "k", "irl_reward": "IRL reward"}
    return ", ".join(
        f"{names.get(k, k)} {v if isinstance(v, str) else format(v, 'g')}"
        for k, v in h.to_dict().items()
        if v is not None
    )
