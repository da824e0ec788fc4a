r"""The expert that keeps learning: an online update from new demonstrations.

The paper's future work: "applying the GNG on the learning model during the online phase
to update the transition matrix in real-time and improve predictive abilities at both
discrete and continuous levels". :func:`update_parts` (``ExpertDBN.update`` on a model)
continues from the current model instead of refitting it:

* **GNG-U goes on from its nodes** (:meth:`dbnoil.expert.gng.GNGU.resume`): the new
  demonstrations' generalized errors are presented ``passes`` times to the network the
  expert keeps (nodes, edges and their ages, errors, utilities, the signal count), so
  nodes move toward the new motion, new nodes are inserted where the error grows, and
  the utility criterion removes nodes the new data no longer uses. A cluster GNG-U
  removes leaves the vocabulary with its statistics; a node it inserts becomes a cluster
  as soon as a new step is nearest to it.
* **The CPDs follow from sufficient statistics** (:class:`OnlineState`), the ones the
  fit's estimates are functions of: per cluster the (weighted) member count, mean and
  centred scatter of the generalized states (the Gaussians, shrunk as the vocabulary
  shrinks them), the first-step counts (``P(S_0)``), the transition counts within
  trajectories (the transition matrix) and, per next cluster, the count, sum and second
  moment of ``e_t = X~_{t+1} - A X~_t`` (the process noise ``Q_m`` about ``B u_m``, with
  ``u_m`` the cluster's mean velocity, as :func:`~dbnoil.expert.fitting.fit_expert` sets
  it). Fitting's formulas on these statistics give the fit's parameters (to rounding).
* **Forgetting** (``forgetting = f``, none by default): every trajectory that arrives
  multiplies the statistics gathered before it by ``1 - f``, so a batch of ``n``
  trajectories weights its ``i``-th (in id order) by ``(1 - f)^(n - 1 - i)`` and the old
  statistics by ``(1 - f)^n``: one batch and the same trajectories one at a time give
  the same statistics (up to GNG-U's assignment of the steps). The half-life is
  ``log 2 / -log(1 - f)`` trajectories (6.6 for ``f = 0.1``). GNG-U forgets by its own
  ``decay`` and utility, whatever ``f``.

The update is deterministic for a seed (the order in which GNG-U sees the new steps).
An expert fitted by this dbnoil carries its GNG-U network and statistics
(``expert.online``, saved in expert files of format version 2); for an older expert they
are rebuilt from its training record (:func:`state_from_training`: each cluster's node
at its members' mean generalized error, errors and utilities as one pass of GNG-U would
accumulate them), and a model without a training record cannot be updated.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from typing import Any, NamedTuple

import numpy as np

from dbnoil._core.seeding import SeedLike
from dbnoil._core.validation import finite_number, int_at_least
from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert.filtering import FilterResult, NullForceFilter
from dbnoil.expert.gng import GNGU, GNGState
from dbnoil.expert.params import ExpertParams, TrainingRecord
from dbnoil.expert.vocabulary import (
    DataScale,
    canonical_order,
    features_of,
    scaled_config,
    transition_matrix,
)

__all__ = [
    "STATE_ARRAYS",
    "OnlineState",
    "Statistics",
    "UpdateReport",
    "fitted_config",
    "params_from_state",
    "state_arrays",
    "state_from_arrays",
    "state_from_training",
    "state_problems",
    "statistics",
    "update_parts",
    "updated_metadata",
]


class Statistics(NamedTuple):
    """The sufficient statistics of the expert's CPDs over its data (``M`` clusters,
    ``D = 2d``); counts are weighted (forgetting) and so are floats.

    Attributes
    ----------
    counts:
        ``(M,)`` the members per cluster ``n_m``.
    means:
        ``(M, D)`` their mean generalized state.
    scatter:
        ``(M, D, D)`` their centred scatter ``sum (x - mean)(x - mean)^T``.
    first:
        ``(M,)`` how many trajectories started in each cluster.
    transitions:
        ``(M, M)`` the ``s_t -> s_{t+1}`` counts within trajectories.
    step_counts:
        ``(M,)`` the one-step transitions *into* each cluster (grouped by ``s_{t+1}``).
    step_sums:
        ``(M, D)`` their sum of ``e_t = X~_{t+1} - A X~_t``.
    step_squares:
        ``(M, D, D)`` their sum of ``e_t e_t^T``.
    """

    counts: np.ndarray
    means: np.ndarray
    scatter: np.ndarray
    first: np.ndarray
    transitions: np.ndarray
    step_counts: np.ndarray
    step_sums: np.ndarray
    step_squares: np.ndarray


class OnlineState(NamedTuple):
    """What an expert keeps to go on learning: its GNG-U network and its statistics.

    Attributes
    ----------
    gng:
        The GNG-U network (:class:`~dbnoil.expert.gng.GNGState`): one node per cluster,
        ``(M, F)`` in the feature space GNG-U clusters (generalized errors by default).
    weights:
        ``(F,)`` GNG-U's feature weights.
    stats:
        The :class:`Statistics` the CPDs are computed from.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(10, seed=2), seed=2)
    >>> state = expert.online
    >>> state.gng.nodes.shape[0] == expert.n_clusters
    True
    >>> int(state.stats.counts.sum()) == int(expert.training.lengths.sum())
    True
    """

    gng: GNGState
    weights: np.ndarray
    stats: Statistics


class UpdateReport(NamedTuple):
    """What one update did (the last one is kept in the model's
    ``metadata["updates"]["last"]``, :func:`updated_metadata`).

    Attributes
    ----------
    n_trajectories, n_steps:
        The new data.
    forgetting:
        The forgetting factor used (0 for none).
    passes:
        GNG-U's passes over the new data.
    clusters_before, clusters_after:
        ``M`` before and after.
    origin:
        ``(M_after,)`` each new cluster's index before the update, ``-1`` for a new one.
    inserted, removed:
        Clusters GNG-U added and removed.
    """

    n_trajectories: int
    n_steps: int
    forgetting: float
    passes: int
    clusters_before: int
    clusters_after: int
    origin: np.ndarray
    inserted: int
    removed: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        out = self._asdict()
        out["origin"] = np.asarray(self.origin, dtype=np.int64).tolist()
        return out


def updated_metadata(metadata: Any, report: UpdateReport) -> dict[str, Any]:
    """``metadata`` with ``"updates"`` brought up to date: how many updates, trajectories
    and steps the model has seen since its fit, and the last update's
    :class:`UpdateReport` (bounded, however many updates follow)."""
    meta = dict(metadata) if isinstance(metadata, dict) else {}
    before = meta.get("updates") if isinstance(meta.get("updates"), dict) else {}
    meta["updates"] = {
        "n_updates": int(before.get("n_updates", 0)) + 1,
        "n_trajectories": int(before.get("n_trajectories", 0)) + report.n_trajectories,
        "n_steps": int(before.get("n_steps", 0)) + report.n_steps,
        "last": report.to_dict(),
    }
    return meta


# ------------------------------------------------------------------ as arrays (the file format)
#: The state's arrays by name (an expert file's ``online/<name>``), with their integer-ness.
STATE_ARRAYS: dict[str, bool] = {
    "gng/nodes": False,
    "gng/ages": True,
    "gng/errors": False,
    "gng/utilities": False,
    "weights": False,
    **{f"stats/{field}": False for field in Statistics._fields},
}


def state_arrays(state: OnlineState) -> dict[str, np.ndarray]:
    """The state's arrays under :data:`STATE_ARRAYS`' names (``n_signals`` goes in the
    header)."""
    g = state.gng
    out = {
        "gng/nodes": np.asarray(g.nodes, dtype=np.float64),
        "gng/ages": np.asarray(g.ages, dtype=np.int64),
        "gng/errors": np.asarray(g.errors, dtype=np.float64),
        "gng/utilities": np.asarray(g.utilities, dtype=np.float64),
        "weights": np.asarray(state.weights, dtype=np.float64),
    }
    for field in Statistics._fields:
        out[f"stats/{field}"] = np.asarray(getattr(state.stats, field), dtype=np.float64)
    return out


def state_from_arrays(arrays: dict[str, np.ndarray], n_signals: int) -> OnlineState:
    """The inverse of :func:`state_arrays` (check them first with :func:`state_problems`)."""
    gng = GNGState(
        arrays["gng/nodes"],
        arrays["gng/ages"].astype(np.int64),
        arrays["gng/errors"],
        arrays["gng/utilities"],
        int(n_signals),
    )
    stats = Statistics(*(arrays[f"stats/{f}"] for f in Statistics._fields))
    return OnlineState(gng, arrays["weights"], stats)


def state_problems(state: OnlineState, n_clusters: int, dim: int) -> list[str]:
    """What is wrong with ``state`` as the online state of a model of ``n_clusters``
    clusters over generalized states of dimension ``dim`` (empty: nothing)."""
    M, D = int(n_clusters), int(dim)
    try:
        arrays = state_arrays(state)
    except (TypeError, ValueError, AttributeError) as exc:
        return [f"the online state is not arrays of numbers ({exc})"]
    F = arrays["gng/nodes"].shape[1] if arrays["gng/nodes"].ndim == 2 else -1
    expected = {
        "gng/nodes": (M, F),
        "gng/ages": (M, M),
        "gng/errors": (M,),
        "gng/utilities": (M,),
        "weights": (F,),
        "stats/counts": (M,),
        "stats/means": (M, D),
        "stats/scatter": (M, D, D),
        "stats/first": (M,),
        "stats/transitions": (M, M),
        "stats/step_counts": (M,),
        "stats/step_sums": (M, D),
        "stats/step_squares": (M, D, D),
    }
    problems = [
        f"online/{name} is {arrays[name].shape}, expected {shape} (M={M}, D={D})"
        for name, shape in expected.items()
        if arrays[name].shape != shape
    ]
    if problems:
        return problems
    for name, arr in arrays.items():
        if not np.all(np.isfinite(arr)):
            problems.append(f"online/{name} has NaN or infinite values")
    if problems:
        return problems
    ages = arrays["gng/ages"]
    if (ages < -1).any() or not np.array_equal(ages, ages.T) or (np.diag(ages) != -1).any():
        problems.append("online/gng/ages must be symmetric, -1 (no edge) or >= 0, -1 on the diagonal")
    for name in ("stats/counts", "stats/first", "stats/transitions", "stats/step_counts"):
        if (arrays[name] < 0).any():
            problems.append(f"online/{name} must be non-negative")
    if not (arrays["stats/counts"] > 0).all():
        problems.append("online/stats/counts must be positive for every cluster")
    if not (arrays["weights"] >= 0).all() or not (arrays["weights"] > 0).any():
        problems.append("online/weights must be non-negative, not all 0")
    if not (isinstance(state.gng.n_signals, (int, np.integer)) and state.gng.n_signals >= 0):
        problems.append("the online state's n_signals must be an integer >= 0")
    return problems


# ------------------------------------------------------------------ configuration
def fitted_config(metadata: Any) -> Config:
    """The absolute configuration the expert was fitted with: ``metadata["config"]``'s
    sections read in the data's units (``metadata["data_scale"]``, as
    :func:`~dbnoil.expert.vocabulary.resolve_scale` read them at the fit); ``Config()``
    for a model without one."""
    meta = metadata if isinstance(metadata, dict) else {}
    stored = meta.get("config")
    scale = meta.get("data_scale")
    key = json.dumps(
        [stored if isinstance(stored, dict) else None, scale if isinstance(scale, dict) else None],
        sort_keys=True,
    )
    return _fitted_config(key)


@functools.lru_cache(maxsize=32)
def _fitted_config(key: str) -> Config:
    """:func:`fitted_config` of the JSON ``[config, data_scale]`` (configs are immutable:
    an update after another reads the same one)."""
    stored, scale = json.loads(key)
    cfg = Config.from_dict(stored) if isinstance(stored, dict) else Config()
    if cfg.vocabulary.scale != "fixed" and isinstance(scale, dict):
        try:
            ds = DataScale(**scale)
        except TypeError:
            return cfg
        cfg = scaled_config(cfg, ds)
    return cfg


@functools.lru_cache(maxsize=32)
def _network(config: Any, passes: int, max_nodes: int, weights: tuple[float, ...]) -> GNGU:
    """One GNG-U front per configuration (updates pass their own seed to it)."""
    cfg = dataclasses.replace(config, passes=passes, max_nodes=max_nodes)
    return GNGU.from_config(cfg, weights=np.array(weights))


@functools.lru_cache(maxsize=32)
def _null_force_filter(config: Any, dim: int, dt: float) -> NullForceFilter:
    """One filter per configuration, so that its covariance recursion is computed once."""
    return NullForceFilter.from_config(config, dim=dim, dt=dt)


# ------------------------------------------------------------------ statistics
def _one_step(gs: np.ndarray, labels: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Indices ``t`` of the steps with a successor in the same trajectory."""
    off = np.concatenate([[0], np.cumsum(lengths)])
    if off[-1] == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate(
        [np.arange(off[i], off[i + 1] - 1, dtype=np.int64) for i in range(len(lengths))]
    )


