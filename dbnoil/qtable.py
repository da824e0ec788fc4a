"""The learner's incremental probabilistic Q-table (eq. 9), its update (eq. 11) and its index.

The table has one *column* per recorded state ``s+_m`` (a position) and one row
per action; with the probabilistic update each column is a distribution over
the 8 actions, ``sum_n P(a_n | s+_m) = 1`` (eq. 9). It grows: a position farther
than ``rho`` from every recorded state becomes a new column (initialised
uniform); otherwise it maps to the nearest recorded state.

Finding "the nearest recorded state within rho" must not cost a scan of every
column: states are bucketed in a uniform grid over the arena whose cell is
``max(rho, 2 * half_size / MAX_GRID_CELLS)``. A cell of at least ``rho`` means
any state within ``rho`` of a point lies in the 3x3 cells around it, so the
lookup stays exact, and a lookup costs the same with 100 or 10,000 states
(``benchmarks/bench_learner.py`` measures it). The floor on the cell bounds the
index at ``(MAX_GRID_CELLS + 1)^2`` cells (33 MB) however small ``rho`` is; below
that floor the 3x3 block merely holds more states. Arrays are stored row-major as
``values[m, n] = P(a_n | s+_m)``, the transpose of the paper's layout.

The update of a column after the learner took action ``a`` in state ``s+`` and
received the reward ``1 - R_hat`` is eq. (11), :func:`probabilistic_update`; the
value-based baselines use :func:`q_learning_update` instead. Both are the readable
reference of what the compiled episode loop does (:mod:`dbnoil.episode`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from dbnoil.actions import ACTION_NAMES, DIRECTIONS, N_ACTIONS
from dbnoil.errors import ConfigError, ModelFormatError
from dbnoil.kernel_params import TableArrays
from dbnoil.validation import finite_number

__all__ = [
    "ACTION_NAMES",
    "DIRECTIONS",
    "MAX_GRID_CELLS",
    "N_ACTIONS",
    "QTable",
    "probabilistic_update",
    "q_learning_update",
]

#: The grid index has at most this many cells along each axis (plus one border cell).
MAX_GRID_CELLS = 2048

def probabilistic_update(
    column: np.ndarray, action: int, reward: float, boot: float, eta: float, gamma: float
) -> np.ndarray:
    """Eq. (11) on one column of the table, then the column renormalised (eq. 9).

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


@dataclass
class QTable:
    """A growing table of states with action values and a grid index.

    Parameters
    ----------
    rho:
        New-state threshold (units); also the grid's cell size, unless that would
        put more than :data:`MAX_GRID_CELLS` cells along the arena (then the cell
        is ``2 * half_size / MAX_GRID_CELLS``, still >= ``rho``).
    half_size:
        The grid covers ``[-half_size, half_size]^2`` (points beyond are bucketed
        in the border cells, which keeps lookups exact, only slower there).
    init_value:
        Value of every action in a new column (``1/8`` for the probabilistic
        table, 0 for Q-learning).
    capacity:
        Initial number of preallocated columns; the arrays grow by doubling.
    """

    rho: float
    half_size: float
    init_value: float = 1.0 / N_ACTIONS
    capacity: int = 1024

    def __post_init__(self) -> None:
        self.rho = finite_number("rho", self.rho, positive=True)
        self.half_size = finite_number("half_size", self.half_size, positive=True)
        if not math.isfinite(2 * self.half_size):
            raise ConfigError(f"half_size must be a finite number > 0, got {self.half_size!r}")
        self.init_value = finite_number("init_value", self.init_value, signed=True)
        if not isinstance(self.capacity, numbers.Integral) or isinstance(self.capacity, bool):
            raise ConfigError(f"capacity must be an integer, got {self.capacity!r}")
        cap = max(int(self.capacity), 16)
        #: grid cell size: >= rho (exact 3x3 search), and at most MAX_GRID_CELLS cells a side
        self.cell = max(self.rho, 2 * self.half_size / MAX_GRID_CELLS)
        #: squared threshold, as a product (a power raises OverflowError for a huge rho)
        self.rho2 = self.rho * self.rho
        self.origin = np.array([-self.half_size, -self.half_size])
        self.gx = self.gy = min(math.ceil(2 * self.half_size / self.cell), MAX_GRID_CELLS) + 1
        self.states = np.zeros((cap, 2))
        self.values = np.zeros((cap, N_ACTIONS))
        self.visits = np.zeros(cap, dtype=np.int64)
        self.next = -np.ones(cap, dtype=np.int64)
        self.head = -np.ones(self.gx * self.gy, dtype=np.int64)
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
        self.states = np.concatenate([self.states, np.zeros((new - cap, 2))])
        self.values = np.concatenate([self.values, np.zeros((new - cap, N_ACTIONS))])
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
        from dbnoil import _episode_kernel as K

        x, y = (float(v) for v in np.asarray(position, dtype=float).reshape(2))
        k, d = K.nearest_any(self.arrays_view(), x, y)
        return int(k), (d if self.rho2 < K.SAFE_SQUARE else math.sqrt(d))

    def lookup_or_add(self, position: np.ndarray) -> int:
        """Eq. (9)'s rule: the nearest state within ``rho``, else a new uniform column."""
        from dbnoil import _episode_kernel as K

        self.ensure_capacity(1)
        x, y = (float(v) for v in np.asarray(position, dtype=float).reshape(2))
        return int(K.lookup_or_add(self.arrays_view(), x, y))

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
            gx=int(self.gx),
            gy=int(self.gy),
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
        half_size: float,
        init_value: float,
        states: np.ndarray,
        values: np.ndarray,
        visits: np.ndarray,
    ) -> QTable:
        """Rebuild a table (and its index) from :meth:`arrays`; insertion order is kept."""
        states = np.asarray(states, dtype=float)
        values = np.asarray(values, dtype=float)
        visits = np.asarray(visits, dtype=np.int64)
        n = states.shape[0]
        if (
            states.ndim != 2
            or states.shape[1] != 2
            or values.shape != (n, N_ACTIONS)
            or (visits.shape != (n,))
        ):
            raise ModelFormatError(
                f"inconsistent Q-table arrays: states {states.shape}, values {values.shape}, "
                f"visits {visits.shape}"
            )
        if not (np.all(np.isfinite(states)) and np.all(np.isfinite(values))):
            raise ModelFormatError("the Q-table holds non-finite numbers")
        from dbnoil import _episode_kernel as K

        table = cls(rho=rho, half_size=half_size, init_value=init_value, capacity=max(2 * n, 16))
        view = table.arrays_view()
        for i in range(n):
            K.add_state(view, states[i, 0], states[i, 1])
        table.values[:n] = values
        table.visits[:n] = visits
        return table
