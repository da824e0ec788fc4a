"""Compiled loops of the Markov Jump Particle Filter (numba), see :mod:`dbnoil.expert.mjpf`.

The kernel convention of :mod:`dbnoil._kernels.episode`: functions compiled with
``numba.njit(cache=True)`` at import, this module imported only by
:func:`dbnoil.expert.mjpf.markov_jump_particle_filter` with ``method="fast"``; its readable
numpy reference is ``method="reference"``. The inputs are the typed bundles
:class:`~dbnoil._kernels.params.MJPFData`, :class:`~dbnoil._kernels.params.MJPFModel`
and :class:`~dbnoil._kernels.params.MJPFBuffers`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True}

_LOG_2PI = math.log(2.0 * math.pi)
_LOG_2 = math.log(2.0)
_TINY = 1e-300


# The CLG's A and the observation H are sparse ([[I, 0], [0, 0]] and [I 0] by default): the
# kernel takes them as their non-zero entries (rows, cols, vals) and applies them with these
# three loops, each entry's products accumulated in the order of the entries.
@numba.njit(**_JIT)
def sparse_matvec(rows, cols, vals, x, out, sign):
    """``out += sign * M x`` for the sparse ``M`` (``sign`` is 1.0 or -1.0)."""
    for q in range(rows.shape[0]):
        out[rows[q]] += sign * vals[q] * x[cols[q]]


@numba.njit(**_JIT)
def sparse_left(rows, cols, vals, X, out):
    """``out += M X`` for the sparse ``M``: ``out[r, j] += M[r, c] X[c, j]``."""
    n = X.shape[1]
    for q in range(rows.shape[0]):
        r = rows[q]
        c = cols[q]
        v = vals[q]
        for j in range(n):
            out[r, j] += v * X[c, j]


@numba.njit(**_JIT)
def sparse_right_t(rows, cols, vals, X, out):
    """``out += X M^T`` for the sparse ``M``: ``out[j, r] += X[j, c] M[r, c]``."""
    n = X.shape[0]
    for q in range(rows.shape[0]):
        r = rows[q]
        c = cols[q]
        v = vals[q]
        for j in range(n):
            out[j, r] += v * X[j, c]


@numba.njit(**_JIT)
def symmetrize(a, n):
    """The leading ``(n, n)`` block of ``a`` made exactly symmetric, in place: each pair
    of off-diagonal entries becomes their mean."""
    for r in range(n):
        for j in range(r + 1, n):
            x = 0.5 * (a[r, j] + a[j, r])
            a[r, j] = x
            a[j, r] = x


@numba.njit(**_JIT)
def cholesky(a, L):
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


@numba.njit(**_JIT)
def solve_lower(L, b, out):
    """``out = L^{-1} b`` (``out`` may be ``b``)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]


@numba.njit(**_JIT)
def solve_upper_t(L, b, out):
    """``out = L^{-T} b`` (``out`` may be ``b``)."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@numba.njit(**_JIT)
def mjpf_loops(data, model, out):
    """The MJPF over every trajectory of the batch; writes into ``out``.

    ``data.z`` is the batch concatenated, trajectory ``k`` being rows
    ``starts[k]:starts[k+1]``; ``A`` and ``H`` come as their non-zero entries
    ``(row, col, value)`` (:class:`dbnoil._kernels.params.MJPFModel`).
    """
    z, starts, u_trans, u_res, threshold = (
        data.z, data.starts, data.u_trans, data.u_res, data.threshold
    )
    init_prob, init_cdf, trans, trans_cdf = (
        model.init_prob, model.init_cdf, model.trans, model.trans_cdf
    )
    means, covs, cov_chol, cov_logdet = model.means, model.covs, model.cov_chol, model.cov_logdet
    a_r, a_c, a_v, offsets, noise = model.a_r, model.a_c, model.a_v, model.offsets, model.noise
    h_r, h_c, h_v, R, logdet_R = model.h_r, model.h_c, model.h_v, model.R, model.logdet_R
    post, pred, lam, fs, fc, sll = out.post, out.pred, out.lam, out.fs, out.fc, out.sll
    ess, resampled, innov, maha, bhat, ddiv = (
        out.ess, out.resampled, out.innov, out.maha, out.bhat, out.ddiv
    )
    n_traj = starts.shape[0] - 1
    N = u_trans.shape[1]
    M = means.shape[0]
    D = means.shape[1]
    d = R.shape[0]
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
                else:  # mp = A mu + B u, Pp = A P A^T + Q
                    for r in range(D):
                        mp[r] = offsets[si, r]
                        for j in range(D):
                            AP[r, j] = 0.0
                            Pp[r, j] = noise[si, r, j]
                    sparse_matvec(a_r, a_c, a_v, mu[i], mp, 1.0)
                    sparse_left(a_r, a_c, a_v, P[i], AP)
                    sparse_right_t(a_r, a_c, a_v, AP, Pp)
                    symmetrize(Pp, D)
                # innovation y = z - H mp, PHt = Pp H^T, S = H Pp H^T + R
                for r in range(d):
                    y[r] = z[t, r]
                    for j in range(D):
                        PHt[j, r] = 0.0
                    for j in range(d):
                        S[r, j] = R[r, j]
                sparse_matvec(h_r, h_c, h_v, mp, y, -1.0)
                sparse_right_t(h_r, h_c, h_v, Pp, PHt)
                sparse_left(h_r, h_c, h_v, PHt, S)
                symmetrize(S, d)
                logdet_S = cholesky(S, Ls)
                solve_lower(Ls, y, tmpd)
                maha2 = 0.0
                ynorm2 = 0.0
                for r in range(d):
                    maha2 += tmpd[r] * tmpd[r]
                    ynorm2 += y[r] * y[r]
                solve_upper_t(Ls, tmpd, av)  # av = S^{-1} y
                loglik = -0.5 * (maha2 + logdet_S + d * _LOG_2PI)
                # K = PHt S^{-1} (row j solves S k_j = PHt[j]); mu+ = mp + K y
                for j in range(D):
                    for r in range(d):
                        tmpd[r] = PHt[j, r]
                    solve_lower(Ls, tmpd, tmpd)
                    solve_upper_t(Ls, tmpd, tmpd)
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
                logdet_SR = cholesky(SR, Lsr)
                solve_lower(Lsr, gv, tmpd)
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
                solve_lower(cov_chol[m], xm, xm)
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
