"""Conditional probability distributions of the expert DBN (Fig. 1).

pgmpy's DynamicBayesianNetwork accepts only tabular CPDs and its
``LinearGaussianCPD`` is scalar, so the continuous, vector-valued CPDs of the
expert model are this project's own. Each CPD is a frozen dataclass holding its
parameters as read-only arrays, with

* ``variable`` and ``parents``: node names of the 2-slice template,
  e.g. ``("X", 1)`` with parents ``(("X", 0), ("S", 1))``;
* ``check()``: a list of what is wrong (empty when valid), used by
  :meth:`dbnoil.expert.dbn.ExpertDBN.check_model`;
* ``arrays()``: its parameters by name, which is how it is saved.

``M`` is the number of clusters, ``D = 2d`` the generalized-state dimension,
``d`` the observation dimension.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import networkx as nx
import numpy as np

from dbnoil.errors import ModelError

__all__ = [
    "CPD",
    "LEVELS",
    "ClusterGaussianCPD",
    "ConditionalLinearGaussianCPD",
    "InitialCPD",
    "LinearGaussianCPD",
    "TransitionCPD",
    "cpd_table",
    "model_problems",
    "template_graph",
]

Node = tuple[str, int]
_ATOL = 1e-8


def _frozen(a: np.ndarray, name: str) -> np.ndarray:
    """A read-only float copy; ragged, boolean, complex, string or object input is a ModelError."""
    try:
        raw = np.asarray(a)
    except (TypeError, ValueError):
        raise ModelError(f"{name} must be a regular array of real numbers") from None
    if raw.dtype.kind not in "iuf":
        raise ModelError(f"{name} must hold real numbers, got dtype {raw.dtype}")
    arr = np.array(raw, dtype=float, copy=True)
    arr.setflags(write=False)
    return arr


def _check_stochastic(name: str, p: np.ndarray, axis: int = -1) -> list[str]:
    out = []
    if not np.all(np.isfinite(p)):
        out.append(f"{name} has non-finite entries")
        return out
    if (p < 0).any():
        out.append(f"{name} has negative probabilities")
    sums = p.sum(axis=axis)
    bad = np.nonzero(np.abs(sums - 1.0) > 1e-6)[0] if sums.ndim else []
    if sums.ndim == 0 and abs(float(sums) - 1.0) > 1e-6:
        out.append(f"{name} sums to {float(sums):.6g}, not 1")
    elif len(bad):
        rows = ", ".join(str(int(i)) for i in bad[:5])
        out.append(f"{name}: row(s) {rows} do not sum to 1 (e.g. {float(sums[bad[0]]):.6g})")
    return out


def _check_covariances(name: str, covs: np.ndarray) -> list[str]:
    if not np.all(np.isfinite(covs)):
        return [f"{name} has non-finite entries"]
    out = []
    sym = np.abs(covs - np.swapaxes(covs, -1, -2)).max(axis=(-1, -2))
    scale = np.abs(covs).max(axis=(-1, -2)) + 1.0
    for i in np.atleast_1d(np.nonzero(np.atleast_1d(sym > 1e-9 * scale))[0])[:5]:
        out.append(
            f"{name}[{int(i)}] is not symmetric" if covs.ndim == 3 else f"{name} is not symmetric"
        )
    eig = np.linalg.eigvalsh(0.5 * (covs + np.swapaxes(covs, -1, -2)))
    mins = np.atleast_1d(eig.min(axis=-1))
    for i in np.nonzero(mins <= 0)[0][:5]:
        label = f"{name}[{int(i)}]" if covs.ndim == 3 else name
        out.append(f"{label} is not positive definite (smallest eigenvalue {mins[i]:.3g})")
    return out


@dataclass(frozen=True)
class CPD:
    """Base class: a CPD of one node given its parents."""

    variable: ClassVar[Node]
    parents: ClassVar[tuple[Node, ...]]
    kind: ClassVar[str]

    def check(self) -> list[str]:  # pragma: no cover - overridden
        return []

    def arrays(self) -> dict[str, np.ndarray]:  # pragma: no cover - overridden
        return {}


@dataclass(frozen=True)
class InitialCPD(CPD):
    """``P(S_0 = m) = probabilities[m]``; ``probabilities`` is ``(M,)``."""

    probabilities: np.ndarray
    variable: ClassVar[Node] = ("S", 0)
    parents: ClassVar[tuple[Node, ...]] = ()
    kind: ClassVar[str] = "tabular"

    def __post_init__(self) -> None:
        object.__setattr__(self, "probabilities", _frozen(self.probabilities, "P(S_0)"))

    @property
    def n_states(self) -> int:
        return int(self.probabilities.shape[0])

    def check(self) -> list[str]:
        if self.probabilities.ndim != 1:
            return [f"P(S_0) must be a vector, got shape {self.probabilities.shape}"]
        return _check_stochastic("P(S_0)", self.probabilities)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"probabilities": self.probabilities}


@dataclass(frozen=True)
class TransitionCPD(CPD):
    """``P(S_{t+1} = j | S_t = i) = matrix[i, j]``; the transition matrix (TM), ``(M, M)``.

    Each row is a distribution over the next cluster (note: pgmpy's TabularCPD
    stores the transpose, one *column* per parent state).
    """

    matrix: np.ndarray
    variable: ClassVar[Node] = ("S", 1)
    parents: ClassVar[tuple[Node, ...]] = (("S", 0),)
    kind: ClassVar[str] = "tabular"

    def __post_init__(self) -> None:
        object.__setattr__(self, "matrix", _frozen(self.matrix, "the transition matrix"))

    @property
    def n_states(self) -> int:
        return int(self.matrix.shape[0])

    def check(self) -> list[str]:
        m = self.matrix
        if m.ndim != 2 or m.shape[0] != m.shape[1]:
            return [f"P(S_t+1 | S_t) must be a square matrix, got shape {m.shape}"]
        return _check_stochastic("P(S_t+1 | S_t)", m, axis=1)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"matrix": self.matrix}


@dataclass(frozen=True)
class ClusterGaussianCPD(CPD):
    """``P(X_t | S_t = m) = N(means[m], covariances[m])``: cluster ``s_m`` of the vocabulary.

    ``means`` is ``(M, D)`` (``xi~_m = [xi_m, xidot_m]``), ``covariances`` ``(M, D, D)``.
    """

    means: np.ndarray
    covariances: np.ndarray
    variable: ClassVar[Node] = ("X", 0)
    parents: ClassVar[tuple[Node, ...]] = (("S", 0),)
    kind: ClassVar[str] = "gaussian"

    def __post_init__(self) -> None:
        object.__setattr__(self, "means", _frozen(self.means, "the cluster means"))
        object.__setattr__(self, "covariances", _frozen(self.covariances, "the cluster covariances"))

    @property
    def n_states(self) -> int:
        return int(self.means.shape[0])

    def check(self) -> list[str]:
        m, c = self.means, self.covariances
        if m.ndim != 2:
            return [f"cluster means must be (M, D), got shape {m.shape}"]
        if c.shape != (m.shape[0], m.shape[1], m.shape[1]):
            return [
                f"cluster covariances must be {(m.shape[0], m.shape[1], m.shape[1])}, got {c.shape}"
            ]
        out = [] if np.all(np.isfinite(m)) else ["cluster means have non-finite entries"]
        return out + _check_covariances("cluster covariance", c)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"means": self.means, "covariances": self.covariances}


@dataclass(frozen=True)
class ConditionalLinearGaussianCPD(CPD):
    """``P(X_{t+1} | X_t, S_{t+1} = m) = N(A X_t + B u_m, Q_m)``.

    A linear Gaussian with a discrete parent. With the defaults of
    :meth:`dbnoil.expert.dbn.ExpertDBN.from_parameters` ``A = [[I, 0], [0, 0]]`` keeps the
    position and drops the velocity, ``B = [[dt I], [I]]`` and ``u_m = xidot_m``
    (the cluster's mean velocity), so the cluster moves the position by
    ``dt * xidot_m`` and sets the velocity to ``xidot_m``.

    Attributes
    ----------
    A:
        ``(D, D)`` dynamics.
    B:
        ``(D, k)`` input matrix.
    inputs:
        ``(M, k)`` the input ``u_m`` of each cluster.
    noise:
        ``(M, D, D)`` the process noise ``Q_m`` of each cluster.
    """

    A: np.ndarray
    B: np.ndarray
    inputs: np.ndarray
    noise: np.ndarray
    variable: ClassVar[Node] = ("X", 1)
    parents: ClassVar[tuple[Node, ...]] = (("X", 0), ("S", 1))
    kind: ClassVar[str] = "conditional_linear_gaussian"

    def __post_init__(self) -> None:
        for name in ("A", "B", "inputs", "noise"):
            object.__setattr__(self, name, _frozen(getattr(self, name), f"the dynamics' {name}"))

    @property
    def offsets(self) -> np.ndarray:
        """``(M, D)`` ``B u_m`` for every cluster."""
        return self.inputs @ self.B.T

    def mean(self, x: np.ndarray, m: np.ndarray | int) -> np.ndarray:
        """``A x + B u_m`` broadcast over a batch."""
        return np.asarray(x, dtype=float) @ self.A.T + self.offsets[m]

    def check(self) -> list[str]:
        A, B, u, Q = self.A, self.B, self.inputs, self.noise
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            return [f"A must be square, got shape {A.shape}"]
        D = A.shape[0]
        out = []
        if B.ndim != 2 or B.shape[0] != D:
            out.append(f"B must be ({D}, k), got shape {B.shape}")
        elif u.ndim != 2 or u.shape[1] != B.shape[1]:
            out.append(f"inputs must be (M, {B.shape[1]}), got shape {u.shape}")
        if Q.ndim != 3 or Q.shape[1:] != (D, D):
            out.append(f"process noise must be (M, {D}, {D}), got shape {Q.shape}")
        elif u.ndim == 2 and Q.shape[0] != u.shape[0]:
            out.append(f"process noise has {Q.shape[0]} clusters but inputs have {u.shape[0]}")
        if out:
            return out
        for name, arr in (("A", A), ("B", B), ("inputs", u)):
            if not np.all(np.isfinite(arr)):
                out.append(f"{name} has non-finite entries")
        return out + _check_covariances("process noise", Q)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"A": self.A, "B": self.B, "inputs": self.inputs, "noise": self.noise}


@dataclass(frozen=True)
class LinearGaussianCPD(CPD):
    """``P(Z_t | X_t) = N(H X_t, R)``, the observation model of eq. (1).

    ``H`` is ``(d, D)`` (``[I_d 0]``), ``R`` ``(d, d)``.
    """

    H: np.ndarray
    R: np.ndarray
    variable: ClassVar[Node] = ("Z", 0)
    parents: ClassVar[tuple[Node, ...]] = (("X", 0),)
    kind: ClassVar[str] = "linear_gaussian"

    def __post_init__(self) -> None:
        object.__setattr__(self, "H", _frozen(self.H, "H"))
        object.__setattr__(self, "R", _frozen(self.R, "R"))

    def check(self) -> list[str]:
        H, R = self.H, self.R
        if H.ndim != 2:
            return [f"H must be a matrix, got shape {H.shape}"]
        if R.shape != (H.shape[0], H.shape[0]):
            return [f"R must be {(H.shape[0], H.shape[0])}, got shape {R.shape}"]
        out = [] if np.all(np.isfinite(H)) else ["H has non-finite entries"]
        return out + _check_covariances("R", R)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"H": self.H, "R": self.R}


# ------------------------------------------------------------------ the model from its CPDs
#: The level of each variable of the 2-slice template.
LEVELS = {"S": "discrete", "X": "generalized state", "Z": "observation"}


def cpd_table(cpds: Sequence[CPD]) -> dict[Node, CPD]:
    """Each node of the 2-slice template and its CPD, found from what the CPDs declare
    (pgmpy's way, ``cpd.variable == node``). The observation CPD of ``("Z", 0)`` is shared
    by ``("Z", 1)``, the node of every slice after the first."""
    table: dict[Node, CPD] = {cpd.variable: cpd for cpd in cpds}
    for (var, t), cpd in list(table.items()):
        if t == 0 and (var, 1) not in table:  # a 2-TBN repeats it in the next slice
            table[(var, 1)] = cpd
    return table


def template_graph(cpds: Sequence[CPD]) -> nx.DiGraph:
    """The 2-slice template as a networkx ``DiGraph`` drawn from the CPDs' ``variable``
    and ``parents``: each node carries its ``level`` and ``cpd``, each edge its ``link``
    (``"inter-slice"`` within a slice, ``"temporal"`` across, as in Fig. 1)."""
    table = cpd_table(cpds)
    g = nx.DiGraph()
    for node in sorted(table, key=lambda n: (n[1], "SXZ".index(n[0]))):
        g.add_node(node, level=LEVELS[node[0]], cpd=table[node])
    for node, cpd in table.items():
        shift = node[1] - cpd.variable[1]  # 1 for a CPD shared one slice later
        for var, t in cpd.parents:
            parent = (var, t + shift)
            g.add_edge(parent, node, link="temporal" if parent[1] != node[1] else "inter-slice")
    return g


def model_problems(
    initial: InitialCPD,
    transition: TransitionCPD,
    emission: ClusterGaussianCPD,
    dynamics: ConditionalLinearGaussianCPD,
    observation: LinearGaussianCPD,
    cluster_prior: np.ndarray,
) -> list[str]:
    """Everything wrong with the five CPDs of the expert and its cluster prior: each CPD's
    own problems, then (when there are none) their mutual consistency (empty: valid)."""
    problems: list[str] = []
    for cpd in (initial, transition, emission, dynamics, observation):
        problems += [f"{type(cpd).__name__}: {p}" for p in cpd.check()]
    if problems:
        return problems
    M = emission.n_states
    D = emission.means.shape[1]
    if initial.n_states != M:
        problems.append(f"P(S_0) has {initial.n_states} states, the vocabulary {M}")
    if transition.n_states != M:
        problems.append(f"the transition matrix has {transition.n_states} states, the vocabulary {M}")
    if dynamics.A.shape[0] != D:
        problems.append(f"the dynamics act on dimension {dynamics.A.shape[0]}, X~ has {D}")
    if dynamics.inputs.shape[0] != M:
        problems.append(
            f"the dynamics have {dynamics.inputs.shape[0]} cluster inputs, the vocabulary {M}"
        )
    if observation.H.shape[1] != D:
        problems.append(f"H reads dimension {observation.H.shape[1]}, X~ has {D}")
    if D != 2 * observation.H.shape[0]:
        problems.append(f"X~ (dimension {D}) must be twice Z's ({observation.H.shape[0]})")
    prior = cluster_prior
    if (
        prior.shape != (M,)
        or not np.all(np.isfinite(prior))
        or (prior < 0).any()
        or abs(prior.sum() - 1) > 1e-6
    ):
        problems.append("the cluster prior must be a distribution over the M clusters")
    return problems


def check_model_cpds(*cpds: CPD, cluster_prior: np.ndarray) -> None:
    """:func:`model_problems` as a :class:`~dbnoil.errors.ModelError` naming every problem."""
    problems = model_problems(*cpds, cluster_prior)  # type: ignore[arg-type]
    if problems:
        raise ModelError("invalid expert model:\n  - " + "\n  - ".join(problems))
