"""The learner's incremental probabilistic Q-table (eq. 9) and its spatial index.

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
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from dbnoil.errors import ConfigError, ModelFormatError

__all__ = ["ACTION_NAMES", "DIRECTIONS", "MAX_GRID_CELLS", "N_ACTIONS", "QTable"]

N_ACTIONS = 8

#: The grid index has at most this many cells along each axis (plus one border cell).
MAX_GRID_CELLS = 2048

#: The learner's 8 cardinal and ordinal unit directions (Section II-B.2), action ``k``
#: at ``k * 45`` degrees: E, NE, N, NW, W, SW, S, SE. An action moves by ``dt * Psi * DIRECTIONS[k]``.
DIRECTIONS = np.array(
    [[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(N_ACTIONS)]
)
DIRECTIONS[np.abs(DIRECTIONS) < 1e-15] = 0.0
DIRECTIONS.setflags(write=False)
ACTION_NAMES = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")


def _real(name: str, value: object, *, positive: bool) -> float:
    """``value`` as a finite float (``> 0`` when ``positive``); bools and strings refused."""
    what = "a finite number > 0" if positive else "a finite number"
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise ConfigError(f"{name} must be {what}, got {value!r} ({type(value).__name__})")
    v = float(value)
    if not (math.isfinite(v) and (v > 0 or not positive)):
        raise ConfigError(f"{name} must be {what}, got {value!r}")
    return v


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
        self.rho = _real("rho", self.rho, positive=True)
        self.half_size = _real("half_size", self.half_size, positive=True)
        if not math.isfinite(2 * self.half_size):
            raise ConfigError(f"half_size must be a finite number > 0, got {self.half_size!r}")
        self.init_value = _real("init_value", self.init_value, positive=False)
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
        k, d2 = K.nearest_any(
            self.states,
            self.n_states,
            self.head,
            self.next,
            self.origin,
            self.cell,
            self.gx,
            self.gy,
            x,
            y,
        )
        return int(k), math.sqrt(d2)

    def lookup_or_add(self, position: np.ndarray) -> int:
        """Eq. (9)'s rule: the nearest state within ``rho``, else a new uniform column."""
        from dbnoil import _episode_kernel as K

        self.ensure_capacity(1)
        x, y = (float(v) for v in np.asarray(position, dtype=float).reshape(2))
        return int(
            K.lookup_or_add(
                self.states,
                self.values,
                self.n,
                self.head,
                self.next,
                self.origin,
                self.cell,
                self.gx,
                self.gy,
                self.rho2,
                x,
                y,
                self.init_value,
            )
        )

    def kernel_args(self) -> tuple:
        """The arrays and grid parameters in the order :func:`run_episode` takes them."""
        return (
            self.states,
            self.values,
            self.visits,
            self.n,
            self.head,
            self.next,
            self.origin,
            self.cell,
            self.gx,
            self.gy,
            self.rho2,
            self.init_value,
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
        for i in range(n):
            K.add_state(
                table.states,
                table.values,
                i,
                table.head,
                table.next,
                table.origin,
                table.cell,
                table.gx,
                table.gy,
                states[i, 0],
                states[i, 1],
                init_value,
            )
        table.values[:n] = values
        table.visits[:n] = visits
        table.n[0] = n
        return table
