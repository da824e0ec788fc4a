r"""EM refinement of the expert DBN (Baum-Welch), from the GNG-U vocabulary.

The vocabulary of Section II-A is fitted by clustering (GNG-U) and counting; EM then
climbs the likelihood of the demonstrations from that start. :func:`run_em`, a pure
function of an :class:`~dbnoil.expert.params.ExpertParams` and the generalized-state
sequences (:func:`dbnoil.expert.fitting.refine` is its front on a model), alternates

* **E-step**: forward-backward (:mod:`dbnoil.expert.sequence`) on every training sequence,
  giving ``gamma_t(m) = P(S_t = m | X~)`` and the expected transition counts
  ``xi(i, j) = sum_t P(S_t = i, S_{t+1} = j | X~)``;
* **M-step** in closed form:

  - ``P(S_0 = m) = (sum_seq gamma_0(m) + alpha) / (n_seq + M alpha)``;
  - ``T_ij = (xi(i, j) + alpha) / (sum_j xi(i, j) + M alpha)`` (a row with no expected
    transition keeps its old value);
  - ``view="hmm"`` (the HMM view): the cluster Gaussians, ``xi~_m = sum_t gamma_t(m)
    X~_t / N_m`` and ``Sigma~_m = (S_m + kappa C_pool) / (N_m + kappa) + floor I`` with
    ``S_m`` the weighted scatter and ``C_pool = sum_m S_m / N``;
  - ``view="switching"`` (the DBN of Fig. 1 given ``X~``): the CLG layer by weighted
    regressions of the residuals ``r_t = X~_t - A X~_{t-1}`` on ``B``:
    ``u_m = (B^T Q_m^{-1} B)^{-1} B^T Q_m^{-1} r̄_m`` (generalised least squares with the
    current ``Q_m``; ``r̄_m`` the ``gamma``-weighted mean residual), then ``Q_m`` the
    weighted residual scatter about ``B u_m``, shrunk like the cluster covariances
    (``kappa`` pseudo-residuals of the pooled scatter, plus ``floor I``). ``A`` and ``B``
    (the kinematics: the position integrates the velocity) and the cluster Gaussians
    (which the learner's costs read, and which enter this likelihood only at
    ``t = 0``) are kept. Each conditional maximisation raises the expected
    complete-data log-likelihood, so this is an ECM algorithm: the likelihood never
    decreases.

``regularization="map"`` (the default) mirrors the vocabulary's own regularisation
(:mod:`dbnoil.expert.vocabulary`): the Dirichlet smoothing ``alpha`` of the transition
counts and the covariance shrinkage ``kappa`` and floor, read from the model's
configuration (``metadata["config"]["vocabulary"]``, :func:`map_priors`), with ``kappa`` at least
:data:`MAP_MIN_SHRINKAGE` (10 pseudo-steps of the pooled covariance), so that EM
maximises the posterior under those priors; and it holds out part of the demonstrations
(``validation``) and returns the iterate with the best held-out log-likelihood,
*including the start*, so the result is never worse on held-out data than the GNG-U
model. ``regularization="none"`` is plain maximum-likelihood Baum-Welch (``alpha = 0``,
``kappa = 0``, no floor).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil._core.seeding import as_generator
from dbnoil._core.validation import int_at_least
from dbnoil.config import VocabularyConfig
from dbnoil.errors import ConfigError, ModelError
from dbnoil.expert._deprecation import warn
from dbnoil.expert._sequence_base import (
    BACKENDS,
    VIEWS,
    _as_sequences,
    _check_choice,
    _chunks,
    _emissions_of,
    _pad,
)
from dbnoil.expert.hmm import forward_backward
from dbnoil.expert.params import ExpertParams
from dbnoil.expert.sequence import BATCH_ELEMENTS, log_likelihood

__all__ = [
    "MAP_MIN_SHRINKAGE",
    "REGULARIZATIONS",
    "EMResult",
    "SufficientStatistics",
    "expected_statistics",
    "map_priors",
    "maximization",
    "run_em",
    "split_sequences",
]

Regularization = Literal["map", "none"]
#: The choices of ``regularization=``.
REGULARIZATIONS = ("map", "none")
#: The least covariance shrinkage ``kappa`` (pseudo-steps) of ``regularization="map"``.
#: The vocabulary's default of 2 lets EM overfit (one of three held-out tests in
#: ``notebooks/02`` lost 80 nats); 10 gained on every one (+148 to +175 nats for 20
#: held-out demonstrations under the HMM view, +66 to +116 under the switching model).
MAP_MIN_SHRINKAGE = 10.0

#: The names that moved to :mod:`dbnoil.expert.fitting` (EM on a model, not on its parameters).
_MOVED = ("refine", "Refinement", "fit_and_refine")


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        import importlib

        warn(
            f"dbnoil.expert.em.{name} is deprecated: it lives in dbnoil.expert.fitting "
            "(run_em is EM on an ExpertParams)",
        )
        return getattr(importlib.import_module("dbnoil.expert.fitting"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class SufficientStatistics(NamedTuple):
    """What one E-step collects over the training sequences (``M`` clusters, ``D = 2d``).

    Attributes
    ----------
    log_likelihood:
        ``sum_seq log p(X~_seq)`` under the current parameters.
    first:
        ``(M,)`` ``sum_seq gamma_0``.
    transitions:
        ``(M, M)`` ``sum_seq sum_t xi_t``.
    weights:
        ``(M,)`` ``N_m = sum gamma_t(m)`` over the steps the emission M-step uses (every
        step for ``"hmm"``, the steps ``t >= 1`` for ``"switching"``).
    sums:
        ``(M, D)`` ``sum gamma_t(m) y_t``, ``y_t`` = the centred state (``"hmm"``) or the
        residual ``X~_t - A X~_{t-1}`` (``"switching"``).
    squares:
        ``(M, D, D)`` ``sum gamma_t(m) y_t y_t^T``.
    occupancy:
        ``(M,)`` ``sum gamma_t(m)`` over every step (the new cluster prior).
    n_sequences, n_steps:
        How many sequences and steps.
    """

    log_likelihood: float
    first: np.ndarray
    transitions: np.ndarray
    weights: np.ndarray
    sums: np.ndarray
    squares: np.ndarray
    occupancy: np.ndarray
    n_sequences: int
    n_steps: int


class EMResult(NamedTuple):
    """The result of :func:`run_em`.

    Attributes
    ----------
    params:
        The best iterate's parameters (see ``best_iteration``), its cluster prior the
        clusters' expected occupancy.
    log_likelihood:
        ``(n + 1,)`` the training log-likelihood after ``0 .. n`` iterations (``0`` is the
        start), under the refined ``view``.
    validation_log_likelihood:
        ``(n + 1,)`` the same on the held-out sequences (empty without validation).
    best_iteration:
        The iteration returned: the best held-out log-likelihood with validation, else
        the last.
    iterations:
        How many M-steps ran.
    stopped:
        Why it stopped: ``"iterations"``, ``"tol"`` or ``"validation"`` (no held-out
        improvement for ``patience`` iterations).
    n_train, n_validation:
        How many sequences were used for fitting and held out.
    """

    params: ExpertParams
    log_likelihood: np.ndarray
    validation_log_likelihood: np.ndarray
    best_iteration: int
    iterations: int
    stopped: str
    n_train: int
    n_validation: int


# ------------------------------------------------------------------ inputs
def split_sequences(
    seqs: list[Any], validation: Any, seed: Any
) -> tuple[list[Any], list[Any]]:
    """Training and held-out sequences. ``validation`` is ``None``/``0`` (no split), a
    fraction in ``(0, 1)`` of the sequences (held out evenly spaced, or at random when a
    ``seed`` is given), or an explicit list of held-out sequences."""
    if validation is None or (isinstance(validation, (int, float)) and validation == 0):
        return seqs, []
    if isinstance(validation, (list, tuple)):
        return seqs, list(validation)
    if isinstance(validation, bool) or not isinstance(validation, (int, float)):
        raise ConfigError(
            f"validation must be a fraction in [0, 1), a list of sequences or None, "
            f"got {validation!r}"
        )
    frac = float(validation)
    if not 0 < frac < 1:
        raise ConfigError(f"validation must be a fraction in [0, 1), got {validation!r}")
    n = len(seqs)
    k = max(1, round(frac * n))
    if n - k < 1:
        raise ConfigError(
            f"validation={validation!r} of {n} sequence(s) leaves none to fit: pass more "
            "sequences or validation=None"
        )
    if seed is None:
        held = np.unique(np.floor((np.arange(k) + 0.5) * n / k).astype(int))
    else:
        held = np.sort(as_generator(seed).permutation(n)[:k])
    mask = np.zeros(n, dtype=bool)
    mask[held] = True
    return [s for s, h in zip(seqs, mask, strict=True) if not h], [
        s for s, h in zip(seqs, mask, strict=True) if h
    ]


def map_priors(
    vocabulary: Mapping[str, Any] | None,
    regularization: Regularization,
    overrides: Mapping[str, float | None] | None = None,
) -> dict[str, float]:
    """The priors of the M-step: ``transition_prior`` (``alpha``), ``covariance_shrinkage``
    (``kappa``) and ``covariance_floor``.

    ``"map"``: those of the vocabulary's configuration ``vocabulary`` (a model's
    ``metadata["config"]["vocabulary"]``; the defaults of
    :class:`~dbnoil.config.VocabularyConfig` for what it lacks), with ``kappa`` at least
    :data:`MAP_MIN_SHRINKAGE`; ``"none"``: all 0 (maximum likelihood). ``overrides``
    replace any of them (non-negative numbers; ``None`` keeps it).

    >>> map_priors(None, "map")["covariance_shrinkage"]
    10.0
    """
    if regularization == "none":
        base = {"transition_prior": 0.0, "covariance_shrinkage": 0.0, "covariance_floor": 0.0}
    else:
        voc = VocabularyConfig()
        stored = vocabulary if isinstance(vocabulary, Mapping) else {}
        base = {
            "transition_prior": float(stored.get("transition_smoothing", voc.transition_smoothing)),
            "covariance_shrinkage": max(
                MAP_MIN_SHRINKAGE,
                float(stored.get("covariance_shrinkage", voc.covariance_shrinkage)),
            ),
            "covariance_floor": float(stored.get("covariance_floor", voc.covariance_floor)),
        }
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value < 0
        ):
            raise ConfigError(f"{key} must be a non-negative number, got {value!r}")
        base[key] = float(value)
    return base


# ------------------------------------------------------------------ E-step
def expected_statistics(
    params: ExpertParams, seqs: list[np.ndarray], view: str, center: np.ndarray
) -> SufficientStatistics:
    """One E-step (numpy): forward-backward on every sequence, in padded batches, from
    the first step's distribution ``params.initial``."""
    M, D = np.shape(params.means)
    L_all = _emissions_of(params, seqs, view)
    lengths = np.array([len(x) for x in seqs])
    A = np.asarray(params.A, dtype=float)
    ll = 0.0
    first = np.zeros(M)
    trans = np.zeros((M, M))
    w = np.zeros(M)
    sums = np.zeros((M, D))
    squares = np.zeros((M, D * D))
    occ = np.zeros(M)
    for idx in _chunks(lengths, 3 * M + D * D, BATCH_ELEMENTS):
        L, valid = _pad([L_all[i] for i in idx])
        fb = forward_backward(params.initial, params.transition, L, valid, idx, transitions=True)
        ll += float(fb["log_c"].sum())
        gamma = fb["gamma"] * valid[:, :, None]
        first += gamma[:, 0].sum(axis=0)
        trans += fb["xi"]
        occ += gamma.sum(axis=(0, 1))
        Y, _ = _pad([seqs[i] for i in idx])  # (B, T, D)
        if view == "hmm":
            g, y = gamma.reshape(-1, M), (Y - center).reshape(-1, D)
        else:
            R = Y[:, 1:] - Y[:, :-1] @ A.T
            g, y = gamma[:, 1:].reshape(-1, M), R.reshape(-1, D)
        w += g.sum(axis=0)
        sums += g.T @ y
        squares += g.T @ (y[:, :, None] * y[:, None, :]).reshape(-1, D * D)
    return SufficientStatistics(
        ll, first, trans, w, sums, squares.reshape(M, D, D), occ, len(seqs), int(lengths.sum())
    )


