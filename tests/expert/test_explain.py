"""Abnormal situations explained (dbnoil.expert.explain), and the injected abnormalities of
dbnoil.world.anomalies."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.explain import (
    Calibration,
    abnormality_scores,
    calibrate,
    explain,
    plot_explanation,
)
from dbnoil.expert.imitation import imitation_costs
from dbnoil.world.anomalies import anomalous_trajectory


def two_cluster_model() -> ExpertDBN:
    """Cluster 0 at the origin moving +x, cluster 1 at (5, 0) moving +y; 0 -> 1 is
    possible, 1 -> 0 never happens."""
    means = np.array([[0.0, 0.0, 1.0, 0.0], [5.0, 0.0, 0.0, 1.0]])
    covs = np.stack([np.diag([4.0, 4.0, 0.05, 0.05])] * 2)
    T = np.array([[0.8, 0.2], [0.0, 1.0]])
    return ExpertDBN.from_parameters(
        means, covs, T, initial_probabilities=[1.0, 0.0], process_noise=0.05, dt=0.5,
        cluster_prior=[0.5, 0.5],
    )


def test_the_explanation_names_the_injected_transition() -> None:
    """Generalized states in cluster 1 (moving +y at x = 5), then a jump into cluster 0's
    motion (+x at the origin) at step 6: the event is at step 6, the expert believed
    cluster 1, expected 1, saw 0, whose transition probability is 0; the velocity surprised."""
    model = two_cluster_model()
    t = np.arange(6)
    in_one = np.c_[np.full(6, 5.0), 0.5 * t, np.zeros(6), np.ones(6)]
    x0 = in_one[-1, :2] + 0.5 * np.array([1.0, 0.0])  # the step into cluster 0's motion
    in_zero = np.c_[x0[0] + 0.5 * np.arange(5), np.full(5, x0[1]), np.ones(5), np.zeros(5)]
    gs = np.vstack([in_one, in_zero])
    found = explain(model, gs, threshold=5.0)
    assert [e.step for e in found.events][:1] == [6]
    e = found.events[0]
    assert (e.previous_cluster, e.expected_cluster, e.observed_cluster) == (1, 1, 0)
    assert e.expected_probability == 1.0 and e.observed_probability == 0.0
    assert e.surprised == "velocity" and e.velocity_distance > e.position_distance
    np.testing.assert_allclose(e.position, gs[6, :2])
    # the avoiding action: the best of the 8 directions times Psi = 1 of cluster 1
    np.testing.assert_allclose(np.linalg.norm(e.best_action), 1.0)
    cost = imitation_costs(model, gs[5][None], e.best_action[None], (gs[5, :2] + 0.5 * e.best_action)[None])
    assert e.best_cost == pytest.approx(float(cost.r_hat[0]))
    assert e.best_cost < e.taken_cost
    assert e.best_action_name == "N"  # cluster 1 moves +y


def test_scores_are_the_dbn_predictive_log_density() -> None:
    model = two_cluster_model()
    gs = np.c_[np.full(8, 5.0), 0.5 * np.arange(8), np.zeros(8), np.ones(8)]
    (score,) = abnormality_scores(model, [gs])
    ref = model.filter_clusters(gs, view="switching", initial="prior").step_log_likelihood
    assert np.isnan(score[0])
    np.testing.assert_allclose(score[1:], -ref[1:])
    (hmm,) = abnormality_scores(model, [gs], signal="hmm")
    np.testing.assert_allclose(hmm[1:], -model.filter_clusters(gs, initial="prior").step_log_likelihood[1:])


@pytest.fixture(scope="module")
def fitted() -> ExpertDBN:
    return dbnoil.fit_expert(dbnoil.simulate_demonstrations(60, seed=0), seed=0)


@pytest.fixture(scope="module")
def held_out():
    return dbnoil.simulate_demonstrations(40, seed=1)


def test_calibration_holds_its_false_alarm_rate_on_new_normal_runs(fitted, held_out) -> None:
    cal = calibrate(fitted, held_out, false_alarm=0.05)
    assert cal.n_trajectories == 40 and cal.n_steps == held_out.n_samples - 40
    scores = np.concatenate([s[1:] for s in abnormality_scores(fitted, held_out)])
    assert np.mean(scores > cal.threshold) <= 0.05
    new = np.concatenate(
        [s[1:] for s in abnormality_scores(fitted, dbnoil.simulate_demonstrations(60, seed=2))]
    )
    assert 0.0 < np.mean(new > cal.threshold) < 0.12  # about 5% on other normal runs


@pytest.mark.parametrize("kind", ["push", "stop", "reversal"])
def test_injected_abnormalities_are_found_where_they_were_injected(kind, fitted, held_out) -> None:
    cal = calibrate(fitted, held_out, false_alarm=0.01)
    runs = [anomalous_trajectory(s, kind, onset=6, rng=i)
            for i, s in enumerate(([12.0, 3.0], [-11.0, 6.0], [4.0, -13.0], [-9.0, -9.0]))]
    found = explain(fitted, [r.positions for r in runs], calibration=cal)
    for run, ex in zip(runs, found, strict=True):
        near = [e for e in ex.events if abs(e.step - run.onset) <= 2]
        assert near, (kind, [e.step for e in ex.events])
        assert near[0].best_cost <= near[0].taken_cost


def test_the_table_the_json_and_the_figure(fitted, held_out, tmp_path) -> None:
    run = anomalous_trajectory([12.0, 3.0], "reversal", onset=5, rng=3)
    found = fitted.explain(run.positions, held_out=held_out)
    text = found.table()
    assert "abnormal event(s)" in text and "avoid by" in text
    data = json.loads(found.to_json())
    assert len(data["events"]) == len(found.events) and data["scores"][0] is None
    assert data["calibration"]["signal"] == "log_density"
    ax = plot_explanation(found, expert=fitted, path=tmp_path / "explain.png")
    assert (tmp_path / "explain.png").stat().st_size > 1000
    assert len(ax.collections[1].get_offsets()) == len(found.events)


def test_mjpf_signal_reads_observations_and_is_seeded(fitted, held_out) -> None:
    run = anomalous_trajectory([12.0, 3.0], "push", onset=6, rng=2)
    cal = calibrate(fitted, held_out, signal="mjpf", seed=4)
    a = explain(fitted, run.positions, calibration=cal)
    b = explain(fitted, run.positions, calibration=cal)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert any(abs(e.step - 6) <= 2 for e in a.events)
    gs = fitted.training.split()[0]
    with pytest.raises(DataFormatError, match="raw observations"):
        explain(fitted, gs, calibration=cal)


def test_explain_refuses_what_it_cannot_read(fitted) -> None:
    z = dbnoil.simulate_demonstrations(1, seed=3).positions[0]
    with pytest.raises(ConfigError, match="threshold"):
        explain(fitted, z)
    with pytest.raises(ConfigError, match="signal"):
        explain(fitted, z, threshold=1.0, signal="magic")
    with pytest.raises(ConfigError, match="false_alarm"):
        calibrate(fitted, [z], false_alarm=1.5)
    with pytest.raises(DataFormatError, match="trajectory 0"):
        explain(fitted, np.zeros((5, 3)), threshold=1.0)
    with pytest.raises(DataFormatError, match="no trajectory"):
        explain(fitted, [], threshold=1.0)
    assert isinstance(calibrate(fitted, [z]), Calibration)


def test_anomalous_trajectories() -> None:
    normal = dbnoil.teacher_trajectory([12.0, 3.0], rng=5)
    stop = anomalous_trajectory([12.0, 3.0], "stop", onset=4, rng=5, duration=3)
    assert np.array_equal(stop.true_positions[4], stop.true_positions[3])
    assert np.array_equal(stop.true_positions[6], stop.true_positions[3])
    rev = anomalous_trajectory([12.0, 3.0], "reversal", onset=4, rng=5, duration=2)
    g0 = np.linalg.norm(rev.true_positions[3])  # the goal is the origin
    assert np.linalg.norm(rev.true_positions[5]) > g0  # moving away from it
    push = anomalous_trajectory([12.0, 3.0], "push", onset=4, rng=5, magnitude=2.0)
    jump = push.true_positions[4] - push.true_positions[3]
    assert np.linalg.norm(jump) > 2.0 and push.duration == 1
    assert len(normal) > 6 and push.outcome == "success"
    with pytest.raises(ConfigError, match="kind"):
        anomalous_trajectory([12.0, 3.0], "wobble", onset=4)
    with pytest.raises(ConfigError, match="before the abnormality"):
        anomalous_trajectory([2.0, 2.0], "stop", onset=40)


def test_the_explain_command(tmp_path, repo, capsys) -> None:
    from dbnoil.cli import main

    runs = [anomalous_trajectory([12.0, 3.0], "push", onset=6, rng=2)]
    dbnoil.Demonstrations.from_arrays([r.positions for r in runs], dt=0.5).save(tmp_path / "a.csv")
    dbnoil.simulate_demonstrations(20, seed=1).save(tmp_path / "held.csv")
    model = str(repo / "models" / "expert_default.npz")
    args = ["explain", model, "--demos", str(tmp_path / "a.csv")]
    assert main([*args, "--held-out", str(tmp_path / "held.csv"), "--figure",
                 str(tmp_path / "f.png")]) == 0
    text = capsys.readouterr().out
    assert "trajectory 0:" in text and "avoid by" in text and (tmp_path / "f.png").exists()
    assert main([*args, "--threshold", "5", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data[0]["id"] == 0 and [e["step"] for e in data[0]["events"]][:1] == [6]
    assert data[0]["calibration"]["false_alarm"] is None
    assert main(args) == 2  # neither --held-out nor --threshold
