"""Trajectory distances of the paper's evaluation (Section III-C, Table II): STED and SSPD.

* :func:`sted`, the Spatio-Temporal Euclidean Distance (Nanni and Pedreschi 2006,
  "Time-focused clustering of trajectories of moving objects"): the time average of
  the Euclidean distance between the two trajectories' positions, each linearly
  interpolated between its samples, ``(1/|T|) ∫_T ||a(t) - b(t)|| dt``. It compares
  *when* the trajectories are where.
* :func:`sspd`, the Symmetrized Segment-Path Distance (Besse et al. 2016, "Review
  and perspective for distance-based clustering of vehicle trajectories"):
  ``SPD(a, b)`` (:func:`spd`) is the mean over the points of ``a`` of the distance
  to the nearest segment of ``b``, and ``SSPD = (SPD(a, b) + SPD(b, a)) / 2``. It
  compares shapes and ignores time.
* :func:`cdist`, :func:`pdist` and :func:`paired`: either distance for many pairs at once.

Layout (after traj-dist): every function takes ``method="fast"`` (default) or
``method="reference"``. The fast path runs compiled loops
(:mod:`dbnoil._kernels.metrics`, numba, parallel over pairs; numba is imported on
first use, never by ``import dbnoil.evaluation.metrics``); the reference is the readable
numpy code below (:func:`_spd_reference`, :func:`_sted_reference`), one pair at a
time. The tests check that both agree.

Inputs are validated the same way on both paths: each trajectory is an array-like
of real numbers of shape ``(n, d)``, ``n >= 2`` samples of ``d >= 1`` coordinates,
all finite, with the same ``d`` throughout one call. Anything else raises
:class:`~dbnoil.errors.DataFormatError` naming the argument (and the trajectory and
row, also kept as the error's ``field``, ``trajectory`` and ``row`` attributes);
an option out of range raises :class:`~dbnoil.errors.ConfigError` (the checks:
:mod:`dbnoil.evaluation.trajectory_input`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.evaluation.trajectory_input import (
    Method,
    Metric,
    Unequal,
    _as_collection,
    _as_dt,
    _as_pair,
    _as_times,
    _as_times_list,
    _check_dims,
    _check_method,
    _check_metric,
    _check_overlap,
    _check_sted_only,
    _check_unequal,
    _error,
    _span,
)

__all__ = ["Method", "Metric", "Unequal", "cdist", "paired", "pdist", "spd", "sspd", "sted"]

#: consecutive segments per bounding box in the fast SSPD (8 to 16 time about the same)
_CHUNK = 8
#: blocks of pairs the parallel kernels share among numba's threads
_BLOCKS = 256


# ---------------------------------------------------------------------------
# Public functions
# ---------------------------------------------------------------------------


def spd(a: Any, b: Any, *, method: Method = "fast") -> float:
    """Segment-Path Distance from ``a`` to ``b`` (directed; Besse et al. 2016).

    The mean over the points ``a_i`` of ``min_j dist(a_i, [b_j, b_{j+1}])``, the
    distance from a point to a segment being the distance to its nearest point
    (the orthogonal projection onto the segment's line, clamped to the segment).

    Parameters
    ----------
    a, b:
        Trajectories, array-likes of shape ``(n, d)`` and ``(m, d)``, ``n, m >= 2``.
    method:
        ``"fast"`` (compiled) or ``"reference"`` (numpy).

    Raises
    ------
    DataFormatError
        ``a`` or ``b`` is not a finite numeric ``(n, d)`` array with ``n >= 2``, or
        their ``d`` differ.
    """
    _check_method(method)
    a, b = _as_pair(a, b)
    if method == "reference":
        return _spd_reference(a, b)
    from dbnoil._kernels import metrics as K

    P = a
    _, _, S, V, L2, INV, LO, HI, CS, CO = _pack_segments([b])
    lbs = np.empty(CO[1])
    buf = np.empty(_CHUNK)
    return float(K.spd_one(P, 0, P.shape[0], S, V, L2, INV, LO, HI, CS, 0, CO[1], lbs, buf))


def sspd(a: Any, b: Any, *, method: Method = "fast") -> float:
    """Symmetrized Segment-Path Distance (Besse et al. 2016): ``(SPD(a,b) + SPD(b,a)) / 2``.

    A shape distance: it does not depend on the sampling times, on the direction of
    travel, nor on where along a straight stretch the samples lie (inserting
    collinear points into a segment of ``b`` leaves ``SPD(a, b)`` unchanged). It is
    0 when both trajectories have the same points, is symmetric and is >= 0.

    Parameters
    ----------
    a, b:
        Trajectories, array-likes of shape ``(n, d)`` and ``(m, d)``, ``n, m >= 2``.
    method:
        ``"fast"`` (compiled) or ``"reference"`` (numpy).

    Returns
    -------
    float
        The distance, in the trajectories' units.

    Raises
    ------
    DataFormatError
        As :func:`spd`.
    ConfigError
        ``method`` is not one of the allowed values.

    Examples
    --------
    Two parallel segments one unit apart, the second sampled at three points:

    >>> sspd([[0, 0], [2, 0]], [[0, 1], [1, 1], [2, 1]])
    1.0
    >>> sspd([[0, 0], [2, 0]], [[0, 1], [1, 1], [2, 1]], method="reference")
    1.0
    """
    _check_method(method)
    a, b = _as_pair(a, b)
    if method == "reference":
        return _sspd_reference(a, b)
    return float(_sspd_fast([a], [b], np.zeros(1, np.int64), np.zeros(1, np.int64))[0])


def sted(
    a: Any,
    b: Any,
    *,
    dt: float = 1.0,
    times_a: Any = None,
    times_b: Any = None,
    unequal: Unequal = "hold",
    method: Method = "fast",
) -> float:
    """Spatio-Temporal Euclidean Distance (Nanni and Pedreschi 2006).

    ``(1 / |T|) ∫_T ||a(t) - b(t)|| dt``, where ``a(t)`` and ``b(t)`` interpolate
    linearly between the samples. The integral is computed exactly: between two
    consecutive sample times of either trajectory the difference ``a(t) - b(t)``
    is linear in ``t``, and the mean of the norm of a linear function has a closed
    form (``∫ sqrt(quadratic)``), evaluated without catastrophic cancellation
    (including a constant difference and a difference that passes through 0).

    Parameters
    ----------
    a, b:
        Trajectories, array-likes of shape ``(n, d)`` and ``(m, d)``, ``n, m >= 2``.
    dt:
        Sampling period used for a trajectory without explicit times: sample ``k``
        is at time ``k * dt`` (both trajectories start at 0).
    times_a, times_b:
        Sample times, 1-D, one per sample, finite and strictly increasing.
    unequal:
        What to do where the two trajectories do not cover the same time span.

        * ``"hold"`` (default): each trajectory stays at its first position before
          its first sample and at its last position after its last sample (a
          goal-reaching trajectory that stops early has arrived and stays there);
          ``T`` runs from the earlier start to the later end, so with the default
          times ``T = [0, max end]``.
        * ``"common"``: ``T`` is the common span only, from the later start to
          the earlier end; it must not be empty.
    method:
        ``"fast"`` (compiled) or ``"reference"`` (numpy).

    Raises
    ------
    DataFormatError
        A trajectory is malformed (see :func:`spd`), ``dt`` is not a finite
        positive number, a times array is not 1-D with one finite, strictly
        increasing time per sample, or ``unequal="common"`` and the spans do not
        overlap.
    ConfigError
        ``unequal`` or ``method`` is not one of the allowed values.

    Returns
    -------
    float
        The time-averaged distance, in the trajectories' units.

    Examples
    --------
    Two walks side by side, three units apart at every moment:

    >>> sted([[0, 0], [1, 0]], [[0, 3], [1, 3]])
    3.0

    A walk of one step against an agent that stays at the start for two steps:
    ``"hold"`` keeps the walker at its end for the second step, ``"common"``
    compares the first step only.

    >>> sted([[0, 0], [1, 0]], [[0, 0], [0, 0], [0, 0]])
    0.75
    >>> sted([[0, 0], [1, 0]], [[0, 0], [0, 0], [0, 0]], unequal="common")
    0.5
    """
    _check_method(method)
    common = _check_unequal(unequal)
    a, b = _as_pair(a, b)
    dt = _as_dt(dt)
    ta = _as_times(times_a, a.shape[0], dt, "times_a")
    tb = _as_times(times_b, b.shape[0], dt, "times_b")
    lo, hi = _span(ta, tb, common)
    if hi <= lo:
        raise DataFormatError(
            f'unequal="common" needs overlapping time spans, but a covers '
            f"[{ta[0]:g}, {ta[-1]:g}] and b covers [{tb[0]:g}, {tb[-1]:g}]",
            field="times_b",
        )
    if method == "reference":
        return _sted_reference(a, ta, b, tb, common)
    out = _sted_fast([a], [ta], [b], [tb], np.zeros(1, np.int64), np.zeros(1, np.int64), common)
    return float(out[0])


def cdist(
    As: Any,
    Bs: Any,
    metric: Metric = "sspd",
    *,
    method: Method = "fast",
    n_jobs: int | None = None,
    dt: float = 1.0,
    times_a: Sequence[Any] | None = None,
    times_b: Sequence[Any] | None = None,
    unequal: Unequal = "hold",
) -> np.ndarray:
    """Distances between every trajectory of ``As`` and every trajectory of ``Bs``.

    Parameters
    ----------
    As, Bs:
        Sequences of trajectories (each an array-like ``(n_i, d)``, the lengths may
        differ, ``d`` may not), or 3-D arrays ``(k, n, d)``. Either may be empty.
    metric:
        ``"sspd"`` (:func:`sspd`) or ``"sted"`` (:func:`sted`).
    method:
        ``"fast"``: compiled, parallel over the pairs; per-trajectory data
        (segment vectors, inverse squared lengths, bounding boxes) are built once
        per call. ``"reference"``: the numpy reference, pair by pair.
    n_jobs:
        Threads of the fast path: ``None`` (numba's current setting, by default one
        per core, or ``NUMBA_NUM_THREADS``), ``-1`` (all of numba's threads) or a
        number from 1 to ``numba.config.NUMBA_NUM_THREADS``. Restored afterwards.
    dt, unequal:
        STED only, as in :func:`sted`.
    times_a, times_b:
        STED only: ``None`` (times ``k * dt``) or one times array (or ``None``) per
        trajectory of ``As`` / ``Bs``.

    Returns
    -------
    numpy.ndarray
        ``(len(As), len(Bs))`` float64, entry ``[i, j]`` the distance of ``As[i]``
        and ``Bs[j]``.

    Raises
    ------
    DataFormatError
        A trajectory is malformed (as :func:`spd` says), naming it by its index.
    ConfigError
        An option is out of range, or a STED option is given for SSPD.

    Examples
    --------
    >>> import numpy as np
    >>> line = [[0, 0], [1, 0], [2, 0]]
    >>> above = [[0, 1], [2, 1]]
    >>> cdist([line, above], [line, above]).round(6)
    array([[0., 1.],
           [1., 0.]])
    >>> beside = [[0, 1], [1, 1], [2, 1]]  # one unit away at every sample time
    >>> cdist([line], [beside, line], "sted", dt=0.5).round(6)
    array([[1., 0.]])
    """
    A, B = _two_collections(As, Bs, metric, method, unequal, dt, times_a, times_b)
    I = np.repeat(np.arange(len(A), dtype=np.int64), len(B))
    J = np.tile(np.arange(len(B), dtype=np.int64), len(A))
    out = _of_pairs(A, B, I, J, metric, method, n_jobs, dt, times_a, times_b, unequal)
    return out.reshape(len(A), len(B))


def pdist(
    As: Any,
    metric: Metric = "sspd",
    *,
    square: bool = False,
    method: Method = "fast",
    n_jobs: int | None = None,
    dt: float = 1.0,
    times: Sequence[Any] | None = None,
    unequal: Unequal = "hold",
) -> np.ndarray:
    """Distances between all pairs of trajectories of ``As``, each pair computed once.

    Returns the condensed vector of :func:`scipy.spatial.distance.pdist`: for
    ``k = len(As)``, the ``k (k - 1) / 2`` distances of pairs ``(i, j)``, ``i < j``,
    in the order ``(0, 1), (0, 2), ..., (0, k-1), (1, 2), ...``
    (``scipy.spatial.distance.squareform`` turns it into the square matrix). With
    ``square=True``, the symmetric ``(k, k)`` matrix instead, with a zero diagonal.
    ``times`` is ``times_a`` of :func:`cdist`; the other parameters are those of
    :func:`cdist`.
    """
    _check_metric(metric)
    _check_method(method)
    common = _check_unequal(unequal)
    _check_sted_only(metric, dt=dt, times=times, unequal=unequal)
    A = _as_collection(As, "As")
    _check_dims(A, "As", A, "As")
    k = len(A)
    I, J = np.triu_indices(k, 1)
    I = I.astype(np.int64)
    J = J.astype(np.int64)
    if metric == "sspd":
        out = _run_sspd(A, A, I, J, method, n_jobs)
    else:
        dt = _as_dt(dt)
        TA = _as_times_list(times, A, dt, "times")
        _check_overlap(TA, TA, I, J, common, "As", "As")
        out = _run_sted(A, TA, A, TA, I, J, common, method, n_jobs)
    if not square:
        return out
    full = np.zeros((k, k))
    full[I, J] = out
    full[J, I] = out
    return full


def paired(
    As: Any,
    Bs: Any,
    metric: Metric = "sspd",
    *,
    method: Method = "fast",
    n_jobs: int | None = None,
    dt: float = 1.0,
    times_a: Sequence[Any] | None = None,
    times_b: Sequence[Any] | None = None,
    unequal: Unequal = "hold",
) -> np.ndarray:
    """The distance of ``As[i]`` and ``Bs[i]`` for every ``i``, in one compiled call.

    The diagonal of :func:`cdist` without the rest of the matrix (like scikit-learn's
    ``paired_distances``): entry ``i`` is ``sspd(As[i], Bs[i])`` or ``sted(As[i],
    Bs[i], ...)``, the same bits. The parameters are those of :func:`cdist`; ``As``
    and ``Bs`` must have the same number of trajectories.

    >>> paired([[[0, 0], [2, 0]], [[0, 0], [1, 0]]], [[[0, 1], [2, 1]], [[0, 3], [1, 3]]], "sted")
    array([1., 3.])
    """
    A, B = _two_collections(As, Bs, metric, method, unequal, dt, times_a, times_b)
    if len(A) != len(B):
        raise _error(
            f"paired distances need as many trajectories in Bs as in As, got {len(B)} "
            f"and {len(A)}",
            field="Bs",
        )
    I = np.arange(len(A), dtype=np.int64)
    return _of_pairs(A, B, I, I, metric, method, n_jobs, dt, times_a, times_b, unequal)


def _two_collections(
    As: Any,
    Bs: Any,
    metric: str,
    method: str,
    unequal: str,
    dt: float,
    times_a: Sequence[Any] | None,
    times_b: Sequence[Any] | None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The options and the two sets of :func:`cdist` and :func:`paired`, checked."""
    _check_metric(metric)
    _check_method(method)
    _check_unequal(unequal)
    _check_sted_only(metric, dt=dt, times_a=times_a, times_b=times_b, unequal=unequal)
    A = _as_collection(As, "As")
    B = _as_collection(Bs, "Bs")
    _check_dims(A, "As", B, "Bs")
    return A, B


def _of_pairs(
    A: list[np.ndarray],
    B: list[np.ndarray],
    I: np.ndarray,
    J: np.ndarray,
    metric: str,
    method: str,
    n_jobs: int | None,
    dt: float,
    times_a: Sequence[Any] | None,
    times_b: Sequence[Any] | None,
    unequal: str,
) -> np.ndarray:
    """The distances of the pairs ``(A[I[k]], B[J[k]])``."""
    if metric == "sspd":
        return _run_sspd(A, B, I, J, method, n_jobs)
    common = _check_unequal(unequal)
    dt = _as_dt(dt)
    TA = _as_times_list(times_a, A, dt, "times_a")
    TB = _as_times_list(times_b, B, dt, "times_b")
    _check_overlap(TA, TB, I, J, common, "As", "Bs")
    return _run_sted(A, TA, B, TB, I, J, common, method, n_jobs)


# ---------------------------------------------------------------------------
# Reference implementations: plain numpy, one pair at a time
# ---------------------------------------------------------------------------


def _point_segment_sq_reference(p: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Squared distances ``(n, m)`` from points ``p (n, d)`` to segments ``start->end (m, d)``."""
    vec = end - start  # (m, d)
    len2 = _dot_last(vec, vec)
    w = p[:, None, :] - start[None, :, :]  # (n, m, d)
    dot = _dot_last(w, vec[None, :, :])
    # projection parameter along each segment, clamped to [0, 1]; a zero-length
    # segment is its start point
    with np.errstate(divide="ignore", invalid="ignore"):
        t = dot / len2
    t = np.where(dot <= 0.0, 0.0, np.where(dot >= len2, 1.0, t))
    diff = w - t[:, :, None] * vec[None, :, :]
    return _dot_last(diff, diff)


def _dot_last(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Sum of ``x * y`` over the last axis, added in coordinate order.

    The compiled kernel adds in the same order, so a point at a segment's end gives
    exactly ``dot == |v|^2`` on both paths (the projection is then exactly 1, and the
    distance of a trajectory's own points exactly 0).
    """
    acc = x[..., 0] * y[..., 0]
    for k in range(1, x.shape[-1]):
        acc = acc + x[..., k] * y[..., k]
    return acc


def _spd_reference(a: np.ndarray, b: np.ndarray) -> float:
    """SPD(a, b): mean over the points of ``a`` of the distance to the polyline ``b``."""
    sq = _point_segment_sq_reference(a, b[:-1], b[1:])
    return float(np.mean(np.sqrt(sq.min(axis=1))))


def _sspd_reference(a: np.ndarray, b: np.ndarray) -> float:
    return 0.5 * (_spd_reference(a, b) + _spd_reference(b, a))


def _mean_norm_linear_reference(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """``∫_0^1 |d0 + s (d1 - d0)| ds`` for each row of ``d0, d1 (m, d)``, in closed form.

    With ``e = d1 - d0``, ``L = |e|``, ``p = d . e / L`` the signed position along the
    motion (``p1 = p0 + L``) and ``h`` the distance of the line ``d0 + s e`` from the
    origin, ``|d| = sqrt(p^2 + h^2)`` and, substituting ``p`` for ``s``,

        ∫_0^1 |d| ds = [p r + h^2 asinh(p / h)]_{p0}^{p1} / (2 L),   r = |d|,

    (``h = 0``: the norm is ``|p|``, a linear function, and the ``asinh`` term is 0;
    ``L = 0``: the difference is constant, ``|d0|``). Where ``p0`` and ``p1`` have the
    same sign, the closest approach lies outside the piece and both differences in
    the bracket cancel when ``L`` is small against ``|p|``; there they are replaced
    by the exact rearrangements (multiply by the conjugates)

        p1 r1 - p0 r0 = L (p0 + p1) (p0^2 + p1^2 + h^2) / (p1 r1 + p0 r0),
        asinh(p1/h) - asinh(p0/h) = asinh(L (p0 + p1) / (p1 r0 + p0 r1)).

    (The textbook bracket alone is off by 10 % and more for a nearly constant
    difference far from 0.)
    """
    e = d1 - d0
    L = np.sqrt(np.sum(e * e, axis=1))
    r0 = np.sqrt(np.sum(d0 * d0, axis=1))
    r1 = np.sqrt(np.sum(d1 * d1, axis=1))
    moving = L > 0
    Ls = np.where(moving, L, 1.0)
    p0 = np.sum(d0 * e, axis=1) / Ls
    p1 = np.sum(d1 * e, axis=1) / Ls
    # h^2 = |d|^2 - p^2, as the squared part across e of the end nearer to 0 (no
    # cancellation; exactly 0 where that end is 0)
    near0 = (r0 <= r1)[:, None]
    d_near = np.where(near0, d0, d1)
    p_near = np.where(near0[:, 0], p0, p1)
    across = d_near - (p_near / Ls)[:, None] * e
    h2 = np.sum(across * across, axis=1)
    h = np.sqrt(h2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # closest approach inside the piece (p0 < 0 < p1): every term is positive
        inside_bracket = (
            p1 * r1
            - p0 * r0
            + np.where(h2 > 0, h2 * (np.arcsinh(p1 / h) - np.arcsinh(p0 / h)), 0.0)
        )
        inside = inside_bracket / (2.0 * Ls)
        # outside: the rearranged bracket, divided by L
        first = (p0 + p1) * ((p0 * p0 + p1 * p1 + h2) / (p1 * r1 + p0 * r0))
        second = np.where(h2 > 0, h2 * np.arcsinh(L * (p0 + p1) / (p1 * r0 + p0 * r1)) / Ls, 0.0)
        outside = 0.5 * (first + second)
    crosses = (p0 < 0) & (p1 > 0)
    return np.where(moving, np.where(crosses, inside, outside), r0)


def _sted_reference(
    a: np.ndarray, ta: np.ndarray, b: np.ndarray, tb: np.ndarray, common: bool
) -> float:
    """STED: merge both sample grids, interpolate, integrate each linear piece exactly."""
    lo, hi = _span(ta, tb, common)
    grid = np.union1d(ta, tb)
    grid = np.concatenate(([lo], grid[(grid > lo) & (grid < hi)], [hi]))
    # np.interp holds the end values outside the samples: exactly the "hold" rule
    pa = np.column_stack([np.interp(grid, ta, a[:, k]) for k in range(a.shape[1])])
    pb = np.column_stack([np.interp(grid, tb, b[:, k]) for k in range(b.shape[1])])
    diff = pa - pb
    pieces = _mean_norm_linear_reference(diff[:-1], diff[1:])
    return float(np.sum(np.diff(grid) * pieces) / (hi - lo))


# ---------------------------------------------------------------------------
# Fast paths: pack once, run the compiled pair kernels
# ---------------------------------------------------------------------------


def _pack_points(trajs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    d = trajs[0].shape[1] if trajs else 1
    PO = np.zeros(len(trajs) + 1, dtype=np.int64)
    PO[1:] = np.cumsum([t.shape[0] for t in trajs])
    P = np.concatenate(trajs) if trajs else np.empty((0, d))
    return np.ascontiguousarray(P, dtype=np.float64), PO


def _pack_segments(trajs: list[np.ndarray], chunk: int = _CHUNK) -> tuple[np.ndarray, ...]:
    """The packed set of :mod:`dbnoil._kernels.metrics`: points, segments, chunk boxes."""
    P, PO = _pack_points(trajs)
    d = P.shape[1]
    starts = [t[:-1] for t in trajs]
    vecs = [np.diff(t, axis=0) for t in trajs]
    S = np.ascontiguousarray(np.concatenate(starts).T) if trajs else np.empty((d, 0))
    V = np.ascontiguousarray(np.concatenate(vecs).T) if trajs else np.empty((d, 0))
    L2 = _dot_last(V.T, V.T) if V.shape[1] else np.zeros(0)
    with np.errstate(divide="ignore", over="ignore"):
        INV = np.where(L2 > 0, 1.0 / np.where(L2 > 0, L2, 1.0), 0.0)
    INV = np.minimum(INV, np.finfo(np.float64).max)  # finite: no inf * 0 in the kernel
    n_seg = [t.shape[0] - 1 for t in trajs]
    CO = np.zeros(len(trajs) + 1, dtype=np.int64)
    CO[1:] = np.cumsum([-(-m // chunk) for m in n_seg])
    seg_off = np.concatenate(([0], np.cumsum(n_seg))).astype(np.int64)
    CS = np.empty(CO[-1] + 1, dtype=np.int64)
    for t, m in enumerate(n_seg):
        CS[CO[t] : CO[t + 1]] = seg_off[t] + np.arange(0, m, chunk)
    CS[-1] = seg_off[-1]
    # box of chunk c: min / max over the start and end points of its segments
    E = np.concatenate([t[1:] for t in trajs]).T if trajs else S
    lo_pts = np.minimum(S, E)
    hi_pts = np.maximum(S, E)
    if CO[-1] > 0:
        LO = np.ascontiguousarray(np.minimum.reduceat(lo_pts, CS[:-1], axis=1))
        HI = np.ascontiguousarray(np.maximum.reduceat(hi_pts, CS[:-1], axis=1))
    else:
        LO = np.empty((d, 0))
        HI = np.empty((d, 0))
    return (P, PO, S, V, L2, INV, LO, HI, CS, CO)


#: Fewer pairs than this run on one thread: waking numba's pool costs more than they do
#: (on a busy machine a parallel region of one pair took 36 ms, against 0.15 ms on one).
PARALLEL_MIN_PAIRS = 64


@contextlib.contextmanager
def _threads_for(n_pairs: int) -> Iterator[None]:
    """Run the enclosed kernel call on one thread when there are few pairs."""
    if n_pairs >= PARALLEL_MIN_PAIRS:
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _sspd_fast(
    A: list[np.ndarray], B: list[np.ndarray], I: np.ndarray, J: np.ndarray
) -> np.ndarray:
    from dbnoil._kernels import metrics as K

    X = _pack_segments(A)
    Y = X if B is A else _pack_segments(B)
    with _threads_for(I.shape[0]):
        return K.sspd_pairs(I, J, X, Y, min(I.shape[0], _BLOCKS))


def _sted_fast(
    A: list[np.ndarray],
    TA: list[np.ndarray],
    B: list[np.ndarray],
    TB: list[np.ndarray],
    I: np.ndarray,
    J: np.ndarray,
    common: bool,
) -> np.ndarray:
    from dbnoil._kernels import metrics as K

    XP, XPO = _pack_points(A)
    XT = np.concatenate(TA) if TA else np.empty(0)
    if B is A:
        YP, YPO, YT = XP, XPO, XT
    else:
        YP, YPO = _pack_points(B)
        YT = np.concatenate(TB) if TB else np.empty(0)
    with _threads_for(I.shape[0]):
        return K.sted_pairs(
            I, J, XP, XT, XPO, YP, YT, YPO, bool(common), min(I.shape[0], _BLOCKS)
        )


def _run_sspd(
    A: list[np.ndarray],
    B: list[np.ndarray],
    I: np.ndarray,
    J: np.ndarray,
    method: str,
    n_jobs: int | None,
) -> np.ndarray:
    if I.shape[0] == 0:
        return np.zeros(0)
    if method == "reference":
        return np.array([_sspd_reference(A[i], B[j]) for i, j in zip(I, J, strict=True)])
    with _threads(n_jobs):
        return _sspd_fast(A, B, I, J)


def _run_sted(
    A: list[np.ndarray],
    TA: list[np.ndarray],
    B: list[np.ndarray],
    TB: list[np.ndarray],
    I: np.ndarray,
    J: np.ndarray,
    common: bool,
    method: str,
    n_jobs: int | None,
) -> np.ndarray:
    if I.shape[0] == 0:
        return np.zeros(0)
    if method == "reference":
        return np.array(
            [_sted_reference(A[i], TA[i], B[j], TB[j], common) for i, j in zip(I, J, strict=True)]
        )
    with _threads(n_jobs):
        return _sted_fast(A, TA, B, TB, I, J, common)


@contextmanager
def _threads(n_jobs: int | None) -> Iterator[None]:
    """Run the block with ``n_jobs`` numba threads (None: leave numba's setting)."""
    if n_jobs is None:
        yield
        return
    import numba

    most = int(numba.config.NUMBA_NUM_THREADS)
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)):
        raise ConfigError(f"n_jobs must be None, -1 or an integer, got {n_jobs!r}")
    n = most if n_jobs == -1 else int(n_jobs)
    if not 1 <= n <= most:
        raise ConfigError(
            f"n_jobs must be None, -1 or between 1 and {most} (numba's NUMBA_NUM_THREADS), "
            f"got {n_jobs}"
        )
    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(before)
