"""A learner measured against what it should beat, from the starts of held-out tracks.

A success rate alone says little in a world built from recordings: its goals are where
tracks happened to end (:func:`dbnoil.world.from_data.world_from_demonstrations`), and a
policy that heads straight for the nearest goal, or one that moves at random, may
succeed as often. :func:`compare_with_baselines` therefore runs, from the same starts,

* the learner (greedy on its Q-table or Q*, :meth:`OILLearner.evaluate
  <dbnoil.learner.oil.OILLearner.evaluate>`);
* ``"random"``: the learner's own action set, a uniform direction at the activated
  cluster's speed ``Psi`` (``evaluate(epsilon=1)``), the chance level;
* ``"nearest goal"``: the direction of the learner's action set that points most nearly
  at the nearest goal, at the same speed ``Psi`` (:class:`NearestGoalPolicy`);
* ``"behaviour cloning"``: the ``k``-nearest-neighbour policy cloned from the expert's
  training demonstrations (:func:`dbnoil.baselines.cloning.fit_cloned_policy`, ``k = 5``),
  in the same action set at the same speed, when the expert has a training record;
* any further policy given: an object with Stable-Baselines3's ``predict(observation)``
  on :class:`~dbnoil.learner.environment.LearnerActionsEnv`'s discrete actions;

and measures imitation by a distance that does not depend on the goals: STED and SSPD
(:mod:`dbnoil.evaluation.metrics`) of each policy's path against the held-out recorded
track that started there (or, in a teacher's world, the noise-free teacher from the
start). A :class:`ComparisonWarning` says when the learner's success is within
:data:`CHANCE_MARGIN` of random's.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any, Literal, Protocol

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil.baselines.cloning import fit_cloned_policy
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.evaluation.metrics import paired
from dbnoil.learner.environment import LearnerActionsEnv
from dbnoil.learner.oil import EvaluationResult, OILLearner
from dbnoil.world.arena import sample_starts
from dbnoil.world.teacher import teacher_trajectory

__all__ = [
    "CHANCE_MARGIN",
    "Comparison",
    "ComparisonWarning",
    "NearestGoalPolicy",
    "PolicyScore",
    "compare_with_baselines",
    "reference_paths",
]

#: A learner whose success rate is within this many points (fractions of 1) of the random
#: policy's is reported with a :class:`ComparisonWarning`.
CHANCE_MARGIN = 0.10


class ComparisonWarning(UserWarning):
    """A learner does not clearly beat chance (or the comparison is weaker than asked)."""


class DiscretePolicy(Protocol):
    """What :func:`compare_with_baselines` asks of an extra policy."""

    def predict(self, observation: Any, *args: Any, **kwargs: Any) -> tuple[Any, Any]: ...


@dataclass(frozen=True)
class PolicyScore:
    """One policy's test runs from the comparison's starts.

    Attributes
    ----------
    name : str
        ``"learner"``, ``"random"``, ``"nearest goal"`` or the name given.
    success, lost, outside : float
        Fractions of the runs that ended so.
    mean_actions : float
        Actions per run.
    sted, sspd : float or None
        Means over the runs of the distance of the path to the reference path from the
        same start (None without references).
    mean_r_hat : float or None
        The mean over the runs of the episode's mean ``R_hat`` (eq. (7)), for the policies
        run by the learner's loop (the learner and random; None for the others).
    """

    name: str
    success: float
    lost: float
    outside: float
    mean_actions: float
    sted: float | None
    sspd: float | None
    mean_r_hat: float | None = None

    def line(self) -> str:
        """One line of text: the name, the outcome rates, actions and distances."""
        dist = f", STED {self.sted:.4g}, SSPD {self.sspd:.4g}" if self.sted is not None else ""
        return (
            f"{self.name}: success {self.success:.3f}, lost {self.lost:.3f}, outside "
            f"{self.outside:.3f}, {self.mean_actions:.1f} actions per episode{dist}"
        )


@dataclass(frozen=True)
class Comparison:
    """:func:`compare_with_baselines`'s result.

    Attributes
    ----------
    scores : tuple of PolicyScore
        The learner first, then ``"random"``, ``"nearest goal"`` and the extra policies.
    reference : str or None
        What the paths were compared with: ``"held-out tracks"``, ``"teacher"`` or None.
    n_starts : int
        Runs per policy.
    table : str
        The learner's table (``"q"`` or ``"qstar"``).
    warnings : tuple of str
        What the :class:`ComparisonWarning` s said.
    """

    scores: tuple[PolicyScore, ...]
    reference: str | None
    n_starts: int
    table: str
    warnings: tuple[str, ...] = ()

    def score(self, name: str) -> PolicyScore:
        """The score of the policy called ``name``."""
        for s in self.scores:
            if s.name == name:
                return s
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``reference``, ``n_starts``, ``table``, ``warnings`` and ``policies``
        (one object per :class:`PolicyScore`)."""
        return {
            "reference": self.reference,
            "n_starts": self.n_starts,
            "table": self.table,
            "warnings": list(self.warnings),
            "policies": [asdict(s) for s in self.scores],
        }


