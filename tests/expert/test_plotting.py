"""Tests of dbnoil.expert.plotting, the panels of the paper's Fig. 2."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dbnoil.expert import plotting
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.inspection import transition_matrix_no_self
from dbnoil.expert.params import TrainingRecord

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------- models
def _hand_model(metadata: dict | None = None) -> ExpertDBN:
    means = np.array(
        [[0.0, 0.0, 1.0, 0.0], [5.0, 0.0, 0.0, 1.0], [5.0, 5.0, -1.0, 0.0], [0.0, 5.0, 0.0, -1.0]]
    )
    covs = np.stack(
        [
            np.diag([1.0, 0.3, 0.1, 0.1]),
            np.eye(4),
            np.diag([0.2, 1.5, 0.1, 0.1]),
            0.5 * np.eye(4),
        ]
    )
    covs[0, 0, 1] = covs[0, 1, 0] = 0.3
    T = np.array(
        [
            [0.8, 0.2, 0.0, 0.0],
            [0.0, 0.7, 0.25, 0.05],
            [0.0, 0.0, 0.9, 0.1],
            [0.03, 0.0, 0.0, 0.97],
        ]
    )
    return ExpertDBN.from_parameters(means, covs, T, metadata=metadata)


def _with_hand_training(model: ExpertDBN, seed: int = 0) -> ExpertDBN:
    """The hand model plus a hand-built TrainingRecord (independent of fit_expert)."""
    rng = np.random.default_rng(seed)
    M, D = model.means.shape
    labels = np.repeat(np.arange(M), 15)
    gs = model.means[labels] + 0.3 * rng.standard_normal((labels.size, D))
    lengths = np.array([labels.size // 2, labels.size - labels.size // 2])
    counts = np.bincount(labels, minlength=M)
    tc = np.zeros((M, M))
    np.add.at(tc, (labels[:-1], labels[1:]), 1.0)
    tc[3, 0] = 1.0  # something out of the last cluster
    record = TrainingRecord(
        generalized_states=gs,
        generalized_errors=np.hstack([gs, gs[:, 2:]]),
        labels=labels,
        lengths=lengths,
        counts=counts,
        transition_counts=tc,
        dwell_time=np.full(M, 15.0),
        edges=np.array([[0, 1], [1, 2], [2, 3]]),
    )
    return ExpertDBN(
        model.initial,
        model.transition,
        model.emission,
        model.dynamics,
        model.observation,
        dt=model.dt,
        training=record,
        metadata={"config": {"world": {"goal": [2.5, 2.5]}}},
    )


@pytest.fixture(scope="module")
def hand() -> ExpertDBN:
    return _hand_model()


@pytest.fixture(scope="module")
def fitted() -> ExpertDBN:
    """A model fitted on demonstrations; a hand-built training record if fitting fails."""
    import dbnoil

    try:
        fit = getattr(dbnoil, "fit_expert", None)
        if fit is None:
            from dbnoil.expert.fitting import fit_expert as fit
        model = fit(dbnoil.simulate_demonstrations(20, seed=0), seed=0)
    except Exception:  # the fitting pipeline is not this module's concern
        model = _with_hand_training(_hand_model())
    assert model.training is not None
    return model


@pytest.fixture(scope="module")
def hand_trained() -> ExpertDBN:
    return _with_hand_training(_hand_model())


def _by_gid(items, gid: str):
    found = [it for it in items if it.get_gid() == gid]
    assert len(found) == 1, f"expected one artist with gid {gid!r}, found {len(found)}"
    return found[0]


def _expected_edges(model: ExpertDBN, threshold: float) -> set[tuple[int, int]]:
    """Edges i -> j (i != j) above threshold, from the counts / matrix, computed here."""
    base = (
        model.training.transition_counts if model.training is not None else model.transition_matrix
    )
    C = np.array(base, dtype=float)
    np.fill_diagonal(C, 0.0)
    rows = C.sum(axis=1, keepdims=True)
    P = np.divide(C, rows, out=np.zeros_like(C), where=rows > 0)
    return {(int(i), int(j)) for i, j in zip(*np.nonzero(P > threshold), strict=True)}


# --------------------------------------------------------------------- import
def test_importing_plotting_does_not_import_matplotlib() -> None:
    code = (
        "import sys, dbnoil, dbnoil.expert.plotting\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# --------------------------------------------------------------------- (a)
@pytest.mark.parametrize("which", ["fitted", "hand_trained"])
def test_plot_clusters_with_training_scatters_every_state(which: str, request) -> None:
    model: ExpertDBN = request.getfixturevalue(which)
    ax = plotting.plot_clusters(model)
    from matplotlib.axes import Axes

    assert isinstance(ax, Axes)
    tr = model.training
    dots = _by_gid(ax.collections, "generalized_states")
    offsets = np.asarray(dots.get_offsets())
    assert offsets.shape == (tr.generalized_states.shape[0], 2)
    np.testing.assert_allclose(offsets, tr.generalized_states[:, :2])
    # one colour per cluster: same label -> same colour, different labels -> different
    colours = np.asarray(dots.get_facecolors())[:, :3]
    labels = np.asarray(tr.labels)
    for m in np.unique(labels):
        assert np.allclose(colours[labels == m], colours[labels == m][0])
    firsts = np.array([colours[labels == m][0] for m in np.unique(labels)])
    assert len(np.unique(np.round(firsts, 6), axis=0)) == len(np.unique(labels))
    cents = _by_gid(ax.collections, "centroids")
    np.testing.assert_allclose(np.asarray(cents.get_offsets()), model.means[:, :2])
    assert "no training record" not in ax.get_title()
    assert ax.get_legend() is not None


def test_plot_clusters_without_training_draws_ellipses(hand: ExpertDBN) -> None:
    assert hand.training is None
    ax = plotting.plot_clusters(hand)
    assert "no training record" in ax.get_title()
    assert not [c for c in ax.collections if c.get_gid() == "generalized_states"]
    for m in range(hand.n_clusters):
        ell = _by_gid(ax.patches, f"ellipse {m}")
        np.testing.assert_allclose(ell.center, hand.means[m, :2])
        vals = np.linalg.eigvalsh(hand.covariances[m, :2, :2])
        np.testing.assert_allclose(
            sorted([ell.width, ell.height]), sorted(4.0 * np.sqrt(vals)), rtol=1e-9
        )
    # the axes' view contains every ellipse's centre and its 2-sigma reach along x
    x0, x1 = ax.get_xlim()
    sx = 2 * np.sqrt(hand.covariances[:, 0, 0])
    assert x0 <= (hand.means[:, 0] - sx).min() and x1 >= (hand.means[:, 0] + sx).max()


def test_panel_functions_draw_on_a_given_axes(hand: ExpertDBN) -> None:
    from matplotlib.figure import Figure

    fig = Figure()
    axes = fig.subplots(2, 2).ravel()
    funcs = (
        plotting.plot_clusters,
        plotting.plot_mean_velocities,
        plotting.plot_cluster_graph,
        plotting.plot_transition_matrix,
    )
    for ax, func in zip(axes, funcs, strict=True):
        assert func(hand, ax) is ax


# --------------------------------------------------------------------- (b)
@pytest.mark.parametrize("which", ["fitted", "hand"])
def test_plot_mean_velocities_one_arrow_per_cluster(which: str, request) -> None:
    from matplotlib.quiver import Quiver

    model: ExpertDBN = request.getfixturevalue(which)
    ax = plotting.plot_mean_velocities(model)
    quivers = [c for c in ax.collections if isinstance(c, Quiver)]
    assert len(quivers) == 1
    q = quivers[0]
    assert q.N == model.n_clusters
    np.testing.assert_allclose(np.asarray(q.get_offsets()), model.means[:, :2])
    np.testing.assert_allclose(np.column_stack([q.U, q.V]), model.params.mean_velocities[:, :2])
    has_goal = "world" in model.metadata.get("config", {})
    assert bool([ln for ln in ax.lines if ln.get_gid() == "goal"]) == has_goal


def test_plot_mean_velocities_marks_the_goal() -> None:
    model = _hand_model(metadata={"config": {"world": {"goal": [2.5, 1.0]}}})
    ax = plotting.plot_mean_velocities(model)
    goal = _by_gid(ax.lines, "goal")
    np.testing.assert_allclose(np.column_stack(goal.get_data()).ravel(), [2.5, 1.0])
    assert len(plotting.plot_mean_velocities(_hand_model(metadata={"config": {}})).lines) == 0


# --------------------------------------------------------------------- (c)
@pytest.mark.parametrize("which", ["fitted", "hand", "hand_trained"])
@pytest.mark.parametrize("threshold", [0.05, 0.2])
def test_plot_cluster_graph_edges_above_threshold(which: str, threshold: float, request) -> None:
    from matplotlib.patches import FancyArrowPatch

    model: ExpertDBN = request.getfixturevalue(which)
    ax = plotting.plot_cluster_graph(model, threshold=threshold)
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    expected = _expected_edges(model, threshold)
    assert len(arrows) == len(expected)

    def ends(arrow) -> tuple[int, int]:
        i, j = arrow.get_gid().removeprefix("edge ").split("->")
        return int(i), int(j)

    assert {ends(a) for a in arrows} == expected
    # width proportional to the probability
    P = transition_matrix_no_self(model)
    ratios = [a.get_linewidth() / P[ends(a)] for a in arrows]
    if ratios:
        np.testing.assert_allclose(ratios, ratios[0])
    nodes = _by_gid(ax.collections, "nodes")
    np.testing.assert_allclose(np.asarray(nodes.get_offsets()), model.means[:, :2])
    assert f"{len(expected)} transitions" in ax.get_title()


def test_plot_cluster_graph_hand_model_edges(hand: ExpertDBN) -> None:
    # rows without self-transitions: 0 -> 1 (1.0); 1 -> 2 (0.833), 1 -> 3 (0.167);
    # 2 -> 3 (1.0); 3 -> 0 (1.0)
    ax = plotting.plot_cluster_graph(hand, threshold=0.05)
    gids = sorted(p.get_gid() for p in ax.patches if (p.get_gid() or "").startswith("edge"))
    assert gids == ["edge 0->1", "edge 1->2", "edge 1->3", "edge 2->3", "edge 3->0"]
    ax = plotting.plot_cluster_graph(hand, threshold=0.5)
    assert len([p for p in ax.patches if (p.get_gid() or "").startswith("edge")]) == 4


# --------------------------------------------------------------------- (d)
@pytest.mark.parametrize("which", ["fitted", "hand"])
def test_plot_transition_matrix_shows_the_matrix(which: str, request) -> None:
    model: ExpertDBN = request.getfixturevalue(which)
    ax = plotting.plot_transition_matrix(model)
    assert len(ax.images) == 1
    np.testing.assert_array_equal(np.asarray(ax.images[0].get_array()), model.transition_matrix)
    assert "s\u209c" in ax.get_ylabel()  # plain Unicode subscripts, no mathtext
    assert "s\u209c\u208a\u2081" in ax.get_xlabel()
    # the colorbar is a second Axes of the same figure, labelled with its square-root scale
    assert len(ax.figure.axes) == 2
    assert "square-root" in ax.figure.axes[1].get_ylabel()
    assert ax.images[0].norm.gamma == 0.5


# --------------------------------------------------------------------- figure
def _check_png(path: Path, min_size: int = 10_000) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > min_size


def test_plot_fig2_writes_a_png(fitted: ExpertDBN, tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    target = tmp_path / "nested" / "dir" / "fig2.png"
    fig = plotting.plot_fig2(fitted, target, dpi=60)
    assert isinstance(fig, Figure)
    _check_png(target)
    assert sorted(os.listdir(target.parent)) == ["fig2.png"]  # no temporary left
    titles = [ax.get_title() for ax in fig.axes]
    for tag in ("(a)", "(b)", "(c)", "(d)"):
        assert sum(t.startswith(tag) for t in titles) == 1
    assert fig.get_suptitle().startswith("Fig. 2")
    # 4 panels + the TM's colorbar
    assert len(fig.axes) == 5


def test_plot_fig2_without_path_writes_nothing(
    hand: ExpertDBN, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    fig = plotting.plot_fig2(hand)
    assert fig is not None and os.listdir(tmp_path) == []


def test_plot_fig2_method_and_other_suffix(hand: ExpertDBN, tmp_path: Path) -> None:
    hand.plot_fig2(str(tmp_path / "fig2.png"))
    _check_png(tmp_path / "fig2.png")
    plotting.plot_fig2(hand, tmp_path / "fig2.svg")
    assert (tmp_path / "fig2.svg").read_text().lstrip().startswith("<?xml")


def test_plot_fig2_failure_leaves_no_partial_file(
    hand: ExpertDBN, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from matplotlib.figure import Figure

    def broken_savefig(self, fname, *args, **kwargs):
        with open(fname, "wb") as fh:
            fh.write(PNG_SIGNATURE[:4])
        raise RuntimeError("disk full")

    target = tmp_path / "fig2.png"
    target.write_bytes(b"old")
    monkeypatch.setattr(Figure, "savefig", broken_savefig)
    with pytest.raises(RuntimeError, match="disk full"):
        plotting.plot_fig2(hand, target)
    assert target.read_bytes() == b"old"  # the previous file is untouched
    assert os.listdir(tmp_path) == ["fig2.png"]


def test_save_fig2_panels_writes_four_pngs(hand_trained: ExpertDBN, tmp_path: Path) -> None:
    out = tmp_path / "panels"
    paths = plotting.save_fig2_panels(hand_trained, out, dpi=50)
    assert [p.name for p in paths] == [
        "fig2a_clusters.png",
        "fig2b_mean_velocity.png",
        "fig2c_cluster_graph.png",
        "fig2d_transition_matrix.png",
    ]
    assert list(plotting.FIG2_PANEL_FILES) == [p.name for p in paths]
    for p in paths:
        assert p.parent == out
        _check_png(p, min_size=2_000)
    assert sorted(os.listdir(out)) == sorted(p.name for p in paths)


def test_no_pyplot_needed(hand: ExpertDBN) -> None:
    code = (
        "import sys, numpy as np\n"
        "from dbnoil.expert.dbn import ExpertDBN\n"
        "from dbnoil.expert.plotting import plot_fig2\n"
        "m = ExpertDBN.from_parameters(np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]),"
        " np.stack([np.eye(4)] * 2), [[0.9, 0.1], [0.2, 0.8]])\n"
        "plot_fig2(m)\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    env.pop("DISPLAY", None)
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60, env=env)


def test_the_world_plots_draw_the_obstacles() -> None:
    import matplotlib.pyplot as plt

    from dbnoil.config import Config
    from dbnoil.expert.fitting import fit_expert
    from dbnoil.expert.plotting import plot_clusters, plot_mean_velocities
    from dbnoil.world.scenarios import OBSTACLES, scenario_config
    from dbnoil.world.teacher import simulate_demonstrations

    cfg = scenario_config("obstacle", Config()).with_updates(gng={"max_nodes": 12})
    expert = fit_expert(simulate_demonstrations(8, seed=2, config=cfg), cfg, seed=2)
    assert expert.world.obstacles == OBSTACLES
    for plot in (plot_clusters, plot_mean_velocities):
        ax = plot(expert)
        disks = [p for p in ax.patches if p.get_gid() == "obstacle"]
        assert [(*d.center, d.radius) for d in disks] == list(OBSTACLES)
        plt.close(ax.figure)
