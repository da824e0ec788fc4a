"""The R_hat gap: the one-step floor against hand computation and the compiled loop."""

from __future__ import annotations

import numpy as np
import pytest

import dbnoil
from dbnoil.config import Config
from dbnoil.experiments import rhat_gap
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.world.actions import unit_directions


def _one_cluster(v_m, mu=(0.0, 0.0), dt=0.5) -> ExpertDBN:
    """One cluster at ``mu`` moving at ``v_m``, unit covariance, staying in itself."""
    means = np.array([[*mu, *v_m]], dtype=float)
    return ExpertDBN.from_parameters(means, np.eye(4)[None], [[1.0]], dt=dt)


def _by_hand(x, prev_v, v_m, mu, reading, dt, scale=1.0):
    """R_hat of each of the 8 actions from [x, prev_v], written out: P_dot = 1 - exp(-|v - v_m|^2
    / (2 s^2)) (a unit covariance; chi2 with 2 degrees of freedom); P_ddot the same of the
    reached position's distance to N(x + dt v_m, I) (the CLG prediction: A keeps x, B adds
    dt v_m) or to N(mu, I) (the one cluster's position block)."""
    out = []
    psi = np.hypot(*v_m)
    for u in unit_directions(2):
        v = psi * u
        reached = np.asarray(x) + dt * v
        p_dot = 1 - np.exp(-np.sum((v - v_m) ** 2) / (2 * scale**2))
        centre = np.asarray(x) + dt * np.asarray(v_m) if reading == "clg_prediction" else mu
        p_ddot = 1 - np.exp(-np.sum((reached - centre) ** 2) / (2 * scale**2))
        out.append((p_dot + p_ddot) / 2)
    return np.array(out)


@pytest.mark.parametrize("reading", ["clg_prediction", "predicted_cluster"])
@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_the_floor_is_the_cheapest_of_the_eight_actions_computed_by_hand(reading, scale) -> None:
    v_m, mu, dt = np.array([-1.0, 0.5]), np.array([0.0, 0.0]), 0.5
    expert = _one_cluster(v_m, mu, dt)
    cfg = Config().with_updates(learner={"cost_scale": scale, "state_cost": reading})
    path = np.array([[3.0, 0.0], [2.5, 0.5], [2.0, 0.25]])
    floor = rhat_gap.one_step_floor(expert, cfg, path)
    v_prev = [np.zeros(2), (path[1] - path[0]) / dt]  # the observation's velocity block
    expected = [_by_hand(path[t], v_prev[t], v_m, mu, reading, dt, scale).min() for t in range(2)]
    np.testing.assert_allclose(floor, expected, rtol=1e-12)
    if reading == "clg_prediction" and scale == 1.0:
        # the numbers themselves: the north-west action is nearest v_m = (-1, 0.5), at
        # |(-0.7906, 0.7906) - (-1, 0.5)|^2 = 0.12829, and both costs are f of that distance
        # (times dt for the position): R_hat = (1 - e^{-0.12829/2} + 1 - e^{-0.25 * 0.12829/2}) / 2
        d2 = (np.sqrt(1.25 / 2) - 1) ** 2 + (np.sqrt(1.25 / 2) - 0.5) ** 2
        assert floor[0] == pytest.approx(1 - (np.exp(-d2 / 2) + np.exp(-0.25 * d2 / 2)) / 2)
        assert floor[0] == pytest.approx(0.03902, abs=1e-5)
    # the cost of the motion taken is never below the floor from the same state
    pc = rhat_gap.path_costs(expert, cfg, path)
    assert np.all(pc.cost >= pc.floor - 1e-12)


def test_the_floor_is_what_the_learners_compiled_loop_finds(expert) -> None:
    """Along a trained learner's greedy test paths, the floor equals the compiled loop's own
    diagnostics (every action's cost at every step), and the path's recomputed R_hat its
    episode means, at two readings of eq. (6) and a drifting world."""
    for updates in ({}, {"state_cost": "predicted_cluster", "current": (0.5, -0.3)}):
        cfg = Config().with_updates(learner={"cost_scale": 1.0, **updates})
        learner = dbnoil.OILLearner(expert, cfg, seed=0)
        learner.learn(30)
        res = learner.evaluate(5, seed=1, diagnostics=True)
        for path, best, mean in zip(res.trajectories, res.best_costs, res.costs, strict=True):
            pc = rhat_gap.path_costs(expert, cfg, path)
            np.testing.assert_allclose(pc.floor, best, atol=1e-9)
            assert float(np.mean(pc.cost)) == pytest.approx(mean[2], abs=1e-9)


def test_the_greedy_policy_pays_the_floor_at_every_step(expert) -> None:
    cfg = Config().with_updates(learner={"cost_scale": 1.0})
    starts = np.array([[15.0, 0.0], [-10.0, 12.0]])
    paths, outcomes = rhat_gap.greedy_policy_costs(expert, cfg, starts)
    assert len(paths) == 2 and set(outcomes) <= {"success", "lost", "outside"}
    for s, p in zip(starts, paths, strict=True):
        np.testing.assert_array_equal(p[0], s)
        pc = rhat_gap.path_costs(expert, cfg, p)
        np.testing.assert_allclose(pc.cost, pc.floor, atol=1e-12)
        assert pc.cheapest.all()