class NearestGoalPolicy:
    """Head for the nearest goal with the learner's own actions.

    ``predict(obs)`` returns the index of the unit direction with the largest cosine to
    the nearest goal of ``world`` (ties: the lowest index), for
    :class:`~dbnoil.learner.environment.LearnerActionsEnv`, which moves it at the activated
    cluster's speed ``Psi`` (so that its only difference from the learner is the choice
    of direction).

    Parameters
    ----------
    world:
        The world (its goals).
    directions:
        ``(A, d)`` the unit directions of the actions.
    """

    def __init__(self, world: Any, directions: np.ndarray) -> None:
        self.goals = np.asarray(world.goals, dtype=np.float64).reshape(-1, world.dim)
        self.directions = np.asarray(directions, dtype=np.float64)

    def predict(self, observation: Any, *args: Any, **kwargs: Any) -> tuple[int, None]:
        """The action towards the nearest goal from the observation's position."""
        d = self.directions.shape[1]
        x = np.asarray(observation, dtype=np.float64)[:d]
        to_goals = self.goals - x
        g = to_goals[int(np.argmin(np.einsum("ij,ij->i", to_goals, to_goals)))]
        return int(np.argmax(self.directions @ g)), None


def _score(
    name: str,
    paths: list[np.ndarray],
    outcomes: list[str],
    n_actions: list[int],
    references: list[np.ndarray] | None,
    dt: float,
    mean_r_hat: float | None = None,
) -> PolicyScore:
    out = np.asarray(outcomes, dtype=object)
    sted = sspd = None
    if references is not None:
        ok = [i for i, p in enumerate(paths) if p.shape[0] >= 2 and references[i].shape[0] >= 2]
        if ok:
            a = [paths[i] for i in ok]
            b = [references[i] for i in ok]
            sted = float(np.mean(paired(a, b, "sted", dt=dt)))
            sspd = float(np.mean(paired(a, b, "sspd")))
    return PolicyScore(
        name=name,
        success=float(np.mean(out == "success")),
        lost=float(np.mean(out == "lost")),
        outside=float(np.mean(out == "outside")),
        mean_actions=float(np.mean(n_actions)) if n_actions else math.nan,
        sted=sted,
        sspd=sspd,
        mean_r_hat=mean_r_hat,
    )


def _from_evaluation(
    name: str, res: EvaluationResult, references: list[np.ndarray] | None, dt: float
) -> PolicyScore:
    return _score(
        name,
        res.trajectories,
        [str(o) for o in res.outcomes],
        [int(n) for n in res.n_actions],
        references,
        dt,
        float(np.nanmean(res.costs[:, 2])) if np.isfinite(res.costs[:, 2]).any() else None,
    )


