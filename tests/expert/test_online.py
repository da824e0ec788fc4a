"""The online update of an expert (dbnoil.expert.online): GNG-U going on from its nodes,
the CPDs from sufficient statistics, forgetting, the saved state."""

from __future__ import annotations

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import ConfigError, DataFormatError, ModelError, ModelFormatError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.fitting import _sequences_of
from dbnoil.expert.online import (
    _combined,
    _scaled,
    _selected,
    fitted_config,
    params_from_state,
    state_arrays,
    state_from_training,
    statistics,
)
from dbnoil.expert.vocabulary import transition_counts


@pytest.fixture(scope="module")
def demos():
    return dbnoil.simulate_demonstrations(40, seed=5)


@pytest.fixture(scope="module")
def held():
    return dbnoil.simulate_demonstrations(15, seed=6)


@pytest.fixture(scope="module")
def fitted(demos) -> ExpertDBN:
    return dbnoil.fit_expert(demos, seed=0)


def _ll(model: ExpertDBN, seqs, view: str) -> float:
    return float(sum(model.log_likelihood(seqs, view=view, initial="prior")))


def test_an_update_with_no_new_data_changes_nothing(fitted) -> None:
    assert fitted.update([]) is fitted
    assert fitted.update(()) is fitted


def test_the_fit_statistics_give_the_fit_parameters(fitted) -> None:
    """params_from_state on the statistics fit_expert keeps is fitting's estimate."""
    p = params_from_state(fitted.online.stats, fitted.params, fitted_config(fitted.metadata))
    for field in ("initial", "transition", "means", "covariances", "inputs", "noise"):
        np.testing.assert_allclose(
            getattr(p, field), getattr(fitted.params, field), rtol=1e-12, atol=1e-14
        )
    np.testing.assert_array_equal(p.cluster_prior, fitted.cluster_prior)


def test_transition_counts_by_hand() -> None:
    """Two trajectories, labels 0 0 1 1 1 and 1 0: 0->0, 0->1, 1->1 twice, 1->0."""
    gs = np.arange(14.0).reshape(7, 2)
    st = statistics(gs, np.array([0, 0, 1, 1, 1, 1, 0]), np.array([5, 2]), np.eye(2), 2)
    assert st.transitions.tolist() == [[1.0, 1.0], [1.0, 2.0]]
    assert st.first.tolist() == [1.0, 1.0] and st.counts.tolist() == [3.0, 4.0]
    assert st.step_counts.tolist() == [2.0, 3.0]  # the steps into each cluster
    np.testing.assert_allclose(st.means, [[(0 + 2 + 12) / 3, (1 + 3 + 13) / 3], [7.0, 8.0]])
    # with A = I, e_t = x_t+1 - x_t = (2, 2) for every step
    np.testing.assert_allclose(st.step_sums, [[4.0, 4.0], [6.0, 6.0]])


def test_an_update_adds_the_new_transitions_to_the_counts(fitted) -> None:
    """The new statistics are the old ones plus the counts of the new steps' clusters
    (counted independently by vocabulary.transition_counts)."""
    new = dbnoil.simulate_demonstrations(3, seed=11)
    up = fitted.update(new, seed=1)
    report = up.metadata["updates"]["last"]
    origin = np.array(report["origin"])  # -1: a cluster GNG-U inserted
    # which cluster each new step went to: the nearest node of the updated network
    from dbnoil.expert.gng import _nearest
    from dbnoil.expert.vocabulary import features_of

    res = dbnoil.NullForceFilter.from_config(fitted_config(fitted.metadata), dt=fitted.dt)
    filtered = res.filter(new)
    X, w = features_of(filtered.generalized_states, filtered.generalized_errors,
                       "generalized_error", 4.0, fitted.dt)
    labels = _nearest(X, up.online.gng.nodes, w)
    per = np.split(labels, np.cumsum(new.lengths)[:-1])
    old = _selected(fitted.online.stats, origin).transitions
    np.testing.assert_array_equal(
        up.online.stats.transitions - old, transition_counts(per, up.n_clusters)
    )
    assert old[origin < 0].sum() == 0 and old[:, origin < 0].sum() == 0
    kept = _selected(fitted.online.stats, origin).counts.sum()  # a removed cluster's go
    assert up.online.stats.counts.sum() == kept + new.n_samples


def test_an_update_on_the_training_data_again_stays_within_noise(demos, held, fitted) -> None:
    """forgetting=None, the same 40 demonstrations again: the held-out log-likelihood moves
    by no more than twice what another GNG-U seed of the fit moves it by."""
    seqs = _sequences_of(fitted, held)
    refits = [fitted] + [dbnoil.fit_expert(demos, seed=s) for s in (1, 2)]
    up = fitted.update(demos, seed=0)
    assert up.metadata["updates"]["last"]["removed"] == 0
    for view in ("switching", "hmm"):
        fits = [_ll(m, seqs, view) for m in refits]
        noise = max(fits) - min(fits)
        assert abs(_ll(up, seqs, view) - fits[0]) <= 2 * noise, (view, fits, _ll(up, seqs, view))


