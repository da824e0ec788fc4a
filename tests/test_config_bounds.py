"""Config bounds (every field has an upper bound), strict config JSON, and the learner's memory estimate."""

from __future__ import annotations

import dataclasses
import os
import re
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import dbnoil
from dbnoil import config as C
from dbnoil.config import Config, load_config, parse_config
from dbnoil.errors import ConfigError
from dbnoil.learner.memory import (
    check_learner_memory,
    estimate_learner_memory,
    machine_memory_limit,
)

REPO = Path(__file__).resolve().parents[1]

NUMERIC_FIELDS = [
    (section, f.name)
    for section, cls in C._SECTIONS.items()
    for f in dataclasses.fields(cls)
    if isinstance(getattr(cls(), f.name), (int, float, tuple)) or f.name == "utility_k"
]


def update(section: str, name: str, value: object) -> Config:
    if isinstance(getattr(getattr(Config(), section), name), tuple):
        value = [value, value]
    return Config().with_updates(**{section: {name: value}})


def test_every_numeric_field_is_listed():
    assert len(NUMERIC_FIELDS) >= 40
    assert ("world", "max_steps") in NUMERIC_FIELDS and ("learner", "cost_scale") in NUMERIC_FIELDS


@pytest.mark.parametrize(("section", "name"), NUMERIC_FIELDS)
@pytest.mark.parametrize(
    "value",
    [10**400, -(10**400), 10**5000 - 1, 1e300, -1e300, 2**64],
    ids=["int-beyond-float", "neg-int-beyond-float", "5000-digits", "1e300", "-1e300", "2^64"],
)
def test_every_field_has_an_upper_bound(section, name, value):
    """Huge ints in float fields, 5000-digit ints, 1e300: a short ConfigError naming the field."""
    with pytest.raises(ConfigError) as info:
        update(section, name, value)
    message = str(info.value)
    assert f"{section}.{name}" in message
    assert len(message) < 400


@pytest.mark.parametrize(
    ("section", "name", "top"),
    [
        ("world", "max_steps", C.MAX_STEPS),
        ("gng", "max_nodes", C.MAX_NODES),
        ("gng", "passes", C.MAX_PASSES),
        ("learner", "qstar_max_nodes", C.MAX_NODES),
        ("learner", "epsilon_decay_episodes", C.MAX_COUNT),
        ("experiment", "n_demonstrations", C.MAX_DEMONSTRATIONS),
        ("experiment", "test_seed", C.MAX_SEED),
    ],
)
def test_integer_maxima_are_inclusive(section, name, top):
    assert getattr(getattr(update(section, name, top), section), name) == top
    with pytest.raises(ConfigError, match=f"{section}.{name} must be an integer in"):
        update(section, name, top + 1)


@pytest.mark.parametrize(
    ("updates", "words"),
    [
        ({"learner": {"cost_scale": 1e-300}}, "learner.cost_scale"),
        ({"world": {"start_radius": [0, 1e300]}}, "world.start_radius[1]"),
        ({"teacher": {"min_start_separation": 1e308}}, "teacher.min_start_separation"),
        ({"gng": {"max_nodes": 10**12}}, "gng.max_nodes"),
        ({"gng": {"passes": 10**12}}, "gng.passes"),
        ({"world": {"max_steps": 1_000_000_000}}, "world.max_steps"),
        ({"world": {"dt": 1e-300}}, "world.dt"),
        ({"world": {"arena_half_size": 1e7}}, "world.arena_half_size"),
        ({"experiment": {"irl_cell": 1e-3}}, "IRL cells"),
    ],
)
def test_the_issue_values_are_config_errors(updates, words):
    with pytest.raises(ConfigError, match=words.replace("[", r"\[").replace("]", r"\]")):
        Config().with_updates(**updates)


FLOAT_FIELDS = [
    (section, f.name)
    for section, cls in C._SECTIONS.items()
    for f in dataclasses.fields(cls)
    if isinstance(getattr(cls(), f.name), float) or f.name == "utility_k"
]


@pytest.mark.parametrize(("section", "name"), FLOAT_FIELDS)
@pytest.mark.parametrize("value", [5e-324, 1e-310, 1e-200, 1e-160, 1e-30])
def test_tiny_positive_values_are_accepted_or_config_errors(section, name, value):
    """Denormal and tiny values: a Config and its memory estimate, or a ConfigError naming
    the field; never an OverflowError or a ZeroDivisionError."""
    try:
        cfg = update(section, name, value)
    except ConfigError as exc:  # the field's bound, or a check between fields
        assert f"{section}." in str(exc) or "IRL cells" in str(exc)
        return
    try:
        check_learner_memory(cfg, 100)
    except ConfigError as exc:  # the estimate refuses the run
        assert "needs an estimated" in str(exc)


