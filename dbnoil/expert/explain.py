r"""Abnormal situations explained: where the expert is surprised, by what, and how it could
have been avoided.

The paper's future work wants an expert that can "explain abnormal situations and how they
can be avoided in the future". :func:`explain` (``expert.explain(z)``) reads a trajectory
(raw observations ``Z``, filtered by the expert's Null Force Filter, or generalized states
``X~``) and returns the **events**: the runs of steps where an abnormality score crosses a
threshold calibrated on held-out normal demonstrations (:func:`calibrate`, a stated
false-alarm rate per step, 1% by default). For each event, at its first step ``t``:

* **where**: the step and the (filtered) position;
* **the transition**: the cluster the expert believed at ``t - 1`` (``argmax P(S_{t-1} |
  X~_{1:t-1})``), the one it expected next (``argmax_j T[s_{t-1}, j]``, with its
  probability) and the one whose Gaussian best explains the observed generalized state
  (``argmax P(S | X~_t)``, the cluster prior and the cluster Gaussians), with its
  transition probability (0 for a transition the demonstrations never made);
* **what surprised**: the Mahalanobis distances of the observed position and velocity
  blocks from the one-step prediction ``P(X~_t | X~_{t-1}, S_{t-1})`` (``g_s`` and ``g_a``
  of the CLG mixed over the cluster belief); the larger names the block;
* **how it could have been avoided**: the action of the learner's set (the ``3^d - 1``
  directions times ``Psi``, the activated cluster's mean speed, Section II-B.2) with the
  least imitation cost ``R_hat`` (eqs. (4), (6), (7), :mod:`dbnoil.expert.imitation`) from
  ``X~_{t-1}``, its cost beside the cost of the motion actually taken
  (``v_t = (x_t - x_{t-1}) / dt``, reaching ``x_t``).

Scores (``signal=``), one per step, larger is more abnormal:

``"log_density"`` (the default)
    ``-log p(X~_t | X~_{1:t-1})``, the DBN's own one-step predictive density: the switching
    view of :mod:`dbnoil.expert.sequence` (the CLG dynamics), filtered from the cluster prior.
``"mjpf"``
    The Markov Jump Particle Filter's scale-free innovation on the raw observations,
    ``sum_i w_i sqrt(nu_i^T S_i^{-1} nu_i)`` (:mod:`dbnoil.expert.mjpf`; seeded).
``"hmm"``
    ``-log p(X~_t | X~_{1:t-1})`` under the HMM view (the cluster Gaussians, no dynamics):
    the plain HMM log-likelihood drop, a baseline.

The first step of a trajectory has no prediction and is never scored (its score is NaN).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil._core.atomic import atomic_path
from dbnoil._core.seeding import SeedLike
from dbnoil._core.validation import finite_number, real_array
from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert import sequence
from dbnoil.expert.imitation import imitation_costs
from dbnoil.expert.inference import (
    cluster_posterior,
    nearest_cluster,
    predict_generalized_state,
)
from dbnoil.expert.mjpf import markov_jump_particle_filter
from dbnoil.expert.online import _null_force_filter, fitted_config
from dbnoil.expert.params import ExpertLike, ExpertParams, as_params
from dbnoil.world.actions import unit_directions

__all__ = [
    "SIGNALS",
    "Calibration",
    "Event",
    "Explanation",
    "Signal",
    "abnormality_scores",
    "calibrate",
    "explain",
    "plot_explanation",
]

Signal = Literal["log_density", "mjpf", "hmm"]
#: The abnormality scores (see the module docstring).
SIGNALS: tuple[str, ...] = ("log_density", "mjpf", "hmm")

_COMPASS = {
    (1, 0): "E", (1, 1): "NE", (0, 1): "N", (-1, 1): "NW",
    (-1, 0): "W", (-1, -1): "SW", (0, -1): "S", (1, -1): "SE",
}  # fmt: skip


class Calibration(NamedTuple):
    """A threshold on an abnormality score, calibrated on normal demonstrations.

    Attributes
    ----------
    signal:
        The score (:data:`SIGNALS`).
    threshold:
        The ``1 - false_alarm`` quantile of the scores of the calibration steps: a normal
        step crosses it with probability ``false_alarm``.
    false_alarm:
        The false-alarm rate per step it was calibrated for.
    n_steps, n_trajectories:
        What it was calibrated on.
    seed, n_particles:
        The MJPF's seed and particles (``signal="mjpf"``).
    """

    signal: str
    threshold: float
    false_alarm: float
    n_steps: int
    n_trajectories: int
    seed: int | None = 0
    n_particles: int = 100


class Event(NamedTuple):
    """One abnormal situation (see the module docstring for each field's meaning).

    Attributes
    ----------
    step:
        The first step ``t`` of the run above the threshold.
    end:
        Its last step.
    peak_step, score:
        The step of the run's largest score, and that score.
    position:
        ``(d,)`` the filtered position at ``step``.
    previous_cluster:
        The cluster believed at ``step - 1``.
    expected_cluster, expected_probability:
        ``argmax_j T[previous, j]`` and ``T[previous, expected]``.
    observed_cluster, observed_probability:
        ``argmax_m P(S = m | X~_step)`` (the cluster whose Gaussian best explains the
        observed generalized state) and ``T[previous, observed]``.
    surprised:
        ``"position"`` or ``"velocity"``: the block farther from the one-step prediction.
    position_distance, velocity_distance:
        The Mahalanobis distances of both blocks from it.
    taken_action, taken_cost:
        ``(d,)`` the velocity actually taken into ``step`` and its imitation cost ``R_hat``.
    best_action, best_action_name, best_cost:
        ``(d,)`` the learner's action with the least ``R_hat`` from ``step - 1``, its
        compass name in the plane (else its index), and that cost.
    """

    step: int
    end: int
    peak_step: int
    score: float
    position: np.ndarray
    previous_cluster: int
    expected_cluster: int
    expected_probability: float
    observed_cluster: int
    observed_probability: float
    surprised: str
    position_distance: float
    velocity_distance: float
    taken_action: np.ndarray
    taken_cost: float
    best_action: np.ndarray
    best_action_name: str
    best_cost: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        out: dict[str, Any] = {}
        for key, value in self._asdict().items():
            if isinstance(value, np.ndarray):
                out[key] = [float(v) for v in value]
            elif isinstance(value, (float, np.floating)):
                out[key] = float(value)
            elif isinstance(value, (int, np.integer)):
                out[key] = int(value)
            else:
                out[key] = value
        return out


class Explanation(NamedTuple):
    """What :func:`explain` found in one trajectory.

    Attributes
    ----------
    events:
        The :class:`Event` list, in time order.
    scores:
        ``(T,)`` the abnormality score of every step (NaN at step 0).
    positions:
        ``(T, d)`` the filtered positions.
    calibration:
        The :class:`Calibration` used.
    """

    events: list[Event]
    scores: np.ndarray
    positions: np.ndarray
    calibration: Calibration

    def table(self) -> str:
        """The events as a plain-text table (what ``dbnoil explain`` prints)."""
        c = self.calibration
        head = (
            f"{len(self.events)} abnormal event(s) in {len(self.scores)} steps "
            f"(signal {c.signal}, threshold {c.threshold:.3g} for a {100 * c.false_alarm:g}% "
            f"false-alarm rate per step, calibrated on {c.n_trajectories} demonstrations)"
        )
        if not self.events:
            return head
        cols = (
            f"{'step':>5} {'position':>15} {'score':>8} {'transition (expected -> observed)':>36} "
            f"{'surprised':>17} {'avoid by':>9} {'cost':>13}"
        )
        lines = [head, "", cols]
        for e in self.events:
            pos = ",".join(f"{v:.1f}" for v in e.position)
            trans = (
                f"{e.previous_cluster}->{e.expected_cluster} ({e.expected_probability:.2f}) "
                f"saw {e.observed_cluster} ({e.observed_probability:.2f})"
            )
            dist = e.position_distance if e.surprised == "position" else e.velocity_distance
            surprised = f"{e.surprised} {dist:.1f}"
            cost = f"{e.best_cost:.2f} vs {e.taken_cost:.2f}"
            lines.append(
                f"{e.step:>5} {pos:>15} {e.score:>8.2f} {trans:>36} {surprised:>17} "
                f"{e.best_action_name:>9} {cost:>13}"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the calibration, the events and the scores (NaN as null)."""
        cal = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in self.calibration._asdict().items()
        }
        return {
            "calibration": cal,
            "events": [e.to_dict() for e in self.events],
            "scores": [None if not math.isfinite(s) else float(s) for s in self.scores],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), allow_nan=False)


