"""The Q-table's grid index: bounded in memory for any rho, exact for every rho."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.errors import ConfigError, ModelFormatError
from dbnoil.learner.qtable import (
    MAX_GRID_CELLS,
    MAX_GRID_TOTAL,
    QTable,
    grid_shape,
    max_grid_cells,
)

GRID_LIMIT = (MAX_GRID_CELLS + 1) ** 2


def check_against_brute_force(table: QTable, points: np.ndarray) -> None:
    """eq. (9)'s rule, state by state, against a scan of every recorded state."""
    rho = table.rho
    ref: list[tuple[float, float]] = []
    for p in points:
        before = table.n_states
        k = table.lookup_or_add(p)
        d = [math.dist(p, q) for q in ref]
        if not d or min(d) > rho:
            assert table.n_states == before + 1 and k == before
            ref.append(tuple(p))
        else:
            assert table.n_states == before
            best = min(range(len(d)), key=lambda i: (d[i], i))
            assert math.isclose(d[k], d[best], rel_tol=0, abs_tol=1e-12)
    np.testing.assert_array_equal(table.state_positions, np.array(ref).reshape(-1, 2))


@pytest.mark.parametrize("rho", [1e-300, 1e-12, 2e-3])
def test_a_tiny_rho_gets_a_bounded_grid_and_stays_exact(rho) -> None:
    table = QTable(rho=rho, half_size=25.0)
    assert table.head.size <= GRID_LIMIT  # rho = 0.002 used to ask for 25,001^2 cells (5 GB)
    assert table.cell >= rho  # the 3x3 block still holds every state within rho
    assert table.rho2 == rho * rho
    view = table.arrays_view()
    assert view.cell == table.cell and view.rho2 == table.rho2  # what run_episode gets
    rng = np.random.default_rng(3)
    # a dense patch (many states per grid cell), repeats, and points over the whole arena
    patch = rng.uniform(-0.05, 0.05, (300, 2)) + np.array([3.0, -4.0])
    spread = rng.uniform(-25, 25, (100, 2))
    points = np.concatenate([patch, patch[:50], spread, spread[:20]])
    check_against_brute_force(table, points)
    if rho < 1e-6:
        assert table.n_states == 400  # only the repeats matched (their first occurrence)
    else:
        assert table.n_states < 400  # states of the patch within 0.002 of another merged


#: (points' spread around a corner, rhos, corners): an ordinary rho over the whole arena,
#: and rhos around the grid's cap (cell 50/2048 = 0.024) at the arena's border cells.
GROWTH_REGIMES = {
    "ordinary": (25.0, [0.5, 1.0, 3.0, 5.0], [(0.0, 0.0)]),
    "capped grid, border cells": (
        0.2,
        [1e-300, 1e-6, 0.002, 0.01, 0.03, 0.1],
        [(0.0, 0.0), (24.9, 24.9), (-24.95, 10.0)],
    ),
}


@pytest.mark.parametrize("regime", list(GROWTH_REGIMES))
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_states_are_added_exactly_beyond_rho(regime, data) -> None:
    """eq. (9)'s growth: a state is added exactly when it lies beyond rho of every other."""
    spread, rhos, corners = GROWTH_REGIMES[regime]
    coord = st.floats(-spread, spread)
    points = data.draw(st.lists(st.tuples(coord, coord), min_size=1, max_size=80), "points")
    rho = data.draw(st.sampled_from(rhos), "rho")
    corner = data.draw(st.sampled_from(corners), "corner")
    table = QTable(rho=rho, half_size=25.0)
    check_against_brute_force(table, np.array(points) + np.array(corner))
    np.testing.assert_array_equal(table.q, 1 / 8)  # every new column starts uniform


@pytest.mark.parametrize(
    ("rho", "spread", "n_points"),
    [(1.0, 25.0, 500), (1e-3, 1.0, 400)],
    ids=["ordinary grid", "capped grid"],
)
def test_nearest_matches_brute_force_and_survives_a_round_trip(rho, spread, n_points) -> None:
    rng = np.random.default_rng(4)
    table = QTable(rho=rho, half_size=25.0, capacity=16)
    for p in rng.uniform(-spread, spread, (n_points, 2)):
        table.lookup_or_add(p)
    assert table.n_states > 16 and table.states.shape[0] >= table.n_states  # grew
    back = QTable.from_arrays(rho, 25.0, 1 / 8, **table.arrays())
    probes = np.concatenate(
        [rng.uniform(-1.2 * spread, 1.2 * spread, (100, 2)), rng.uniform(-30, 30, (50, 2))]
    )
    for p in probes:
        d = np.linalg.norm(table.state_positions - p, axis=1)
        k, dist = table.nearest(p)
        assert math.isclose(dist, d.min(), abs_tol=1e-12)
        assert back.nearest(p) == (k, dist)


def test_from_arrays_refuses_inconsistent_arrays() -> None:
    with pytest.raises(ModelFormatError):
        QTable.from_arrays(1.0, 25.0, 1 / 8, np.zeros((3, 2)), np.zeros((2, 8)), np.zeros(3))


def test_an_ordinary_rho_keeps_its_grid() -> None:
    table = QTable(rho=1.0, half_size=25.0)
    assert table.cell == 1.0 and table.gx == 51
    huge = QTable(rho=1e200, half_size=25.0)  # rho**2 would overflow; rho * rho is inf
    assert huge.gx == 2 and huge.rho2 == math.inf
    assert huge.lookup_or_add(np.array([1.0, 2.0])) == 0
    assert huge.lookup_or_add(np.array([-20.0, 20.0])) == 0


