"""The IRL grid in a world with obstacles: cells wholly inside a disk are failing terminals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbnoil.baselines.grid_mdp import GridMDP, check_cell_paths, demonstrations_to_cells
from dbnoil.baselines.irl import backward_pass, maxent_irl
from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.world.scenarios import scenario_config
from dbnoil.world.teacher import simulate_demonstrations


def test_blocked_cells_are_those_wholly_inside_a_disk() -> None:
    world = WorldConfig(obstacles=[(8.0, 0.0, 3.0)])
    mdp = GridMDP.from_world(world, 2.0)
    centres = mdp.cell_centers()
    brute = []
    for c, (x, y) in enumerate(centres):  # all four corners within the disk
        corners = [(x + sx, y + sy) for sx in (-1, 1) for sy in (-1, 1)]
        if all(math.hypot(cx - 8.0, cy) <= 3.0 for cx, cy in corners):
            brute.append(c)
    assert list(mdp.blocked_cells) == brute == [412]  # the cell [7, 9] x [-1, 1] only
    wide = GridMDP.from_world(WorldConfig(obstacles=[(8.0, 0.0, 4.5)]), 2.0)
    assert len(wide.blocked_cells) == 9  # the 3 x 3 block centred on (8, 0): corners within 4.24
    assert not mdp.valid[mdp.blocked_mask].any()
    assert GridMDP.from_world(WorldConfig(), 2.0).blocked_cells == ()


def test_the_maxent_policy_never_enters_a_blocked_cell() -> None:
    mdp = GridMDP(shape=(5, 5), cell=1.0, goal_cells=(12,), blocked_cells=(7, 17))
    values, policy = backward_pass(mdp, np.zeros(mdp.n_cells), horizon=12)
    assert np.all(values[:-1, [7, 17]] == -np.inf)
    into = (mdp.next_state == 7) & mdp.valid
    for t in range(12):  # from every cell that can still reach the goal, never into 7
        live = np.isfinite(values[t]) & ~mdp.goal_mask
        assert np.all(policy[t][live[:, None] & into] == 0.0)
        assert np.allclose(policy[t][live].sum(axis=1), 1.0)
    assert np.all(np.isfinite(values[0, [0, 24]]))  # the corners still reach the goal


def test_a_path_cannot_go_on_from_a_blocked_cell() -> None:
    mdp = GridMDP(shape=(5, 5), cell=1.0, goal_cells=(12,), blocked_cells=(7,))
    assert not mdp.is_legal(7, 12)
    with pytest.raises(DataFormatError, match="blocked cell"):
        check_cell_paths(mdp, [np.array([2, 7, 12])])
    with pytest.raises(ConfigError, match="both a goal and blocked"):
        GridMDP(shape=(5, 5), cell=1.0, goal_cells=(12,), blocked_cells=(12,))


def test_irl_in_the_obstacle_scenario_keeps_the_demonstrations_off_the_blocked_cells() -> None:
    cfg = scenario_config("obstacle", Config())
    mdp = GridMDP.from_world(cfg.world, cfg.experiment.irl_cell)
    demos = simulate_demonstrations(20, seed=3, config=cfg)
    paths = demonstrations_to_cells(demos, mdp)
    assert mdp.blocked_cells and not any(mdp.blocked_mask[p].any() for p in paths)
    result = maxent_irl(mdp, paths, iterations=20)
    assert np.all(np.isfinite(result.reward))
    assert np.all(result.expected_visitation[list(mdp.blocked_cells)] == 0.0)
