"""The imitation costs of eqs. (4), (6), (7): how abnormal a motion is for the expert.

For a transition ``(x~_{t-1}, a_{t-1}) -> x_t`` (a learner's step, or any observed one):

* **Action-based cost** (eq. (4)): ``P_dot = f(d_M(g_a(s_{t-1}), a_{t-1}))``, the
  Mahalanobis distance between the action (a velocity) and the action block ``g_a``
  (velocity marginal) of the activated cluster ``s_{t-1}`` (eq. (5)).
* **State-based cost** (eq. (6)): ``P_ddot = f(d_M(g_s(s_{t|t-1}), x_t))``, the distance
  between the position the action reached and the state block ``g_s`` (position
  marginal) of the DBN's one-step prediction ``P(X~_t | X~_{t-1}, S_{t-1} = s_{t-1})``
  (the CLG mixed over ``P(S_t | S_{t-1})``).
* **Global cost** (eq. (7)): ``R_hat = (P_dot + P_ddot) / 2``.

eq. (6) can be read two ways: ``"clg_prediction"`` (above, the default) or
``"predicted_cluster"``, the position block of the cluster Gaussian of the most probable
next cluster ``argmax_m' P(m' | s_{t-1})``. ``f`` maps a distance to an abnormality in
``[0, 1]`` (:func:`abnormality`).

These are queries of the expert, pure functions of its parameters (the reference the
learner's compiled loop is tested against: :mod:`dbnoil.learner.imitation_cost`, which
re-exports them, tabulates them for that loop); :mod:`dbnoil.expert.explain` names the
action that would have avoided an abnormal step with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dbnoil.errors import ConfigError
from dbnoil.expert.gaussian import Gaussian
from dbnoil.expert.inference import nearest_cluster, predict_generalized_state
from dbnoil.expert.params import ExpertParams, HasParams, as_params

__all__ = [
    "DEFAULT_SCALE",
    "Abnormality",
    "Activation",
    "ImitationCosts",
    "StateReading",
    "abnormality",
    "action_cost",
    "chi2_cdf",
    "imitation_costs",
    "predicted_clusters",
    "state_cost",
]

Abnormality = Literal["chi2", "exp"]
StateReading = Literal["clg_prediction", "predicted_cluster"]
Activation = Literal["position", "generalized_state"]

#: The default distance scale ``s``, the learner's (:attr:`LearnerConfig.cost_scale`).
DEFAULT_SCALE = 2.0


def chi2_cdf(x: np.ndarray | float, dof: int) -> np.ndarray:
    """Chi-square CDF with ``dof`` degrees of freedom (exact recurrences, no scipy).

    ``P(k/2, x/2)`` by ``P(a + 1, y) = P(a, y) - y^a e^{-y} / Gamma(a + 1)`` from
    ``P(1/2, y) = erf(sqrt(y))`` or ``P(1, y) = 1 - e^{-y}``.
    """
    if not isinstance(dof, (int, np.integer)) or dof < 1:
        raise ConfigError(f"dof must be a positive integer, got {dof!r}")
    y = np.maximum(np.asarray(x, dtype=float), 0.0) / 2.0
    if dof % 2:
        a = 0.5
        p = np.vectorize(math.erf, otypes=[float])(np.sqrt(y))
    else:
        a = 1.0
        p = -np.expm1(-y)
    while a < dof / 2:
        with np.errstate(divide="ignore", invalid="ignore"):
            term = np.exp(a * np.log(y) - y - math.lgamma(a + 1.0))
        p = p - np.where(y > 0, term, 0.0)
        a += 1.0
    return np.clip(p, 0.0, 1.0)


def abnormality(
    distance: np.ndarray | float, dof: int, kind: Abnormality = "chi2", scale: float = DEFAULT_SCALE
) -> np.ndarray:
    """Map a Mahalanobis distance of a ``dof``-dimensional block to ``[0, 1]``.

    ``"chi2"``: ``F_{chi2(dof)}((d / scale)^2)``, the Gaussian mass nearer the mean
    than the point. ``"exp"``: ``1 - exp(-(d / scale)^2 / 2)``. Both are 0 at
    ``d = 0``, increase with ``d`` and tend to 1; they coincide for ``dof = 2``.
    """
    if scale <= 0:
        raise ConfigError(f"scale must be > 0, got {scale!r}")
    d2 = (np.asarray(distance, dtype=float) / scale) ** 2
    if kind == "chi2":
        return chi2_cdf(d2, dof)
    if kind == "exp":
        return -np.expm1(-d2 / 2.0)
    raise ConfigError(f"abnormality must be 'chi2' or 'exp', got {kind!r}")


def _activation_input(expert: ExpertParams | HasParams, gs: np.ndarray, activation: Activation) -> np.ndarray:
    if activation == "position":
        return gs[..., : expert.dim]
    if activation == "generalized_state":
        return gs
    raise ConfigError(f"activation must be 'position' or 'generalized_state', got {activation!r}")


def action_cost(
    expert: ExpertParams | HasParams,
    gs: np.ndarray,
    action: np.ndarray,
    *,
    activation: Activation = "position",
    kind: Abnormality = "chi2",
    scale: float = DEFAULT_SCALE,
) -> np.ndarray:
    """``P_dot`` (eq. (4)) of actions ``(B, d)`` taken at generalized states ``(B, D)``."""
    p = as_params(expert)
    gs = np.atleast_2d(np.asarray(gs, dtype=float))
    action = np.atleast_2d(np.asarray(action, dtype=float))
    m = np.atleast_1d(nearest_cluster(p.means, _activation_input(p, gs, activation)))
    g_a = _cluster(p, m).action_block()
    return abnormality(g_a.mahalanobis(action), p.dim, kind, scale)


def predicted_clusters(expert: ExpertParams | HasParams, m: np.ndarray) -> np.ndarray:
    """``argmax_m' P(S_t = m' | S_{t-1} = m)`` under the TM (ties: lowest index)."""
    T = np.asarray(as_params(expert).transition)
    return np.argmax(T[np.asarray(m, dtype=np.int64)], axis=-1)


def _cluster(p: ExpertParams, m: np.ndarray) -> Gaussian:
    """``N(xi~_m, Sigma~_m)`` of cluster(s) ``m`` (``ExpertDBN.cluster_distribution``)."""
    return Gaussian(np.asarray(p.means)[m], np.asarray(p.covariances)[m], p.dim)


def state_cost(
    expert: ExpertParams | HasParams,
    gs_prev: np.ndarray,
    reached: np.ndarray,
    *,
    activation: Activation = "position",
    kind: Abnormality = "chi2",
    scale: float = DEFAULT_SCALE,
    reading: StateReading = "clg_prediction",
) -> np.ndarray:
    """``P_ddot`` (eq. (6)) of positions ``(B, d)`` reached from generalized states ``(B, D)``.

    ``reading`` chooses ``g_s(s_{t|t-1})``: the position block of the one-step
    prediction (``"clg_prediction"``) or of the most probable next cluster's Gaussian
    (``"predicted_cluster"``).
    """
    p = as_params(expert)
    gs_prev = np.atleast_2d(np.asarray(gs_prev, dtype=float))
    reached = np.atleast_2d(np.asarray(reached, dtype=float))
    m = np.atleast_1d(nearest_cluster(p.means, _activation_input(p, gs_prev, activation)))
    if reading == "clg_prediction":
        g_s = predict_generalized_state(
            p.A, p.offsets, p.noise, p.transition, gs_prev, m, 1
        ).state_block()
    elif reading == "predicted_cluster":
        g_s = _cluster(p, predicted_clusters(p, m)).state_block()
    else:
        raise ConfigError(
            f"state_cost must be 'clg_prediction' or 'predicted_cluster', got {reading!r}"
        )
    return abnormality(g_s.mahalanobis(reached), p.dim, kind, scale)


@dataclass(frozen=True)
class ImitationCosts:
    """The two costs of a batch of transitions and their mean.

    Attributes
    ----------
    p_dot:
        ``(B,)`` action-based cost, eq. (4).
    p_ddot:
        ``(B,)`` state-based cost, eq. (6).
    r_hat:
        ``(B,)`` global cost, eq. (7): ``(p_dot + p_ddot) / 2``.
    """

    p_dot: np.ndarray
    p_ddot: np.ndarray
    r_hat: np.ndarray


def imitation_costs(
    expert: ExpertParams | HasParams,
    gs_prev: np.ndarray,
    action: np.ndarray,
    reached: np.ndarray,
    *,
    activation: Activation = "position",
    kind: Abnormality = "chi2",
    scale: float = DEFAULT_SCALE,
    reading: StateReading = "clg_prediction",
) -> ImitationCosts:
    """``P_dot``, ``P_ddot`` and ``R_hat`` (eqs. (4), (6), (7)) of transitions
    ``gs_prev --action--> reached``.

    Parameters
    ----------
    expert:
        The expert (its :class:`~dbnoil.expert.params.ExpertParams`, or the model).
    gs_prev:
        ``(B, 2 d)`` generalized states ``[x, v]`` the actions start from.
    action:
        ``(B, d)`` the velocities taken.
    reached:
        ``(B, d)`` the positions reached.
    activation:
        eq. (5) on the position (``"position"``, the learner's default) or on the whole
        generalized state.
    kind, scale:
        How a Mahalanobis distance becomes a cost in ``[0, 1]`` (:func:`abnormality`).
    reading:
        The reading of eq. (6)'s ``g_s(s_t|t-1)`` (:func:`state_cost`).

    Returns
    -------
    ImitationCosts
        ``(B,)`` arrays ``p_dot``, ``p_ddot`` and ``r_hat = (p_dot + p_ddot) / 2``.

    Raises
    ------
    ConfigError
        If an option is not one of the allowed values.

    Examples
    --------
    Heading for the goal, as the teacher does, costs little; heading away costs all:

    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
    >>> gs = np.array([[10.0, 0.0, 0.0, 0.0]])
    >>> toward = imitation_costs(expert, gs, np.array([[-2.0, 0.0]]), np.array([[9.0, 0.0]]))
    >>> away = imitation_costs(expert, gs, np.array([[2.0, 0.0]]), np.array([[11.0, 0.0]]))
    >>> bool(toward.r_hat[0] < 0.5 < away.r_hat[0]), round(float(away.p_dot[0]), 3)
    (True, 1.0)
    """
    p_dot = action_cost(expert, gs_prev, action, activation=activation, kind=kind, scale=scale)
    p_ddot = state_cost(
        expert, gs_prev, reached, activation=activation, kind=kind, scale=scale, reading=reading
    )
    return ImitationCosts(p_dot, p_ddot, 0.5 * (p_dot + p_ddot))
