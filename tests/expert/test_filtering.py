"""The Null Force Filter against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert.filtering import NullForceFilter, generalized_velocity


def _joint_gaussian(nff: NullForceFilter, m0: np.ndarray, T: int):
    """Mean and covariance of the unrolled model's (X_0..X_{T-1}, Z_0..Z_{T-1})."""
    n = 2 * nff.dim
    A, H, Q, R, P0 = nff.A, nff.H, nff.Q, nff.R, nff.P0
    # X = L w with w = (x0 - m0, w_1, .., w_{T-1}) ~ N(0, blockdiag(P0, Q, ..))
    L = np.zeros((T * n, T * n))
    for t in range(T):
        for s in range(t + 1):
            L[t * n : (t + 1) * n, s * n : (s + 1) * n] = np.linalg.matrix_power(A, t - s)
    W = np.zeros((T * n, T * n))
    W[:n, :n] = P0
    for t in range(1, T):
        W[t * n : (t + 1) * n, t * n : (t + 1) * n] = Q
    mx = np.concatenate([np.linalg.matrix_power(A, t) @ m0 for t in range(T)])
    Sxx = L @ W @ L.T
    Hb = np.kron(np.eye(T), H)
    mz = Hb @ mx
    Szz = Hb @ Sxx @ Hb.T + np.kron(np.eye(T), R)
    Sxz = Sxx @ Hb.T
    return mx, Sxx, mz, Szz, Sxz


def _condition(mx, Sxx, mz, Szz, Sxz, z, upto, n, t):
    """Exact E[X_t | Z_0..Z_upto] and Cov by Gaussian conditioning."""
    d = z.shape[1]
    k = (upto + 1) * d
    zz = z[: upto + 1].ravel()
    G = np.linalg.solve(Szz[:k, :k], Sxz[t * n : (t + 1) * n, :k].T).T
    mean = mx[t * n : (t + 1) * n] + G @ (zz - mz[:k])
    cov = Sxx[t * n : (t + 1) * n, t * n : (t + 1) * n] - G @ Sxz[t * n : (t + 1) * n, :k].T
    return mean, cov


@pytest.mark.parametrize("use_default_a", [True, False])
def test_filter_matches_exact_gaussian_conditioning(use_default_a: bool) -> None:
    rng = np.random.default_rng(3)
    d, T = 2, 6
    A = None
    if not use_default_a:  # the recursion is exact for any linear-Gaussian model
        A = np.eye(4) + 0.1 * rng.standard_normal((4, 4))
    nff = NullForceFilter(dim=d, dt=0.5, R=0.3, P0=2.0, A=A, q_position=0.2, q_velocity=0.1)
    m0 = rng.standard_normal(4)
    z = rng.standard_normal((T, d)) * 2
    res = nff.filter(z, initial_mean=m0)
    mx, Sxx, mz, Szz, Sxz = _joint_gaussian(nff, m0, T)
    for t in range(T):
        mean, cov = _condition(mx, Sxx, mz, Szz, Sxz, z, t, 4, t)
        np.testing.assert_allclose(res.means[t], mean, atol=1e-10)
        np.testing.assert_allclose(res.covariances[t], cov, atol=1e-10)
    # log-likelihood: log N(z; mz, Szz) of the whole sequence
    diff = z.ravel() - mz
    _, logdet = np.linalg.slogdet(Szz)
    ll = -0.5 * (diff @ np.linalg.solve(Szz, diff) + logdet + z.size * np.log(2 * np.pi))
    np.testing.assert_allclose(res.log_likelihood[0], ll, rtol=1e-10)


def test_filter_matches_filterpy() -> None:
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(0)
    nff = NullForceFilter(dim=2, dt=0.5)
    z = np.cumsum(rng.normal(0.5, 0.3, size=(40, 2)), axis=0)
    res = nff.filter(z)
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.H, kf.Q, kf.R, kf.P = nff.A, nff.H, nff.Q, nff.R, nff.P0.copy()
    kf.x = np.r_[z[0], 0.0, 0.0]
    ll = 0.0
    for t in range(z.shape[0]):
        if t > 0:
            kf.predict()
        kf.update(z[t])
        np.testing.assert_allclose(res.means[t], kf.x, atol=1e-10)
        np.testing.assert_allclose(res.covariances[t], kf.P, atol=1e-10)
        np.testing.assert_allclose(res.innovations[t], kf.y, atol=1e-10)
        ll += kf.log_likelihood
    np.testing.assert_allclose(res.log_likelihood[0], ll, rtol=1e-9)


