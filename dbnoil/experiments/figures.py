"""The figures of a reproduction (Figs. 3 to 8 of the paper), drawn from its CSV tables.

Every figure is drawn from the numbers in ``OUT/tables`` (and, for the Q*
clusters, from the saved learners of seed 0), so a figure shows exactly what the
CSVs hold. matplotlib is imported here only.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.atomic import atomic_path
from dbnoil.experiments.runs import OUTCOMES, PAPER, Profile, read_csv, write_table
from dbnoil.expert.plotting import draw_obstacles
from dbnoil.learner.oil import OILLearner
from dbnoil.world.actions import ACTION_NAMES

__all__ = ["FIGURES", "draw_all"]

FIGURES = {
    "fig3": "fig3_methods.png",
    "fig4": "fig4_quarters.png",
    "fig5": "fig5_costs.png",
    "fig6": "fig6_outcomes.png",
    "fig7": "fig7_qstar_global.png",
    "fig8": "fig8_qstar_policies.png",
    "table1": "table1_rho.png",
    "sample": "sample_efficiency.png",
}
_COLORS = {
    "OIL": "#1f77b4",
    "Q-learning": "#d62728",
    "IRL": "#2ca02c",
    "SL": "#ff7f0e",
    "BC-kNN": "#9467bd",
    "BC-MLP": "#8c564b",
    "Step-cost": "#7f7f7f",
    "Shaping": "#bcbd22",
}
_OUTCOME_COLORS = {"success": "#2ca02c", "lost": "#7f7f7f", "outside": "#d62728"}


def _figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _save(fig: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)


def _col(rows: list[dict[str, str]], name: str) -> np.ndarray:
    return np.array([float(r[name]) if r[name] not in ("", "nan") else math.nan for r in rows])


def _band(
    ax: Any, x: np.ndarray, rows: list[dict[str, str]], name: str, label: str, color: str
) -> None:
    m, lo, hi = _col(rows, name), _col(rows, f"{name}_lo"), _col(rows, f"{name}_hi")
    ax.plot(x, m, color=color, label=label, lw=1.6)
    ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)


def fig3(out: Path) -> None:
    rows = [r for r in read_csv(out / "tables" / "fig3_curves.csv") if r["scenario"] == "paper"]
    fig = _figure(11, 4)
    axa, axb = fig.subplots(1, 2)
    for method in dict.fromkeys(r["method"] for r in rows):
        rs = [r for r in rows if r["method"] == method]
        x = _col(rs, "episode")
        c = _COLORS.get(method, "k")
        _band(axa, x, rs, "actions", method, c)
        _band(axb, x, rs, "success", method, c)
    axa.set(
        xlabel="training episode",
        ylabel="actions per episode",
        title="(a) Number of actions taken by L",
    )
    axb.set(
        xlabel="training episode",
        ylabel="success rate",
        ylim=(-0.02, 1.02),
        title="(b) Success rate to reach G",
    )
    for ax in (axa, axb):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        "Fig. 3 - learner performance, the paper's world (mean and 95% interval over seeds)"
    )
    _save(fig, out / "figures" / FIGURES["fig3"])


def fig4(out: Path) -> None:
    rows = read_csv(out / "tables" / "fig4_quarters.csv")
    fig = _figure(7, 4)
    ax = fig.subplots()
    q = _col(rows, "quarter")
    width = 0.26
    series = (
        ("exploration_rate", "exploration rate (epsilon)"),
        ("learning_rate", "learning rate (success rate)"),
        ("imitation_cost", "imitation cost (R_hat)"),
    )
    for i, (name, label) in enumerate(series):
        m, lo, hi = _col(rows, name), _col(rows, f"{name}_lo"), _col(rows, f"{name}_hi")
        ax.bar(q + (i - 1) * width, m, width, yerr=[m - lo, hi - m], label=label, capsize=3)
    ax.set(
        xlabel="training quarter",
        ylabel="probability",
        ylim=(0, 1.05),
        xticks=q,
        title="Fig. 4 - exploration, learning rate and imitation cost per quarter (OIL, R_hat)",
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    _save(fig, out / "figures" / FIGURES["fig4"])


def fig5(out: Path) -> None:
    rows = read_csv(out / "tables" / "fig5_costs.csv")
    gap = [
        r
        for r in read_csv(out / "tables" / "gap.csv")
        if r["learner"] == "OIL" and r["policy"] == "R_hat" and r["state_cost"] == "clg_prediction"
    ]
    fig = _figure(7, 4)
    ax = fig.subplots()
    x = _col(rows, "episode")
    for name, label, c in (
        ("p_dot", "P_dot (action-based, eq. (4))", "#9467bd"),
        ("p_ddot", "P_ddot (state-based, eq. (6))", "#8c564b"),
        ("r_hat", "R_hat (global, eq. (7))", "#1f77b4"),
    ):
        _band(ax, x, rows, name, label, c)
    ax.axhline(
        PAPER["r_hat_after_3k"], color="k", ls=":", lw=1, label="paper: R_hat after 3k = 0.039"
    )
    if gap:
        # what the gap is made of: references along the test starts (horizontal lines)
        for name, label, c, ls in (
            ("r_hat", "learner's R_hat, greedy test (Q*)", "#1f77b4", "-."),
            ("best_cost", "best of the 8 actions along the learner's path", "#2ca02c", "--"),
            ("teacher_r_hat", "teacher's own R_hat, noise-free", "#d62728", "--"),
            ("teacher_r_hat_noisy", "teacher's own R_hat, with its noise", "#ff7f0e", ":"),
        ):
            v = gap[0].get(name, "")
            if v not in ("", "nan"):
                ax.axhline(float(v), color=c, ls=ls, lw=1.2, label=label)
    ax.set(
        xlabel="training episode",
        ylabel="imitation cost",
        ylim=(0, 1),
        title="Fig. 5 - imitation loss of the OIL learner (global policy)",
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, out / "figures" / FIGURES["fig5"])


def fig6(out: Path) -> None:
    rows = read_csv(out / "tables" / "methods.csv")
    fig = _figure(max(11, 0.7 * len(rows)), 4.5)
    axes = fig.subplots(1, 2)
    methods = [f"{r['method']}\n{r['scenario']}" for r in rows]
    for ax, stage, title in (
        (axes[0], "train", "(a) Training results"),
        (axes[1], "test_qstar", "(b) Testing results (Q*, epsilon = 0)"),
    ):
        bottom = np.zeros(len(rows))
        for o in OUTCOMES:
            v = _col(rows, f"{stage}_{o}")
            ax.bar(methods, v, bottom=bottom, color=_OUTCOME_COLORS[o], label=o)
            bottom += v
        ax.set(ylabel="fraction of episodes", ylim=(0, 1.05), title=title)
        ax.legend(fontsize=8, loc="lower right")
    for ax in axes:
        ax.tick_params(axis="x", labelsize=6, rotation=90)
    fig.suptitle("Fig. 6 - outcomes per method and scenario (means over seeds)")
    _save(fig, out / "figures" / FIGURES["fig6"])


def _qstar_panel(ax: Any, learner: Any, title: str) -> None:
    qs = learner.qstar
    pos, _, ep = learner.pairs()
    pos = pos[ep >= qs.first_episode]
    rng = np.random.default_rng(0)
    idx = rng.choice(len(pos), size=min(4000, len(pos)), replace=False)
    ax.scatter(
        pos[idx, 0],
        pos[idx, 1],
        s=2,
        c=qs.labels[idx] % 20,
        cmap="tab20",
        alpha=0.35,
        label="learner positions",
    )
    ax.quiver(
        qs.centers[:, 0],
        qs.centers[:, 1],
        qs.mean_actions[:, 0],
        qs.mean_actions[:, 1],
        color="k",
        angles="xy",
        scale_units="xy",
        scale=0.5,
        width=0.004,
        label="learner actions",
    )
    g = learner.config.world.goal
    ax.plot(*g, marker="*", ms=16, color="gold", mec="k", label="fixed goal")
    world = learner.config.world
    draw_obstacles(ax, world)
    (cx, cy), (Lx, Ly) = world.arena_center[:2], world.half_sizes[:2]
    ax.set(
        xlim=(cx - Lx, cx + Lx), ylim=(cy - Ly, cy + Ly), aspect="equal", title=title,
        xlabel="x", ylabel="y",
    )
    ax.legend(fontsize=7, loc="upper right")


def _qstar_tables(out: Path, learner: Any, policy: str, scenario: str = "paper") -> None:
    """The numbers behind Figs. 7 and 8: Q* clusters, and the learner's and expert's TMs."""
    qs = learner.qstar
    rows = [
        [scenario, k, *qs.centers[k], *qs.mean_actions[k], int(qs.counts[k]), *qs.values[k]]
        for k in range(qs.n_clusters)
    ]
    write_table(
        out / "tables" / f"qstar_{policy}.csv",
        [
            "scenario",
            "cluster",
            "x",
            "y",
            "action_x",
            "action_y",
            "pairs",
            *(f"P_{a}" for a in ACTION_NAMES),
        ],
        rows,
    )
    for name, tm in (
        (f"tm_learner_{policy}.csv", qs.transition_matrix),
        ("tm_expert.csv", learner.expert.transition_matrix),
    ):
        write_table(
            out / "tables" / name,
            ["scenario", "from", *(str(j) for j in range(tm.shape[1]))],
            [[scenario, i, *map(float, tm[i])] for i in range(tm.shape[0])],
        )


def fig7(out: Path, profile: Profile) -> None:
    key = f"OIL-global_rho{profile.main_rho:g}_seed0".replace(".", "p")
    path = out / "runs" / f"{key}.learner.npz"
    if not path.exists():
        return
    learner = OILLearner.load(path)
    _qstar_tables(out, learner, "global")
    fig = _figure(15, 4.8)
    a, b, c = fig.subplots(1, 3)
    _qstar_panel(a, learner, f"(a) Q* clusters ({learner.qstar.n_clusters}) from R_hat")
    im = b.imshow(np.sqrt(learner.qstar.transition_matrix), cmap="magma_r", vmin=0, vmax=1)
    b.set(title="(b) learner's TM (sqrt scale)", xlabel="S^_t+1", ylabel="S^_t")
    c.imshow(np.sqrt(learner.expert.transition_matrix), cmap="magma_r", vmin=0, vmax=1)
    c.set(
        title=f"expert's TM, Fig. 2(d) ({learner.expert.n_clusters} clusters)",
        xlabel="s_t+1",
        ylabel="s_t",
    )
    fig.colorbar(im, ax=[b, c], shrink=0.8, label="sqrt P")
    fig.suptitle("Fig. 7 - discrete state-action representation of the global policy (seed 0)")
    _save(fig, out / "figures" / FIGURES["fig7"])


def fig8(out: Path, profile: Profile) -> None:
    fig = _figure(10, 4.8)
    axes = fig.subplots(1, 2)
    drawn = False
    for ax, policy, label in (
        (axes[0], "action", "(a) action-based policy P_dot"),
        (axes[1], "state", "(b) state-based policy P_ddot"),
    ):
        key = f"OIL-{policy}_rho{profile.main_rho:g}_seed0".replace(".", "p")
        path = out / "runs" / f"{key}.learner.npz"
        if path.exists():
            learner = OILLearner.load(path)
            _qstar_tables(out, learner, policy)
            _qstar_panel(ax, learner, label)
            drawn = True
    if drawn:
        fig.suptitle("Fig. 8 - Q* clusters of the single-cost policies (seed 0)")
        _save(fig, out / "figures" / FIGURES["fig8"])


def table1_figure(out: Path) -> None:
    rows = read_csv(out / "tables" / "table1.csv")
    fig = _figure(11, 4)
    a, b = fig.subplots(1, 2)
    rho = _col(rows, "rho")
    for ax, name, paper, ylabel in (
        (a, "train_success", "paper_success", "training success (%)"),
        (b, "time_s", "paper_time_s", "training time (s)"),
    ):
        m, lo, hi = _col(rows, name), _col(rows, f"{name}_lo"), _col(rows, f"{name}_hi")
        ax.errorbar(rho, m, yerr=[m - lo, hi - m], marker="o", capsize=3, label="dbnoil")
        ax.plot(rho, _col(rows, paper), "s--", color="gray", label="paper")
        ax.set(xlabel="rho", ylabel=ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    a.set_title("Table I - success against rho")
    b.set_title("Table I - training time against rho")
    b.set_yscale("log")
    # plain tick labels: a log axis's default ones are mathtext ($10^{2}$), which looks
    # STIX fonts up that a machine may lack
    from matplotlib.ticker import FuncFormatter, NullFormatter

    b.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    b.yaxis.set_minor_formatter(NullFormatter())
    _save(fig, out / "figures" / FIGURES["table1"])


def sample_efficiency(out: Path) -> None:
    """Test success and STED of each method's own policy against training episodes, one
    column per scenario (behaviour cloning, which does not train in the world, as a line)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    path = out / "tables" / "sample_efficiency.csv"
    if not path.exists():
        return
    rows = read_csv(path)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    if not scenarios:
        return
    fig = _figure(3.2 * len(scenarios), 5.5)
    axes = fig.subplots(2, len(scenarios), squeeze=False)
    for j, sc in enumerate(scenarios):
        mine = [r for r in rows if r["scenario"] == sc]
        for method in dict.fromkeys(r["method"] for r in mine):
            rs = [r for r in mine if r["method"] == method]
            c = _COLORS.get(method, "k")
            for i, name in enumerate(("test_success", "test_sted")):
                ax = axes[i, j]
                if len(rs) == 1 and rs[0]["episodes"] == "0":  # behaviour cloning
                    ax.axhline(_col(rs, name)[0], color=c, ls="--", lw=1.2, label=method)
                else:
                    _band(ax, _col(rs, "episodes"), rs, name, method, c)
                ax.set_xscale("log")
                # plain tick labels: the log axis's default 10^k labels are mathtext, which
                # looks up STIX fonts a machine may not have
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
                ax.xaxis.set_minor_formatter(NullFormatter())
                ax.grid(alpha=0.3)
        axes[0, j].set(title=sc, ylim=(-0.02, 1.02), ylabel="test success (own policy)")
        axes[1, j].set(xlabel="training episodes", ylabel="STED to the teacher")
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("Sample efficiency - each method's own greedy policy after n training episodes")
    _save(fig, out / "figures" / FIGURES["sample"])


def draw_all(out: Path, profile: Profile, *, n_jobs: int = 1) -> list[Path]:
    """Draw every figure into ``out/figures``; returns the paths written.

    ``n_jobs > 1`` draws them in that many worker processes (each figure reads only the
    tables and saved learners, and writes only its own file), the slowest first."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    jobs: list[tuple[Any, tuple[Any, ...]]] = [
        (sample_efficiency, (out,)),
        (fig6, (out,)),
        (fig3, (out,)),
        (fig7, (out, profile)),
        (fig8, (out, profile)),
        (fig5, (out,)),
        (fig4, (out,)),
        (table1_figure, (out,)),
    ]
    if n_jobs > 1:
        from joblib import Parallel, delayed

        Parallel(n_jobs=min(n_jobs, len(jobs)))(delayed(f)(*a) for f, a in jobs)
    else:
        for f, a in jobs:
            f(*a)
    return sorted((out / "figures").glob("*.png"))