def test_every_field_declares_its_bound_once():
    """Every field of every section carries a Bound, and the one checker applies it."""
    for cls in C._SECTIONS.values():
        for f in dataclasses.fields(cls):
            assert isinstance(f.metadata.get("bound"), C.Bound), (cls.__name__, f.name)
    bound = {f.name: f.metadata["bound"] for f in dataclasses.fields(C.WorldConfig)}["dt"]
    assert bound == C.Positive(C.MAX_DT, minimum=C.MIN_DT)
    with pytest.raises(ConfigError, match=r"world\.dt must be a finite number in \[1e-06"):
        C.WorldConfig(dt=0.0)


def test_the_issue_values_as_a_config_file(tmp_path):
    path = tmp_path / "c.json"
    path.write_text('{"learner": {"cost_scale": 1e-300}}')
    with pytest.raises(ConfigError, match="cost_scale") as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_defaults_and_moderate_values_still_pass():
    cfg = Config().with_updates(
        world={"max_steps": 5000, "arena_half_size": 1000.0, "dt": 0.01},
        learner={"cost_scale": 1e-3, "rho": 0.5},
        experiment={"irl_cell": 2.0},
    )
    assert Config.from_dict(cfg.to_dict()) == cfg
    assert Config() == Config.from_dict(Config().to_dict())


def test_float_fields_accept_integers_within_range():
    assert Config().with_updates(world={"arena_half_size": 30}).world.arena_half_size == 30.0


# ----------------------------------------------------------------- strict JSON
def test_duplicate_keys_are_refused_at_both_levels(tmp_path):
    with pytest.raises(ConfigError, match="duplicate key 'world'"):
        parse_config('{"world": {}, "world": {"dt": 0.25}}')
    path = tmp_path / "c.json"
    path.write_text('{"world": {"dt": 0.25, "dt": 0.5}}')
    with pytest.raises(ConfigError, match="duplicate key 'dt'") as info:
        load_config(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('{"world": {"dt": NaN}}', "non-finite"),
        ('{"world": {"max_steps": ' + "1" * 5000 + "}}", "digits"),
        ('{"world": {"dt": 1e999}}', "out of range"),
        ("[1, 2]", "must be a JSON object"),
        ('{"world": {"dt": 0.25}', "not valid JSON"),
    ],
)
def test_bad_config_json(text, words):
    with pytest.raises(ConfigError, match=words):
        parse_config(text)


def test_load_config_reads_only_regular_files(tmp_path):
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="FIFO"):
        load_config(fifo)
    with pytest.raises(ConfigError, match="directory"):
        load_config(tmp_path)
    link = tmp_path / "zero.json"
    link.symlink_to("/dev/zero")
    with pytest.raises(ConfigError, match="character device"):
        load_config(link)
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "missing.json")
    path = tmp_path / "ok.json"
    path.write_text('{"teacher": {"beta": 3}}')
    assert load_config(path).teacher.beta == 3.0


# ----------------------------------------------------------------- memory estimate
def test_estimate_grows_with_steps_and_episodes():
    small = estimate_learner_memory(Config(), 100)
    assert estimate_learner_memory(Config(), 1000).total > small.total
    longer = Config().with_updates(world={"max_steps": 2000})
    assert estimate_learner_memory(longer, 100).total > small.total
    assert set(small.parts) >= {"episode buffers", "Q-table", "state-action pairs", "Q*"}
    assert small.total == sum(small.parts.values())


def test_estimate_parts_match_the_documented_formulas():
    cfg = Config().with_updates(world={"max_steps": 300}, learner={"qstar_episodes": 10})
    est = estimate_learner_memory(cfg, 50, n_starts=7)
    T = 300
    assert est.parts["episode buffers"] == 113 * T + 16
    assert est.parts["state-action pairs"] == 2 * 33 * 50 * T
    assert est.parts["training log"] == 400 * 50
    n = cfg.learner.qstar_max_nodes
    assert est.parts["Q*"] == 10 * T * (32 + 8 * cfg.gng.passes) + 8 * n * n + 64 * n
    assert est.parts["evaluation"] == 7 * (24 * T + 16)


