"""Fitting the expert DBN from demonstrations (Section II-A, III-B).

Null Force Filter -> generalized errors -> GNG-U -> vocabulary and transition matrix
(:mod:`dbnoil.expert.vocabulary`), then the conditional linear Gaussian dynamics of Fig. 1
with each cluster's process noise estimated from one-step residuals.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert.cpds import (
    ClusterGaussianCPD,
    ConditionalLinearGaussianCPD,
    InitialCPD,
    LinearGaussianCPD,
    TransitionCPD,
)
from dbnoil.expert.dbn import ExpertDBN, TrainingRecord

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil._core.seeding import SeedLike
    from dbnoil.config import Config, WorldConfig
    from dbnoil.data.demonstrations import Demonstrations

__all__ = ["EXPERT_SECTIONS", "fit_expert", "world_dict"]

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

    ``refine=True`` (or a dict of :func:`dbnoil.expert.em.refine` options) then refines the
    model by regularised EM, holding out part of the demonstrations (from GNG-U too)
    to stop on (see :func:`dbnoil.expert.em.fit_and_refine`).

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

    Raises
    ------
    DataFormatError
        No demonstrations, or demonstrations in which nothing moves.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    >>> expert.check_model()
    True
    """
    from dbnoil.config import Config
    from dbnoil.expert.vocabulary import fit_vocabulary, resolve_scale

    cfg = Config() if config is None else config
    if not isinstance(cfg, Config):
        raise ConfigError(f"config must be a dbnoil.Config, got {type(cfg).__name__}")
    _check_demonstrations(demos)
    implied = _implied_world(demos, cfg, world)
    if refine:
        from dbnoil.expert.em import fit_and_refine

        return fit_and_refine(fit_expert, demos, config, seed, refine)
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
    import dbnoil

    metadata = {
        "created_by": f"dbnoil {dbnoil.__version__}",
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
    )


def world_dict(world: WorldConfig) -> dict[str, Any]:
    """A world as JSON-ready metadata (as the ``world`` section of :meth:`Config.to_dict`)."""
    import dataclasses
    import json

    return json.loads(json.dumps(dataclasses.asdict(world)))


def _check_demonstrations(demos: Any) -> None:
    from dbnoil.data.demonstrations import Demonstrations, check_moves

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
    from dbnoil.config import WorldConfig
    from dbnoil.world.from_data import world_fits, world_from_demonstrations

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
            f"{hi.tolist()}) do not fit in config.world (dt = {cfg.world.dt:g} s, the cube of "
            f"half side {cfg.world.arena_half_size:g} around {list(cfg.world.arena_center)})"
        )
    return world_from_demonstrations(demos)
