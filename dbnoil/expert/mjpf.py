r"""The Markov Jump Particle Filter (MJPF) on the expert DBN, with its abnormality signals.

The MJPF of the paper's group (Baydoun et al. 2018, "Learning switching models for
abnormality detection for autonomous driving", FUSION) filters the switching
linear Gaussian model of :class:`~dbnoil.expert.dbn.ExpertDBN` from raw observations
``Z_{0:T-1}``. It is a Rao-Blackwellised particle filter: each particle carries a
value of the discrete cluster ``S_t`` and, conditionally on that particle's cluster
path, an exact Kalman filter ``N(mu, P)`` on the generalized state ``X~_t``.

The model (eq. (1) of :class:`~dbnoil.expert.dbn.ExpertDBN`)::

    S_0 ~ pi_0 = P(S_0),           S_{t+1} ~ T[S_t]
    X~_0 | S_0 = m ~ N(xi~_m, Sigma~_m)
    X~_{t+1} = A X~_t + B u_{S_{t+1}} + N(0, Q_{S_{t+1}})
    Z_t = H X~_t + N(0, R)

One step, for every particle ``i`` with prior weight ``w_i`` (``1/N`` after a
resampling):

1. discrete prediction: ``S_0^i ~ pi_0`` or ``S_t^i ~ T[S_{t-1}^i]``, where ``pi_0`` is
   ``P(S_0)`` by default and the cluster prior, the stationary distribution or any
   distribution with ``initial=`` (``"prior"`` for observations that start
   mid-trajectory: a fitted ``P(S_0)`` holds only the demonstrations' first clusters);
2. continuous prediction (Kalman predict with the CLG of ``S_t^i``):
   ``mu^- = A mu + B u_{S_t}``, ``P^- = A P A^T + Q_{S_t}`` (at ``t = 0`` the cluster
   prior ``N(xi~_{S_0}, Sigma~_{S_0})``);
3. Kalman update with ``z_t``: innovation ``nu = z_t - H mu^-``,
   ``S = H P^- H^T + R``, ``K = P^- H^T S^{-1}``, ``mu^+ = mu^- + K nu``,
   ``P^+ = P^- - K S K^T``;
4. weight ``w_i <- w_i N(z_t; H mu^-, S)`` (the predictive likelihood), normalised;
   ``log p(z_t | z_{0:t-1}) ~= log sum_i w_i N(z_t; H mu^-_i, S_i)``;
5. systematic resampling when ``ESS = 1 / sum_i w_i^2 < resample_threshold * N``.

With a single cluster (``M = 1``) every particle is the same Kalman filter and the
MJPF *is* that Kalman filter, exactly.

Abnormality signals (per step, as the group uses them; all ``>= 0``):

* ``innovation``: ``sum_i w_i ||z_t - H mu^-_i||``, the group's "innovation" /
  prediction error of the continuous level (the group averages
  ``|mu^- - mu^+|`` over the resampled particles); ``innovation_mahalanobis``
  the same with ``sqrt(nu^T S^{-1} nu)``, which is scale free.
* ``bhattacharyya``: ``sum_i w_i D_B(N(mu^-_i, P^-_i), N(mu^+_i, P^+_i))``, the
  distance between what a particle predicted and what it believes after seeing
  ``z_t``: the *continuous-level abnormality* (the group's CLA measures the
  Bhattacharyya distance between ``p(X~_t | X~_{t-1})`` and the evidence
  ``p(Z_t | X~_t)``; the prediction-to-posterior distance is the same message
  measured in the generalized-state space). For a linear Gaussian update it
  depends only on ``nu``, ``S`` and ``R`` (the update is informative only where
  ``H`` looks), which is how the kernel computes it::

      D_B = 1/8 [a^T G a + (G a)^T (S + R)^{-1} (G a)]
            + 1/2 [log det((S + R)/2) - 1/2 log det S - 1/2 log det R],
      a = S^{-1} nu,  G = S - R = H P^- H^T

  (matrix determinant lemma and Woodbury on ``P^+ = P^- - P^- H^T S^{-1} H P^-``);
  the numpy reference computes it from the full ``D``-dimensional Gaussians.
* ``discrete_divergence``: the Bhattacharyya distance between two discrete
  distributions over the clusters, ``-log sum_m sqrt(pi_t(m) lambda_t(m))``, where
  ``pi_t = sum_i w_{t-1,i} T[S_{t-1}^i]`` is the discrete level's *prediction*
  (``pi_0`` the initial distribution) and
  ``lambda_t(m) ∝ N(x^+_t; xi~_m, Sigma~_m)``, normalised over
  ``m``, is the *evidence* about the cluster carried by the filtered generalized
  state ``x^+_t``: the message propagated back to the discrete level. It is 0 when
  the transition model predicted the cluster the evidence points to and grows
  when the motion enters a cluster the transition matrix did not expect (the
  group's discrete-level abnormality, there a symmetrised KL divergence between
  the same two distributions; Bhattacharyya is bounded where KL is not when
  ``pi`` has zeros).

The per-particle signals are averaged with the *posterior* weights of step ``t``
(after the update, before resampling): the particles that explain ``z_t`` best
dominate, so a normal cluster switch that some particle predicted stays quiet,
while an observation that no particle explains raises every term (the group's
code takes the particle minimum of CLA for the same reason).

Implementation: the uniforms of every step (``(T, N)`` for the transitions, ``(T,)``
for the systematic resampling) are drawn by numpy up front, one independent
stream per trajectory (``SeedSequence.spawn`` through
:func:`dbnoil._core.seeding.spawn`), and passed to :func:`_mjpf_loops`, a scalar-loop
kernel compiled with ``numba.njit(cache=True)`` on first use (numba is imported
only then, never by ``import dbnoil.expert.mjpf``). The same seed therefore gives the
same bits, and trajectory ``k`` of a batch gives the same result whatever the
other trajectories are. :func:`_reference_filter` is the same algorithm as plain
numpy, vectorised over particles and looping over steps; the tests compare the
two and the benchmark times both.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dbnoil._core.seeding import SeedLike, spawn
from dbnoil._core.validation import readonly, real_array
from dbnoil._kernels.params import MJPFBuffers, MJPFData, MJPFModel
from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert.gaussian import Gaussian, bhattacharyya, gaussian_logpdf
from dbnoil.expert.inference import Initial, initial_distribution
from dbnoil.expert.params import ExpertParams, HasParams, as_params

__all__ = ["MJPFResult", "markov_jump_particle_filter"]


# ---------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MJPFResult:
    """The MJPF's output for one trajectory of ``T`` steps; arrays are read-only.

    ``M`` clusters, ``D = 2d`` generalized-state dimension, ``N`` particles. "Posterior
    weights" are the particle weights of step ``t`` after the update with ``z_t`` and
    before any resampling.

    Attributes
    ----------
    cluster_posteriors:
        ``(T, M)`` ``P(S_t = m | Z_{0:t})``: the posterior-weighted histogram of the
        particles' clusters. Rows sum to 1.
    filtered_states:
        ``(T, D)`` ``E[X~_t | Z_{0:t}]``: the posterior-weighted mean of the
        particles' updated Kalman means.
    filtered_covariances:
        ``(T, D, D)`` ``Cov[X~_t | Z_{0:t}]`` by the law of total covariance (mean of
        the particles' covariances plus the covariance of their means).
    log_likelihood:
        ``log p(Z_{0:T-1})``, the sum of :attr:`step_log_likelihood`.
    step_log_likelihood:
        ``(T,)`` ``log p(z_t | Z_{0:t-1}) ~= log sum_i w_i N(z_t; H mu^-_i, S_i)`` with
        the prior weights ``w_i`` (normalised).
    ess:
        ``(T,)`` effective sample size ``1 / sum_i w_i^2`` of the posterior weights,
        in ``[1, N]``.
    resampled:
        ``(T,)`` bool: whether the particles were resampled after step ``t``.
    innovation:
        ``(T,)`` posterior-weighted mean of ``||z_t - H mu^-_i||``: the
        continuous level's prediction error (observation units).
    innovation_mahalanobis:
        ``(T,)`` posterior-weighted mean of ``sqrt(nu_i^T S_i^{-1} nu_i)``.
    bhattacharyya:
        ``(T,)`` posterior-weighted mean Bhattacharyya distance between each
        particle's predicted ``N(mu^-, P^-)`` and updated ``N(mu^+, P^+)``
        generalized-state Gaussians: the continuous-level abnormality.
    discrete_divergence:
        ``(T,)`` ``-log sum_m sqrt(pi_t(m) lambda_t(m))``, the Bhattacharyya
        distance between the discrete prediction :attr:`cluster_predictions` and
        the cluster evidence :attr:`cluster_likelihoods`: the discrete-level
        abnormality.
    cluster_predictions:
        ``(T, M)`` ``pi_t = sum_i w_{t-1,i} T[S_{t-1}^i]`` (``pi_0`` the initial
        distribution, ``P(S_0)`` unless ``initial=`` says otherwise): the
        transition model's prediction of ``S_t`` before ``z_t``.
    cluster_likelihoods:
        ``(T, M)`` ``lambda_t(m) ∝ N(filtered_states[t]; xi~_m, Sigma~_m)``, normalised
        over ``m``.
    n_particles:
        ``N``.

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]),
    ...                                   np.stack([np.eye(4)] * 2), [[0.9, 0.1], [0.0, 1.0]])
    >>> res = model.filter_observations(model.sample(12, seed=0).observations[0], seed=1)
    >>> res.n_steps, sorted(res.signals()), bool(np.isfinite(res.log_likelihood))
    (12, ['bhattacharyya', 'discrete_divergence', 'innovation', 'innovation_mahalanobis'], True)
    """

    cluster_posteriors: np.ndarray
    filtered_states: np.ndarray
    filtered_covariances: np.ndarray
    log_likelihood: float
    step_log_likelihood: np.ndarray
    ess: np.ndarray
    resampled: np.ndarray
    innovation: np.ndarray
    innovation_mahalanobis: np.ndarray
    bhattacharyya: np.ndarray
    discrete_divergence: np.ndarray
    cluster_predictions: np.ndarray
    cluster_likelihoods: np.ndarray
    n_particles: int

    @property
    def n_steps(self) -> int:
        """``T``."""
        return int(self.step_log_likelihood.shape[0])

    @property
    def map_clusters(self) -> np.ndarray:
        """``(T,)`` the most probable cluster of each step (ties to the lowest index)."""
        return np.argmax(self.cluster_posteriors, axis=1)

    def signals(self) -> dict[str, np.ndarray]:
        """The four abnormality signals by name, each ``(T,)``."""
        return {
            "innovation": self.innovation,
            "innovation_mahalanobis": self.innovation_mahalanobis,
            "bhattacharyya": self.bhattacharyya,
            "discrete_divergence": self.discrete_divergence,
        }

    def __repr__(self) -> str:
        return (
            f"MJPFResult(T={self.n_steps}, M={self.cluster_posteriors.shape[1]}, "
            f"N={self.n_particles}, log_likelihood={self.log_likelihood:.6g})"
        )


# ---------------------------------------------------------------------------
# The public front
# ---------------------------------------------------------------------------


def markov_jump_particle_filter(
    params: ExpertParams | HasParams,
    z: np.ndarray | Sequence[np.ndarray],
    *,
    n_particles: int = 100,
    seed: SeedLike = None,
    resample_threshold: float = 0.5,
    initial: Initial = "start",
    method: Literal["fast", "reference"] = "fast",
) -> MJPFResult | list[MJPFResult]:
    """Filter observations with the Markov Jump Particle Filter (see the module docstring).

    ``method="fast"`` runs the compiled kernel (:mod:`dbnoil._kernels.mjpf`) over the
    whole batch at once; ``"reference"`` the readable numpy version, one trajectory
    and one step at a time, from the same random numbers (the same result to rounding).

    Parameters
    ----------
    params:
        The expert's :class:`~dbnoil.expert.params.ExpertParams` (``expert.params``; an
        :class:`~dbnoil.expert.dbn.ExpertDBN` is taken for its ``params``): the switching
        linear Gaussian model filtered.
    z:
        One trajectory, a ``(T, d)`` array (``T >= 1``), or a batch: a list (or
        tuple) of ``(T_k, d)`` arrays of any lengths, or a ``(n, T, d)`` array. A
        batch is filtered in one call of the compiled kernel.
    n_particles:
        ``N >= 1``, the number of particles per trajectory.
    seed:
        Seed of the random streams (see :mod:`dbnoil._core.seeding`). Trajectory ``k`` of
        a batch uses the ``k``-th stream spawned from it, so its result depends only
        on ``seed``, ``k`` and its own observations; a single trajectory uses the
        first stream (it gives the same result as at index 0 of a batch).
    resample_threshold:
        In ``[0, 1]``: resample (systematic) after step ``t`` when the effective
        sample size falls below ``resample_threshold * N``; 0 never resamples, 1
        resamples whenever the weights are not uniform.
    initial:
        The distribution ``pi_0`` the particles' first cluster ``S_0`` is drawn from
        (and the discrete prediction of step 0), resolved by
        :func:`~dbnoil.expert.inference.initial_distribution`: ``"start"`` (the default,
        the DBN's ``P(S_0)``: for observations that start where demonstrations
        start), ``"prior"`` (the clusters' training frequencies: for observations
        that start mid-trajectory, where ``P(S_0)`` is zero for most clusters),
        ``"stationary"`` (the transition matrix's stationary distribution),
        ``"uniform"``, or an explicit ``(M,)`` distribution.

    Returns
    -------
    MJPFResult or list of MJPFResult
        One :class:`MJPFResult` for a ``(T, d)`` array; a list of them, in order,
        for a batch.

    Raises
    ------
    DataFormatError
        ``z`` is not ``(T, d)`` (or a batch of them), is empty, or holds NaN or
        infinite values; the message names the trajectory and the sample.
    ConfigError
        ``n_particles`` or ``resample_threshold`` is out of range, or ``initial`` is
        not a known name or a valid distribution over the clusters.
    ModelError
        ``params`` is not an expert's parameters.

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> means = np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]])
    >>> model = ExpertDBN.from_parameters(means, np.stack([np.eye(4)] * 2), [[0.9, 0.1], [0.0, 1.0]])
    >>> z = model.sample(20, seed=0).observations[0]
    >>> res = markov_jump_particle_filter(model.params, z, n_particles=50, seed=1)
    >>> res.cluster_posteriors.shape, bool(np.allclose(res.cluster_posteriors.sum(1), 1))
    ((20, 2), True)
    >>> float(res.innovation_mahalanobis.max()) < 10  # a normal trajectory: no abnormality
    True
    """
    p = as_params(params)
    if method not in ("fast", "reference"):
        raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")
    n = _check_particles(n_particles)
    threshold = _check_threshold(resample_threshold)
    model = _model_arrays(p, initial)
    trajs, single = _as_batch(z, model["d"])
    lengths = np.array([len(zk) for zk in trajs], dtype=np.int64)
    u_trans, u_res = _draw_uniforms(seed, lengths, n)
    if method == "fast":
        out = _run_kernel(model, trajs, lengths, u_trans, u_res, threshold, _compiled_kernel())
    else:
        out = [
            _reference_filter(p, zk, ut, ur, threshold, initial)
            for zk, ut, ur in zip(trajs, u_trans, u_res, strict=True)
        ]
    return out[0] if single else out


# ---------------------------------------------------------------------------
# Validation and preparation
# ---------------------------------------------------------------------------


def _check_particles(n_particles: Any) -> int:
    if isinstance(n_particles, (bool, np.bool_)) or not isinstance(n_particles, (int, np.integer)):
        raise ConfigError(f"n_particles must be a positive integer, got {n_particles!r}")
    if n_particles < 1:
        raise ConfigError(f"n_particles must be a positive integer, got {n_particles}")
    return int(n_particles)


def _check_threshold(threshold: Any) -> float:
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(
        threshold, (int, float, np.integer, np.floating)
    ):
        raise ConfigError(f"resample_threshold must be a number in [0, 1], got {threshold!r}")
    value = float(threshold)
    if not (0.0 <= value <= 1.0):
        raise ConfigError(f"resample_threshold must lie in [0, 1], got {threshold!r}")
    return value


def _as_trajectory(zk: Any, d: int, k: int | None) -> np.ndarray:
    def refuse(message: str) -> DataFormatError:
        return DataFormatError(
            f"observations must be numeric (T, {d}) arrays ({message})", trajectory=k, field="z"
        )

    arr = np.array(real_array(zk, "z", refuse), dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != d:
        hint = (
            " (a list is a batch: pass one trajectory as a (T, d) numpy array)"
            if k is not None
            else ""
        )
        raise DataFormatError(
            f"observations must be (T, {d}), got shape {arr.shape}{hint}", trajectory=k, field="z"
        )
    if arr.shape[0] < 1:
        raise DataFormatError(
            "observations must have at least one step (T >= 1)", trajectory=k, field="z"
        )
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise DataFormatError(
            "observations contain NaN or infinite values",
            trajectory=k,
            row=int(np.argmax(bad)),
            field="z",
        )
    return np.ascontiguousarray(arr)


def _as_batch(z: Any, d: int) -> tuple[list[np.ndarray], bool]:
    """``z`` as a list of ``(T_k, d)`` float arrays, and whether it was a single trajectory."""
    if isinstance(z, (list, tuple)):
        if len(z) == 0:
            raise DataFormatError("the batch of observation sequences is empty", field="z")
        return [_as_trajectory(zk, d, k) for k, zk in enumerate(z)], False
    if isinstance(z, np.ndarray) and z.ndim == 3:
        if z.shape[0] == 0:
            raise DataFormatError("the batch of observation sequences is empty", field="z")
        return [_as_trajectory(zk, d, k) for k, zk in enumerate(z)], False
    return [_as_trajectory(z, d, None)], True


def _cdf(p: np.ndarray) -> np.ndarray:
    """Cumulative rows of ``p`` for inverse-CDF sampling: exactly 1 from each row's
    last positive entry on, so zero-probability trailing states are never drawn."""
    p = np.atleast_2d(np.asarray(p, dtype=np.float64))
    c = np.cumsum(p, axis=1)
    c /= c[:, -1:]
    M = p.shape[1]
    last = M - 1 - np.argmax(p[:, ::-1] > 0, axis=1)
    c[np.arange(M)[None, :] >= last[:, None]] = 1.0
    return c


def _nonzeros(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(a)
    return (
        np.ascontiguousarray(rows, dtype=np.int64),
        np.ascontiguousarray(cols, dtype=np.int64),
        np.ascontiguousarray(a[rows, cols], dtype=np.float64),
    )


def _c(a: np.ndarray) -> np.ndarray:
    """A writable C-contiguous float64 copy (one compiled signature for the kernel)."""
    return np.array(a, dtype=np.float64, order="C", copy=True)


def _model_arrays(params: ExpertParams | HasParams, initial: Initial = "start") -> dict[str, Any]:
    """The model's parameters as the kernel wants them, with ``initial`` resolved to ``pi_0``."""
    p = as_params(params)
    init_prob = initial_distribution(initial, p)
    means = _c(p.means)
    covs = _c(p.covariances)
    A = _c(p.A)
    H = _c(p.H)
    R = _c(p.R)
    try:
        cov_chol = _c(np.linalg.cholesky(covs))
        logdet_R = float(2.0 * np.log(np.diag(np.linalg.cholesky(R))).sum())
    except np.linalg.LinAlgError:  # pragma: no cover - check_model rules this out
        raise ModelError("a cluster covariance or R is not positive definite") from None
    a_r, a_c, a_v = _nonzeros(A)
    h_r, h_c, h_v = _nonzeros(H)
    return {
        "d": int(H.shape[0]),
        "init_prob": _c(init_prob),
        "init_cdf": _c(_cdf(init_prob)[0]),
        "trans": _c(p.transition),
        "trans_cdf": _c(_cdf(p.transition)),
        "means": means,
        "covs": covs,
        "cov_chol": cov_chol,
        "cov_logdet": _c(2.0 * np.log(np.diagonal(cov_chol, axis1=1, axis2=2)).sum(axis=1)),
        "A": A,
        "a_r": a_r,
        "a_c": a_c,
        "a_v": a_v,
        "offsets": _c(p.offsets),
        "noise": _c(p.noise),
        "H": H,
        "h_r": h_r,
        "h_c": h_c,
        "h_v": h_v,
        "R": R,
        "logdet_R": float(logdet_R),
    }


