r"""The Markov Jump Particle Filter (MJPF) on the expert DBN, with its abnormality signals.

The MJPF of the paper's group (Baydoun et al. 2018, "Learning switching models for
abnormality detection for autonomous driving", FUSION) filters the switching
linear Gaussian model of :class:`~dbnoil.dbn.ExpertDBN` from raw observations
``Z_{0:T-1}``. It is a Rao-Blackwellised particle filter: each particle carries a
value of the discrete cluster ``S_t`` and, conditionally on that particle's cluster
path, an exact Kalman filter ``N(mu, P)`` on the generalized state ``X~_t``.

The model (eq. 1 of :class:`~dbnoil.dbn.ExpertDBN`)::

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
:func:`dbnoil.seeding.spawn`), and passed to :func:`_mjpf_loops`, a scalar-loop
kernel compiled with ``numba.njit(cache=True)`` on first use (numba is imported
only then, never by ``import dbnoil.mjpf``). The same seed therefore gives the
same bits, and trajectory ``k`` of a batch gives the same result whatever the
other trajectories are. :func:`_reference_filter` is the same algorithm as plain
numpy, vectorised over particles and looping over steps; the tests compare the
two and the benchmark times both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.seeding import SeedLike, spawn

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.dbn import ExpertDBN

__all__ = ["MJPFResult", "markov_jump_particle_filter"]

_LOG_2PI = math.log(2.0 * math.pi)
_LOG_2 = math.log(2.0)
_TINY = 1e-300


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
    expert: ExpertDBN,
    z: np.ndarray | Sequence[np.ndarray],
    *,
    n_particles: int = 100,
    seed: SeedLike = None,
    resample_threshold: float = 0.5,
    initial: str | np.ndarray = "model",
) -> MJPFResult | list[MJPFResult]:
    """Filter observations with the Markov Jump Particle Filter (see the module docstring).

    Parameters
    ----------
    expert:
        The expert DBN whose switching linear Gaussian model is filtered.
    z:
        One trajectory, a ``(T, d)`` array (``T >= 1``), or a batch: a list (or
        tuple) of ``(T_k, d)`` arrays of any lengths, or a ``(n, T, d)`` array. A
        batch is filtered in one call of the compiled kernel.
    n_particles:
        ``N >= 1``, the number of particles per trajectory.
    seed:
        Seed of the random streams (see :mod:`dbnoil.seeding`). Trajectory ``k`` of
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
        :meth:`~dbnoil.dbn.ExpertDBN.initial_distribution`: ``"model"`` (the default,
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
        ``expert`` is not an :class:`~dbnoil.dbn.ExpertDBN`.

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.dbn import ExpertDBN
    >>> means = np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]])
    >>> model = ExpertDBN.from_parameters(means, np.stack([np.eye(4)] * 2), [[0.9, 0.1], [0.0, 1.0]])
    >>> z = model.sample(20, seed=0).observations[0]
    >>> res = markov_jump_particle_filter(model, z, n_particles=50, seed=1)
    >>> res.cluster_posteriors.shape, bool(np.allclose(res.cluster_posteriors.sum(1), 1))
    ((20, 2), True)
    """
    # duck-typed, so that this module needs no import of dbnoil.dbn (which calls it)
    if not all(hasattr(expert, a) for a in ("dynamics", "observation", "initial_distribution")):
        raise ModelError(f"expert must be an ExpertDBN, got {type(expert).__name__}")
    n = _check_particles(n_particles)
    threshold = _check_threshold(resample_threshold)
    model = _model_arrays(expert, initial)
    trajs, single = _as_batch(z, model["d"])
    lengths = np.array([len(zk) for zk in trajs], dtype=np.int64)
    u_trans, u_res = _draw_uniforms(seed, lengths, n)
    out = _run_kernel(model, trajs, lengths, u_trans, u_res, threshold, _compiled_kernel())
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
    from dbnoil.inference import _real_array

    def refuse(message: str) -> DataFormatError:
        return DataFormatError(
            f"observations must be numeric (T, {d}) arrays ({message})", trajectory=k, field="z"
        )

    arr = np.array(_real_array(zk, "z", refuse), dtype=np.float64)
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


def _model_arrays(expert: ExpertDBN, initial: str | np.ndarray = "model") -> dict[str, Any]:
    """The model's parameters as the kernel wants them, with ``initial`` resolved to ``pi_0``."""
    init_prob = expert.initial_distribution(initial)
    means = _c(expert.means)
    covs = _c(expert.covariances)
    A = _c(expert.dynamics.A)
    H = _c(expert.observation.H)
    R = _c(expert.observation.R)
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
        "trans": _c(expert.transition_matrix),
        "trans_cdf": _c(_cdf(expert.transition_matrix)),
        "means": means,
        "covs": covs,
        "cov_chol": cov_chol,
        "cov_logdet": _c(2.0 * np.log(np.diagonal(cov_chol, axis1=1, axis2=2)).sum(axis=1)),
        "A": A,
        "a_r": a_r,
        "a_c": a_c,
        "a_v": a_v,
        "offsets": _c(expert.dynamics.offsets),
        "noise": _c(expert.dynamics.noise),
        "H": H,
        "h_r": h_r,
        "h_c": h_c,
        "h_v": h_v,
        "R": R,
        "logdet_R": logdet_R,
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


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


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
    kernel(
        z_all,
        starts,
        ut,
        ur,
        model["init_prob"],
        model["init_cdf"],
        model["trans"],
        model["trans_cdf"],
        model["means"],
        model["covs"],
        model["cov_chol"],
        model["cov_logdet"],
        model["a_r"],
        model["a_c"],
        model["a_v"],
        model["offsets"],
        model["noise"],
        model["h_r"],
        model["h_c"],
        model["h_v"],
        model["R"],
        float(model["logdet_R"]),
        float(threshold),
        out["post"],
        out["pred"],
        out["lam"],
        out["fs"],
        out["fc"],
        out["sll"],
        out["ess"],
        out["resampled"],
        out["innov"],
        out["maha"],
        out["bhat"],
        out["ddiv"],
    )
    for arr in out.values():
        _readonly(arr)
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


