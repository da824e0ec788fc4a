"""Compiled loops of GNG-U (numba), see :mod:`dbnoil.expert.gng`.

The kernel convention of :mod:`dbnoil._kernels.episode`: compiled with
``numba.njit(cache=True)`` at import, imported only when :meth:`dbnoil.expert.gng.GNGU.fit`
runs with ``method="fast"``; ``method="reference"`` runs the readable numpy loop
:func:`dbnoil.expert.gng._gngu_reference`, which agrees bit for bit. The parameters arrive as
:class:`dbnoil._kernels.params.GNGParams`.
"""

from __future__ import annotations

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True}


@numba.njit(**_JIT)
def nearest_loops(X, nodes, w):
    """Nearest node of every row of ``X``: step 1 of the kernel, without ``s2``."""
    n, D = X.shape
    K = nodes.shape[0]
    out = np.empty(n, dtype=np.int64)
    for r in range(n):
        best = -1
        dbest = np.inf
        for i in range(K):
            acc = 0.0
            for j in range(D):
                diff = (X[r, j] - nodes[i, j]) * w[j]
                acc += diff * diff
            if acc < dbest:
                best = i
                dbest = acc
        out[r] = best
    return out



@numba.njit(**_JIT)
def drop_edge(ages, active, E, U, a, n):
    """Remove the edge ``a``-``n``; if ``n`` is left without edges, remove it too (its slot
    becomes free, its error and utility 0). Returns 1 if ``n`` was removed, else 0."""
    ages[a, n] = -1
    ages[n, a] = -1
    for m in range(ages.shape[0]):
        if ages[n, m] >= 0:
            return 0
    active[n] = False
    E[n] = 0.0
    U[n] = 0.0
    return 1


@numba.njit(**_JIT)
def gngu_train(X, w, order, passes, params, nt, active, ages, E, U, birth, t0):
    """GNG-U's signals (steps 1-9 of :class:`dbnoil.expert.gng.GNGU`) from a given network.

    The network is updated in place: ``nt`` ``(D, max_nodes)`` the nodes stored transposed
    (step 1 runs over all slots per coordinate), ``active`` the live slots, ``ages`` the
    edges (``-1``: none), ``E`` and ``U`` the errors and utilities; ``birth[r]`` is set to
    the signal count at which a node is inserted into slot ``r``. ``order`` is ``(R, L)``
    indices into ``X`` (no bounds check: the caller's duty): pass ``p`` presents
    ``X[order[p % R]]``, ``L`` signals, counted on from ``t0`` (the insertion interval's
    phase). Returns ``(t, n_inserted, n_removed_utility, n_removed_isolated)``.
    """
    max_nodes, eps_b, eps_n, lam = params.max_nodes, params.eps_b, params.eps_n, params.lam
    alpha, decay, age_max = params.alpha, params.decay, params.age_max
    use_utility, k = params.use_utility, params.k
    D = X.shape[1]
    M = max_nodes
    dist = np.empty(M)
    K = 0
    for i in range(M):
        if active[i]:
            K += 1
    n_inserted = 0
    n_removed_utility = 0
    n_removed_isolated = 0
    keep = 1.0 - decay
    R = order.shape[0]
    t = t0
    for p in range(passes):
        row = p % R
        for step in range(order.shape[1]):
            xi = order[row, step]
            t += 1
            # 1. nearest and second-nearest node: the squared weighted distance of every
            # slot, its terms added in coordinate order; inactive slots are skipped
            for i in range(M):
                dist[i] = 0.0
            for j in range(D):
                xj = X[xi, j]
                wj = w[j]
                for i in range(M):
                    diff = (xj - nt[j, i]) * wj
                    dist[i] += diff * diff
            s1 = -1
            s2 = -1
            d1 = np.inf
            d2 = np.inf
            for i in range(M):
                if not active[i]:
                    continue
                acc = dist[i]
                if acc < d1:
                    s2 = s1
                    d2 = d1
                    s1 = i
                    d1 = acc
                elif acc < d2:
                    s2 = i
                    d2 = acc
            # 3. error and utility
            E[s1] += d1
            U[s1] += d2 - d1
            # 4. move the winner
            for j in range(D):
                nt[j, s1] += eps_b * (X[xi, j] - nt[j, s1])
            # 2., 4., 6. in one sweep over the winner's edges: age each, move its other
            # end, and remove it once older than age_max (not the edge to s2, which step
            # 5 refreshes), then its other end if left isolated
            for n in range(M):
                a = ages[s1, n]
                if a < 0:
                    continue
                a += 1
                for j in range(D):
                    nt[j, n] += eps_n * (X[xi, j] - nt[j, n])
                if a > age_max and n != s2:
                    gone = drop_edge(ages, active, E, U, s1, n)
                    K -= gone
                    n_removed_isolated += gone
                else:
                    ages[s1, n] = a
                    ages[n, s1] = a
            # 5. refresh or create the edge s1-s2
            ages[s1, s2] = 0
            ages[s2, s1] = 0
            # 7. insertion
            if t % lam == 0 and K < M:
                q = -1
                eq = -np.inf
                for i in range(M):
                    if active[i] and E[i] > eq:
                        q = i
                        eq = E[i]
                f = -1
                ef = -np.inf
                for n in range(M):
                    if ages[q, n] >= 0 and E[n] > ef:
                        f = n
                        ef = E[n]
                if f >= 0:
                    r = 0
                    while active[r]:
                        r += 1
                    for j in range(D):
                        nt[j, r] = 0.5 * (nt[j, q] + nt[j, f])
                    ages[q, f] = -1
                    ages[f, q] = -1
                    ages[q, r] = 0
                    ages[r, q] = 0
                    ages[r, f] = 0
                    ages[f, r] = 0
                    E[q] *= alpha
                    E[f] *= alpha
                    E[r] = E[q]
                    U[r] = 0.5 * (U[q] + U[f])
                    active[r] = True
                    birth[r] = t
                    K += 1
                    n_inserted += 1
            # 8. utility criterion
            if use_utility and K > 2:
                u_min = -1
                umin = np.inf
                emax = -np.inf
                for i in range(M):
                    if active[i]:
                        if U[i] < umin:
                            u_min = i
                            umin = U[i]
                        if E[i] > emax:
                            emax = E[i]
                if emax > k * umin:
                    # neighbours whose only edge goes to u_min would be left isolated
                    n_lonely = 0
                    for n in range(M):
                        if ages[u_min, n] >= 0:
                            deg = 0
                            for m in range(M):
                                if ages[n, m] >= 0:
                                    deg += 1
                            if deg == 1:
                                n_lonely += 1
                    if K - 1 - n_lonely >= 2:
                        for n in range(M):
                            if ages[u_min, n] >= 0:
                                gone = drop_edge(ages, active, E, U, u_min, n)
                                K -= gone
                                n_removed_isolated += gone
                        active[u_min] = False
                        E[u_min] = 0.0
                        U[u_min] = 0.0
                        K -= 1
                        n_removed_utility += 1
            # 9. decay
            for i in range(M):
                E[i] *= keep
                U[i] *= keep
    return t, n_inserted, n_removed_utility, n_removed_isolated


