r"""EM refinement of the expert DBN (Baum-Welch), from the GNG-U vocabulary.

The vocabulary of Section II-A is fitted by clustering (GNG-U) and counting; EM then
climbs the likelihood of the demonstrations from that start. :func:`refine` alternates

* **E-step**: forward-backward (:mod:`dbnoil.expert.sequence`) on every training sequence,
  giving ``gamma_t(m) = P(S_t = m | X~)`` and the expected transition counts
  ``xi(i, j) = sum_t P(S_t = i, S_{t+1} = j | X~)``;
* **M-step** in closed form:

  - ``P(S_0 = m) = (sum_seq gamma_0(m) + alpha) / (n_seq + M alpha)``;
  - ``T_ij = (xi(i, j) + alpha) / (sum_j xi(i, j) + M alpha)`` (a row with no expected
    transition keeps its old value);
  - ``model="hmm"`` (the HMM view): the cluster Gaussians, ``xi~_m = sum_t gamma_t(m)
    X~_t / N_m`` and ``Sigma~_m = (S_m + kappa C_pool) / (N_m + kappa) + floor I`` with
    ``S_m`` the weighted scatter and ``C_pool = sum_m S_m / N``;
  - ``model="switching"`` (the DBN of Fig. 1 given ``X~``): the CLG layer by weighted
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
configuration (``metadata["config"]["vocabulary"]``), with ``kappa`` at least
:data:`MAP_MIN_SHRINKAGE` (10 pseudo-steps of the pooled covariance), so that EM
maximises the posterior under those priors; and it holds out part of the demonstrations
(``validation``) and returns the iterate with the best held-out log-likelihood,
*including the start*, so the result is never worse on held-out data than the GNG-U
model. ``regularization="none"`` is plain maximum-likelihood Baum-Welch (``alpha = 0``,
``kappa = 0``, no floor).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert._sequence_base import (
    BACKENDS,
    MODELS,
    SequenceParams,
    _as_sequences,
    _check_choice,
    _chunks,
    _emissions_of,
    _pad,
)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.expert.dbn import ExpertDBN

__all__ = ["REGULARIZATIONS", "Refinement", "SufficientStatistics", "refine"]

#: The choices of ``regularization=``.
REGULARIZATIONS = ("map", "none")
#: The least covariance shrinkage ``kappa`` (pseudo-steps) of ``regularization="map"``.
#: The vocabulary's default of 2 lets EM overfit (one of three held-out tests in
#: ``notebooks/02`` lost 80 nats); 10 gained on every one (+148 to +175 nats for 20
#: held-out demonstrations under the HMM view, +66 to +116 under the switching model).
MAP_MIN_SHRINKAGE = 10.0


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


class Refinement(NamedTuple):
    """The result of :func:`refine`.

    Attributes
    ----------
    expert:
        The refined :class:`~dbnoil.expert.dbn.ExpertDBN` (the best iterate; see ``best_iteration``).
    log_likelihood:
        ``(n + 1,)`` the training log-likelihood after ``0 .. n`` iterations (``0`` is the
        start), under the refined ``model``.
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
    """

    expert: ExpertDBN
    log_likelihood: np.ndarray
    validation_log_likelihood: np.ndarray
    best_iteration: int
    stopped: str
    n_train: int
    n_validation: int


# ------------------------------------------------------------------ inputs
def _is_expert(obj: Any) -> bool:
    """Whether ``obj`` is an :class:`~dbnoil.expert.dbn.ExpertDBN` (by its CPDs: this module does
    not import :mod:`dbnoil.expert.dbn`, which imports it)."""
    return all(
        hasattr(obj, name)
        for name in ("initial", "transition", "emission", "dynamics", "observation", "metadata")
    ) and callable(getattr(obj, "initial_distribution", None))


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
    from dbnoil.data.demonstrations import Demonstrations

    if isinstance(demos, Demonstrations):
        from dbnoil.config import Config
        from dbnoil.expert.filtering import NullForceFilter

        cfg_dict = expert.metadata.get("config")
        cfg = Config.from_dict(cfg_dict) if isinstance(cfg_dict, dict) else Config()
        nff = NullForceFilter.from_config(cfg, dim=demos.dim, dt=demos.dt)
        return list(nff.filter(demos).split("generalized_states"))
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        demos = [demos]
    if not isinstance(demos, Sequence) or isinstance(demos, (str, bytes)):
        raise DataFormatError(
            "demos must be Demonstrations, a list of (T, D) generalized-state arrays or None, "
            f"got {type(demos).__name__}"
        )
    return _as_sequences(list(demos), D)[0]


def _split(
    seqs: list[np.ndarray], validation: Any, seed: Any
) -> tuple[list[np.ndarray], list[np.ndarray]]:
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
        from dbnoil._core.seeding import as_generator

        held = np.sort(as_generator(seed).permutation(n)[:k])
    mask = np.zeros(n, dtype=bool)
    mask[held] = True
    return [s for s, h in zip(seqs, mask, strict=True) if not h], [
        s for s, h in zip(seqs, mask, strict=True) if h
    ]


def _priors(expert: ExpertDBN, regularization: str, overrides: dict[str, Any]) -> dict[str, float]:
    if regularization == "none":
        base = {"transition_prior": 0.0, "covariance_shrinkage": 0.0, "covariance_floor": 0.0}
    else:
        from dbnoil.config import VocabularyConfig

        voc = VocabularyConfig()
        cfg = expert.metadata.get("config", {})
        stored = cfg.get("vocabulary", {}) if isinstance(cfg, dict) else {}
        base = {
            "transition_prior": float(stored.get("transition_smoothing", voc.transition_smoothing)),
            "covariance_shrinkage": max(
                MAP_MIN_SHRINKAGE,
                float(stored.get("covariance_shrinkage", voc.covariance_shrinkage)),
            ),
            "covariance_floor": float(stored.get("covariance_floor", voc.covariance_floor)),
        }
    for key, value in overrides.items():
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
    params: SequenceParams, seqs: list[np.ndarray], model: str, center: np.ndarray
) -> SufficientStatistics:
    """One E-step (numpy): forward-backward on every sequence, in padded batches."""
    from dbnoil.expert import sequence

    M, D = np.shape(params.means)
    L_all = _emissions_of(params, seqs, model)
    lengths = np.array([len(x) for x in seqs])
    A = np.asarray(params.A, dtype=float)
    ll = 0.0
    first = np.zeros(M)
    trans = np.zeros((M, M))
    w = np.zeros(M)
    sums = np.zeros((M, D))
    squares = np.zeros((M, D * D))
    occ = np.zeros(M)
    for idx in _chunks(lengths, 3 * M + D * D, sequence._BATCH_ELEMENTS):
        L, valid = _pad([L_all[i] for i in idx])
        fb = sequence._forward_backward(
            params.initial, params.transition, L, valid, idx, transitions=True
        )
        ll += float(fb["log_c"].sum())
        gamma = fb["gamma"] * valid[:, :, None]
        first += gamma[:, 0].sum(axis=0)
        trans += fb["xi"]
        occ += gamma.sum(axis=(0, 1))
        Y, _ = _pad([seqs[i] for i in idx])  # (B, T, D)
        if model == "hmm":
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
    params: SequenceParams,
    model: str,
    center: np.ndarray,
    B_input: np.ndarray,
    priors: dict[str, float],
    regularization: str,
) -> tuple[SequenceParams, np.ndarray | None]:
    """One closed-form M-step (see the module docstring); returns the new parameters and,
    for ``"switching"``, the new CLG inputs ``u_m (M, k)``."""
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
    if model == "hmm":
        scatter = stats.squares - n[:, None, None] * mean_y[:, :, None] * mean_y[:, None, :]
        scatter[~used] = 0.0
        covs = _shrunk(scatter, np.where(used, stats.weights, 0.0), kappa, floor)
        means = np.where(used[:, None], mean_y + center, params.means)
        covs = np.where(used[:, None, None], covs, params.covariances)
        _check_pd(covs, "covariance", regularization)
        return params._replace(initial=p0, transition=T, means=means, covariances=covs), None
    # switching: GLS of the mean residual on B with the current Q_m, then Q_m about B u_m
    Bm = B_input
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
    c = np.where(used[:, None], c, params.offsets)
    _check_pd(Q, "process noise", regularization)
    return params._replace(initial=p0, transition=T, offsets=c, noise=Q), u


# ------------------------------------------------------------------ the loop
def refine(
    expert: ExpertDBN,
    demos: Any = None,
    *,
    iterations: int = 20,
    model: Literal["hmm", "switching"] = "hmm",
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
) -> Refinement:
    """Refine an expert by EM (Baum-Welch) from its current parameters.

    Parameters
    ----------
    expert:
        The start, e.g. the GNG-U model of :func:`dbnoil.fit_expert`.
    demos:
        :class:`~dbnoil.data.demonstrations.Demonstrations` (filtered by the model's Null Force
        Filter configuration), a list of ``(T, D)`` generalized-state sequences, or
        ``None`` for the model's own training sequences.
    iterations:
        At most this many EM iterations.
    model:
        ``"hmm"`` refines ``P(S_0)``, the transition matrix and the cluster Gaussians
        under the HMM view; ``"switching"`` refines ``P(S_0)``, the transition matrix
        and the CLG inputs and noise under the DBN given ``X~`` (see the module
        docstring).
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
    """
    from dbnoil.expert.cpds import (
        ClusterGaussianCPD,
        ConditionalLinearGaussianCPD,
        InitialCPD,
        TransitionCPD,
    )
    from dbnoil.expert.inference import _check_int
    from dbnoil.expert.sequence import log_likelihood, params_from_model

    if not _is_expert(expert):
        raise ModelError(f"refine needs an ExpertDBN, got {type(expert).__name__}")
    _check_choice(model, "model", MODELS)
    _check_choice(regularization, "regularization", REGULARIZATIONS)
    _check_choice(backend, "backend", BACKENDS)
    iterations = _check_int(iterations, "iterations", 0)
    patience = _check_int(patience, "patience", 1)
    if tol is not None and (
        isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol)
    ):
        raise ConfigError(f"tol must be a finite number or None, got {tol!r}")
    priors = _priors(
        expert,
        regularization,
        {
            "transition_prior": transition_prior,
            "covariance_shrinkage": covariance_shrinkage,
            "covariance_floor": covariance_floor,
        },
    )
    seqs = _sequences_of(expert, demos)
    train, held = _split(seqs, validation, seed)
    held = _as_sequences(held, expert.means.shape[1])[0] if held else []
    params = params_from_model(expert, "model")
    center = np.asarray(params.means).mean(axis=0)
    B_input = np.asarray(expert.dynamics.B)
    inputs = np.asarray(expert.dynamics.inputs)
    n_steps = sum(len(x) for x in train)

    if backend == "torch":
        from dbnoil.expert import _torch_backend

        def estep(p: SequenceParams) -> SufficientStatistics:
            return SufficientStatistics(
                *_torch_backend.expected_statistics(p, train, model, center, device=device)
            )

        def held_ll(p: SequenceParams) -> float:
            return float(sum(_torch_backend.run(p, held, model, "loglik", device=device)))
    else:
        if device is not None:
            raise ConfigError("device= is an option of backend='torch'")

        def estep(p: SequenceParams) -> SufficientStatistics:
            return expected_statistics(p, train, model, center)

        def held_ll(p: SequenceParams) -> float:
            return float(sum(log_likelihood(p, held, model=model)))  # type: ignore[arg-type]

    history: list[float] = []
    val_history: list[float] = []
    iterates: list[tuple[SequenceParams, np.ndarray, np.ndarray]] = []
    best = 0
    stopped = "iterations"
    it = 0
    while True:
        stats = estep(params)
        history.append(stats.log_likelihood)
        iterates.append((params, inputs, stats.occupancy))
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
        params, new_inputs = maximization(
            stats, params, model, center, B_input, priors, regularization
        )
        if new_inputs is not None:
            inputs = new_inputs
        it += 1
    p_best, u_best, occ_best = iterates[best]  # every iterate is small: all are kept
    dyn = expert.dynamics
    dynamics = (
        ConditionalLinearGaussianCPD(dyn.A, dyn.B, u_best, p_best.noise)
        if model == "switching"
        else dyn
    )
    occ = occ_best / occ_best.sum() if occ_best.sum() > 0 else None
    report = {
        "model": model,
        "regularization": regularization,
        "priors": priors,
        "iterations": it,
        "best_iteration": best,
        "stopped": stopped,
        "log_likelihood": [float(v) for v in history],
        "validation_log_likelihood": [float(v) for v in val_history],
        "n_train": len(train),
        "n_validation": len(held),
    }
    metadata = dict(expert.metadata)
    metadata["refinement"] = report
    refined = type(expert)(
        InitialCPD(p_best.initial),
        TransitionCPD(p_best.transition),
        ClusterGaussianCPD(p_best.means, p_best.covariances),
        dynamics,
        expert.observation,
        dt=expert.dt,
        cluster_prior=occ,
        training=expert.training,
        metadata=metadata,
    )
    return Refinement(
        refined,
        np.array(history),
        np.array(val_history),
        best,
        stopped,
        len(train),
        len(held),
    )


def fit_and_refine(fit: Any, demos: Any, config: Any, seed: Any, options: Any) -> ExpertDBN:
    """:func:`dbnoil.fit_expert` with ``refine=options``: GNG-U on the demonstrations not
    held out, then :func:`refine` from that vocabulary, with the held-out ones as the
    validation set (so that they are unseen by the start as well as by EM).

    ``fit`` is :func:`dbnoil.expert.fitting.fit_expert` without ``refine`` (passed in, so that
    this module does not import :mod:`dbnoil.expert.fitting`, which imports it). ``options`` is
    ``True`` (the defaults of :func:`refine`) or a dict of its keyword
    arguments; ``validation`` there is the fraction of the demonstrations held out
    (default 0.25; ``None`` fits GNG-U and EM on all of them, without validation).
    """
    from dbnoil.data.demonstrations import Demonstrations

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
        expert = fit(demos, config, seed=seed)
        return refine(expert, demos, validation=None, **opts).expert
    if isinstance(validation, (list, tuple)):
        raise ConfigError("fit_expert(refine=...) takes validation as a fraction or None")
    idx = np.arange(len(demos))
    split_seed = opts.get("seed")
    train_idx, held_idx = _split(list(idx), validation, split_seed)
    train = demos.subset(np.asarray(train_idx))
    held = demos.subset(np.asarray(held_idx))
    expert = fit(train, config, seed=seed)
    return refine(expert, train, validation=_sequences_of(expert, held), **opts).expert