# ---------------------------------------------------------------------------
# The kernel: scalar loops over preallocated arrays, compiled with numba on first use.
# The helpers are plain Python here; _compiled_kernel() rebinds them to their
# compiled versions before compiling the kernel (so the kernel also runs, slowly,
# as Python).
# ---------------------------------------------------------------------------


def _cholesky(a, L):
    """Lower Cholesky factor of the leading ``n x n`` of ``a`` into ``L``; returns ``log det a``.

    A non-positive pivot (not positive definite to rounding) is floored at 1e-300.
    """
    n = a.shape[0]
    logdet = 0.0
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s < _TINY:
            s = _TINY
        ljj = math.sqrt(s)
        L[j, j] = ljj
        logdet += math.log(s)
        for i in range(j + 1, n):
            s2 = a[i, j]
            for k in range(j):
                s2 -= L[i, k] * L[j, k]
            L[i, j] = s2 / ljj
        for i in range(j):
            L[i, j] = 0.0
    return logdet


def _solve_lower(L, b, out):
    """``out = L^{-1} b`` (``out`` may be ``b``)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]


def _solve_upper_t(L, b, out):
    """``out = L^{-T} b`` (``out`` may be ``b``)."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


def _mjpf_loops(
    z,
    starts,
    u_trans,
    u_res,
    init_prob,
    init_cdf,
    trans,
    trans_cdf,
    means,
    covs,
    cov_chol,
    cov_logdet,
    a_r,
    a_c,
    a_v,
    offsets,
    noise,
    h_r,
    h_c,
    h_v,
    R,
    logdet_R,
    threshold,
    post,
    pred,
    lam,
    fs,
    fc,
    sll,
    ess,
    resampled,
    innov,
    maha,
    bhat,
    ddiv,
):
    """The MJPF over every trajectory of the batch; writes into the output arrays.

    ``z`` is the batch concatenated, trajectory ``k`` being rows
    ``starts[k]:starts[k+1]``; ``A`` and ``H`` come as their non-zero entries
    ``(row, col, value)``.
    """
    n_traj = starts.shape[0] - 1
    N = u_trans.shape[1]
    M = means.shape[0]
    D = means.shape[1]
    d = R.shape[0]
    n_a = a_r.shape[0]
    n_h = h_r.shape[0]
    inv_n = 1.0 / N
    # particle state: cluster, Kalman mean and covariance (before / after step t)
    s_prev = np.zeros(N, dtype=np.int64)
    s_new = np.zeros(N, dtype=np.int64)
    mu = np.zeros((N, D))
    P = np.zeros((N, D, D))
    mu_u = np.zeros((N, D))
    P_u = np.zeros((N, D, D))
    w = np.zeros(N)
    logw = np.zeros(N)
    p_innov = np.zeros(N)
    p_maha = np.zeros(N)
    p_bhat = np.zeros(N)
    idx = np.zeros(N, dtype=np.int64)
    # work buffers
    mp = np.zeros(D)
    Pp = np.zeros((D, D))
    AP = np.zeros((D, D))
    PHt = np.zeros((D, d))
    K = np.zeros((D, d))
    S = np.zeros((d, d))
    Ls = np.zeros((d, d))
    SR = np.zeros((d, d))
    Lsr = np.zeros((d, d))
    y = np.zeros(d)
    av = np.zeros(d)
    gv = np.zeros(d)
    tmpd = np.zeros(d)
    hist = np.zeros(M)
    logl = np.zeros(M)
    xm = np.zeros(D)
    dev = np.zeros(D)
    for k in range(n_traj):
        t0 = starts[k]
        t1 = starts[k + 1]
        for i in range(N):
            w[i] = inv_n
        for t in range(t0, t1):
            first = t == t0
            # ---- discrete prediction pi_t
            if first:
                for m in range(M):
                    pred[t, m] = init_prob[m]
            else:
                for m in range(M):
                    hist[m] = 0.0
                    pred[t, m] = 0.0
                for i in range(N):
                    hist[s_prev[i]] += w[i]
                for m in range(M):
                    hm = hist[m]
                    if hm > 0.0:
                        for j in range(M):
                            pred[t, j] += hm * trans[m, j]
            # ---- every particle: sample S_t, Kalman predict and update
            for i in range(N):
                u = u_trans[t, i]
                if first:
                    si = np.searchsorted(init_cdf, u, side="right")
                else:
                    si = np.searchsorted(trans_cdf[s_prev[i]], u, side="right")
                if si >= M:
                    si = M - 1
                s_new[i] = si
                if first:
                    for r in range(D):
                        mp[r] = means[si, r]
                        for j in range(D):
                            Pp[r, j] = covs[si, r, j]
                else:
                    for r in range(D):
                        mp[r] = offsets[si, r]
                        for j in range(D):
                            AP[r, j] = 0.0
                            Pp[r, j] = noise[si, r, j]
                    for q in range(n_a):
                        r = a_r[q]
                        c = a_c[q]
                        v = a_v[q]
                        mp[r] += v * mu[i, c]
                        for j in range(D):
                            AP[r, j] += v * P[i, c, j]
                    for q in range(n_a):
                        r = a_r[q]
                        c = a_c[q]
                        v = a_v[q]
                        for j in range(D):
                            Pp[j, r] += v * AP[j, c]
                    for r in range(D):
                        for j in range(r + 1, D):
                            x = 0.5 * (Pp[r, j] + Pp[j, r])
                            Pp[r, j] = x
                            Pp[j, r] = x
                # innovation y = z - H mp, PHt = Pp H^T, S = H Pp H^T + R
                for r in range(d):
                    y[r] = z[t, r]
                    for j in range(D):
                        PHt[j, r] = 0.0
                    for j in range(d):
                        S[r, j] = R[r, j]
                for q in range(n_h):
                    r = h_r[q]
                    c = h_c[q]
                    v = h_v[q]
                    y[r] -= v * mp[c]
                    for j in range(D):
                        PHt[j, r] += v * Pp[j, c]
                for q in range(n_h):
                    r = h_r[q]
                    c = h_c[q]
                    v = h_v[q]
                    for j in range(d):
                        S[r, j] += v * PHt[c, j]
                for r in range(d):
                    for j in range(r + 1, d):
                        x = 0.5 * (S[r, j] + S[j, r])
                        S[r, j] = x
                        S[j, r] = x
                logdet_S = _cholesky(S, Ls)
                _solve_lower(Ls, y, tmpd)
                maha2 = 0.0
                ynorm2 = 0.0
                for r in range(d):
                    maha2 += tmpd[r] * tmpd[r]
                    ynorm2 += y[r] * y[r]
                _solve_upper_t(Ls, tmpd, av)  # av = S^{-1} y
                loglik = -0.5 * (maha2 + logdet_S + d * _LOG_2PI)
                # K = PHt S^{-1} (row j solves S k_j = PHt[j]); mu+ = mp + K y
                for j in range(D):
                    for r in range(d):
                        tmpd[r] = PHt[j, r]
                    _solve_lower(Ls, tmpd, tmpd)
                    _solve_upper_t(Ls, tmpd, tmpd)
                    x = mp[j]
                    for r in range(d):
                        K[j, r] = tmpd[r]
                        x += PHt[j, r] * av[r]
                    mu_u[i, j] = x
                # P+ = Pp - K PHt^T (symmetric by construction, kept exactly symmetric)
                for j in range(D):
                    for l2 in range(j, D):
                        x = Pp[j, l2]
                        for r in range(d):
                            x -= K[j, r] * PHt[l2, r]
                        P_u[i, j, l2] = x
                        P_u[i, l2, j] = x
                # Bhattacharyya(N(mp, Pp), N(mu+, P+)) from y, S, R (module docstring)
                for r in range(d):
                    x = 0.0
                    for j in range(d):
                        x += (S[r, j] - R[r, j]) * av[j]
                        SR[r, j] = S[r, j] + R[r, j]
                    gv[r] = x
                q1 = 0.0
                for r in range(d):
                    q1 += av[r] * gv[r]
                logdet_SR = _cholesky(SR, Lsr)
                _solve_lower(Lsr, gv, tmpd)
                q2 = 0.0
                for r in range(d):
                    q2 += tmpd[r] * tmpd[r]
                bh = 0.125 * (q1 + q2) + 0.5 * (
                    logdet_SR - d * _LOG_2 - 0.5 * logdet_S - 0.5 * logdet_R
                )
                p_bhat[i] = bh if bh > 0.0 else 0.0
                p_innov[i] = math.sqrt(ynorm2)
                p_maha[i] = math.sqrt(maha2)
                logw[i] = (math.log(w[i]) if w[i] > 0.0 else -np.inf) + loglik
            # ---- weights and the likelihood increment
            cmax = -np.inf
            for i in range(N):
                if logw[i] > cmax:
                    cmax = logw[i]
            if cmax == -np.inf:  # z_t overflowed every likelihood: keep the prior weights
                sll[t] = -np.inf
            else:
                tot = 0.0
                for i in range(N):
                    x = math.exp(logw[i] - cmax)
                    w[i] = x
                    tot += x
                sll[t] = cmax + math.log(tot)
                for i in range(N):
                    w[i] /= tot
            # ---- posterior statistics and signals
            for m in range(M):
                post[t, m] = 0.0
            for r in range(D):
                fs[t, r] = 0.0
                for j in range(D):
                    fc[t, r, j] = 0.0
            sumsq = 0.0
            e_innov = 0.0
            e_maha = 0.0
            e_bhat = 0.0
            for i in range(N):
                wi = w[i]
                post[t, s_new[i]] += wi
                sumsq += wi * wi
                e_innov += wi * p_innov[i]
                e_maha += wi * p_maha[i]
                e_bhat += wi * p_bhat[i]
                for r in range(D):
                    fs[t, r] += wi * mu_u[i, r]
            for i in range(N):
                wi = w[i]
                if wi == 0.0:
                    continue
                for r in range(D):
                    dev[r] = mu_u[i, r] - fs[t, r]
                for r in range(D):
                    for j in range(r, D):
                        fc[t, r, j] += wi * (P_u[i, r, j] + dev[r] * dev[j])
            for r in range(D):
                for j in range(r + 1, D):
                    fc[t, j, r] = fc[t, r, j]
            e = 1.0 / sumsq
            if e > N:
                e = float(N)
            if e < 1.0:
                e = 1.0
            ess[t] = e
            innov[t] = e_innov
            maha[t] = e_maha
            bhat[t] = e_bhat
            # ---- cluster evidence lambda_t and the discrete divergence
            lmax = -np.inf
            for m in range(M):
                for r in range(D):
                    xm[r] = fs[t, r] - means[m, r]
                _solve_lower(cov_chol[m], xm, xm)
                q = 0.0
                for r in range(D):
                    q += xm[r] * xm[r]
                lm = -0.5 * (q + cov_logdet[m] + D * _LOG_2PI)
                if not lm > -np.inf:  # overflow far from every cluster: no evidence
                    lm = -1e300
                logl[m] = lm
                if lm > lmax:
                    lmax = lm
            tot = 0.0
            for m in range(M):
                x = math.exp(logl[m] - lmax)
                lam[t, m] = x
                tot += x
            log_tot = math.log(tot)
            for m in range(M):
                lam[t, m] /= tot
            bmax = -np.inf
            for m in range(M):
                if pred[t, m] > 0.0:
                    hist[m] = 0.5 * (math.log(pred[t, m]) + logl[m] - lmax - log_tot)
                    if hist[m] > bmax:
                        bmax = hist[m]
                else:
                    hist[m] = -np.inf
            tot = 0.0
            for m in range(M):
                if pred[t, m] > 0.0:
                    tot += math.exp(hist[m] - bmax)
            dd = -(bmax + math.log(tot))
            ddiv[t] = dd if dd > 0.0 else 0.0
            # ---- resampling (systematic) or carry over
            if e < threshold * N:
                resampled[t] = True
                j = 0
                cw = w[0]
                for kk in range(N):
                    pos = (kk + u_res[t]) * inv_n
                    while pos > cw and j < N - 1:
                        j += 1
                        cw += w[j]
                    idx[kk] = j
                for kk in range(N):
                    src = idx[kk]
                    s_prev[kk] = s_new[src]
                    for r in range(D):
                        mu[kk, r] = mu_u[src, r]
                        for j2 in range(D):
                            P[kk, r, j2] = P_u[src, r, j2]
                    w[kk] = inv_n
            else:
                resampled[t] = False
                for kk in range(N):
                    s_prev[kk] = s_new[kk]
                    for r in range(D):
                        mu[kk, r] = mu_u[kk, r]
                        for j2 in range(D):
                            P[kk, r, j2] = P_u[kk, r, j2]


