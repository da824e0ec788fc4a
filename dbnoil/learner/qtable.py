"""The learner's incremental probabilistic Q-table (eq. (9)), its update (eq. (11)) and its index.

The table has one *column* per recorded state ``s+_m`` (a position) and one row
per action; with the probabilistic update each column is a distribution over
the 8 actions, ``sum_n P(a_n | s+_m) = 1`` (eq. (9)). It grows: a position farther
than ``rho`` from every recorded state becomes a new column (initialised
uniform); otherwise it maps to the nearest recorded state.

Finding "the nearest recorded state within rho" must not cost a scan of every
column: states are bucketed in a uniform grid of cubic cells over the arena (a box:
its own number of cells along each axis, :func:`grid_shape`) whose cell is ``rho``
or, when that would give more than :data:`MAX_GRID_TOTAL` cells in all, the
smallest cell that keeps their product within it (``2 * half_size /
max_grid_cells(d)`` for a cube). A cell of at least ``rho`` means any state within
``rho`` of a point lies in the 3x3 cells around it, so the lookup stays exact, and a
lookup costs the same with 100 or 10,000 states (``benchmarks/bench_learner.py``
measures it). The floor on the cell bounds the index at ``(MAX_GRID_CELLS + 1)^2``
cells (33 MB) however small ``rho`` is; below that floor the 3x3 block merely holds
more states. Arrays are stored row-major as
``values[m, n] = P(a_n | s+_m)``, the transpose of the paper's layout.

The update of a column after the learner took action ``a`` in state ``s+`` and
received the reward ``1 - R_hat`` is eq. (11), :func:`probabilistic_update`; the
value-based baselines use :func:`q_learning_update` instead. Both are the readable
reference of what the compiled episode loop does (:mod:`dbnoil.learner.episode`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import numpy as np

from dbnoil._core.validation import finite_number
from dbnoil._kernels.params import TableArrays
from dbnoil.errors import ConfigError, ModelFormatError
from dbnoil.world.actions import ACTION_NAMES, DIRECTIONS, N_ACTIONS

__all__ = [
    "ACTION_NAMES",
    "DIRECTIONS",
    "MAX_GRID_CELLS",
    "MAX_GRID_TOTAL",
    "N_ACTIONS",
    "QTable",
    "grid_shape",
    "max_grid_cells",
    "probabilistic_update",
    "q_learning_update",
]

#: The grid index has at most this many cells along each axis (plus one border cell).
MAX_GRID_CELLS = 2048

#: The grid index holds at most this many cells in any dimension ((2048 + 1)^2, 33 MB).
MAX_GRID_TOTAL = (MAX_GRID_CELLS + 1) ** 2


def max_grid_cells(dim: int) -> int:
    """Cells along each axis (plus one border cell) that keep ``(side + 1)^dim`` within
    :data:`MAX_GRID_TOTAL`: 2048 in the plane, 160 in 3-D."""
    side = round(MAX_GRID_TOTAL ** (1.0 / dim))
    while side**dim > MAX_GRID_TOTAL:
        side -= 1
    while (side + 1) ** dim <= MAX_GRID_TOTAL:
        side += 1
    return side - 1


def _counts_at(spans: list[Fraction], axis: int, k: int) -> list[int]:
    """Cells along each axis at the breakpoint ``cell = spans[axis] / k``, in exact
    arithmetic (floats are rationals): ``ceil(spans[i] k / spans[axis])``."""
    ref = spans[axis]
    return [max(math.ceil(s * k / ref), 1) for s in spans]


def _fits(counts: list[int]) -> bool:
    return math.prod(c + 1 for c in counts) <= MAX_GRID_TOTAL


@lru_cache(maxsize=256)
def _smallest_cell(spans: tuple[float, ...]) -> tuple[float, tuple[int, ...]]:
    """The smallest cell whose grid over ``spans`` (plus a border cell per axis) has at
    most :data:`MAX_GRID_TOTAL` cells, and its cells along each axis (the caps).

    The product of the counts only drops where a count does, at a breakpoint
    ``spans[i] / k``: for each axis a bisection finds the largest ``k`` that fits (fitting
    is monotone in ``k``), and the smallest of those cells wins. For a cube this is
    ``2 h / max_grid_cells(d)`` with ``max_grid_cells(d)`` cells a side.
    """
    exact = [Fraction(s) for s in spans]
    best: tuple[float, tuple[int, ...]] | None = None
    for axis in range(len(exact)):
        lo, hi = 0, MAX_GRID_TOTAL  # lo fits (or is 0: none does), hi does not
        while hi - lo > 1:
            k = (lo + hi) // 2
            if _fits(_counts_at(exact, axis, k)):
                lo = k
            else:
                hi = k
        if lo == 0:
            continue  # one cell along this axis is already too fine for the others
        cell = spans[axis] / lo
        if best is None or cell < best[0]:
            best = (cell, tuple(_counts_at(exact, axis, lo)))
    assert best is not None  # the longest axis fits with one cell (2^d cells in all)
    return best


def grid_shape(half_sizes: object, rho: float) -> tuple[float, np.ndarray]:
    """The Q-table index's grid over the box of ``half_sizes``: its (cubic) cell and its
    cells along each axis, a border cell included.

    The cell is ``rho`` (a state within ``rho`` of a point lies in the ``3^d`` cells
    around it), or larger where ``rho`` would make more than :data:`MAX_GRID_TOTAL`
    cells in all: then the smallest cell that keeps the product of the counts within
    it. Along axis ``i`` there are ``min(ceil(2 h_i / cell), cap_i) + 1`` cells, ``cap_i``
    the count at that smallest cell. For a cube of half side ``h`` this is
    ``max(rho, 2 h / max_grid_cells(d))`` and ``min(ceil(2 h / cell),
    max_grid_cells(d)) + 1`` cells a side.

    Parameters
    ----------
    half_sizes:
        ``(d,)`` the arena's half sides (``world.half_sizes``), ``d`` in 1..3.
    rho:
        The new-state threshold (units, > 0).

    Returns
    -------
    (float, numpy.ndarray)
        The cell and the ``(d,)`` int64 counts.

    Raises
    ------
    ConfigError
        If ``half_sizes`` are not 1 to 3 finite numbers > 0 (with finite doubles) or
        ``rho`` is not a finite number > 0.

    Examples
    --------
    >>> cell, shape = grid_shape([25.0, 25.0], 1.0)      # the paper's arena
    >>> cell, shape.tolist()
    (1.0, [51, 51])
    >>> cell, shape = grid_shape([600.0, 600.0, 6.0], 0.5)   # a flat box: fewer cells high
    >>> shape.tolist(), int(np.prod(shape)) <= MAX_GRID_TOTAL, round(cell, 4)
    ([701, 701, 8], True, 1.7143)
    """
    rho = finite_number("rho", rho, positive=True)
    try:
        h = np.asarray(half_sizes, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        h = np.zeros(0)
    with np.errstate(over="ignore"):
        spans = 2 * h
    if not (1 <= h.size <= 3 and np.all(h > 0) and np.all(np.isfinite(spans))):
        raise ConfigError(f"half_sizes must be 1 to 3 finite numbers > 0, got {half_sizes!r}")
    floor, caps = _smallest_cell(tuple(float(s) for s in spans))
    cell = max(float(rho), floor)
    counts = [min(math.ceil(s / cell), c) + 1 for s, c in zip(spans.tolist(), caps, strict=True)]
    return cell, np.array(counts, dtype=np.int64)


def probabilistic_update(
    column: np.ndarray, action: int, reward: float, boot: float, eta: float, gamma: float
) -> np.ndarray:
    """eq. (11) on one column of the table, then the column renormalised (eq. (9)).

    ``Q(a | s) <- (1 - eta) Q(a | s) + eta [(1 - R_hat) + gamma max_a' Q(a' | s')]``
    with ``reward = 1 - R_hat`` and ``boot = max_a' Q(a' | s')`` (0 when the step ended
    the episode in success or outside); the other actions keep their value, and the
    column is divided by its sum so that ``sum_n P(a_n | s) = 1`` again.

    >>> probabilistic_update(np.full(2, 0.5), 0, 1.0, 0.5, 0.5, 0.5).round(4).tolist()
    [0.6364, 0.3636]
    """
    q = np.array(column, dtype=float)
    q[action] = (1.0 - eta) * q[action] + eta * (reward + gamma * boot)
    total = 0.0
    for v in q:  # summed in order, as the compiled loop does
        total += v
    return q / total if total > 0 else q


def q_learning_update(
    column: np.ndarray, action: int, reward: float, boot: float, eta: float, gamma: float
) -> np.ndarray:
    """The value-based baselines' update: ``Q(s, a) += eta (r + gamma max Q(s', .) - Q(s, a))``."""
    q = np.array(column, dtype=float)
    q[action] += eta * (reward + gamma * boot - q[action])
    return q


def _half_sizes(value: object, d: int) -> np.ndarray:
    """``value`` (one number or ``d``) as ``d`` finite half sides ``> 0`` whose doubles are
    finite, or a :class:`ConfigError`."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        if len(value) != d:
            raise ConfigError(f"half_size must be one number or {d}, got {value!r}")
        halves = [finite_number(f"half_size[{i}]", v, positive=True) for i, v in enumerate(value)]
    else:
        halves = [finite_number("half_size", value, positive=True)] * d
    if not all(math.isfinite(2 * h) for h in halves):
        raise ConfigError(f"half_size must be a finite number > 0, got {value!r}")
    return np.array(halves, dtype=np.float64)


