"""A learner's whole state as one typed value: what its file holds and what it is built from.

:meth:`OILLearner.state <dbnoil.learner.oil.OILLearner.state>` gives it,
:meth:`OILLearner.from_state <dbnoil.learner.oil.OILLearner.from_state>` builds a learner
from it, and :mod:`dbnoil.learner.file_format` writes and reads it, so that the format
never needs the learner class (nor the learner the format's internals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbnoil.config import Config
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.qstar import QStar
from dbnoil.learner.qtable import QTable
from dbnoil.learner.rewards import RewardSpec
from dbnoil.learner.training_log import TrainingLog

__all__ = ["LearnerState", "Pairs", "empty_pairs", "initial_q_value"]


@dataclass(frozen=True)
class Pairs:
    """The learner's recorded state-action pairs (what Q*, eq. (10), clusters).

    Attributes
    ----------
    positions : numpy.ndarray
        ``(N, d)`` float64, the position at which each action was taken.
    actions : numpy.ndarray
        ``(N,)`` int8, the action index (:func:`dbnoil.world.actions.unit_directions`).
    episodes : numpy.ndarray
        ``(N,)`` int64, non-decreasing, the episode of each pair.
    clusters : numpy.ndarray
        ``(N,)`` int64, the expert's cluster the episode loop activated (eq. (5)).
    """

    positions: np.ndarray
    actions: np.ndarray
    episodes: np.ndarray
    clusters: np.ndarray

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def as_tuple(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(positions, actions, episodes, clusters)``."""
        return self.positions, self.actions, self.episodes, self.clusters


def empty_pairs(dim: int) -> Pairs:
    """No pairs yet, in ``dim`` dimensions."""
    return Pairs(
        np.zeros((0, dim)),
        np.zeros(0, dtype=np.int8),
        np.zeros(0, dtype=np.int64),
        np.zeros(0, dtype=np.int64),
    )


def initial_q_value(reward: RewardSpec, n_actions: int) -> float:
    """A new Q-table column's value: ``1 / A`` under the probabilistic update of eq. (11)
    (each column is a distribution over the ``A`` actions, eq. (9)), 0 under Q-learning's."""
    return 1.0 / n_actions if reward.update == "probabilistic" else 0.0


@dataclass(frozen=True)
class LearnerState:
    """Everything a learner is, bit for bit (a checkpoint resumes from it exactly).

    Attributes
    ----------
    expert : ExpertDBN
        The expert whose queries define the costs.
    config : Config
        The world and the learner's settings.
    reward : RewardSpec
        What rewards it.
    episode : int
        Episodes trained so far (``n``).
    seed : int or None
        The seed it was made with (informational).
    rng : numpy.random.Generator
        Its generator, at the state training left it.
    table : QTable
        The Q-table of eq. (9).
    log : TrainingLog
        ``n`` rows, one per episode.
    pairs : Pairs
        The recorded state-action pairs.
    qstar : QStar or None
        Q* (eq. (10)) when built since the last episode.
    """

    expert: ExpertDBN
    config: Config
    reward: RewardSpec
    episode: int
    seed: int | None
    rng: np.random.Generator
    table: QTable
    log: TrainingLog
    pairs: Pairs
    qstar: QStar | None
