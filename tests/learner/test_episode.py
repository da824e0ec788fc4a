"""One episode: the compiled loop against its public numpy reference, bit for bit, and the
learner-side contracts that ride on it (dt, starts, Q*, equality, byte-identical files)."""

from __future__ import annotations

import numpy as np
import pytest

from dbnoil.config import Config
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.learner.imitation_cost import CostModel, imitation_costs, trajectory_costs
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.rewards import RewardSpec

REWARDS = {
    "imitation": None,
    "imitation-q": RewardSpec(kind="imitation", update="q_learning", name="OIL-Q"),
    "sparse": RewardSpec(kind="sparse", update="q_learning", outcome_rewards=(0, 1, 0, -1)),
    "distance": RewardSpec(kind="distance", update="q_learning", outcome_rewards=(0, 1, 0, -1)),
    "potential": RewardSpec(
        kind="potential", update="q_learning", outcome_rewards=(0, 1, 0, -1), discount=0.9
    ),
}


@pytest.mark.parametrize("reward", sorted(REWARDS))
@pytest.mark.parametrize("reading", ["clg_prediction", "predicted_cluster"])
def test_compiled_loop_equals_the_numpy_reference(expert, reward, reading) -> None:
    cfg = Config().with_updates(learner={"state_cost": reading, "policy": "global"})
    fast = OILLearner(expert, cfg, seed=4, reward=REWARDS[reward]).learn(15)
    ref = OILLearner(expert, cfg, seed=4, reward=REWARDS[reward], method="reference").learn(15)
    np.testing.assert_array_equal(fast.q_table, ref.q_table)
    np.testing.assert_array_equal(fast.state_positions, ref.state_positions)
    np.testing.assert_array_equal(fast.table.visit_counts, ref.table.visit_counts)
    for col in ("outcome", "n_actions", "p_dot", "p_ddot", "r_hat", "return"):
        np.testing.assert_array_equal(fast.log[col], ref.log[col])
    for a, b in zip(fast._all_pairs(), ref._all_pairs(), strict=True):
        np.testing.assert_array_equal(a, b)
    ev_f = fast.evaluate(5, seed=2, diagnostics=True)
    ref.method = "reference"
    ev_r = ref.evaluate(5, seed=2, diagnostics=True)
    np.testing.assert_array_equal(ev_f.picked_best, ev_r.picked_best)
    for a, b in zip(ev_f.best_costs, ev_r.best_costs, strict=True):
        np.testing.assert_array_equal(a, b)


#: Wide along x, narrow along y (the expert's clusters lie within 16.2 of the goal).
BOX_WORLD = {"arena_half_size": [40.0, 17.0]}


@pytest.mark.parametrize("reward", ["imitation", "sparse"])
def test_compiled_loop_equals_the_numpy_reference_on_a_box_world(expert, reward) -> None:
    cfg = Config().with_updates(world=BOX_WORLD, learner={"policy": "global"})
    fast = OILLearner(expert, cfg, seed=4, reward=REWARDS[reward]).learn(25)
    ref = OILLearner(expert, cfg, seed=4, reward=REWARDS[reward], method="reference").learn(25)
    assert fast.table.shape.tolist() == [28, 13]  # rho = 3: 80 / 3 and 34 / 3 cells, a border
    np.testing.assert_array_equal(fast.q_table, ref.q_table)
    np.testing.assert_array_equal(fast.state_positions, ref.state_positions)
    for col in ("outcome", "n_actions", "p_dot", "p_ddot", "r_hat", "return"):
        np.testing.assert_array_equal(fast.log[col], ref.log[col])
    for a, b in zip(fast._all_pairs(), ref._all_pairs(), strict=True):
        np.testing.assert_array_equal(a, b)
    ev_f = fast.evaluate(30, seed=2, epsilon=1.0)  # random walks reach every border
    ref.method = "reference"
    ev_r = ref.evaluate(30, seed=2, epsilon=1.0)
    np.testing.assert_array_equal(ev_f.outcomes, ev_r.outcomes)
    for a, b in zip(ev_f.trajectories, ev_r.trajectories, strict=True):
        np.testing.assert_array_equal(a, b)
    ends = np.array([t[-1] for t, o in zip(ev_f.trajectories, ev_f.outcomes, strict=True)
                     if o == "outside"])  # fmt: skip
    assert ends.size and np.all(np.any(np.abs(ends) > [40.0, 17.0], axis=1))
    assert np.any(np.abs(ends[:, 1]) < 40.0) and np.any(np.abs(ends[:, 1]) > 17.0)  # the box's side


