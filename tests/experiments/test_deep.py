"""The optional deep-RL reference: PPO on the learner's own actions, or a clear skip."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dbnoil
from dbnoil.config import Config
from dbnoil.experiments import deep
from dbnoil.world.arena import sample_starts


def test_skipped_with_the_reason_when_the_extra_is_missing(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(deep, "deep_available", lambda: (False, "Stable-Baselines3 is missing"))
    path = deep.reproduce_deep(tmp_path, "tiny")
    assert json.loads(path.read_text()) == {"skipped": "Stable-Baselines3 is missing"}


def test_ppo_trains_and_tests_from_given_starts(expert, tmp_path, monkeypatch) -> None:
    pytest.importorskip("stable_baselines3")
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # SB3's default log folder
    monkeypatch.delenv("SB3_LOGDIR", raising=False)  # or the folder would go there
    cfg = Config()
    starts = sample_starts(3, np.random.default_rng(0), cfg.world)
    budget = deep.DEEP_BUDGETS["tiny"]
    for reward in deep.REWARDS:
        r = deep.run_ppo(expert, cfg, reward=reward, seed=0, budget=budget, starts=starts)
        assert r["reward"] == reward and r["timesteps"] == budget.timesteps
        np.testing.assert_allclose(r["success"] + r["lost"] + r["outside"], 1.0)
        assert r["mean_actions"] >= 1 and r["sted"] >= 0
    with pytest.raises(dbnoil.ConfigError):
        deep.run_ppo(expert, cfg, reward="sparse", seed=0, budget=budget, starts=starts)
    assert not list(tmp_path.glob("SB3-*"))  # no empty SB3-<time> log folder left behind


def test_the_report_says_why_ppo_was_skipped(tiny_reproduction, tmp_path, monkeypatch) -> None:
    import shutil

    from dbnoil.experiments.reproduction import aggregate

    out = tmp_path / "copy"
    shutil.copytree(tiny_reproduction, out)
    assert (
        "Not run: PPO runs only with `dbnoil reproduce --deep`" in (out / "report.md").read_text()
    )
    monkeypatch.setattr(deep, "deep_available", lambda: (False, "torch is not installed"))
    deep.reproduce_deep(out, "tiny")
    report = aggregate(out).read_text()
    assert "Asked for with `--deep` but skipped: torch is not installed." in report


def test_reward_forms_pay_the_goal_and_the_wandering_walks_as_stated(expert) -> None:
    """The paper's form, 1 - cost, pays the cheapest walk that never arrives more than one that
    reaches the goal; the cost form pays arriving more (measured, discounted at 0.99)."""
    from dbnoil.config import Config
    from dbnoil.experiments.deep import reward_form_returns

    r = reward_form_returns(expert, Config())
    assert r["paper/goal"]["outcome"] == r["cost/goal"]["outcome"] == "success"
    assert r["paper/cheapest"]["outcome"] == r["cost/cheapest"]["outcome"] == "lost"
    assert r["paper/cheapest"]["steps"] == Config().world.max_steps
    assert r["paper/cheapest"]["return"] > r["paper/goal"]["return"] > 0
    assert r["cost/goal"]["return"] > r["cost/cheapest"]["return"]
    assert r["cost/goal"]["return"] < 0
