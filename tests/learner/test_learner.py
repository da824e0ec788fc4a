"""The online phase: imitation costs, the incremental Q-table, the OIL learner."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.config import Config
from dbnoil.errors import ConfigError, ModelFormatError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.imitation_cost import (
    CostModel,
    abnormality,
    action_cost,
    chi2_cdf,
    imitation_costs,
    state_cost,
)
from dbnoil.learner.oil import OILLearner, StopOnSuccessRate
from dbnoil.world.arena import classify

REPO = Path(__file__).resolve().parents[2]


def hand_model() -> ExpertDBN:
    """Two clusters with diagonal covariances: Mahalanobis distances by hand."""
    means = np.array([[0.0, 0.0, 1.0, 0.0], [10.0, 0.0, 0.0, 2.0]])
    covs = np.stack([np.diag([4.0, 4.0, 0.25, 0.25]), np.diag([1.0, 1.0, 1.0, 4.0])])
    T = np.array([[0.5, 0.5], [0.0, 1.0]])
    Q = np.stack([np.diag([0.01, 0.04, 0.25, 0.25]), np.diag([0.09, 0.01, 1.0, 1.0])])
    return ExpertDBN.from_parameters(means, covs, T, dt=0.5, process_noise=Q)


# ------------------------------------------------------------------ costs
def test_action_cost_against_a_hand_computed_mahalanobis() -> None:
    model = hand_model()
    gs = np.array([1.0, 0.5, 0.0, 0.0])  # activates cluster 0 (position nearest)
    action = np.array([2.0, 1.0])
    # g_a(s_0) = N([1, 0], diag(0.25, 0.25)): d^2 = (1/0.5)^2 + (1/0.5)^2 = 8
    d2 = 8.0
    np.testing.assert_allclose(
        action_cost(model, gs, action, kind="exp", scale=1.0), 1 - math.exp(-d2 / 2), rtol=1e-12
    )
    np.testing.assert_allclose(
        action_cost(model, gs, action, kind="exp", scale=2.0), 1 - math.exp(-d2 / 8), rtol=1e-12
    )


def test_state_cost_against_a_hand_computed_mixture() -> None:
    model = hand_model()
    gs = np.array([1.0, 0.5, 0.3, -0.2])  # cluster 0; T[0] = (0.5, 0.5)
    # the prediction's position block: x + dt * u_m with u = (1, 0) and (0, 2), mixed 50/50
    mu0 = np.array([1.0, 0.5]) + 0.5 * np.array([1.0, 0.0])
    mu1 = np.array([1.0, 0.5]) + 0.5 * np.array([0.0, 2.0])
    mu = 0.5 * (mu0 + mu1)
    cov = 0.5 * (np.diag([0.01, 0.04]) + np.diag([0.09, 0.01]))
    cov = cov + 0.5 * np.outer(mu0 - mu, mu0 - mu) + 0.5 * np.outer(mu1 - mu, mu1 - mu)
    reached = np.array([1.6, 0.9])
    diff = reached - mu
    d2 = diff @ np.linalg.solve(cov, diff)
    np.testing.assert_allclose(
        state_cost(model, gs, reached, kind="exp", scale=1.0), 1 - math.exp(-d2 / 2), rtol=1e-10
    )
    both = imitation_costs(model, gs, np.array([2.0, 1.0]), reached, kind="exp")
    np.testing.assert_allclose(both.r_hat, 0.5 * (both.p_dot + both.p_ddot))


def test_chi2_and_exp_abnormalities() -> None:
    from scipy.stats import chi2

    x = np.linspace(0, 30, 61)
    for k in range(1, 8):
        np.testing.assert_allclose(chi2_cdf(x, k), chi2.cdf(x, k), atol=1e-12)
    d = np.linspace(0, 6, 13)
    np.testing.assert_allclose(abnormality(d, 2, "chi2"), abnormality(d, 2, "exp"), atol=1e-14)
    assert abnormality(0.0, 3, "chi2") == 0.0
    with pytest.raises(ConfigError):
        abnormality(1.0, 2, "linear")  # type: ignore[arg-type]


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-30, 30),
    y=st.floats(-30, 30),
    vx=st.floats(-5, 5),
    vy=st.floats(-5, 5),
    ax=st.floats(-5, 5),
    ay=st.floats(-5, 5),
    kind=st.sampled_from(["chi2", "exp"]),
    scale=st.floats(0.1, 10),
)
def test_every_cost_lies_in_the_unit_interval(expert, x, y, vx, vy, ax, ay, kind, scale) -> None:
    gs = np.array([x, y, vx, vy])
    a = np.array([ax, ay])
    reached = gs[:2] + 0.5 * a
    c = imitation_costs(expert, gs, a, reached, kind=kind, scale=scale)
    for v in (c.p_dot, c.p_ddot, c.r_hat):
        assert np.all((v >= 0) & (v <= 1))
    table = CostModel.from_expert(expert, kind=kind, scale=scale).costs(gs, a, reached)
    np.testing.assert_allclose(table.r_hat, c.r_hat, atol=1e-9)


def test_cost_model_tables_equal_the_expert_queries(expert) -> None:
    rng = np.random.default_rng(0)
    gs = np.column_stack([rng.uniform(-25, 25, (200, 2)), rng.normal(0, 1.5, (200, 2))])
    a = rng.normal(0, 2, (200, 2))
    reached = gs[:, :2] + 0.5 * a
    for activation in ("position", "generalized_state"):
        cm = CostModel.from_expert(expert, activation=activation, scale=2.0)
        ref = imitation_costs(expert, gs, a, reached, activation=activation, scale=2.0)
        got = cm.costs(gs, a, reached)
        np.testing.assert_allclose(got.p_dot, ref.p_dot, atol=1e-10)
        np.testing.assert_allclose(got.p_ddot, ref.p_ddot, atol=1e-10)
        x = gs[:, :2] if activation == "position" else gs
        np.testing.assert_array_equal(cm.activated(gs), expert.activated_cluster(x))


def test_teacher_like_motion_is_cheaper_than_moving_away(expert) -> None:
    tr = expert.training
    gs = tr.generalized_states[:-1]
    nxt = tr.generalized_states[1:]
    ok = np.diff(np.concatenate([[0], np.cumsum(tr.lengths)]))  # noqa: F841 - lengths documented
    teacher = imitation_costs(expert, gs, nxt[:, 2:], nxt[:, :2], scale=2.0)
    away = imitation_costs(expert, gs, -nxt[:, 2:], gs[:, :2] - 0.5 * nxt[:, 2:], scale=2.0)
    assert np.median(teacher.r_hat) < 0.4 < 0.9 < np.median(away.r_hat)


# ------------------------------------------------------------------ the episode loop
DIRS = np.array([[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(8)])
DIRS[np.abs(DIRS) < 1e-15] = 0.0


def test_the_eight_actions() -> None:
    from dbnoil.world.actions import ACTION_NAMES, DIRECTIONS

    np.testing.assert_array_equal(DIRECTIONS, DIRS)
    np.testing.assert_allclose(np.linalg.norm(DIRECTIONS, axis=1), 1.0)
    assert ACTION_NAMES[0] == "E" and ACTION_NAMES[2] == "N" and ACTION_NAMES[4] == "W"


def reference_episode(learner, start, eps, u_eps, rand_act, u_tie, states, values):
    """A plain-Python episode built on the expert's public queries (eqs. (4)-(11))."""
    expert, cfg = learner.expert, learner.config
    w, lc = cfg.world, cfg.learner
    rho = lc.rho

    def lookup(p):
        d = [math.dist(p, q) for q in states]
        if d and min(d) <= rho:
            return min(range(len(d)), key=lambda i: (d[i], i))
        states.append(tuple(p))
        values.append(np.full(8, 1 / 8))
        return len(states) - 1

    gs = np.array([start[0], start[1], 0.0, 0.0])
    k = lookup(gs[:2])
    actions, outcome = [], None
    for t in range(w.max_steps):
        m = int(expert.activated_cluster(gs[:2]))
        if u_eps[t] < eps:
            a = int(rand_act[t])
        else:
            q = values[k]
            best = np.flatnonzero(q == q.max())
            a = int(best[min(int(u_tie[t] * len(best)), len(best) - 1)])
        psi = np.linalg.norm(expert.cluster_distribution(m).action_block().mean)
        v = psi * DIRS[a]
        new = gs[:2] + w.dt * v
        c = imitation_costs(expert, gs, v, new, kind=lc.abnormality, scale=lc.cost_scale)
        r = 1.0 - float(c.r_hat[0])
        outcome = classify(new, t + 1, w)
        terminal = outcome in ("success", "outside")
        k2 = lookup(new) if not terminal else k
        boot = 0.0 if terminal else float(values[k2].max())
        values[k][a] = (1 - lc.eta) * values[k][a] + lc.eta * (r + lc.gamma * boot)  # eq. (11)
        values[k] = values[k] / values[k].sum()
        assert math.isclose(values[k].sum(), 1.0, rel_tol=1e-12)  # every column, every update
        actions.append(a)
        gs = np.array([new[0], new[1], v[0], v[1]])
        k = k2
        if outcome is not None:
            break
    return actions, outcome or "running"