def test_an_update_is_deterministic_for_a_seed(fitted) -> None:
    new = dbnoil.simulate_demonstrations(2, seed=12)
    a, b = fitted.update(new, seed=3), fitted.update(new, seed=3)
    assert a.equals(b)
    for x, y in zip(state_arrays(a.online).values(), state_arrays(b.online).values(), strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.metadata == b.metadata


def test_forgetting_weights_a_batch_as_the_same_trajectories_one_at_a_time() -> None:
    """With the labels fixed, a batch of n with forgetting f gives the statistics of n
    single updates: old * (1 - f)^n, trajectory i * (1 - f)^(n - 1 - i)."""
    rng = np.random.default_rng(0)
    M, D, lam = 3, 4, 0.8
    old = statistics(rng.normal(size=(30, D)), rng.integers(0, M, 30), np.array([10, 20]),
                     np.eye(D), M)
    trajs = [rng.normal(size=(n, D)) for n in (5, 7, 6)]
    labs = [rng.integers(0, M, len(t)) for t in trajs]
    batch = _combined(
        _scaled(old, lam**3),
        statistics(np.concatenate(trajs), np.concatenate(labs), np.array([5, 7, 6]),
                   np.eye(D), M, weights=lam ** np.array([2.0, 1.0, 0.0])),
    )
    seq = old
    for t, lab in zip(trajs, labs, strict=True):
        seq = _combined(_scaled(seq, lam), statistics(t, lab, np.array([len(t)]), np.eye(D), M))
    for x, y in zip(batch, seq, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_forgetting_follows_a_changed_teacher(fitted) -> None:
    """A swirling teacher: the update with forgetting moves the clusters' velocities
    toward the new motion more than the update without."""
    cfg = dbnoil.Config().with_updates(teacher={"swirl": 60.0})
    new = dbnoil.simulate_demonstrations(15, seed=21, config=cfg)
    held = dbnoil.simulate_demonstrations(10, seed=22, config=cfg)
    seqs = _sequences_of(fitted, held)
    keep = fitted.update(new, seed=0)
    forget = fitted.update(new, seed=0, forgetting=0.2)
    static = _ll(fitted, seqs, "switching")
    assert _ll(keep, seqs, "switching") > static
    assert _ll(forget, seqs, "switching") > _ll(keep, seqs, "switching")


def test_an_old_expert_rebuilds_its_state_from_its_training_record(expert) -> None:
    """models/expert_default.npz was saved before experts kept an online state."""
    assert expert.online is None and expert.training is not None
    state = state_from_training(expert.params, expert.training, expert.metadata)
    assert state.gng.nodes.shape == (expert.n_clusters, 6)
    np.testing.assert_array_equal(state.stats.counts, expert.training.counts)
    up = expert.update(dbnoil.simulate_demonstrations(1, seed=3), seed=0)
    assert up.online is not None and up.training is None and up.check_model()
    bare = ExpertDBN.from_parameters(np.array([[0.0, 0, 0, 0], [5, 0, 0, 0]]),
                                     np.stack([np.eye(4)] * 2), np.eye(2))
    with pytest.raises(ModelError, match="cannot be updated"):
        bare.update(dbnoil.simulate_demonstrations(1, seed=3))


def test_update_refuses_bad_arguments(fitted) -> None:
    new = dbnoil.simulate_demonstrations(1, seed=3)
    for bad in (1.0, -0.1, "0.1", float("nan")):
        with pytest.raises(ConfigError, match="forgetting"):
            fitted.update(new, forgetting=bad)
    with pytest.raises(ConfigError, match="passes"):
        fitted.update(new, passes=0)
    other = dbnoil.simulate_demonstrations(
        1, seed=3, config=dbnoil.Config().with_updates(world={"dt": 0.25})
    )
    with pytest.raises(DataFormatError, match="dt"):
        fitted.update(other)
    with pytest.raises(DataFormatError, match="Demonstrations"):
        fitted.update(np.zeros((5, 2)))


def test_the_online_state_is_saved_and_old_files_still_load(tmp_path, fitted, repo) -> None:
    up = fitted.update(dbnoil.simulate_demonstrations(2, seed=4), seed=0, forgetting=0.1)
    path = up.save(tmp_path / "updated.npz")
    back = ExpertDBN.load(path)
    assert back.equals(up) and back.metadata == up.metadata and back.training is None
    for x, y in zip(state_arrays(back.online).values(), state_arrays(up.online).values(),
                    strict=True):
        np.testing.assert_array_equal(x, y)
    assert back.online.gng.n_signals == up.online.gng.n_signals
    # the next update of the loaded model is the next update of the model
    new = dbnoil.simulate_demonstrations(1, seed=5)
    assert back.update(new, seed=1).equals(up.update(new, seed=1))
    old = ExpertDBN.load(repo / "models" / "expert_default.npz")  # format version 1
    assert old.online is None and old.training is not None


def test_a_corrupted_online_state_is_refused(tmp_path, fitted) -> None:
    from dbnoil._core.persistence import read_container, write_container
    from dbnoil.expert.file_format import expert_payload

    header, arrays = expert_payload(fitted, "x")
    ages = arrays["online/gng/ages"].copy()
    ages[0, 1], ages[1, 0] = 3, 4  # not symmetric
    write_container(tmp_path / "bad.npz", "expert", header, {**arrays, "online/gng/ages": ages})
    with pytest.raises(ModelFormatError, match="ages"):
        ExpertDBN.load(tmp_path / "bad.npz")
    counts = arrays["online/stats/counts"].copy()
    counts[2] = 0.0
    write_container(tmp_path / "c.npz", "expert", header, {**arrays, "online/stats/counts": counts})
    with pytest.raises(ModelFormatError, match="counts"):
        ExpertDBN.load(tmp_path / "c.npz")
    bad = {k: v for k, v in arrays.items() if k != "online/weights"}
    write_container(tmp_path / "m.npz", "expert", header, bad)
    with pytest.raises(ModelFormatError, match="online/weights"):
        ExpertDBN.load(tmp_path / "m.npz")
    header2, _ = read_container(fitted.save(tmp_path / "ok.npz"), "expert")
    assert header2["format_version"] == 3 and header2["online"]["n_signals"] > 0
