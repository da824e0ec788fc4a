"""Callbacks see a learner through a small protocol, and stop training when they say so."""

from __future__ import annotations

import pytest

from dbnoil.errors import ConfigError
from dbnoil.learner.callbacks import Callback, StopOnSuccessRate, Trainee, as_callbacks
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.training_log import TrainingLog


class Recorder(Callback):
    def __init__(self) -> None:
        self.calls: list[str] = []

    def on_training_start(self, learner: Trainee) -> None:
        self.calls.append(f"start {learner.episode}")

    def on_episode_end(self, learner: Trainee, row: dict) -> bool:
        self.calls.append(f"end {row['episode']}")
        return row["episode"] < 2

    def on_training_end(self, learner: Trainee) -> None:
        self.calls.append(f"done {learner.episode}")


def test_the_learner_is_a_trainee_and_hooks_run_in_order(expert) -> None:
    learner = OILLearner(expert, seed=0)
    assert isinstance(learner, Trainee)
    rec = Recorder()
    learner.learn(10, callback=[rec, lambda lr, row: None])
    assert rec.calls == ["start 0", "end 0", "end 1", "end 2", "done 3"]
    assert learner.episode == 3


class FakeTrainee:
    """Anything with a log and an episode counter is watched the same way."""

    def __init__(self, outcomes: list[str]) -> None:
        self.log = TrainingLog()
        for i, o in enumerate(outcomes):
            self.log.append(
                {
                    c: (o if c == "outcome" else i if c == "episode" else 0)
                    for c in TrainingLog.columns
                }
            )
        self.episode = len(outcomes)


def test_stop_on_success_rate_reads_only_the_protocol() -> None:
    stop = StopOnSuccessRate(threshold=0.75, window=4)
    assert isinstance(FakeTrainee([]), Trainee)
    assert stop.on_episode_end(FakeTrainee(["success"] * 3), {})  # window not full yet
    assert stop.on_episode_end(FakeTrainee(["lost", "success", "lost", "success"]), {})
    assert not stop.on_episode_end(FakeTrainee(["lost", "success", "success", "success"]), {})


def test_as_callbacks_refuses_what_is_not_a_callback() -> None:
    assert as_callbacks(None) == []
    with pytest.raises(ConfigError, match="callback"):
        as_callbacks(3)
