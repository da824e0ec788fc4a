"""Fitting the expert DBN from demonstrations (Section II-A, III-B), and refining it by EM.

Null Force Filter -> generalized errors -> GNG-U -> vocabulary and transition matrix
(:mod:`dbnoil.expert.vocabulary`), then the conditional linear Gaussian dynamics of Fig. 1
with each cluster's process noise estimated from one-step residuals
(:func:`fit_expert`). :func:`refine` runs EM (:func:`dbnoil.expert.em.run_em`) from a
fitted model on its demonstrations.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil._core.seeding import SeedLike
from dbnoil._version import __version__
from dbnoil.config import Config, WorldConfig
from dbnoil.data.demonstrations import Demonstrations, check_moves
from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert._deprecation import UNSET
from dbnoil.expert._sequence_base import _as_sequences, view_of
from dbnoil.expert.cpds import (
    ClusterGaussianCPD,
    ConditionalLinearGaussianCPD,
    InitialCPD,
    LinearGaussianCPD,
    TransitionCPD,
)
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.em import map_priors, run_em, split_sequences
from dbnoil.expert.filtering import NullForceFilter
from dbnoil.expert.gng import GNGState
from dbnoil.expert.online import OnlineState, fitted_config, statistics
from dbnoil.expert.params import TrainingRecord
from dbnoil.expert.vocabulary import fit_vocabulary, resolve_scale
from dbnoil.world.arena import arena_words
from dbnoil.world.from_data import world_fits, world_from_demonstrations

__all__ = [
    "EXPERT_SECTIONS",
    "Refinement",
    "fit_expert",
    "generalized_states_of",
    "refine",
    "world_dict",
]

#: The configuration sections that shape an expert model (kept in its metadata).
EXPERT_SECTIONS = ("world", "teacher", "filter", "gng", "vocabulary")


def _process_noise(
    gs: np.ndarray,
    labels: np.ndarray,
    lengths: np.ndarray,
    A: np.ndarray,
    offsets: np.ndarray,
    shrinkage: float,
    floor: float,
) -> np.ndarray:
    """ML estimate of each cluster's ``Q_m`` from one-step residuals within trajectories.

    ``r_t = X~_{t+1} - A X~_t - B u_{s_{t+1}}`` grouped by ``s_{t+1}``; the second
    moment about zero (the CLG's mean is fixed by the model) is shrunk toward the
    pooled second moment with ``shrinkage`` pseudo-residuals, plus ``floor * I``.
    Clusters never entered by a transition get the pooled value.
    """
    M, D = offsets.shape
    off = np.concatenate([[0], np.cumsum(lengths)])
    prev_idx = np.concatenate([np.arange(off[i], off[i + 1] - 1) for i in range(len(lengths))])
    nxt_idx = prev_idx + 1
    r = gs[nxt_idx] - gs[prev_idx] @ A.T - offsets[labels[nxt_idx]]
    lab = labels[nxt_idx]
    scatter = np.zeros((M, D, D))
    np.add.at(scatter, lab, r[:, :, None] * r[:, None, :])
    n = np.bincount(lab, minlength=M).astype(float)
    pooled = scatter.sum(0) / max(len(r), 1)
    Q = (scatter + shrinkage * pooled[None]) / (n[:, None, None] + shrinkage)
    Q[n == 0] = pooled
    Q += floor * np.eye(D)[None]
    return 0.5 * (Q + np.swapaxes(Q, 1, 2))


def fit_expert(
    demos: Demonstrations,
    config: Config | None = None,
    seed: SeedLike = None,
    *,
    refine: bool | dict[str, Any] | None = None,
    world: Literal["auto", "config", "data"] | WorldConfig = "auto",
) -> ExpertDBN:
    """Learn the expert DBN from a teacher's demonstrations (Section II-A, III-B).

    Null Force Filter -> generalized errors -> GNG-U -> vocabulary and transition
    matrix (:func:`dbnoil.expert.vocabulary.fit_vocabulary`); then the conditional linear
    Gaussian dynamics, with each cluster's process noise estimated from the
    one-step residuals of the training generalized states, and ``R = r I`` from the
    filter configuration.

    ``refine=True`` (or a dict of :func:`refine` options) then refines the
    model by regularised EM, holding out part of the demonstrations (from GNG-U too)
    to stop on (see :func:`fit_and_refine`).

    Units: the filter's and vocabulary's unit-bearing settings are read in the data's
    units (``vocabulary.scale``, :func:`dbnoil.expert.vocabulary.resolve_scale`), the DBN's
    ``R`` and noise floor included; the scale is kept in ``metadata["data_scale"]``.

    Demonstrations loaded with ``coordinates="lonlat"`` give an expert in metres that
    records their projection in ``metadata["projection"]``
    (:meth:`dbnoil.data.cleaning.LocalProjection.from_dict` maps its positions back).
    The expert carries the world its demonstrations imply, in ``metadata["world"]``
    (:attr:`ExpertDBN.world <dbnoil.expert.dbn.ExpertDBN.world>`), which learners use by
    default: ``world="config"`` takes ``config.world`` (the demonstrations must fit in
    it: same ``dt``, every position inside the arena, else a ConfigError naming both),
    ``"data"`` derives it (:func:`dbnoil.world.from_data.world_from_demonstrations`), ``"auto"``
    (the default) takes ``config.world`` when the demonstrations fit in it and derives
    it otherwise; a :class:`~dbnoil.config.WorldConfig` is taken as it is.

    Parameters
    ----------
    demos:
        The teacher's demonstrations (positions and times; at least one trajectory that
        moves).
    config:
        The filter, GNG-U and vocabulary settings (and the world for ``world="config"``);
        ``None`` is :class:`~dbnoil.config.Config` ``()``.
    seed:
        GNG-U's randomness (an int or an ``np.random.Generator``); the same seed gives the
        same model bit for bit.
    refine:
        ``True`` or a dict of :func:`refine` options: refine the fitted model by regularised
        EM (:func:`fit_and_refine`); ``None``/``False``: no EM.
    world:
        Which world the expert carries: ``"auto"``, ``"config"``, ``"data"`` or a
        :class:`~dbnoil.config.WorldConfig` (see above).

    Returns
    -------
    ExpertDBN
        The fitted three-level model.

    Raises
    ------
    DataFormatError
        No demonstrations, or demonstrations in which nothing moves.
    ConfigError
        ``config`` is no :class:`~dbnoil.config.Config`, or ``world="config"`` and the
        demonstrations do not fit in ``config.world``.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    >>> expert.check_model()
    True
    """
    cfg = Config() if config is None else config
    if not isinstance(cfg, Config):
        raise ConfigError(f"config must be a dbnoil.Config, got {type(cfg).__name__}")
    _check_demonstrations(demos)
    implied = _implied_world(demos, cfg, world)
    if refine:
        return fit_and_refine(demos, config, seed, refine)
    absolute, scale = resolve_scale(cfg, demos)
    voc = fit_vocabulary(demos, absolute, seed=seed)
    D = voc.means.shape[1]
    d = D // 2
    dt = voc.dt
    A = np.zeros((D, D))
    A[:d, :d] = np.eye(d)
    B = np.vstack([dt * np.eye(d), np.eye(d)])
    inputs = voc.means[:, d:]
    offsets = inputs @ B.T
    labels = np.concatenate(voc.labels)
    lengths = np.array([len(lab) for lab in voc.labels], dtype=np.int64)
    Q = _process_noise(
        voc.generalized_states,
        labels,
        lengths,
        A,
        offsets,
        absolute.vocabulary.covariance_shrinkage,
        absolute.vocabulary.covariance_floor,
    )
    edges = np.array(sorted(voc.graph.edges), dtype=np.int64).reshape(-1, 2)
    training = TrainingRecord(
        generalized_states=voc.generalized_states,
        generalized_errors=voc.generalized_errors,
        labels=labels,
        lengths=lengths,
        counts=voc.counts,
        transition_counts=voc.transition_counts,
        dwell_time=voc.dwell_time,
        edges=edges,
    )
    M = voc.n_clusters
    ages = np.full((M, M), -1, dtype=np.int64)
    for a, b, data in voc.graph.edges(data=True):
        ages[a, b] = ages[b, a] = int(data.get("age", 0))
    online = OnlineState(
        GNGState(
            np.array(voc.nodes, dtype=float),
            ages,
            np.asarray(voc.node_errors, dtype=float),
            np.asarray(voc.node_utilities, dtype=float),
            int(voc.n_signals),
        ),
        np.asarray(voc.feature_weights, dtype=float),
        statistics(voc.generalized_states, labels, lengths, A, M),
    )
    metadata = {
        "created_by": f"dbnoil {__version__}",
        "config": {k: v for k, v in cfg.to_dict().items() if k in EXPERT_SECTIONS},
        "seed": seed if isinstance(seed, (int, type(None))) else repr(seed),
        "n_trajectories": int(lengths.size),
        "features": voc.features,
        "data_scale": scale.to_dict(),
        "world": world_dict(implied),
    }
    report = getattr(getattr(demos, "source", None), "report", None)
    if report is not None and report.projection is not None:
        # positions were longitude/latitude: results map back through this projection
        metadata["projection"] = dict(report.projection)
    return ExpertDBN(
        InitialCPD(voc.initial_probabilities),
        TransitionCPD(voc.transition_matrix),
        ClusterGaussianCPD(voc.means, voc.covariances),
        ConditionalLinearGaussianCPD(A, B, inputs, Q),
        LinearGaussianCPD(
            H=np.hstack([np.eye(d), np.zeros((d, d))]), R=absolute.filter.r * np.eye(d)
        ),
        dt=dt,
        training=training,
        metadata=metadata,
        online=online,
    )


def world_dict(world: WorldConfig) -> dict[str, Any]:
    """A world as JSON-ready metadata (as the ``world`` section of :meth:`Config.to_dict`)."""
    return json.loads(json.dumps(dataclasses.asdict(world)))


def _check_demonstrations(demos: Any) -> None:
    if not isinstance(demos, Demonstrations):
        raise DataFormatError(
            f"fit_expert needs Demonstrations, got {type(demos).__name__} "
            "(load them with dbnoil.Demonstrations.load or simulate them)"
        )
    if len(demos) == 0:
        raise DataFormatError("fit_expert needs at least one demonstration, got none")
    check_moves(demos)


def _implied_world(demos: Any, cfg: Config, world: Any) -> WorldConfig:
    """The world the expert carries (see :func:`fit_expert`)."""
    if isinstance(world, WorldConfig):
        return world
    if world == "data":
        return world_from_demonstrations(demos)
    if world not in ("auto", "config"):
        raise ConfigError(
            f"world must be 'auto', 'config', 'data' or a WorldConfig, got {world!r}"
        )
    if world_fits(cfg.world, demos):
        return cfg.world
    if world == "config":
        lo, hi = (np.concatenate(demos.positions).min(axis=0),
                  np.concatenate(demos.positions).max(axis=0))  # fmt: skip
        raise ConfigError(
            f"the demonstrations (dt = {demos.dt:g} s, positions from {lo.tolist()} to "
            f"{hi.tolist()}) do not fit in config.world (dt = {cfg.world.dt:g} s, the "
            f"{arena_words(cfg.world)} around {list(cfg.world.arena_center)})"
        )
    return world_from_demonstrations(demos)


# ------------------------------------------------------------------ EM on a model
class Refinement(NamedTuple):
    """The result of :func:`refine`.

    Attributes
    ----------
    expert:
        The refined :class:`~dbnoil.expert.dbn.ExpertDBN` (the best iterate; see ``best_iteration``).
    log_likelihood:
        ``(n + 1,)`` the training log-likelihood after ``0 .. n`` iterations (``0`` is the
        start), under the refined ``view``.
    validation_log_likelihood:
        ``(n + 1,)`` the same on the held-out sequences (empty without validation).
    best_iteration:
        The iteration returned: the best held-out log-likelihood with validation, else
        the last.
    stopped:
        Why it stopped: ``"iterations"``, ``"tol"`` or ``"validation"`` (no held-out
        improvement for ``patience`` iterations).
    n_train, n_validation:
        How many sequences were used for fitting and held out.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(12, seed=3), seed=3)
    >>> res = refine(expert, iterations=2)
    >>> res.n_train, res.n_validation, res.expert.n_clusters == expert.n_clusters
    (9, 3, True)
    """

    expert: ExpertDBN
    log_likelihood: np.ndarray
    validation_log_likelihood: np.ndarray
    best_iteration: int
    stopped: str
    n_train: int
    n_validation: int


def generalized_states_of(expert: ExpertDBN, demos: Demonstrations) -> list[np.ndarray]:
    """``demos`` as the expert sees them: one ``(T_i, 2d)`` array of generalized states per
    demonstration, through the Null Force Filter of the expert's own configuration (in the
    data's units, :func:`dbnoil.expert.online.fitted_config`).

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(10, seed=1), seed=1)
    >>> demos = dbnoil.simulate_demonstrations(2, seed=2)
    >>> [g.shape for g in generalized_states_of(expert, demos)] == [(len(z), 4) for z in demos.positions]
    True
    """
    if not isinstance(demos, Demonstrations):
        raise DataFormatError(f"demos must be Demonstrations, got {type(demos).__name__}")
    nff = NullForceFilter.from_config(fitted_config(expert.metadata), dim=demos.dim, dt=demos.dt)
    return list(nff.filter(demos).split("generalized_states"))


def _sequences_of(expert: ExpertDBN, demos: Any) -> list[np.ndarray]:
    """The generalized-state sequences to fit: the model's training sequences (``None``),
    a Demonstrations object (through the Null Force Filter of the model's configuration),
    or ``(T, D)`` arrays."""
    D = expert.means.shape[1]
    if demos is None:
        tr = expert.training
        if tr is None:
            raise ConfigError(
                "this model has no training record: pass the demonstrations (or their "
                "generalized states) to refine"
            )
        cuts = np.cumsum(np.asarray(tr.lengths))[:-1]
        return [np.asarray(x) for x in np.split(np.asarray(tr.generalized_states), cuts)]
    if isinstance(demos, Demonstrations):
        return generalized_states_of(expert, demos)
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        demos = [demos]
    if not isinstance(demos, Sequence) or isinstance(demos, (str, bytes)):
        raise DataFormatError(
            "demos must be Demonstrations, a list of (T, D) generalized-state arrays or None, "
            f"got {type(demos).__name__}"
        )
    return _as_sequences(list(demos), D)[0]


def refine(
    expert: ExpertDBN,
    demos: Any = None,
    *,
    iterations: int = 20,
    view: Literal["hmm", "switching"] = "hmm",
    regularization: Literal["map", "none"] = "map",
    validation: float | Sequence[np.ndarray] | None = 0.25,
    tol: float | None = 1e-4,
    patience: int = 2,
    seed: Any = None,
    transition_prior: float | None = None,
    covariance_shrinkage: float | None = None,
    covariance_floor: float | None = None,
    backend: Literal["numpy", "torch"] = "numpy",
    device: Any = None,
    model: Any = UNSET,
) -> Refinement:
    """Refine an expert by EM (Baum-Welch) from its current parameters.

    Parameters
    ----------
    expert:
        The start, e.g. the GNG-U model of :func:`fit_expert`.
    demos:
        :class:`~dbnoil.data.demonstrations.Demonstrations` (filtered by the model's Null Force
        Filter configuration), a list of ``(T, D)`` generalized-state sequences, or
        ``None`` for the model's own training sequences.
    iterations:
        At most this many EM iterations.
    view:
        ``"hmm"`` refines ``P(S_0)``, the transition matrix and the cluster Gaussians
        under the HMM view; ``"switching"`` refines ``P(S_0)``, the transition matrix
        and the CLG inputs and noise under the DBN given ``X~`` (see
        :mod:`dbnoil.expert.em`). ``model=``, its former name, works for one release.
    regularization:
        ``"map"``: the vocabulary's priors (``alpha``, ``kappa``, floor; override them
        with ``transition_prior``, ``covariance_shrinkage``, ``covariance_floor``).
        ``"none"``: maximum likelihood (plain Baum-Welch; pass ``validation=None`` too
        for the textbook algorithm on every sequence).
    validation:
        The held-out sequences: a fraction of ``demos`` (evenly spaced, or drawn with
        ``seed``), an explicit list, or ``None`` (fit on every sequence; stop on
        ``tol`` or ``iterations`` only). With validation, the iterate with the best
        held-out log-likelihood is returned (the start included), and EM stops after
        ``patience`` iterations without a held-out improvement.
    tol:
        Stop when the training log-likelihood rises by less than ``tol`` nats per step
        in an iteration (``None``: never).
    seed:
        Seed or Generator of a random validation split (``None``: evenly spaced).
    backend, device:
        ``"torch"`` runs the E-steps with PyTorch on ``device``
        (:mod:`dbnoil.expert._torch_backend`).

    Returns
    -------
    Refinement
        The refined expert (``metadata["refinement"]`` repeats the report) and the
        per-iteration log-likelihoods.

    Raises
    ------
    ModelError
        ``expert`` is not an :class:`~dbnoil.expert.dbn.ExpertDBN`, or EM made a
        covariance singular.
    ConfigError
        A bad option.
    DataFormatError
        Bad demonstrations.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(12, seed=3), seed=3)
    >>> refined = refine(expert, iterations=2).expert
    >>> refined.metadata["refinement"]["view"], refined.check_model()
    ('hmm', True)
    """
    if not isinstance(expert, ExpertDBN):
        raise ModelError(f"refine needs an ExpertDBN, got {type(expert).__name__}")
    view = view_of(view, model, "refine")
    cfg = expert.metadata.get("config", {})
    stored = cfg.get("vocabulary") if isinstance(cfg, dict) else None
    priors = map_priors(
        stored,
        regularization,
        {
            "transition_prior": transition_prior,
            "covariance_shrinkage": covariance_shrinkage,
            "covariance_floor": covariance_floor,
        },
    )
    seqs = _sequences_of(expert, demos)
    train, held = split_sequences(seqs, validation, seed)
    res = run_em(
        expert.params,
        train,
        held,
        view=view,
        regularization=regularization,
        priors=priors,
        iterations=iterations,
        tol=tol,
        patience=patience,
        backend=backend,
        device=device,
    )
    report = {
        "view": view,
        "regularization": regularization,
        "priors": priors,
        "iterations": res.iterations,
        "best_iteration": res.best_iteration,
        "stopped": res.stopped,
        "log_likelihood": [float(v) for v in res.log_likelihood],
        "validation_log_likelihood": [float(v) for v in res.validation_log_likelihood],
        "n_train": res.n_train,
        "n_validation": res.n_validation,
    }
    metadata = dict(expert.metadata)
    metadata["refinement"] = report
    refined = ExpertDBN(res.params, training=expert.training, metadata=metadata)
    return Refinement(
        refined,
        res.log_likelihood,
        res.validation_log_likelihood,
        res.best_iteration,
        res.stopped,
        res.n_train,
        res.n_validation,
    )


def fit_and_refine(
    demos: Demonstrations, config: Config | None, seed: SeedLike, options: Any
) -> ExpertDBN:
    """:func:`fit_expert` with ``refine=options``: GNG-U on the demonstrations not held
    out, then :func:`refine` from that vocabulary, with the held-out ones as the
    validation set (so that they are unseen by the start as well as by EM).

    ``options`` is ``True`` (the defaults of :func:`refine`) or a dict of its keyword
    arguments; ``validation`` there is the fraction of the demonstrations held out
    (default 0.25; ``None`` fits GNG-U and EM on all of them, without validation).
    """
    if options is True:
        opts: dict[str, Any] = {}
    elif isinstance(options, dict):
        opts = dict(options)
    else:
        raise ConfigError(f"refine must be True or a dict of refine() options, got {options!r}")
    if not isinstance(demos, Demonstrations):
        raise DataFormatError(f"demos must be Demonstrations, got {type(demos).__name__}")
    validation = opts.pop("validation", 0.25)
    if validation is None:
        expert = fit_expert(demos, config, seed=seed)
        return refine(expert, demos, validation=None, **opts).expert
    if isinstance(validation, (list, tuple)):
        raise ConfigError("fit_expert(refine=...) takes validation as a fraction or None")
    idx = np.arange(len(demos))
    split_seed = opts.get("seed")
    train_idx, held_idx = split_sequences(list(idx), validation, split_seed)
    train = demos.subset(np.asarray(train_idx))
    held = demos.subset(np.asarray(held_idx))
    expert = fit_expert(train, config, seed=seed)
    return refine(expert, train, validation=_sequences_of(expert, held), **opts).expert