def statistics(
    gs: np.ndarray,
    labels: np.ndarray,
    lengths: np.ndarray,
    A: np.ndarray,
    n_clusters: int,
    weights: np.ndarray | None = None,
) -> Statistics:
    """The :class:`Statistics` of labelled trajectories (concatenated ``gs (N, D)`` and
    ``labels (N,)``, split by ``lengths``), each trajectory weighted by ``weights``
    (``(n,)``, 1 by default).

    Examples
    --------
    >>> import numpy as np
    >>> gs = np.array([[0.0, 0], [1, 0], [2, 0], [5, 0], [6, 0]])
    >>> st = statistics(gs, np.array([0, 0, 1, 1, 1]), np.array([3, 2]), np.eye(2), 2)
    >>> st.transitions.tolist(), st.first.tolist(), st.counts.tolist()
    ([[1.0, 1.0], [0.0, 1.0]], [1.0, 1.0], [2.0, 3.0])
    """
    gs = np.asarray(gs, dtype=float)
    labels = np.asarray(labels, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    M, D = int(n_clusters), gs.shape[1]
    w_traj = np.ones(len(lengths)) if weights is None else np.asarray(weights, dtype=float)
    w = np.repeat(w_traj, lengths)
    counts = np.bincount(labels, weights=w, minlength=M)
    sums = np.zeros((M, D))
    np.add.at(sums, labels, w[:, None] * gs)
    means = np.zeros((M, D))
    ok = counts > 0
    means[ok] = sums[ok] / counts[ok, None]
    dev = gs - means[labels]
    scatter = np.zeros((M, D, D))
    np.add.at(scatter, labels, w[:, None, None] * dev[:, :, None] * dev[:, None, :])
    off = np.concatenate([[0], np.cumsum(lengths)])[:-1]
    first = np.bincount(labels[off], weights=w_traj, minlength=M) if len(off) else np.zeros(M)
    prev = _one_step(gs, labels, lengths)
    nxt = prev + 1
    transitions = np.zeros((M, M))
    np.add.at(transitions, (labels[prev], labels[nxt]), w[prev])
    e = gs[nxt] - gs[prev] @ np.asarray(A, dtype=float).T
    lab = labels[nxt]
    step_counts = np.bincount(lab, weights=w[prev], minlength=M)
    step_sums = np.zeros((M, D))
    np.add.at(step_sums, lab, w[prev][:, None] * e)
    step_squares = np.zeros((M, D, D))
    np.add.at(step_squares, lab, w[prev][:, None, None] * e[:, :, None] * e[:, None, :])
    return Statistics(
        counts, means, scatter, first, transitions, step_counts, step_sums, step_squares
    )


def _scaled(stats: Statistics, factor: float) -> Statistics:
    """Every count and sum times ``factor`` (the means stay)."""
    if factor == 1.0:
        return stats
    return stats._replace(
        counts=stats.counts * factor,
        scatter=stats.scatter * factor,
        first=stats.first * factor,
        transitions=stats.transitions * factor,
        step_counts=stats.step_counts * factor,
        step_sums=stats.step_sums * factor,
        step_squares=stats.step_squares * factor,
    )


def _combined(a: Statistics, b: Statistics) -> Statistics:
    """The statistics of both data sets (the clusters the same): counts and sums add, the
    means and scatters combine exactly (Chan et al.'s pairwise update)."""
    n = a.counts + b.counts
    safe = np.where(n > 0, n, 1.0)
    delta = b.means - a.means
    means = a.means + (b.counts / safe)[:, None] * delta
    means = np.where((n > 0)[:, None], means, 0.0)
    cross = (a.counts * b.counts / safe)[:, None, None] * delta[:, :, None] * delta[:, None, :]
    return Statistics(
        n,
        means,
        a.scatter + b.scatter + cross,
        a.first + b.first,
        a.transitions + b.transitions,
        a.step_counts + b.step_counts,
        a.step_sums + b.step_sums,
        a.step_squares + b.step_squares,
    )


def _selected(stats: Statistics, rows: np.ndarray, n_new: int = 0) -> Statistics:
    """The statistics of clusters ``rows`` (``-1``: a new cluster, all zero), in order."""
    rows = np.asarray(rows, dtype=np.int64)
    new = rows < 0
    r = np.where(new, 0, rows)

    def pick(a: np.ndarray, two: bool = False) -> np.ndarray:
        out = a[np.ix_(r, r)] if two else a[r]
        out = np.array(out, dtype=float)
        if two:
            out[new] = 0.0
            out[:, new] = 0.0
        else:
            out[new] = 0.0
        return out

    return Statistics(
        pick(stats.counts),
        pick(stats.means),
        pick(stats.scatter),
        pick(stats.first),
        pick(stats.transitions, two=True),
        pick(stats.step_counts),
        pick(stats.step_sums),
        pick(stats.step_squares),
    )


# ------------------------------------------------------------------ the CPDs
def params_from_state(
    stats: Statistics, params: ExpertParams, config: Config
) -> ExpertParams:
    """The expert's parameters from its statistics, by the fit's formulas: the cluster
    Gaussians (:func:`~dbnoil.expert.vocabulary.cluster_gaussians`' shrinkage toward the
    pooled scatter, plus the floor), ``P(S_0)`` and the transition matrix (additive
    smoothing, an unobserved row absorbing), the CLG inputs ``u_m`` (the clusters' mean
    velocities) and noise ``Q_m`` (fitting's shrunk second moment of ``e_t - B u_m``);
    ``A``, ``B``, ``H``, ``R`` and ``dt`` are ``params``'."""
    vc = config.vocabulary
    kappa, floor, alpha = vc.covariance_shrinkage, vc.covariance_floor, vc.transition_smoothing
    n = stats.counts
    if np.any(n <= 0):
        raise ModelError("every cluster needs a positive member count")
    M, D = stats.means.shape
    d = D // 2
    eye = np.eye(D)[None]
    pooled = stats.scatter.sum(axis=0) / n.sum()
    covs = (stats.scatter + kappa * pooled[None]) / (n[:, None, None] + kappa) + floor * eye
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    T = transition_matrix(stats.transitions, alpha)
    first = stats.first + alpha
    p0 = first / first.sum() if first.sum() > 0 else np.full(M, 1.0 / M)
    means = stats.means
    inputs = means[:, d:]
    B = np.asarray(params.B, dtype=float)
    c = inputs @ B.T  # B u_m
    s = stats.step_sums
    sq = (
        stats.step_squares
        - c[:, :, None] * s[:, None, :]
        - s[:, :, None] * c[:, None, :]
        + stats.step_counts[:, None, None] * c[:, :, None] * c[:, None, :]
    )
    total = float(stats.step_counts.sum())
    pooled_q = sq.sum(axis=0) / max(total, 1.0)
    nq = stats.step_counts
    Q = (sq + kappa * pooled_q[None]) / (nq[:, None, None] + kappa)
    Q[nq <= 0] = pooled_q
    Q = Q + floor * eye
    Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
    return params._replace(
        initial=p0,
        transition=T,
        means=means,
        covariances=covs,
        inputs=inputs,
        noise=Q,
        cluster_prior=n / n.sum(),
    )


# ------------------------------------------------------------------ the state of a model
def _check_structure(params: ExpertParams) -> None:
    """The update keeps fitting's CLG: ``B`` is ``(D, d)`` and ``u_m`` the velocity block."""
    D = np.shape(params.means)[1]
    if np.shape(params.B) != (D, D // 2):
        raise ModelError(
            f"update needs the fitted CLG structure (B of shape {(D, D // 2)}, inputs the "
            f"clusters' mean velocities); this model's B is {np.shape(params.B)}"
        )


def state_from_training(
    params: ExpertParams, training: TrainingRecord, metadata: Any
) -> OnlineState:
    """The :class:`OnlineState` of a model fitted before experts kept one, rebuilt from its
    training record: each cluster's GNG-U node at its members' mean feature vector, the
    record's topology as edges of age 0, the errors and utilities one pass of GNG-U over
    the training data would accumulate (``sum d1`` and ``sum (d2 - d1)`` per winner), and
    the statistics of the labelled training states."""
    _check_structure(params)
    cfg = fitted_config(metadata)
    vc = cfg.vocabulary
    M = params.n_clusters
    labels = np.asarray(training.labels, dtype=np.int64)
    gs = np.asarray(training.generalized_states, dtype=float)
    lengths = np.asarray(training.lengths, dtype=np.int64)
    X, w = features_of(
        gs, np.asarray(training.generalized_errors, dtype=float), vc.features,
        vc.velocity_weight, params.dt,
    )
    counts = np.bincount(labels, minlength=M).astype(float)
    nodes = np.zeros((M, X.shape[1]))
    np.add.at(nodes, labels, X)
    nodes /= np.maximum(counts, 1.0)[:, None]
    ages = np.full((M, M), -1, dtype=np.int64)
    for a, b in np.asarray(training.edges, dtype=np.int64).reshape(-1, 2):
        ages[a, b] = ages[b, a] = 0
    dist = (((X[:, None, :] - nodes[None]) * w) ** 2).sum(axis=2)
    order = np.argsort(dist, axis=1, kind="stable")
    rows = np.arange(len(X))
    d1 = dist[rows, order[:, 0]]
    d2 = dist[rows, order[:, 1]] if M > 1 else d1
    errors = np.bincount(order[:, 0], weights=d1, minlength=M)
    utilities = np.bincount(order[:, 0], weights=d2 - d1, minlength=M)
    gng = GNGState(nodes, ages, errors, utilities, len(X))
    stats = statistics(gs, labels, lengths, params.A, M)
    return OnlineState(gng, w, stats)


# ------------------------------------------------------------------ the update
def _new_data(
    demos: Any, cfg: Config, params: ExpertParams
) -> tuple[FilterResult, np.ndarray]:
    """The new demonstrations filtered by the expert's Null Force Filter, in id order, and
    that order."""
    if isinstance(demos, FilterResult):
        return demos, np.arange(len(demos))
    if not isinstance(demos, Demonstrations):
        raise DataFormatError(
            f"update needs Demonstrations (or a FilterResult), got {type(demos).__name__}"
        )
    if demos.dim != params.dim:
        raise DataFormatError(f"the demonstrations are {demos.dim}-D, the expert {params.dim}-D")
    if not math.isclose(demos.dt, params.dt, rel_tol=1e-9):
        raise DataFormatError(
            f"the demonstrations' dt = {demos.dt:g} s differs from the expert's {params.dt:g} s"
        )
    order = canonical_order(demos.ids)
    ordered = demos.subset(order) if not np.array_equal(order, np.arange(len(demos))) else demos
    nff = _null_force_filter(cfg.filter, int(demos.dim), float(params.dt))
    return nff.filter(ordered), order


def update_parts(
    params: ExpertParams,
    state: OnlineState,
    metadata: Any,
    demos: Demonstrations | FilterResult,
    *,
    forgetting: float | None = None,
    passes: int | None = None,
    seed: SeedLike = None,
) -> tuple[ExpertParams, OnlineState, UpdateReport]:
    """One online update of an expert's parameters and state from new demonstrations (see
    the module docstring); :meth:`dbnoil.expert.dbn.ExpertDBN.update` is its front.

    Parameters
    ----------
    params, state, metadata:
        The expert's parameters, :class:`OnlineState` and metadata (its configuration).
    demos:
        New :class:`~dbnoil.data.demonstrations.Demonstrations` (a batch or one
        trajectory), filtered by the expert's Null Force Filter; or their
        :class:`~dbnoil.expert.filtering.FilterResult`.
    forgetting:
        ``f`` in ``[0, 1)``: each new trajectory multiplies the statistics before it by
        ``1 - f``; ``None`` (the default) or 0 forgets nothing.
    passes:
        GNG-U's passes over the new data (``config.gng.passes``, as a fit, by default).
    seed:
        Seed of the order in which GNG-U sees the new steps.

    Returns
    -------
    tuple
        The new parameters, the new state and the :class:`UpdateReport`.

    Raises
    ------
    ConfigError
        A bad ``forgetting`` or ``passes``.
    DataFormatError
        Demonstrations of another dimension or ``dt``.
    ModelError
        A model without the fitted CLG structure.
    """
    _check_structure(params)
    f = 0.0 if forgetting is None else finite_number("forgetting", forgetting)
    if not 0.0 <= f < 1.0:
        raise ConfigError(f"forgetting must lie in [0, 1), got {forgetting!r}")
    cfg = fitted_config(metadata)
    n_passes = cfg.gng.passes if passes is None else int_at_least("passes", passes, 1)
    result, _ = _new_data(demos, cfg, params)
    vc = cfg.vocabulary
    X, w = features_of(
        result.generalized_states, result.generalized_errors, vc.features,
        vc.velocity_weight, params.dt,
    )
    if X.shape[1] != state.gng.nodes.shape[1] or not np.allclose(w, state.weights):
        raise ModelError(
            "the new data's GNG-U features differ from the expert's (another "
            "vocabulary.features or velocity_weight)"
        )
    M0 = params.n_clusters
    network = _network(cfg.gng, n_passes, max(cfg.gng.max_nodes, state.gng.nodes.shape[0]),
                       tuple(float(v) for v in w))
    net, labels, origin, _ = network._resume(
        state.gng, np.ascontiguousarray(X, dtype=np.float64), seed=seed
    )
    # the clusters: GNG-U's live nodes that hold members (old statistics or new steps)
    lengths = np.diff(result.offsets)
    n = len(lengths)
    lam = 1.0 - f
    traj_w = lam ** np.arange(n - 1, -1, -1, dtype=float)
    old = _scaled(_selected(state.stats, origin), lam**n)
    new = statistics(result.generalized_states, labels, lengths, params.A, len(origin), traj_w)
    merged = _combined(old, new)
    keep = np.flatnonzero(merged.counts > 0)
    remap = -np.ones(len(origin), dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    stats = _selected(merged, keep)
    gstate = GNGState(
        net.nodes[keep],
        net.ages[np.ix_(keep, keep)],
        net.errors[keep],
        net.utilities[keep],
        net.n_signals,
    )
    new_params = params_from_state(stats, params, cfg)
    kept_origin = origin[keep]
    report = UpdateReport(
        n_trajectories=int(n),
        n_steps=int(lengths.sum()),
        forgetting=f,
        passes=int(n_passes),
        clusters_before=int(M0),
        clusters_after=int(keep.size),
        origin=kept_origin,
        inserted=int((kept_origin < 0).sum()),
        removed=int(M0 - np.unique(kept_origin[kept_origin >= 0]).size),
    )
    return new_params, OnlineState(gstate, np.asarray(w, dtype=float), stats), report

