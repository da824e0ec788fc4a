"""Compiled loops of :mod:`dbnoil.expert.sequence` (numba).

Imported only inside the functions of :mod:`dbnoil.expert.sequence` that run them, never by
``import dbnoil``. The recursions are those documented in
:func:`dbnoil.expert.sequence._forward_backward` and :func:`dbnoil.expert.sequence._viterbi_batch`;
the arrays are time-major, ``(n, B, M)`` (step, sequence, cluster), so that each step's
``(B, M)`` block is contiguous and its product with the transition matrix is one BLAS
call (``np.dot``); ``valid (n, B)`` marks the real steps of each padded sequence.
"""

from __future__ import annotations

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True}


@numba.njit(**_JIT)
def forward(
    p0: np.ndarray, T: np.ndarray, b: np.ndarray, valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """``alpha (n, B, M)`` and the scaling constants ``c (n, B)`` (1 on padding) of the
    scaled forward pass with emissions ``b``; the last two values are the step and
    sequence of the first impossible step, or ``-1, -1``."""
    n, B, M = b.shape
    alpha = np.empty((n, B, M))
    c = np.ones((n, B))
    a = np.empty((B, M))
    for t in range(n):
        if t == 0:
            for i in range(B):
                for j in range(M):
                    a[i, j] = p0[j] * b[0, i, j]
        else:
            a = np.dot(alpha[t - 1], T)
            for i in range(B):
                for j in range(M):
                    a[i, j] *= b[t, i, j]
        for i in range(B):
            s = 0.0
            for j in range(M):
                s += a[i, j]
            if valid[t, i]:
                if not s > 0.0:
                    return alpha, c, t, i
                c[t, i] = s
            else:
                s = 1.0
            inv = 1.0 / s
            for j in range(M):
                alpha[t, i, j] = a[i, j] * inv
    return alpha, c, -1, -1


@numba.njit(**_JIT)
def backward(
    T: np.ndarray, b: np.ndarray, c: np.ndarray, valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``beta (n, B, M)`` and ``g_t = b_t beta_t / c_t`` (0 on padding and at ``t = 0``)."""
    n, B, M = b.shape
    beta = np.ones((n, B, M))
    g = np.zeros((n, B, M))
    TT = np.ascontiguousarray(T.T)
    for t in range(n - 1, 0, -1):
        for i in range(B):
            if valid[t, i]:
                inv = 1.0 / c[t, i]
                for j in range(M):
                    g[t, i, j] = b[t, i, j] * beta[t, i, j] * inv
        prev = np.dot(g[t], TT)
        for i in range(B):
            if valid[t, i]:
                for j in range(M):
                    beta[t - 1, i, j] = prev[i, j]
    return beta, g


@numba.njit(**_JIT)
def viterbi(
    logp0: np.ndarray, logT: np.ndarray, L: np.ndarray, valid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Max-product: the paths ``(B, n)`` (ties to the lowest index) and their joint
    log-probabilities ``(B,)``; padded steps keep ``delta``."""
    n, B, M = L.shape
    logTT = np.ascontiguousarray(logT.T)  # logTT[j, k] = log T[k, j]
    delta = np.empty((B, M))
    new = np.empty(M)
    back = np.empty((n, B, M), dtype=np.int64)
    for i in range(B):
        for j in range(M):
            delta[i, j] = logp0[j] + L[0, i, j]
            back[0, i, j] = j
    for t in range(1, n):
        for i in range(B):
            if not valid[t, i]:
                for j in range(M):
                    back[t, i, j] = j
                continue
            for j in range(M):
                best = -np.inf
                arg = 0
                for k in range(M):
                    s = delta[i, k] + logTT[j, k]
                    if s > best:
                        best = s
                        arg = k
                new[j] = best + L[t, i, j]
                back[t, i, j] = arg
            for j in range(M):
                delta[i, j] = new[j]
    paths = np.empty((B, n), dtype=np.int64)
    logp = np.empty(B)
    for i in range(B):
        best = -np.inf
        arg = 0
        for j in range(M):
            if delta[i, j] > best:
                best = delta[i, j]
                arg = j
        logp[i] = best
        paths[i, n - 1] = arg
        for t in range(n - 1, 0, -1):
            paths[i, t - 1] = back[t, i, paths[i, t]]
    return paths, logp
