"""Compiled loops of :mod:`dbnoil.evaluation.metrics` (numba).

Imported only inside the functions of :mod:`dbnoil.evaluation.metrics` that run them, never by
``import dbnoil`` or ``import dbnoil.evaluation.metrics``. Everything here works on packed,
validated float64 arrays built by :func:`dbnoil.evaluation.metrics._pack_segments` and
:func:`dbnoil.evaluation.metrics._pack_points`; the readable
definitions of both distances, and the numpy references the tests compare these
loops with, live in :mod:`dbnoil.evaluation.metrics`.

Packed layout of a set of trajectories (``d`` coordinates each)
-----------------------------------------------------------------
``P``      ``(total points, d)``: the points, trajectory after trajectory;
``PO``     ``(k + 1,)``: trajectory ``t`` owns points ``PO[t]:PO[t+1]`` and segments
           ``PO[t]-t : PO[t+1]-t-1`` (one fewer segment than points);
``S, V``   ``(d, total segments)``: segment starts and vectors ``end - start``;
``L2``     ``(total segments,)``: squared lengths ``|V|^2`` (summed in coordinate
           order, like the kernels' dot products); ``INV`` their inverses (0 for a
           zero-length segment; the largest float where ``1 / L2`` overflows: the
           projection onto such a segment, shorter than about 1e-154, is then
           only somewhere on it, the distance off by less than its length);
``LO, HI`` ``(d, total chunks)``: bounding box of each chunk of consecutive
           segments of one trajectory; ``CS`` ``(total chunks + 1,)``: chunk ``c``
           holds segments ``CS[c]:CS[c+1]``; ``CO`` ``(k + 1,)``: trajectory ``t``
           owns chunks ``CO[t]:CO[t+1]``;
``T``      ``(total points,)``: sample times (STED only).

Both pair kernels take the pair list as two index arrays and run it with
``prange`` (numba's threads; the caller sets their number).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True}
_PAR = {"cache": True, "nogil": True, "parallel": True}
# No reassociation and no contraction (results stay those of the plain arithmetic):
# only "no NaNs" and "no signed zeros", true of validated finite inputs whose squared
# distances cannot overflow (dbnoil.evaluation.metrics bounds the coordinates).
_FAST = {"cache": True, "nogil": True, "fastmath": {"nnan", "nsz"}}

# ---------------------------------------------------------------------------
# SSPD
# ---------------------------------------------------------------------------


@numba.njit(**_JIT)
def _chunk_min(P, r, S, V, L2, INV, s0, s1, best):  # pragma: no cover - runs compiled
    """min(best, squared distance from point ``P[r]`` to segments ``s0:s1``)."""
    d = P.shape[1]
    for s in range(s0, s1):
        dot = 0.0
        for k in range(d):
            dot += (P[r, k] - S[k, s]) * V[k, s]
        if dot <= 0.0:
            t = 0.0
        elif dot >= L2[s]:
            t = 1.0  # exactly the end point, also where dot * INV rounds below 1
        else:
            t = min(dot * INV[s], 1.0)
        acc = 0.0
        for k in range(d):
            w = (P[r, k] - S[k, s]) - t * V[k, s]
            acc += w * w
        if acc < best:
            best = acc
    return best


@numba.njit(**_FAST)
def _chunk_min2(px, py, S, V, L2, INV, s0, s1, best, buf):  # pragma: no cover - compiled
    """:func:`_chunk_min` for d = 2: all squared distances into ``buf`` (a loop LLVM
    vectorizes; a min-reduction it does not), then their minimum."""
    m = s1 - s0
    Sx = S[0, s0:s1]
    Sy = S[1, s0:s1]
    Vx = V[0, s0:s1]
    Vy = V[1, s0:s1]
    l2 = L2[s0:s1]
    inv = INV[s0:s1]
    for s in range(m):
        wx = px - Sx[s]
        wy = py - Sy[s]
        vx = Vx[s]
        vy = Vy[s]
        dot = wx * vx + wy * vy
        t = min(dot * inv[s], 1.0)  # (<= 1 also where inv is capped)
        t = 0.0 if dot <= 0.0 else t
        t = 1.0 if dot >= l2[s] else t  # exactly the end point
        ex = wx - t * vx
        ey = wy - t * vy
        buf[s] = ex * ex + ey * ey
    for s in range(m):
        best = min(best, buf[s])
    return best


@numba.njit(**_FAST)
def _spd2(P, p0, p1, S, V, L2, INV, LO, HI, CS, c0, c1, lbs, buf):  # pragma: no cover
    """:func:`spd_one` for d = 2."""
    total = 0.0
    warm = c0
    nc = c1 - c0
    LOx = LO[0, c0:c1]
    LOy = LO[1, c0:c1]
    HIx = HI[0, c0:c1]
    HIy = HI[1, c0:c1]
    for r in range(p0, p1):
        px = P[r, 0]
        py = P[r, 1]
        # squared distance from the point to every chunk's box (vectorized)
        for c in range(nc):
            gx = max(LOx[c] - px, px - HIx[c], 0.0)
            gy = max(LOy[c] - py, py - HIy[c], 0.0)
            lbs[c] = gx * gx + gy * gy
        best = _chunk_min2(px, py, S, V, L2, INV, CS[warm], CS[warm + 1], np.inf, buf)
        best_c = warm
        for c in range(nc):
            if lbs[c] < best and c0 + c != warm:
                v = _chunk_min2(px, py, S, V, L2, INV, CS[c0 + c], CS[c0 + c + 1], best, buf)
                if v < best:
                    best = v
                    best_c = c0 + c
        warm = best_c
        total += math.sqrt(best)
    return total / (p1 - p0)


@numba.njit(**_JIT)
def spd_one(P, p0, p1, S, V, L2, INV, LO, HI, CS, c0, c1, lbs, buf):  # pragma: no cover
    """Mean over points ``P[p0:p1]`` of the distance to the polyline of chunks ``c0:c1``.

    Per point: the chunk that held the previous point's nearest segment is searched
    first (consecutive points are near each other), which gives an upper bound on
    the squared distance; every other chunk whose bounding box is not nearer than
    that bound is skipped (the squared distance to the box is a lower bound for all
    its segments). Exact: pruning only skips segments that cannot be nearer.
    ``lbs`` and ``buf`` are scratch arrays of at least ``c1 - c0`` entries and the
    longest chunk.
    """
    d = P.shape[1]
    if d == 2:
        return _spd2(P, p0, p1, S, V, L2, INV, LO, HI, CS, c0, c1, lbs, buf)
    total = 0.0
    warm = c0
    for r in range(p0, p1):
        best = _chunk_min(P, r, S, V, L2, INV, CS[warm], CS[warm + 1], np.inf)
        best_c = warm
        for c in range(c0, c1):
            if c == warm:
                continue
            lb = 0.0
            for k in range(d):
                x = P[r, k]
                g = max(LO[k, c] - x, x - HI[k, c], 0.0)
                lb += g * g
            if lb < best:
                v = _chunk_min(P, r, S, V, L2, INV, CS[c], CS[c + 1], best)
                if v < best:
                    best = v
                    best_c = c
        warm = best_c
        total += math.sqrt(best)
    return total / (p1 - p0)


@numba.njit(**_PAR)
def sspd_pairs(I, J, X, Y, n_blocks):  # pragma: no cover - runs compiled
    """SSPD of trajectory ``I[q]`` of set ``X`` and ``J[q]`` of set ``Y``, for every q.

    ``X`` and ``Y`` are the packed tuples ``(P, PO, S, V, L2, INV, LO, HI, CS, CO)``.
    The pairs run in ``n_blocks`` contiguous blocks, in parallel, each block with
    its own scratch arrays.
    """
    XP, XPO, XS, XV, XL2, XINV, XLO, XHI, XCS, XCO = X
    YP, YPO, YS, YV, YL2, YINV, YLO, YHI, YCS, YCO = Y
    n = I.shape[0]
    out = np.empty(n)
    most_chunks = max(np.max(np.diff(XCO)), np.max(np.diff(YCO)))
    longest = max(np.max(np.diff(XCS)), np.max(np.diff(YCS)))
    for blk in numba.prange(n_blocks):
        lbs = np.empty(most_chunks)
        buf = np.empty(longest)
        for q in range(blk * n // n_blocks, (blk + 1) * n // n_blocks):
            i = I[q]
            j = J[q]
            ab = spd_one(
                XP,
                XPO[i],
                XPO[i + 1],
                YS,
                YV,
                YL2,
                YINV,
                YLO,
                YHI,
                YCS,
                YCO[j],
                YCO[j + 1],
                lbs,
                buf,
            )
            ba = spd_one(
                YP,
                YPO[j],
                YPO[j + 1],
                XS,
                XV,
                XL2,
                XINV,
                XLO,
                XHI,
                XCS,
                XCO[i],
                XCO[i + 1],
                lbs,
                buf,
            )
            out[q] = 0.5 * (ab + ba)
    return out


# ---------------------------------------------------------------------------
# STED
# ---------------------------------------------------------------------------


@numba.njit(**_JIT)
def mean_norm_linear(D0, D1):  # pragma: no cover - runs compiled
    """∫_0^1 |D0 + s (D1 - D0)| ds, exactly (closed form, without cancellation).

    With ``e = D1 - D0``, ``L = |e|``, ``p_i = D_i . e / L`` (signed position along
    the direction of motion, ``p1 = p0 + L``), ``h`` the distance of the line from
    the origin and ``r_i = |D_i|``, the integral is
    ``[p r + h^2 asinh(p / h)]_{p0}^{p1} / (2 L)``. Where p0 and p1 have the same
    sign both differences in it cancel; they are rewritten exactly as
    ``p1 r1 - p0 r0 = L (p0 + p1)(p0^2 + p1^2 + h^2) / (p1 r1 + p0 r0)`` and
    ``asinh(p1/h) - asinh(p0/h) = asinh(L (p0 + p1) / (p1 r0 + p0 r1))``.
    """
    d = D0.shape[0]
    A = 0.0
    C0 = 0.0
    C1 = 0.0
    B0 = 0.0
    B1 = 0.0
    for k in range(d):
        e = D1[k] - D0[k]
        A += e * e
        C0 += D0[k] * D0[k]
        C1 += D1[k] * D1[k]
        B0 += D0[k] * e
        B1 += D1[k] * e
    r0 = math.sqrt(C0)
    if A == 0.0:  # zero slope: constant difference
        return r0
    r1 = math.sqrt(C1)
    L = math.sqrt(A)
    p0 = B0 / L
    p1 = B1 / L
    # squared distance of the line from the origin: the part of D0 across e
    # (taken from the nearer end point, where it is computed more accurately)
    h2 = 0.0
    if C0 <= C1:
        f = B0 / A
        for k in range(d):
            w = D0[k] - f * (D1[k] - D0[k])
            h2 += w * w
    else:
        f = B1 / A
        for k in range(d):
            w = D1[k] - f * (D1[k] - D0[k])
            h2 += w * w
    if p0 >= 0.0 or p1 <= 0.0:  # the nearest point of the line is not inside
        t1 = (p0 + p1) * ((p0 * p0 + p1 * p1 + h2) / (p1 * r1 + p0 * r0))  # no |p|^3
        t2 = 0.0
        if h2 > 0.0:
            x = L * (p0 + p1) / (p1 * r0 + p0 * r1)
            t2 = h2 * math.asinh(x) / L
        return 0.5 * (t1 + t2)
    # p0 < 0 < p1: every term is positive
    t1 = p1 * r1 - p0 * r0
    t2 = 0.0
    if h2 > 0.0:
        z = p1 * r0 - p0 * r1
        if z > 1e8 * h2:  # asinh(y) = log(2 y) + O(1 / y^2); y itself may overflow
            t2 = h2 * (math.log(2.0 * z) - math.log(h2))
        else:
            t2 = h2 * math.asinh(z / h2)
    return (t1 + t2) / (2.0 * L)


@numba.njit(**_JIT)
def _position(P, T, o, n, j, t, k):  # pragma: no cover - runs compiled
    """Coordinate k at time t of trajectory ``P[o:o+n]`` (held before and after).

    ``j`` is the number of its samples with time <= t.
    """
    if j == 0:
        return P[o, k]
    if j >= n:
        return P[o + n - 1, k]
    t0 = T[o + j - 1]
    if t0 == t:
        return P[o + j - 1, k]
    w = (t - t0) / (T[o + j] - t0)
    return P[o + j - 1, k] + w * (P[o + j, k] - P[o + j - 1, k])


@numba.njit(**_JIT)
def sted_one(PA, TA, a0, na, PB, TB, b0, nb, lo, hi, D0, D1):  # pragma: no cover - compiled
    """(1 / (hi - lo)) ∫_lo^hi |a(t) - b(t)| dt, a and b piecewise linear and held."""
    d = PA.shape[1]
    ja = 0
    while ja < na and TA[a0 + ja] <= lo:
        ja += 1
    jb = 0
    while jb < nb and TB[b0 + jb] <= lo:
        jb += 1
    for k in range(d):
        D0[k] = _position(PA, TA, a0, na, ja, lo, k) - _position(PB, TB, b0, nb, jb, lo, k)
    acc = 0.0
    t = lo
    while t < hi:
        ta = TA[a0 + ja] if ja < na else np.inf
        tb = TB[b0 + jb] if jb < nb else np.inf
        t_next = min(ta, tb, hi)
        if ta == t_next:
            ja += 1
        if tb == t_next:
            jb += 1
        for k in range(d):
            D1[k] = _position(PA, TA, a0, na, ja, t_next, k) - _position(
                PB, TB, b0, nb, jb, t_next, k
            )
        acc += (t_next - t) * mean_norm_linear(D0, D1)
        for k in range(d):
            D0[k] = D1[k]
        t = t_next
    return acc / (hi - lo)


@numba.njit(**_PAR)
def sted_pairs(I, J, XP, XT, XPO, YP, YT, YPO, common, n_blocks):  # pragma: no cover
    """STED of trajectory ``I[q]`` of set X and ``J[q]`` of set Y, for every q.

    ``common``: integrate over the common time span, else from the earlier start to
    the later end, each trajectory held at its end points outside its own span.
    The pairs run in ``n_blocks`` contiguous blocks, in parallel.
    """
    n = I.shape[0]
    d = XP.shape[1]
    out = np.empty(n)
    for blk in numba.prange(n_blocks):
        D0 = np.empty(d)
        D1 = np.empty(d)
        for q in range(blk * n // n_blocks, (blk + 1) * n // n_blocks):
            i = I[q]
            j = J[q]
            a0 = XPO[i]
            na = XPO[i + 1] - a0
            b0 = YPO[j]
            nb = YPO[j + 1] - b0
            sa = XT[a0]
            ea = XT[a0 + na - 1]
            sb = YT[b0]
            eb = YT[b0 + nb - 1]
            if common:
                lo = max(sa, sb)
                hi = min(ea, eb)
            else:
                lo = min(sa, sb)
                hi = max(ea, eb)
            out[q] = sted_one(XP, XT, a0, na, YP, YT, b0, nb, lo, hi, D0, D1)
    return out
