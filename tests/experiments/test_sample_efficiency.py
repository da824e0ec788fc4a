"""Sample efficiency: the own policy tested after pieces of the same training."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dbnoil.config import Config
from dbnoil.experiments.aggregation import _episodes_to
from dbnoil.experiments.runs import PROFILES, read_csv
from dbnoil.learner.oil import OILLearner


def test_training_in_pieces_is_the_same_training(expert) -> None:
    cfg = Config().with_updates(learner={"epsilon_decay_episodes": 20})
    whole = OILLearner(expert, cfg, seed=2).learn(50)
    pieces = OILLearner(expert, cfg, seed=2).learn(20)
    pieces.evaluate(4, seed=9)  # a test between the pieces draws from its own generator
    pieces.learn(30)
    assert whole.equals(pieces)


def test_episodes_to_90_percent_by_hand() -> None:
    log = [{"outcome": "lost"}] * 10 + [{"outcome": "success"}] * 100
    # the last 50 episodes reach 90% success when at most 5 of them failed: after episode 55
    assert _episodes_to(log) == 55.0
    assert math.isnan(_episodes_to([{"outcome": "lost"}] * 80))
    assert math.isnan(_episodes_to([{"outcome": "success"}] * 10))  # shorter than the window


def test_the_tiny_reproduction_has_its_sample_efficiency(tiny_reproduction: Path) -> None:
    rows = read_csv(tiny_reproduction / "tables" / "sample_efficiency.csv")
    prof = PROFILES["tiny"]
    oil = [r for r in rows if r["scenario"] == "paper" and r["method"] == "OIL"]
    assert [int(float(r["episodes"])) for r in oil] == [100, prof.episodes]
    bc = [r for r in rows if r["method"] == "BC-kNN" and r["scenario"] == "paper"]
    assert len(bc) == 1 and bc[0]["episodes"] == "0"
    assert {r["scenario"] for r in rows} == {
        "paper", "swirl", "own_demos", "drift", "embodiment", "obstacle"
    }
    for r in rows:
        assert 0.0 <= float(r["test_success"]) <= 1.0
    # the last point is the run's main test on its own policy
    main = next(m for m in read_csv(tiny_reproduction / "tables" / "methods.csv")
            if m["scenario"] == "paper" and m["method"] == "OIL")  # fmt: skip
    np.testing.assert_allclose(float(oil[-1]["test_success"]), float(main["test_q_success"]))
    assert (tiny_reproduction / "figures" / "sample_efficiency.png").exists()