def test_bad_inputs_are_config_errors(expert) -> None:
    with pytest.raises(dbnoil.ConfigError, match="positions"):
        rhat_gap.one_step_floor(expert, Config(), np.zeros((1, 2)))
    with pytest.raises(dbnoil.ConfigError, match="policy"):
        rhat_gap.one_step_floor(expert, Config(), np.zeros((3, 2)), policy="both")


def test_the_gap_table_of_a_reproduction(tiny_reproduction) -> None:
    """At the learner's own scale the recomputed R_hat is the reproduction's; the floor is
    below it; at another scale every cost changes (R_hat has no fixed unit)."""
    from dbnoil.experiments.deep import chosen_cost_scale

    trained = chosen_cost_scale(tiny_reproduction)
    rows = rhat_gap.rhat_gap_rows(tiny_reproduction, rhos=(2.0, 3.0), tables=("q",))
    other = rhat_gap.rhat_gap_rows(
        tiny_reproduction, rhos=(3.0,), tables=("q",), cost_scale=2 * trained
    )
    col = {k: i for i, k in enumerate(rhat_gap.GAP_HEADER)}
    assert [(r[col["rho"]], r[col["table"]]) for r in rows] == [(2.0, "q"), (3.0, "q")]
    for r in rows:
        assert len(r) == len(rhat_gap.GAP_HEADER) and r[col["cost_scale"]] == trained
        assert r[col["r_hat"]] == pytest.approx(r[col["r_hat_training_scale"]], abs=1e-9)
        assert r[col["floor"]] <= r[col["r_hat"]]
        assert 0 <= r[col["picked_cheapest"]] <= 1 and 0 <= r[col["test_success"]] <= 1
    from dbnoil.experiments.files import read_run_result

    for r, key in zip(rows, ("OIL-global_rho2_seed0", "OIL-global_rho3_seed0"), strict=True):
        run = read_run_result(tiny_reproduction / "runs" / f"{key}.json")  # the same learners
        assert r[col["test_success"]] == run.test("q").success
        assert r[col["r_hat_training_scale"]] == run.test("q").r_hat
    o = other[0]
    assert o[col["test_success"]] == rows[1][col["test_success"]]  # the same learner
    assert o[col["r_hat"]] < rows[1][col["r_hat"]]  # a larger scale charges less
    assert o[col["teacher_r_hat"]] < rows[1][col["teacher_r_hat"]]


def test_the_report_shows_the_gap_table_once_measured(tiny_reproduction, tmp_path) -> None:
    import shutil

    from dbnoil.experiments.reproduction import aggregate
    from dbnoil.experiments.runs import write_table

    out = tmp_path / "copy"
    shutil.copytree(tiny_reproduction, out)
    assert "benchmarks/bench_rhat_gap.py --out OUT" in (out / "report.md").read_text()
    rows = rhat_gap.rhat_gap_rows(out, rhos=(3.0,), tables=("q", "qstar"))
    write_table(out / "tables" / "rhat_gap.csv", rhat_gap.GAP_HEADER, rows)
    lines = rhat_gap.gap_report_lines(out / "tables" / "rhat_gap.csv")
    table = [x for x in lines if x.startswith("| 3 |")]
    assert [x.split(" | ")[1] for x in table] == ["Q-table", "Q*"]
    r_hat = rows[0][rhat_gap.GAP_HEADER.index("r_hat")]
    assert f"| {r_hat:.3f} [" in table[0]
    report = aggregate(out).read_text()
    assert "\n".join(lines) in report


def test_a_runs_teacher_cost_is_at_the_learners_own_scale(tiny_reproduction, tmp_path) -> None:
    """The gap table's teacher column and learner column share one unit: an OIL run trained at
    cost scale 1 (the tiny profile tunes at 2, the default) charges the teacher at 1 too."""
    import dataclasses
    import shutil

    from dbnoil.experiments.files import read_run_result
    from dbnoil.experiments.runs import execute_run, load_run_context, starts_for
    from dbnoil.learner.imitation_cost import trajectory_costs
    from dbnoil.world.teacher import teacher_paths

    out = tmp_path / "copy"
    shutil.copytree(tiny_reproduction, out)
    main = read_run_result(out / "runs" / "OIL-global_rho3_seed0.json")
    spec = dataclasses.replace(main.spec, hyper=main.spec.hyper.replace(cost_scale=1.0))
    got = execute_run(spec, out)
    cfg = load_run_context(out, "paper", 0).config
    starts = starts_for(spec, cfg)

    def teacher_at(scale: float) -> float:
        at = cfg.with_updates(learner={"cost_scale": scale})
        paths = [p for p in teacher_paths(starts, at) if len(p) >= 2]
        return float(np.mean(np.concatenate(
            [trajectory_costs(got_expert, p, cfg.world.dt, config=at).r_hat for p in paths]
        )))  # fmt: skip

    got_expert = load_run_context(out, "paper", 0).expert
    assert got.teacher is not None
    assert got.teacher.r_hat == pytest.approx(teacher_at(1.0), rel=1e-12)
    assert got.teacher.r_hat != pytest.approx(teacher_at(2.0), rel=1e-3)