def _draw_uniforms(
    seed: SeedLike, lengths: np.ndarray, n_particles: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per trajectory ``k``, from the ``k``-th stream spawned from ``seed``: the
    ``(T_k, N)`` transition uniforms, then the ``(T_k,)`` resampling uniforms."""
    gens = spawn(seed, len(lengths))
    u_trans, u_res = [], []
    for g, T in zip(gens, lengths, strict=True):
        u_trans.append(g.random((int(T), n_particles)))
        u_res.append(g.random(int(T)))
    return u_trans, u_res



def _run_kernel(
    model: dict[str, Any],
    trajs: list[np.ndarray],
    lengths: np.ndarray,
    u_trans: list[np.ndarray],
    u_res: list[np.ndarray],
    threshold: float,
    kernel: Callable[..., None],
) -> list[MJPFResult]:
    """Concatenate the batch, run ``kernel`` once, split the outputs per trajectory."""
    starts = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(lengths, out=starts[1:])
    total = int(starts[-1])
    N = u_trans[0].shape[1]
    M, D = model["means"].shape
    z_all = np.ascontiguousarray(np.concatenate(trajs, axis=0), dtype=np.float64)
    ut = np.ascontiguousarray(np.concatenate(u_trans, axis=0), dtype=np.float64)
    ur = np.ascontiguousarray(np.concatenate(u_res), dtype=np.float64)
    out = {
        "post": np.zeros((total, M)),
        "pred": np.zeros((total, M)),
        "lam": np.zeros((total, M)),
        "fs": np.zeros((total, D)),
        "fc": np.zeros((total, D, D)),
        "sll": np.zeros(total),
        "ess": np.zeros(total),
        "resampled": np.zeros(total, dtype=np.bool_),
        "innov": np.zeros(total),
        "maha": np.zeros(total),
        "bhat": np.zeros(total),
        "ddiv": np.zeros(total),
    }
    data = MJPFData(z_all, starts, ut, ur, float(threshold))
    params = MJPFModel(**{f: model[f] for f in MJPFModel._fields})
    kernel(data, params, MJPFBuffers(**out))
    for arr in out.values():
        readonly(arr)
    results = []
    for k in range(len(lengths)):
        sl = slice(int(starts[k]), int(starts[k + 1]))
        results.append(_make_result({key: arr[sl] for key, arr in out.items()}, N))
    return results


def _make_result(a: dict[str, np.ndarray], n_particles: int) -> MJPFResult:
    return MJPFResult(
        cluster_posteriors=a["post"],
        filtered_states=a["fs"],
        filtered_covariances=a["fc"],
        log_likelihood=float(np.sum(a["sll"])),
        step_log_likelihood=a["sll"],
        ess=a["ess"],
        resampled=a["resampled"],
        innovation=a["innov"],
        innovation_mahalanobis=a["maha"],
        bhattacharyya=a["bhat"],
        discrete_divergence=a["ddiv"],
        cluster_predictions=a["pred"],
        cluster_likelihoods=a["lam"],
        n_particles=int(n_particles),
    )


def _compiled_kernel() -> Callable[..., None]:
    """The compiled kernel (:func:`dbnoil._kernels.mjpf.mjpf_loops`); numba is imported there."""
    from dbnoil._kernels import mjpf as _mjpf_kernel

    return _mjpf_kernel.mjpf_loops


# ---------------------------------------------------------------------------
# The reference: the same algorithm as plain numpy, vectorised over particles
# ---------------------------------------------------------------------------


def _reference_filter(
    params: ExpertParams,
    z: np.ndarray,
    u_trans: np.ndarray,
    u_res: np.ndarray,
    resample_threshold: float = 0.5,
    initial: Initial = "start",
) -> MJPFResult:
    """The MJPF for one ``(T, d)`` trajectory as readable numpy, one step at a time.

    Takes the uniforms of :func:`_draw_uniforms` (``(T, N)`` and ``(T,)``) and uses
    the same inverse-CDF and systematic-resampling rules as the kernel, so it gives
    the kernel's result to rounding; the Bhattacharyya distance here comes from the
    full ``D``-dimensional Gaussians (:func:`dbnoil.expert.gaussian.bhattacharyya`), an
    independent check of the kernel's closed form.
    """
    mdl = _model_arrays(params, initial)
    z = _as_trajectory(z, mdl["d"], None)
    T_len, N = u_trans.shape
    M, D = mdl["means"].shape
    A, H, R = mdl["A"], mdl["H"], mdl["R"]
    out = {
        "post": np.zeros((T_len, M)),
        "pred": np.zeros((T_len, M)),
        "lam": np.zeros((T_len, M)),
        "fs": np.zeros((T_len, D)),
        "fc": np.zeros((T_len, D, D)),
        "sll": np.zeros(T_len),
        "ess": np.zeros(T_len),
        "resampled": np.zeros(T_len, dtype=bool),
        "innov": np.zeros(T_len),
        "maha": np.zeros(T_len),
        "bhat": np.zeros(T_len),
        "ddiv": np.zeros(T_len),
    }
    w = np.full(N, 1.0 / N)
    s_prev = np.zeros(N, dtype=np.int64)
    mu = np.zeros((N, D))
    P = np.zeros((N, D, D))
    for t in range(T_len):
        u = u_trans[t]
        if t == 0:
            pi = mdl["init_prob"].copy()
            s = np.minimum((mdl["init_cdf"][None, :] <= u[:, None]).sum(1), M - 1)
            mp = mdl["means"][s]
            Pp = mdl["covs"][s]
        else:
            pi = np.bincount(s_prev, weights=w, minlength=M) @ mdl["trans"]
            s = np.minimum((mdl["trans_cdf"][s_prev] <= u[:, None]).sum(1), M - 1)
            mp = mu @ A.T + mdl["offsets"][s]
            Pp = A @ P @ A.T + mdl["noise"][s]
        Pp = 0.5 * (Pp + np.swapaxes(Pp, 1, 2))
        zp = mp @ H.T
        nu = z[t] - zp
        PHt = Pp @ H.T
        S = H @ PHt + R
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        K = np.linalg.solve(S, np.swapaxes(PHt, 1, 2)).swapaxes(1, 2)
        mu_u = mp + np.einsum("nij,nj->ni", K, nu)
        P_u = Pp - K @ np.swapaxes(PHt, 1, 2)
        P_u = 0.5 * (P_u + np.swapaxes(P_u, 1, 2))
        loglik = gaussian_logpdf(z[t], zp, S)
        p_maha = np.sqrt(np.einsum("ni,ni->n", nu, np.linalg.solve(S, nu[:, :, None])[:, :, 0]))
        p_bhat = np.maximum(bhattacharyya(Gaussian(mp, Pp), Gaussian(mu_u, P_u)), 0.0)
        with np.errstate(divide="ignore"):
            logw = np.log(w) + loglik
        c = logw.max()
        ew = np.exp(logw - c)
        out["sll"][t] = c + np.log(ew.sum())
        w = ew / ew.sum()
        out["pred"][t] = pi
        out["post"][t] = np.bincount(s, weights=w, minlength=M)
        mean = w @ mu_u
        dev = mu_u - mean
        out["fs"][t] = mean
        out["fc"][t] = np.einsum("n,nij->ij", w, P_u) + np.einsum("n,ni,nj->ij", w, dev, dev)
        e = float(np.clip(1.0 / np.sum(w * w), 1.0, N))
        out["ess"][t] = e
        out["innov"][t] = w @ np.linalg.norm(nu, axis=1)
        out["maha"][t] = w @ p_maha
        out["bhat"][t] = w @ p_bhat
        logl = gaussian_logpdf(mean[None, :], mdl["means"], mdl["covs"])
        loglam = logl - logl.max()
        loglam -= np.log(np.exp(loglam).sum())
        out["lam"][t] = np.exp(loglam)
        pos = pi > 0
        terms = 0.5 * (np.log(pi[pos]) + loglam[pos])
        tm = terms.max()
        out["ddiv"][t] = max(0.0, -(tm + np.log(np.exp(terms - tm).sum())))
        if e < resample_threshold * N:
            out["resampled"][t] = True
            positions = (np.arange(N) + u_res[t]) / N
            idx = np.minimum(np.searchsorted(np.cumsum(w), positions, side="left"), N - 1)
            s_prev, mu, P = s[idx], mu_u[idx], P_u[idx]
            w = np.full(N, 1.0 / N)
        else:
            s_prev, mu, P = s, mu_u, P_u
    for arr in out.values():
        readonly(arr)
    return _make_result(out, N)
