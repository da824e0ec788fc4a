"""The plots of the paper's Fig. 2: what the expert learned from the teacher.

Fig. 2 of the paper ("Learning E̊") has four panels, one function each here:

(a) :func:`plot_clusters`, the clustering of the generalized errors (GEs): the
    training generalized states' positions coloured by their cluster, with the
    centroids;
(b) :func:`plot_mean_velocities`, each cluster's mean velocity drawn at its centroid;
(c) :func:`plot_cluster_graph`, the clusters' relationship: a directed graph of the
    transitions to the next *different* cluster;
(d) :func:`plot_transition_matrix`, the transition matrix (TM) ``P(s_{t+1} | s_t)``.

:func:`plot_fig2` puts the four on one figure and :func:`save_fig2_panels` writes
them as separate PNGs. Each panel function takes an optional Matplotlib ``Axes`` and
returns the ``Axes`` it drew on.

Matplotlib is imported inside the functions only (importing this module stays
cheap) and figures are built with :class:`matplotlib.figure.Figure` directly,
without pyplot, so nothing here needs a display or changes the global backend.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dbnoil._core.atomic import atomic_path
from dbnoil.config import WorldConfig
from dbnoil.expert.inspection import transition_matrix_no_self
from dbnoil.expert.params import ExpertLike, as_params

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "FIG2_PANEL_FILES",
    "draw_obstacles",
    "plot_cluster_graph",
    "plot_clusters",
    "plot_fig2",
    "plot_mean_velocities",
    "plot_transition_matrix",
    "save_fig2_panels",
]

#: File names written by :func:`save_fig2_panels`, in panel order (a) .. (d).
FIG2_PANEL_FILES: tuple[str, ...] = (
    "fig2a_clusters.png",
    "fig2b_mean_velocity.png",
    "fig2c_cluster_graph.png",
    "fig2d_transition_matrix.png",
)

_TITLES = {
    "a": "(a) Clustering of GEs",
    "b": "(b) Mean velocity of each cluster",
    "c": "(c) Clusters' relationship",
    "d": "(d) Transition matrix (TM)",
}


# --------------------------------------------------------------------- helpers
def _new_axes(ax: Axes | None, figsize: tuple[float, float] = (6.0, 5.5)) -> Axes:
    """``ax`` itself, or the single Axes of a new pyplot-free Figure."""
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig.add_subplot()


def _xy(a: np.ndarray) -> np.ndarray:
    """The first two columns of ``(N, k)`` positions (a zero column added when ``k == 1``)."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] == 0:
        raise ValueError(f"expected (N, d) positions, got shape {a.shape}")
    if a.shape[1] == 1:
        return np.hstack([a, np.zeros_like(a)])
    return a[:, :2]


def _centroid_xy(expert: ExpertLike) -> np.ndarray:
    """``(M, 2)`` position block of the centroids."""
    p = as_params(expert)
    return _xy(np.asarray(p.means)[:, : p.dim])


def _cluster_colors(n: int) -> np.ndarray:
    """``(n, 4)`` RGBA colours, one per cluster, the same in every panel.

    Qualitative palettes (tab10, tab20, then tab20 + tab20b + tab20c) keep
    neighbouring indices distinguishable; beyond 60 clusters a sampled hue wheel.
    """
    from matplotlib import colormaps

    if n <= 10:
        return np.asarray(colormaps["tab10"](np.arange(n)))
    if n <= 20:
        return np.asarray(colormaps["tab20"](np.arange(n)))
    if n <= 60:
        pal = np.vstack([colormaps[name](np.arange(20)) for name in ("tab20", "tab20b", "tab20c")])
        return pal[:n]
    return np.asarray(colormaps["hsv"](np.linspace(0.0, 1.0, n, endpoint=False)))


def _metadata(expert: ExpertLike) -> dict[str, Any]:
    meta = getattr(expert, "metadata", None)
    return meta if isinstance(meta, dict) else {}


def _world(expert: ExpertLike) -> WorldConfig | None:
    """The world of ``metadata["world"]`` (None without one, or for one that is not a world)."""
    data = _metadata(expert).get("world")
    if not isinstance(data, dict):
        return None
    try:
        return WorldConfig(**data)
    except (TypeError, ValueError):
        return None


