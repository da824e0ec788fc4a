"""The grid world of Maximum Entropy IRL over the arena: cells, moves, demonstrated paths.

:class:`GridMDP` is a deterministic grid of cells with 8-neighbour moves and absorbing
goal cells; :func:`demonstrations_to_cells` turns demonstrations into the cell paths
that :func:`dbnoil.baselines.irl.maxent_irl` learns from, and :func:`check_cell_paths`
checks them. The choices behind them (the grid's layout, disallowed moves at the
border, the terminal rule, paths completed to the goal) are listed in
:mod:`dbnoil.baselines.irl`'s notes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbnoil._core.validation import finite_number, readonly
from dbnoil.config import WorldConfig
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError

__all__ = ["MOVES", "GridMDP", "check_cell_paths", "demonstrations_to_cells"]

#: The 8 moves ``(dcx, dcy)`` in the order of the learner's directions
#: (E, NE, N, NW, W, SW, S, SE); a stay action ``(0, 0)`` comes last when enabled.
MOVES = np.array(
    [[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], dtype=np.int64
)
MOVES.setflags(write=False)


# =========================================================================== MDP
@dataclass(frozen=True)
class GridMDP:
    """A deterministic grid world: cells, 8-neighbour moves, absorbing goal cells.

    Parameters
    ----------
    shape:
        ``(gx, gy)``, the number of cells along x and y.
    cell:
        Side of a cell (units, ``> 0``).
    origin:
        Lower-left corner of cell 0 (units).
    goal_cells:
        Indices of the absorbing goal cells. Empty, ``()``, for the
        *fixed-horizon* variant with no terminal cell: a path is then any
        sequence of exactly ``horizon`` moves, ending anywhere (with
        ``stay=True`` a demonstration can reach a cell and stay there), and every
        cell's reward is identifiable (see the module's notes).
    stay:
        Whether a ninth action, staying in place, exists (off by default).
    blocked_cells:
        Indices of cells in an obstacle: failing terminals. A move may enter one, but
        none leaves it and it is no goal, so no path through it reaches a goal
        (its soft value is ``-inf``: the MaxEnt policy never enters it). None by
        default; :meth:`from_world` takes the cells lying wholly inside one of
        ``world.obstacles``.

    Cell ``cx * gy + cy`` covers ``[ox + cx * cell, ox + (cx + 1) * cell) x
    [oy + cy * cell, ...)``. Moves that would leave the grid are disallowed
    (:attr:`valid` is ``False``; :attr:`next_state` then holds the cell itself).
    Goal cells have no outgoing move. Use :meth:`from_world` for the arena.

    Attributes (derived)
    --------------------
    n_cells, n_actions, moves (``(A, 2)``), next_state (``(n_cells, A)``),
    valid (``(n_cells, A)`` bool), goal_mask (``(n_cells,)`` bool), blocked_mask
    (``(n_cells,)`` bool).

    Raises
    ------
    ConfigError
        A shape, cell, origin or goal cell that is not valid.

    Examples
    --------
    A 3 x 3 grid of unit cells whose middle cell is the goal: a corner has 3 moves,
    the goal none, and moving east from cell 0 reaches cell 3 (``cx * gy + cy``).

    >>> from dbnoil.baselines.irl import GridMDP
    >>> mdp = GridMDP(shape=(3, 3), cell=1.0, goal_cells=(4,))
    >>> mdp.n_cells, mdp.n_actions
    (9, 8)
    >>> int(mdp.valid[0].sum()), int(mdp.valid[4].sum()), int(mdp.next_state[0, 0])
    (3, 0, 3)
    >>> GridMDP.from_world(cell=2.0).shape    # the default arena, 25 cells a side
    (25, 25)
    """

    shape: tuple[int, int]
    cell: float
    origin: tuple[float, float] = (0.0, 0.0)
    goal_cells: tuple[int, ...] = (0,)
    stay: bool = False
    blocked_cells: tuple[int, ...] = ()
    moves: np.ndarray = field(init=False, repr=False, compare=False)
    next_state: np.ndarray = field(init=False, repr=False, compare=False)
    valid: np.ndarray = field(init=False, repr=False, compare=False)
    goal_mask: np.ndarray = field(init=False, repr=False, compare=False)
    blocked_mask: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            gx, gy = self.shape
        except (TypeError, ValueError):
            raise ConfigError(f"shape must be (gx, gy), got {self.shape!r}") from None
        for name, v in (("gx", gx), ("gy", gy)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ConfigError(f"shape {name} must be a positive integer, got {v!r}")
        gx, gy = int(gx), int(gy)
        cell = finite_number("cell", self.cell, positive=True)
        try:
            ox, oy = (float(v) for v in self.origin)
        except (TypeError, ValueError):
            raise ConfigError(f"origin must be (x, y), got {self.origin!r}") from None
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ConfigError(f"origin must be finite, got {self.origin!r}")
        n = gx * gy
        try:
            goals = sorted({int(g) for g in self.goal_cells})
        except (TypeError, ValueError):
            raise ConfigError(f"goal_cells must be cell indices, got {self.goal_cells!r}") from None
        if goals and (goals[0] < 0 or goals[-1] >= n):
            raise ConfigError(f"goal cells must lie in [0, {n - 1}], got {goals}")
        try:
            blocked = sorted({int(b) for b in self.blocked_cells})
        except (TypeError, ValueError):
            raise ConfigError(
                f"blocked_cells must be cell indices, got {self.blocked_cells!r}"
            ) from None
        if blocked and (blocked[0] < 0 or blocked[-1] >= n):
            raise ConfigError(f"blocked cells must lie in [0, {n - 1}], got {blocked}")
        if set(blocked) & set(goals):
            raise ConfigError(
                f"a cell cannot be both a goal and blocked: {sorted(set(blocked) & set(goals))}"
            )
        object.__setattr__(self, "shape", (gx, gy))
        object.__setattr__(self, "cell", cell)
        object.__setattr__(self, "origin", (ox, oy))
        object.__setattr__(self, "goal_cells", tuple(goals))
        object.__setattr__(self, "stay", bool(self.stay))
        object.__setattr__(self, "blocked_cells", tuple(blocked))

        moves = np.vstack([MOVES, [[0, 0]]]) if self.stay else MOVES.copy()
        idx = np.arange(n)
        cx, cy = idx // gy, idx % gy
        nx = cx[:, None] + moves[None, :, 0]
        ny = cy[:, None] + moves[None, :, 1]
        valid = (nx >= 0) & (nx < gx) & (ny >= 0) & (ny < gy)
        goal_mask = np.zeros(n, dtype=bool)
        goal_mask[goals] = True
        valid[goal_mask] = False
        blocked_mask = np.zeros(n, dtype=bool)
        blocked_mask[blocked] = True
        valid[blocked_mask] = False
        nxt = np.where(valid, nx * gy + ny, idx[:, None])
        object.__setattr__(self, "moves", readonly(moves))
        object.__setattr__(self, "next_state", readonly(nxt.astype(np.int64)))
        object.__setattr__(self, "valid", readonly(valid))
        object.__setattr__(self, "goal_mask", readonly(goal_mask))
        object.__setattr__(self, "blocked_mask", readonly(blocked_mask))

    # ------------------------------------------------------------ building
    @classmethod
    def from_world(
        cls, world: WorldConfig | None = None, cell: float = 2.0, *, stay: bool = False
    ) -> GridMDP:
        """The grid over the arena of ``world`` in the plane (default world if ``None``).

        The arena is the box of half sides ``(L_x, L_y) = world.half_sizes`` around
        ``world.arena_center`` ``(c_x, c_y)`` (``[-L, L]^2`` for the paper's square):
        ``gx = ceil(2 L_x / cell)`` and ``gy = ceil(2 L_y / cell)`` square cells from the
        origin ``(c_x - L_x, c_y - L_y)`` (the last row and column reach beyond the
        arena when ``cell`` does not divide its side).
        The goal cells are those whose centre lies within ``world.goal_radius`` of
        ``world.goal``, plus the cell that contains the goal. The blocked cells (failing
        terminals) are those whose four corners all lie within an obstacle of
        ``world.obstacles``: every position in them is a collision. A cell the disk
        only partly covers stays free (the grid cannot tell its parts apart).

        Raises
        ------
        ConfigError
            If ``cell`` is not a finite number ``> 0``, or ``world`` is not a plane.
        """
        if world is None:
            world = WorldConfig()
        cell = finite_number("cell", cell, positive=True)
        if world.dim != 2:
            raise ConfigError(f"the IRL grid is defined for the plane (world.dim = {world.dim})")
        Lx, Ly = (float(h) for h in world.half_sizes)
        cx, cy = (float(c) for c in world.arena_center)
        shape = (
            max(1, math.ceil(2.0 * Lx / cell - 1e-9)),
            max(1, math.ceil(2.0 * Ly / cell - 1e-9)),
        )
        origin = (cx - Lx, cy - Ly)
        base = cls(shape=shape, cell=cell, origin=origin, goal_cells=(0,), stay=stay)
        centres = base.cell_centers()
        goal = np.asarray(world.goal, dtype=float)
        d = np.hypot(centres[:, 0] - goal[0], centres[:, 1] - goal[1])
        goals = set(np.flatnonzero(d <= world.goal_radius).tolist())
        goals.add(int(base.cell_of(goal[None, :])[0]))
        blocked: set[int] = set()
        for ox, oy, r in world.obstacles:
            far = np.zeros(len(centres))  # the distance of each cell's farthest corner
            for sx in (-0.5, 0.5):
                for sy in (-0.5, 0.5):
                    far = np.maximum(
                        far, np.hypot(centres[:, 0] + sx * cell - ox, centres[:, 1] + sy * cell - oy)
                    )
            blocked |= set(np.flatnonzero(far <= r).tolist())
        return cls(
            shape=shape, cell=cell, origin=origin, goal_cells=tuple(goals), stay=stay,
            blocked_cells=tuple(sorted(blocked - goals)),
        )  # fmt: skip

    # ------------------------------------------------------------ queries
    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def n_actions(self) -> int:
        return len(self.moves)

    def cell_of(self, positions: Any) -> np.ndarray:
        """Cell index of each position, shape ``(..., 2) -> (...)`` (int64).

        ``cx = floor((x - origin_x) / cell)`` clipped to ``[0, gx - 1]``, likewise
        ``cy``; the index is ``cx * gy + cy`` (positions outside the grid map to
        the nearest border cell).

        Raises
        ------
        DataFormatError
            If the positions are not finite or their last axis is not of length 2.
        """
        try:
            p = np.asarray(positions, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataFormatError("positions must be a numeric array") from None
        if p.shape[-1:] != (2,):
            raise DataFormatError(f"positions must have a last axis of length 2, got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise DataFormatError("positions must be finite")
        gx, gy = self.shape
        cx = np.clip(np.floor((p[..., 0] - self.origin[0]) / self.cell), 0, gx - 1)
        cy = np.clip(np.floor((p[..., 1] - self.origin[1]) / self.cell), 0, gy - 1)
        return cx.astype(np.int64) * gy + cy.astype(np.int64)

    def cell_coords(self, cells: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(cx, cy)`` of cell indices."""
        c = np.asarray(cells, dtype=np.int64)
        return c // self.shape[1], c % self.shape[1]

    def cell_centers(self) -> np.ndarray:
        """Centres of all cells, shape ``(n_cells, 2)``, in index order."""
        cx, cy = self.cell_coords(np.arange(self.n_cells))
        return np.column_stack(
            (self.origin[0] + (cx + 0.5) * self.cell, self.origin[1] + (cy + 0.5) * self.cell)
        )

    def is_legal(self, src: Any, dst: Any) -> np.ndarray:
        """Whether each move ``src -> dst`` is one of the MDP's moves (elementwise).

        A move is legal when both cells are on the grid, ``src`` is neither a goal nor
        a blocked cell and the cells are 8-neighbours (or equal, with ``stay``).
        """
        s = np.asarray(src, dtype=np.int64)
        d = np.asarray(dst, dtype=np.int64)
        n = self.n_cells
        on = (s >= 0) & (s < n) & (d >= 0) & (d < n)
        sx, sy = self.cell_coords(np.where(on, s, 0))
        dx, dy = self.cell_coords(np.where(on, d, 0))
        cheb = np.maximum(np.abs(sx - dx), np.abs(sy - dy))
        step_ok = (cheb == 1) | ((cheb == 0) & self.stay)
        src_ok = ~(self.goal_mask | self.blocked_mask)[np.where(on, s, 0)]
        return on & step_ok & src_ok


# ====================================================================== paths
def _line(a: int, b: int, mdp: GridMDP) -> np.ndarray:
    """Cells from ``a`` (excluded) to ``b`` (included) along the straight line.

    ``n = max(|dcx|, |dcy|)`` steps; step ``k`` is the cell nearest the point
    ``k / n`` of the way (``floor(x + 0.5)`` rounding), so each step changes each
    coordinate by at most one: an 8-neighbour move.
    """
    gy = mdp.shape[1]
    ax, ay = divmod(int(a), gy)
    bx, by = divmod(int(b), gy)
    n = max(abs(bx - ax), abs(by - ay))
    k = np.arange(1, n + 1)
    xs = np.floor(ax + (bx - ax) * k / n + 0.5).astype(np.int64)
    ys = np.floor(ay + (by - ay) * k / n + 0.5).astype(np.int64)
    return xs * gy + ys


def _fill(cells: np.ndarray, mdp: GridMDP) -> np.ndarray:
    """Collapse consecutive duplicates and fill jumps with straight lines."""
    keep = np.ones(len(cells), dtype=bool)
    keep[1:] = cells[1:] != cells[:-1]
    cells = cells[keep]
    if len(cells) < 2:
        return cells
    cx, cy = mdp.cell_coords(cells)
    cheb = np.maximum(np.abs(np.diff(cx)), np.abs(np.diff(cy)))
    if np.all(cheb <= 1):
        return cells
    parts = [cells[:1]]
    for i in range(len(cells) - 1):
        if cheb[i] <= 1:
            parts.append(cells[i + 1 : i + 2])
        else:
            parts.append(_line(cells[i], cells[i + 1], mdp))
    return np.concatenate(parts)


def demonstrations_to_cells(
    demos: Demonstrations | Sequence[Any],
    mdp: GridMDP,
    *,
    use_true_positions: bool = False,
) -> list[np.ndarray]:
    """Each demonstration as a path of cells that :func:`maxent_irl` accepts.

    Each trajectory's positions (the observed odometry ``positions``, or
    ``true_positions`` with ``use_true_positions``) are mapped to cells
    (:meth:`GridMDP.cell_of`), consecutive duplicates are collapsed, and every
    jump of more than one cell is filled in along the straight line between the
    two cells, so that each transition is a legal 8-neighbour move. The path is
    cut at its first goal cell; a path that never enters one (the teacher
    stopped in the part of the goal disk outside the goal cells) is completed by
    the straight line from its last cell to the nearest goal cell (by centre
    distance, the lowest index on a tie).

    Parameters
    ----------
    demos:
        A :class:`~dbnoil.data.demonstrations.Demonstrations`, or a sequence of
        ``(T_i, 2)`` position arrays.
    mdp:
        The grid.
    use_true_positions:
        Use the true positions instead of the odometry (needs them).

    Returns
    -------
    list of numpy.ndarray
        One int64 path per demonstration, in order, each ending at a goal cell.

    Raises
    ------
    DataFormatError
        If there is no demonstration, a trajectory is empty or not ``(T, 2)``
        finite positions, or true positions are asked for but unknown.
    ConfigError
        If ``mdp`` has no goal cell (the fixed-horizon variant takes cell paths
        of exactly ``horizon`` moves, given directly to :func:`maxent_irl`).
    """
    if not mdp.goal_cells:
        raise ConfigError(
            "demonstrations_to_cells needs an MDP with goal cells; give a goal-less "
            "(fixed-horizon) MDP its cell paths directly"
        )

    if isinstance(demos, Demonstrations):
        if use_true_positions:
            if demos.true_positions is None:
                raise DataFormatError(
                    "use_true_positions=True but these demonstrations have no true positions",
                    field="true_positions",
                )
            trajs: Sequence[Any] = demos.true_positions
        else:
            trajs = demos.positions
        ids: Sequence[Any] = demos.ids
    else:
        if isinstance(demos, (str, bytes, np.ndarray)) or not isinstance(demos, Sequence):
            raise DataFormatError(
                "demonstrations must be a Demonstrations or a sequence of (T, 2) arrays, "
                f"got {type(demos).__name__}"
            )
        trajs = demos
        ids = range(len(demos))
    if len(trajs) == 0:
        raise DataFormatError("no demonstrations: need at least one trajectory")
    centres = mdp.cell_centers()
    goals = np.asarray(mdp.goal_cells)
    out: list[np.ndarray] = []
    for tid, z in zip(ids, trajs, strict=True):
        try:
            p = np.asarray(z, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataFormatError("positions must be numeric", trajectory=tid) from None
        if p.ndim != 2 or p.shape[1] != 2 or len(p) == 0:
            raise DataFormatError(
                f"positions must be a non-empty (T, 2) array, got shape {p.shape}",
                trajectory=tid,
            )
        if not np.all(np.isfinite(p)):
            row = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
            raise DataFormatError("positions must be finite", trajectory=tid, row=row)
        path = _fill(mdp.cell_of(p), mdp)
        hit = np.flatnonzero(mdp.goal_mask[path])
        if len(hit):
            path = path[: hit[0] + 1]
        else:
            last = int(path[-1])
            d = np.hypot(*(centres[goals] - centres[last]).T)
            target = int(goals[int(np.argmin(d))])
            path = np.concatenate((path, _line(last, target, mdp)))
            hit = np.flatnonzero(mdp.goal_mask[path])
            path = path[: hit[0] + 1]
        out.append(readonly(path.astype(np.int64)))
    return out


def check_cell_paths(mdp: GridMDP, cell_paths: Any, *, validate: bool = True) -> list[np.ndarray]:
    """``cell_paths`` as int64 arrays, every index in the grid; with ``validate`` every move
    legal and every path ending at (and only at) its first goal cell.

    Raises
    ------
    DataFormatError
        Naming the path (``trajectory``), the row and what is wrong.
    """
    if isinstance(cell_paths, (str, bytes)) or not isinstance(cell_paths, (Sequence, np.ndarray)):
        raise DataFormatError(
            f"cell_paths must be a sequence of integer arrays, got {type(cell_paths).__name__}",
            field="cell_paths",
        )
    if len(cell_paths) == 0:
        raise DataFormatError(
            "no demonstrations: cell_paths is empty (need at least one path)",
            field="cell_paths",
        )
    n = mdp.n_cells
    paths: list[np.ndarray] = []
    for i, raw in enumerate(cell_paths):
        p = np.asarray(raw)
        if p.ndim != 1 or p.size == 0:
            raise DataFormatError(
                f"a path must be a non-empty 1-D array of cell indices, got shape {p.shape}",
                trajectory=i,
                field="cell_paths",
            )
        if not np.issubdtype(p.dtype, np.integer):
            if not (np.issubdtype(p.dtype, np.floating) and np.all(p == np.round(p))):
                raise DataFormatError(
                    f"cell indices must be integers, got dtype {p.dtype}",
                    trajectory=i,
                    field="cell_paths",
                )
        p = p.astype(np.int64)
        bad = np.flatnonzero((p < 0) | (p >= n))
        if len(bad):
            raise DataFormatError(
                f"cell index {int(p[bad[0]])} is outside the grid's [0, {n - 1}]",
                trajectory=i,
                row=int(bad[0]),
                field="cell_paths",
            )
        if validate:
            illegal = np.flatnonzero(~mdp.is_legal(p[:-1], p[1:]))
            if len(illegal):
                k = int(illegal[0])
                src, dst = int(p[k]), int(p[k + 1])
                why = (
                    "the path goes on after reaching goal cell"
                    if mdp.goal_mask[src]
                    else "the path goes on after entering blocked cell (an obstacle)"
                    if mdp.blocked_mask[src]
                    else "not a move to a neighbouring cell"
                    + ("" if mdp.stay else " (consecutive duplicates must be collapsed)")
                )
                raise DataFormatError(
                    f"illegal move from cell {src} {mdp.cell_coords(src)} to cell {dst} "
                    f"{mdp.cell_coords(dst)}: {why}; use demonstrations_to_cells",
                    trajectory=i,
                    row=k + 1,
                    field="cell_paths",
                )
            if mdp.goal_cells and not mdp.goal_mask[p[-1]]:
                raise DataFormatError(
                    f"the path ends at cell {int(p[-1])}, not at a goal cell "
                    f"{list(mdp.goal_cells)}; use demonstrations_to_cells",
                    trajectory=i,
                    row=len(p) - 1,
                    field="cell_paths",
                )
        paths.append(p)
    return paths