# ------------------------------------------------------------------ inputs
def _trajectories(expert: ExpertLike, data: Any) -> tuple[list[np.ndarray], list[np.ndarray | None]]:
    """Generalized states (and the observations they came from, or None) per trajectory:
    ``data`` is Demonstrations, one ``(T, d)`` observation array or ``(T, 2d)`` generalized
    states, or a list of such arrays."""
    p = as_params(expert)
    d, D = p.dim, 2 * p.dim
    if isinstance(data, Demonstrations):
        items: list[Any] = list(data.positions)
    elif isinstance(data, np.ndarray) and data.ndim == 2:
        items = [data]
    elif isinstance(data, Sequence) and not isinstance(data, (str, bytes)):
        items = list(data)
    else:
        raise DataFormatError(
            f"explain needs Demonstrations, a (T, {d}) observation array, (T, {D}) generalized "
            f"states or a list of them, got {type(data).__name__}"
        )
    if not items:
        raise DataFormatError("no trajectory to explain")
    cfg = fitted_config(getattr(expert, "metadata", None))
    nff = _null_force_filter(cfg.filter, d, float(p.dt))
    gs_out: list[np.ndarray] = []
    z_out: list[np.ndarray | None] = []
    for i, item in enumerate(items):
        arr = real_array(item, f"trajectory {i}")
        if arr.ndim != 2 or arr.shape[1] not in (d, D) or arr.shape[0] < 3:
            raise DataFormatError(
                f"trajectory {i} must be (T, {d}) observations or (T, {D}) generalized states "
                f"with T >= 3, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise DataFormatError(f"trajectory {i} has NaN or infinite values")
        if arr.shape[1] == d:
            gs_out.append(nff.filter(arr).generalized_states)
            z_out.append(arr)
        else:
            gs_out.append(arr)
            z_out.append(None)
    return gs_out, z_out


def _check_signal(signal: Any) -> str:
    if not isinstance(signal, str) or signal not in SIGNALS:
        raise ConfigError(f"signal must be one of {', '.join(map(repr, SIGNALS))}, got {signal!r}")
    return signal


# ------------------------------------------------------------------ scores
def abnormality_scores(
    expert: ExpertLike,
    data: Any,
    *,
    signal: Signal = "log_density",
    seed: SeedLike = 0,
    n_particles: int = 100,
) -> list[np.ndarray]:
    """The per-step abnormality score of every trajectory of ``data`` (``(T,)`` each, NaN at
    step 0; see the module docstring for the signals).

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=0), seed=0)
    >>> demos = dbnoil.simulate_demonstrations(2, seed=5)
    >>> [s.shape == (len(z),) for s, z in zip(abnormality_scores(expert, demos), demos.positions)]
    [True, True]
    """
    signal = _check_signal(signal)
    gs, zs = _trajectories(expert, data)
    return _scores(as_params(expert), gs, zs, signal, seed, n_particles)


def _scores(
    p: ExpertParams,
    gs: list[np.ndarray],
    zs: list[np.ndarray | None],
    signal: str,
    seed: SeedLike,
    n_particles: int,
) -> list[np.ndarray]:
    if signal == "mjpf":
        if any(z is None for z in zs):
            raise DataFormatError("signal='mjpf' reads raw observations (T, d), not generalized states")
        res = markov_jump_particle_filter(
            p, list(zs), n_particles=n_particles, seed=seed, initial="prior"
        )
        out = [np.array(r.innovation_mahalanobis, dtype=float) for r in res]
    else:
        view = "switching" if signal == "log_density" else "hmm"
        filt = sequence.filter_clusters(p, list(gs), initial="prior", view=view)
        out = [-np.array(f.step_log_likelihood, dtype=float) for f in filt]
    for s in out:
        s[0] = np.nan
    return out


def calibrate(
    expert: ExpertLike,
    demos: Any,
    *,
    false_alarm: float = 0.01,
    signal: Signal = "log_density",
    seed: int | None = 0,
    n_particles: int = 100,
) -> Calibration:
    """The threshold of ``signal`` that normal demonstrations cross at ``false_alarm`` of
    their steps: its ``1 - false_alarm`` quantile over every scored step of ``demos``
    (held-out demonstrations of the teacher, not the training ones).

    Raises
    ------
    ConfigError
        ``false_alarm`` outside ``(0, 1)``, or an unknown ``signal``.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(30, seed=0), seed=0)
    >>> cal = calibrate(expert, dbnoil.simulate_demonstrations(20, seed=1), false_alarm=0.05)
    >>> cal.signal, cal.false_alarm, cal.n_trajectories
    ('log_density', 0.05, 20)
    """
    signal = _check_signal(signal)
    alpha = finite_number("false_alarm", false_alarm, positive=True)
    if not alpha < 1:
        raise ConfigError(f"false_alarm must lie in (0, 1), got {false_alarm!r}")
    gs, zs = _trajectories(expert, demos)
    scores = np.concatenate([s[1:] for s in _scores(as_params(expert), gs, zs, signal, seed, n_particles)])
    threshold = float(np.quantile(scores, 1.0 - alpha, method="higher"))
    return Calibration(signal, threshold, alpha, int(scores.size), len(gs), seed, int(n_particles))


# ------------------------------------------------------------------ explanations
def _action_names(d: int) -> list[str]:
    dirs = unit_directions(d)
    if d != 2:
        return [str(i) for i in range(len(dirs))]
    return [_COMPASS.get((int(np.sign(round(x, 6))), int(np.sign(round(y, 6)))), "?") for x, y in dirs]


def _describe(
    p: ExpertParams,
    gs: np.ndarray,
    posteriors: np.ndarray,
    t: int,
    end: int,
    scores: np.ndarray,
    config: Config,
) -> Event:
    d = p.dim
    lc = config.learner
    prev = int(np.argmax(posteriors[t - 1]))
    T = np.asarray(p.transition)
    expected = int(np.argmax(T[prev]))
    observed = int(np.argmax(cluster_posterior(p.means, p.covariances, p.cluster_prior, gs[t])))
    pred = predict_generalized_state(p.A, p.offsets, p.noise, p.transition, gs[t - 1], posteriors[t - 1], 1)
    pos_d = float(pred.state_block().mahalanobis(gs[t, :d]))
    vel_d = float(pred.action_block().mahalanobis(gs[t, d:]))
    # the learner's actions from X~_{t-1}: the directions times Psi of the activated cluster
    activated_on = gs[t - 1, :d] if lc.activation == "position" else gs[t - 1]
    m = int(nearest_cluster(p.means, activated_on))
    psi = float(np.linalg.norm(np.asarray(p.means)[m, d:]))
    actions = psi * unit_directions(d)
    reached = gs[t - 1, :d] + p.dt * actions
    taken = (gs[t, :d] - gs[t - 1, :d]) / p.dt
    kw = dict(activation=lc.activation, kind=lc.abnormality, scale=lc.cost_scale, reading=lc.state_cost)
    cand = imitation_costs(p, np.tile(gs[t - 1], (len(actions), 1)), actions, reached, **kw)
    mine = imitation_costs(p, gs[t - 1][None], taken[None], gs[t, :d][None], **kw)
    best = int(np.argmin(cand.r_hat))
    run = scores[t : end + 1]
    peak = t + int(np.nanargmax(run))
    return Event(
        step=int(t),
        end=int(end),
        peak_step=int(peak),
        score=float(scores[peak]),
        position=np.array(gs[t, :d]),
        previous_cluster=prev,
        expected_cluster=expected,
        expected_probability=float(T[prev, expected]),
        observed_cluster=observed,
        observed_probability=float(T[prev, observed]),
        surprised="position" if pos_d >= vel_d else "velocity",
        position_distance=pos_d,
        velocity_distance=vel_d,
        taken_action=taken,
        taken_cost=float(mine.r_hat[0]),
        best_action=actions[best],
        best_action_name=_action_names(d)[best],
        best_cost=float(cand.r_hat[best]),
    )


def explain(
    expert: ExpertLike,
    data: Any,
    *,
    calibration: Calibration | None = None,
    held_out: Any = None,
    threshold: float | None = None,
    false_alarm: float = 0.01,
    signal: Signal = "log_density",
    config: Config | None = None,
    seed: int | None = 0,
    n_particles: int = 100,
) -> Explanation | list[Explanation]:
    """The abnormal situations of a trajectory (or of each of several), explained (see the
    module docstring); ``expert.explain(...)`` on a model.

    Parameters
    ----------
    expert:
        The expert model (an :class:`~dbnoil.expert.dbn.ExpertDBN`).
    data:
        One trajectory: ``(T, d)`` raw observations or ``(T, 2d)`` generalized states (one
        :class:`Explanation`); or Demonstrations or a list of such arrays (a list).
    calibration, held_out, threshold:
        Where the threshold comes from, in this order: a :class:`Calibration`; held-out
        normal demonstrations to :func:`calibrate` on (with ``false_alarm``, ``signal``);
        or a number (``threshold`` on ``signal``).
    false_alarm:
        The false-alarm rate per step of the calibration (1% by default).
    signal:
        The score (:data:`SIGNALS`), when the threshold is not a :class:`Calibration`.
    config:
        The learner's cost settings for the avoiding action (``config.learner``:
        activation, abnormality, scale, reading of eq. (6)); ``Config()`` by default.
    seed, n_particles:
        The MJPF's (``signal="mjpf"``).

    Returns
    -------
    Explanation or list of Explanation

    Raises
    ------
    ConfigError
        No threshold, or a bad option.
    DataFormatError
        Bad trajectories.

    Examples
    --------
    A push of 3 units at step 6, explained with a threshold calibrated on 20 normal runs:

    >>> import dbnoil
    >>> from dbnoil.world.anomalies import anomalous_trajectory
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(40, seed=0), seed=0)
    >>> held_out = dbnoil.simulate_demonstrations(20, seed=1)
    >>> run = anomalous_trajectory([12.0, 3.0], "push", onset=6, rng=2)
    >>> found = explain(expert, run.positions, held_out=held_out)
    >>> push = max(found.events, key=lambda e: e.score)  # the most abnormal
    >>> push.step, push.surprised
    (6, 'velocity')
    >>> bool(push.best_cost < push.taken_cost)
    True
    """
    p = as_params(expert)
    if calibration is None:
        if held_out is not None:
            calibration = calibrate(
                expert, held_out, false_alarm=false_alarm, signal=signal, seed=seed,
                n_particles=n_particles,
            )
        elif threshold is not None:
            value = finite_number("threshold", threshold, signed=True)
            calibration = Calibration(_check_signal(signal), value, float("nan"), 0, 0, seed, n_particles)
        else:
            raise ConfigError(
                "explain needs a threshold: calibration=calibrate(expert, held_out_demos), "
                "held_out=demos or threshold=number"
            )
    if not isinstance(calibration, Calibration):
        raise ConfigError(f"calibration must be a Calibration, got {type(calibration).__name__}")
    cfg = Config() if config is None else config
    if not isinstance(cfg, Config):
        raise ConfigError(f"config must be a dbnoil.Config, got {type(cfg).__name__}")
    single = isinstance(data, np.ndarray) and data.ndim == 2
    gs, zs = _trajectories(expert, data)
    scores = _scores(p, gs, zs, calibration.signal, calibration.seed, calibration.n_particles)
    view = "hmm" if calibration.signal == "hmm" else "switching"
    filt = sequence.filter_clusters(p, gs, initial="prior", view=view)
    out = []
    for x, s, f in zip(gs, scores, filt, strict=True):
        above = np.nan_to_num(s, nan=-np.inf) > calibration.threshold
        events = []
        t = 1
        while t < len(s):
            if above[t]:
                end = t
                while end + 1 < len(s) and above[end + 1]:
                    end += 1
                events.append(_describe(p, x, f.posteriors, t, end, s, cfg))
                t = end + 1
            else:
                t += 1
        out.append(Explanation(events, s, np.array(x[:, : p.dim]), calibration))
    return out[0] if single else out


# ------------------------------------------------------------------ the figure
def plot_explanation(
    explanation: Explanation,
    ax: Any = None,
    *,
    expert: ExpertLike | None = None,
    path: Any = None,
    dpi: float = 150,
) -> Any:
    """The path coloured by abnormality, the events marked, their avoiding actions drawn.

    Each step of the filtered path is a segment coloured by its score relative to the
    threshold (``score / threshold`` clipped to ``[0, 2]``, ``1`` = the threshold); every
    event is a red circle at its first step, labelled with the step, with an arrow for the
    action that would have avoided it (green) and one for the motion taken (red); the
    expert's cluster centroids are grey crosses when ``expert`` is given. Matplotlib is
    imported here only; pyplot is not used (nothing global changes).

    Parameters
    ----------
    explanation:
        One :class:`Explanation`.
    ax:
        Axes to draw on (a new figure's by default).
    expert:
        The expert, for its centroids.
    path:
        Where to save the figure (written atomically), or None.
    dpi:
        Resolution when saving.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on; the path is the collection with gid ``"path"``, the events the
        one with gid ``"events"``.

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(
    ...     np.array([[0.0, 0, 1, 0], [5.0, 0, 1, 0]]), np.stack([np.eye(4)] * 2),
    ...     [[0.9, 0.1], [0.0, 1.0]])
    >>> walk = np.c_[np.arange(12) * 0.5, np.zeros(12), np.ones(12), np.zeros(12)]
    >>> ax = plot_explanation(explain(model, walk, threshold=0.0), expert=model)
    >>> [c.get_gid() for c in ax.collections][:2]
    ['path', 'events']
    """
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    if ax is None:
        fig = Figure(figsize=(6.5, 5.5), layout="constrained")
        ax = fig.add_subplot()
    pos = np.asarray(explanation.positions, dtype=float)
    xy = pos[:, :2] if pos.shape[1] >= 2 else np.c_[pos[:, 0], np.zeros(len(pos))]
    thr = explanation.calibration.threshold
    scale = abs(thr) if thr != 0 else 1.0
    rel = np.nan_to_num((explanation.scores - thr) / scale + 1.0, nan=0.0)
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    lines = LineCollection(segments, cmap="viridis", linewidths=2.5, gid="path")
    lines.set_array(np.clip(rel[1:], 0.0, 2.0))
    lines.set_clim(0.0, 2.0)
    ax.add_collection(lines)
    bar = ax.figure.colorbar(lines, ax=ax)
    bar.set_label("abnormality (1 = the calibrated threshold)")
    if expert is not None:
        centers = np.asarray(as_params(expert).means)[:, : min(2, as_params(expert).dim)]
        if centers.shape[1] == 1:
            centers = np.c_[centers, np.zeros(len(centers))]
        ax.plot(centers[:, 0], centers[:, 1], "x", color="0.6", ms=5, label="cluster centroids")
    steps = [e.step for e in explanation.events]
    ev = ax.scatter(xy[steps, 0], xy[steps, 1], s=90, facecolors="none", edgecolors="red",
                    linewidths=1.8, zorder=5, label="abnormal events", gid="events")
    dt_arrow = 0.5
    for e in explanation.events:
        x0 = xy[e.step - 1]
        ax.annotate(str(e.step), xy[e.step], textcoords="offset points", xytext=(6, 6), fontsize=8)
        for vec, color in ((e.best_action, "green"), (e.taken_action, "red")):
            v = np.asarray(vec, dtype=float)[:2] * dt_arrow
            ax.annotate("", x0 + v, x0, arrowprops={"arrowstyle": "->", "color": color, "lw": 1.5})
    ax.plot([], [], "-", color="green", label="avoiding action")
    ax.plot([], [], "-", color="red", label="motion taken")
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{len(steps)} abnormal event(s), signal {explanation.calibration.signal}")
    ax.legend(fontsize=8, loc="best")
    _ = ev
    if path is not None:
        with atomic_path(path) as tmp:
            ax.figure.savefig(tmp, format="png", dpi=dpi)
    return ax