@pytest.mark.parametrize("field", ["rho", "half_size"])
@pytest.mark.parametrize(
    "value", [0, -1.0, math.nan, math.inf, -math.inf, True, False, None, "1.0", [1.0], 1e308]
)
def test_bad_rho_and_half_size_are_config_errors(field, value) -> None:
    if field == "rho" and value == 1e308:
        QTable(rho=value, half_size=25.0)  # a huge rho is fine: one big cell
        return
    kwargs = {"rho": 1.0, "half_size": 25.0, field: value}
    with pytest.raises(ConfigError, match=field):
        QTable(**kwargs)


# --------------------------------------------------------------------------- a box of cells


@settings(max_examples=150, deadline=None)
@given(
    st.integers(1, 3),
    st.floats(1e-3, 1e6),
    st.floats(1e-9, 1e3),
)
def test_a_cube_keeps_the_previous_grid_bit_for_bit(d, half, rho) -> None:
    """For a cube, the grid of the per-axis rule is the previous closed form's."""
    side = max_grid_cells(d)
    cell_then = max(rho, 2 * half / side)
    cells_then = min(math.ceil(2 * half / cell_then), side) + 1
    cell, shape = grid_shape([half] * d, rho)
    assert cell == cell_then and shape.tolist() == [cells_then] * d
    table = QTable(rho=rho, half_size=half, dim=d)
    assert table.cell == cell_then and table.shape.tolist() == [cells_then] * d
    np.testing.assert_array_equal(table.origin, np.zeros(d) - half)


def _product(spans: np.ndarray, cell: float) -> int:
    return math.prod(math.ceil(s / cell) + 1 for s in spans.tolist())


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.floats(1e-3, 1e6), min_size=1, max_size=3),
    st.floats(1e-9, 1e3),
)
def test_a_box_has_cubic_cells_and_the_cap_applies_to_their_product(halves, rho) -> None:
    h = np.array(halves)
    cell, shape = grid_shape(h, rho)
    assert cell >= rho and int(np.prod(shape)) <= MAX_GRID_TOTAL
    # the cells before the border cell span the box along each axis (up to rounding)
    assert np.all((shape - 1) * cell >= 2 * h * (1 - 1e-9))
    if cell > rho:
        # capped: the smallest cell that fits, no cell a little finer does
        assert _product(2 * h, cell * (1 - 1e-9)) > MAX_GRID_TOTAL
    else:
        assert shape.tolist() == [math.ceil(2 * x / rho) + 1 for x in h]  # rho itself fits


def test_a_box_table_has_its_own_cells_along_each_axis_and_stays_exact() -> None:
    table = QTable(rho=1.0, half_size=(25.0, 10.0), center=(3.0, -2.0))
    assert table.shape.tolist() == [51, 21] and table.head.size == 51 * 21
    np.testing.assert_array_equal(table.origin, [-22.0, -12.0])
    flat = QTable(rho=1e-3, half_size=(600.0, 600.0, 6.0), dim=3, n_actions=26)
    assert flat.shape.tolist() == [701, 701, 8] and flat.head.size <= MAX_GRID_TOTAL
    # the cube of 600 would get max_grid_cells(3) = 160 cells a side: 7.5 units each
    assert flat.cell < 2 * 600.0 / max_grid_cells(3)
    rng = np.random.default_rng(7)
    for t, spread in ((table, np.array([27.0, 12.0])), (flat, np.array([610.0, 610.0, 7.0]))):
        pts = rng.uniform(-1, 1, (300, t.dim)) * spread + (0 if t is flat else np.array([3.0, -2.0]))
        pts = np.concatenate([pts, pts[:40] + rng.normal(0, 0.4 * t.rho, (40, t.dim))])
        ref: list[np.ndarray] = []
        for p in pts:
            k = t.lookup_or_add(p)
            d = [float(np.linalg.norm(p - q)) for q in ref]
            if not d or min(d) > t.rho:
                assert k == len(ref)
                ref.append(p)
            else:
                assert math.isclose(d[k], min(d), rel_tol=0, abs_tol=1e-12)
        np.testing.assert_array_equal(t.state_positions, np.array(ref))
        back = QTable.from_arrays(t.rho, t.half_sizes, t.init_value, **t.arrays(), center=t.center)
        assert back.shape.tolist() == t.shape.tolist()
        for p in rng.uniform(-1.2, 1.2, (50, t.dim)) * spread:
            dist = np.linalg.norm(t.state_positions - p, axis=1)
            assert back.nearest(p)[0] == t.nearest(p)[0] and math.isclose(
                t.nearest(p)[1], dist.min(), rel_tol=1e-12
            )


@pytest.mark.parametrize(
    "value", [(25.0,), (25.0, 10.0, 5.0), (25.0, 0.0), (25.0, math.inf), (25.0, True), ("1", 2.0)]
)
def test_bad_half_sizes_are_config_errors(value) -> None:
    with pytest.raises(ConfigError, match="half_size"):
        QTable(rho=1.0, half_size=value)
    with pytest.raises(ConfigError, match="half_sizes"):
        grid_shape(np.array([1.0, 2.0, 3.0, 4.0]), 1.0)