def reference_paths(learner: OILLearner, starts: np.ndarray) -> tuple[str | None, list[np.ndarray]]:
    """What runs from ``starts`` are compared with when no held-out tracks are given.

    In a teacher's world (``world.start_points`` empty), the noise-free teacher from each
    start (:func:`dbnoil.world.teacher.teacher_trajectory`): ``"teacher"``. In a world
    from recorded demonstrations, the (filtered) demonstration of the expert's training
    set that started nearest: ``"training demonstrations"`` (tracks the expert was fitted
    on, a weaker test than held-out ones). ``(None, [])`` when neither is known.
    """
    world = learner.config.world
    expert = learner.expert
    if world.start_points:
        if expert.training is None:
            return None, []
        demos = [gs[:, : expert.dim] for gs in expert.training.split()]
        firsts = np.array([z[0] for z in demos])
        nearest = [int(np.argmin(np.linalg.norm(firsts - s, axis=1))) for s in starts]
        return "training demonstrations", [demos[i] for i in nearest]
    return "teacher", [
        teacher_trajectory(s, learner.config, noise=False).true_positions for s in starts
    ]


def _run_policy(
    env: LearnerActionsEnv, policy: DiscretePolicy, starts: np.ndarray
) -> tuple[list[np.ndarray], list[str], list[int]]:
    paths, outcomes, n_actions = [], [], []
    for s in starts:
        obs, info = env.reset(options={"start": s})
        done = False
        while not done:
            action, _ = policy.predict(obs)
            obs, _, terminated, truncated, info = env.step(int(np.asarray(action).item()))
            done = terminated or truncated
        paths.append(env.path)
        outcomes.append(str(info["outcome"]))
        n_actions.append(int(info["step"]))
    return paths, outcomes, n_actions