def _goal(expert: ExpertLike) -> np.ndarray | None:
    """The goals as ``(k, 2)``: the expert's own world's (``metadata["world"]``, as
    :attr:`ExpertDBN.world <dbnoil.expert.dbn.ExpertDBN.world>` reads it; a world from data
    has up to 20), else the recorded ``metadata["config"]["world"]["goal"]``."""
    world = _world(expert)
    try:
        goal = world.goals if world is not None else [_metadata(expert)["config"]["world"]["goal"]]
    except (KeyError, TypeError):
        return None
    try:
        g = np.atleast_2d(np.asarray(goal, dtype=float))
    except (TypeError, ValueError):
        return None
    if g.shape[1] == 1:
        g = np.column_stack([g[:, 0], np.zeros(len(g))])
    if g.shape[1] < 2 or not np.isfinite(g).all():
        return None
    return g[:, :2]


def _unit(expert: ExpertLike) -> str:
    """``"m"`` for an expert of projected longitude/latitude, else ``"units"``."""
    meta = _metadata(expert)
    proj = meta.get("projection")
    return str(proj.get("units", "m")) if isinstance(proj, dict) else "units"


def draw_obstacles(ax: Axes, world: WorldConfig | None) -> None:
    """Draw the disks of ``world.obstacles`` (none for ``None``) as grey circles,
    ``gid="obstacle"``, and take them into the axes' data limits."""
    if world is None or not world.obstacles:
        return
    from matplotlib.patches import Circle

    for k, (x, y, r) in enumerate(world.obstacles):
        ax.add_patch(
            Circle(
                (x, y), r, facecolor="0.55", edgecolor="0.2", alpha=0.6, zorder=1.5,
                label="obstacle" if k == 0 else None, gid="obstacle",
            )
        )  # fmt: skip
        ax.update_datalim([(x - r, y - r), (x + r, y + r)])


def _spatial_axes(ax: Axes, unit: str = "units") -> None:
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, linewidth=0.4, alpha=0.4)


def _nn_spacing(pts: np.ndarray) -> float:
    """Median nearest-neighbour distance between points (1.0 if undefined)."""
    if len(pts) < 2:
        return 1.0
    dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    np.fill_diagonal(dist, np.inf)
    nn = dist.min(axis=1)
    nn = nn[np.isfinite(nn) & (nn > 0)]
    return float(np.median(nn)) if nn.size else 1.0