def test_diagnostics_bound_the_chosen_cost(expert) -> None:
    lrn = OILLearner(expert, seed=1).learn(60)
    ev = lrn.evaluate(8, seed=3, diagnostics=True)
    for costs, best in zip(ev.costs, ev.best_costs, strict=True):
        assert np.all((best >= 0) & (best <= 1))
        assert best.mean() <= costs[2] + 1e-12  # R_hat of the chosen actions >= the best
    assert np.all((ev.picked_best >= 0) & (ev.picked_best <= 1))
    assert lrn.evaluate(3, seed=3).picked_best is None


def test_predicted_cluster_reading_matches_the_queries(expert) -> None:
    rng = np.random.default_rng(0)
    gs = np.column_stack([rng.uniform(-20, 20, (30, 2)), rng.normal(0, 1, (30, 2))])
    act = rng.normal(0, 1.5, (30, 2))
    reached = gs[:, :2] + 0.5 * act
    for reading in ("clg_prediction", "predicted_cluster"):
        model = CostModel.from_expert(expert, reading=reading)
        ref = imitation_costs(expert, gs, act, reached, reading=reading)
        got = model.costs(gs, act, reached)
        np.testing.assert_allclose(got.p_ddot, ref.p_ddot, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got.p_dot, ref.p_dot, rtol=1e-9, atol=1e-12)
    a = imitation_costs(expert, gs, act, reached, reading="clg_prediction").p_ddot
    b = imitation_costs(expert, gs, act, reached, reading="predicted_cluster").p_ddot
    assert not np.allclose(a, b)  # the two readings are different costs
    with pytest.raises(ConfigError, match="state_cost"):
        CostModel.from_expert(expert, reading="nearest")


def test_trajectory_costs_are_the_learners_costs_of_that_path(expert) -> None:
    x = np.array([[10.0, 5.0], [9.2, 4.6], [8.3, 4.1], [7.5, 3.7]])
    c = trajectory_costs(expert, x, 0.5)
    v = np.diff(x, axis=0) / 0.5
    gs = np.hstack([x[:-1], np.vstack([np.zeros((1, 2)), v[:-1]])])
    ref = imitation_costs(expert, gs, v, x[1:])
    np.testing.assert_array_equal(c.r_hat, ref.r_hat)
    assert c.r_hat.shape == (3,)
    with pytest.raises(ConfigError, match="positions"):
        trajectory_costs(expert, x[:1], 0.5)


def test_expert_and_world_must_share_dt(expert) -> None:
    cfg = Config().with_updates(world={"dt": 0.25})
    with pytest.raises(ConfigError, match=r"expert's dt \(0.5 s\).*world.dt = 0.25"):
        OILLearner(expert, cfg)


def test_evaluate_validates_starts_and_needs_a_built_qstar(expert) -> None:
    lrn = OILLearner(expert, seed=0).learn(20)
    for bad in (np.zeros((2, 3)), np.zeros(3), np.array([[0.0, np.nan]]), np.zeros((0, 2))):
        with pytest.raises(DataFormatError, match="starts"):
            lrn.evaluate(starts=bad)
    with pytest.raises(ConfigError, match="build_qstar"):
        lrn.evaluate(3, table="qstar")
    lrn.build_qstar(seed=5)
    assert lrn.evaluate(3, seed=0, table="qstar").outcomes.shape == (3,)
    lrn.learn(1)
    assert lrn.qstar is None  # stale after training: built again explicitly
    with pytest.raises(ConfigError, match="discarded"):
        lrn.evaluate(3, table="qstar")


def test_same_seed_gives_byte_identical_files_also_after_kill_and_resume(
    expert, tmp_path
) -> None:
    a = OILLearner(expert, seed=9).learn(40)
    b = OILLearner(expert, seed=9).learn(40)
    a.build_qstar(seed=1)
    b.build_qstar(seed=1)
    a.save(tmp_path / "a.npz")
    b.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert a.equals(b) and OILLearner.load(tmp_path / "a.npz").equals(a)

    class Kill(Exception):
        pass

    def killer(lrn, row):
        if lrn.episode == 27:
            raise Kill

    run = OILLearner(expert, seed=9)
    with pytest.raises(Kill):
        run.learn(40, callback=killer, checkpoint_every=10, checkpoint_path=tmp_path / "c.npz")
    resumed = OILLearner.load(tmp_path / "c.npz")
    assert resumed.episode == 20
    resumed.learn(20)
    resumed.build_qstar(seed=1)
    resumed.save(tmp_path / "r.npz")
    assert (tmp_path / "r.npz").read_bytes() == (tmp_path / "a.npz").read_bytes()
    assert not a.equals(OILLearner(expert, seed=8).learn(40))


