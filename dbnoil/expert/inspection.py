"""Reading a fitted expert: its summary, dwell times and transitions to other clusters.

Functions of an expert's parameters and training record (an
:class:`~dbnoil.expert.dbn.ExpertDBN`, or anything with ``params`` and ``training``):
:func:`summary` (the text of ``expert.summary()`` and ``dbnoil inspect``),
:func:`dwell_time` and :func:`transition_matrix_no_self` (what Fig. 2 (c) draws).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dbnoil.expert.params import ExpertLike, as_params
from dbnoil.expert.vocabulary import remove_self_transitions

__all__ = ["dwell_time", "summary", "transition_matrix_no_self"]


def _training(expert: Any) -> Any:
    return getattr(expert, "training", None)


def dwell_time(expert: ExpertLike) -> np.ndarray:
    """``(M,)`` mean stay per cluster in steps: measured on the training data if there is
    any (``training.dwell_time``), else the Markov chain's ``1 / (1 - T_mm)``
    (:attr:`~dbnoil.expert.params.ExpertParams.expected_dwell_time`)."""
    training = _training(expert)
    if training is not None:
        return training.dwell_time
    return as_params(expert).expected_dwell_time


def transition_matrix_no_self(expert: ExpertLike) -> np.ndarray:
    """``(M, M)`` transition to the next *different* cluster (absorbing rows kept), from
    the training counts when there are any, else from the transition matrix."""
    training = _training(expert)
    base = training.transition_counts if training is not None else as_params(expert).transition
    return remove_self_transitions(base)[0]


def summary(expert: ExpertLike, *, top: int = 3) -> str:
    """A readable account of the model: sizes, clusters, dwell times, likely transitions.

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(
    ...     np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]), np.stack([np.eye(4)] * 2),
    ...     [[0.9, 0.1], [0.0, 1.0]])
    >>> print(summary(model).splitlines()[0])
    ExpertDBN: 2 clusters, generalized state of dimension 4, dt = 0.5 s
    """
    p = as_params(expert)
    training = _training(expert)
    M, d = p.n_clusters, p.dim
    T = np.asarray(p.transition)
    means = np.asarray(p.means)
    lines = [
        f"ExpertDBN: {M} clusters, generalized state of dimension {2 * d}, dt = {p.dt:g} s",
        "  nodes per slice: S (discrete), X~ (generalized state), Z (observation)",
        f"  H = [I_{d} 0], R = diag({', '.join(f'{v:.3g}' for v in np.diag(p.R))})",
    ]
    if training is not None:
        lines.append(
            f"  fitted on {training.lengths.size} trajectories, "
            f"{int(training.lengths.sum())} steps"
        )
    meta = getattr(expert, "metadata", None)
    proj = meta.get("projection") if isinstance(meta, dict) else None
    unit = str(proj.get("units", "m")) if isinstance(proj, dict) else "units"
    pos_hdr = " ".join(f"{'x' + str(i):>9}" for i in range(d))
    vel_hdr = " ".join(f"{'v' + str(i):>9}" for i in range(d))
    lines.append(f"\n  positions in {unit}, velocities and speeds in {unit}/s, dwell in steps")
    lines.append(f"  {'cluster':>7} {pos_hdr} {vel_hdr} {'speed':>9} {'dwell':>6}  likely next (p)")
    dwell = dwell_time(expert)
    for m in range(M):
        # significant digits: km/s or degrees/s would read 0.00 with fixed decimals
        pos = " ".join(f"{v:9.4g}" for v in means[m, :d])
        vel = " ".join(f"{v:9.3g}" for v in means[m, d:])
        speed = float(np.linalg.norm(means[m, d:]))
        row = T[m].copy()
        order = [j for j in np.argsort(-row, kind="stable") if row[j] > 0][:top]
        nxt = ", ".join(f"{j} ({row[j]:.2f})" for j in order)
        dw = "inf" if not np.isfinite(dwell[m]) else f"{dwell[m]:.1f}"
        lines.append(f"  {m:>7} {pos} {vel} {speed:9.3g} {dw:>6}  {nxt}")
    absorbing = np.nonzero(np.isclose(np.diag(T), 1.0))[0]
    if absorbing.size:
        lines.append(f"\n  absorbing clusters (never left): {', '.join(map(str, absorbing))}")
    return "\n".join(lines)