def test_check_refuses_with_the_estimate_and_the_limit():
    cfg = Config().with_updates(world={"max_steps": C.MAX_STEPS})
    with pytest.raises(ConfigError) as info:
        check_learner_memory(cfg, 1_000_000, limit=8 * 2**30)
    message = str(info.value)
    assert "needs an estimated" in message and "8.0 GiB available" in message
    assert "TiB" in message  # the estimate itself
    assert check_learner_memory(Config(), 10, limit=2**30).total < 2**30


def test_machine_limit_honours_the_environment(monkeypatch):
    monkeypatch.setenv("DBNOIL_MEMORY_LIMIT", str(50 * 2**20))
    assert machine_memory_limit() == (50 * 2**20, "DBNOIL_MEMORY_LIMIT")
    with pytest.raises(ConfigError, match="available"):
        check_learner_memory(Config(), 4000)
    monkeypatch.setenv("DBNOIL_MEMORY_LIMIT", "lots")
    with pytest.raises(ConfigError, match="DBNOIL_MEMORY_LIMIT"):
        machine_memory_limit()
    monkeypatch.delenv("DBNOIL_MEMORY_LIMIT")
    limit, source = machine_memory_limit()
    assert limit > 2**27 and source


def test_estimate_bounds_the_real_peak_of_a_training_run(tmp_path):
    """The traced peak of training, Q* and saving stays below the estimate."""
    expert = dbnoil.ExpertDBN.load(REPO / "models" / "expert_default.npz")
    cfg = Config().with_updates(
        world={"max_steps": 300}, learner={"qstar_episodes": 10, "qstar_max_nodes": 8},
        gng={"passes": 2},
    )  # fmt: skip
    learner = dbnoil.OILLearner(expert, config=cfg, seed=0)
    # compile the loops and import what Q* and saving use outside the measurement
    learner.learn(1)
    learner.build_qstar(0)
    learner.save(tmp_path / "warm.npz")
    episodes = 15
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    learner.learn(episodes - 1)
    learner.build_qstar(0)
    learner.save(tmp_path / "l.npz")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    est = estimate_learner_memory(cfg, episodes, expert=expert)
    assert est.parts["expert"] > 0
    assert peak - base <= est.total, (peak - base, str(est))
    assert np.isfinite(est.total)


def test_estimate_bounds_the_real_peak_in_three_dimensions(tmp_path):
    """The same bound for a learner in 3-D (26 actions, a 3^3-cell grid search)."""
    rng = np.random.default_rng(0)
    means = np.concatenate([rng.uniform(-15, 15, (4, 3)), rng.normal(0, 1, (4, 3))], axis=1)
    expert = dbnoil.ExpertDBN.from_parameters(means, np.stack([np.eye(6)] * 4), np.eye(4))
    cfg = Config().with_updates(
        world={"dim": 3, "max_steps": 200}, learner={"qstar_episodes": 5, "qstar_max_nodes": 6},
        gng={"passes": 2},
    )  # fmt: skip
    learner = dbnoil.OILLearner(expert, config=cfg, seed=0)
    learner.learn(1)
    learner.build_qstar(0)
    learner.save(tmp_path / "warm.npz")
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    learner.learn(9)
    learner.build_qstar(0)
    learner.save(tmp_path / "l.npz")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    est = estimate_learner_memory(cfg, 10, expert=expert)
    assert peak - base <= est.total, (peak - base, str(est))
    assert est.total > estimate_learner_memory(Config(), 10, expert=expert).total


# ----------------------------------------------------------------- a box per axis
BOX = {"dim": 3, "arena_half_size": [600.0, 570.0, 6.5], "start_radius": [0.0, 5.0]}