def test_a_finished_run_leaves_a_final_checkpoint(expert, tmp_path) -> None:
    ckpt = tmp_path / "ckpt.npz"
    OILLearner(expert, seed=2).learn(7, checkpoint_every=50, checkpoint_path=ckpt)
    assert OILLearner.load(ckpt).episode == 7
    lrn = OILLearner.load(ckpt).learn(5, checkpoint_every=50, checkpoint_path=ckpt)
    assert OILLearner.load(ckpt).episode == 12 == lrn.episode


def test_reprs_are_short(expert) -> None:
    import dbnoil
    from dbnoil.expert.filtering import NullForceFilter

    lrn = OILLearner(expert, seed=0).learn(30)
    x = np.array([10.0, 5.0, -1.5, -0.8])
    demos = dbnoil.simulate_demonstrations(3, seed=0)
    others = (
        expert.predict(x, expert.activated_cluster(x), 1),
        expert.filter_clusters(expert.training.split()[0]),
        NullForceFilter.from_config(Config(), dim=2, dt=0.5).filter(demos),
    )
    for obj in (lrn, lrn.log, lrn.evaluate(4, seed=0), lrn.build_qstar(seed=0), *others):
        text = repr(obj)
        assert len(text) < 600 and "[[" not in text and "\n" not in text and " at 0x" not in text, text


def test_the_cost_tables_have_one_kernel_type_whatever_the_arrays_flags(expert) -> None:
    """The cost tables reach the kernel as read-only C-contiguous views: tables from a
    loaded expert (read-only arrays) and from writable, Fortran-ordered copies have the
    same numba type (one compiled specialisation), and the caller's arrays keep their
    flags."""
    import dataclasses

    import numba

    loaded = CostModel.from_expert(expert)
    fields = ("centers", "speeds", "action_mean", "action_icholesky", "dynamics",
              "prediction_offset", "prediction_icholesky")  # fmt: skip
    copies = {f: np.asfortranarray(np.array(getattr(loaded, f))) for f in fields}
    in_memory = dataclasses.replace(loaded, **copies)
    for costs in (loaded, in_memory):
        for name, value in costs.tables()._asdict().items():
            if isinstance(value, np.ndarray):
                assert not value.flags.writeable and value.flags.c_contiguous, name
    assert numba.typeof(loaded.tables()) == numba.typeof(in_memory.tables())
    assert all(a.flags.writeable for a in copies.values())


