"""The ``teacher_change`` experiment: the teacher's field turns from radial to a 60 degree
swirl during the online phase, and new demonstrations arrive in batches.

For one seed (:func:`run_teacher_change`):

1. the expert is fitted on ``n_old`` demonstrations of the radial teacher;
2. ``n_batches`` batches of ``batch_size`` demonstrations of the swirling teacher arrive;
   after each, three experts are scored on ``n_held_out`` held-out swirling
   demonstrations (the new behaviour): the **static** expert (never updated), the
   **updated** one (:meth:`~dbnoil.expert.dbn.ExpertDBN.update` with ``forgetting``), and
   a **refit** on every demonstration so far (the upper reference), by the held-out
   log-likelihood of the DBN (the switching view: the CLG dynamics) and of the HMM view;
3. two learners train for ``episodes`` episodes from the same seed, the batches arriving
   at ``arrivals`` (episodes): one keeps the static expert, the other follows the updated
   one (:class:`~dbnoil.learner.online_model.FollowTeacher`); both are tested greedily
   from ``test_starts`` new starts, by their success and their STED to the swirling
   teacher's own path from the same start;
4. the time of one update with one trajectory against a refit on all the data (medians,
   measured before the learners train, in the same process).

:func:`summarize` pairs the seeds (Wilcoxon signed-rank tests, rank-biserial effect sizes).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.evaluation.metrics import paired
from dbnoil.evaluation.stats import PairedTest, paired_comparison
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.fitting import fit_expert, generalized_states_of
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.online_model import FollowTeacher
from dbnoil.world.arena import sample_starts
from dbnoil.world.scenarios import SWIRL_DEGREES
from dbnoil.world.teacher import simulate_demonstrations, teacher_paths

__all__ = ["TeacherChangeResult", "joined", "run_teacher_change", "summarize"]


class TeacherChangeResult(NamedTuple):
    """One seed of the experiment (see the module docstring); log-likelihoods are sums over
    the held-out demonstrations, one per batch."""

    seed: int
    loglik_static: np.ndarray
    loglik_updated: np.ndarray
    loglik_refit: np.ndarray
    hmm_static: np.ndarray
    hmm_updated: np.ndarray
    hmm_refit: np.ndarray
    success_static: float
    success_updated: float
    sted_static: float
    sted_updated: float
    update_seconds: float
    refit_seconds: float
    n_clusters: int


def joined(parts: Sequence[Demonstrations]) -> Demonstrations:
    """Several demonstration sets as one (ids ``"<part>_<id>"``)."""
    pos: list[np.ndarray] = []
    times: list[np.ndarray] = []
    true: list[np.ndarray] = []
    ids: list[str] = []
    for k, d in enumerate(parts):
        pos += list(d.positions)
        times += list(d.times)
        true += list(d.true_positions) if d.true_positions is not None else list(d.positions)
        ids += [f"{k}_{i}" for i in d.ids]
    return Demonstrations(tuple(pos), tuple(times), tuple(ids), tuple(true))


def _ll(model: ExpertDBN, seqs: list[np.ndarray], view: str) -> float:
    return float(sum(model.log_likelihood(seqs, view=view, initial="prior")))  # type: ignore[arg-type]


def run_teacher_change(
    seed: int,
    *,
    n_old: int = 100,
    n_batches: int = 6,
    batch_size: int = 5,
    n_held_out: int = 30,
    forgetting: float = 0.1,
    episodes: int = 1500,
    arrivals: Sequence[int] | None = None,
    test_starts: int = 100,
    config: Config | None = None,
    timing_repeats: int = 21,
) -> TeacherChangeResult:
    """One seed of the teacher-change experiment (see the module docstring)."""
    cfg = Config() if config is None else config
    swirl = cfg.with_updates(teacher={"swirl": SWIRL_DEGREES})
    base = 10_000 * (seed + 1)
    old = simulate_demonstrations(n_old, seed=base + 1, config=cfg)
    held = simulate_demonstrations(n_held_out, seed=base + 2, config=swirl)
    batches = [
        simulate_demonstrations(batch_size, seed=base + 10 + b, config=swirl)
        for b in range(n_batches)
    ]
    expert = fit_expert(old, cfg, seed=seed)
    seqs = generalized_states_of(expert, held)
    upd = expert
    rows: dict[str, list[float]] = {k: [] for k in ("ls", "lu", "lr", "hs", "hu", "hr")}
    for b, batch in enumerate(batches):
        upd = upd.update(batch, forgetting=forgetting, seed=seed + b)
        refit = fit_expert(joined([old, *batches[: b + 1]]), cfg, seed=seed)
        for key, model, view in (
            ("ls", expert, "switching"), ("lu", upd, "switching"), ("lr", refit, "switching"),
            ("hs", expert, "hmm"), ("hu", upd, "hmm"), ("hr", refit, "hmm"),
        ):  # fmt: skip
            rows[key].append(_ll(model, seqs, view))
    # speed: one update with one trajectory against a refit on every demonstration
    one = batches[-1][:1]
    t_upd, t_fit = [], []
    everything = joined([old, *batches])
    for _ in range(timing_repeats):
        t0 = time.perf_counter()
        upd.update(one, forgetting=forgetting, seed=0)
        t_upd.append(time.perf_counter() - t0)
    for _ in range(max(1, timing_repeats // 2)):
        t0 = time.perf_counter()
        fit_expert(everything, cfg, seed=seed)
        t_fit.append(time.perf_counter() - t0)
    # the learners: the batches arrive during training
    if arrivals is None:
        arrivals = [episodes // 2 + k * (episodes // (4 * n_batches)) for k in range(n_batches)]
    static = OILLearner(expert, cfg, seed=seed).learn(episodes)
    follow = FollowTeacher(
        list(zip(arrivals, batches, strict=True)), forgetting=forgetting, seed=seed
    )
    moving = OILLearner(expert, cfg, seed=seed).learn(episodes, callback=follow)
    starts = sample_starts(test_starts, np.random.default_rng(base + 3), cfg.world)
    reference = teacher_paths(starts, swirl)
    out = []
    for learner in (static, moving):
        res = learner.evaluate(starts=starts, table="q")
        dist = paired(res.trajectories, reference, "sted", dt=cfg.world.dt)
        out.append((float(np.mean(res.outcomes == "success")), float(np.mean(dist))))
    return TeacherChangeResult(
        seed,
        *(np.array(rows[k]) for k in ("ls", "lu", "lr", "hs", "hu", "hr")),
        out[0][0],
        out[1][0],
        out[0][1],
        out[1][1],
        float(np.median(t_upd)),
        float(np.median(t_fit)),
        int(upd.n_clusters),
    )


def summarize(results: Sequence[TeacherChangeResult]) -> dict[str, Any]:
    """The paired comparisons over the seeds: the final held-out log-likelihood (updated
    against static, updated against refit, and the relative gap to the refit), the
    learners' STED to the new teacher and success, and the update's speed-up."""
    last = {f: np.array([getattr(r, f)[-1] for r in results]) for f in (
        "loglik_static", "loglik_updated", "loglik_refit", "hmm_static", "hmm_updated", "hmm_refit",
    )}  # fmt: skip
    gap = (last["loglik_updated"] - last["loglik_refit"]) / np.abs(last["loglik_refit"])
    gap_static = (last["loglik_static"] - last["loglik_refit"]) / np.abs(last["loglik_refit"])
    arr = {f: np.array([getattr(r, f) for r in results]) for f in (
        "sted_static", "sted_updated", "success_static", "success_updated",
        "update_seconds", "refit_seconds",
    )}  # fmt: skip
    tests: dict[str, PairedTest] = {
        "loglik updated vs static": paired_comparison(last["loglik_updated"], last["loglik_static"]),
        "loglik updated vs refit": paired_comparison(last["loglik_updated"], last["loglik_refit"]),
        "hmm updated vs static": paired_comparison(last["hmm_updated"], last["hmm_static"]),
        "sted updated vs static": paired_comparison(arr["sted_updated"], arr["sted_static"]),
        "success updated vs static": paired_comparison(
            arr["success_updated"], arr["success_static"], zero_method="pratt"
        ),
    }
    return {
        "n_seeds": len(results),
        "gap_updated_to_refit": gap,
        "gap_static_to_refit": gap_static,
        "speedup": arr["refit_seconds"] / arr["update_seconds"],
        "tests": {k: dataclasses.asdict(v) for k, v in tests.items()},
        **{k: v for k, v in last.items()},
        **arr,
    }
