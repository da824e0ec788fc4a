"""Reading a fitted expert: its summary, dwell times and transitions to other clusters.

Functions of an expert's parameters and training record (an
:class:`~dbnoil.expert.dbn.ExpertDBN`, or anything with ``params`` and ``training``):
:func:`summary` (the text of ``expert.summary()`` and ``dbnoil inspect``),
:func:`dwell_time` and :func:`transition_matrix_no_self` (what Fig. 2 (c) draws), and
:func:`query` / :func:`query_lines` (what ``dbnoil query`` prints about a state).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dbnoil.expert.checks import far_state_note
from dbnoil.expert.inference import (
    cluster_posterior,
    nearest_cluster,
    next_cluster_distribution,
    predict_generalized_state,
)
from dbnoil.expert.params import ExpertLike, as_params
from dbnoil.expert.vocabulary import remove_self_transitions

__all__ = ["dwell_time", "query", "query_lines", "summary", "transition_matrix_no_self"]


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


def query(expert: ExpertLike, state: Any, *, k: int = 1, top: int = 3) -> dict[str, Any]:
    """The expert's answers about one state (``dbnoil query``'s, JSON-ready): the activated
    cluster (eq. (5)); for a whole generalized state ``(2d,)`` also the posterior's ``top``
    clusters, whether the state is far from every cluster (and the note saying what that
    means), and the ``k``-step predicted state; ``P(S_t+k | S_t)``'s ``top`` clusters.

    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]),
    ...                                   np.stack([np.eye(4)] * 2), [[0.9, 0.1], [0.0, 1.0]])
    >>> answer = query(model, [4.0, 0.5, 0.0, 1.0], k=2)
    >>> answer["activated_cluster"], answer["next_cluster"]
    (1, 1)
    """
    p = as_params(expert)
    s = [float(v) for v in state]
    x = np.asarray(s)
    full = len(s) == 2 * p.dim
    m = int(nearest_cluster(p.means, x))
    entry: dict[str, Any] = {"state": list(state), "activated_cluster": m}
    if full:
        # far from every cluster, eq. (5) and the posterior may disagree: say so
        note = far_state_note(p, x)
        entry["far_from_every_cluster"] = note is not None
        if note is not None:
            entry["note"] = note
        post = cluster_posterior(p.means, p.covariances, p.cluster_prior, x)
        entry["posterior_top"] = [
            [int(j), float(post[j])] for j in np.argsort(-post, kind="stable")[:top]
        ]
    nxt = next_cluster_distribution(p.transition, m, k)
    entry["k"] = k
    entry["next_cluster"] = int(np.argmax(nxt))
    entry["next_cluster_top"] = [
        [int(j), float(nxt[j])] for j in np.argsort(-nxt, kind="stable")[:top]
    ]
    if full:
        pred = predict_generalized_state(p.A, p.offsets, p.noise, p.transition, x, m, k)
        entry["predicted_state_mean"] = [float(v) for v in pred.gaussian.mean]
        entry["predicted_state_std"] = [float(v) for v in np.sqrt(np.diag(pred.gaussian.cov))]
    return entry


def query_lines(entry: dict[str, Any]) -> list[str]:
    """:func:`query`'s answer as the lines ``dbnoil query`` prints."""
    e = entry
    lines = [f"state {e['state']}"]
    mode = e["posterior_top"][0][0] if "posterior_top" in e else e["activated_cluster"]
    why = (
        f"; the posterior's mode is {mode}: eq. (5) takes the nearest centroid, the posterior "
        "weighs each cluster's covariance and prior"
        if mode != e["activated_cluster"]
        else ""
    )
    lines.append(f"  activated cluster (eq. (5), nearest centroid): {e['activated_cluster']}{why}")
    if "posterior_top" in e:
        top = ", ".join(f"{j} ({p:.3f})" for j, p in e["posterior_top"])
        lines.append(f"  P(S | X~) top: {top}")
    if "note" in e:
        lines.append(f"  note: {e['note']}")
    top = ", ".join(f"{j} ({p:.3f})" for j, p in e["next_cluster_top"])
    lines.append(f"  P(S_t+{e['k']} | S_t = {e['activated_cluster']}) top: {top}")
    lines.append(f"  most likely next cluster: {e['next_cluster']}")
    if "predicted_state_mean" in e:
        mean = ", ".join(f"{v:.4g}" for v in e["predicted_state_mean"])
        lines.append(f"  predicted X~_t+{e['k']} mean: [{mean}]")
    return lines
