"""Imitation costs (eqs. (4)-(7)): how abnormal the learner's motion is for the expert.

For a learner transition ``(x~_{t-1}, a_{t-1}) -> x_t``:

* **Action-based cost** (eq. (4)): ``P_dot = f(d_M(g_a(s_{t-1}), a_{t-1}))``, the
  Mahalanobis distance between the learner's action (a velocity) and the action
  block ``g_a`` (velocity marginal) of the activated cluster ``s_{t-1}`` (eq. (5)).
* **State-based cost** (eq. (6)): ``P_ddot = f(d_M(g_s(s_{t|t-1}), x_t))``, the
  distance between the position the action reached and the state block ``g_s``
  (position marginal) of the DBN's one-step prediction
  ``P(X~_t | X~_{t-1}, S_{t-1} = s_{t-1})`` (query 3c, the CLG mixed over
  ``P(S_t | S_{t-1})``).
* **Global cost** (eq. (7)): ``R_hat = (P_dot + P_ddot) / 2``.

eq. (6) can be read two ways (``learner.state_cost``): ``"clg_prediction"`` (above,
the default) or ``"predicted_cluster"``, the position block of the cluster Gaussian of
the most probable next cluster ``argmax_m' P(m' | s_{t-1})``.

``f`` maps a distance to an abnormality in ``[0, 1]`` (:func:`abnormality`).

Everything is computed through the expert's inference queries. The functions
:func:`action_cost`, :func:`state_cost` and :func:`imitation_costs` (queries of the
expert, defined in :mod:`dbnoil.expert.imitation` and re-exported here) are the
reference; the learner's compiled loop uses a :class:`CostModel`, whose tables are
filled by the same queries once (the activated clusters' action blocks and the one-step
predictions of every cluster) and which the tests check against the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dbnoil._kernels.params import CostTables, kernel_input
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.expert.imitation import (
    DEFAULT_SCALE,
    Abnormality,
    Activation,
    ImitationCosts,
    StateReading,
    abnormality,
    action_cost,
    chi2_cdf,
    imitation_costs,
    predicted_clusters,
    state_cost,
)
from dbnoil.expert.inference import nearest_cluster

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.expert.dbn import ExpertDBN

__all__ = [
    "ABNORMALITY_CODE",
    "DEFAULT_SCALE",
    "CostModel",
    "ImitationCosts",
    "abnormality",
    "action_cost",
    "chi2_cdf",
    "imitation_costs",
    "predicted_clusters",
    "state_cost",
    "trajectory_costs",
]

#: The abnormality functions as the episode loop codes them.
ABNORMALITY_CODE = {"chi2": 0, "exp": 1}

def trajectory_costs(
    expert: ExpertDBN, positions: np.ndarray, dt: float, *, config: Config | None = None
) -> ImitationCosts:
    """The costs (eqs. (4), (6), (7)) of a given trajectory's steps, as the learner's would be.

    ``positions`` ``(T + 1, d)``; step ``t`` goes from ``x_t`` with generalized state
    ``[x_t, v_{t-1}]`` (``v_{-1} = 0``, as at a learner's first step) by the action
    ``v_t = (x_{t+1} - x_t) / dt`` to ``x_{t+1}``. With ``config.learner``'s
    abnormality, scale, activation and reading of eq. (6). Useful for the teacher's
    own cost along its path (how much of a learner's cost the mapping itself makes).
    """
    cfg = Config() if config is None else config
    lc = cfg.learner
    x = np.asarray(positions, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] != expert.dim:
        raise ConfigError(
            f"positions must be (T + 1, {expert.dim}) with T >= 1, got shape {x.shape}"
        )
    v = np.diff(x, axis=0) / float(dt)
    prev_v = np.vstack([np.zeros((1, x.shape[1])), v[:-1]])
    gs = np.hstack([x[:-1], prev_v])
    return imitation_costs(
        expert,
        gs,
        v,
        x[1:],
        activation=lc.activation,  # type: ignore[arg-type]
        kind=lc.abnormality,  # type: ignore[arg-type]
        scale=lc.cost_scale,
        reading=lc.state_cost,  # type: ignore[arg-type]
    )


def _inverse_cholesky(cov: np.ndarray) -> np.ndarray:
    L = np.linalg.cholesky(cov)
    eye = np.broadcast_to(np.eye(cov.shape[-1]), cov.shape)
    return np.linalg.solve(L, eye)


@dataclass(frozen=True)
class CostModel:
    """The expert's answers to the cost queries, tabulated once for a compiled loop.

    Filled by :meth:`from_expert` from the expert's public queries:
    ``cluster_distribution(m).action_block()`` for every cluster and
    ``predict(0, m, 1)``, whose mean is ``c_m`` and whose covariance does not
    depend on the state, so that ``P(X~_t | x~, s) = N(A x~ + c_s, Sigma_s)``.

    Attributes
    ----------
    centers:
        ``(M, F)`` what eq. (5) compares with: centroid positions (``F = d``) or
        whole centroids (``F = D``), see ``activation``.
    speeds:
        ``(M,)`` ``Psi = ||xidot_m||``, the action magnitude in cluster ``m``.
    action_mean:
        ``(M, d)`` mean of ``g_a`` (the centroid velocity).
    action_icholesky:
        ``(M, d, d)`` inverse Cholesky factor of ``g_a``'s covariance.
    dynamics:
        ``(D, D)`` the CLG's ``A``.
    prediction_offset:
        ``(M, D)`` ``c_m``.
    prediction_icholesky:
        ``(M, d, d)`` inverse Cholesky factor of ``g_s`` of the prediction.
    dim, activation, kind, scale:
        Block dimension ``d`` and the abnormality settings.
    """

    centers: np.ndarray
    speeds: np.ndarray
    action_mean: np.ndarray
    action_icholesky: np.ndarray
    dynamics: np.ndarray
    prediction_offset: np.ndarray
    prediction_icholesky: np.ndarray
    dim: int
    activation: str
    kind: str
    scale: float

    @classmethod
    def from_expert(
        cls,
        expert: ExpertDBN,
        *,
        activation: Activation = "position",
        kind: Abnormality = "chi2",
        scale: float = DEFAULT_SCALE,
        reading: StateReading = "clg_prediction",
    ) -> CostModel:
        """Tabulate the expert's answers (see the class docstring).

        With ``reading="predicted_cluster"`` the prediction does not depend on the
        state: ``dynamics`` is zero and the offsets are the predicted clusters' means.
        """
        if kind not in ("chi2", "exp"):
            raise ConfigError(f"abnormality must be 'chi2' or 'exp', got {kind!r}")
        M, d = expert.n_clusters, expert.dim
        D = 2 * d
        allm = np.arange(M)
        g_a = expert.cluster_distribution(allm).action_block()
        dynamics = np.ascontiguousarray(expert.dynamics.A, dtype=float)
        if reading == "clg_prediction":
            pred = expert.predict(np.zeros((M, D)), allm, 1).gaussian
        elif reading == "predicted_cluster":
            pred = expert.cluster_distribution(predicted_clusters(expert, allm))
            dynamics = np.zeros((D, D))
        else:
            raise ConfigError(
                f"state_cost must be 'clg_prediction' or 'predicted_cluster', got {reading!r}"
            )
        g_s = pred.state_block()
        centers = expert.means[:, :d] if activation == "position" else expert.means
        if activation not in ("position", "generalized_state"):
            raise ConfigError(f"unknown activation {activation!r}")
        return cls(
            centers=np.ascontiguousarray(centers, dtype=float),
            speeds=np.linalg.norm(g_a.mean, axis=1),
            action_mean=np.ascontiguousarray(g_a.mean),
            action_icholesky=_inverse_cholesky(g_a.cov),
            dynamics=dynamics,
            prediction_offset=np.ascontiguousarray(pred.mean),
            prediction_icholesky=_inverse_cholesky(g_s.cov),
            dim=d,
            activation=activation,
            kind=kind,
            scale=float(scale),
        )

    @property
    def n_clusters(self) -> int:
        return int(self.speeds.shape[0])

    def tables(self) -> CostTables:
        """These tables as the episode loop takes them (:class:`dbnoil.learner.episode.CostTables`)."""
        return CostTables(
            centers=kernel_input(self.centers),
            speeds=kernel_input(self.speeds),
            action_mean=kernel_input(self.action_mean),
            action_icholesky=kernel_input(self.action_icholesky),
            dynamics=kernel_input(self.dynamics),
            prediction_offset=kernel_input(self.prediction_offset),
            prediction_icholesky=kernel_input(self.prediction_icholesky),
            scale=float(self.scale),
            kind=ABNORMALITY_CODE[self.kind],
        )

    def activated(self, gs: np.ndarray) -> np.ndarray:
        """eq. (5) on this table (equal to ``expert.activated_cluster``)."""
        gs = np.atleast_2d(gs)
        return np.atleast_1d(nearest_cluster(self.centers, gs[:, : self.centers.shape[1]]))

    def costs(self, gs_prev: np.ndarray, action: np.ndarray, reached: np.ndarray) -> ImitationCosts:
        """Vectorized numpy evaluation of the three costs from the tables."""
        gs_prev = np.atleast_2d(np.asarray(gs_prev, dtype=float))
        action = np.atleast_2d(np.asarray(action, dtype=float))
        reached = np.atleast_2d(np.asarray(reached, dtype=float))
        d = self.dim
        m = self.activated(gs_prev)
        ya = np.einsum("bij,bj->bi", self.action_icholesky[m], action - self.action_mean[m])
        mean = gs_prev @ self.dynamics.T + self.prediction_offset[m]
        ys = np.einsum("bij,bj->bi", self.prediction_icholesky[m], reached - mean[:, :d])
        p_dot = abnormality(np.linalg.norm(ya, axis=1), d, self.kind, self.scale)  # type: ignore[arg-type]
        p_ddot = abnormality(np.linalg.norm(ys, axis=1), d, self.kind, self.scale)  # type: ignore[arg-type]
        return ImitationCosts(p_dot, p_ddot, 0.5 * (p_dot + p_ddot))
