"""Vocabulary: cluster Gaussians, transition matrix, dwell times, the whole fit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.expert.vocabulary import (
    cluster_gaussians,
    dwell_times,
    remove_self_transitions,
    transition_counts,
    transition_matrix,
)

label_lists = st.lists(
    st.lists(st.integers(0, 5), min_size=1, max_size=30).map(np.array), min_size=1, max_size=8
)


@settings(max_examples=60, deadline=None)
@given(labels=label_lists, alpha=st.sampled_from([0.0, 0.5, 1.0]), seed=st.integers(0, 2**16))
def test_rows_sum_to_one_and_order_of_trajectories_does_not_matter(labels, alpha, seed) -> None:
    C = transition_counts(labels, 6)
    assert C.sum() == sum(max(len(lab) - 1, 0) for lab in labels)
    perm = np.random.default_rng(seed).permutation(len(labels))
    np.testing.assert_array_equal(transition_counts([labels[i] for i in perm], 6), C)
    P = transition_matrix(C, alpha)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    assert (P >= 0).all()
    P_ns, never_left = remove_self_transitions(C)
    np.testing.assert_allclose(P_ns.sum(axis=1), 1.0)
    off = ~np.eye(6, dtype=bool)
    assert (P_ns[~never_left][:, :][off[~never_left]] >= 0).all()
    assert np.all(np.diag(P_ns)[~never_left] == 0)
    assert np.all(np.diag(P_ns)[never_left] == 1)


def test_counts_never_cross_trajectory_ends() -> None:
    C = transition_counts([np.array([0, 0, 1]), np.array([2, 2])], 3)
    expected = np.array([[1, 1, 0], [0, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(C, expected)
    P = transition_matrix(C)
    np.testing.assert_allclose(P, [[0.5, 0.5, 0], [0, 1, 0], [0, 0, 1]])  # 1 is absorbing
    np.testing.assert_allclose(transition_matrix(C, 1.0)[1], [1 / 3] * 3)


def test_dwell_times_by_hand() -> None:
    labs = [np.array([0, 0, 0, 1, 1, 0]), np.array([1, 2, 2, 2, 2])]
    # cluster 0: runs 3 and 1; cluster 1: runs 2 and 1; cluster 2: one run of 4
    np.testing.assert_allclose(dwell_times(labs, 4), [2.0, 1.5, 4.0, 0.0])


def test_cluster_gaussians_without_shrinkage_is_the_sample_covariance() -> None:
    rng = np.random.default_rng(0)
    x = rng.standard_normal((300, 3))
    labels = rng.integers(0, 3, 300)
    means, covs, counts = cluster_gaussians(x, labels, 3, shrinkage=0.0, floor=1e-12)
    for m in range(3):
        members = x[labels == m]
        np.testing.assert_allclose(means[m], members.mean(0))
        np.testing.assert_allclose(covs[m], np.cov(members.T, bias=True), atol=1e-10)
        assert counts[m] == len(members)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 40),
    m=st.integers(1, 6),
    shrink=st.floats(0.0, 10.0),
    seed=st.integers(0, 1000),
)
def test_covariances_are_positive_definite_even_for_tiny_clusters(n, m, shrink, seed) -> None:
    rng = np.random.default_rng(seed)
    m = min(m, n)
    x = rng.standard_normal((n, 4)) * rng.uniform(0, 5, 4)
    labels = np.r_[np.arange(m), rng.integers(0, m, n - m)]
    _, covs, _ = cluster_gaussians(x, labels, m, shrinkage=shrink, floor=1e-6)
    assert np.linalg.eigvalsh(covs).min() > 0
    np.testing.assert_allclose(covs, np.swapaxes(covs, 1, 2))


@pytest.fixture(scope="module")
def fitted():
    import dbnoil

    demos = dbnoil.simulate_demonstrations(40, seed=7)
    return demos, dbnoil.fit_vocabulary(demos, seed=7)


def test_fit_vocabulary_end_to_end(fitted) -> None:
    from dbnoil.config import GNGUConfig

    demos, voc = fitted
    M = voc.n_clusters
    assert 2 <= M <= GNGUConfig().max_nodes
    assert voc.means.shape == (M, 4) and voc.covariances.shape == (M, 4, 4)
    assert np.linalg.eigvalsh(voc.covariances).min() > 0
    np.testing.assert_allclose(voc.transition_matrix.sum(1), 1.0)
    np.testing.assert_allclose(voc.transition_matrix_no_self.sum(1), 1.0)
    np.testing.assert_allclose(voc.initial_probabilities.sum(), 1.0)
    assert [len(lab) for lab in voc.labels] == list(demos.lengths)
    assert voc.counts.sum() == demos.n_samples and (voc.counts > 0).all()
    np.testing.assert_array_equal(voc.transition_counts, transition_counts(voc.labels, M))
    assert set(voc.graph.nodes) == set(range(M))
    assert (voc.dwell_time >= 1).all()


def test_clusters_encode_the_teachers_field(fitted) -> None:
    """Far from the goal, each cluster's mean velocity points at the goal at about beta."""
    from dbnoil.config import Config

    _, voc = fitted
    cfg = Config()
    pos, vel = voc.means[:, :2], voc.mean_velocities
    to_goal = np.asarray(cfg.world.goal) - pos
    dist = np.linalg.norm(to_goal, axis=1)
    far = dist > 8
    assert far.sum() >= 3
    cos = np.sum(vel[far] * to_goal[far], axis=1) / (np.linalg.norm(vel[far], axis=1) * dist[far])
    assert cos.min() > 0.8
    speed = np.linalg.norm(vel[far], axis=1)
    np.testing.assert_allclose(np.median(speed), cfg.teacher.beta, rtol=0.2)


def test_fit_is_reproducible(fitted) -> None:
    import dbnoil

    demos, voc = fitted
    again = dbnoil.fit_vocabulary(demos, seed=7)
    np.testing.assert_array_equal(again.means, voc.means)
    np.testing.assert_array_equal(again.transition_counts, voc.transition_counts)
    other = dbnoil.fit_vocabulary(demos, seed=8)
    assert other.means.shape != voc.means.shape or not np.array_equal(other.means, voc.means)


def test_the_order_of_the_demonstrations_does_not_matter(fitted) -> None:
    import dbnoil

    demos, voc = fitted
    shuffled = demos.shuffled(3)
    other = dbnoil.fit_vocabulary(shuffled, seed=7)
    np.testing.assert_array_equal(other.nodes, voc.nodes)  # the same GNG-U network
    np.testing.assert_array_equal(other.transition_counts, voc.transition_counts)
    # the same clusters: means and covariances up to the order of summation
    np.testing.assert_allclose(other.means, voc.means, rtol=0, atol=1e-12)
    np.testing.assert_allclose(other.covariances, voc.covariances, rtol=0, atol=1e-12)
