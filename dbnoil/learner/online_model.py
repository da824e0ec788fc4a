"""The learner's own model and an expert that follows the teacher, during training.

Two callbacks for :meth:`dbnoil.learner.oil.OILLearner.learn` (the paper's future work:
"applying the GNG on the learning model during the online phase to update the transition
matrix in real-time"):

* :class:`OnlineModel`: every ``every`` episodes the learner's own generalized states
  (its paths, through the expert's Null Force Filter) feed **its own** GNG-U and transition
  matrix (an :class:`~dbnoil.expert.dbn.ExpertDBN` fitted on its first episodes, then
  :meth:`~dbnoil.expert.dbn.ExpertDBN.update`-d); before each update, the model's one-step
  prediction of the learner's next cluster (``argmax_j T[s_t, j]`` against the cluster the
  next step activates, eq. (5)) is scored on the new episodes and logged
  (:attr:`OnlineModel.history`).
* :class:`FollowTeacher`: new demonstrations arrive at given episodes (a stream); the
  learner's expert is updated by them and its imitation costs follow the updated expert
  from the next episode on (:func:`follow_expert`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np

from dbnoil._core.seeding import SeedLike
from dbnoil._core.validation import int_at_least
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.fitting import fit_expert
from dbnoil.expert.inference import nearest_cluster
from dbnoil.learner.callbacks import Callback
from dbnoil.learner.imitation_cost import CostModel

__all__ = ["FollowTeacher", "ModelRow", "OnlineModel", "episode_paths", "follow_expert"]


def episode_paths(learner: Any, first_episode: int = 0) -> list[np.ndarray]:
    """The learner's recorded paths from ``first_episode`` on: one ``(n_i, d)`` array of the
    positions it acted from per episode (episodes of fewer than 3 steps left out)."""
    pos, _, ep = learner.pairs()
    keep = ep >= first_episode
    pos, ep = pos[keep], ep[keep]
    if ep.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(ep)) + 1
    return [p for p in np.split(pos, cuts) if len(p) >= 3]


def follow_expert(learner: Any, expert: ExpertDBN) -> None:
    """Make ``learner`` imitate ``expert`` from its next episode on: its expert, its cost
    tables (:class:`~dbnoil.learner.imitation_cost.CostModel` with its configuration's
    settings) and the clusters of its recorded pairs (eq. (5) under the new expert, so that
    Q* reads the new cluster speeds); a Q* built before is discarded."""
    if not isinstance(expert, ExpertDBN):
        raise ConfigError(f"expert must be an ExpertDBN, got {type(expert).__name__}")
    if expert.dim != learner.expert.dim or expert.dt != learner.expert.dt:
        raise ConfigError(
            f"the new expert ({expert.dim}-D, dt = {expert.dt:g} s) does not fit the learner's "
            f"world ({learner.expert.dim}-D, dt = {learner.expert.dt:g} s)"
        )
    lc = learner.config.learner
    learner.expert = expert
    learner.costs = CostModel.from_expert(
        expert,
        activation=lc.activation,
        kind=lc.abnormality,
        scale=lc.cost_scale,
        reading=lc.state_cost,
    )
    learner._bundles = None  # the episode loop's cost tables are rebuilt from the new model
    pos, act, ep, _ = learner._all_pairs()
    if len(pos):
        clusters = np.atleast_1d(learner.costs.activated(np.asarray(pos)))
        learner._pairs = [(pos, act, ep, clusters.astype(np.int64))]
    learner.qstar = None


class ModelRow(NamedTuple):
    """One update of the learner's own model (:attr:`OnlineModel.history`).

    Attributes
    ----------
    episode:
        The learner's episode count at the update.
    n_paths, n_steps:
        The episodes (of at least 3 steps) and steps that fed it.
    n_clusters:
        The model's clusters after the update.
    prediction_accuracy:
        The fraction of the new steps whose next cluster the model predicted before the
        update (NaN for the first fit, which has no model before it).
    """

    episode: int
    n_paths: int
    n_steps: int
    n_clusters: int
    prediction_accuracy: float


def _demonstrations(paths: list[np.ndarray], dt: float, first_id: int) -> Demonstrations:
    return Demonstrations.from_arrays(
        paths, dt=dt, ids=list(range(first_id, first_id + len(paths)))
    )


def _next_cluster_accuracy(model: ExpertDBN, paths: list[np.ndarray]) -> float:
    """How often ``argmax_j T[s_t, j]`` names the cluster of step ``t + 1`` (eq. (5) on the
    positions), over every step of ``paths`` with a successor."""
    hits = total = 0
    T = model.transition_matrix
    for x in paths:
        s = np.atleast_1d(nearest_cluster(model.means[:, : model.dim], x))
        if len(s) < 2:
            continue
        predicted = np.argmax(T[s[:-1]], axis=1)
        hits += int((predicted == s[1:]).sum())
        total += len(s) - 1
    return hits / total if total else float("nan")


class OnlineModel(Callback):
    """The learner's own GNG-U model and transition matrix, updated every ``every`` episodes.

    Parameters
    ----------
    every:
        Episodes between updates (the first fit comes after the first ``every``).
    forgetting:
        The update's forgetting factor (:meth:`~dbnoil.expert.dbn.ExpertDBN.update`;
        ``None``: none), so that the model follows the learner as it improves.
    seed:
        Seed of the fit and of the updates (update ``k`` uses ``seed + k``).

    Attributes
    ----------
    model:
        The learner's own model (None before the first fit).
    history:
        One :class:`ModelRow` per update.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    >>> own = OnlineModel(every=50, seed=0)
    >>> _ = dbnoil.OILLearner(expert, seed=0).learn(150, callback=own)
    >>> [row.episode for row in own.history], own.model.n_clusters > 1
    ([50, 100, 150], True)
    >>> 0.0 <= own.history[-1].prediction_accuracy <= 1.0
    True
    """

    def __init__(
        self, every: int = 100, *, forgetting: float | None = None, seed: int = 0
    ) -> None:
        self.every = int_at_least("every", every, 1)
        self.forgetting = forgetting
        self.seed = int(seed)
        self.model: ExpertDBN | None = None
        self.history: list[ModelRow] = []
        self._since = 0

    def on_training_start(self, learner: Any) -> None:
        self._since = learner.episode

    def on_episode_end(self, learner: Any, row: dict[str, Any]) -> bool:
        if learner.episode - self._since < self.every:
            return True
        paths = episode_paths(learner, self._since)
        first = self._since
        self._since = learner.episode
        if len(paths) < 2:
            return True
        demos = _demonstrations(paths, learner.expert.dt, first)
        if self.model is None:
            self.model = fit_expert(demos, seed=self.seed, world=learner.config.world)
            accuracy = float("nan")
        else:
            accuracy = _next_cluster_accuracy(self.model, paths)
            self.model = self.model.update(
                demos, forgetting=self.forgetting, seed=self.seed + len(self.history)
            )
        self.history.append(
            ModelRow(
                int(learner.episode),
                len(paths),
                int(sum(len(p) for p in paths)),
                int(self.model.n_clusters),
                float(accuracy),
            )
        )
        return True


class FollowTeacher(Callback):
    """New demonstrations arriving during training: the expert follows them.

    Parameters
    ----------
    stream:
        ``{episode: Demonstrations}`` (or ``(episode, demos)`` pairs): after that many
        episodes of the learner, its expert is updated by those demonstrations
        (:meth:`~dbnoil.expert.dbn.ExpertDBN.update`) and its costs follow it
        (:func:`follow_expert`).
    forgetting, passes:
        The updates' (``None``: the update's defaults).
    seed:
        Seed of the updates (the ``k``-th uses ``seed + k``).

    Attributes
    ----------
    updates:
        ``(episode, n_clusters)`` of every update made.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    >>> swirl = dbnoil.Config().with_updates(teacher={"swirl": 60.0})
    >>> new = dbnoil.simulate_demonstrations(5, seed=2, config=swirl)
    >>> follow = FollowTeacher({30: new}, forgetting=0.1)
    >>> learner = dbnoil.OILLearner(expert, seed=0).learn(60, callback=follow)
    >>> [episode for episode, _ in follow.updates], learner.expert is not expert
    ([30], True)
    """

    def __init__(
        self,
        stream: Mapping[int, Demonstrations] | Iterable[tuple[int, Demonstrations]],
        *,
        forgetting: float | None = None,
        passes: int | None = None,
        seed: SeedLike = 0,
    ) -> None:
        items = stream.items() if isinstance(stream, Mapping) else stream
        self.stream: dict[int, list[Demonstrations]] = {}
        for episode, demos in items:
            e = int_at_least("the stream's episode", episode, 1)
            if not isinstance(demos, Demonstrations):
                raise ConfigError(
                    f"the stream holds Demonstrations, got {type(demos).__name__} at episode {e}"
                )
            self.stream.setdefault(e, []).append(demos)
        self.forgetting = forgetting
        self.passes = passes
        self.seed = seed
        self.updates: list[tuple[int, int]] = []

    def on_episode_end(self, learner: Any, row: dict[str, Any]) -> bool:
        for demos in self.stream.get(int(learner.episode), []):
            k = len(self.updates)
            seed = self.seed + k if isinstance(self.seed, int) else self.seed
            new = learner.expert.update(
                demos, forgetting=self.forgetting, passes=self.passes, seed=seed
            )
            follow_expert(learner, new)
            self.updates.append((int(learner.episode), int(new.n_clusters)))
        return True