@numba.njit(**_JIT)
def gngu_loops(X, w, order, i0, i1, passes, params):
    """GNG-U training as explicit loops over preallocated arrays (see :class:`GNGU`): two
    nodes at ``X[i0]`` and ``X[i1]``, then :func:`gngu_train`.

    Node slots ``0 .. max_nodes-1`` with a live mask; ``ages[i, j] = -1`` means no edge.
    Returns ``(nodes, active, ages, E, U, n_inserted, n_removed_utility,
    n_removed_isolated)``.
    """
    D = X.shape[1]
    M = params.max_nodes
    nt = np.zeros((D, M))
    active = np.zeros(M, dtype=np.bool_)
    ages = np.full((M, M), -1, dtype=np.int64)
    E = np.zeros(M)
    U = np.zeros(M)
    birth = np.zeros(M, dtype=np.int64)
    for j in range(D):
        nt[j, 0] = X[i0, j]
        nt[j, 1] = X[i1, j]
    active[0] = True
    active[1] = True
    _, n_inserted, n_removed_utility, n_removed_isolated = gngu_train(
        X, w, order, passes, params, nt, active, ages, E, U, birth, 0
    )
    nodes = np.ascontiguousarray(nt.T)
    return nodes, active, ages, E, U, n_inserted, n_removed_utility, n_removed_isolated


@numba.njit(**_JIT)
def gngu_resume(X, w, order, passes, params, nodes, active, ages, E, U, t0):
    """GNG-U going on from a trained network (``nodes`` ``(max_nodes, D)`` and the other
    slot arrays as :func:`gngu_loops` returns them, copied, not changed), ``t0`` signals
    already seen. Returns ``(nodes, active, ages, E, U, birth, t, n_inserted,
    n_removed_utility, n_removed_isolated)``: ``birth[r] > 0`` for a slot whose node was
    inserted by this run (0 for the nodes it started from)."""
    nt = np.ascontiguousarray(nodes.T).copy()
    act = active.copy()
    ag = ages.copy()
    E2 = E.copy()
    U2 = U.copy()
    birth = np.zeros(act.shape[0], dtype=np.int64)
    t, n_inserted, n_removed_utility, n_removed_isolated = gngu_train(
        X, w, order, passes, params, nt, act, ag, E2, U2, birth, t0
    )
    out = np.ascontiguousarray(nt.T)
    return (
        out, act, ag, E2, U2, birth, t, n_inserted, n_removed_utility, n_removed_isolated
    )
