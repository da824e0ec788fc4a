"""Behaviour cloning: labels and votes by hand, the compiled episode against its reference,
the network's gradient against torch's autograd."""

from __future__ import annotations

import numpy as np
import pytest

from dbnoil.baselines.cloning import (
    ClonedPolicy,
    clone_labels,
    fit_cloned_policy,
    mlp_loss_and_gradients,
)
from dbnoil.config import Config
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.world.arena import sample_starts
from dbnoil.world.teacher import simulate_demonstrations


def test_labels_are_the_nearest_direction_of_each_demonstrated_motion() -> None:
    # motions: E, NE (45 deg), 100 deg (N is 10 deg away, NW 35), 200 deg (W 20, SW 25),
    # 300 deg (SE 15, S 30), then no motion (left out)
    def unit(deg):
        return np.array([np.cos(np.radians(deg)), np.sin(np.radians(deg))])

    p3 = np.array([3.0, 1.0]) + unit(100)
    p4 = p3 + unit(200)
    p5 = p4 + unit(300)
    z = np.vstack([[0, 0], [2, 0], [3, 1], p3, p4, p5, p5])
    pos, act = clone_labels([z])
    assert act.tolist() == [0, 1, 2, 4, 7]
    np.testing.assert_array_equal(pos, z[:5])
    # two trajectories are concatenated in order
    _, act2 = clone_labels([z, z[::-1]])
    assert len(act2) == 10 and act2[:5].tolist() == [0, 1, 2, 4, 7]
    assert act2[5:].tolist() == [3, 0, 6, 5, 4]  # reversed: 120, 20, 280, 225, 180 deg
    with pytest.raises(DataFormatError):
        clone_labels([np.zeros((4, 2))])
    with pytest.raises(DataFormatError):
        clone_labels([])


def _knn(points, labels, k):
    return ClonedPolicy("knn", np.asarray(points, float), np.asarray(labels), k, 8)


def test_knn_votes_by_hand() -> None:
    points = [[0, 0], [1, 0], [2, 0], [3, 0], [10, 10]]
    labels = [5, 5, 1, 1, 3]
    # at (0.4, 0): neighbours by distance 0 (5), 1 (5), 2 (1)
    assert _knn(points, labels, 1).act([[0.4, 0]]).tolist() == [5]
    assert _knn(points, labels, 3).act([[0.4, 0]]).tolist() == [5]
    # at (1.6, 0): 2 (1), 1 (5), 3 (1), 0 (5): k=4 ties 2-2, the nearest (label 1) wins
    assert _knn(points, labels, 4).act([[1.6, 0]]).tolist() == [1]
    # at (1.4, 0): 1 (5), 2 (1), 0 (5), 3 (1): the tie goes to 5, the nearest's label
    assert _knn(points, labels, 4).act([[1.4, 0]]).tolist() == [5]
    # equal distances: the earlier pair first ((1.5, 0) is 0.5 from pairs 1 and 2)
    assert _knn(points, labels, 1).act([[1.5, 0]]).tolist() == [5]
    # k larger than the data: every pair votes, 5 and 1 tie 2-2, (3, 0) is the nearest of them
    assert _knn(points, labels, 50).act([[9, 9]]).tolist() == [1]


@pytest.mark.parametrize("kind", ["knn", "mlp"])
def test_compiled_episode_is_the_reference_bit_for_bit(expert, kind) -> None:
    cfg = Config()
    demos = simulate_demonstrations(15, seed=3)
    policy = fit_cloned_policy(demos, cfg, kind=kind, k=3, width=8, epochs=40, seed=1)
    starts = sample_starts(12, np.random.default_rng(5), cfg.world)
    fast = policy.evaluate(expert, cfg, starts)
    ref = policy.evaluate(expert, cfg, starts, method="reference")
    assert fast.table == "bc" and list(fast.outcomes) == list(ref.outcomes)
    for a, b in zip(fast.trajectories, ref.trajectories, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fast.costs, ref.costs)
    # the actions along the path are the policy's at each position
    for path, acts in zip(fast.trajectories, fast.actions, strict=True):
        np.testing.assert_array_equal(policy.act(path[:-1]), acts)


def test_the_network_scales_each_axis_by_the_box_and_the_kernel_follows(expert) -> None:
    box = Config().with_updates(world={"arena_half_size": [40.0, 17.0]})
    demos = simulate_demonstrations(15, seed=3)
    policy = fit_cloned_policy(demos, box, kind="mlp", width=8, epochs=40, seed=1)
    assert policy.scale.tolist() == [40.0, 17.0]
    same = fit_cloned_policy(demos, Config(), kind="mlp", width=8, epochs=40, seed=1)
    assert not np.array_equal(same.weights[0], policy.weights[0])  # other inputs, other net
    starts = sample_starts(12, np.random.default_rng(5), box.world)
    fast = policy.evaluate(expert, box, starts)
    ref = policy.evaluate(expert, box, starts, method="reference")
    assert list(fast.outcomes) == list(ref.outcomes)
    for a, b in zip(fast.trajectories, ref.trajectories, strict=True):
        np.testing.assert_array_equal(a, b)
    for path, acts in zip(fast.trajectories, fast.actions, strict=True):
        np.testing.assert_array_equal(policy.act(path[:-1]), acts)


