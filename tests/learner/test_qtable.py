"""The Q-table's grid index: bounded in memory for any rho, exact for every rho."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.errors import ConfigError
from dbnoil.learner.qtable import MAX_GRID_CELLS, QTable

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


@settings(max_examples=40, deadline=None)
@given(
    points=st.lists(st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)), min_size=1, max_size=60),
    rho=st.sampled_from([1e-300, 1e-6, 0.002, 0.01, 0.03, 0.1]),
    corner=st.sampled_from([(0.0, 0.0), (24.9, 24.9), (-24.95, 10.0)]),
)
def test_states_are_added_exactly_beyond_rho_on_a_capped_grid(points, rho, corner) -> None:
    """Around the grid's cap (cell 50/2048 = 0.024) and at the arena's border cells."""
    table = QTable(rho=rho, half_size=25.0)
    check_against_brute_force(table, np.array(points) + np.array(corner))


def test_nearest_and_round_trip_with_a_capped_grid() -> None:
    rng = np.random.default_rng(4)
    table = QTable(rho=1e-3, half_size=25.0, capacity=16)
    for p in rng.uniform(-1, 1, (400, 2)):
        table.lookup_or_add(p)
    back = QTable.from_arrays(1e-3, 25.0, 1 / 8, **table.arrays())
    for p in np.concatenate([rng.uniform(-1.2, 1.2, (100, 2)), rng.uniform(-30, 30, (50, 2))]):
        d = np.linalg.norm(table.state_positions - p, axis=1)
        k, dist = table.nearest(p)
        assert math.isclose(dist, d.min(), abs_tol=1e-12)
        assert back.nearest(p) == (k, dist)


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
