"""The expert model: an explicit three-level Dynamic Bayesian Network (Fig. 1).

:class:`ExpertDBN` is the thin object users hold: its five CPDs
(:mod:`dbnoil.expert.cpds`), their parameters as one bundle
(:class:`~dbnoil.expert.params.ExpertParams`, ``expert.params``), the training record
and the metadata; its methods delegate to the pure functions of the modules named for
each concept (inference, sequences, the MJPF, sampling, the file format, plots).
:func:`dbnoil.expert.fitting.fit_expert` learns one from a teacher's demonstrations.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import networkx as nx
import numpy as np

from dbnoil._core.persistence import format_error, read_container, write_container
from dbnoil._core.seeding import SeedLike
from dbnoil._core.validation import finite_number, real_array
from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ModelError
from dbnoil.expert import inference as inf
from dbnoil.expert import inspection, interop, sequence
from dbnoil.expert._deprecation import UNSET, warn
from dbnoil.expert._sequence_base import Backend, View
from dbnoil.expert.checks import check_magnitudes
from dbnoil.expert.cpds import (
    CPD,
    ClusterGaussianCPD,
    ConditionalLinearGaussianCPD,
    InitialCPD,
    LinearGaussianCPD,
    TransitionCPD,
    check_model_cpds,
    cpd_table,
    template_graph,
)
from dbnoil.expert.explain import Calibration, Explanation, Signal, explain
from dbnoil.expert.file_format import expert_parts, expert_payload
from dbnoil.expert.gaussian import Gaussian
from dbnoil.expert.hmm import ClusterFilterResult, SmoothedClusters, ViterbiPath
from dbnoil.expert.inference import Initial
from dbnoil.expert.mjpf import MJPFResult, markov_jump_particle_filter
from dbnoil.expert.online import (
    OnlineState,
    state_from_training,
    state_problems,
    update_parts,
    updated_metadata,
)
from dbnoil.expert.params import ExpertParams, TrainingRecord
from dbnoil.expert.plotting import plot_fig2
from dbnoil.expert.sampling import SampledTrajectories, sample_trajectories

__all__ = ["ExpertDBN", "TrainingRecord", "expert_from_payload"]

Node = tuple[str, int]


def _check_dt(dt: Any) -> float:
    return finite_number("dt", dt, positive=True, error=ModelError)


def _parameter(value: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A model parameter as a float array of real numbers (of ``shape`` when given)."""
    arr = real_array(value, name, ModelError)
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
    :meth:`from_parameters` by hand, from its parameters bundle (``ExpertDBN(params)``),
    or from the CPD objects themselves (the way pgmpy models are built from their CPDs)::

        ExpertDBN(InitialCPD(p0), TransitionCPD(T), ClusterGaussianCPD(means, covs),
                  ConditionalLinearGaussianCPD(A, B, u, Q), LinearGaussianCPD(H, R), dt=0.5)

    Parameters
    ----------
    initial, transition, emission, dynamics, observation:
        The five CPDs above; or ``initial`` an :class:`~dbnoil.expert.params.ExpertParams`
        alone (which holds ``dt`` and the cluster prior too).
    dt:
        Sampling time (s).
    cluster_prior:
        ``(M,)`` prior of the posterior query ``P(S | X~)``; by default the clusters'
        training frequencies when ``training`` is given, else uniform.
    training:
        Optional :class:`~dbnoil.expert.params.TrainingRecord` (kept for inspection and
        the plots).
    metadata:
        JSON-ready facts about the model (configuration, seed, provenance).
    online:
        Optional :class:`~dbnoil.expert.online.OnlineState` (:func:`fit_expert
        <dbnoil.expert.fitting.fit_expert>` and :meth:`update` set it).

    Attributes
    ----------
    params:
        The :class:`~dbnoil.expert.params.ExpertParams` bundle every algorithm reads.
    initial, transition, emission, dynamics, observation:
        The CPDs (also by node, :meth:`get_cpds`).
    n_clusters, dim, dt:
        ``M``, ``d`` (``X~`` has ``2d`` components) and the sampling time.
    means, covariances, transition_matrix, initial_probabilities, cluster_prior:
        The parameters most queries read, as ``params`` holds them.
    training, metadata:
        As given.
    online:
        What the model needs to go on learning (:class:`~dbnoil.expert.online.OnlineState`:
        its GNG-U network and sufficient statistics; :meth:`update`), or None.

    Raises
    ------
    ModelError
        A CPD of the wrong type, an invalid ``dt``, metadata or training record, or a
        model that fails :meth:`check_model`.

    Examples
    --------
    >>> import numpy as np
    >>> model = ExpertDBN(
    ...     InitialCPD([1.0, 0.0]), TransitionCPD([[0.9, 0.1], [0.0, 1.0]]),
    ...     ClusterGaussianCPD([[0.0, 0, 1, 0], [5.0, 0, 0, 1]], np.stack([np.eye(4)] * 2)),
    ...     ConditionalLinearGaussianCPD(np.diag([1.0, 1, 0, 0]), np.vstack([0.5 * np.eye(2),
    ...                                  np.eye(2)]), [[1.0, 0], [0, 1]], np.stack([np.eye(4)] * 2)),
    ...     LinearGaussianCPD(np.eye(2, 4), 0.01 * np.eye(2)), dt=0.5)
    >>> model
    ExpertDBN(n_clusters=2, dim=2, dt=0.5)
    >>> ExpertDBN(model.params).equals(model)
    True
    """

    def __init__(
        self,
        initial: InitialCPD | ExpertParams,
        transition: TransitionCPD | None = None,
        emission: ClusterGaussianCPD | None = None,
        dynamics: ConditionalLinearGaussianCPD | None = None,
        observation: LinearGaussianCPD | None = None,
        *,
        dt: float | None = None,
        cluster_prior: np.ndarray | None = None,
        training: TrainingRecord | None = None,
        metadata: dict[str, Any] | None = None,
        online: OnlineState | None = None,
    ) -> None:
        if isinstance(initial, ExpertParams):
            given = [transition, emission, dynamics, observation, dt, cluster_prior]
            if any(x is not None for x in given):
                raise ModelError(
                    "ExpertDBN(params) takes the CPDs, dt and the cluster prior from params: "
                    "pass them either as an ExpertParams or one by one"
                )
            p = initial
            initial = InitialCPD(p.initial)
            transition = TransitionCPD(p.transition)
            emission = ClusterGaussianCPD(p.means, p.covariances)
            dynamics = ConditionalLinearGaussianCPD(p.A, p.B, p.inputs, p.noise)
            observation = LinearGaussianCPD(p.H, p.R)
            dt, cluster_prior = p.dt, p.cluster_prior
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
        dt = _check_dt(dt)
        if metadata is not None and not isinstance(metadata, dict):
            raise ModelError(f"metadata must be a dict, got {type(metadata).__name__}")
        if training is not None and not isinstance(training, TrainingRecord):
            raise ModelError(f"training must be a TrainingRecord, got {type(training).__name__}")
        if online is not None and not isinstance(online, OnlineState):
            raise ModelError(f"online must be an OnlineState, got {type(online).__name__}")
        self.initial = initial
        self.transition = transition
        self.emission = emission
        self.dynamics = dynamics
        self.observation = observation
        self.dt = float(dt)
        self.training = training
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.online = online
        M = emission.n_states
        if cluster_prior is None:
            counts = None
            if training is not None:
                counts = real_array(training.counts, "the training counts", ModelError)
            if counts is not None and counts.shape == (M,) and counts.sum() > 0:
                cluster_prior = counts / counts.sum()
            else:
                cluster_prior = np.full(M, 1.0 / max(M, 1))
        prior = np.array(real_array(cluster_prior, "the cluster prior", ModelError))
        prior.setflags(write=False)
        self.cluster_prior = prior
        check_model_cpds(*self.get_cpds(), cluster_prior=prior)
        if online is not None:
            problems = state_problems(online, M, emission.means.shape[1])
            if problems:
                raise ModelError("invalid online state:\n  - " + "\n  - ".join(problems))
        self.n_clusters = M
        self.dim = int(observation.H.shape[0])
        self.means = emission.means
        self.covariances = emission.covariances
        self.transition_matrix = transition.matrix
        self.initial_probabilities = initial.probabilities
        self.params = ExpertParams(
            initial=initial.probabilities,
            transition=transition.matrix,
            means=emission.means,
            covariances=emission.covariances,
            A=dynamics.A,
            B=dynamics.B,
            inputs=dynamics.inputs,
            noise=dynamics.noise,
            H=observation.H,
            R=observation.R,
            cluster_prior=prior,
            dt=self.dt,
        )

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

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ExpertDBN:
        """Load a model saved by :meth:`save` (any format version this dbnoil reads);
        bad files raise :class:`~dbnoil.errors.ModelFormatError`."""
        header, arrays = read_container(path, "expert")
        return expert_from_payload(path, header, arrays)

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
        header, arrays = expert_payload(self, path)
        write_container(path, "expert", header, arrays)
        return Path(path)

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

    # ----------------------------------------------------------------- structure
    def get_cpds(self, node: Node | None = None) -> Any:
        """All CPDs (a list, in the template's order), or the CPD of one node of the
        2-slice template, found from what the CPDs declare (``("Z", 1)`` shares
        ``("Z", 0)``'s CPD; ``("S", 1) -> ("X", 1)`` is the CLG)."""
        cpds: list[CPD] = [
            self.initial,
            self.transition,
            self.emission,
            self.dynamics,
            self.observation,
        ]
        if node is None:
            return cpds
        table = cpd_table(cpds)
        key = (str(node[0]), int(node[1]))
        if key not in table:
            raise ModelError(f"no node {key!r}; nodes are {sorted(table)}")
        return table[key]

    @property
    def graph(self) -> nx.DiGraph:
        """The 2-slice template as a networkx DiGraph drawn from the CPDs
        (:func:`dbnoil.expert.cpds.template_graph`); each node carries its ``cpd``."""
        return template_graph(self.get_cpds())

    def check_model(self) -> bool:
        """Validate every CPD and their mutual consistency.

        Raises :class:`~dbnoil.errors.ModelError` naming every problem found
        (shapes, positive definiteness, rows summing to 1); returns True otherwise.
        """
        check_model_cpds(*self.get_cpds(), cluster_prior=self.cluster_prior)
        return True

    @property
    def world(self) -> WorldConfig | None:
        """The world the demonstrations imply (``metadata["world"]``, written by
        :func:`~dbnoil.expert.fitting.fit_expert`), or None for a model without one."""
        data = self.metadata.get("world") if isinstance(self.metadata, dict) else None
        if not isinstance(data, dict):
            return None
        try:
            return WorldConfig(**data)
        except TypeError as exc:  # unknown or missing fields
            raise ModelError(f"the model's metadata['world'] is not a world: {exc}") from None

    # ----------------------------------------------------------------- queries
    def cluster_distribution(self, m: int | np.ndarray) -> Gaussian:
        """``N(xi~_m, Sigma~_m)`` of cluster(s) ``m``; ``.action_block()`` is ``g_a`` of
        eq. (4), ``.state_block()`` ``g_s`` of eq. (6)."""
        return Gaussian(self.means[m], self.covariances[m], self.dim)

    def activated_cluster(self, gs: np.ndarray) -> int | np.ndarray:
        """eq. (5): the nearest centroid to generalized state(s) (or positions): an int
        for one state ``(D,)`` or ``(d,)``, ``(B,)`` ints for a batch
        (:func:`dbnoil.expert.inference.nearest_cluster`)."""
        return inf.nearest_cluster(self.means, gs)

    def cluster_posterior(self, gs: np.ndarray) -> np.ndarray:
        """``P(S | X~)`` with the cluster prior (``(M,)`` or ``(B, M)``,
        :func:`dbnoil.expert.inference.cluster_posterior`)."""
        return inf.cluster_posterior(self.means, self.covariances, self.cluster_prior, gs)

    def next_cluster_distribution(self, s: np.ndarray | int, k: int = 1) -> np.ndarray:
        """``P(S_{t+k} | S_t = s)``: rows of ``T^k``
        (:func:`dbnoil.expert.inference.next_cluster_distribution`)."""
        return inf.next_cluster_distribution(self.transition_matrix, s, k)

    def predict(
        self, gs: np.ndarray, s: np.ndarray | int, k: int = 1, *, gs_cov: np.ndarray | None = None
    ) -> inf.Prediction:
        """``P(X~_{t+k} | X~_t = gs, S_t = s)``: a mixture over ``S_{t+k}`` and its moment
        match (:func:`dbnoil.expert.inference.predict_generalized_state`)."""
        p = self.params
        return inf.predict_generalized_state(
            p.A, p.offsets, p.noise, p.transition, gs, s, k, x_cov=gs_cov
        )

    def filter_clusters(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        initial: Initial = "start",
        view: View = "hmm",
        backend: Backend = "numpy",
        device: Any = None,
        model: Any = UNSET,
    ) -> ClusterFilterResult | list[ClusterFilterResult]:
        """Exact ``P(S_t | X~_{1:t})`` and the log-likelihood, for a ``(T, D)`` sequence of
        generalized states (one result) or a list of them (a list of results, equal to
        separate calls).

        With ``view="hmm"`` (the default), the *HMM view*: ``P(X~_t | S_t) = N(xi~_m,
        Sigma~_m)`` is the emission of every step and the CLG dynamics
        ``P(X~_{t+1} | X~_t, S_{t+1})`` are ignored, so the log-likelihood is that of the
        HMM view, not of the full DBN. ``view="switching"`` filters the DBN given ``X~``
        instead (the CLG CPD as the emission of every step after the first). ``initial``
        picks the first step's cluster distribution
        (:func:`~dbnoil.expert.inference.initial_distribution`): keep ``"start"`` for
        sequences that start where demonstrations start, use ``"prior"`` for windows cut
        from the middle of a trajectory. ``backend="torch"`` (with ``device``) runs it
        with PyTorch. See :func:`dbnoil.expert.sequence.filter_clusters`.
        """
        return sequence.filter_clusters(
            self.params, gs, initial=initial, view=view, backend=backend, device=device,
            model=model,
        )

    def smooth_clusters(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        initial: Initial = "start",
        view: View = "hmm",
        backend: Backend = "numpy",
        device: Any = None,
        model: Any = UNSET,
    ) -> SmoothedClusters | list[SmoothedClusters]:
        """Forward-backward smoothing ``P(S_t | X~_{1:T})`` of a ``(T, D)`` sequence (or a
        list of them); ``initial``, ``view`` and ``backend`` as in :meth:`filter_clusters`.
        See :func:`dbnoil.expert.sequence.smooth_clusters`."""
        return sequence.smooth_clusters(
            self.params, gs, initial=initial, view=view, backend=backend, device=device,
            model=model,
        )

    def most_likely_clusters(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        initial: Initial = "start",
        view: View = "hmm",
        backend: Backend = "numpy",
        device: Any = None,
        model: Any = UNSET,
    ) -> ViterbiPath | list[ViterbiPath]:
        """The most probable cluster path (Viterbi), with ``.path`` and ``.log_probability``,
        of a ``(T, D)`` sequence (or a list of them); arguments as in
        :meth:`filter_clusters`. See :func:`dbnoil.expert.sequence.most_likely_clusters`."""
        return sequence.most_likely_clusters(
            self.params, gs, initial=initial, view=view, backend=backend, device=device,
            model=model,
        )

    def log_likelihood(
        self,
        gs: np.ndarray | list[np.ndarray],
        *,
        view: View = "hmm",
        initial: Initial = "start",
        backend: Backend = "numpy",
        device: Any = None,
        model: Any = UNSET,
    ) -> float | list[float]:
        """``log p(X~_{1:T})`` of a ``(T, D)`` sequence (a float) or a list of them (a list)
        under ``view="hmm"`` (the HMM view) or ``"switching"`` (the DBN of Fig. 1 given
        ``X~``, with the CLG dynamics). See :func:`dbnoil.expert.sequence.log_likelihood`."""
        return sequence.log_likelihood(
            self.params, gs, initial=initial, view=view, backend=backend, device=device,
            model=model,
        )

    def filter_observations(
        self,
        z: np.ndarray | list[np.ndarray],
        *,
        n_particles: int = 100,
        seed: SeedLike = None,
        initial: Initial = "start",
        resample_threshold: float = 0.5,
        method: Literal["fast", "reference"] = "fast",
    ) -> MJPFResult | list[MJPFResult]:
        """Markov Jump Particle Filter on raw observations ``Z_{1:T}``
        (:func:`dbnoil.expert.mjpf.markov_jump_particle_filter`).

        ``z`` is one ``(T, d)`` array (one result) or a batch of them (a list of results).
        ``initial`` is the distribution the particles' first cluster is drawn from
        (:func:`~dbnoil.expert.inference.initial_distribution`; ``"prior"`` for
        observations that start mid-trajectory).
        """
        return markov_jump_particle_filter(
            self.params,
            z,
            n_particles=n_particles,
            seed=seed,
            initial=initial,
            resample_threshold=resample_threshold,
            method=method,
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
        """Generate ``n`` trajectories of ``n_steps`` slices from the DBN
        (:func:`dbnoil.expert.sampling.sample_trajectories`)."""
        return sample_trajectories(
            self.params,
            n_steps,
            n=n,
            start_cluster=start_cluster,
            start_state=start_state,
            seed=seed,
        )

    def update(
        self,
        demos: Any,
        *,
        forgetting: float | None = None,
        passes: int | None = None,
        seed: SeedLike = None,
    ) -> ExpertDBN:
        """The model updated online by new demonstrations (a batch, or one trajectory):
        GNG-U goes on from its nodes and the CPDs follow from sufficient statistics,
        without a refit (:func:`dbnoil.expert.online.update_parts`, whose module
        docstring gives the rules).

        Parameters
        ----------
        demos:
            New :class:`~dbnoil.data.demonstrations.Demonstrations` of the expert's ``dt``
            and dimension (or their :class:`~dbnoil.expert.filtering.FilterResult`); none
            (an empty batch) returns this model itself.
        forgetting:
            ``f`` in ``[0, 1)``: every new trajectory multiplies what came before it by
            ``1 - f`` (half-life ``log 2 / -log(1 - f)`` trajectories); ``None`` (the
            default) forgets nothing.
        passes:
            GNG-U's passes over the new data (the fit's ``gng.passes`` by default).
        seed:
            Seed of the order GNG-U sees the new steps in: the same seed, the same model.

        Returns
        -------
        ExpertDBN
            A new model; its ``online`` state goes on, its training record is dropped
            (it no longer describes the model's data), ``metadata["updates"]`` counts
            the updates and keeps the last one's
            :class:`~dbnoil.expert.online.UpdateReport`.

        Raises
        ------
        ModelError
            A model with neither an online state nor a training record, or without the
            fitted CLG structure.
        DataFormatError
            Demonstrations of another ``dt`` or dimension.
        ConfigError
            A bad ``forgetting`` or ``passes``.

        Examples
        --------
        >>> import dbnoil
        >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=0), seed=0)
        >>> new = expert.update(dbnoil.simulate_demonstrations(1, seed=9), seed=0)
        >>> new.metadata["updates"]["last"]["n_trajectories"], new.check_model()
        (1, True)
        >>> expert.update(dbnoil.simulate_demonstrations(1, seed=9), seed=0).equals(new)
        True
        """
        if isinstance(demos, (list, tuple)) and len(demos) == 0:
            return self  # no new data: nothing changes
        state = self.online
        if state is None:
            if self.training is None:
                raise ModelError(
                    "this model has neither an online state nor a training record: it cannot "
                    "be updated (fit it with fit_expert)"
                )
            state = state_from_training(self.params, self.training, self.metadata)
        params, new_state, report = update_parts(
            self.params, state, self.metadata, demos,
            forgetting=forgetting, passes=passes, seed=seed,
        )
        return ExpertDBN(
            params, metadata=updated_metadata(self.metadata, report), online=new_state
        )

    def explain(
        self,
        data: Any,
        *,
        calibration: Calibration | None = None,
        held_out: Any = None,
        threshold: float | None = None,
        false_alarm: float = 0.01,
        signal: Signal = "log_density",
        config: Config | None = None,
        seed: int | None = 0,
    ) -> Explanation | list[Explanation]:
        """The abnormal situations of a trajectory explained: each event's step and
        position, the expected and the observed cluster transition, the block that
        surprised and by how much, and the action of the learner's set that would have
        avoided it, with its imitation cost beside the taken one's
        (:func:`dbnoil.expert.explain.explain`, whose arguments these are).

        The threshold is calibrated on ``held_out`` normal demonstrations (or given as
        ``calibration=`` or ``threshold=``) at ``false_alarm`` (1% of normal steps).

        Examples
        --------
        >>> import dbnoil
        >>> from dbnoil.world.anomalies import anomalous_trajectory
        >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(40, seed=0), seed=0)
        >>> run = anomalous_trajectory([12.0, 3.0], "reversal", onset=5, rng=3)
        >>> found = expert.explain(run.positions, held_out=dbnoil.simulate_demonstrations(20, seed=1))
        >>> any(abs(e.step - 5) <= 2 for e in found.events)
        True
        """
        return explain(
            self,
            data,
            calibration=calibration,
            held_out=held_out,
            threshold=threshold,
            false_alarm=false_alarm,
            signal=signal,
            config=config,
            seed=seed,
        )

    # ----------------------------------------------------------------- interop, inspection
    def to_pgmpy(
        self,
        *,
        initial: Initial | Literal["auto"] = "auto",
        state_names: Literal["index", "label"] = "index",
        name: str | None = None,
        emission: np.ndarray | None = None,
        emission_name: str = "O",
    ) -> Any:
        """The discrete layer as a pgmpy ``DynamicBayesianNetwork``
        (:func:`dbnoil.expert.interop.to_pgmpy`, whose arguments these are); by default
        evidence from any cluster has a finite answer. The network is named
        ``metadata["name"]`` when the model has one."""
        if name is None:
            name = interop.network_name(self.metadata, self.n_clusters)
        return interop.to_pgmpy(
            self.params,
            initial=initial,
            state_names=state_names,
            name=name,
            emission=emission,
            emission_name=emission_name,
        )

    def summary(self, *, top: int = 3) -> str:
        """A readable account of the model: sizes, clusters, dwell times, likely
        transitions (:func:`dbnoil.expert.inspection.summary`)."""
        return inspection.summary(self, top=top)

    def plot_fig2(self, path: str | os.PathLike[str] | None = None) -> Any:
        """The four panels of the paper's Fig. 2 (:func:`dbnoil.expert.plotting.plot_fig2`)."""
        return plot_fig2(self, path)

    def __repr__(self) -> str:
        return f"ExpertDBN(n_clusters={self.n_clusters}, dim={self.dim}, dt={self.dt:g})"

    def __getattr__(self, name: str) -> Any:
        """The names this class had in dbnoil 0.1 and now has elsewhere, for one release
        (each with a DeprecationWarning saying where)."""
        moved = _MOVED.get(name)
        if moved is None or name.startswith("__"):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        where, get = moved
        warn(f"ExpertDBN.{name} is deprecated: use {where}")
        return get(self)


def _refine(expert: ExpertDBN) -> Any:
    import importlib

    fitting = importlib.import_module("dbnoil.expert.fitting")

    def refine(demos: Any = None, **options: Any) -> ExpertDBN:
        return fitting.refine(expert, demos, **options).expert

    return refine


#: Deprecated attribute -> (what to use instead, how to get it from a model).
_MOVED: dict[str, tuple[str, Any]] = {
    "initial_distribution": (
        "dbnoil.expert.inference.initial_distribution(initial, expert.params)",
        lambda e: lambda initial="start": inf.initial_distribution(initial, e.params),
    ),
    "most_likely_next_cluster": (
        "dbnoil.expert.inference.most_likely_next_cluster(expert.transition_matrix, s, k)",
        lambda e: lambda s, k=1: inf.most_likely_next_cluster(e.transition_matrix, s, k),
    ),
    "mean_velocities": ("expert.params.mean_velocities", lambda e: e.params.mean_velocities),
    "expected_dwell_time": (
        "expert.params.expected_dwell_time",
        lambda e: e.params.expected_dwell_time,
    ),
    "dwell_time": ("dbnoil.expert.inspection.dwell_time(expert)", inspection.dwell_time),
    "transition_matrix_no_self": (
        "dbnoil.expert.inspection.transition_matrix_no_self(expert)",
        inspection.transition_matrix_no_self,
    ),
    "edges": ("list(expert.graph.edges)", lambda e: list(e.graph.edges)),
    "save_bif": (
        "dbnoil.expert.interop.save_bif(expert, path)",
        lambda e: lambda path: interop.save_bif(
            e.params, path, name=interop.network_name(e.metadata, e.n_clusters)
        ),
    ),
    "refine": ("dbnoil.expert.fitting.refine(expert, demos, ...).expert", _refine),
}


def expert_from_payload(
    path: str | os.PathLike[str], header: Any, arrays: Any
) -> ExpertDBN:
    """The model from an expert file's header keys and arrays (also embedded in learner
    files); every problem raises :class:`~dbnoil.errors.ModelFormatError` naming ``path``."""
    parts = expert_parts(path, header, arrays)
    try:
        model = ExpertDBN(
            parts.params,
            training=parts.training,
            metadata=parts.metadata,
            online=parts.online,
        )
    # ModelError is a ValueError; the others guard against numpy surprises in the checks.
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise format_error(path, f"the stored model is invalid: {exc}") from exc
    # finite but absurd parameters (e.g. A = 1e300) would make queries NaN later
    check_magnitudes(arrays, path=path)
    return model
