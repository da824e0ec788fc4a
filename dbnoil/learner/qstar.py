"""The learner's clustered state-action representation Q* (eq. (10)) and its TM (Fig. 7).

After training, the learner clusters its recorded ``[position, action velocity]`` pairs
with plain GNG (Section II-B.2): each cluster ``S^_k`` gets a mean position, a mean
action ``a._k`` and a distribution ``P(a_n | S^_k)`` over the actions, and the learner's
own transition matrix is counted along its episodes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dbnoil._core.seeding import SeedLike
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.expert.gng import GNGU, used_node_labels
from dbnoil.expert.inference import nearest_cluster
from dbnoil.expert.vocabulary import transition_counts, transition_matrix
from dbnoil.learner.qtable import QTable
from dbnoil.world.actions import DIRECTIONS

__all__ = ["QStar", "build_qstar"]


@dataclass(frozen=True, repr=False)
class QStar:
    """The learner's clustered state-action representation, eq. (10), and its TM (Fig. 7).

    Attributes
    ----------
    centers:
        ``(K, 2)`` mean position of each cluster ``S^_k``.
    mean_actions:
        ``(K, 2)`` mean action (velocity) ``a._k`` of each cluster.
    values:
        ``(K, 8)`` ``P(a_n | S^_k)``: the visit-weighted mean of the Q columns of
        the recorded states nearest to the cluster (each row sums to 1); for a
        cluster with no recorded state, the frequency of its pairs' actions.
    counts:
        ``(K,)`` state-action pairs per cluster.
    transition_matrix:
        ``(K, K)`` the learner's own ``P(S^_{t+1} | S^_t)``, counted along its
        episodes (never across their ends).
    labels:
        ``(N,)`` cluster of every recorded pair.
    edges:
        ``(E, 2)`` GNG's topology between clusters.
    first_episode:
        The pairs of episodes ``first_episode ..`` were clustered (``labels``
        follows :meth:`OILLearner.pairs` from there).
    """

    centers: np.ndarray
    mean_actions: np.ndarray
    values: np.ndarray
    counts: np.ndarray
    transition_matrix: np.ndarray
    labels: np.ndarray
    edges: np.ndarray
    first_episode: int = 0

    @property
    def n_clusters(self) -> int:
        return int(self.centers.shape[0])

    def __repr__(self) -> str:
        return (
            f"QStar(n_clusters={self.n_clusters}, pairs={self.labels.shape[0]}, "
            f"first_episode={self.first_episode})"
        )

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "centers": self.centers,
            "mean_actions": self.mean_actions,
            "values": self.values,
            "counts": self.counts,
            "transition_matrix": self.transition_matrix,
            "labels": self.labels,
            "edges": self.edges,
            "first_episode": np.array(self.first_episode, dtype=np.int64),
        }


def build_qstar(
    positions: np.ndarray,
    actions: np.ndarray,
    episodes: np.ndarray,
    clusters: np.ndarray,
    speeds: np.ndarray,
    table: QTable,
    config: Config,
    *,
    directions: np.ndarray = DIRECTIONS,
    probabilistic: bool,
    first_episode: int = 0,
    seed: SeedLike = 0,
) -> QStar:
    """Cluster state-action pairs with plain GNG into Q* (eq. (10)) and count the TM.

    Parameters
    ----------
    positions, actions, episodes, clusters:
        ``(N, 2)``, ``(N,)``, ``(N,)``, ``(N,)``: the pairs to cluster, in time order,
        with the expert's cluster that the episode loop activated for each.
    speeds:
        ``(M,)`` ``Psi`` of the expert's clusters: a pair's velocity is
        ``speeds[cluster] * directions[action]``.
    directions:
        ``(A, d)`` the actions' unit directions (the paper's 8 in the plane).
    table:
        The learner's Q-table; ``P(a | S^_k)`` is the visit-weighted mean of the
        columns of the recorded states nearest to each cluster (a greedy one-hot of
        each column for value tables, ``probabilistic=False``), or the frequency of
        the cluster's actions when no recorded state is nearest to it.
    config:
        ``config.gng`` (with ``learner.qstar_max_nodes`` nodes and no utility
        criterion: plain GNG, as the paper says) and ``vocabulary.velocity_weight``.
    first_episode, seed:
        Recorded in the result; the GNG's seed.
    """
    pos = np.asarray(positions, dtype=float)
    act = np.asarray(actions, dtype=np.int64)
    ep = np.asarray(episodes, dtype=np.int64)
    if pos.shape[0] < 2:
        raise ConfigError("Q* needs at least 2 recorded state-action pairs; train first")
    d = pos.shape[1]
    vel = speeds[np.asarray(clusters, dtype=np.int64)][:, None] * directions[act]
    X = np.column_stack([pos, vel])
    wv = config.vocabulary.velocity_weight
    gcfg = dataclasses.replace(
        config.gng, max_nodes=config.learner.qstar_max_nodes, utility_k=None
    )
    weights = np.concatenate([np.ones(d), np.full(d, wv)])
    res = GNGU.from_config(gcfg, weights=weights, seed=seed).fit(X)
    labels, remap = used_node_labels(res.labels, res.nodes.shape[0])
    K_ = int(remap.max()) + 1
    counts = np.bincount(labels, minlength=K_)
    centers = np.zeros((K_, d))
    mean_act = np.zeros((K_, d))
    np.add.at(centers, labels, pos)
    np.add.at(mean_act, labels, vel)
    centers /= counts[:, None]
    mean_act /= counts[:, None]
    # P(a | S^_k): visit-weighted Q columns of the recorded states nearest to each cluster
    sp = table.state_positions
    owner = np.atleast_1d(nearest_cluster(centers, sp)) if len(sp) else np.zeros(0, dtype=int)
    q = table.q
    if probabilistic:
        col = q
    else:  # Q-learning values: a greedy distribution (1 on the argmax, ties shared)
        col = (q == q.max(axis=1, keepdims=True)).astype(float)
        col /= col.sum(axis=1, keepdims=True)
    vis = table.visit_counts.astype(float)
    values = np.zeros((K_, q.shape[1]))
    weight = np.zeros(K_)
    for i, k in enumerate(owner):
        values[k] += vis[i] * col[i]
        weight[k] += vis[i]
    freq = np.zeros((K_, q.shape[1]))
    np.add.at(freq, (labels, act), 1.0)
    empty = weight == 0
    values[empty] = freq[empty]
    values /= values.sum(axis=1, keepdims=True)
    # the learner's TM, within episodes
    bounds = np.nonzero(np.diff(ep))[0] + 1
    C = transition_counts(np.split(labels, bounds), K_)
    P = transition_matrix(C, 0.0)
    edges = np.array(
        sorted(
            (int(remap[a]), int(remap[b]))
            for a, b in res.edges.edges
            if remap[a] >= 0 and remap[b] >= 0
        ),
        dtype=np.int64,
    ).reshape(-1, 2)
    return QStar(centers, mean_act, values, counts, P, labels, edges, int(first_episode))
