"""Hooks called while a learner trains (Stable-Baselines3's callbacks).

:meth:`dbnoil.learner.oil.OILLearner.learn` calls :meth:`Callback.on_training_start` once,
:meth:`Callback.on_episode_end` after every episode (returning False stops training)
and :meth:`Callback.on_training_end` once, also after an early stop or an error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

from dbnoil.errors import ConfigError
from dbnoil.learner.training_log import TrainingLog

__all__ = ["Callback", "StopOnSuccessRate", "Trainee", "as_callbacks"]


@runtime_checkable
class Trainee(Protocol):
    """What a callback sees of the learner it watches.

    :class:`~dbnoil.learner.oil.OILLearner` is one; a callback that needs more
    (its Q-table, its expert) may use the learner's other attributes, but the hooks
    here need only these.

    Attributes
    ----------
    log : TrainingLog
        The per-episode statistics so far.
    episode : int
        Episodes trained so far.
    """

    log: TrainingLog
    episode: int


class Callback:
    """Hooks called during :meth:`~dbnoil.learner.oil.OILLearner.learn` (SB3's style).

    Override :meth:`on_episode_end` and return False to stop training.

    Examples
    --------
    >>> class StopAfter(Callback):
    ...     def on_episode_end(self, learner, row):
    ...         return learner.episode < 3
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
    >>> dbnoil.OILLearner(expert, seed=0).learn(10, callback=StopAfter()).episode
    3
    """

    def on_training_start(self, learner: Trainee) -> None:
        """Called once before the first episode."""

    def on_episode_end(self, learner: Trainee, row: dict[str, Any]) -> bool:
        """Called after every episode with its log row; False stops training."""
        return True

    def on_training_end(self, learner: Trainee) -> None:
        """Called once after the last episode (also when stopped early)."""


class _FunctionCallback(Callback):
    def __init__(self, fn: Callable[[Trainee, dict[str, Any]], bool | None]) -> None:
        self.fn = fn

    def on_episode_end(self, learner: Trainee, row: dict[str, Any]) -> bool:
        return self.fn(learner, row) is not False


class StopOnSuccessRate(Callback):
    """Stop once the success rate over the last ``window`` episodes reaches ``threshold``."""

    def __init__(self, threshold: float = 0.95, window: int = 100) -> None:
        self.threshold = float(threshold)
        self.window = int(window)

    def on_episode_end(self, learner: Trainee, row: dict[str, Any]) -> bool:
        log = learner.log
        if len(log) < self.window:
            return True
        return log.success_rate(self.window) < self.threshold


def as_callbacks(callback: Any) -> list[Callback]:
    if callback is None:
        return []
    if isinstance(callback, Callback):
        return [callback]
    if isinstance(callback, (list, tuple)):
        return [c for cb in callback for c in as_callbacks(cb)]
    if callable(callback):
        return [_FunctionCallback(callback)]
    raise ConfigError(
        f"callback must be a Callback, a callable or a list of them, got {callback!r}"
    )
