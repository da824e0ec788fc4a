"""The optional deep-RL reference: PPO on the learner's own actions, or a clear skip."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import dbnoil
from dbnoil.config import Config
from dbnoil.experiments import deep
from dbnoil.learner.environment import LearnerActionsEnv
from dbnoil.learner.imitation_cost import trajectory_costs
from dbnoil.learner.wrappers import ImitationReward
from dbnoil.world.arena import sample_starts

TINY = deep.DEEP_BUDGETS["tiny"]


def test_skipped_with_the_reason_when_the_extra_is_missing(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(deep, "deep_available", lambda: (False, "Stable-Baselines3 is missing"))
    path = deep.reproduce_deep(tmp_path, "tiny")
    assert json.loads(path.read_text()) == {"skipped": "Stable-Baselines3 is missing"}


@pytest.fixture
def no_sb3_folders(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # SB3's default log folder
    monkeypatch.delenv("SB3_LOGDIR", raising=False)  # or the folder would go there
    yield tmp_path
    assert not list(tmp_path.glob("SB3-*"))  # no empty SB3-<time> log folder left behind


def test_ppo_trains_and_tests_each_reward_from_given_starts(expert, no_sb3_folders) -> None:
    pytest.importorskip("stable_baselines3")
    cfg = Config()
    starts = sample_starts(3, np.random.default_rng(0), cfg.world)
    for reward in deep.REWARDS:
        r = deep.run_ppo(
            expert, cfg, reward=reward, seed=0, budget=TINY, starts=starts, gamma=0.9,
            cost_scale=1.0,
        )  # fmt: skip
        assert (r["reward"], r["gamma"], r["cost_scale"]) == (reward, 0.9, 1.0)
        assert r["timesteps"] == TINY.timesteps
        np.testing.assert_allclose(r["success"] + r["lost"] + r["outside"], 1.0)
        assert r["mean_actions"] >= 1 and r["sted"] >= 0 and 0 <= r["r_hat"] <= 1
        # the curve: the checkpoint, then the end (the end is the run's own test)
        assert [p["timesteps"] for p in r["curve"]] == [*TINY.curve, TINY.timesteps]
        assert {k: r["curve"][-1][k] for k in deep.TEST_KEYS} == {k: r[k] for k in deep.TEST_KEYS}
        if reward == "paper":  # 1 - R_hat per step: the return is positive
            assert r["return"] > 0
        if reward == "cost":  # -R_hat per step (and the exit penalty): never positive
            assert r["return"] <= 0
    with pytest.raises(dbnoil.ConfigError, match="reward"):
        deep.run_ppo(expert, cfg, reward="imitation", seed=0, budget=TINY, starts=starts)
    with pytest.raises(dbnoil.ConfigError, match="gamma"):
        deep.run_ppo(expert, cfg, reward="task", seed=0, budget=TINY, starts=starts, gamma=1.0)


def test_testing_at_checkpoints_leaves_the_training_unchanged(expert, no_sb3_folders) -> None:
    """Training in pieces with a greedy test between them is the same training as one piece,
    and the same seed gives the same run (what a resumed reproduction relies on)."""
    pytest.importorskip("stable_baselines3")
    from dataclasses import replace

    cfg = Config()
    starts = sample_starts(3, np.random.default_rng(1), cfg.world)
    kw = dict(reward="cost", seed=3, starts=starts, gamma=0.99, cost_scale=1.0)
    pieces = deep.run_ppo(expert, cfg, budget=replace(TINY, curve=(128,)), **kw)
    whole = deep.run_ppo(expert, cfg, budget=replace(TINY, curve=()), **kw)
    assert {k: pieces[k] for k in deep.TEST_KEYS} == {k: whole[k] for k in deep.TEST_KEYS}


def test_a_killed_reproduction_resumes_from_its_finished_runs(
    tiny_reproduction, tmp_path, monkeypatch, no_sb3_folders
) -> None:
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "copy"
    shutil.copytree(tiny_reproduction, out)
    real = deep.run_ppo
    calls: list[tuple[str, float]] = []

    def killed_after_two(*args, **kw):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append((kw["reward"], kw["gamma"]))
        return real(*args, **kw)

    monkeypatch.setattr(deep, "run_ppo", killed_after_two)
    with pytest.raises(KeyboardInterrupt):
        deep.reproduce_deep(out, "tiny")
    runs = out / "deep" / "runs"
    done = sorted(p.name for p in runs.iterdir())
    assert len(done) == 2 and all(n.endswith(".json") for n in done)  # no temp file left
    first = {n: (runs / n).read_bytes() for n in done}
    assert not (out / "deep" / "summary.json").exists()

    calls.clear()
    monkeypatch.setattr(
        deep, "run_ppo", lambda *a, **kw: calls.append(kw["reward"]) or real(*a, **kw)
    )
    summary = json.loads(deep.reproduce_deep(out, "tiny").read_text())
    n_runs = TINY.seeds * len(TINY.gammas) * len(deep.REWARDS)
    assert len(calls) == n_runs - 2 == summary["trained_now"]  # only the unfinished runs
    assert {n: (runs / n).read_bytes() for n in done} == first  # the finished ones untouched
    assert len(summary["runs"]) == n_runs and summary["cost_scale"] == deep.chosen_cost_scale(out)
    assert {(r["reward"], r["gamma"]) for r in summary["rows"]} == {
        (w, g) for w in deep.REWARDS for g in TINY.gammas
    }
    assert set(summary["walks"]) == {f"{g:g}" for g in TINY.gammas}

    # a rerun trains nothing; a run whose specification changed (another scale) trains again
    assert json.loads(deep.reproduce_deep(out, "tiny").read_text())["trained_now"] == 0
    chosen = out / "tuning" / "chosen.json"
    data = json.loads(chosen.read_text())
    oil = data["OIL"] if "OIL" in data else data["paper"]["OIL"]  # by method, or by scenario
    oil["cost_scale"] = 2 * oil["cost_scale"]
    chosen.write_text(json.dumps(data))
    calls.clear()
    monkeypatch.setattr(deep, "run_ppo", killed_after_two)
    with pytest.raises(KeyboardInterrupt):
        deep.reproduce_deep(out, "tiny")
    assert calls == [(w, TINY.gammas[0]) for w in deep.REWARDS[:2]]  # from the first run on
    rerun = json.loads((runs / done[0]).read_text())
    assert rerun["cost_scale"] == oil["cost_scale"] == rerun["spec"]["cost_scale"]


def test_the_tuned_cost_scale_is_read_from_either_layout(tmp_path) -> None:
    (tmp_path / "tuning").mkdir()
    path = tmp_path / "tuning" / "chosen.json"
    oil = {"gamma": 0.6, "eta": 0.1, "cost_scale": 4.0, "success": 1.0, "sted": 0.9}
    path.write_text(json.dumps({"OIL": oil}))
    assert deep.chosen_cost_scale(tmp_path) == 4.0
    path.write_text(json.dumps({"paper": {"OIL": {**oil, "cost_scale": 2.0}}}))
    assert deep.chosen_cost_scale(tmp_path) == 2.0
    path.write_text(json.dumps({"SL": oil}))
    with pytest.raises(dbnoil.DataFormatError, match="OIL"):
        deep.chosen_cost_scale(tmp_path)
    path.unlink()
    with pytest.raises(dbnoil.DataFormatError):
        deep.chosen_cost_scale(tmp_path)


def test_the_report_says_why_ppo_was_skipped(tiny_reproduction, tmp_path, monkeypatch) -> None:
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


def test_the_report_tables_every_reward_and_discount() -> None:
    row = {
        "n_seeds": 2,
        **{k: [0.5, 0.4, 0.6] for k in (*deep.TEST_KEYS, "train_time_s")},
    }
    summary = {
        "budget": {"timesteps": 1000, "seeds": 2, "gammas": [0.9, 0.99]},
        "cost_scale": 1.0,
        "rows": [{**row, "reward": w, "gamma": g} for g in (0.9, 0.99) for w in deep.REWARDS],
        "walks": {},
    }
    lines = deep.deep_report_lines(summary)
    table = [x for x in lines if x.startswith("| ") and "gamma" not in x]
    assert len(table) == 6
    assert table[0].startswith("| task (+1 goal, -1 outside) | 0.9 | 2 | 50.0 (40.0 to 60.0) |")


# ---------------------------------------------------------------- the reward forms
def _walk(expert, cfg, form, mode, gamma=0.99, start=(15.0, 0.0)):
    env = ImitationReward(LearnerActionsEnv(expert, cfg), expert, config=cfg, form=form)
    return deep.scripted_walk(env, start, mode, gamma)


@pytest.mark.parametrize("mode", ["goal", "cheapest", "away"])
def test_each_forms_step_rewards_and_return_follow_from_the_path_costs(expert, mode) -> None:
    """Per step, the paper form pays 1 - R_hat and the cost form -R_hat (and, on leaving,
    1 for every step left); R_hat recomputed from the path by the numpy reference of
    eqs. (4), (6), (7), the returns summed by hand."""
    cfg = Config().with_updates(learner={"cost_scale": 1.0})
    gamma, T = 0.9, cfg.world.max_steps
    paper, cost = _walk(expert, cfg, "paper", mode, gamma), _walk(expert, cfg, "cost", mode, gamma)
    np.testing.assert_array_equal(paper.positions, cost.positions)  # rewards do not move it
    r_hat = trajectory_costs(expert, paper.positions, cfg.world.dt, config=cfg).r_hat
    np.testing.assert_allclose(paper.r_hat, r_hat, atol=1e-12)
    np.testing.assert_allclose(paper.rewards, 1.0 - r_hat, atol=1e-12)
    exit_penalty = np.zeros(paper.steps)
    if cost.outcome == "outside":
        exit_penalty[-1] = T - paper.steps
    np.testing.assert_allclose(cost.rewards, -r_hat - exit_penalty, atol=1e-12)
    discount = gamma ** np.arange(paper.steps)
    assert paper.ret == pytest.approx(float(np.sum(discount * (1.0 - r_hat))), abs=1e-12)
    assert cost.ret == pytest.approx(float(-np.sum(discount * (r_hat + exit_penalty))), abs=1e-12)
    expected = {"goal": "success", "cheapest": "lost", "away": "outside"}[mode]
    assert paper.outcome == cost.outcome == expected
    if mode == "cheapest":
        assert paper.steps == T


def test_reward_forms_pay_the_goal_and_the_wandering_walks_as_stated(expert) -> None:
    """The paper's form, 1 - cost, pays the cheapest walk that never arrives more than one that
    reaches the goal; the cost form pays arriving more (measured, discounted at 0.99), and
    leaving least."""
    for scale in (1.0, 2.0):
        cfg = Config().with_updates(learner={"cost_scale": scale})
        r = deep.reward_form_returns(expert, cfg)
        assert r["paper/goal"]["outcome"] == r["cost/goal"]["outcome"] == "success"
        assert r["paper/cheapest"]["outcome"] == r["cost/cheapest"]["outcome"] == "lost"
        assert r["paper/cheapest"]["steps"] == cfg.world.max_steps
        assert r["paper/cheapest"]["return"] > r["paper/goal"]["return"] > 0
        assert 0 > r["cost/goal"]["return"] > r["cost/cheapest"]["return"]
        away = _walk(expert, cfg, "cost", "away")
        assert away.ret < r["cost/cheapest"]["return"]
    with pytest.raises(dbnoil.ConfigError, match="mode"):
        _walk(expert, Config(), "cost", "random")