def test_compiled_loop_equals_the_reference_built_on_queries(expert) -> None:
    learner = OILLearner(expert, seed=0)
    rng = np.random.default_rng(5)
    states: list = []
    values: list = []
    from dbnoil.world.arena import sample_starts

    for ep in range(25):
        start = sample_starts(1, rng, learner.config.world)[0]
        eps = learner.config.learner.epsilon(ep * 80)
        state = rng.bit_generator.state
        outcome, n, out = learner._run(start, learner.table, eps, True, rng)
        rng2 = np.random.default_rng()
        rng2.bit_generator.state = state
        T = learner.config.world.max_steps
        u_eps, rand_act, u_tie = rng2.random(T), rng2.integers(0, 8, T), rng2.random(T)
        actions, ref_outcome = reference_episode(
            learner, start, eps, u_eps, rand_act, u_tie, states, values
        )
        assert list(out.actions[:n]) == actions
        assert ref_outcome == ("running", "success", "lost", "outside")[outcome]
    np.testing.assert_allclose(learner.state_positions, np.array(states))
    np.testing.assert_allclose(learner.q_table, np.array(values), atol=1e-9)


def test_every_column_is_a_distribution_after_training(expert) -> None:
    learner = OILLearner(expert, seed=1)

    def check(lrn, row):
        np.testing.assert_allclose(lrn.q_table.sum(axis=1), 1.0, atol=1e-12)
        assert (lrn.q_table >= 0).all()

    learner.learn(150, callback=check)
    assert len(learner.log) == 150