def compare_with_baselines(
    learner: OILLearner,
    held_out: Demonstrations | None = None,
    *,
    starts: np.ndarray | None = None,
    references: list[np.ndarray] | None = None,
    reference_name: str = "reference",
    n_starts: int = 300,
    seed: SeedLike = None,
    table: Literal["q", "qstar"] = "q",
    policies: dict[str, DiscretePolicy] | None = None,
    cloning: bool = True,
    warn: bool = True,
) -> Comparison:
    """The learner beside a random and a nearest-goal policy (and ``policies``), from the
    same starts, with STED and SSPD against held-out tracks.

    Parameters
    ----------
    learner:
        A trained learner.
    held_out:
        Recorded tracks the expert was not fitted on (in the learner's world and
        units, sampled at its ``dt``): every policy starts from each track's first
        position, and its path is compared with the track. ``None``: ``n_starts``
        starts drawn from the world (:func:`~dbnoil.world.arena.sample_starts`), compared
        with :func:`reference_paths` (the noise-free teacher from the same start in a
        teacher's world; the expert's nearest training demonstration in a world from
        data, with a warning). With ``seed``, the learner's runs are then those of
        ``learner.evaluate(n_starts, seed=seed, table=table)``, bit for bit.
    n_starts:
        Starts without ``held_out``.
    seed:
        Seed of the starts and of the random policy.
    table:
        The learner's table, as :meth:`OILLearner.evaluate
        <dbnoil.learner.oil.OILLearner.evaluate>` takes it.
    policies:
        Further policies by name (discrete actions of
        :class:`~dbnoil.learner.environment.LearnerActionsEnv`).
    cloning:
        Add behaviour cloning from the expert's training demonstrations (skipped, with
        a note in :attr:`Comparison.warnings`, for an expert without a training record).
    warn:
        Issue the :class:`ComparisonWarning` s (they are in the result either way).

    Returns
    -------
    Comparison

    Raises
    ------
    DataFormatError
        If ``held_out`` is not in the learner's dimension or a track starts outside the
        arena.
    ConfigError
        If an option is invalid.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    >>> learner = dbnoil.OILLearner(expert, seed=0).learn(200)
    >>> held_out = dbnoil.simulate_demonstrations(10, seed=7)
    >>> result = compare_with_baselines(learner, held_out, seed=0, warn=False)
    >>> [s.name for s in result.scores], result.reference
    (['learner', 'random', 'behaviour cloning', 'nearest goal'], 'held-out tracks')
    >>> result.score("nearest goal").success
    1.0
    """
    if not isinstance(learner, OILLearner):
        raise ConfigError(f"learner must be an OILLearner, got {type(learner).__name__}")
    world = learner.config.world
    dt = world.dt
    rng = as_generator(seed)
    if held_out is not None and (starts is not None or references is not None):
        raise ConfigError("give held_out, or starts (and references), not both")
    if references is not None and (starts is None or len(references) != len(starts)):
        raise ConfigError("references need starts, one reference path per start")
    reference: str | None
    if held_out is not None:
        if not isinstance(held_out, Demonstrations) or len(held_out) == 0:
            raise DataFormatError("held_out must be non-empty Demonstrations")
        tracks = [np.asarray(z, dtype=np.float64) for z in held_out.positions]
        if tracks[0].shape[1] != world.dim:
            raise DataFormatError(
                f"held_out has {tracks[0].shape[1]}-D positions, the learner's world "
                f"world.dim = {world.dim}"
            )
        starts = np.array([z[0] for z in tracks])
        center = np.asarray(world.arena_center, dtype=float)
        bad = np.flatnonzero(np.any(np.abs(starts - center) > world.half_sizes, axis=1))
        if bad.size:
            raise DataFormatError(
                f"held-out track {int(bad[0])} starts at {starts[bad[0]].tolist()}, outside "
                "the learner's arena"
            )
        references = tracks
        reference = "held-out tracks"
    elif starts is not None:
        starts = np.asarray(starts, dtype=np.float64)
        if references is not None:
            references = [np.asarray(r, dtype=np.float64) for r in references]
        reference = reference_name if references is not None else None
    else:
        # the draws of OILLearner.evaluate(n_starts, seed=seed): the same starts and runs
        starts = sample_starts(int(n_starts), rng, world)
        reference, found = reference_paths(learner, starts)
        references = found or None
    scores = [
        _from_evaluation(
            "learner", learner.evaluate(starts=starts, seed=rng, table=table), references, dt
        ),
        _from_evaluation(
            "random",
            learner.evaluate(starts=starts, seed=rng, table=table, epsilon=1.0),
            references,
            dt,
        ),
    ]
    said: list[str] = []
    training = learner.expert.training
    if cloning and training is not None:
        demos = [gs[:, : world.dim] for gs in training.split()]
        bc = fit_cloned_policy(demos, learner.config, kind="knn", k=5)
        res = bc.evaluate(learner.expert, learner.config, starts, directions=learner.directions)
        scores.append(_from_evaluation("behaviour cloning", res, references, dt))
    elif cloning:
        said.append("no behaviour cloning: the expert has no training record to clone")
    env = LearnerActionsEnv(learner.expert, learner.config)
    extra: dict[str, DiscretePolicy] = {
        "nearest goal": NearestGoalPolicy(world, learner.directions)
    }
    extra.update(policies or {})
    for name, policy in extra.items():
        paths, outcomes, n_actions = _run_policy(env, policy, starts)
        scores.append(_score(name, paths, outcomes, n_actions, references, dt))
    learner_s, random_s = scores[0].success, scores[1].success
    if learner_s - random_s < CHANCE_MARGIN:
        said.append(
            f"the learner's success ({100 * learner_s:.1f}%) is within "
            f"{100 * CHANCE_MARGIN:.0f} points of a random policy's ({100 * random_s:.1f}%) "
            "from the same starts: success here does not show imitation"
        )
    if reference is None:
        said.append(
            "no reference paths (a world from data and no held-out tracks): STED and SSPD "
            "are not measured; pass held-out recordings"
        )
    elif reference == "training demonstrations":
        said.append(
            "STED and SSPD are against the demonstrations the expert was fitted on (no "
            "held-out tracks given): pass held-out recordings for a test of imitation"
        )
    if warn:
        for text in said:
            warnings.warn(text, ComparisonWarning, stacklevel=2)
    return Comparison(
        scores=tuple(scores),
        reference=reference,
        n_starts=int(starts.shape[0]),
        table=table,
        warnings=tuple(said),
    )
