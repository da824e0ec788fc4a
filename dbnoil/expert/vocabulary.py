"""The vocabulary ``S = {s_1 .. s_M}`` and its transition matrix (Section II-A).

GNG-U clusters the generalized errors of the Null Force Filter; each cluster
``s_m`` becomes a Gaussian ``N(xi~_m, Sigma~_m)`` over the generalized state, the
discrete level of the DBN, and the transition matrix ``P(s_{t+1} | s_t)`` is
counted along the demonstrations (the paper's *frequentist* estimate).

Rules the paper leaves open, as implemented here:

* **Small clusters.** The covariance of cluster ``m`` with ``n_m`` members and
  sample covariance ``C_m`` (maximum likelihood, ``1/n``) is shrunk toward the
  pooled within-cluster covariance ``C_pool`` with ``kappa`` pseudo-members,
  ``Sigma_m = (n_m C_m + kappa C_pool) / (n_m + kappa) + floor * I``. A cluster of one
  member thus gets ``kappa/(1+kappa)`` of the pooled shape; ``floor > 0`` keeps every
  covariance positive definite even for degenerate data.
* **Order.** GNG-U is fed the trajectories sorted by id (then shuffled by its
  seed), so listing the demonstrations in another order gives the same vocabulary.
* **Empty nodes.** GNG-U nodes that win no training input are dropped and the
  others renumbered in their original order.
* **Counting.** Transitions are counted between consecutive steps *within* each
  trajectory, never across the end of one and the start of the next.
* **Smoothing.** ``P = (C + alpha) / (C.sum(1) + M alpha)`` row by row.
* **A cluster with no observed successor** (it only ever ends trajectories, and
  ``alpha = 0``) is made *absorbing*: its row is the unit vector on itself.
* **Without self-transitions** the diagonal of the counts is removed before
  normalising; a cluster never left for another (``never_left``) keeps an
  absorbing self-loop in that matrix too.
* **Dwell time** of a cluster is the mean length, in steps, of its runs of
  consecutive activations within trajectories (a run cut by the end of a
  trajectory counts with the length observed).

Units
-----
The defaults of the filter (``r``, ``q_position``, ``q_velocity``, ``p0``) and of the
vocabulary (``velocity_weight``, ``covariance_floor``) were chosen for the paper's
arena: positions spread about 10 units around their mean, crossed in about 5 s.
Recorded tracks come in metres, kilometres or degrees, sampled every minute. Two
scales are measured from the data (:func:`measure_scale`):

* the *spread* ``L``: the root mean square distance of all positions from their mean;
* the *crossing time* ``T = L / v``: the spread over the typical speed
  ``v = median step length / median time step``.

Their ratios to the arena's (:data:`REFERENCE_SPREAD`, :data:`REFERENCE_CROSSING_TIME`)
give a length unit ``lambda`` and a time unit ``tau``; the defaults are read in those
units (:func:`scaled_config`): variances ``r``, ``q_position``, ``p0`` and the
covariance floor are multiplied by ``lambda^2``, ``q_velocity`` by
``(lambda / tau)^2`` and the velocity weight (a time) by ``tau``. With
``vocabulary.scale = "auto"`` (the default) each ratio is rounded to a power of ten,
the way a person picks km or ms: data within a factor 3.16 of the arena's scales get
``lambda = tau = 1`` exactly, so the simulated results are bit for bit those of the
fixed values, and the same tracks in metres and in kilometres get units 1000 times
apart and the same clusters up to scale. ``"data"`` uses the ratios unrounded
(equivariant under any change of units, e.g. feet); ``"fixed"`` uses the values as
given.

The Kalman gain of the Null Force Filter depends only on ratios of ``Q``, ``R`` and
``P0``, so its filtered means are linear in the data; GNG-U's step sizes
(``eps_b``, ``eps_n``), ``alpha``, ``decay``, the utility ratio ``k`` and the edge ages
are dimensionless. What the units change is the balance of positions against
velocities in GNG-U's distance (the velocity weight) and the absolute noise levels of
the DBN's Gaussians (``R`` and the covariance floor).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dbnoil._core.seeding import SeedLike
from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert.filtering import FilterResult, NullForceFilter
from dbnoil.expert.gng import GNGU, used_node_labels

if TYPE_CHECKING:  # pragma: no cover
    import networkx as nx

__all__ = [
    "REFERENCE_CROSSING_TIME",
    "REFERENCE_SPREAD",
    "DataScale",
    "Vocabulary",
    "canonical_order",
    "cluster_gaussians",
    "dwell_times",
    "feature_matrix",
    "features_of",
    "fit_vocabulary",
    "measure_scale",
    "remove_self_transitions",
    "resolve_scale",
    "scaled_config",
    "transition_counts",
    "transition_matrix",
]


#: The paper arena's spread (units): the RMS distance of the default demonstrations'
#: positions from their mean (10.1 for 100 demonstrations of seed 0, 7 to 10 for others).
REFERENCE_SPREAD = 10.0
#: The paper arena's crossing time (s): spread over typical speed (5.9 for 100
#: demonstrations of seed 0; 4.4 to 5.9 for other seeds and for dt = 0.1 to 0.5 s).
REFERENCE_CROSSING_TIME = 5.0


@dataclass(frozen=True)
class DataScale:
    """The scales of a set of trajectories and the units derived from them.

    Attributes
    ----------
    mode:
        ``"auto"``, ``"data"`` or ``"fixed"`` (``vocabulary.scale``).
    spread:
        RMS distance of all positions from their mean (data units).
    crossing_time:
        ``spread`` over the typical speed ``median step length / median time step`` (s).
    length:
        ``lambda``: the length unit, ``spread / REFERENCE_SPREAD`` (rounded to a power of
        ten in ``"auto"``; 1 in ``"fixed"``).
    time:
        ``tau``: the time unit, ``crossing_time / REFERENCE_CROSSING_TIME`` (likewise).
    """

    mode: str
    spread: float
    crossing_time: float
    length: float
    time: float

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (for model metadata)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Vocabulary:
    """The discrete level of the expert DBN, learned from demonstrations.

    ``M`` clusters over generalized states of dimension ``D = 2d``.

    Attributes
    ----------
    means:
        ``(M, D)`` cluster centroids ``xi~_m = [xi_m, xidot_m]``.
    covariances:
        ``(M, D, D)`` cluster covariances ``Sigma~_m`` (positive definite).
    counts:
        ``(M,)`` number of training steps assigned to each cluster.
    initial_probabilities:
        ``(M,)`` ``P(S_0)``: frequency of each cluster at the first step of a
        trajectory (with the same additive smoothing as the transitions).
    transition_counts:
        ``(M, M)`` ``C[i, j]`` = number of steps ``s_t = i -> s_{t+1} = j``.
    transition_matrix:
        ``(M, M)`` ``P(s_{t+1} = j | s_t = i)``; every row sums to 1.
    transition_matrix_no_self:
        ``(M, M)`` the same without self-transitions (the next *different* cluster).
    never_left:
        ``(M,)`` bool: no transition to another cluster was observed.
    dwell_time:
        ``(M,)`` mean run length in steps (multiply by ``dt`` for seconds).
    nodes:
        ``(M, F)`` GNG-U reference vectors in feature space (see ``features``).
    graph:
        GNG-U's topology on ``0..M-1`` (networkx), the clusters' neighbourhood.
    labels:
        One ``(T_i,)`` int array per training trajectory: the cluster of each step.
    generalized_states:
        ``(N, D)`` the training generalized states (concatenated), for plots.
    generalized_errors:
        ``(N, D + d)`` the training generalized errors (concatenated), for plots.
    features:
        ``"generalized_error"`` or ``"generalized_state"``: what GNG-U clustered.
    feature_weights:
        ``(F,)`` the per-feature weights GNG-U used.
    dt:
        Sampling time of the demonstrations (s).
    scale:
        The data's scales and the units the defaults were read in (``None`` when
        built by hand).
    node_errors, node_utilities:
        ``(M,)`` GNG-U's accumulated errors and utilities of the nodes (``None`` when
        built by hand).
    n_signals:
        The signals GNG-U was trained on (``0`` when built by hand).

    Examples
    --------
    >>> import dbnoil
    >>> voc = dbnoil.fit_vocabulary(dbnoil.simulate_demonstrations(10, seed=0), seed=0)
    >>> voc.means.shape == (voc.n_clusters, 4), int(voc.counts.sum()) == len(voc.generalized_states)
    (True, True)
    """

    means: np.ndarray
    covariances: np.ndarray
    counts: np.ndarray
    initial_probabilities: np.ndarray
    transition_counts: np.ndarray
    transition_matrix: np.ndarray
    transition_matrix_no_self: np.ndarray
    never_left: np.ndarray
    dwell_time: np.ndarray
    nodes: np.ndarray
    graph: nx.Graph
    labels: tuple[np.ndarray, ...]
    generalized_states: np.ndarray
    generalized_errors: np.ndarray
    features: str
    feature_weights: np.ndarray
    dt: float
    scale: DataScale | None = None
    node_errors: np.ndarray | None = None
    node_utilities: np.ndarray | None = None
    n_signals: int = 0

    @property
    def n_clusters(self) -> int:
        """``M``, the vocabulary size."""
        return int(self.means.shape[0])

    @property
    def dim(self) -> int:
        """``d``, the position dimension (the generalized state has ``2d``)."""
        return int(self.means.shape[1] // 2)

    @property
    def mean_velocities(self) -> np.ndarray:
        """``(M, d)`` the velocity block ``xidot_m`` of every centroid."""
        return self.means[:, self.dim :]

    def __len__(self) -> int:
        return self.n_clusters


# ---------------------------------------------------------------- building blocks
def feature_matrix(
    result: FilterResult, features: str, velocity_weight: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The matrix GNG-U clusters and its per-feature weights, from a filter's result
    (:func:`features_of` its generalized states and errors)."""
    return features_of(
        result.generalized_states, result.generalized_errors, features, velocity_weight, dt
    )