# ------------------------------------------------------------------ training
def test_same_seed_same_bits(expert) -> None:
    a = OILLearner(expert, seed=3).learn(120)
    b = OILLearner(expert, seed=3).learn(120)
    np.testing.assert_array_equal(a.q_table, b.q_table)
    np.testing.assert_array_equal(a.state_positions, b.state_positions)
    for col in ("outcome", "n_actions", "r_hat"):
        np.testing.assert_array_equal(a.log[col], b.log[col])
    c = OILLearner(expert, seed=4).learn(120)
    assert c.q_table.shape != a.q_table.shape or not np.array_equal(c.q_table, a.q_table)


def test_kill_and_resume_gives_the_uninterrupted_q_table(expert, tmp_path) -> None:
    full = OILLearner(expert, seed=7).learn(200)

    ckpt = tmp_path / "ckpt.npz"

    class Kill(Exception):
        pass

    def killer(lrn, row):
        if lrn.episode == 137:  # between two checkpoints
            raise Kill

    run = OILLearner(expert, seed=7)
    with pytest.raises(Kill):
        run.learn(200, callback=killer, checkpoint_every=25, checkpoint_path=ckpt)
    resumed = OILLearner.load(ckpt)
    assert resumed.episode == 125
    resumed.learn(200 - resumed.episode)
    np.testing.assert_array_equal(resumed.q_table, full.q_table)
    np.testing.assert_array_equal(resumed.state_positions, full.state_positions)
    np.testing.assert_array_equal(resumed.table.visit_counts, full.table.visit_counts)
    for col in ("outcome", "n_actions", "p_dot", "p_ddot", "r_hat", "epsilon", "n_states"):
        np.testing.assert_array_equal(resumed.log[col], full.log[col])
    np.testing.assert_array_equal(resumed.pairs()[0], full.pairs()[0])