# ------------------------------------------------------------------ M-step
def _shrunk(scatter: np.ndarray, n: np.ndarray, kappa: float, floor: float) -> np.ndarray:
    """``(S_m + kappa C_pool) / (n_m + kappa) + floor I`` (the vocabulary's rule, with
    expected counts); ``kappa = floor = 0`` is the maximum-likelihood ``S_m / n_m``."""
    D = scatter.shape[1]
    pooled = scatter.sum(axis=0) / max(float(n.sum()), 1e-300)
    cov = (scatter + kappa * pooled[None]) / (n[:, None, None] + kappa)
    cov = cov + floor * np.eye(D)[None]
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def _check_pd(covs: np.ndarray, what: str, regularization: str) -> None:
    try:
        np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        bad = [m for m in range(len(covs)) if np.linalg.eigvalsh(covs[m]).min() <= 0]
        hint = (
            " (plain EM collapsed a cluster onto too few steps: use regularization='map')"
            if regularization == "none"
            else " (raise covariance_shrinkage or covariance_floor)"
        )
        raise ModelError(f"EM made the {what} of cluster(s) {bad[:5]} singular{hint}") from None


def maximization(
    stats: SufficientStatistics,
    params: ExpertParams,
    view: str,
    center: np.ndarray,
    priors: Mapping[str, float],
    regularization: str,
) -> ExpertParams:
    """One closed-form M-step (see the module docstring): the new parameters.

    ``"hmm"`` changes ``initial``, ``transition``, ``means`` and ``covariances``;
    ``"switching"`` changes ``initial``, ``transition``, the CLG ``inputs`` and ``noise``
    (a cluster without expected steps keeps its values)."""
    M = np.shape(params.means)[0]
    alpha = priors["transition_prior"]
    kappa, floor = priors["covariance_shrinkage"], priors["covariance_floor"]
    p0 = (stats.first + alpha) / (stats.n_sequences + M * alpha)
    counts = stats.transitions + alpha
    rows = counts.sum(axis=1)
    T = np.array(params.transition, dtype=float)
    ok = rows > 0
    T[ok] = counts[ok] / rows[ok, None]
    used = stats.weights > 1e-12 * max(float(stats.weights.max()), 1e-300)
    n = np.where(used, stats.weights, 1.0)
    mean_y = stats.sums / n[:, None]
    if view == "hmm":
        scatter = stats.squares - n[:, None, None] * mean_y[:, :, None] * mean_y[:, None, :]
        scatter[~used] = 0.0
        covs = _shrunk(scatter, np.where(used, stats.weights, 0.0), kappa, floor)
        means = np.where(used[:, None], mean_y + center, params.means)
        covs = np.where(used[:, None, None], covs, params.covariances)
        _check_pd(covs, "covariance", regularization)
        return params._replace(initial=p0, transition=T, means=means, covariances=covs)
    # switching: GLS of the mean residual on B with the current Q_m, then Q_m about B u_m
    Bm = np.asarray(params.B, dtype=float)
    Qinv = np.linalg.inv(params.noise)
    lhs = np.einsum("dk,mde,el->mkl", Bm, Qinv, Bm)
    rhs = np.einsum("dk,mde,me->mk", Bm, Qinv, mean_y)
    u = np.linalg.solve(lhs, rhs[..., None])[..., 0]  # (M, k)
    c = u @ Bm.T  # (M, D) the new offsets B u_m
    s = stats.sums
    scatter = (
        stats.squares
        - c[:, :, None] * s[:, None, :]
        - s[:, :, None] * c[:, None, :]
        + stats.weights[:, None, None] * c[:, :, None] * c[:, None, :]
    )
    scatter[~used] = 0.0
    Q = _shrunk(scatter, np.where(used, stats.weights, 0.0), kappa, floor)
    Q = np.where(used[:, None, None], Q, params.noise)
    u = np.where(used[:, None], u, params.inputs)
    _check_pd(Q, "process noise", regularization)
    return params._replace(initial=p0, transition=T, inputs=u, noise=Q)