# --------------------------------------------------------------------- (a)
def plot_clusters(expert: ExpertLike, ax: Axes | None = None) -> Axes:
    """Fig. 2-(a): the clustered generalized errors, seen in position space.

    With a training record, every training generalized state's position
    ``X~_t[:2]`` is a dot coloured by its cluster label and the centroids
    ``xi~_m[:2]`` are black crosses (labelled with their index). Without one (a
    model built by hand), each cluster Gaussian's position marginal is drawn as
    its 2-sigma ellipse instead, and the title says so.

    Parameters
    ----------
    expert:
        The expert model (an :class:`~dbnoil.expert.dbn.ExpertDBN`: its ``params``,
        ``training`` and ``metadata``; a bare :class:`~dbnoil.expert.params.ExpertParams`
        draws without the training record and the goal).
    ax:
        Axes to draw on; a new figure's when None.

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on. The training dots are the collection with gid
        ``"generalized_states"``, the centroids ``"centroids"``, the ellipses
        patches with gid ``"ellipse <m>"``.
    """
    from matplotlib.patches import Ellipse

    ax = _new_axes(ax)
    M = as_params(expert).n_clusters
    colors = _cluster_colors(M)
    centroids = _centroid_xy(expert)
    training = getattr(expert, "training", None)
    if training is not None:
        pos = _xy(training.generalized_states)
        labels = np.asarray(training.labels, dtype=np.int64)
        ax.scatter(
            pos[:, 0],
            pos[:, 1],
            c=colors[labels],
            s=9,
            alpha=0.75,
            linewidths=0,
            label="training states (colour = cluster)",
            gid="generalized_states",
        )
        title = _TITLES["a"] + f": {M} clusters"
    else:
        cov = np.asarray(as_params(expert).covariances, dtype=float)
        d = as_params(expert).dim
        for m in range(M):
            if d >= 2:
                c2 = cov[m, :2, :2]
            else:
                c2 = np.diag([cov[m, 0, 0], 0.0])
            vals, vecs = np.linalg.eigh(0.5 * (c2 + c2.T))
            vals = np.clip(vals, 0.0, None)
            angle = float(np.degrees(np.arctan2(vecs[1, -1], vecs[0, -1])))
            ell = Ellipse(
                (float(centroids[m, 0]), float(centroids[m, 1])),
                width=4.0 * float(np.sqrt(vals[-1])),
                height=4.0 * float(np.sqrt(vals[0])),
                angle=angle,
                facecolor=(*colors[m][:3], 0.25),
                edgecolor=colors[m],
                linewidth=1.2,
                gid=f"ellipse {m}",
                label="cluster Gaussians (2σ)" if m == 0 else None,
            )
            ax.add_patch(ell)
        # the ellipses' bounding boxes (2 sigma along each axis), so autoscaling sees them
        for m in range(M):
            r = 2.0 * np.sqrt(np.clip(np.diag(cov[m])[: min(d, 2)], 0.0, None))
            r = np.pad(r, (0, 2 - r.size))
            ax.update_datalim([centroids[m] - r, centroids[m] + r])
        ax.autoscale_view()
        title = (
            _TITLES["a"] + f": {M} cluster Gaussians\n(2σ position ellipses; no training record)"
        )
    ax.scatter(
        centroids[:, 0],
        centroids[:, 1],
        marker="X",
        s=55,
        c="black",
        edgecolors="white",
        linewidths=0.7,
        zorder=3,
        label="centroids",
        gid="centroids",
    )
    if M <= 60:
        for m in range(M):
            ax.annotate(
                str(m),
                centroids[m],
                xytext=(3, 3),
                textcoords="offset points",
                fontsize=6.5,
                color="0.15",
                zorder=4,
            )
    ax.set_title(title, fontsize=10.5)
    draw_obstacles(ax, _world(expert))
    _spatial_axes(ax, _unit(expert))
    ax.legend(loc="upper right", fontsize=8, markerscale=1.2, framealpha=0.85)
    return ax


# --------------------------------------------------------------------- (b)
def plot_mean_velocities(expert: ExpertLike, ax: Axes | None = None) -> Axes:
    """Fig. 2-(b): each cluster's mean velocity ``xidot_m``, an arrow at its centroid.

    Arrows share the clusters' colours of panel (a); their length is proportional
    to the speed (a key gives the scale). The goal G is marked when the model's
    metadata records it (``metadata["config"]["world"]["goal"]``).

    Parameters
    ----------
    expert:
        The expert model (an :class:`~dbnoil.expert.dbn.ExpertDBN`: its ``params``,
        ``training`` and ``metadata``; a bare :class:`~dbnoil.expert.params.ExpertParams`
        draws without the training record and the goal).
    ax:
        Axes to draw on; a new figure's when None.

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on; the arrows are the ``Quiver`` with gid ``"mean_velocity"``
        (one arrow per cluster), the goal the line with gid ``"goal"``.
    """
    ax = _new_axes(ax)
    M = as_params(expert).n_clusters
    colors = _cluster_colors(M)
    pos = _centroid_xy(expert)
    vel = _xy(as_params(expert).mean_velocities)
    speed = np.linalg.norm(vel, axis=1)
    typical = float(np.median(speed[speed > 0])) if (speed > 0).any() else 1.0
    # the median arrow spans about 70 % of the median gap between centroids, and at
    # most a third of the centroids' extent (few, distant clusters)
    extent = float(np.ptp(pos, axis=0).max()) if M > 1 else 0.0
    arrow = 0.7 * _nn_spacing(pos)
    if extent > 0:
        arrow = min(arrow, extent / 3.0)
    length_per_speed = arrow / typical
    ax.scatter(pos[:, 0], pos[:, 1], s=10, c=colors, zorder=2, linewidths=0)
    q = ax.quiver(
        pos[:, 0],
        pos[:, 1],
        vel[:, 0],
        vel[:, 1],
        color=colors,
        angles="xy",
        scale_units="xy",
        scale=1.0 / length_per_speed,
        width=0.006,
        headwidth=3.5,
        headlength=4.0,
        edgecolor="0.2",
        linewidth=0.3,
        zorder=3,
        gid="mean_velocity",
    )
    tips = pos + length_per_speed * vel
    ax.update_datalim(np.vstack([pos, tips]))
    ref = float(f"{typical:.1g}") or typical
    ax.quiverkey(
        q,
        0.88,
        0.035,
        ref,
        f"{ref:.3g} {_unit(expert)}/s",
        labelpos="N",
        coordinates="axes",
        fontproperties={"size": 8},
    )
    goal = _goal(expert)
    if goal is not None:
        ax.plot(
            goal[:, 0],
            goal[:, 1],
            marker="*",
            markersize=15,
            color="gold",
            markeredgecolor="black",
            linestyle="none",
            zorder=4,
            label="goal G" if len(goal) == 1 else f"goal regions ({len(goal)})",
            gid="goal",
        )
        ax.update_datalim(goal)
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    ax.autoscale_view()
    ax.set_title(_TITLES["b"], fontsize=10.5)
    draw_obstacles(ax, _world(expert))
    _spatial_axes(ax, _unit(expert))
    return ax