def features_of(
    generalized_states: np.ndarray,
    generalized_errors: np.ndarray,
    features: str,
    velocity_weight: float,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The matrix GNG-U clusters and its per-feature weights.

    ``"generalized_state"``: ``[X, Xdot]`` with weights ``(1, .., w, ..)``.
    ``"generalized_error"``: ``[X, Xdot, upsilon]`` where the innovation ``upsilon``
    (a displacement) is weighted ``w / dt`` so that it counts like a velocity.
    """
    gs = generalized_states
    d = gs.shape[1] // 2
    if features == "generalized_state":
        X = gs
        w = np.r_[np.ones(d), np.full(d, velocity_weight)]
    elif features == "generalized_error":
        X = generalized_errors
        w = np.r_[np.ones(d), np.full(d, velocity_weight), np.full(d, velocity_weight / dt)]
    else:
        raise ConfigError(f"unknown features {features!r}")
    return X, w


def transition_counts(labels: Sequence[np.ndarray], n_clusters: int) -> np.ndarray:
    """``(M, M)`` counts of ``s_t -> s_{t+1}`` within each label sequence (never across)."""
    C = np.zeros((n_clusters, n_clusters), dtype=np.int64)
    for lab in labels:
        lab = np.asarray(lab, dtype=np.int64)
        if lab.size >= 2:
            np.add.at(C, (lab[:-1], lab[1:]), 1)
    return C


def transition_matrix(counts: np.ndarray, smoothing: float = 0.0) -> np.ndarray:
    """Row-normalise transition counts with additive smoothing (absorbing empty rows)."""
    C = np.asarray(counts, dtype=float) + float(smoothing)
    rows = C.sum(axis=1)
    P = np.zeros_like(C)
    ok = rows > 0
    P[ok] = C[ok] / rows[ok, None]
    empty = np.nonzero(~ok)[0]
    P[empty, empty] = 1.0
    return P


def remove_self_transitions(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The transition matrix to the next *different* cluster, and the ``never_left`` mask."""
    C = np.asarray(counts, dtype=float).copy()
    np.fill_diagonal(C, 0.0)
    P = transition_matrix(C, 0.0)
    never_left = C.sum(axis=1) == 0
    return P, never_left


def dwell_times(labels: Sequence[np.ndarray], n_clusters: int) -> np.ndarray:
    """Mean run length (steps) of each cluster within trajectories; 0 if never active."""
    total = np.zeros(n_clusters)
    runs = np.zeros(n_clusters)
    for lab in labels:
        lab = np.asarray(lab, dtype=np.int64)
        if lab.size == 0:
            continue
        starts = np.r_[0, np.nonzero(np.diff(lab))[0] + 1]
        ends = np.r_[starts[1:], lab.size]
        np.add.at(total, lab[starts], ends - starts)
        np.add.at(runs, lab[starts], 1)
    out = np.zeros(n_clusters)
    ok = runs > 0
    out[ok] = total[ok] / runs[ok]
    return out


def cluster_gaussians(
    x: np.ndarray,
    labels: np.ndarray,
    n_clusters: int,
    *,
    shrinkage: float = 2.0,
    floor: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Means, regularised covariances and member counts of labelled data.

    ``Sigma_m = (n_m C_m + kappa C_pool) / (n_m + kappa) + floor I`` with ``C_m`` the
    maximum-likelihood covariance of the members and ``C_pool`` the pooled
    within-cluster covariance (see the module docstring).
    """
    x = np.asarray(x, dtype=float)
    labels = np.asarray(labels, dtype=np.int64)
    D = x.shape[1]
    counts = np.bincount(labels, minlength=n_clusters).astype(np.int64)
    if np.any(counts == 0):
        raise DataFormatError("every cluster needs at least one member")
    sums = np.zeros((n_clusters, D))
    np.add.at(sums, labels, x)
    means = sums / counts[:, None]
    dev = x - means[labels]
    scatter = np.zeros((n_clusters, D, D))
    np.add.at(scatter, labels, dev[:, :, None] * dev[:, None, :])
    pooled = scatter.sum(axis=0) / max(len(x), 1)
    n = counts[:, None, None].astype(float)
    covs = (scatter + shrinkage * pooled[None]) / (n + shrinkage) + floor * np.eye(D)[None]
    covs = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    return means, covs, counts


# ---------------------------------------------------------------- units
def _power_of_ten(ratio: float) -> float:
    """``10 ** round(log10(ratio))``: exactly 1.0 for ratios in (0.316, 3.16)."""
    return float(10.0 ** round(math.log10(ratio)))


def measure_scale(
    positions: Sequence[np.ndarray] | Demonstrations,
    dt: float | None = None,
    mode: str = "auto",
) -> DataScale:
    """The spread and crossing time of trajectories, and the units derived from them.

    Parameters
    ----------
    positions:
        One ``(T_i, d)`` array per trajectory, or a :class:`Demonstrations` (whose
        median time step is then used).
    dt:
        The (median) time step (s); required with plain arrays.
    mode:
        ``"auto"`` (units rounded to powers of ten), ``"data"`` (unrounded) or
        ``"fixed"`` (units 1, scales still measured).

    Returns
    -------
    DataScale

    Examples
    --------
    >>> import numpy as np
    >>> z = [np.c_[np.arange(50.0), np.zeros(50)] * 1000.0]  # 50 steps of 1 km
    >>> s = measure_scale(z, dt=60.0)
    >>> s.length, s.time  # km-sized tracks crossed in hours: units 1000 and 100
    (1000.0, 100.0)
    """
    if mode not in ("auto", "data", "fixed"):
        raise ConfigError(f"vocabulary.scale must be 'auto', 'data' or 'fixed', got {mode!r}")
    times = getattr(positions, "times", None)
    if times is not None:
        trajs = [np.asarray(z, dtype=float) for z in positions.positions]  # type: ignore[union-attr]
        dt = float(np.median(np.concatenate([np.diff(t) for t in times])))
    else:
        trajs = [np.asarray(z, dtype=float) for z in positions]  # type: ignore[union-attr]
    if dt is None or not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"measure_scale needs a time step dt > 0, got {dt!r}")
    if not trajs:
        raise DataFormatError("no trajectory to measure")
    Z = np.concatenate(trajs)
    spread = float(np.sqrt(np.mean(np.sum((Z - Z.mean(axis=0)) ** 2, axis=1))))
    steps = np.concatenate([np.linalg.norm(np.diff(z, axis=0), axis=1) for z in trajs])
    step = float(np.median(steps)) if steps.size else 0.0
    if step <= 0 and steps.size:
        step = float(np.mean(steps))  # most samples motionless: the mean step
    crossing = spread * dt / step if step > 0 and spread > 0 else float("nan")
    if mode == "fixed" or not (spread > 0 and math.isfinite(crossing)):
        # motionless or a single point: nothing to measure against (fitting refuses
        # motionless demonstrations before this)
        length = tau = 1.0
    elif mode == "auto":
        length = _power_of_ten(spread / REFERENCE_SPREAD)
        tau = _power_of_ten(crossing / REFERENCE_CROSSING_TIME)
    else:
        length = spread / REFERENCE_SPREAD
        tau = crossing / REFERENCE_CROSSING_TIME
    return DataScale(mode=mode, spread=spread, crossing_time=crossing, length=length, time=tau)


def scaled_config(config: Config, scale: DataScale) -> Config:
    """``config`` with its unit-bearing defaults read in ``scale``'s units.

    ``filter.r``, ``q_position``, ``p0`` and ``vocabulary.covariance_floor`` are
    multiplied by ``length**2``, ``filter.q_velocity`` by ``(length / time)**2`` and
    ``vocabulary.velocity_weight`` by ``time``; ``vocabulary.scale`` becomes
    ``"fixed"`` (the values are now absolute), so scaling twice is impossible.

    Raises
    ------
    ConfigError
        If a scaled value leaves its configured bounds (data in absurd units).
    """
    lam2 = scale.length * scale.length  # a product: exact under power-of-two scaling
    fc, vc = config.filter, config.vocabulary
    try:
        return config.with_updates(
            filter={
                "r": fc.r * lam2,
                "q_position": fc.q_position * lam2,
                "q_velocity": fc.q_velocity * (scale.length / scale.time) * (scale.length / scale.time),
                "p0": fc.p0 * lam2,
            },
            vocabulary={
                "velocity_weight": vc.velocity_weight * scale.time,
                "covariance_floor": vc.covariance_floor * lam2,
                "scale": "fixed",
            },
        )
    except ConfigError as exc:
        raise ConfigError(
            f"the data's scale (length unit {scale.length:g}, time unit {scale.time:g} s, "
            f"vocabulary.scale = {scale.mode!r}) puts a setting out of bounds: {exc}; "
            "convert the data to other units or set vocabulary.scale = 'fixed'"
        ) from None


def resolve_scale(
    config: Config, demos: Demonstrations | Sequence[np.ndarray], dt: float | None = None
) -> tuple[Config, DataScale]:
    """Measure ``demos``' scale in ``config.vocabulary.scale``'s mode and scale ``config``.

    Returns the config with absolute values (``vocabulary.scale = "fixed"``) and the
    :class:`DataScale`. A config already ``"fixed"`` comes back unchanged (the scale is
    still measured, with units 1), so fitting may call this at every stage.
    """
    scale = measure_scale(demos, dt, mode=config.vocabulary.scale)
    if config.vocabulary.scale == "fixed":
        return config, scale
    return scaled_config(config, scale), scale


# ---------------------------------------------------------------- the fit
def canonical_order(ids: Sequence[int | str]) -> np.ndarray:
    """Trajectory indices sorted by id: integer ids by value, then labels by text.

    For integer ids this is ``numpy.argsort(ids, kind="stable")``.
    """
    return np.array(
        sorted(range(len(ids)), key=lambda i: (isinstance(ids[i], str), ids[i])), dtype=np.int64
    )


def fit_vocabulary(
    demos: Demonstrations | FilterResult,
    config: Config | None = None,
    seed: SeedLike = None,
) -> Vocabulary:
    """Learn the vocabulary and transition matrix from demonstrations.

    The pipeline of Fig. 1's lower half: Null Force Filter (eqs. (1)-(3)) on every
    trajectory, GNG-U on the generalized errors, one Gaussian per cluster over the
    generalized states, and the transition counts within trajectories.

    Parameters
    ----------
    demos:
        The teacher's demonstrations (their ``dt`` is used for the filter), or an
        already computed :class:`~dbnoil.expert.filtering.FilterResult`.
    config:
        Filter, GNG-U and vocabulary choices; defaults to ``Config()``.
    seed:
        Seed of GNG-U's random stream (initial nodes, shuffling).

    Examples
    --------
    >>> import dbnoil
    >>> demos = dbnoil.simulate_demonstrations(20, seed=0)
    >>> voc = dbnoil.fit_vocabulary(demos, seed=0)
    >>> bool(np.allclose(voc.transition_matrix.sum(axis=1), 1.0))
    True
    """
    cfg = Config() if config is None else config
    if isinstance(demos, FilterResult):
        result = demos
        dt = cfg.world.dt
        # filtered positions stand in for the observations
        pos = result.generalized_states[:, : result.generalized_states.shape[1] // 2]
        off = result.offsets
        cfg, scale = resolve_scale(cfg, [pos[off[i] : off[i + 1]] for i in range(len(result))], dt)
    else:
        dt = demos.dt
        cfg, scale = resolve_scale(cfg, demos)
        nff = NullForceFilter.from_config(cfg, dim=demos.dim, dt=dt)
        result = nff.filter(demos)
    vc = cfg.vocabulary
    X, w = feature_matrix(result, vc.features, vc.velocity_weight, dt)
    # GNG-U sees the trajectories in a canonical order (by id), so that the vocabulary
    # does not depend on the order in which the demonstrations are listed
    off = result.offsets
    order = (
        canonical_order(demos.ids)
        if not isinstance(demos, FilterResult)
        else np.arange(len(result))
    )
    rows = np.concatenate([np.arange(off[i], off[i + 1]) for i in order])
    gng = GNGU.from_config(cfg.gng, weights=w, seed=seed).fit(X[rows])

    # drop nodes that won nothing, renumber the others in order
    raw_labels = np.asarray(gng.predict(X), dtype=np.int64)
    labels, remap = used_node_labels(raw_labels, gng.nodes.shape[0])
    used = np.flatnonzero(remap >= 0)
    M = int(used.size)
    import networkx as nx

    graph = nx.Graph()
    graph.add_nodes_from(range(M))
    for a, b, data in gng.edges.edges(data=True):
        if remap[a] >= 0 and remap[b] >= 0:
            graph.add_edge(int(remap[a]), int(remap[b]), **data)

    gs = result.generalized_states
    means, covs, counts = cluster_gaussians(
        gs, labels, M, shrinkage=vc.covariance_shrinkage, floor=vc.covariance_floor
    )
    off = result.offsets
    per_traj = tuple(labels[off[i] : off[i + 1]] for i in range(len(result)))
    C = transition_counts(per_traj, M)
    P = transition_matrix(C, vc.transition_smoothing)
    P_ns, never_left = remove_self_transitions(C)
    first = np.bincount([lab[0] for lab in per_traj], minlength=M).astype(float)
    first += vc.transition_smoothing
    p0 = first / first.sum()
    labels.setflags(write=False)
    return Vocabulary(
        means=means,
        covariances=covs,
        counts=counts,
        initial_probabilities=p0,
        transition_counts=C,
        transition_matrix=P,
        transition_matrix_no_self=P_ns,
        never_left=never_left,
        dwell_time=dwell_times(per_traj, M),
        nodes=gng.nodes[used],
        graph=graph,
        labels=per_traj,
        generalized_states=gs,
        generalized_errors=result.generalized_errors,
        features=vc.features,
        feature_weights=w,
        dt=float(dt),
        scale=scale,
        node_errors=np.array(gng.errors[used]),
        node_utilities=np.array(gng.utilities[used]),
        n_signals=int(gng.n_signals),
    )