def test_short_training_clearly_beats_a_random_policy(expert) -> None:
    trained = OILLearner(expert, seed=11).learn(400)
    untrained = OILLearner(expert, seed=11)
    untrained.table.lookup_or_add(np.zeros(2))  # one uniform column: greedy = random ties
    ev_t = trained.evaluate(100, seed=99)
    ev_r = untrained.evaluate(100, seed=99)
    assert ev_t.success_rate > 0.9
    assert ev_t.success_rate > ev_r.success_rate + 0.5
    assert np.array_equal(ev_t.starts, ev_r.starts)


def test_policies_and_qstar(expert) -> None:
    for policy in ("global", "action", "state"):
        cfg = Config().with_updates(learner={"policy": policy})
        lrn = OILLearner(expert, cfg, seed=2).learn(300)
        qs = lrn.build_qstar(seed=0)
        assert 2 <= qs.n_clusters <= cfg.learner.qstar_max_nodes
        np.testing.assert_allclose(qs.values.sum(1), 1.0)
        np.testing.assert_allclose(qs.transition_matrix.sum(1), 1.0)
        assert qs.counts.sum() == lrn.pairs()[0].shape[0]
        ev = lrn.evaluate(50, seed=3, table="qstar")
        assert ev.table == "qstar" and len(ev.trajectories) == 50


def test_log_and_callbacks(expert, tmp_path) -> None:
    lrn = OILLearner(expert, seed=5)
    lrn.learn(3000, callback=StopOnSuccessRate(0.9, window=50))
    assert len(lrn.log) < 3000  # stopped early
    assert lrn.log.success_rate(50) >= 0.9
    path = tmp_path / "log.csv"
    lrn.log.to_csv(path)
    lines = path.read_text().splitlines()
    assert lines[0].split(",")[:3] == ["episode", "outcome", "n_actions"]
    assert len(lines) == len(lrn.log) + 1
    eps = lrn.log["epsilon"]
    assert eps[0] == 1.0 and np.all(np.diff(eps) <= 0)


def test_learner_save_load_and_bad_files(expert, tmp_path) -> None:
    lrn = OILLearner(expert, seed=6).learn(80)
    lrn.build_qstar(seed=0)
    path = tmp_path / "learner.npz"
    lrn.save(path)
    back = OILLearner.load(path)
    np.testing.assert_array_equal(back.q_table, lrn.q_table)
    assert back.qstar is not None and np.array_equal(back.qstar.values, lrn.qstar.values)
    assert back.expert.equals(expert)
    ev1, ev2 = lrn.evaluate(20, seed=1), back.evaluate(20, seed=1)
    assert list(ev1.outcomes) == list(ev2.outcomes)
    data = path.read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 5):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(data[:cut])
        with pytest.raises(ModelFormatError):
            OILLearner.load(bad)
    with pytest.raises(ModelFormatError):
        OILLearner.load(REPO / "models" / "expert_default.npz")  # an expert, not a learner


def test_bad_learner_arguments(expert) -> None:
    with pytest.raises(ConfigError):
        OILLearner("not an expert")  # type: ignore[arg-type]
    lrn = OILLearner(expert, seed=0)
    with pytest.raises(ConfigError):
        lrn.learn(-1)
    with pytest.raises(ConfigError):
        lrn.learn(5, checkpoint_every=2)
    with pytest.raises(ConfigError):
        lrn.evaluate(5)  # nothing recorded yet
    with pytest.raises(ConfigError):
        Config().with_updates(learner={"policy": "both"})