# --------------------------------------------------------------------- (c)
def _graph_edges(expert: ExpertLike, threshold: float) -> list[tuple[int, int, float]]:
    P = np.asarray(transition_matrix_no_self(expert), dtype=float)
    out = []
    for i, j in zip(*np.nonzero(P > threshold), strict=True):
        if i != j:
            out.append((int(i), int(j), float(P[i, j])))
    return out


def plot_cluster_graph(expert: ExpertLike, ax: Axes | None = None, threshold: float = 0.05) -> Axes:
    """Fig. 2-(c): the clusters' relationship, a directed graph over the centroids.

    Nodes sit at the centroid positions (numbered, coloured as in panel (a)); an
    arrow ``i -> j`` is drawn for every transition to a *different* cluster whose
    probability ``P(s_{t+1} = j | s_t = i, s_{t+1} != s_t)``
    (:func:`~dbnoil.expert.inspection.transition_matrix_no_self`) exceeds
    ``threshold``, its width proportional to the probability. Clusters that were
    never left (no transition out) get a red outline.

    Parameters
    ----------
    expert:
        The expert model (an :class:`~dbnoil.expert.dbn.ExpertDBN`: its ``params``,
        ``training`` and ``metadata``; a bare :class:`~dbnoil.expert.params.ExpertParams`
        draws without the training record and the goal).
    ax:
        Axes to draw on; a new figure's when None.
    threshold:
        Smallest probability drawn (exclusive).

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on; each edge is a ``FancyArrowPatch`` with gid
        ``"edge i->j"``, the nodes the collection with gid ``"nodes"``.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch

    ax = _new_axes(ax)
    M = as_params(expert).n_clusters
    colors = _cluster_colors(M)
    pos = _centroid_xy(expert)
    P = np.asarray(transition_matrix_no_self(expert), dtype=float)
    off = P.copy()
    np.fill_diagonal(off, 0.0)
    never_left = off.sum(axis=1) == 0
    node_size = 150.0 if M <= 40 else 90.0
    # arrows stop short of the nodes: shrink (points) ~ node radius
    shrink = float(np.sqrt(node_size) / 2.0 + 1.5)
    max_width = 3.5
    edges = _graph_edges(expert, threshold)
    for i, j, p in edges:
        arrow = FancyArrowPatch(
            posA=tuple(pos[i]),
            posB=tuple(pos[j]),
            arrowstyle="-|>",
            mutation_scale=7.0 + 6.0 * p,
            linewidth=max_width * p,
            color="0.25",
            alpha=0.85,
            connectionstyle="arc3,rad=0.18",
            shrinkA=shrink,
            shrinkB=shrink,
            zorder=2,
            gid=f"edge {i}->{j}",
        )
        ax.add_patch(arrow)
    ax.scatter(
        pos[:, 0],
        pos[:, 1],
        s=node_size,
        c=colors,
        edgecolors=np.where(never_left[:, None], [[0.85, 0.1, 0.1, 1.0]], [[0.2, 0.2, 0.2, 1.0]]),
        linewidths=np.where(never_left, 1.8, 0.6),
        zorder=3,
        gid="nodes",
    )
    fs = 6.5 if M <= 40 else 5.0
    # white numbers on dark nodes (relative luminance below one half)
    luminance = colors[:, :3] @ np.array([0.2126, 0.7152, 0.0722])
    for m in range(M):
        ax.text(
            pos[m, 0],
            pos[m, 1],
            str(m),
            ha="center",
            va="center",
            fontsize=fs,
            color="white" if luminance[m] < 0.5 else "black",
            zorder=4,
        )
    ax.update_datalim(pos)
    pad = 0.6 * _nn_spacing(pos)
    ax.update_datalim(np.vstack([pos.min(0) - pad, pos.max(0) + pad]))
    ax.autoscale_view()
    handles = [
        Line2D([], [], color="0.25", linewidth=max_width * p, label=f"p = {p:g}")
        for p in (0.25, 0.5, 1.0)
    ]
    if never_left.any():
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                linestyle="none",
                markerfacecolor="white",
                markeredgecolor=(0.85, 0.1, 0.1),
                markeredgewidth=1.8,
                label="never left",
            )
        )
    ax.legend(
        handles=handles,
        loc="upper right",
        fontsize=7.5,
        title=f"P(j | i, j≠i) > {threshold:g}",
        title_fontsize=7.5,
        framealpha=0.85,
    )
    ax.set_title(_TITLES["c"] + f": {len(edges)} transitions", fontsize=10.5)
    draw_obstacles(ax, _world(expert))
    _spatial_axes(ax, _unit(expert))
    return ax


# --------------------------------------------------------------------- (d)
def plot_transition_matrix(expert: ExpertLike, ax: Axes | None = None) -> Axes:
    """Fig. 2-(d): the transition matrix ``T_ij = P(s_{t+1} = j | s_t = i)`` as an image.

    Rows are the current cluster ``s_t``, columns the next ``s_{t+1}``; the colour
    scale is the probability on ``[0, 1]`` on a square-root scale (colorbar beside the
    Axes, labelled so), which keeps small off-diagonal probabilities visible.

    Parameters
    ----------
    expert:
        The expert model (an :class:`~dbnoil.expert.dbn.ExpertDBN`: its ``params``,
        ``training`` and ``metadata``; a bare :class:`~dbnoil.expert.params.ExpertParams`
        draws without the training record and the goal).
    ax:
        Axes to draw on; a new figure's when None.

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on; its only image holds the transition matrix.
    """
    from matplotlib.colors import PowerNorm
    from matplotlib.ticker import MaxNLocator

    ax = _new_axes(ax, figsize=(6.0, 5.0))
    T = np.asarray(as_params(expert).transition, dtype=float)
    M = T.shape[0]
    # a square-root colour scale keeps the small off-diagonal probabilities visible
    im = ax.imshow(
        T,
        cmap="magma_r",
        norm=PowerNorm(gamma=0.5, vmin=0.0, vmax=1.0),
        interpolation="nearest",
        origin="upper",
    )
    cbar = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
    cbar.set_ticks([0.0, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0])
    # plain Unicode, no mathtext: mathtext looks up STIX fonts a machine may lack
    cbar.set_label("P(s\u209c\u208a\u2081 = j | s\u209c = i) (square-root scale)")
    ax.set_xlabel("s\u209c\u208a\u2081 = j (next cluster)")
    ax.set_ylabel("s\u209c = i (current cluster)")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(nbins=min(M, 10), integer=True))
    ax.set_title(_TITLES["d"], fontsize=10.5)
    return ax


# --------------------------------------------------------------------- figure
def _save_atomic(fig: Figure, path: str | os.PathLike[str], dpi: float) -> Path:
    """Save ``fig`` to ``path`` (format from its suffix, PNG when none) via a temp file."""

    target = Path(path)
    fmt = target.suffix.lstrip(".").lower() or "png"
    with atomic_path(target) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    return target


def plot_fig2(
    expert: ExpertLike, path: str | os.PathLike[str] | None = None, *, dpi: float = 150
) -> Figure:
    """The paper's Fig. 2, "Learning E̊": the four panels on a 2x2 figure.

    (a) clustering of GEs, (b) mean velocity of each cluster, (c) clusters'
    relationship, (d) the TM (see the panel functions of this module).

    Parameters
    ----------
    expert:
        The expert model (an :class:`~dbnoil.expert.dbn.ExpertDBN`: its ``params``,
        ``training`` and ``metadata``; a bare :class:`~dbnoil.expert.params.ExpertParams`
        draws without the training record and the goal).
    path:
        Where to save the figure (format from the suffix, PNG when there is
        none; parent folders created). Written through a temporary file renamed
        into place, so a failure never leaves a partial image.
    dpi:
        Resolution when saving.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (pyplot-free: show it in a notebook by leaving it as the cell's
        value, or save it with ``fig.savefig``).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13.0, 12.0), layout="constrained")
    axes = fig.subplots(2, 2)
    plot_clusters(expert, axes[0, 0])
    plot_mean_velocities(expert, axes[0, 1])
    plot_cluster_graph(expert, axes[1, 0])
    plot_transition_matrix(expert, axes[1, 1])
    # the three spatial panels show the same region, so that they can be compared
    spatial = (axes[0, 0], axes[0, 1], axes[1, 0])
    xs = np.array([a.get_xlim() for a in spatial])
    ys = np.array([a.get_ylim() for a in spatial])
    cx, cy = 0.5 * (xs.min() + xs.max()), 0.5 * (ys.min() + ys.max())
    half = 0.5 * max(xs.max() - xs.min(), ys.max() - ys.min())
    view = [[cx - half, cx + half], [cy - half, cy + half]]
    world = _world(expert)
    if world is not None:  # the square, clipped to the world's arena (a box per axis)
        for i, (c, h) in enumerate(zip(world.arena_center[:2], world.half_sizes[:2], strict=False)):
            lo, hi = max(view[i][0], c - h), min(view[i][1], c + h)
            if lo < hi:
                view[i] = [lo, hi]
    for a in spatial:
        a.set_aspect("equal", adjustable="box")
        a.set_xlim(*view[0])
        a.set_ylim(*view[1])
    training = getattr(expert, "training", None)
    source = (
        f"fitted on {training.lengths.size} demonstrations"
        if training is not None
        else "built by hand (no training record)"
    )
    fig.suptitle(
        f"Fig. 2 — Learning E\u030a: {as_params(expert).n_clusters} clusters, "
        f"dt = {as_params(expert).dt:g} s, {source}",
        fontsize=13,
    )
    if path is not None:
        _save_atomic(fig, path, dpi)
    return fig


def save_fig2_panels(
    expert: ExpertLike, out_dir: str | os.PathLike[str], *, dpi: float = 150
) -> list[Path]:
    """Write the four panels of Fig. 2 as separate PNGs in ``out_dir`` (created if needed).

    Parameters
    ----------
    expert:
        The expert model (an :class:`~dbnoil.expert.dbn.ExpertDBN`: its ``params``,
        ``training`` and ``metadata``; a bare :class:`~dbnoil.expert.params.ExpertParams`
        draws without the training record and the goal).
    out_dir:
        Destination folder.
    dpi:
        Resolution.

    Returns
    -------
    list of pathlib.Path
        The files, in panel order: ``fig2a_clusters.png``, ``fig2b_mean_velocity.png``,
        ``fig2c_cluster_graph.png``, ``fig2d_transition_matrix.png``.
    """
    out = Path(out_dir)
    funcs: tuple[Any, ...] = (
        plot_clusters,
        plot_mean_velocities,
        plot_cluster_graph,
        plot_transition_matrix,
    )
    written = []
    for name, func in zip(FIG2_PANEL_FILES, funcs, strict=True):
        ax = func(expert)
        written.append(_save_atomic(ax.figure, out / name, dpi))
    return written
