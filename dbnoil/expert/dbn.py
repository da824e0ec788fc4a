"""The expert model: an explicit three-level Dynamic Bayesian Network (Fig. 1).

See :class:`ExpertDBN` for the model's equations; :func:`dbnoil.expert.fitting.fit_expert`
learns one from a teacher's demonstrations.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dbnoil.errors import ModelError
from dbnoil.expert import inference as inf
from dbnoil.expert.cpds import (
    CPD,
    ClusterGaussianCPD,
    ConditionalLinearGaussianCPD,
    InitialCPD,
    LinearGaussianCPD,
    TransitionCPD,
)
from dbnoil.expert.gaussian import Gaussian

if TYPE_CHECKING:  # pragma: no cover
    import networkx as nx

    from dbnoil._core.seeding import SeedLike
    from dbnoil.config import WorldConfig
    from dbnoil.expert.mjpf import MJPFResult
    from dbnoil.expert.sampling import SampledTrajectories
    from dbnoil.expert.sequence import SmoothedClusters, ViterbiPath

__all__ = ["ExpertDBN", "TrainingRecord"]

Node = tuple[str, int]

@dataclass(frozen=True)
class TrainingRecord:
    """What the expert saw when it was fitted (kept for inspection and Fig. 2).

    Attributes
    ----------
    generalized_states:
        ``(N, D)`` the training generalized states, concatenated over trajectories.
    generalized_errors:
        ``(N, D + d)`` the generalized errors that GNG-U clustered.
    labels:
        ``(N,)`` each step's cluster.
    lengths:
        ``(n,)`` trajectory lengths (to split the arrays above).
    counts:
        ``(M,)`` members per cluster.
    transition_counts:
        ``(M, M)`` the counts behind the transition matrix.
    dwell_time:
        ``(M,)`` measured mean run length per cluster (steps).
    edges:
        ``(E, 2)`` GNG-U's topology between clusters.
    """

    generalized_states: np.ndarray
    generalized_errors: np.ndarray
    labels: np.ndarray
    lengths: np.ndarray
    counts: np.ndarray
    transition_counts: np.ndarray
    dwell_time: np.ndarray
    edges: np.ndarray

    def split(self, field: str = "generalized_states") -> list[np.ndarray]:
        """One array per training trajectory of ``field`` (a per-step field: the
        generalized states, the generalized errors or the labels).

        >>> import dbnoil
        >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
        >>> [len(x) for x in expert.training.split()] == expert.training.lengths.tolist()
        True
        """
        if field not in ("generalized_states", "generalized_errors", "labels"):
            raise ModelError(
                f"split() takes a per-step field (generalized_states, generalized_errors, "
                f"labels), got {field!r}"
            )
        bounds = np.cumsum(self.lengths)[:-1]
        return np.split(getattr(self, field), bounds)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "generalized_states": self.generalized_states,
            "generalized_errors": self.generalized_errors,
            "labels": self.labels,
            "lengths": self.lengths,
            "counts": self.counts,
            "transition_counts": self.transition_counts,
            "dwell_time": self.dwell_time,
            "edges": self.edges,
        }


def _check_dt(dt: Any) -> float:
    from dbnoil._core.validation import finite_number

    return finite_number("dt", dt, positive=True, error=ModelError)


def _parameter(value: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A model parameter as a float array of real numbers (of ``shape`` when given)."""
    arr = inf._real_array(value, name, ModelError)
    if shape is not None and arr.shape != shape:
        raise ModelError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _default(value: Any, name: str, shape: tuple[int, ...] | None, make: Any) -> np.ndarray:
    return _parameter(make() if value is None else value, name, shape)