_KERNEL: Callable[..., None] | None = None


def _compiled_kernel() -> Callable[..., None]:
    """:func:`_mjpf_loops` compiled with ``numba.njit(cache=True)``; numba is imported here."""
    global _KERNEL, _cholesky, _solve_lower, _solve_upper_t
    if _KERNEL is None:
        try:
            import numba
        except ImportError as exc:  # pragma: no cover - numba is a hard dependency
            raise ImportError("dbnoil.mjpf needs numba for its kernel: pip install numba") from exc
        # the kernel resolves these globals when it is compiled
        _cholesky = numba.njit(cache=True)(_cholesky)
        _solve_lower = numba.njit(cache=True)(_solve_lower)
        _solve_upper_t = numba.njit(cache=True)(_solve_upper_t)
        _KERNEL = numba.njit(cache=True)(_mjpf_loops)
    return _KERNEL


# ---------------------------------------------------------------------------
# The reference: the same algorithm as plain numpy, vectorised over particles
# ---------------------------------------------------------------------------


def _reference_filter(
    expert: ExpertDBN,
    z: np.ndarray,
    u_trans: np.ndarray,
    u_res: np.ndarray,
    resample_threshold: float = 0.5,
    initial: str | np.ndarray = "model",
) -> MJPFResult:
    """The MJPF for one ``(T, d)`` trajectory as readable numpy, one step at a time.

    Takes the uniforms of :func:`_draw_uniforms` (``(T, N)`` and ``(T,)``) and uses
    the same inverse-CDF and systematic-resampling rules as the kernel, so it gives
    the kernel's result to rounding; the Bhattacharyya distance here comes from the
    full ``D``-dimensional Gaussians (:func:`dbnoil.gaussian.bhattacharyya`), an
    independent check of the kernel's closed form.
    """
    from dbnoil.gaussian import Gaussian, bhattacharyya, gaussian_logpdf

    mdl = _model_arrays(expert, initial)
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
        _readonly(arr)
    return _make_result(out, N)
