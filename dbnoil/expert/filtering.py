"""The Null Force Filter (eqs. (1)-(3) of the paper).

The Null Force Filter (NFF) is a Kalman filter on the generalized state
``X~ = [X, Xdot]`` (position and velocity, ``2d`` numbers) whose dynamics assume
*static equilibrium*: no force acts, the position stays and no velocity is
predicted,

.. math::

    Z_t = H X~_t + v_t,\\quad v_t \\sim N(0, R)          \\quad (1)

    X~_t = A X~_{t-1} + w_t,\\quad w_t \\sim N(0, Q)      \\quad (2)

with ``A = [[I_d, 0], [0, 0]]`` and ``H = [I_d, 0_d]``. Its innovations

.. math::

    \\upsilon_t = Z_t - H X~_{t|t-1}                     \\quad (3)

are the motion that the null-force model failed to predict. The paper writes
eq. (3) with ``H^{-1}``; for ``H = [I 0]`` the pseudo-inverse is ``H^T``, which only
pads the innovation with zeros, so the innovation is returned in observation space.

The *generalized states* take the filtered positions and, as velocity, the
backward difference of consecutive filtered positions over ``dt``; the *generalized
errors* are the couples ``(X~_t, upsilon_t)`` that GNG-U clusters.

Units: the Kalman gain depends only on the ratios of ``Q``, ``R`` and ``P0``, so the
filtered means are linear in the observations; scaling all three by ``c^2`` with the data
by ``c`` scales the means by ``c`` and shifts each step's log-likelihood by ``-d log c``.
Fitting reads the configured values in the data's own units (``vocabulary.scale``, see
:func:`dbnoil.expert.vocabulary.resolve_scale`), so tracks in metres or kilometres are filtered
alike.

Because ``A``, ``H``, ``Q``, ``R`` and ``P0`` are time-invariant and shared by all
trajectories, the covariance recursion does not depend on the data: it is run once
for the longest trajectory, and the means of a whole batch of trajectories of
different lengths are then propagated together.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dbnoil._core.reprs import dataclass_repr
from dbnoil.config import Config, FilterConfig
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError

__all__ = ["FilterResult", "NullForceFilter", "generalized_velocity"]

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True, repr=False)
class FilterResult:
    """What the Null Force Filter returns for a batch of ``n`` trajectories.

    Per-step arrays are concatenated over the trajectories in input order
    (``N = sum(lengths)`` rows); :meth:`split` and indexing give them per trajectory.
    ``d`` is the observation dimension, ``2d`` the generalized-state dimension.

    Attributes
    ----------
    lengths:
        ``(n,)`` number of steps of each trajectory.
    means:
        ``(N, 2d)`` filtered means ``E[X~_t | Z_{0:t}]``.
    covariances:
        ``(N, 2d, 2d)`` filtered covariances.
    predicted_means:
        ``(N, 2d)`` one-step predictions ``E[X~_t | Z_{0:t-1}]`` (the prior at t = 0).
    innovations:
        ``(N, d)`` innovations ``Z_t - H X~_{t|t-1}`` (eq. (3)).
    innovation_covariances:
        ``(N, d, d)`` their covariances ``S_t = H P_{t|t-1} H^T + R``.
    step_log_likelihood:
        ``(N,)`` ``log N(upsilon_t; 0, S_t)``.
    log_likelihood:
        ``(n,)`` ``log p(Z_{0:T-1})`` of each trajectory (sum of the step terms).
    generalized_states:
        ``(N, 2d)`` ``[X_t, Xdot_t]``: filtered position and ``(X_t - X_{t-1}) / dt``;
        at ``t = 0`` the velocity of ``t = 1`` is repeated.
    generalized_errors:
        ``(N, 3d)`` the couples ``(X~_t, upsilon_t)``.

    Examples
    --------
    >>> import numpy as np
    >>> res = NullForceFilter(dim=2, dt=0.5).filter([np.zeros((4, 2)), np.ones((3, 2))])
    >>> len(res), res.lengths.tolist(), [g.shape for g in res.split("generalized_states")]
    (2, [4, 3], [(4, 4), (3, 4)])
    """

    __repr__ = dataclass_repr

    lengths: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    predicted_means: np.ndarray
    innovations: np.ndarray
    innovation_covariances: np.ndarray
    step_log_likelihood: np.ndarray
    log_likelihood: np.ndarray
    generalized_states: np.ndarray
    generalized_errors: np.ndarray

    @property
    def offsets(self) -> np.ndarray:
        """``(n + 1,)`` start row of each trajectory in the concatenated arrays."""
        return np.concatenate([[0], np.cumsum(self.lengths)])

    def __len__(self) -> int:
        return int(self.lengths.shape[0])

    def split(self, name: str) -> list[np.ndarray]:
        """The per-step array ``name`` cut into one array per trajectory."""
        arr = getattr(self, name)
        off = self.offsets
        return [arr[off[i] : off[i + 1]] for i in range(len(self))]

    def __getitem__(self, i: int) -> FilterResult:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"trajectory index {i} out of range for {n} trajectories")
        i %= n
        off = self.offsets
        sl = slice(off[i], off[i + 1])
        return FilterResult(
            lengths=self.lengths[i : i + 1],
            means=self.means[sl],
            covariances=self.covariances[sl],
            predicted_means=self.predicted_means[sl],
            innovations=self.innovations[sl],
            innovation_covariances=self.innovation_covariances[sl],
            step_log_likelihood=self.step_log_likelihood[sl],
            log_likelihood=self.log_likelihood[i : i + 1],
            generalized_states=self.generalized_states[sl],
            generalized_errors=self.generalized_errors[sl],
        )


def generalized_velocity(positions: np.ndarray, dt: float) -> np.ndarray:
    """Backward-difference velocity ``(X_t - X_{t-1}) / dt`` of one trajectory.

    ``positions`` is ``(T, d)`` with ``T >= 2``; row 0 repeats row 1's velocity.
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[0] < 2:
        raise DataFormatError("need a (T, d) array with T >= 2 to difference positions")
    vel = np.empty_like(positions)
    vel[1:] = np.diff(positions, axis=0) / dt
    vel[0] = vel[1]
    return vel