class ExpertDBN:
    r"""The expert model E: a three-level DBN over clusters, generalized states and observations.

    Per time slice ``t`` there are three vector-valued nodes: the active cluster
    ``S_t \in {0..M-1}`` (discrete level, the vocabulary), the generalized state
    ``X~_t = [X_t, Xdot_t] \in R^{2d}`` (continuous level) and the observation
    ``Z_t \in R^d`` (odometry). The 2-slice template has the edges of Fig. 1,
    ``S_t -> X~_t -> Z_t``, ``S_t -> S_{t+1}``, ``X~_t -> X~_{t+1}``,
    ``S_{t+1} -> X~_{t+1}``, and the CPDs

    .. math::

        P(S_0 = m) &= \pi_m \\
        P(S_{t+1} = j \mid S_t = i) &= T_{ij}                                  \\
        P(\tilde X_t \mid S_t = m) &= N(\tilde\xi_m, \tilde\Sigma_m)           \\
        P(\tilde X_{t+1} \mid \tilde X_t, S_{t+1} = m) &= N(A \tilde X_t + B u_m, Q_m) \\
        P(Z_t \mid \tilde X_t) &= N(H \tilde X_t, R)                            \quad (1)

    With the defaults ``A = [[I, 0], [0, 0]]`` keeps the position and drops the
    velocity, ``B = [[dt I], [I]]`` and ``u_m = xidot_m``: cluster ``m`` moves the
    position by ``dt * xidot_m`` and sets the velocity to its mean velocity; ``H = [I 0]``.

    Build one with :func:`~dbnoil.expert.fitting.fit_expert` from demonstrations, with
    :meth:`from_parameters` by hand, or from the CPD objects themselves (the way
    pgmpy models are built from their CPDs)::

        ExpertDBN(InitialCPD(p0), TransitionCPD(T), ClusterGaussianCPD(means, covs),
                  ConditionalLinearGaussianCPD(A, B, u, Q), LinearGaussianCPD(H, R), dt=0.5)

    Parameters
    ----------
    initial, transition, emission, dynamics, observation:
        The five CPDs above.
    dt:
        Sampling time (s).
    cluster_prior:
        ``(M,)`` prior of the posterior query ``P(S | X~)``; by default the clusters'
        training frequencies when ``training`` is given, else uniform.
    training:
        Optional :class:`TrainingRecord` (kept for inspection and the plots).
    metadata:
        JSON-ready facts about the model (configuration, seed, provenance).
    """

    def __init__(
        self,
        initial: InitialCPD,
        transition: TransitionCPD,
        emission: ClusterGaussianCPD,
        dynamics: ConditionalLinearGaussianCPD,
        observation: LinearGaussianCPD,
        *,
        dt: float,
        cluster_prior: np.ndarray | None = None,
        training: TrainingRecord | None = None,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        expected = (
            ("initial", initial, InitialCPD),
            ("transition", transition, TransitionCPD),
            ("emission", emission, ClusterGaussianCPD),
            ("dynamics", dynamics, ConditionalLinearGaussianCPD),
            ("observation", observation, LinearGaussianCPD),
        )
        for name, obj, cls in expected:
            if not isinstance(obj, cls):
                raise ModelError(f"{name} must be a {cls.__name__}, got {type(obj).__name__}")
        _check_dt(dt)
        if metadata is not None and not isinstance(metadata, dict):
            raise ModelError(f"metadata must be a dict, got {type(metadata).__name__}")
        if training is not None and not isinstance(training, TrainingRecord):
            raise ModelError(f"training must be a TrainingRecord, got {type(training).__name__}")
        self.initial = initial
        self.transition = transition
        self.emission = emission
        self.dynamics = dynamics
        self.observation = observation
        self.dt = float(dt)
        self.training = training
        self.metadata: dict[str, Any] = dict(metadata or {})
        M = emission.n_states
        if cluster_prior is None:
            counts = None
            if training is not None:
                counts = inf._real_array(training.counts, "the training counts", ModelError)
            if counts is not None and counts.shape == (M,) and counts.sum() > 0:
                cluster_prior = counts / counts.sum()
            else:
                cluster_prior = np.full(M, 1.0 / max(M, 1))
        prior = np.array(inf._real_array(cluster_prior, "the cluster prior", ModelError))
        prior.setflags(write=False)
        self.cluster_prior = prior
        self.check_model()

    # ----------------------------------------------------------------- building
    @classmethod
    def from_parameters(
        cls,
        means: np.ndarray,
        covariances: np.ndarray,
        transition_matrix: np.ndarray,
        *,
        dt: float = 0.5,
        initial_probabilities: np.ndarray | None = None,
        A: np.ndarray | None = None,
        B: np.ndarray | None = None,
        inputs: np.ndarray | None = None,
        process_noise: np.ndarray | float | None = None,
        H: np.ndarray | None = None,
        R: np.ndarray | float = 0.01,
        cluster_prior: np.ndarray | None = None,
        metadata: dict[str, Any] | None = None,
    ) -> ExpertDBN:
        """Build a model by hand from its parameters, without demonstrations.

        Defaults: uniform ``P(S_0)``; ``A = [[I, 0], [0, 0]]``, ``B = [[dt I], [I]]``,
        inputs = the centroids' velocity blocks; process noise = each cluster's
        covariance (a scalar gives ``q I`` for every cluster); ``H = [I 0]``;
        ``R`` a matrix or a scalar times ``I``.

        Every parameter must be real numbers of the right shape (``M`` clusters from
        ``means``, ``D = 2d``): ``covariances (M, D, D)``, ``transition_matrix (M, M)``,
        ``initial_probabilities (M,)``, ``A (D, D)``, ``B (D, k)``, ``inputs (M, k)``,
        ``process_noise (M, D, D)`` or a positive scalar, ``H (d, D)``, ``R (d, d)`` or
        a positive scalar, ``cluster_prior (M,)``; anything else (ragged, complex,
        strings, wrong shapes) raises :class:`~dbnoil.errors.ModelError` naming the
        parameter, as does a model that fails :meth:`check_model`.

        Examples
        --------
        >>> import numpy as np
        >>> means = np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]])
        >>> covs = np.stack([np.eye(4)] * 2)
        >>> model = ExpertDBN.from_parameters(means, covs, [[0.9, 0.1], [0.0, 1.0]])
        >>> model.n_clusters, model.dim
        (2, 2)
        >>> int(model.activated_cluster([4.0, 0.5, 0.0, 1.0]))
        1
        """
        _check_dt(dt)
        means = _parameter(means, "means")
        if means.ndim != 2 or means.shape[0] < 1 or means.shape[1] < 2 or means.shape[1] % 2:
            raise ModelError(
                f"means must be (M, 2d) with M >= 1 and d >= 1, got shape {means.shape}"
            )
        M, D = means.shape
        d = D // 2
        covariances = _parameter(covariances, "covariances", (M, D, D))
        transition_matrix = _parameter(transition_matrix, "transition_matrix", (M, M))
        if initial_probabilities is None:
            initial_probabilities = np.full(M, 1.0 / M)
        initial_probabilities = _parameter(initial_probabilities, "initial_probabilities", (M,))
        A = _default(A, "A", (D, D), lambda: np.diag(np.r_[np.ones(d), np.zeros(d)]))
        B = _parameter(B, "B") if B is not None else np.vstack([dt * np.eye(d), np.eye(d)])
        if B.ndim != 2 or B.shape[0] != D:
            raise ModelError(f"B must be ({D}, k), got shape {B.shape}")
        k = B.shape[1]
        if inputs is None and k != d:
            raise ModelError(
                f"B has {k} columns: pass inputs of shape ({M}, {k}) (the default inputs, "
                f"the centroids' velocities, have {d})"
            )
        inputs = _default(inputs, "inputs", (M, k), lambda: means[:, d:])
        if process_noise is None:
            process_noise = covariances
        else:
            q = _parameter(process_noise, "process_noise")
            if q.ndim == 0:
                if not (np.isfinite(q) and q > 0):
                    raise ModelError(f"a scalar process_noise must be positive, got {float(q)!r}")
                process_noise = np.broadcast_to(float(q) * np.eye(D), (M, D, D))
            else:
                process_noise = _parameter(q, "process_noise", (M, D, D))
        H = _default(H, "H", None, lambda: np.hstack([np.eye(d), np.zeros((d, d))]))
        if H.ndim != 2 or H.shape[1] != D:
            raise ModelError(f"H must be (d, {D}), got shape {H.shape}")
        r = _parameter(R, "R")
        if r.ndim == 0:
            if not (np.isfinite(r) and r > 0):
                raise ModelError(f"a scalar R must be positive, got {float(r)!r}")
            R = float(r) * np.eye(H.shape[0])
        else:
            R = _parameter(r, "R", (H.shape[0], H.shape[0]))
        if cluster_prior is not None:
            cluster_prior = _parameter(cluster_prior, "cluster_prior", (M,))
        return cls(
            InitialCPD(initial_probabilities),
            TransitionCPD(transition_matrix),
            ClusterGaussianCPD(means, covariances),
            ConditionalLinearGaussianCPD(A, B, inputs, process_noise),
            LinearGaussianCPD(H, R),
            dt=dt,
            cluster_prior=cluster_prior,
            metadata=metadata,
        )

    # ----------------------------------------------------------------- structure
    @property
    def n_clusters(self) -> int:
        """``M``, the vocabulary size."""
        return self.emission.n_states

    @property
    def dim(self) -> int:
        """``d``, the observation (position) dimension; ``X~`` has ``2d``."""
        return int(self.observation.H.shape[0])

    @property
    def means(self) -> np.ndarray:
        """``(M, D)`` cluster centroids ``xi~_m``."""
        return self.emission.means

    @property
    def covariances(self) -> np.ndarray:
        """``(M, D, D)`` cluster covariances ``Sigma~_m``."""
        return self.emission.covariances

    @property
    def transition_matrix(self) -> np.ndarray:
        """``(M, M)`` ``P(S_{t+1} = j | S_t = i)``."""
        return self.transition.matrix

    @property
    def initial_probabilities(self) -> np.ndarray:
        """``(M,)`` ``P(S_0)``."""
        return self.initial.probabilities

    @property
    def mean_velocities(self) -> np.ndarray:
        """``(M, d)`` velocity block of every centroid."""
        return self.means[:, self.dim :]

    @property
    def expected_dwell_time(self) -> np.ndarray:
        """``(M,)`` ``1 / (1 - T_mm)``, the Markov chain's mean stay (steps; inf if absorbing)."""
        stay = np.diag(self.transition_matrix)
        with np.errstate(divide="ignore"):
            return np.where(stay < 1.0, 1.0 / (1.0 - stay), np.inf)

    @property
    def dwell_time(self) -> np.ndarray:
        """``(M,)`` mean stay per cluster in steps: measured on the training data if
        there is any, else :attr:`expected_dwell_time`."""
        if self.training is not None:
            return self.training.dwell_time
        return self.expected_dwell_time

    @property
    def world(self) -> WorldConfig | None:
        """The world the demonstrations imply (``metadata["world"]``, written by
        :func:`~dbnoil.expert.fitting.fit_expert`), or None for a model without one."""
        from dbnoil.config import WorldConfig

        data = self.metadata.get("world") if isinstance(self.metadata, dict) else None
        if not isinstance(data, dict):
            return None
        try:
            return WorldConfig(**data)
        except TypeError as exc:  # unknown or missing fields
            raise ModelError(f"the model's metadata['world'] is not a world: {exc}") from None

    @property
    def transition_matrix_no_self(self) -> np.ndarray:
        """``(M, M)`` transition to the next *different* cluster (absorbing rows kept)."""
        from dbnoil.expert.vocabulary import remove_self_transitions

        base = (
            self.training.transition_counts if self.training is not None else self.transition_matrix
        )
        return remove_self_transitions(base)[0]

    def get_cpds(self, node: Node | None = None) -> CPD | list[CPD]:
        """All CPDs, or the CPD of one node of the 2-slice template.

        ``("Z", 1)`` shares ``("Z", 0)``'s CPD and ``("S", 1) -> ("X", 1)`` is the CLG.
        """
        table: dict[Node, CPD] = {
            ("S", 0): self.initial,
            ("S", 1): self.transition,
            ("X", 0): self.emission,
            ("X", 1): self.dynamics,
            ("Z", 0): self.observation,
            ("Z", 1): self.observation,
        }
        if node is None:
            return [self.initial, self.transition, self.emission, self.dynamics, self.observation]
        node = (str(node[0]), int(node[1]))
        if node not in table:
            raise ModelError(f"no node {node!r}; nodes are {sorted(table)}")
        return table[node]

    @property
    def graph(self) -> nx.DiGraph:
        """The 2-slice template as a networkx DiGraph; each node carries its ``cpd``."""
        import networkx as nx

        g = nx.DiGraph()
        for t in (0, 1):
            for name, level in (
                ("S", "discrete"),
                ("X", "generalized state"),
                ("Z", "observation"),
            ):
                node = (name, t)
                g.add_node(node, level=level, cpd=self.get_cpds(node))
        for t in (0, 1):
            g.add_edge(("S", t), ("X", t), link="inter-slice")
            g.add_edge(("X", t), ("Z", t), link="inter-slice")
        g.add_edge(("S", 0), ("S", 1), link="temporal")
        g.add_edge(("X", 0), ("X", 1), link="temporal")
        return g

    @property
    def edges(self) -> list[tuple[Node, Node]]:
        """The template's edges (Fig. 1)."""
        return list(self.graph.edges)

    def check_model(self) -> bool:
        """Validate every CPD and their mutual consistency.

        Raises :class:`~dbnoil.errors.ModelError` naming every problem found
        (shapes, positive definiteness, rows summing to 1); returns True otherwise.
        """
        problems: list[str] = []
        for cpd in self.get_cpds():
            problems += [f"{type(cpd).__name__}: {p}" for p in cpd.check()]
        if not problems:
            M = self.emission.n_states
            D = self.emission.means.shape[1]
            if self.initial.n_states != M:
                problems.append(f"P(S_0) has {self.initial.n_states} states, the vocabulary {M}")
            if self.transition.n_states != M:
                problems.append(
                    f"the transition matrix has {self.transition.n_states} states, the vocabulary {M}"
                )
            if self.dynamics.A.shape[0] != D:
                problems.append(
                    f"the dynamics act on dimension {self.dynamics.A.shape[0]}, X~ has {D}"
                )
            if self.dynamics.inputs.shape[0] != M:
                problems.append(
                    f"the dynamics have {self.dynamics.inputs.shape[0]} cluster inputs, the vocabulary {M}"
                )
            if self.observation.H.shape[1] != D:
                problems.append(f"H reads dimension {self.observation.H.shape[1]}, X~ has {D}")
            if D != 2 * self.observation.H.shape[0]:
                problems.append(
                    f"X~ (dimension {D}) must be twice Z's ({self.observation.H.shape[0]})"
                )
            prior = self.cluster_prior
            if (
                prior.shape != (M,)
                or not np.all(np.isfinite(prior))
                or (prior < 0).any()
                or abs(prior.sum() - 1) > 1e-6
            ):
                problems.append("the cluster prior must be a distribution over the M clusters")
        if problems:
            raise ModelError("invalid expert model:\n  - " + "\n  - ".join(problems))
        return True

    # ----------------------------------------------------------------- queries
    def cluster_distribution(self, m: int | np.ndarray) -> Gaussian:
        """``N(xi~_m, Sigma~_m)`` of cluster(s) ``m``; use ``.action_block()`` for ``g_a`` (eq. (4))."""
        return Gaussian(self.means[m], self.covariances[m], self.dim)

    def activated_cluster(self, gs: np.ndarray) -> int | np.ndarray:
        """eq. (5): the nearest centroid to generalized state(s) (or positions): an int
        for one state ``(D,)`` or ``(d,)``, ``(B,)`` ints for a batch."""
        return inf.nearest_cluster(self.means, gs)

    def cluster_posterior(self, gs: np.ndarray) -> np.ndarray:
        """``P(S | X~)`` with the cluster prior (``(M,)`` or ``(B, M)``)."""
        return inf.cluster_posterior(self.means, self.covariances, self.cluster_prior, gs)

    def next_cluster_distribution(self, s: np.ndarray | int, k: int = 1) -> np.ndarray:
        """``P(S_{t+k} | S_t = s)``."""
        return inf.next_cluster_distribution(self.transition_matrix, s, k)

    def most_likely_next_cluster(self, s: np.ndarray | int, k: int = 1) -> np.ndarray:
        """``argmax_j P(S_{t+k} = j | S_t = s)``."""
        return inf.most_likely_next_cluster(self.transition_matrix, s, k)

    def predict(
        self, gs: np.ndarray, s: np.ndarray | int, k: int = 1, *, gs_cov: np.ndarray | None = None
    ) -> inf.Prediction:
        """``P(X~_{t+k} | X~_t = gs, S_t = s)``: a mixture over ``S_{t+k}`` and its moment match."""
        return inf.predict_generalized_state(
            self.dynamics.A,
            self.dynamics.offsets,
            self.dynamics.noise,
            self.transition_matrix,
            gs,
            s,
            k,
            x_cov=gs_cov,
        )

    def initial_distribution(self, initial: str | np.ndarray = "model") -> np.ndarray:
        """The ``(M,)`` distribution a filter starts from, for ``initial=`` of
        :meth:`filter_clusters` and :meth:`filter_observations`.

        ``"model"`` (the default): :attr:`initial_probabilities`, ``P(S_0)``, the
        clusters in which the demonstrations *started*; right for sequences that
        start where demonstrations start, wrong for windows cut from the middle of
        a trajectory (a fitted ``P(S_0)`` is zero for most clusters).
        ``"prior"``: :attr:`cluster_prior`, the clusters' training frequencies; use it
        for sequences that start at an unknown point of a trajectory.
        ``"stationary"``: the transition matrix's stationary distribution
        (:func:`dbnoil.expert.inference.stationary_distribution`, which says what it returns
        for a reducible chain); for a chain that has been running a long time.
        ``"uniform"``: ``1 / M``. An ``(M,)`` array: that distribution (validated).
        Raises :class:`~dbnoil.errors.ConfigError` for anything else.
        """
        return inf.initial_distribution(
            initial,
            model=self.initial_probabilities,
            prior=self.cluster_prior,
            transition=self.transition_matrix,
            n_clusters=self.n_clusters,
        )

    def filter_clusters(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        initial: str | np.ndarray = "model",
        model: str = "hmm",
        backend: str = "numpy",
        device: Any = None,
    ) -> inf.ClusterFilterResult | list[inf.ClusterFilterResult]:
        """Exact ``P(S_t | X~_{1:t})`` and the log-likelihood, for a ``(T, D)`` sequence of
        generalized states (one result) or a list of them (a list of results, equal to
        separate calls).

        With ``model="hmm"`` (the default), the *HMM view*: ``P(X~_t | S_t) = N(xi~_m,
        Sigma~_m)`` is the emission of every step and the CLG dynamics
        ``P(X~_{t+1} | X~_t, S_{t+1})`` are ignored, so the log-likelihood is that of the
        HMM view, not of the full DBN (see :func:`dbnoil.expert.inference.filter_clusters`).
        ``model="switching"`` filters the DBN given ``X~`` instead (the CLG CPD as the
        emission of every step after the first, see :mod:`dbnoil.expert.sequence`).
        ``initial`` picks the first step's cluster distribution (see
        :meth:`initial_distribution`): keep ``"model"`` for sequences that start where
        demonstrations start, use ``"prior"`` for windows cut from the middle of a
        trajectory. ``backend="torch"`` (with ``device``) runs it with PyTorch.
        """
        if isinstance(gs, (list, tuple)) or model != "hmm" or backend != "numpy":
            from dbnoil.expert import sequence

            return sequence.filter_clusters(
                sequence.params_from_model(self, initial),
                gs,
                model=model,  # type: ignore[arg-type]
                backend=backend,  # type: ignore[arg-type]
                device=device,
            )
        return inf.filter_clusters(
            self.initial_distribution(initial),
            self.transition_matrix,
            self.means,
            self.covariances,
            gs,
        )

    def smooth_clusters(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        initial: str | np.ndarray = "model",
        model: str = "hmm",
        backend: str = "numpy",
        device: Any = None,
    ) -> SmoothedClusters | list[SmoothedClusters]:
        """Forward-backward smoothing ``P(S_t | X~_{1:T})`` of a ``(T, D)`` sequence (or a
        list of them); ``initial``, ``model`` and ``backend`` as in :meth:`filter_clusters`.
        See :func:`dbnoil.expert.sequence.smooth_clusters`."""
        from dbnoil.expert import sequence

        return sequence.smooth_clusters(
            sequence.params_from_model(self, initial),
            gs,
            model=model,  # type: ignore[arg-type]
            backend=backend,  # type: ignore[arg-type]
            device=device,
        )

    def most_likely_clusters(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        initial: str | np.ndarray = "model",
        model: str = "hmm",
        backend: str = "numpy",
        device: Any = None,
    ) -> ViterbiPath | list[ViterbiPath]:
        """The most probable cluster path (Viterbi), with ``.path`` and ``.log_probability``,
        of a ``(T, D)`` sequence (or a list of them); arguments as in
        :meth:`filter_clusters`. See :func:`dbnoil.expert.sequence.most_likely_clusters`."""
        from dbnoil.expert import sequence

        return sequence.most_likely_clusters(
            sequence.params_from_model(self, initial),
            gs,
            model=model,  # type: ignore[arg-type]
            backend=backend,  # type: ignore[arg-type]
            device=device,
        )

    def log_likelihood(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        model: str = "hmm",
        initial: str | np.ndarray = "model",
        backend: str = "numpy",
        device: Any = None,
    ) -> float | list[float]:
        """``log p(X~_{1:T})`` of a ``(T, D)`` sequence (a float) or a list of them (a list)
        under ``model="hmm"`` (the HMM view) or ``"switching"`` (the DBN of Fig. 1 given
        ``X~``, with the CLG dynamics). See :func:`dbnoil.expert.sequence.log_likelihood`."""
        from dbnoil.expert import sequence

        return sequence.log_likelihood(
            sequence.params_from_model(self, initial),
            gs,
            model=model,  # type: ignore[arg-type]
            backend=backend,  # type: ignore[arg-type]
            device=device,
        )

    def refine(self, demos: Any = None, **options: Any) -> ExpertDBN:
        """EM refinement of the model (Baum-Welch) from this one, regularised (MAP) and
        stopped on held-out demonstrations by default; returns the new expert, whose
        ``metadata["refinement"]`` reports the log-likelihood of every iteration.

        ``demos`` are :class:`~dbnoil.data.demonstrations.Demonstrations`, a list of ``(T, D)``
        generalized-state sequences, or ``None`` (the model's own training sequences).
        The options (``iterations``, ``model``, ``regularization``, ``validation``,
        ``tol``, ...) are those of :func:`dbnoil.expert.em.refine`.
        """
        from dbnoil.expert.em import refine

        return refine(self, demos, **options).expert

    def filter_observations(
        self,
        z: np.ndarray | list[np.ndarray],
        *,
        n_particles: int = 100,
        seed: SeedLike = None,
        initial: str | np.ndarray = "model",
        **kwargs: Any,
    ) -> MJPFResult | list[MJPFResult]:
        """Markov Jump Particle Filter on raw observations ``Z_{1:T}`` (see :mod:`dbnoil.expert.mjpf`).

        ``z`` is one ``(T, d)`` array (one result) or a batch of them (a list of results).
        ``initial`` is the distribution the particles' first cluster is drawn from (see
        :meth:`initial_distribution`; ``"prior"`` for observations that start
        mid-trajectory).
        """
        from dbnoil.expert.mjpf import markov_jump_particle_filter

        return markov_jump_particle_filter(
            self, z, n_particles=n_particles, seed=seed, initial=initial, **kwargs
        )

    def sample(
        self,
        n_steps: int,
        *,
        n: int = 1,
        start_cluster: int | np.ndarray | None = None,
        start_state: np.ndarray | None = None,
        seed: SeedLike = None,
    ) -> SampledTrajectories:
        """Generate ``n`` trajectories of ``n_steps`` slices from the DBN."""
        from dbnoil.expert.sampling import sample_trajectories

        return sample_trajectories(
            self.initial_probabilities,
            self.transition_matrix,
            self.means,
            self.covariances,
            self.dynamics.A,
            self.dynamics.offsets,
            self.dynamics.noise,
            self.observation.H,
            self.observation.R,
            n_steps,
            n=n,
            start_cluster=start_cluster,
            start_state=start_state,
            seed=seed,
        )

    # ----------------------------------------------------------------- interop
    def to_pgmpy(
        self,
        *,
        initial: str | np.ndarray = "model",
        state_names: str = "index",
        name: str | None = None,
        emission: np.ndarray | None = None,
        emission_name: str = "O",
    ) -> Any:
        """Export the discrete layer as a pgmpy ``DynamicBayesianNetwork``.

        Nodes ``("S", 0)`` and ``("S", 1)`` with :class:`pgmpy.factors.discrete.TabularCPD`
        (pgmpy's layout: one *column* per parent state, so the transition CPD's
        values are ``T.T``). An optional discrete emission table ``(M, K)``,
        ``P(O_t = k | S_t = m)``, adds an observed node ``O`` so that pgmpy's
        ``DBNInference`` can filter discrete evidence.

        Parameters
        ----------
        initial:
            The CPD of ``("S", 0)``, resolved by :meth:`initial_distribution`:
            ``"model"`` (``P(S_0)``, the demonstrations' first clusters; a fitted
            ``P(S_0)`` is zero for most clusters, and pgmpy's evidence queries from
            such a cluster are ``0 / 0``), ``"prior"`` (the cluster prior, positive for
            every cluster of a fitted model: evidence ``("S", 0) = m`` from any cluster
            then gives ``next_cluster_distribution(m, k)``), ``"stationary"`` (zero on
            the transient clusters of a reducible chain), ``"uniform"`` or an array.
        state_names:
            ``"index"``: the cluster indices ``0 .. M-1`` (and ``0 .. K-1`` for ``O``),
            which pgmpy's ``simulate`` accepts (its sampler cannot take string states
            under numpy 2); ``"label"``: ``"s0" .. "s{M-1}"`` (and ``"o0" ..``).
        name:
            The network's name (``dbn.name``); by default ``metadata["name"]`` when the
            model has one, else ``"dbnoil_expert_{M}_clusters"``.
        """
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            from pgmpy.factors.discrete import TabularCPD
            from pgmpy.models import DynamicBayesianNetwork

        from dbnoil.errors import ConfigError

        M = self.n_clusters
        if state_names not in ("index", "label"):
            raise ConfigError(f"state_names must be 'index' or 'label', got {state_names!r}")
        p0 = np.array(self.initial_distribution(initial), dtype=float)
        names: list[Any] = list(range(M)) if state_names == "index" else [f"s{m}" for m in range(M)]
        edges = [(("S", 0), ("S", 1))]
        if emission is not None:
            emission = np.asarray(emission, dtype=float)
            if emission.ndim != 2 or emission.shape[0] != M:
                raise ModelError(f"emission must be ({M}, K), got shape {emission.shape}")
            edges += [(("S", 0), (emission_name, 0)), (("S", 1), (emission_name, 1))]
        dbn = DynamicBayesianNetwork(edges)
        if name is None:
            stored = self.metadata.get("name")
            name = stored if isinstance(stored, str) and stored else f"dbnoil_expert_{M}_clusters"
        dbn.name = str(name)
        cpds = [
            TabularCPD(("S", 0), M, p0.reshape(M, 1), state_names={("S", 0): names}),
            TabularCPD(
                ("S", 1),
                M,
                self.transition_matrix.T,
                evidence=[("S", 0)],
                evidence_card=[M],
                state_names={("S", 1): names, ("S", 0): names},
            ),
        ]
        if emission is not None:
            K = emission.shape[1]
            onames: list[Any] = (
                list(range(K)) if state_names == "index" else [f"o{k}" for k in range(K)]
            )
            for t in (0, 1):
                cpds.append(
                    TabularCPD(
                        (emission_name, t),
                        K,
                        emission.T,
                        evidence=[("S", t)],
                        evidence_card=[M],
                        state_names={(emission_name, t): onames, ("S", t): names},
                    )
                )
        dbn.add_cpds(*cpds)
        dbn.check_model()
        return dbn

    def save_bif(self, path: str | os.PathLike[str]) -> None:
        """Save the discrete layer (its 2-slice unrolled BN) as BIF through pgmpy, atomically."""
        from dbnoil._core.atomic import atomic_path

        dbn = self.to_pgmpy()
        bn = dbn.get_constant_bn()
        bn.name = dbn.name  # get_constant_bn drops the network's name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            from pgmpy.readwrite import BIFWriter
        with atomic_path(path) as tmp:
            BIFWriter(bn).write(str(tmp))

    # ----------------------------------------------------------------- persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Save in dbnoil's versioned expert format (:mod:`dbnoil.expert.file_format`),
        atomically; returns the path written.

        Raises :class:`~dbnoil.errors.ModelError` (and leaves ``path`` alone) when the
        model cannot be stored faithfully.

        >>> import os, tempfile
        >>> model = ExpertDBN.from_parameters(
        ...     np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]), np.stack([np.eye(4)] * 2),
        ...     [[0.9, 0.1], [0.0, 1.0]], metadata={"note": "by hand"})
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     _ = model.save(os.path.join(tmp, "expert.npz"))
        ...     loaded = ExpertDBN.load(os.path.join(tmp, "expert.npz"))
        >>> loaded.equals(model), loaded.metadata, loaded.training
        (True, {'note': 'by hand'}, None)
        """
        from dbnoil._core.persistence import write_container
        from dbnoil.expert.file_format import expert_payload

        header, arrays = expert_payload(self, path)
        write_container(path, "expert", header, arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ExpertDBN:
        """Load a model saved by :meth:`save`; bad files raise :class:`~dbnoil.errors.ModelFormatError`."""
        import dbnoil.expert.file_format  # noqa: F401  (registers the format)
        from dbnoil._core.persistence import read_container

        header, arrays = read_container(path, "expert")
        return cls.from_payload(path, header, arrays)

    @classmethod
    def from_payload(
        cls, path: str | os.PathLike[str], header: Any, arrays: Any
    ) -> ExpertDBN:
        """The model from an expert file's header keys and arrays (also embedded in
        learner files); every problem raises :class:`~dbnoil.errors.ModelFormatError`."""
        from dbnoil._core.persistence import format_error
        from dbnoil.expert.checks import check_magnitudes
        from dbnoil.expert.file_format import expert_parts

        parts = expert_parts(path, header, arrays)
        training = None if parts["training"] is None else TrainingRecord(**parts["training"])
        try:
            model = cls(
                *parts["cpds"],
                dt=parts["dt"],
                cluster_prior=parts["cluster_prior"],
                training=training,
                metadata=parts["metadata"],
            )
        # ModelError is a ValueError; the others guard against numpy surprises in the checks.
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise format_error(path, f"the stored model is invalid: {exc}") from exc
        # finite but absurd parameters (e.g. A = 1e300) would make queries NaN later
        check_magnitudes(arrays, path=path)
        return model

    def equals(self, other: ExpertDBN, *, rtol: float = 0.0, atol: float = 0.0) -> bool:
        """True when both models have the same parameters: bit for bit by default, or
        within ``rtol`` and ``atol`` as :func:`numpy.allclose` compares (two builds of
        numpy or BLAS may round the same fit differently in the last bits)."""
        if not isinstance(other, ExpertDBN) or self.dt != other.dt:
            return False

        def same(a: np.ndarray, b: np.ndarray) -> bool:
            if rtol == 0.0 and atol == 0.0:
                return bool(np.array_equal(a, b))
            return a.shape == b.shape and bool(np.allclose(a, b, rtol=rtol, atol=atol))

        for a, b in zip(self.get_cpds(), other.get_cpds(), strict=True):
            for key, arr in a.arrays().items():
                if not same(arr, b.arrays()[key]):
                    return False
        return same(self.cluster_prior, other.cluster_prior)

    # ----------------------------------------------------------------- inspection
    def summary(self, *, top: int = 3) -> str:
        """A readable account of the model: sizes, clusters, dwell times, likely transitions."""
        M, d = self.n_clusters, self.dim
        T = self.transition_matrix
        lines = [
            f"ExpertDBN: {M} clusters, generalized state of dimension {2 * d}, dt = {self.dt:g} s",
            "  nodes per slice: S (discrete), X~ (generalized state), Z (observation)",
            f"  H = [I_{d} 0], R = diag({', '.join(f'{v:.3g}' for v in np.diag(self.observation.R))})",
        ]
        if self.training is not None:
            lines.append(
                f"  fitted on {self.training.lengths.size} trajectories, "
                f"{int(self.training.lengths.sum())} steps"
            )
        pos_hdr = " ".join(f"{'x' + str(i):>8}" for i in range(d))
        vel_hdr = " ".join(f"{'v' + str(i):>7}" for i in range(d))
        lines.append("")
        lines.append(
            f"  {'cluster':>7} {pos_hdr} {vel_hdr} {'speed':>6} {'dwell':>6}  likely next (p)"
        )
        dwell = self.dwell_time
        for m in range(M):
            pos = " ".join(f"{v:8.2f}" for v in self.means[m, :d])
            vel = " ".join(f"{v:7.2f}" for v in self.means[m, d:])
            speed = float(np.linalg.norm(self.means[m, d:]))
            row = T[m].copy()
            order = [j for j in np.argsort(-row, kind="stable") if row[j] > 0][:top]
            nxt = ", ".join(f"{j} ({row[j]:.2f})" for j in order)
            dw = "inf" if not np.isfinite(dwell[m]) else f"{dwell[m]:.1f}"
            lines.append(f"  {m:>7} {pos} {vel} {speed:6.2f} {dw:>6}  {nxt}")
        absorbing = np.nonzero(np.isclose(np.diag(T), 1.0))[0]
        if absorbing.size:
            lines.append(f"\n  absorbing clusters (never left): {', '.join(map(str, absorbing))}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"ExpertDBN(n_clusters={self.n_clusters}, dim={self.dim}, dt={self.dt:g})"

    def plot_fig2(self, path: str | None = None) -> Any:
        """The four panels of the paper's Fig. 2 (see :mod:`dbnoil.expert.plotting`)."""
        from dbnoil.expert.plotting import plot_fig2

        return plot_fig2(self, path)
