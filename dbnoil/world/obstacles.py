"""How the teacher's field goes around the disks of ``world.obstacles``.

The teacher's velocity ``f(x)`` (:func:`dbnoil.world.teacher.force_field`) is modulated
as in Khansari-Zadeh and Billard (2012, "A dynamical system approach to realtime
obstacle avoidance", Autonomous Robots 32(4), 433-454, eqs. (10)-(21) there)::

    x_dot = M(x) f(x),   M(x) = prod_k E_k(x) D_k(x) E_k(x)^T,

for each disk ``k`` of centre ``c_k`` and radius ``R_k``: ``Gamma_k(x) = (|x - c_k| /
(R_k + m))^2`` with ``m`` the safety margin (``teacher.obstacle_margin``), ``E_k = [n_k,
t_k]`` the unit normal ``n_k = (x - c_k) / |x - c_k|`` and tangent ``t_k`` (``n_k``
turned by 90 degrees), and ``D_k = diag(1 - w_k / Gamma_k, 1 + w_k / Gamma_k)``. The
component of ``f`` towards the disk shrinks to zero on the margin's circle while the
tangential one doubles there: a deflection that grows near the disk and vanishes far
from it (``1 / Gamma_k`` falls as the squared distance), so the teacher slides around
the disk and goes on to the goal. The weights ``w_k = prod_{i != k} (Gamma_i - 1) /
((Gamma_k - 1) + (Gamma_i - 1))`` (their eq. (20)) let the nearest disk dominate when
several are close; one disk has ``w = 1``. Inside the margin (``Gamma < 1``) the normal
factor is negative: the field pushes out again. Where ``f`` already points away from a
disk (``n_k . f >= 0``) that disk leaves it unchanged (their tail-effect rule), so the
teacher does not wander back around a disk it has passed.

The paper's experiments have no obstacle; this is dbnoil's choice for the
``obstacle`` scenario (:mod:`dbnoil.world.scenarios`), where heading straight for the
goal fails.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dbnoil.errors import ConfigError

__all__ = ["avoid_obstacles"]

#: Below this, ``Gamma - 1`` counts as zero in the weights (a point on a margin's circle).
_TINY = 1e-12


def avoid_obstacles(
    positions: Any, velocities: Any, obstacles: Any, margin: float = 0.0
) -> np.ndarray:
    """The velocities ``f(x)`` modulated to go around the disks (Khansari-Zadeh and
    Billard 2012, see the module's docstring).

    Parameters
    ----------
    positions:
        Positions ``x``, shape ``(..., 2)`` (the plane).
    velocities:
        The field ``f(x)`` at those positions, the same shape.
    obstacles:
        Disks ``(x, y, radius)``, shape ``(K, 3)`` (``world.obstacles``); none gives
        ``velocities`` back unchanged (a copy).
    margin:
        Safety margin ``m >= 0`` (units) added to every radius: the modulated field's
        normal component vanishes at ``R_k + m`` from the centre.

    Returns
    -------
    numpy.ndarray
        The modulated velocities, float64, the shape of ``velocities``.

    Raises
    ------
    ConfigError
        If the shapes do not fit or ``margin`` is negative or not finite.

    Examples
    --------
    Heading straight at a disk of radius 2 from 4 units away (``Gamma = 4``), slightly off
    its axis: the normal part of the motion shrinks by ``1 - 1/4``, the tangential part
    grows by ``1 + 1/4``. Far away the field is almost unchanged:

    >>> v = avoid_obstacles([[4.0, 0.0], [40.0, 0.0]], [[-1.0, 0.1], [-1.0, 0.1]], [(0.0, 0.0, 2.0)])
    >>> v.round(4).tolist()
    [[-0.75, 0.125], [-0.9975, 0.1003]]
    >>> avoid_obstacles([[4.0, 0.0]], [[1.0, 0.0]], [(0.0, 0.0, 2.0)]).tolist()  # moving away
    [[1.0, 0.0]]
    """
    try:
        x = np.asarray(positions, dtype=np.float64)
        f = np.array(velocities, dtype=np.float64)
        disks = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError):
        raise ConfigError(
            "positions, velocities and obstacles must be numeric arrays (obstacles: rows "
            "of x, y, radius)"
        ) from None
    if x.shape[-1:] != (2,) or f.shape[-1:] != (2,):
        raise ConfigError(
            f"obstacles are disks in the plane: positions and velocities need a last axis of "
            f"2, got {x.shape} and {f.shape}"
        )
    if not (np.isfinite(margin) and margin >= 0):
        raise ConfigError(f"margin must be a finite number >= 0, got {margin!r}")
    if disks.shape[0] == 0:
        return f
    x, f = np.broadcast_arrays(x, f)
    rel = x[..., None, :] - disks[:, :2]  # (..., K, 2)
    dist = np.hypot(rel[..., 0], rel[..., 1])  # (..., K)
    gamma = (dist / (disks[:, 2] + float(margin))) ** 2
    safe = np.where(dist > 0, dist, 1.0)
    n = rel / safe[..., None]
    n[dist == 0] = (1.0, 0.0)  # the centre itself: any direction
    t = np.stack((-n[..., 1], n[..., 0]), axis=-1)
    excess = np.maximum(gamma - 1.0, _TINY)
    K = disks.shape[0]
    weights = np.ones_like(gamma)
    for k in range(K):
        for i in range(K):
            if i != k:
                weights[..., k] *= excess[..., i] / (excess[..., k] + excess[..., i])
    towards = np.einsum("...kj,...j->...k", n, f) < 0  # f points into disk k's side
    out = f.copy()
    for k in range(K):
        w = np.where(towards[..., k], weights[..., k] / gamma[..., k], 0.0)
        fn = np.einsum("...j,...j->...", n[..., k, :], out)
        ft = np.einsum("...j,...j->...", t[..., k, :], out)
        out = (1.0 - w)[..., None] * fn[..., None] * n[..., k, :] + (1.0 + w)[
            ..., None
        ] * ft[..., None] * t[..., k, :]
    return out