def test_the_arena_is_one_number_a_cube_or_one_per_axis_a_box(tmp_path):
    box = C.WorldConfig(**BOX)
    assert box.arena_half_size == (600.0, 570.0, 6.5) and not box.is_cube
    assert box.half_sizes.tolist() == [600.0, 570.0, 6.5]
    assert box.half_sizes.dtype == np.float64 and not box.half_sizes.flags.writeable
    cube = C.WorldConfig()
    assert cube.is_cube and cube.arena_half_size == 25.0 and cube.half_sizes.tolist() == [25.0, 25.0]
    # one arena, one spelling: equal numbers are the cube, numpy arrays are read as lists
    assert C.WorldConfig(arena_half_size=[25, 25]) == cube
    assert type(C.WorldConfig(arena_half_size=np.array([25.0, 25.0])).arena_half_size) is float
    assert C.WorldConfig(**{**BOX, "arena_half_size": np.array(BOX["arena_half_size"])}) == box
    # saved and read back: to_dict, JSON text, a config file
    cfg = Config(world=box)
    assert cfg.to_dict()["world"]["arena_half_size"] == [600.0, 570.0, 6.5]
    assert Config.from_dict(cfg.to_dict()) == cfg
    path = tmp_path / "box.json"
    path.write_text('{"world": {"dim": 3, "arena_half_size": [600, 570, 6.5], "start_radius": [0, 5]}}')
    assert load_config(path) == cfg
    assert parse_config('{"world": {"arena_half_size": 30}}').world.half_sizes.tolist() == [30.0, 30.0]


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ([600.0, 570.0], "or 3 numbers (a box, one per axis: world.dim = 3), got 2"),
        ([1.0, 2.0, 3.0, 4.0], "or 3 numbers"),
        ([600.0, -1.0, 6.5], "world.arena_half_size[1]"),
        ([600.0, 570.0, 0.0], "world.arena_half_size[2]"),
        ([600.0, 1e7, 6.5], "world.arena_half_size[1]"),
        ([600.0, float("nan"), 6.5], "world.arena_half_size[1]"),
        ([True, 570.0, 6.5], "world.arena_half_size[0]"),
        (["600", 570.0, 6.5], "world.arena_half_size[0]"),
        ([], "or 3 numbers"),
        (1e7, "world.arena_half_size"),
    ],
)
def test_a_bad_box_is_a_config_error_naming_the_axis(value, words):
    with pytest.raises(ConfigError, match=re.escape(words)):
        C.WorldConfig(**{**BOX, "arena_half_size": value})
    with pytest.raises(ConfigError, match=r"world\.arena_half_size"):
        Config().with_updates(world={**BOX, "arena_half_size": value})


def test_a_box_holds_its_goals_and_starts_along_each_axis():
    flat = {"arena_half_size": [25.0, 5.0], "start_radius": [2.0, 4.0]}
    assert C.WorldConfig(**flat, goal=(20.0, 0.0)).goal == (20.0, 0.0)  # inside along x
    with pytest.raises(ConfigError, match=r"world\.goal must lie inside"):
        C.WorldConfig(**flat, goal=(0.0, 6.0))  # inside the cube of 25, not the box
    with pytest.raises(ConfigError, match=r"world\.extra_goals must lie inside"):
        C.WorldConfig(**flat, extra_goals=[(0.0, -5.0)])
    with pytest.raises(ConfigError, match="start_points must lie inside"):
        C.WorldConfig(**flat, start_points=[(0.0, 5.5)])
    # the farthest corner of the box (25, 5) is 25.5 from the goal: a shell beyond is empty
    with pytest.raises(ConfigError, match=r"farthest corner is 25\.5"):
        C.WorldConfig(arena_half_size=[25.0, 5.0], start_radius=(25.6, 30.0))


def test_the_irl_grid_bound_applies_to_the_product_of_the_cells_along_x_and_y():
    assert C.irl_grid_sides(C.WorldConfig(arena_half_size=[1000.0, 10.0]), 1.5) == (1334, 14)
    box = Config().with_updates(
        world={"arena_half_size": [1000.0, 10.0], "start_radius": [0.0, 5.0]},
        experiment={"irl_cell": 1.5},
    )
    assert box.experiment.irl_cell == 1.5  # 1334 x 14 cells, where the cube of 1000 has 1334^2
    with pytest.raises(ConfigError, match=r"into 1334 x 1334 = 1,779,556 IRL cells"):
        Config().with_updates(
            world={"arena_half_size": 1000.0, "start_radius": [0.0, 5.0]},
            experiment={"irl_cell": 1.5},
        )


def test_the_memory_estimate_counts_the_q_tables_box_of_cells():
    from dbnoil.learner.qtable import QTable

    rho = 0.01  # the cube's grid is capped (2049^2 cells), the box's is not (5001 x 501)
    box = Config().with_updates(
        world={"arena_half_size": [25.0, 2.5], "start_radius": [0.0, 2.0]}, learner={"rho": rho}
    )
    cube = Config().with_updates(learner={"rho": rho})
    grids = {
        "box": QTable(rho=rho, half_size=(25.0, 2.5)).head.nbytes,
        "cube": QTable(rho=rho, half_size=25.0).head.nbytes,
    }
    assert grids == {"box": 8 * 5001 * 501, "cube": 8 * 2049**2}
    table = {n: estimate_learner_memory(c, 10).parts["Q-table"] for n, c in (("box", box), ("cube", cube))}
    saved = table["cube"] - table["box"]
    assert saved == grids["cube"] - grids["box"]  # the same columns, the grid index differs