def test_null_force_structure() -> None:
    nff = NullForceFilter(dim=3, dt=0.1)
    np.testing.assert_array_equal(nff.A[:3, :3], np.eye(3))
    assert not nff.A[3:].any() and not nff.A[:, 3:].any()
    np.testing.assert_array_equal(nff.H, np.hstack([np.eye(3), np.zeros((3, 3))]))
    assert nff.Q.shape == (6, 6) and nff.R.shape == (3, 3) and nff.P0.shape == (6, 6)


def test_constant_velocity_is_recovered_and_innovation_is_the_motion() -> None:
    dt, v = 0.5, np.array([1.0, -2.0])
    z = np.arange(60)[:, None] * dt * v
    res = NullForceFilter(dim=2, dt=dt).filter(z)
    np.testing.assert_allclose(res.generalized_states[-10:, 2:], np.tile(v, (10, 1)), atol=1e-6)
    # at steady state the innovation is the step displacement divided by the gain K
    K = NullForceFilter(dim=2, dt=dt).covariance_sequence(60)[4][-1][0, 0]
    np.testing.assert_allclose(res.innovations[-1], v * dt / K, rtol=1e-6)
    np.testing.assert_array_equal(res.generalized_errors[:, :4], res.generalized_states)
    np.testing.assert_array_equal(res.generalized_errors[:, 4:], res.innovations)


def test_batch_of_different_lengths_equals_separate_calls() -> None:
    rng = np.random.default_rng(1)
    trajs = [np.cumsum(rng.standard_normal((n, 2)), axis=0) for n in (5, 17, 2, 9)]
    nff = NullForceFilter(dim=2, dt=0.5)
    batch = nff.filter(trajs)
    np.testing.assert_array_equal(batch.lengths, [5, 17, 2, 9])
    assert batch.means.shape == (33, 4)
    for i, tr in enumerate(trajs):
        single = nff.filter(tr)
        part = batch[i]
        for name in ("means", "covariances", "innovations", "generalized_states"):
            np.testing.assert_allclose(getattr(part, name), getattr(single, name), atol=1e-12)
        np.testing.assert_allclose(part.log_likelihood, single.log_likelihood, rtol=1e-12)
        np.testing.assert_allclose(batch.split("means")[i], single.means, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(
    q=st.floats(1e-4, 10.0),
    r=st.floats(1e-4, 10.0),
    p0=st.floats(1e-3, 100.0),
    T=st.integers(2, 60),
)
def test_covariances_stay_positive_definite(q: float, r: float, p0: float, T: int) -> None:
    nff = NullForceFilter(dim=2, dt=0.5, R=r, P0=p0, q_position=q, q_velocity=q)
    Pf, Pp, S, _, _ = nff.covariance_sequence(T)
    for arr in (Pf, Pp, S):
        np.testing.assert_allclose(arr, np.swapaxes(arr, 1, 2), atol=1e-12)
        assert np.linalg.eigvalsh(arr).min() > 0


def test_generalized_velocity() -> None:
    v = generalized_velocity(np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 2.0]]), dt=0.5)
    np.testing.assert_allclose(v, [[2, 4], [2, 4], [4, 0]])


def test_bad_inputs() -> None:
    nff = NullForceFilter(dim=2, dt=0.5)
    with pytest.raises(DataFormatError, match=r"trajectory 1.*row 2"):
        nff.filter([np.zeros((3, 2)), np.array([[0.0, 0], [1, 1], [np.nan, 0]])])
    with pytest.raises(DataFormatError, match="at least 2"):
        nff.filter(np.zeros((1, 2)))
    with pytest.raises(DataFormatError, match=r"\(T, 2\)"):
        nff.filter(np.zeros((4, 3)))
    with pytest.raises(DataFormatError):
        nff.filter([])
    with pytest.raises(ConfigError, match="positive definite"):
        NullForceFilter(dim=2, R=-1.0)
    with pytest.raises(ConfigError, match="shape"):
        NullForceFilter(dim=2, Q=np.eye(3))
    with pytest.raises(ConfigError, match="dt"):
        NullForceFilter(dim=2, dt=0.0)
    with pytest.raises(ConfigError, match="initial_mean"):
        nff.filter(np.zeros((4, 2)), initial_mean=np.zeros(3))


def test_from_config() -> None:
    from dbnoil.config import Config

    cfg = Config().with_updates(filter={"r": 0.5, "q_position": 0.2}, world={"dt": 0.25})
    nff = NullForceFilter.from_config(cfg)
    assert nff.dt == 0.25
    np.testing.assert_allclose(nff.R, 0.5 * np.eye(2))
    np.testing.assert_allclose(np.diag(nff.Q), [0.2, 0.2, 0.04, 0.04])
