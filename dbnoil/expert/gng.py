"""Growing Neural Gas with utility (GNG-U): the vocabulary's clustering step.

GNG (Fritzke 1995, "A growing neural gas network learns topologies") grows a graph
of reference vectors by competitive Hebbian learning, inserting a node every
``lambda`` signals where the accumulated error is largest. GNG-U (Fritzke 1997,
"A self-organizing network that can follow non-stationary distributions") adds a
*utility* per node, the error the network would gain if that node were gone, and
removes the least useful node when ``E_max / U_min > k``. Plain GNG leaves nodes
behind in regions the input distribution has left; GNG-U moves or removes them.

Three implementations of one algorithm live here:

* :class:`GNGU` / :class:`GNGResult`: the public front (validation, seeding, the
  output graph in the original feature space);
* :func:`_gngu_loops`: the training loop as explicit scalar loops over
  preallocated arrays, compiled on first use with ``numba.njit(cache=True)``
  (numba is imported only then, never by ``import dbnoil.expert.gng``);
* :func:`_gngu_reference`: a readable numpy version with the same inputs, the
  same order of operations and the same tie-breaking, which the tests compare
  with the compiled kernel and the benchmark times as the plain loop.

Both take the random stream (initial nodes and the order of presentation) as
arrays drawn by numpy in Python, so a seed gives the same bits on every run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil._core.validation import readonly
from dbnoil._kernels.params import GNGParams
from dbnoil.config import GNGUConfig
from dbnoil.errors import ConfigError, DataFormatError

if TYPE_CHECKING:  # pragma: no cover
    import networkx

__all__ = ["GNGU", "GNGResult", "GNGState", "used_node_labels"]


# ---------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------


class GNGState(NamedTuple):
    """A GNG-U network as arrays, from which training can go on (:meth:`GNGU.resume`).

    Attributes
    ----------
    nodes:
        ``(K, D)`` the reference vectors, in the original feature space.
    ages:
        ``(K, K)`` int64, symmetric: the age of the edge ``i``-``j``, ``-1`` for none.
    errors, utilities:
        ``(K,)`` the accumulated errors ``E_i`` and utilities ``U_i``.
    n_signals:
        Signals presented so far (the phase of the insertion interval).
    """

    nodes: np.ndarray
    ages: np.ndarray
    errors: np.ndarray
    utilities: np.ndarray
    n_signals: int


@dataclass(frozen=True, eq=False)
class GNGResult:
    """A trained GNG-U network.

    ``K`` is the number of nodes at the end of training, ``D`` the number of
    features, ``N`` the number of training inputs. Arrays are read-only.

    Attributes
    ----------
    nodes:
        ``(K, D)`` float64: the reference vectors ``w_i``, in the original
        (unweighted) feature space.
    edges:
        :class:`networkx.Graph` on the nodes ``0 .. K-1`` (every node present, even
        one without edges); each edge has the integer attribute ``"age"``.
    labels:
        ``(N,)`` int64: index of each training input's nearest node under the
        weighted distance, computed after training (ties: the lowest index).
    errors:
        ``(K,)`` float64: accumulated (and decayed) squared weighted error ``E_i``.
    utilities:
        ``(K,)`` float64: accumulated (and decayed) utility ``U_i``.
    weights:
        ``(D,)`` float64: the feature weights; distances are Euclidean on
        ``X * weights``.
    n_signals:
        Number of input signals presented (``N * passes``).
    n_inserted:
        Number of nodes inserted (the two initial nodes not counted).
    n_removed_utility:
        Number of nodes removed by the utility criterion (the node ``argmin U``
        only; its neighbours left without edges are counted in
        ``n_removed_isolated``).
    n_removed_isolated:
        Number of nodes removed because they had lost their last edge (by edge
        ageing or by a utility removal). Always
        ``K == 2 + n_inserted - n_removed_utility - n_removed_isolated`` after
        :meth:`GNGU.fit` (``K_start`` instead of 2 after :meth:`GNGU.resume`).
    origin:
        ``(K,)`` int64 after :meth:`GNGU.resume`: each node's index in the network it
        went on from, ``-1`` for a node inserted by this run; ``None`` after a fit.

    Examples
    --------
    >>> import numpy as np
    >>> X = np.r_[np.zeros((50, 2)), np.ones((50, 2)) * 4]
    >>> res = GNGU(max_nodes=4, insertion_interval=20, passes=3, seed=0).fit(X)
    >>> res.n_nodes <= 4, res.labels.shape, sorted(res.edges.nodes) == list(range(res.n_nodes))
    (True, (100,), True)
    """

    nodes: np.ndarray
    edges: networkx.Graph
    labels: np.ndarray
    errors: np.ndarray
    utilities: np.ndarray
    weights: np.ndarray
    n_signals: int
    n_inserted: int
    n_removed_utility: int
    n_removed_isolated: int = 0
    origin: np.ndarray | None = None
    total_signals: int | None = None

    @property
    def n_nodes(self) -> int:
        """``K``, the number of nodes."""
        return int(self.nodes.shape[0])

    def state(self) -> GNGState:
        """The network as a :class:`GNGState` (to go on training with :meth:`GNGU.resume`);
        ``n_signals`` counts every signal since the first fit."""
        K = self.n_nodes
        ages = np.full((K, K), -1, dtype=np.int64)
        for a, b, data in self.edges.edges(data=True):
            ages[a, b] = ages[b, a] = int(data["age"])
        total = self.n_signals if self.total_signals is None else self.total_signals
        return GNGState(
            np.array(self.nodes), ages, np.array(self.errors), np.array(self.utilities), total
        )

    def predict(self, X: Any) -> np.ndarray:
        """Nearest node of each row of ``X`` under the weighted distance.

        Parameters
        ----------
        X:
            ``(n, D)`` finite values in the original feature space.

        Returns
        -------
        numpy.ndarray
            ``(n,)`` int64 node indices in ``0 .. K-1`` (ties: the lowest index).
        """
        X = _as_data(X, min_rows=0, n_features=self.nodes.shape[1])
        return _nearest(X, self.nodes, self.weights)


# ---------------------------------------------------------------------------
# The front
# ---------------------------------------------------------------------------


class GNGU:
    """Growing Neural Gas with utility (Fritzke 1997).

    Fritzke's names of the parameters are given in brackets.

    Parameters
    ----------
    max_nodes:
        Largest number of nodes; insertion stops there. >= 2.
    eps_b:
        [``eps_b``] learning rate of the winner ``s1``, in [0, 1].
    eps_n:
        [``eps_n``] learning rate of the winner's topological neighbours, in [0, 1].
    insertion_interval:
        [``lambda``] a node is inserted after every ``lambda``-th signal (counted
        over all passes) while there are fewer than ``max_nodes`` nodes.
    alpha:
        [``alpha``] the errors of the two nodes ``q`` and ``f`` between which a node
        is inserted are multiplied by ``alpha``.
    decay:
        [``beta`` in the 1997 paper, ``d`` in the 1995 one] every error and utility
        is multiplied by ``1 - decay`` after every signal.
    age_max:
        [``a_max``] edges older than this are removed.
    utility_k:
        [``k``] the node ``i = argmin U`` is removed when ``E_max / U_i > k``.
        ``None`` turns the criterion off: plain GNG.
    passes:
        Number of passes over the training data.
    weights:
        ``(D,)`` non-negative feature weights, not all zero, or ``None`` (all ones).
        Distances are squared Euclidean distances of ``X * weights``, e.g. to
        balance positions against velocities; a zero weight makes the clustering
        ignore that feature (its node coordinates still follow the inputs).
        Nodes are stored and returned in the original space.
    shuffle:
        ``True``: each pass presents the inputs in a fresh random order.
        ``False``: in the given order, ``passes`` times (how a non-stationary
        stream is fed).
    seed:
        Seed or generator for the initial nodes and the shuffles (see
        :func:`dbnoil._core.seeding.as_generator`). An int seed gives the same result on
        every :meth:`fit`; a generator continues its stream.

    Notes
    -----
    Distances are squared weighted Euclidean distances
    ``d(x, w) = sum_j ((x_j - w_j) * weights_j) ** 2``. Training starts with two
    nodes at two distinct training inputs (distinct under the weights, where the
    data have two such) and no edge. For every signal ``xi``, in this order:

    1. ``s1``, ``s2``: the nearest and second-nearest node (ties: lowest slot),
       at distances ``d1 <= d2``.
    2. Every edge of ``s1`` ages by 1.
    3. ``E_s1 += d1``; ``U_s1 += d2 - d1``.
    4. ``w_s1 += eps_b (xi - w_s1)``; ``w_n += eps_n (xi - w_n)`` for every
       neighbour ``n`` of ``s1`` (``s2`` only if already connected).
    5. The edge ``s1-s2`` gets age 0 (created if absent).
    6. Edges older than ``age_max`` are removed (only ``s1``'s can be), then the
       nodes left without edges (``s1`` and ``s2`` keep theirs, so at least two
       nodes remain).
    7. If the signal count is a multiple of ``lambda`` and there are fewer than
       ``max_nodes`` nodes: ``q = argmax E``, ``f`` = the neighbour of ``q`` with
       the largest ``E``; a node ``r`` at ``(w_q + w_f) / 2`` replaces the edge
       ``q-f`` by ``q-r`` and ``r-f`` (age 0); ``E_q *= alpha``, ``E_f *= alpha``,
       ``E_r = E_q`` (the reduced value), ``U_r = (U_q + U_f) / 2`` (the
       utilities of ``q`` and ``f`` are not reduced).
    8. If ``utility_k`` is set and there are more than two nodes:
       ``i = argmin U``; if ``E_max > k * U_i`` (that is ``E_max / U_i > k``
       for ``U_i > 0``; a node with ``U_i = 0`` goes as soon as some error is
       positive, and nothing goes while all errors are 0), ``i`` and its edges
       are removed, and with them the neighbours left without edges, unless
       that would leave fewer than two nodes (then nothing is removed).
    9. ``E *= 1 - decay``; ``U *= 1 - decay`` for every node.

    Ties in every argmin/argmax go to the lowest slot; a removed node's slot is
    reused by the next insertion (lowest free slot first). Output nodes are the
    live slots in increasing slot order, renumbered ``0 .. K-1``.
    The random stream, drawn from the seeded generator in this order: the first
    initial input, the second, then one permutation per pass (if ``shuffle``).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X = np.concatenate([rng.normal(c, 0.3, size=(200, 2)) for c in (0.0, 5.0, 10.0)])
    >>> result = GNGU(max_nodes=6, insertion_interval=50, passes=5, seed=1).fit(X)
    >>> result.nodes.shape, result.labels.shape
    ((6, 2), (600,))
    >>> bool((result.predict(X) == result.labels).all())
    True
    """

    def __init__(
        self,
        *,
        max_nodes: int = 40,
        eps_b: float = 0.05,
        eps_n: float = 0.006,
        insertion_interval: int = 200,
        alpha: float = 0.5,
        decay: float = 0.0005,
        age_max: int = 100,
        utility_k: float | None = 20.0,
        passes: int = 20,
        weights: Any = None,
        shuffle: bool = True,
        seed: SeedLike = None,
    ) -> None:
        # GNGUConfig validates every algorithm parameter (ConfigError).
        self.config = GNGUConfig(
            max_nodes=max_nodes,
            eps_b=eps_b,
            eps_n=eps_n,
            insertion_interval=insertion_interval,
            alpha=alpha,
            decay=decay,
            age_max=age_max,
            utility_k=utility_k,
            passes=passes,
        )
        if not isinstance(shuffle, (bool, np.bool_)):
            raise ConfigError(f"gng.shuffle must be a bool, got {shuffle!r}")
        if not isinstance(seed, np.random.Generator):
            as_generator(seed)  # validates now (ConfigError); fit() draws from a fresh one
        self.weights = None if weights is None else _as_weights(weights)
        self.shuffle = bool(shuffle)
        self.seed = seed

    @classmethod
    def from_config(cls, cfg: GNGUConfig, *, weights: Any = None, seed: SeedLike = None) -> GNGU:
        """Build from a :class:`~dbnoil.config.GNGUConfig` (``shuffle=True``)."""
        if not isinstance(cfg, GNGUConfig):
            raise ConfigError(f"expected a GNGUConfig, got {type(cfg).__name__}")
        return cls(
            max_nodes=cfg.max_nodes,
            eps_b=cfg.eps_b,
            eps_n=cfg.eps_n,
            insertion_interval=cfg.insertion_interval,
            alpha=cfg.alpha,
            decay=cfg.decay,
            age_max=cfg.age_max,
            utility_k=cfg.utility_k,
            passes=cfg.passes,
            weights=weights,
            seed=seed,
        )

    def __repr__(self) -> str:
        c = self.config
        return (
            f"GNGU(max_nodes={c.max_nodes}, eps_b={c.eps_b}, eps_n={c.eps_n}, "
            f"insertion_interval={c.insertion_interval}, alpha={c.alpha}, decay={c.decay}, "
            f"age_max={c.age_max}, utility_k={c.utility_k}, passes={c.passes}, "
            f"shuffle={self.shuffle})"
        )

    def fit(self, X: Any, *, method: Literal["fast", "reference"] = "fast") -> GNGResult:
        """Train on ``X`` and return the network.

        Parameters
        ----------
        X:
            ``(N, D)`` finite training inputs, ``N >= 2``, ``D >= 1``.
        method:
            ``"fast"``: the compiled loop (:mod:`dbnoil._kernels.gng`); ``"reference"``:
            the readable numpy loop, the same bits, about 70 times slower.

        Returns
        -------
        GNGResult
            Nodes, graph and the training inputs' labels.

        Raises
        ------
        DataFormatError
            ``X`` is not a finite 2-D numeric array with at least two rows.
        ConfigError
            ``weights`` does not have one entry per column of ``X``, or ``method`` is
            unknown.
        """
        if method == "fast":
            return self._fit_with(X, _compiled_kernel())
        if method == "reference":
            return self._fit_with(X, _gngu_reference)
        raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")

    def resume(
        self, state: GNGState, X: Any, *, method: Literal["fast", "reference"] = "fast"
    ) -> GNGResult:
        """Go on training the network ``state`` on new inputs ``X`` (online GNG-U).

        The same signals as :meth:`fit` (steps 1-9 of the class docstring), ``passes``
        times over ``X`` (shuffled per pass with ``shuffle``), from ``state``'s nodes,
        edges, errors and utilities, the signal count going on from
        ``state.n_signals``: nodes follow the new inputs, new nodes are inserted every
        ``insertion_interval`` signals while there are fewer than ``max_nodes``, and
        the utility criterion removes the nodes the new inputs no longer use.

        Parameters
        ----------
        state:
            The network to go on from (:meth:`GNGResult.state`), at most ``max_nodes``
            nodes, in ``X``'s feature space.
        X:
            ``(N, D)`` finite new inputs, ``N >= 1``.
        method:
            ``"fast"`` (compiled) or ``"reference"`` (numpy), the same bits.

        Returns
        -------
        GNGResult
            The network, ``labels`` those of ``X``, ``origin`` each node's index in
            ``state`` (``-1``: inserted).

        Raises
        ------
        DataFormatError
            Bad ``X``.
        ConfigError
            A ``state`` of another dimension or with more than ``max_nodes`` nodes.

        Examples
        --------
        >>> import numpy as np
        >>> rng = np.random.default_rng(0)
        >>> X = np.concatenate([rng.normal(c, 0.3, size=(200, 2)) for c in (0.0, 5.0)])
        >>> net = GNGU(max_nodes=6, insertion_interval=50, passes=3, seed=1)
        >>> first = net.fit(X)
        >>> later = net.resume(first.state(), rng.normal(10.0, 0.3, size=(400, 2)))
        >>> bool((later.nodes[:, 0] > 8).any()), int((later.origin >= 0).sum()) <= first.n_nodes
        (True, True)
        """
        X = _as_data(X, min_rows=1)
        state2, labels, origin, counts = self._resume(state, X, method)
        graph = _graph(state2.ages)
        return GNGResult(
            nodes=readonly(state2.nodes),
            edges=graph,
            labels=readonly(labels),
            errors=readonly(state2.errors),
            utilities=readonly(state2.utilities),
            weights=readonly(np.array(self._weights_for(X.shape[1]))),
            n_signals=int(X.shape[0] * self.config.passes),
            n_inserted=int(counts[0]),
            n_removed_utility=int(counts[1]),
            n_removed_isolated=int(counts[2]),
            origin=readonly(origin),
            total_signals=int(state2.n_signals),
        )

    def _weights_for(self, D: int) -> np.ndarray:
        w = np.ones(D) if self.weights is None else self.weights
        if w.shape[0] != D:
            raise ConfigError(
                f"gng weights have {w.shape[0]} entries but the data have {D} features"
            )
        return w

    def _resume(
        self, state: GNGState, X: np.ndarray, method: str = "fast", seed: SeedLike = None
    ) -> tuple[GNGState, np.ndarray, np.ndarray, tuple[int, int, int]]:
        """:meth:`resume` as arrays: the network after training, the labels of ``X``, each
        node's origin and the counts inserted / removed by utility / removed isolated
        (``seed``, when given, instead of the network's own)."""
        if method == "fast":
            from dbnoil._kernels import gng as _gng_kernel

            kernel: Callable[..., tuple] = _gng_kernel.gngu_resume
        elif method == "reference":
            kernel = _gngu_reference_resume
        else:
            raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")
        N, D = X.shape
        nodes = np.asarray(state.nodes, dtype=np.float64)
        c = self.config
        if nodes.ndim != 2 or nodes.shape[1] != D or nodes.shape[0] < 2:
            raise ConfigError(
                f"the network's nodes are {nodes.shape}, the data have {D} features (need "
                ">= 2 nodes)"
            )
        K = nodes.shape[0]
        if K > c.max_nodes:
            raise ConfigError(f"the network has {K} nodes, more than max_nodes = {c.max_nodes}")
        w = self._weights_for(D)
        M = c.max_nodes
        slots = np.zeros((M, D))
        slots[:K] = nodes
        active = np.zeros(M, dtype=np.bool_)
        active[:K] = True
        ages = np.full((M, M), -1, dtype=np.int64)
        ages[:K, :K] = np.asarray(state.ages, dtype=np.int64)
        E = np.zeros(M)
        E[:K] = state.errors
        U = np.zeros(M)
        U[:K] = state.utilities
        rng = as_generator(self.seed if seed is None else seed)
        if self.shuffle:
            order = np.empty((c.passes, N), dtype=np.int64)
            for p in range(c.passes):
                order[p] = rng.permutation(N)
        else:
            order = np.arange(N, dtype=np.int64)[None, :]
        X_, w_, order_, _, _, passes, params = _kernel_args(X, w, order, 0, 0, c.passes, c)
        out, act, ag, E2, U2, birth, t, n_ins, n_util, n_iso = kernel(
            X_, w_, order_, passes, params, slots, active, ages, E, U, int(state.n_signals)
        )
        live = np.flatnonzero(act)
        origin = np.where((birth[live] == 0) & (live < K), live, -1).astype(np.int64)
        new_nodes = np.ascontiguousarray(out[live], dtype=np.float64)
        net = GNGState(
            new_nodes,
            np.ascontiguousarray(ag[np.ix_(live, live)]),
            np.array(E2[live], dtype=np.float64),
            np.array(U2[live], dtype=np.float64),
            int(t),
        )
        labels = _nearest(X, new_nodes, np.array(w, dtype=np.float64))
        return net, labels, origin, (int(n_ins), int(n_util), int(n_iso))

    def _fit_with(self, X: Any, kernel: Callable[..., tuple]) -> GNGResult:
        """:meth:`fit` with a given training loop (the tests pass :func:`_gngu_reference`)."""
        X = _as_data(X, min_rows=2)
        N, D = X.shape
        w = self._weights_for(D)
        big = 2.0 * float(np.max(np.abs(X * w)))  # bounds every weighted difference
        if not big <= math.sqrt(np.finfo(np.float64).max / D):
            raise DataFormatError(
                "values too large: squared weighted distances overflow float64", field="X"
            )
        rng = as_generator(self.seed)
        i0, i1 = _initial_pair(X, w, rng)
        c = self.config
        if self.shuffle:
            order = np.empty((c.passes, N), dtype=np.int64)
            for p in range(c.passes):
                order[p] = rng.permutation(N)
        else:
            order = np.arange(N, dtype=np.int64)[None, :]
        args = _kernel_args(X, w, order, i0, i1, c.passes, c)
        raw = kernel(*args)
        return _make_result(X, w, raw, n_signals=N * c.passes)


# ---------------------------------------------------------------------------
# Validation and helpers
# ---------------------------------------------------------------------------


def _as_data(X: Any, *, min_rows: int, n_features: int | None = None) -> np.ndarray:
    if isinstance(X, np.ndarray) and X.dtype == object:
        raise DataFormatError("expected a numeric array, got dtype object", field="X")
    try:
        arr = np.asarray(X)
    except (TypeError, ValueError) as exc:
        raise DataFormatError(f"cannot read the data as an array: {exc}", field="X") from None
    if arr.dtype.kind not in "biuf":
        raise DataFormatError(f"expected real numbers, got dtype {arr.dtype}", field="X")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if arr.ndim != 2:
        raise DataFormatError(f"expected a 2-D array (N, D), got shape {arr.shape}", field="X")
    if arr.shape[0] < min_rows:
        raise DataFormatError(f"need at least {min_rows} samples, got {arr.shape[0]}", field="X")
    if arr.shape[1] < 1:
        raise DataFormatError("need at least one feature, got 0 columns", field="X")
    if n_features is not None and arr.shape[1] != n_features:
        raise DataFormatError(f"expected {n_features} features, got {arr.shape[1]}", field="X")
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        row = int(np.flatnonzero(~finite)[0])
        raise DataFormatError("non-finite value (NaN or inf)", row=row, field="X")
    return arr


def _as_weights(weights: Any) -> np.ndarray:
    try:
        w = np.asarray(weights)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"gng weights must be an array of numbers: {exc}") from None
    if w.dtype.kind not in "biuf":
        raise ConfigError(f"gng weights must be real numbers, got dtype {w.dtype}")
    w = np.array(w, dtype=np.float64)
    if w.ndim != 1 or w.shape[0] < 1:
        raise ConfigError(f"gng weights must be a 1-D array (D,), got shape {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ConfigError(f"gng weights must be finite and >= 0, got {w.tolist()}")
    if not (w > 0).any():
        raise ConfigError("gng weights must not all be zero")
    w.flags.writeable = False
    return w


def _initial_pair(X: np.ndarray, w: np.ndarray, rng: np.random.Generator) -> tuple[int, int]:
    """Two distinct training inputs: uniform first, uniform among those differing from it."""
    N = X.shape[0]
    i0 = int(rng.integers(N))
    differs = np.flatnonzero(((X - X[i0]) * w != 0).any(axis=1))
    if differs.size:
        i1 = int(differs[rng.integers(differs.size)])
    else:  # all inputs coincide under the weights: any other row
        i1 = int((i0 + 1 + rng.integers(N - 1)) % N)
    return i0, i1


def _kernel_args(
    X: np.ndarray,
    w: np.ndarray,
    order: np.ndarray,
    i0: int,
    i1: int,
    passes: int,
    c: GNGUConfig,
) -> tuple:
    """The arguments of the kernel / :func:`_gngu_reference`: the data, the start and
    the parameters as a :class:`~dbnoil._kernels.params.GNGParams`."""
    # writable C-contiguous arrays: one compiled signature (numba types read-only arrays apart)
    X = np.ascontiguousarray(X, dtype=np.float64)
    order = np.ascontiguousarray(order, dtype=np.int64)
    return (
        X if X.flags.writeable else X.copy(),
        np.array(w, dtype=np.float64),
        order if order.flags.writeable else order.copy(),
        int(i0),
        int(i1),
        int(passes),
        GNGParams(
            max_nodes=int(c.max_nodes),
            eps_b=float(c.eps_b),
            eps_n=float(c.eps_n),
            lam=int(c.insertion_interval),
            alpha=float(c.alpha),
            decay=float(c.decay),
            age_max=int(c.age_max),
            use_utility=c.utility_k is not None,
            k=float(c.utility_k) if c.utility_k is not None else 0.0,
        ),
    )


def _nearest(X: np.ndarray, nodes: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Index of the nearest node per row (ties: lowest index), compiled."""
    if X.shape[0] == 0:
        return np.empty(0, dtype=np.int64)
    return _compiled_nearest()(
        np.ascontiguousarray(X, dtype=np.float64),
        np.array(nodes, dtype=np.float64),
        np.array(w, dtype=np.float64),
    )


def _nearest_reference(X: np.ndarray, nodes: np.ndarray, w: np.ndarray) -> np.ndarray:
    """:func:`_nearest` in numpy, with the kernel's arithmetic column by column."""
    n, D = X.shape
    K = nodes.shape[0]
    out = np.empty(n, dtype=np.int64)
    chunk = max(1, 2**20 // max(K, 1))
    for start in range(0, n, chunk):
        Xc = X[start : start + chunk]
        dist = np.zeros((Xc.shape[0], K))
        for j in range(D):
            diff = (Xc[:, j : j + 1] - nodes[None, :, j]) * w[j]
            dist += diff * diff
        out[start : start + chunk] = np.argmin(dist, axis=1)
    return out



def _graph(ages: np.ndarray) -> networkx.Graph:
    """The network's topology: nodes ``0 .. K-1``, an edge (with its ``age``) where
    ``ages >= 0``."""
    import networkx as nx

    K = ages.shape[0]
    graph = nx.Graph()
    graph.add_nodes_from(range(K))
    for a, b in zip(*np.nonzero(np.triu(ages >= 0, k=1)), strict=True):
        graph.add_edge(int(a), int(b), age=int(ages[a, b]))
    return graph


def _make_result(X: np.ndarray, w: np.ndarray, raw: tuple, *, n_signals: int) -> GNGResult:
    nodes, active, ages, E, U, n_ins, n_util, n_iso = raw
    slots = np.flatnonzero(active)
    out_nodes = np.ascontiguousarray(nodes[slots], dtype=np.float64)
    graph = _graph(ages[np.ix_(slots, slots)])
    w = np.array(w, dtype=np.float64)
    return GNGResult(
        nodes=readonly(out_nodes),
        edges=graph,
        labels=readonly(_nearest(X, out_nodes, w)),
        errors=readonly(np.array(E[slots], dtype=np.float64)),
        utilities=readonly(np.array(U[slots], dtype=np.float64)),
        weights=readonly(w),
        n_signals=int(n_signals),
        n_inserted=int(n_ins),
        n_removed_utility=int(n_util),
        n_removed_isolated=int(n_iso),
    )


def _compiled_kernel() -> Callable[..., tuple]:
    """:func:`dbnoil._kernels.gng.gngu_loops` (compiled at its import, cached on disk)."""
    from dbnoil._kernels import gng as _gng_kernel

    return _gng_kernel.gngu_loops


def _compiled_nearest() -> Callable[..., np.ndarray]:
    """:func:`dbnoil._kernels.gng.nearest_loops` (compiled at its import, cached on disk)."""
    from dbnoil._kernels import gng as _gng_kernel

    return _gng_kernel.nearest_loops


# ---------------------------------------------------------------------------
# The reference: the same algorithm, readable numpy, one signal at a time
# ---------------------------------------------------------------------------


def _gngu_reference(
    X: np.ndarray,
    w: np.ndarray,
    order: np.ndarray,
    i0: int,
    i1: int,
    passes: int,
    params: GNGParams,
) -> tuple:
    """Plain-numpy GNG-U with the kernel's inputs, outputs and order of operations.

    Each floating-point operation is the kernel's, in the kernel's order, so the two
    agree bit for bit; the tests check it, and the benchmark times this loop.
    """
    M = params.max_nodes
    D = X.shape[1]
    nodes = np.zeros((M, D))
    active = np.zeros(M, dtype=bool)
    ages = np.full((M, M), -1, dtype=np.int64)  # -1: no edge
    E = np.zeros(M)
    U = np.zeros(M)
    nodes[0], nodes[1] = X[i0], X[i1]
    active[:2] = True
    birth = np.zeros(M, dtype=np.int64)
    _, n_ins, n_util, n_iso = _gngu_reference_train(
        X, w, order, passes, params, nodes, active, ages, E, U, birth, 0
    )
    return nodes, active, ages, E, U, n_ins, n_util, n_iso


def _gngu_reference_resume(
    X: np.ndarray,
    w: np.ndarray,
    order: np.ndarray,
    passes: int,
    params: GNGParams,
    nodes: np.ndarray,
    active: np.ndarray,
    ages: np.ndarray,
    E: np.ndarray,
    U: np.ndarray,
    t0: int,
) -> tuple:
    """:func:`dbnoil._kernels.gng.gngu_resume` in numpy (the same bits)."""
    nodes, active, ages, E, U = (np.array(a) for a in (nodes, active, ages, E, U))
    birth = np.zeros(active.shape[0], dtype=np.int64)
    t, n_ins, n_util, n_iso = _gngu_reference_train(
        X, w, order, passes, params, nodes, active, ages, E, U, birth, t0
    )
    return nodes, active, ages, E, U, birth, t, n_ins, n_util, n_iso


def _gngu_reference_train(
    X: np.ndarray,
    w: np.ndarray,
    order: np.ndarray,
    passes: int,
    params: GNGParams,
    nodes: np.ndarray,
    active: np.ndarray,
    ages: np.ndarray,
    E: np.ndarray,
    U: np.ndarray,
    birth: np.ndarray,
    t0: int,
) -> tuple[int, int, int, int]:
    """The signals of :func:`dbnoil._kernels.gng.gngu_train` on a network updated in place."""
    max_nodes, eps_b, eps_n, lam = params.max_nodes, params.eps_b, params.eps_n, params.lam
    alpha, decay, age_max = params.alpha, params.decay, params.age_max
    use_utility, k = params.use_utility, params.k
    D = X.shape[1]
    M = max_nodes
    n_inserted = n_removed_utility = n_removed_isolated = 0

    def drop_edges_of(i: int) -> list[int]:
        """Remove i's edges; return the former neighbours left without any edge."""
        nbrs = np.flatnonzero(ages[i] >= 0)
        ages[i, nbrs] = -1
        ages[nbrs, i] = -1
        return [int(n) for n in nbrs if not (ages[n] >= 0).any()]

    def remove(i: int) -> None:
        active[i] = False
        E[i] = U[i] = 0.0

    t = t0
    for p in range(passes):
        for xi in order[p % order.shape[0]]:
            x = X[xi]
            t += 1
            # 1. nearest s1 and second-nearest s2 (squared weighted distance)
            sq = ((x - nodes) * w) ** 2
            dist = np.zeros(M)
            for j in range(D):  # summed column by column, as the kernel does
                dist += sq[:, j]
            dist[~active] = np.inf
            s1 = int(np.argmin(dist))
            d1 = dist[s1]
            dist[s1] = np.inf
            s2 = int(np.argmin(dist))
            d2 = dist[s2]
            # 2. age the winner's edges
            nbrs = ages[s1] >= 0
            ages[s1, nbrs] += 1
            ages[nbrs, s1] += 1
            # 3. error and utility
            E[s1] += d1
            U[s1] += d2 - d1
            # 4. move the winner and its topological neighbours
            nodes[s1] += eps_b * (x - nodes[s1])
            nodes[nbrs] += eps_n * (x - nodes[nbrs])
            # 5. connect s1 and s2 with a fresh edge
            ages[s1, s2] = ages[s2, s1] = 0
            # 6. drop edges older than age_max, then nodes without edges
            for n in np.flatnonzero(ages[s1] > age_max):
                ages[s1, n] = ages[n, s1] = -1
                if not (ages[n] >= 0).any():
                    remove(int(n))
                    n_removed_isolated += 1
            # 7. every lambda signals, insert between the worst node and its worst neighbour
            if t % lam == 0 and active.sum() < M:
                q = int(np.argmax(np.where(active, E, -np.inf)))
                q_nbrs = ages[q] >= 0
                if q_nbrs.any():
                    f = int(np.argmax(np.where(q_nbrs, E, -np.inf)))
                    r = int(np.flatnonzero(~active)[0])
                    nodes[r] = 0.5 * (nodes[q] + nodes[f])
                    ages[q, f] = ages[f, q] = -1
                    ages[q, r] = ages[r, q] = 0
                    ages[r, f] = ages[f, r] = 0
                    E[q] *= alpha
                    E[f] *= alpha
                    E[r] = E[q]
                    U[r] = 0.5 * (U[q] + U[f])
                    active[r] = True
                    birth[r] = t
                    n_inserted += 1
            # 8. utility criterion: remove the least useful node if E_max / U_i > k
            if use_utility and active.sum() > 2:
                i = int(np.argmin(np.where(active, U, np.inf)))
                if E[active].max() > k * U[i]:
                    nbr_ids = np.flatnonzero(ages[i] >= 0)
                    lonely = sum(int((ages[n] >= 0).sum() == 1) for n in nbr_ids)
                    if active.sum() - 1 - lonely >= 2:
                        for n in drop_edges_of(i):
                            remove(n)
                            n_removed_isolated += 1
                        remove(i)
                        n_removed_utility += 1
            # 9. decay every error and utility
            E *= 1.0 - decay
            U *= 1.0 - decay
    return t, n_inserted, n_removed_utility, n_removed_isolated


def used_node_labels(labels: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Drop the nodes that won no input and renumber the rest in order.

    Returns the new labels ``(N,)`` and ``remap`` ``(n_nodes,)``: the new index of
    each node, -1 for a dropped one.

    >>> used_node_labels(np.array([3, 1, 3]), 4)[0].tolist()
    [1, 0, 1]
    """
    used = np.unique(labels)
    remap = -np.ones(int(n_nodes), dtype=np.int64)
    remap[used] = np.arange(used.size)
    return remap[labels], remap