def test_knn_on_the_teachers_demonstrations_reaches_the_goal(expert) -> None:
    cfg = Config()
    policy = fit_cloned_policy(simulate_demonstrations(60, seed=0), cfg, kind="knn", k=5)
    res = policy.evaluate(expert, cfg, sample_starts(40, np.random.default_rng(1), cfg.world))
    assert res.success_rate >= 0.9


def test_network_gradient_matches_torch_autograd() -> None:
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 2))
    y = rng.integers(0, 8, size=30)
    w = (rng.normal(size=(2, 6)), rng.normal(size=6), rng.normal(size=(6, 6)),
         rng.normal(size=6), rng.normal(size=(6, 8)), rng.normal(size=8))  # fmt: skip
    loss, grads = mlp_loss_and_gradients(w, x, y)
    tw = [torch.tensor(a, dtype=torch.float64, requires_grad=True) for a in w]
    h = torch.relu(torch.tensor(x) @ tw[0] + tw[1])
    h = torch.relu(h @ tw[2] + tw[3])
    ref = torch.nn.functional.cross_entropy(h @ tw[4] + tw[5], torch.tensor(y))
    ref.backward()
    np.testing.assert_allclose(loss, ref.item(), rtol=1e-12)
    for g, t in zip(grads, tw, strict=True):
        np.testing.assert_allclose(g, t.grad.numpy(), rtol=1e-10, atol=1e-12)


def test_network_is_the_same_for_the_same_seed() -> None:
    demos = simulate_demonstrations(10, seed=2)
    a = fit_cloned_policy(demos, kind="mlp", width=8, epochs=30, seed=4)
    b = fit_cloned_policy(demos, kind="mlp", width=8, epochs=30, seed=4)
    c = fit_cloned_policy(demos, kind="mlp", width=8, epochs=30, seed=5)
    for u, v in zip(a.weights, b.weights, strict=True):
        np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a.weights[0], c.weights[0])
    assert np.isfinite(a.train_loss) and a.train_loss < np.log(8)
    with pytest.raises(ConfigError):
        fit_cloned_policy(demos, kind="svm")
    with pytest.raises(ConfigError):
        fit_cloned_policy(demos, kind="knn", k=0)


def test_a_longer_training_goes_on_from_a_shorter_one_with_the_same_bits() -> None:
    """Epochs 20, then 60 from the same start continue the kept Adam state: the weights and
    loss of 60 epochs trained from scratch; a shorter request after a longer one (no state
    at or before it) trains from the start; another seed is another start."""
    import dbnoil.baselines.cloning as C

    demos = simulate_demonstrations(15, seed=2)

    def fit(epochs: int, seed: int = 0):
        return fit_cloned_policy(demos, kind="mlp", width=8, epochs=epochs, seed=seed)

    C._RUNS.clear()
    fresh60 = fit(60)
    C._RUNS.clear()
    fresh10 = fit(10)
    C._RUNS.clear()
    fit(20)
    assert len(C._RUNS) == 1
    resumed = fit(60)
    shorter = fit(10)  # only 20 and 60 kept: from the start
    other = fit(60, seed=1)
    assert len(C._RUNS) == 2
    for got, want in ((resumed, fresh60), (shorter, fresh10)):
        assert got.train_loss == want.train_loss
        for a, b in zip(got.weights, want.weights, strict=True):
            np.testing.assert_array_equal(a, b)
    assert not np.array_equal(other.weights[0], fresh60.weights[0])


def test_the_network_trains_in_single_precision_close_to_double(monkeypatch) -> None:
    """The weights are trained in float32 (TRAIN_DTYPE) and handed back as float64 arrays of
    float32 values; a double-precision training from the same start ends at nearly the same
    loss and the same actions on the demonstrations' own positions."""
    import dbnoil.baselines.cloning as C

    demos = simulate_demonstrations(15, seed=3)
    C._RUNS.clear()
    single = fit_cloned_policy(demos, kind="mlp", width=16, epochs=150, seed=0)
    for w in single.weights:
        assert w.dtype == np.float64
        np.testing.assert_array_equal(w, w.astype(np.float32))
    monkeypatch.setattr(C, "TRAIN_DTYPE", np.float64)
    C._RUNS.clear()
    double = fit_cloned_policy(demos, kind="mlp", width=16, epochs=150, seed=0)
    assert not all(np.array_equal(a, b) for a, b in zip(single.weights, double.weights, strict=True))
    assert abs(single.train_loss - double.train_loss) < 1e-3 * double.train_loss
    agree = np.mean(single.act(single.points) == double.act(double.points))
    assert agree > 0.98