@pytest.mark.parametrize("reward", ["imitation", "sparse"])
def test_the_batched_training_path_gives_the_per_episode_bits(expert, reward) -> None:
    """learn() without callbacks runs TRAINING_BATCH episodes per compiled call; with a
    callback it runs one per call. Both give the same table, log, pairs and random state,
    across calls that end inside a batch."""
    cfg = Config()
    batched = OILLearner(expert, cfg, seed=11, reward=REWARDS[reward])
    batched.learn(OILLearner.TRAINING_BATCH + 7).learn(30)
    single = OILLearner(expert, cfg, seed=11, reward=REWARDS[reward])
    seen: list[int] = []
    single.learn(
        OILLearner.TRAINING_BATCH + 37, callback=lambda lrn, row: seen.append(row["episode"])
    )
    assert seen == list(range(OILLearner.TRAINING_BATCH + 37))
    assert batched.equals(single)
    a, b = batched.log.to_arrays(timing=False), single.log.to_arrays(timing=False)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for x, y in zip(batched._all_pairs(), single._all_pairs(), strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(batched.q_table, single.q_table)
    assert batched.rng.bit_generator.state == single.rng.bit_generator.state
    assert np.all(batched.log["wall_time"] >= 0)


_SHELL_WORLDS = {
    "paper": {},
    # the shell crosses the arena's edge: candidates are rejected, more are drawn
    "clipped": {"arena_half_size": 14.0, "start_radius": (12.0, 22.0)},
    # starts may fall in a goal disk (the inner radius inside it), with a second goal
    "goals": {"start_radius": (0.0, 9.0), "goal_radius": 2.0, "extra_goals": ((5.0, 5.0),)},
    "obstacle": {"obstacles": ((8.0, 8.0, 6.0), (-10.0, 2.0, 4.0))},
    "offset": {"goal": (3.0, -2.0), "arena_center": (1.0, 1.0), "start_radius": (4.0, 30.0)},
}


@pytest.mark.parametrize("name", sorted(_SHELL_WORLDS))
def test_the_compiled_shell_draws_give_the_start_samplers_bits(name) -> None:
    """fill_batch_on_shell draws each episode's start and draws in one compiled call with
    the same bits as fill_batch with one StartSampler start per row, and leaves the
    generator where it leaves it, in every kind of plane shell (clipped by the arena,
    reaching a goal, around obstacles)."""
    from dbnoil.config import WorldConfig
    from dbnoil.learner.episode import fill_batch, fill_batch_on_shell, new_batch
    from dbnoil.world.arena import StartSampler

    world = WorldConfig(**_SHELL_WORLDS[name])
    sampler = StartSampler(world)
    shell = sampler.plane_shell()
    assert shell is not None
    eps = lambda i: 0.5 / (i + 1)  # noqa: E731
    a, b = new_batch(40, 25, 2), new_batch(40, 25, 2)
    ga, gb = np.random.default_rng(7), np.random.default_rng(7)
    fill_batch(a, ga, 8, lambda _i: sampler(1, ga)[0], eps)
    assert fill_batch_on_shell(b, gb, 8, shell, eps) == -1
    np.testing.assert_array_equal(a.out.positions[:, 0], b.out.positions[:, 0])
    for x, y in zip(a.draws, b.draws, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.epsilons, b.epsilons)
    assert ga.bit_generator.state == gb.bit_generator.state


def test_the_shell_is_not_offered_where_starts_are_drawn_otherwise() -> None:
    from dbnoil.config import WorldConfig
    from dbnoil.world.arena import StartSampler

    assert StartSampler(WorldConfig(dim=3)).plane_shell() is None
    assert StartSampler(WorldConfig(start_points=((5.0, 5.0),))).plane_shell() is None


def test_a_start_the_compiled_shell_cannot_place_is_reported() -> None:
    """A shell whose every candidate is rejected gives the failing row; the learner raises
    the sampler's ConfigError."""
    from dbnoil.config import WorldConfig
    from dbnoil.learner.episode import fill_batch_on_shell, new_batch
    from dbnoil.world.arena import StartSampler

    sampler = StartSampler(WorldConfig())
    shell = sampler.plane_shell()
    params = shell.params.copy()
    params[6] = params[7] = 0.0  # a start region of no width: nothing lies inside it
    batch = new_batch(3, 10, 2)
    failed = fill_batch_on_shell(
        batch, np.random.default_rng(0), 8, shell._replace(params=params), lambda i: 0.1
    )
    assert failed == 0
    assert sampler.max_tries(1) == 11_000 == int(sampler.plane_shell().params[10])
    err = sampler.placement_error(1, 0.0, 0, sampler.max_tries(1))
    assert isinstance(err, ConfigError) and "only 0 placed after 11000" in str(err)


def test_the_compiled_episode_summaries_give_numpys_bits() -> None:
    """batch_summaries' compiled means and returns equal costs[i, :n].mean(axis=0) and
    np.sum(rewards[i, :n]) bit for bit (the returns summed pairwise as NumPy does, across
    its 8-element and 128-element blocks and the halving above), NaN means for n = 0."""
    from dbnoil.learner.episode import batch_summaries, new_batch

    g = np.random.default_rng(3)
    for T in (5, 9, 130, 300, 1100):
        batch = new_batch(40, T, 2)
        batch.out.costs[:] = g.random((40, T, 3)) * 10.0 ** g.uniform(-3, 3, (40, T, 3))
        batch.out.rewards[:] = g.standard_normal((40, T)) * 10.0 ** g.uniform(-3, 3, (40, T))
        batch.counts[:] = g.integers(0, T + 1, 40)
        batch.counts[0], batch.counts[1] = 0, T
        fast = batch_summaries(batch)
        ref = batch_summaries(batch, method="reference")
        for x, y in zip(fast, ref, strict=True):
            np.testing.assert_array_equal(x, y)
        for i, n in enumerate(batch.counts):
            assert fast[1][i] == np.sum(batch.out.rewards[i, :n])
        assert np.isnan(fast[0][0]).all()
    with pytest.raises(ConfigError, match="method"):
        batch_summaries(batch, method="slow")  # type: ignore[arg-type]