def _as_matrix(name: str, value: np.ndarray | float, n: int) -> np.ndarray:
    if np.isscalar(value):
        mat = float(value) * np.eye(n)
    else:
        mat = np.array(value, dtype=float)
    if mat.shape != (n, n):
        raise ConfigError(f"{name} must be a scalar or an ({n}, {n}) matrix, got shape {mat.shape}")
    if not np.all(np.isfinite(mat)):
        raise ConfigError(f"{name} must be finite")
    return mat


def _check_covariance(name: str, mat: np.ndarray) -> None:
    if not np.allclose(mat, mat.T, atol=1e-12, rtol=1e-9):
        raise ConfigError(f"{name} must be symmetric")
    if np.linalg.eigvalsh(mat).min() <= 0:
        raise ConfigError(f"{name} must be positive definite")


class NullForceFilter:
    """Kalman filter under the static-equilibrium (null force) model, eqs. (1)-(3).

    Parameters
    ----------
    dim:
        Observation dimension ``d`` (2 for the plane); the generalized state has ``2d``.
    dt:
        Sampling time, used for the generalized-state velocity.
    Q:
        Process noise: an ``(2d, 2d)`` matrix, or ``None`` for
        ``diag(q_position I_d, q_velocity I_d)``.
    R:
        Measurement noise: a ``(d, d)`` matrix or a scalar times ``I_d``.
    P0:
        Prior covariance of ``X~_0``: a ``(2d, 2d)`` matrix or a scalar times ``I_{2d}``.
    A, H:
        Dynamics and observation matrices; default to the null-force ``[[I, 0], [0, 0]]``
        and ``[I, 0]``. They are exposed (and may be replaced) for experiments.
    q_position, q_velocity:
        Used to build ``Q`` when it is not given.

    Examples
    --------
    >>> import numpy as np
    >>> nff = NullForceFilter(dim=2, dt=0.5)
    >>> z = np.cumsum(np.full((20, 2), 0.5), axis=0)  # a walk at 1 unit/s per axis
    >>> res = nff.filter(z)
    >>> res.generalized_states.shape, res.generalized_errors.shape
    ((20, 4), (20, 6))
    >>> bool(np.allclose(res.generalized_states[-1, 2:], 1.0, atol=1e-3))
    True
    """

    def __init__(
        self,
        dim: int = 2,
        dt: float = 0.5,
        *,
        Q: np.ndarray | None = None,
        R: np.ndarray | float = 0.01,
        P0: np.ndarray | float = 1.0,
        A: np.ndarray | None = None,
        H: np.ndarray | None = None,
        q_position: float = 0.04,
        q_velocity: float = 0.04,
    ) -> None:
        if not isinstance(dim, (int, np.integer)) or dim < 1:
            raise ConfigError(f"dim must be a positive integer, got {dim!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be > 0, got {dt!r}")
        d = int(dim)
        n = 2 * d
        self.dim = d
        self.dt = float(dt)
        if A is None:
            A = np.zeros((n, n))
            A[:d, :d] = np.eye(d)
        if H is None:
            H = np.hstack([np.eye(d), np.zeros((d, d))])
        self.A = np.array(A, dtype=float)
        self.H = np.array(H, dtype=float)
        if self.A.shape != (n, n):
            raise ConfigError(f"A must be ({n}, {n}), got {self.A.shape}")
        if self.H.shape != (d, n):
            raise ConfigError(f"H must be ({d}, {n}), got {self.H.shape}")
        if Q is None:
            Q = np.diag(np.r_[np.full(d, q_position), np.full(d, q_velocity)])
        self.Q = _as_matrix("Q", Q, n)
        self.R = _as_matrix("R", R, d)
        self.P0 = _as_matrix("P0", P0, n)
        for name in ("Q", "R", "P0"):
            _check_covariance(name, getattr(self, name))
        # the data-independent covariance recursion, kept for the longest length asked
        self._covariances: tuple[np.ndarray, ...] | None = None

    @classmethod
    def from_config(
        cls, config: Config | FilterConfig | None = None, *, dim: int = 2, dt: float | None = None
    ) -> NullForceFilter:
        """Build the filter from a :class:`~dbnoil.config.Config` (or its ``filter`` section).

        ``dt`` defaults to ``config.world.dt`` (0.5 s when only a ``FilterConfig`` is given).
        """
        if config is None:
            config = Config()
        if isinstance(config, Config):
            fc = config.filter
            dt = config.world.dt if dt is None else dt
        elif isinstance(config, FilterConfig):
            fc = config
            dt = 0.5 if dt is None else dt
        else:
            raise ConfigError(f"expected a Config or FilterConfig, got {type(config).__name__}")
        return cls(
            dim=dim, dt=dt, R=fc.r, P0=fc.p0, q_position=fc.q_position, q_velocity=fc.q_velocity
        )

    def __repr__(self) -> str:
        return f"NullForceFilter(dim={self.dim}, dt={self.dt})"

    # ------------------------------------------------------------------ core
    def covariance_sequence(
        self, length: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The data-independent covariance recursion over ``length`` steps.

        Returns ``(P_filtered, P_predicted, S, S_inv, K)`` with shapes
        ``(T, 2d, 2d)``, ``(T, 2d, 2d)``, ``(T, d, d)``, ``(T, d, d)``, ``(T, 2d, d)``
        (read-only: the filter keeps the recursion of the longest length asked, whose
        first ``T`` steps are those of any shorter one).
        The update uses Joseph's form, which keeps every ``P`` symmetric positive definite.
        """
        cached = self._covariances
        if cached is None or cached[0].shape[0] < length:
            cached = self._covariance_recursion(length)
            for arr in cached:
                arr.setflags(write=False)
            self._covariances = cached
        return tuple(arr[:length] for arr in cached)  # type: ignore[return-value]

    def _covariance_recursion(
        self, length: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n, d = 2 * self.dim, self.dim
        A, H, Q, R = self.A, self.H, self.Q, self.R
        eye = np.eye(n)
        Pf = np.empty((length, n, n))
        Pp = np.empty((length, n, n))
        S = np.empty((length, d, d))
        Sinv = np.empty((length, d, d))
        K = np.empty((length, n, d))
        P = self.P0
        for t in range(length):
            if t > 0:
                P = A @ P @ A.T + Q
            Pp[t] = P
            St = H @ P @ H.T + R
            St = 0.5 * (St + St.T)
            Si = np.linalg.inv(St)
            Kt = P @ H.T @ Si
            IKH = eye - Kt @ H
            P = IKH @ P @ IKH.T + Kt @ R @ Kt.T
            P = 0.5 * (P + P.T)
            S[t], Sinv[t], K[t], Pf[t] = St, Si, Kt, P
        return Pf, Pp, S, Sinv, K

    def filter(
        self,
        z: np.ndarray | Sequence[np.ndarray] | Demonstrations,
        *,
        initial_mean: np.ndarray | None = None,
    ) -> FilterResult:
        """Filter one trajectory ``(T, d)``, a list of them, or a :class:`Demonstrations`.

        Parameters
        ----------
        z:
            Observations. Trajectories may have different lengths (each at least 2).
        initial_mean:
            Prior mean of ``X~_0``, ``(2d,)`` or ``(n, 2d)``. By default the first
            observation with zero velocity, ``[Z_0, 0]`` (an empirical prior: the
            innovation at ``t = 0`` is then zero).

        Returns
        -------
        FilterResult
            Per-step quantities concatenated over trajectories, in input order.
        """
        trajs = self._as_trajectories(z)
        n_traj = len(trajs)
        d, n = self.dim, 2 * self.dim
        lengths = np.array([t.shape[0] for t in trajs], dtype=np.int64)
        T = int(lengths.max())
        Pf, _, S, Sinv, K = self.covariance_sequence(T)
        # pad to (n_traj, T, d); padded steps are computed and discarded
        Zp = np.zeros((n_traj, T, d))
        for i, tr in enumerate(trajs):
            Zp[i, : tr.shape[0]] = tr
        if initial_mean is None:
            x = np.zeros((n_traj, n))
            x[:, :d] = Zp[:, 0]
        else:
            m0 = np.asarray(initial_mean, dtype=float)
            if m0.shape == (n,):
                m0 = np.broadcast_to(m0, (n_traj, n))
            if m0.shape != (n_traj, n) or not np.all(np.isfinite(m0)):
                raise ConfigError(f"initial_mean must be finite of shape ({n},) or ({n_traj}, {n})")
            x = m0.copy()
        means = np.empty((n_traj, T, n))
        pred = np.empty((n_traj, T, n))
        innov = np.empty((n_traj, T, d))
        At, Ht = self.A.T, self.H.T
        for t in range(T):
            if t > 0:
                x = x @ At
            pred[:, t] = x
            e = Zp[:, t] - x @ Ht
            innov[:, t] = e
            x = x + e @ K[t].T
            means[:, t] = x
        # per-step log-likelihood, log N(e; 0, S_t)
        _, logdet = np.linalg.slogdet(S)
        maha = np.einsum("btd,tde,bte->bt", innov, Sinv, innov)
        step_ll = -0.5 * (maha + logdet[None, :] + d * _LOG_2PI)

        mask = np.arange(T)[None, :] < lengths[:, None]
        flat_means = means[mask]
        flat_pred = pred[mask]
        flat_innov = innov[mask]
        flat_ll = step_ll[mask]
        idx_t = np.nonzero(mask)[1]
        flat_P = Pf[idx_t]
        flat_S = S[idx_t]
        # generalized states: filtered position and its backward difference over dt
        pos = means[:, :, :d]
        vel = np.empty_like(pos)
        vel[:, 1:] = np.diff(pos, axis=1) / self.dt
        vel[:, 0] = vel[:, 1]
        gs = np.concatenate([pos, vel], axis=2)[mask]
        ge = np.concatenate([gs, flat_innov], axis=1)
        ll = np.where(mask, step_ll, 0.0).sum(axis=1)
        return FilterResult(
            lengths=lengths,
            means=flat_means,
            covariances=flat_P,
            predicted_means=flat_pred,
            innovations=flat_innov,
            innovation_covariances=flat_S,
            step_log_likelihood=flat_ll,
            log_likelihood=ll,
            generalized_states=gs,
            generalized_errors=ge,
        )

    def _as_trajectories(
        self, z: np.ndarray | Sequence[np.ndarray] | Demonstrations
    ) -> list[np.ndarray]:
        positions = getattr(z, "positions", None)
        if positions is not None and not isinstance(z, np.ndarray):
            items = list(positions)
        elif isinstance(z, np.ndarray) and z.ndim == 2:
            items = [z]
        elif isinstance(z, np.ndarray):
            raise DataFormatError(
                f"observations must be a (T, {self.dim}) array or a list of them, got shape {z.shape}"
            )
        else:
            items = list(z)
        if not items:
            raise DataFormatError("no trajectory to filter")
        out = []
        for i, tr in enumerate(items):
            arr = np.asarray(tr, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != self.dim:
                raise DataFormatError(
                    f"expected shape (T, {self.dim}), got {arr.shape}", trajectory=i, field="z"
                )
            if arr.shape[0] < 2:
                raise DataFormatError("a trajectory needs at least 2 observations", trajectory=i)
            bad = ~np.all(np.isfinite(arr), axis=1)
            if bad.any():
                raise DataFormatError(
                    "observation is NaN or infinite", trajectory=i, row=int(np.argmax(bad))
                )
            out.append(arr)
        return out