@dataclass
class QTable:
    """A growing table of states with action values and a grid index.

    Parameters
    ----------
    rho:
        New-state threshold (units); also the grid's cell size, unless that would
        put more than :data:`MAX_GRID_TOTAL` cells in the grid (then the cell is the
        smallest that does not, still >= ``rho``: :func:`grid_shape`).
    half_size:
        The grid covers the box of these half sides around ``center``: one number
        (a cube) or ``dim`` numbers (``world.half_sizes``); points beyond are bucketed
        in the border cells, which keeps lookups exact, only slower there.
    init_value:
        Value of every action in a new column (``1/8`` for the probabilistic
        table, 0 for Q-learning).
    capacity:
        Initial number of preallocated columns; the arrays grow by doubling.
    dim, n_actions, center:
        Dimension of the states (1..3), number of actions (``3^d - 1`` for the
        learner), the grid's centre (the origin by default).
    """

    rho: float
    half_size: float | tuple[float, ...] | np.ndarray
    init_value: float = 1.0 / N_ACTIONS
    capacity: int = 1024
    dim: int = 2
    n_actions: int = N_ACTIONS
    center: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        self.rho = finite_number("rho", self.rho, positive=True)
        self.init_value = finite_number("init_value", self.init_value, signed=True)
        for name in ("capacity", "dim", "n_actions"):
            value = getattr(self, name)
            if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if self.dim > 3:
            raise ConfigError(f"dim must be 1, 2 or 3, got {self.dim!r}")
        d = int(self.dim)
        self.half_sizes = _half_sizes(self.half_size, d)
        center = np.zeros(d) if self.center is None else np.asarray(self.center, dtype=float)
        if center.shape != (d,) or not np.all(np.isfinite(center)):
            raise ConfigError(f"center must be {d} finite numbers, got {self.center!r}")
        cap = max(int(self.capacity), 16)
        #: grid cell size: >= rho (exact 3^d search); shape: the cells along each axis
        self.cell, self.shape = grid_shape(self.half_sizes, self.rho)
        #: squared threshold, as a product (a power raises OverflowError for a huge rho)
        self.rho2 = self.rho * self.rho
        self.origin = center - self.half_sizes
        self.gx = int(self.shape[0])
        self.gy = int(self.shape[min(1, d - 1)])
        self.states = np.zeros((cap, d))
        self.values = np.zeros((cap, int(self.n_actions)))
        self.visits = np.zeros(cap, dtype=np.int64)
        self.next = -np.ones(cap, dtype=np.int64)
        self.head = -np.ones(int(np.prod(self.shape)), dtype=np.int64)
        self.n = np.zeros(1, dtype=np.int64)

    # ------------------------------------------------------------ size
    @property
    def n_states(self) -> int:
        """Number of recorded states (columns)."""
        return int(self.n[0])

    def __len__(self) -> int:
        return self.n_states

    def ensure_capacity(self, extra: int) -> None:
        """Make room for ``extra`` more columns (doubling the arrays when needed)."""
        need = self.n_states + int(extra)
        cap = self.states.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        self.states = np.concatenate([self.states, np.zeros((new - cap, self.states.shape[1]))])
        self.values = np.concatenate([self.values, np.zeros((new - cap, self.values.shape[1]))])
        self.visits = np.concatenate([self.visits, np.zeros(new - cap, dtype=np.int64)])
        self.next = np.concatenate([self.next, -np.ones(new - cap, dtype=np.int64)])

    # ------------------------------------------------------------ views
    @property
    def state_positions(self) -> np.ndarray:
        """``(n, 2)`` the recorded states ``s+``."""
        return self.states[: self.n_states]

    @property
    def q(self) -> np.ndarray:
        """``(n, 8)`` the action values, ``q[m, a] = P(a | s+_m)`` for the probabilistic table."""
        return self.values[: self.n_states]

    @property
    def visit_counts(self) -> np.ndarray:
        """``(n,)`` updates made to each column."""
        return self.visits[: self.n_states]

    # ------------------------------------------------------------ operations
    def nearest(self, position: np.ndarray) -> tuple[int, float]:
        """Index of the nearest recorded state and its distance ((-1, inf) when empty)."""
        from dbnoil._kernels import episode as K

        x = np.array(position, dtype=float).reshape(self.states.shape[1])
        k, d = K.nearest_any(self.arrays_view(), x)
        return int(k), (d if self.rho2 < K.SAFE_SQUARE else math.sqrt(d))

    def lookup_or_add(self, position: np.ndarray) -> int:
        """eq. (9)'s rule: the nearest state within ``rho``, else a new uniform column."""
        from dbnoil._kernels import episode as K

        self.ensure_capacity(1)
        x = np.array(position, dtype=float).reshape(self.states.shape[1])
        return int(K.lookup_or_add(self.arrays_view(), x))

    def arrays_view(self) -> TableArrays:
        """The table's arrays (not copies) as the episode loop takes them; valid until
        the next :meth:`ensure_capacity` reallocates them."""
        return TableArrays(
            states=self.states,
            values=self.values,
            visits=self.visits,
            n=self.n,
            head=self.head,
            next=self.next,
            origin=self.origin,
            cell=float(self.cell),
            shape=self.shape,
            rho=float(self.rho),
            rho2=float(self.rho2),
            init_value=float(self.init_value),
        )

    # ------------------------------------------------------------ (de)serialisation
    def arrays(self) -> dict[str, np.ndarray]:
        """The table's content (trimmed to ``n`` columns)."""
        return {
            "states": self.state_positions.copy(),
            "values": self.q.copy(),
            "visits": self.visit_counts.copy(),
        }

    @classmethod
    def from_arrays(
        cls,
        rho: float,
        half_size: float | tuple[float, ...] | np.ndarray,
        init_value: float,
        states: np.ndarray,
        values: np.ndarray,
        visits: np.ndarray,
        *,
        center: tuple[float, ...] | None = None,
    ) -> QTable:
        """Rebuild a table (and its index) from :meth:`arrays`; insertion order is kept.
        The dimension and the number of actions are those of ``states`` and ``values``."""
        states = np.asarray(states, dtype=float)
        values = np.asarray(values, dtype=float)
        visits = np.asarray(visits, dtype=np.int64)
        n = states.shape[0]
        if (
            states.ndim != 2
            or not 1 <= states.shape[1] <= 3
            or values.ndim != 2
            or values.shape[0] != n
            or values.shape[1] < 1
            or (visits.shape != (n,))
        ):
            raise ModelFormatError(
                f"inconsistent Q-table arrays: states {states.shape}, values {values.shape}, "
                f"visits {visits.shape}"
            )
        if not (np.all(np.isfinite(states)) and np.all(np.isfinite(values))):
            raise ModelFormatError("the Q-table holds non-finite numbers")
        from dbnoil._kernels import episode as K

        table = cls(
            rho=rho,
            half_size=half_size,
            init_value=init_value,
            capacity=max(2 * n, 16),
            dim=int(states.shape[1]),
            n_actions=int(values.shape[1]),
            center=center,
        )
        view = table.arrays_view()
        for i in range(n):
            K.add_state(view, np.ascontiguousarray(states[i]))
        table.values[:n] = values
        table.visits[:n] = visits
        return table