# ------------------------------------------------------------------ the loop
def run_em(
    params: ExpertParams,
    train: Sequence[np.ndarray],
    held: Sequence[np.ndarray] = (),
    *,
    view: Literal["hmm", "switching"] = "hmm",
    regularization: Regularization = "map",
    priors: Mapping[str, float] | None = None,
    iterations: int = 20,
    tol: float | None = 1e-4,
    patience: int = 2,
    backend: Literal["numpy", "torch"] = "numpy",
    device: Any = None,
) -> EMResult:
    """EM (Baum-Welch) from ``params`` on the generalized-state sequences ``train``.

    Parameters
    ----------
    params:
        The start (``expert.params``); its ``initial`` is the first step's distribution.
    train:
        ``(T, D)`` generalized-state sequences to fit.
    held:
        Held-out sequences: with any, the iterate with the best held-out
        log-likelihood is returned (the start included), and EM stops after
        ``patience`` iterations without a held-out improvement.
    view:
        ``"hmm"`` refines ``P(S_0)``, the transition matrix and the cluster Gaussians
        under the HMM view; ``"switching"`` refines ``P(S_0)``, the transition matrix
        and the CLG inputs and noise under the DBN given ``X~`` (the module docstring).
    regularization:
        ``"map"`` or ``"none"``: checked against ``priors`` only in the hint of a
        singular covariance.
    priors:
        The M-step's ``transition_prior``, ``covariance_shrinkage`` and
        ``covariance_floor`` (:func:`map_priors`; by default those of ``"map"`` with the
        default vocabulary).
    iterations:
        At most this many EM iterations.
    tol:
        Stop when the training log-likelihood rises by less than ``tol`` nats per step
        in an iteration (``None``: never).
    backend, device:
        ``"torch"`` runs the E-steps with PyTorch on ``device``
        (:mod:`dbnoil.expert._torch_backend`).

    Returns
    -------
    EMResult
        The best parameters and the per-iteration log-likelihoods.

    Raises
    ------
    ConfigError
        An unknown ``view``, ``regularization`` or ``backend``, or a bad number.
    ModelError
        An M-step made a covariance singular.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(12, seed=3), seed=3)
    >>> seqs = expert.training.split()
    >>> res = run_em(expert.params, seqs[:9], seqs[9:], iterations=3)
    >>> bool(res.validation_log_likelihood[res.best_iteration] >= res.validation_log_likelihood[0])
    True
    """
    _check_choice(view, "view", VIEWS)
    _check_choice(regularization, "regularization", REGULARIZATIONS)
    _check_choice(backend, "backend", BACKENDS)
    iterations = int_at_least("iterations", iterations, 0)
    patience = int_at_least("patience", patience, 1)
    if tol is not None and (
        isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol)
    ):
        raise ConfigError(f"tol must be a finite number or None, got {tol!r}")
    priors = dict(map_priors(None, regularization) if priors is None else priors)
    D = np.shape(params.means)[1]
    train = _as_sequences(list(train), D)[0]
    held = _as_sequences(list(held), D)[0] if len(held) else []
    center = np.asarray(params.means).mean(axis=0)
    n_steps = sum(len(x) for x in train)

    if backend == "torch":
        from dbnoil.expert import _torch_backend

        def estep(p: ExpertParams) -> SufficientStatistics:
            return SufficientStatistics(
                *_torch_backend.expected_statistics(p, train, view, center, device=device)
            )

        def held_ll(p: ExpertParams) -> float:
            return float(sum(_torch_backend.run(p, held, view, "loglik", device=device)))
    else:
        if device is not None:
            raise ConfigError("device= is an option of backend='torch'")

        def estep(p: ExpertParams) -> SufficientStatistics:
            return expected_statistics(p, train, view, center)

        def held_ll(p: ExpertParams) -> float:
            return float(sum(log_likelihood(p, held, view=view)))  # type: ignore[arg-type]

    history: list[float] = []
    val_history: list[float] = []
    iterates: list[tuple[ExpertParams, np.ndarray]] = []
    best = 0
    stopped = "iterations"
    it = 0
    while True:
        stats = estep(params)
        history.append(stats.log_likelihood)
        iterates.append((params, stats.occupancy))
        if held:
            val_history.append(held_ll(params))
            if val_history[-1] > val_history[best]:
                best = it
            elif it - best >= patience:
                stopped = "validation"
                break
        else:
            best = it
        if it == iterations:
            break
        if tol is not None and it > 0 and (history[-1] - history[-2]) < tol * n_steps:
            stopped = "tol"
            break
        params = maximization(stats, params, view, center, priors, regularization)
        it += 1
    p_best, occ_best = iterates[best]  # every iterate is small: all are kept
    if occ_best.sum() > 0:
        p_best = p_best._replace(cluster_prior=occ_best / occ_best.sum())
    return EMResult(
        p_best,
        np.array(history),
        np.array(val_history),
        best,
        it,
        stopped,
        len(train),
        len(held),
    )
