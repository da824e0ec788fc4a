"""The learner file format (OILLearner.save / load): round trips, crafted files, fuzzing;
and what the learner records in it (Q*'s activation, the logged returns)."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dbnoil.learner.file_format  # noqa: F401  (registers the learner format)
from dbnoil._core.persistence import RESERVED_KEYS, read_container, write_container
from dbnoil.config import Config
from dbnoil.errors import ModelFormatError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.oil import OILLearner, RewardSpec
from dbnoil.learner.qtable import DIRECTIONS

REPO = Path(__file__).resolve().parents[2]
EPISODES = 50
Q_LEARNING = RewardSpec(kind="sparse", update="q_learning", outcome_rewards=(0, 1, 0, -1), name="Q")


# ----------------------------------------------------------------------------- helpers
def train(expert: ExpertDBN, reward: RewardSpec | None = None, *, seed: int = 0, **cfg: Any):
    config = Config().with_updates(learner=cfg) if cfg else None
    return OILLearner(expert, config, seed=seed, reward=reward).learn(EPISODES)


def grid_reward() -> RewardSpec:
    rng = np.random.default_rng(3)
    return RewardSpec(
        kind="grid",
        update="q_learning",
        grid=rng.uniform(-1, 0, 12 * 10),
        grid_origin=(-24.0, -20.0),
        grid_cell=4.0,
        grid_shape=(12, 10),
        outcome_rewards=(-0.01, 1.0, -0.5, -1.0),
        scale=2.0,
        shift=0.1,
        name="grid",
    )


@pytest.fixture(scope="module")
def files(expert: ExpertDBN, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Valid files: probabilistic with Q*, without Q*, Q-learning with Q*, a grid reward."""
    root = tmp_path_factory.mktemp("learners")
    out = {}
    oil = train(expert)
    out["plain"] = root / "plain.npz"
    oil.save(out["plain"])
    oil.build_qstar(seed=0)
    out["oil"] = root / "oil.npz"
    oil.save(out["oil"])
    q = train(expert, Q_LEARNING, seed=1)
    q.build_qstar(seed=0)
    out["q"] = root / "q.npz"
    q.save(out["q"])
    g = train(expert, grid_reward(), seed=2)
    out["grid"] = root / "grid.npz"
    g.save(out["grid"])
    return out


@pytest.fixture(scope="module")
def contents(files: dict[str, Path]) -> dict[str, tuple[dict, dict]]:
    """Each valid file's header (container keys removed) and arrays."""
    out = {}
    for key, path in files.items():
        header, arrays = read_container(path, "learner")
        out[key] = ({k: v for k, v in header.items() if k not in RESERVED_KEYS}, arrays)
    return out


def craft(
    contents: dict[str, tuple[dict, dict]],
    base: str,
    path: Path,
    fn: Callable[[dict, dict], Any],
) -> Path:
    """Write a copy of ``base`` modified by ``fn(header, arrays)``, with valid digests."""
    header, arrays = contents[base]
    header = copy.deepcopy(header)
    arrays = {k: v.copy() for k, v in arrays.items()}
    fn(header, arrays)
    write_container(path, "learner", header, arrays)
    return path


def expect_error(path: Path, *fragments: str) -> str:
    with pytest.raises(ModelFormatError) as info:
        OILLearner.load(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def assert_same_learner(a: OILLearner, b: OILLearner) -> None:
    assert a.expert.equals(b.expert)
    assert a.config == b.config and a.reward == b.reward
    if a.reward.grid is not None:
        np.testing.assert_array_equal(a.reward.grid, b.reward.grid)
    assert (a.episode, a.seed) == (b.episode, b.seed)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    np.testing.assert_array_equal(a.q_table, b.q_table)
    np.testing.assert_array_equal(a.state_positions, b.state_positions)
    np.testing.assert_array_equal(a.table.visit_counts, b.table.visit_counts)
    for x, y in zip(a.pairs(), b.pairs(), strict=True):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.pair_clusters(), b.pair_clusters())
    assert len(a.log) == len(b.log)
    for col in a.log.columns:
        if col != "wall_time":  # not stored in learner files
            np.testing.assert_array_equal(a.log[col], b.log[col])
    assert a.equals(b) and b.equals(a)
    assert (a.qstar is None) == (b.qstar is None)
    if a.qstar is not None:
        for k, v in a.qstar.arrays().items():
            np.testing.assert_array_equal(v, b.qstar.arrays()[k])


def valid_rows(learner: OILLearner) -> bool:
    q = learner.q_table
    if not np.all(np.isfinite(q)):
        return False
    if learner.reward.update == "probabilistic":
        return bool(np.all(q >= 0) and np.allclose(q.sum(axis=1), 1.0, rtol=0, atol=1e-9))
    return True


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("reward", [None, Q_LEARNING], ids=["probabilistic", "q_learning"])
@pytest.mark.parametrize("with_qstar", [False, True], ids=["no_qstar", "qstar"])
def test_round_trip(expert, tmp_path, reward, with_qstar) -> None:
    lrn = OILLearner(expert, seed=4, reward=reward).learn(40)
    if with_qstar:
        lrn.build_qstar(seed=1)
    path = tmp_path / "learner.npz"
    lrn.save(path)
    back = OILLearner.load(path)
    assert_same_learner(lrn, back)
    assert valid_rows(back)
    # saving the loaded learner gives the same bytes
    again = tmp_path / "again.npz"
    back.save(again)
    assert again.read_bytes() == path.read_bytes()
    # and training continues exactly as it would have
    lrn.learn(5)
    back.learn(5)
    np.testing.assert_array_equal(lrn.q_table, back.q_table)
    for col in ("outcome", "n_actions", "return", "n_states"):
        np.testing.assert_array_equal(lrn.log[col], back.log[col])


def test_round_trip_grid_reward(files, expert) -> None:
    back = OILLearner.load(files["grid"])
    assert back.reward == grid_reward()
    np.testing.assert_array_equal(back.reward.grid, grid_reward().grid)
    assert np.all(np.isfinite(back.log["return"]))


def test_q_learning_values_may_be_negative(files) -> None:
    back = OILLearner.load(files["q"])
    assert back.reward.update == "q_learning"
    assert (back.q_table < 0).any()  # the outside reward is -1


# ----------------------------------------------------------------------------- crafted files
def _set(name: str, fn: Callable[[np.ndarray], np.ndarray]) -> Callable[[dict, dict], None]:
    def edit(header: dict, arrays: dict) -> None:
        arrays[name] = fn(arrays[name])

    return edit


def _item(name: str, index: Any, value: Any) -> Callable[[dict, dict], None]:
    def edit(header: dict, arrays: dict) -> None:
        arr = arrays[name].copy()
        arr[index] = value
        arrays[name] = arr

    return edit


def _head(key: str, value: Any) -> Callable[[dict, dict], None]:
    def edit(header: dict, arrays: dict) -> None:
        target = header
        *path, last = key.split(".")
        for k in path:
            target = target[k]
        target[last] = value

    return edit


def _drop(*keys: str) -> Callable[[dict, dict], None]:
    def edit(header: dict, arrays: dict) -> None:
        for k in keys:
            if k in arrays:
                del arrays[k]
            else:
                del header[k]

    return edit


def _swap_first_two_episodes(header: dict, arrays: dict) -> None:
    ep = arrays["pairs/episodes"].copy()
    i = int(np.flatnonzero(ep == 1)[0])
    ep[i - 1], ep[i] = ep[i], ep[i - 1]
    arrays["pairs/episodes"] = ep


def _move_a_pair(header: dict, arrays: dict) -> None:
    ep = arrays["pairs/episodes"].copy()
    ep[int(np.flatnonzero(ep == 1)[0])] = 0  # still sorted, but episode 0 gains a pair
    arrays["pairs/episodes"] = ep


def _row_off(name: str, factor: float) -> Callable[[dict, dict], None]:
    def edit(header: dict, arrays: dict) -> None:
        v = arrays[name].copy()
        v[0] *= factor
        arrays[name] = v

    return edit


def _negative_row(name: str) -> Callable[[dict, dict], None]:
    def edit(header: dict, arrays: dict) -> None:
        v = arrays[name].copy()
        v[0] = 0.0
        v[0, 0], v[0, 1] = -0.25, 1.25  # still sums to 1
        arrays[name] = v

    return edit


def _last_pair_episode(header: dict, arrays: dict) -> None:
    ep = arrays["pairs/episodes"].copy()
    ep[-1] = header["episode"]
    arrays["pairs/episodes"] = ep


def _n_states_beyond_table(header: dict, arrays: dict) -> None:
    ns = arrays["log/n_states"].copy()
    ns[-1] = arrays["q/states"].shape[0] + 1
    arrays["log/n_states"] = ns


def _cost_nan_with_actions(header: dict, arrays: dict) -> None:
    # a NaN cost is allowed only where an episode took no action; this one took some
    arrays["log/p_dot"] = arrays["log/p_dot"].copy()
    arrays["log/p_dot"][0] = np.nan


def _drop_reward_name(header: dict, arrays: dict) -> None:
    del header["reward"]["name"]


def _grid_for_sparse(header: dict, arrays: dict) -> None:
    arrays["reward/grid"] = np.zeros(1)


def _unknown_array(header: dict, arrays: dict) -> None:
    arrays["log/extra"] = np.zeros(EPISODES)
    arrays["foo/bar"] = np.zeros(3)


CASES: list[tuple[str, str, Callable[[dict, dict], None], tuple[str, ...]]] = [
    # ---- header keys and their types
    ("missing key", "oil", _drop("rng_state"), ("lacks", "rng_state")),
    ("unknown key", "oil", _head("extra", 1), ("unknown key", "extra")),
    ("episode str", "oil", _head("episode", "50"), ("episode must be an integer",)),
    ("episode negative", "oil", _head("episode", -1), ("episode must be an integer",)),
    ("episode bool", "oil", _head("episode", True), ("episode must be an integer",)),
    ("episode short", "oil", _head("episode", EPISODES - 1), ("'log/episode'", "n = 49")),
    ("has_qstar yes", "oil", _head("has_qstar", "yes"), ("has_qstar must be true or false",)),
    ("has_qstar 1", "oil", _head("has_qstar", 1), ("has_qstar must be true or false",)),
    ("has_qstar false", "oil", _head("has_qstar", False), ("unexpected array", "qstar/")),
    ("has_qstar true", "plain", _head("has_qstar", True), ("missing array", "qstar/centers")),
    ("seed str", "oil", _head("seed", "x"), ("seed must be an integer >= 0 or null",)),
    ("seed negative", "oil", _head("seed", -3), ("seed must be",)),
    ("seed float", "oil", _head("seed", 1.5), ("seed must be",)),
    ("seed bool", "oil", _head("seed", False), ("seed must be",)),
    ("expert not object", "oil", _head("expert", [1]), ("expert must be an object",)),
    ("expert dt", "oil", _head("expert.dt", -1.0), ("dt must be a positive number",)),
    ("config not object", "oil", _head("config", "cfg"), ("config must be an object",)),
    ("config rho", "oil", _head("config.learner.rho", -1.0), ("invalid configuration", "rho")),
    ("config rho str", "oil", _head("config.learner.rho", "3"), ("invalid configuration",)),
    ("config section", "oil", _head("config.bogus", {}), ("invalid configuration",)),
    ("config field", "oil", _head("config.learner.bogus", 1), ("invalid configuration",)),
    ("rng not object", "oil", _head("rng_state", 7), ("rng_state",)),
    ("rng generator", "oil", _head("rng_state.bit_generator", "MT19937"), ("PCG64",)),
    ("rng state str", "oil", _head("rng_state.state.state", "1"), ("state.state",)),
    ("rng state big", "oil", _head("rng_state.state.state", 2**129), ("state.state",)),
    ("rng inc even", "oil", _head("rng_state.state.inc", 2), ("odd",)),
    ("rng has_uint32", "oil", _head("rng_state.has_uint32", 2), ("has_uint32",)),
    ("rng uinteger", "oil", _head("rng_state.uinteger", -1), ("uinteger",)),
    ("rng keys", "oil", _head("rng_state.extra", 0), ("rng_state", "exactly the keys")),
    # ---- the reward
    ("reward not object", "oil", _head("reward", None), ("reward must be an object",)),
    ("reward kind", "oil", _head("reward.kind", "other"), ("invalid reward", "kind")),
    ("reward update", "oil", _head("reward.update", "sarsa"), ("invalid reward", "update")),
    ("reward scale str", "oil", _head("reward.scale", "x"), ("invalid reward", "scale")),
    ("reward shift bool", "oil", _head("reward.shift", True), ("invalid reward", "shift")),
    ("reward outcome len", "q", _head("reward.outcome_rewards", [0, 1]), ("outcome_rewards",)),
    ("reward outcome str", "q", _head("reward.outcome_rewards", "abcd"), ("outcome_rewards",)),
    ("reward name", "oil", _head("reward.name", 3), ("invalid reward", "name")),
    ("reward cell", "oil", _head("reward.grid_cell", 0), ("grid_cell must be a finite number > 0",)),
    ("reward shape", "oil", _head("reward.grid_shape", [0, 1]), ("grid_shape",)),
    ("reward key missing", "oil", _drop_reward_name, ("missing key(s) ['name']",)),
    ("reward key unknown", "oil", _head("reward.extra", 1), ("unknown key(s) ['extra']",)),
    ("sparse probabilistic", "q", _head("reward.update", "probabilistic"), ("probabilistic",)),
    ("imitation scaled out", "oil", _head("reward.scale", 2.0), ("needs rewards in [0, 1]",)),
    ("grid kind no grid", "oil", _head("reward.kind", "grid"), ("missing array", "reward/grid")),
    ("grid for sparse", "q", _grid_for_sparse, ("unexpected array", "reward/grid")),
    ("grid size", "grid", _set("reward/grid", lambda a: a[:-1]), ("grid_shape",)),
    ("grid nan", "grid", _item("reward/grid", 3, np.nan), ("grid must be finite",)),
    ("grid 2-D", "grid", _set("reward/grid", lambda a: a.reshape(12, 10)), ("reward/grid",)),
    ("grid int", "grid", _set("reward/grid", lambda a: a.astype(np.int64)), ("floating dtype",)),
    # ---- array names and dtypes
    ("unknown array", "oil", _unknown_array, ("not part of the learner format", "foo/bar")),
    ("missing array", "oil", _drop("q/visits"), ("missing array", "q/visits")),
    ("missing log column", "oil", _drop("log/epsilon"), ("missing array", "log/epsilon")),
    ("visits float", "oil", _set("q/visits", lambda a: a.astype(float)), ("'q/visits'", "integer")),
    ("actions bool", "oil", _set("pairs/actions", lambda a: a > 3), ("'pairs/actions'", "integer")),
    ("actions float", "oil", _set("pairs/actions", lambda a: a.astype(np.float32)), ("integer",)),
    ("distance int", "oil", _set("log/final_distance", lambda a: a.astype(np.int64)), ("floating",)),
    ("outcome float", "oil", _set("log/outcome", lambda a: a.astype(float)), ("log/outcome",)),
    ("values int", "oil", _set("q/values", lambda a: a.astype(np.int64)), ("'q/values'",)),
    ("centers int", "oil", _set("qstar/centers", lambda a: a.astype(int)), ("'qstar/centers'",)),
    ("labels float", "oil", _set("qstar/labels", lambda a: a.astype(float)), ("'qstar/labels'",)),
    (
        "visits uint64 huge",
        "oil",
        _set("q/visits", lambda a: np.full(a.shape, 2**64 - 1, dtype=np.uint64)),
        ("int64 range",),
    ),
    # ---- the log
    ("log 2-D", "oil", _set("log/p_dot", lambda a: np.stack([a, a], 1)), ("'log/p_dot'", "(n,)")),
    ("log short", "oil", _set("log/epsilon", lambda a: a[:-1]), ("'log/epsilon'", "n = 50")),
    (
        "n_states nan",
        "oil",
        _set("log/n_states", lambda a: np.where(np.arange(a.size) == 3, np.nan, a)),
        ("wrong dtype", "log/n_states", "integer"),
    ),
    ("n_states zero", "oil", _item("log/n_states", 0, 0), ("log/n_states", ">= 1")),
    ("n_states decrease", "oil", _item("log/n_states", -1, 1), ("log/n_states", "non-decreasing")),
    ("n_states beyond", "oil", _n_states_beyond_table, ("log/n_states", "Q-table has")),
    ("episode order", "oil", _item("log/episode", [0, 1], [1, 0]), ("log/episode", "in order")),
    ("outcome zero", "oil", _item("log/outcome", 2, 0), ("outcome code",)),
    ("outcome five", "oil", _item("log/outcome", 2, 5), ("outcome code",)),
    ("n_actions negative", "oil", _item("log/n_actions", 1, -1), ("log/n_actions", ">= 0")),
    ("n_actions too many", "oil", _item("log/n_actions", 1, 10**6), ("max_steps",)),
    ("epsilon nan", "oil", _item("log/epsilon", 4, np.nan), ("log/epsilon", "[0, 1]")),
    ("epsilon big", "oil", _item("log/epsilon", 4, 1.5), ("log/epsilon", "[0, 1]")),
    ("r_hat nan", "oil", _item("log/r_hat", 4, np.nan), ("log/r_hat", "NaN only")),
    ("p_dot nan", "oil", _cost_nan_with_actions, ("log/p_dot",)),
    ("p_ddot big", "oil", _item("log/p_ddot", 4, 2.0), ("log/p_ddot", "[0, 1]")),
    ("return inf", "oil", _item("log/return", 4, np.inf), ("log/return", "infinite")),
    ("return nan", "oil", _item("log/return", 4, np.nan), ("log/return", "imitation")),
    ("distance neg", "oil", _item("log/final_distance", 4, -1.0), ("log/final_distance",)),
    # ---- the Q-table
    ("q negative", "oil", _negative_row("q/values"), ("q/values", "non-negative")),
    ("q not summing", "oil", _row_off("q/values", 2.0), ("q/values", "sum to 1")),
    ("q slightly off", "oil", _row_off("q/values", 1 + 1e-7), ("q/values", "sum to 1")),
    ("q nan", "oil", _item("q/values", (0, 0), np.nan), ("q/values", "non-finite")),
    ("q learning nan", "q", _item("q/values", (0, 0), np.nan), ("q/values", "non-finite")),
    ("q learning inf", "q", _item("q/values", (1, 2), -np.inf), ("q/values", "non-finite")),
    ("states nan", "oil", _item("q/states", (0, 1), np.nan), ("q/states", "non-finite")),
    ("states 3 cols", "oil", _set("q/states", lambda a: np.c_[a, a[:, :1]]), ("'q/states'",)),
    ("values short", "oil", _set("q/values", lambda a: a[:-1]), ("'q/values'", "S = ")),
    ("values 7", "oil", _set("q/values", lambda a: a[:, :7]), ("'q/values'", "(S, A)", "A = 8")),
    ("visits negative", "oil", _item("q/visits", 0, -1), ("q/visits", ">= 0")),
    ("states far", "oil", _item("q/states", (0, 1), 1e300), ("q/states", "arena")),
    # ---- the pairs
    ("action 9", "oil", _item("pairs/actions", 5, 9), ("pairs/actions", "0..7")),
    ("action -1", "oil", _item("pairs/actions", 5, -1), ("pairs/actions", "0..7")),
    ("pair episode beyond", "oil", _last_pair_episode, ("pairs/episodes", "[0, 50)")),
    ("pair episode negative", "oil", _item("pairs/episodes", 0, -1), ("pairs/episodes",)),
    ("pair episodes order", "oil", _swap_first_two_episodes, ("non-decreasing",)),
    ("pair count", "oil", _move_a_pair, ("log/n_actions",)),
    ("pair positions nan", "oil", _item("pairs/positions", (3, 0), np.nan), ("non-finite",)),
    ("pair positions far", "oil", _item("pairs/positions", (3, 0), -30.0), ("arena",)),
    ("pair positions 3", "oil", _set("pairs/positions", lambda a: np.c_[a, a[:, 0]]), ("(N, d)", "d = 2")),
    ("pair actions short", "oil", _set("pairs/actions", lambda a: a[:-1]), ("'pairs/actions'",)),
    # ---- Q*
    ("qstar values shape", "oil", _set("qstar/values", lambda a: a[:, :7]), ("'qstar/values'",)),
    ("qstar centers 3", "oil", _set("qstar/centers", lambda a: np.c_[a, a[:, 0]]), ("centers",)),
    ("qstar means short", "oil", _set("qstar/mean_actions", lambda a: a[:-1]), ("K = ",)),
    ("qstar tm shape", "oil", _set("qstar/transition_matrix", lambda a: a[:, :-1]), ("(K, K)",)),
    ("qstar counts short", "oil", _set("qstar/counts", lambda a: a[:-1]), ("'qstar/counts'",)),
    ("qstar labels 2-D", "oil", _set("qstar/labels", lambda a: a[:, None]), ("'qstar/labels'",)),
    ("qstar edges 3", "oil", _set("qstar/edges", lambda a: np.c_[a, a[:, 0]]), ("(E, 2)",)),
    ("qstar first 1-D", "oil", _set("qstar/first_episode", lambda a: a[None]), ("expected ()",)),
    ("qstar values off", "oil", _row_off("qstar/values", 0.5), ("qstar/values", "sum to 1")),
    ("qstar values neg", "oil", _negative_row("qstar/values"), ("qstar/values",)),
    ("qstar tm off", "oil", _row_off("qstar/transition_matrix", 3.0), ("transition_matrix",)),
    ("qstar tm neg", "oil", _negative_row("qstar/transition_matrix"), ("transition_matrix",)),
    ("qstar centers nan", "oil", _item("qstar/centers", (0, 0), np.nan), ("finite",)),
    ("qstar centers far", "oil", _item("qstar/centers", (0, 0), 26.0), ("centers", "arena")),
    ("qstar label big", "oil", _item("qstar/labels", 0, 10**6), ("qstar/labels", "[0, ")),
    ("qstar label neg", "oil", _item("qstar/labels", 0, -1), ("qstar/labels",)),
    ("qstar labels short", "oil", _set("qstar/labels", lambda a: a[:-1]), ("labels", "pairs")),
    ("qstar counts off", "oil", _item("qstar/counts", 0, 10**6), ("qstar/counts",)),
    ("qstar edge big", "oil", _item("qstar/edges", (0, 1), 10**6), ("qstar/edges",)),
    ("qstar first big", "oil", _set("qstar/first_episode", lambda a: a + 10**6), ("first_ep",)),
    ("qstar first neg", "oil", _set("qstar/first_episode", lambda a: a - 1), ("first_ep",)),
    ("qstar first float", "oil", _set("qstar/first_episode", lambda a: a * 1.0), ("first_ep",)),
]


@pytest.mark.parametrize(("name", "base", "edit", "fragments"), CASES, ids=[c[0] for c in CASES])
def test_crafted_file_is_refused(contents, tmp_path, name, base, edit, fragments) -> None:
    path = craft(contents, base, tmp_path / "crafted.npz", edit)
    expect_error(path, *fragments)


def test_crafted_edits_start_from_valid_files(contents, tmp_path) -> None:
    """The unmodified contents, rewritten, load (so each refusal above is its edit's)."""
    for base in contents:
        path = craft(contents, base, tmp_path / f"{base}.npz", lambda h, a: None)
        assert valid_rows(OILLearner.load(path))


def test_other_file_kinds_and_broken_files(files, tmp_path) -> None:
    expect_error(REPO / "models" / "expert_default.npz", "wrong format", "dbnoil-expert")
    expect_error(tmp_path / "none.npz", "no such file")
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    expect_error(empty, "empty")


def test_training_log_from_arrays_refuses_bad_columns(files) -> None:
    from dbnoil.learner.oil import TrainingLog

    good = OILLearner.load(files["oil"]).log.to_arrays()
    assert len(TrainingLog.from_arrays(good)) == EPISODES
    for column, value in (
        ("p_dot", np.stack([good["p_dot"]] * 2, axis=1)),
        ("n_states", good["n_states"].astype(float)),
        ("epsilon", good["epsilon"][:-1]),
        ("outcome", np.zeros(EPISODES, dtype=np.int8)),
    ):
        with pytest.raises(ModelFormatError, match=column):
            TrainingLog.from_arrays({**good, column: value})
    with pytest.raises(ModelFormatError, match="missing"):
        TrainingLog.from_arrays({k: v for k, v in good.items() if k != "epsilon"})
    untimed = TrainingLog.from_arrays({k: v for k, v in good.items() if k != "wall_time"})
    assert np.isnan(untimed["wall_time"]).all()  # not recorded, as in a learner file


def test_reward_spec_validates_its_values() -> None:
    from dbnoil.errors import ConfigError

    with pytest.raises(ConfigError, match=r"\[0, 1\]"):
        RewardSpec(kind="distance", update="probabilistic")  # rewards in [-1, 1]
    ok = RewardSpec(kind="distance", update="probabilistic", scale=0.5, shift=0.5)
    assert ok.reward_bounds() == (0.0, 1.0)
    for bad in (
        {"scale": float("nan")},
        {"shift": "1"},
        {"outcome_rewards": (0, 1, 2)},
        {"grid_cell": 0.0},
        {"grid_shape": (0, 3)},
        {"name": None},
    ):
        with pytest.raises(ConfigError):
            RewardSpec(update="q_learning", **bad)


# ----------------------------------------------------------------------------- fuzzing
def _load_or_format_error(path: Path) -> str:
    try:
        learner = OILLearner.load(path)
    except ModelFormatError as exc:
        assert str(path) in str(exc)
        return "error"
    assert valid_rows(learner)
    assert len(learner.log) == learner.episode
    return "loaded"


def test_truncation_at_many_positions(files, tmp_path) -> None:
    data = files["oil"].read_bytes()
    n = len(data)
    edges = {0, 1, 2, 3, 4, 30, n - 1, n - 2, n - 21, n - 22, n - 23}
    positions = set(range(0, n, max(1, n // 200))) | edges
    target = tmp_path / "cut.npz"
    for cut in sorted(p for p in positions if 0 <= p < n):
        target.write_bytes(data[:cut])
        with pytest.raises(ModelFormatError) as info:
            OILLearner.load(target)
        assert str(target) in str(info.value)


def test_random_byte_flips(files, tmp_path) -> None:
    data = files["oil"].read_bytes()
    rng = np.random.default_rng(20240602)
    target = tmp_path / "flipped.npz"
    outcomes = {"error": 0, "loaded": 0}
    for _ in range(300):
        buf = bytearray(data)
        for pos in rng.integers(0, len(buf), size=int(rng.integers(1, 4))):
            buf[pos] ^= int(rng.integers(1, 256))
        target.write_bytes(bytes(buf))
        outcomes[_load_or_format_error(target)] += 1
    assert outcomes["error"] > 200


_WILD = [np.nan, np.inf, -np.inf, -1, 0, 1, 7, 8, 9, 0.5, -0.5, 1.5, 1e300, -(2**40), 2**40]


def test_random_content_edits_with_valid_digests(contents, tmp_path) -> None:
    """Array elements and header values replaced at random, digests kept valid."""
    rng = np.random.default_rng(11)
    target = tmp_path / "edited.npz"
    outcomes = {"error": 0, "loaded": 0}
    json_wild: list[Any] = [None, True, -1, 0, 1, 2.5, "x", [], {}, [1, 2], 2**70]
    for i in range(200):
        base = ("oil", "q", "plain", "grid")[i % 4]

        def edit(header: dict, arrays: dict) -> None:
            if rng.random() < 0.75:
                names = sorted(k for k in arrays if not k.startswith("expert/") and arrays[k].size)
                name = names[int(rng.integers(len(names)))]
                arr = arrays[name].copy()
                value = _WILD[int(rng.integers(len(_WILD)))]
                if arr.dtype.kind in "iu":
                    if not math.isfinite(value) or value != int(value):
                        value = int(rng.integers(-3, 12))
                    info = np.iinfo(arr.dtype)
                    value = int(min(max(value, info.min), info.max))
                arr.flat[int(rng.integers(arr.size))] = value
                arrays[name] = arr
            else:
                key = sorted(header)[int(rng.integers(len(header)))]
                target_dict = header
                while (
                    isinstance(target_dict[key], dict) and target_dict[key] and rng.random() < 0.7
                ):
                    target_dict = target_dict[key]
                    key = sorted(target_dict)[int(rng.integers(len(target_dict)))]
                target_dict[key] = json_wild[int(rng.integers(len(json_wild)))]

        craft(contents, base, target, edit)
        outcomes[_load_or_format_error(target)] += 1
    assert outcomes["error"] > 100


# ----------------------------------------------------------------------------- Q*'s activation
def _spy(learner: OILLearner) -> list[tuple[int, int, Any]]:
    """Record every episode the learner runs: (outcome, n, output buffers)."""
    records: list[tuple[int, int, Any]] = []
    run = learner._run

    def spy(*args: Any) -> tuple[int, int, Any]:
        outcome, n, out = run(*args)
        records.append((outcome, n, type(out)(*(v.copy() for v in out))))
        return outcome, n, out

    learner._run = spy  # type: ignore[method-assign]
    return records


@pytest.mark.parametrize("activation", ["generalized_state", "position"])
def test_qstar_velocities_use_the_kernels_activated_clusters(
    expert, monkeypatch, activation
) -> None:
    from dbnoil.expert import gng

    cfg = Config().with_updates(learner={"activation": activation})
    lrn = OILLearner(expert, cfg, seed=3)
    records = _spy(lrn)
    # a callback keeps learn() on its one-episode-per-call path, through the spied _run
    # (the batched path gives the same bits: tests/learner/test_episode.py)
    lrn.learn(30, callback=lambda _learner, _row: None)
    kernel_m = np.concatenate([out.clusters[:n] for _, n, out in records])
    kernel_act = np.concatenate([out.actions[:n] for _, n, out in records])
    seen: list[np.ndarray] = []
    fit = gng.GNGU.fit

    def spy_fit(self: Any, X: np.ndarray, *args: Any, **kwargs: Any) -> Any:
        seen.append(np.array(X, copy=True))
        return fit(self, X, *args, **kwargs)

    monkeypatch.setattr(gng.GNGU, "fit", spy_fit)
    lrn.build_qstar(seed=0, last_episodes=None)
    (X,) = seen
    pos, act, _ = lrn.pairs()
    np.testing.assert_array_equal(act, kernel_act)
    np.testing.assert_array_equal(X[:, :2], pos)
    speeds = lrn.costs.speeds[kernel_m]
    np.testing.assert_array_equal(X[:, 2:4], speeds[:, None] * DIRECTIONS[kernel_act])
    np.testing.assert_allclose(np.linalg.norm(X[:, 2:4], axis=1), speeds, rtol=1e-12)
    # the episode's first step sees zero velocity: so do the others only by chance
    zero_velocity = lrn.costs.activated(np.column_stack([pos, np.zeros_like(pos)]))
    if activation == "generalized_state":
        assert (zero_velocity != kernel_m).any()  # the old reconstruction was wrong here
    else:
        np.testing.assert_array_equal(zero_velocity, kernel_m)

    # the learner keeps the kernel's clusters; nothing is reconstructed
    np.testing.assert_array_equal(lrn.pair_clusters(), kernel_m)


# ----------------------------------------------------------------------------- logged returns
def _independent_return(
    learner: OILLearner, outcome: int, n: int, out: Any
) -> float:
    """The episode's sum of rewards, from its trajectory, in plain Python."""
    r = learner.reward
    w = learner.config.world
    pos = out.positions[: n + 1]
    total = 0.0
    for t in range(n):
        step_outcome = outcome if t == n - 1 else 0
        if r.kind == "imitation":
            col = {"global": 2, "action": 0, "state": 1}[learner.config.learner.policy]
            base = 1.0 - float(out.costs[t, col])
        elif r.kind == "sparse":
            base = r.outcome_rewards[step_outcome]
        elif r.kind == "distance":
            d0 = math.dist(pos[t], w.goal)
            d1 = math.dist(pos[t + 1], w.goal)
            length = math.dist(pos[t], pos[t + 1])
            base = (d0 - d1) / length if length > 0 else 0.0
            base += r.outcome_rewards[step_outcome]
        elif r.kind == "potential":
            # gamma * phi(s') - phi(s), phi = -(distance - goal radius) / unit
            phi0 = -(math.dist(pos[t], w.goal) - w.goal_radius) / r.unit
            phi1 = -(math.dist(pos[t + 1], w.goal) - w.goal_radius) / r.unit
            base = r.discount * phi1 - phi0 + r.outcome_rewards[step_outcome]
        else:
            gx, gy = r.grid_shape
            x, y = pos[t + 1]
            cx = min(max(math.floor((x - r.grid_origin[0]) / r.grid_cell), 0), gx - 1)
            cy = min(max(math.floor((y - r.grid_origin[1]) / r.grid_cell), 0), gy - 1)
            base = float(r.grid[cx * gy + cy]) + r.outcome_rewards[step_outcome]
        total += r.scale * base + r.shift
    return total


REWARDS = {
    "imitation": RewardSpec(scale=0.5, shift=0.25),
    "sparse": RewardSpec(
        kind="sparse", update="q_learning", outcome_rewards=(-0.01, 1, 0, -1), scale=3.0
    ),
    "distance": RewardSpec(
        kind="distance",
        update="q_learning",
        outcome_rewards=(-0.01, 1.0, -0.5, -1.0),
        scale=2.0,
        shift=-0.1,
    ),
    "grid": grid_reward(),
    "potential": RewardSpec(
        kind="potential",
        update="q_learning",
        outcome_rewards=(0.0, 1.0, 0.0, -1.0),
        discount=0.8,
        unit=0.7,
        shift=0.05,
    ),
}


@pytest.mark.parametrize("kind", sorted(REWARDS))
def test_logged_return_equals_the_trajectorys_rewards(expert, kind) -> None:
    reward = REWARDS[kind]
    # eta = 1 and gamma = 0: a Q-learning update leaves Q[s, a] = r, the kernel's reward
    updates = {"eta": 1.0, "gamma": 0.0} if reward.update == "q_learning" else {}
    cfg = Config().with_updates(learner=updates, world={"max_steps": 60}) if updates else None
    lrn = OILLearner(expert, cfg, seed=5, reward=reward)
    records = _spy(lrn)
    tables: list[np.ndarray] = []
    lrn.learn(12, callback=lambda lr, row: tables.append(lr.table.values.copy()))
    logged = lrn.log["return"]
    assert np.all(np.isfinite(logged))
    for i, (outcome, n, out) in enumerate(records):
        assert math.isclose(
            logged[i], _independent_return(lrn, outcome, n, out), rel_tol=1e-9, abs_tol=1e-9
        ), (kind, i)
        if reward.update == "q_learning":
            rewards = out.rewards[:n]
            last = {}
            for t in range(n):  # the last time each (state, action) was updated
                last[(int(out.states[t]), int(out.actions[t]))] = t
            for (k, a), t in last.items():
                assert math.isclose(tables[i][k, a], rewards[t], rel_tol=1e-12, abs_tol=1e-12)


def test_format_version_1_files_are_migrated(files, contents, tmp_path, monkeypatch) -> None:
    """A version 1 file (wall times stored, no pair clusters) loads as the same learner."""
    from dbnoil._core import persistence

    header, arrays = contents["oil"]
    v1 = {k: v for k, v in arrays.items() if k != "pairs/clusters"}
    v1["log/wall_time"] = np.full(EPISODES, 0.01)
    path = tmp_path / "v1.npz"
    monkeypatch.setitem(persistence._FORMAT_VERSIONS, "learner", 1)
    write_container(path, "learner", header, v1)
    monkeypatch.undo()
    old = OILLearner.load(path)
    new = OILLearner.load(files["oil"])
    np.testing.assert_array_equal(old.pair_clusters(), new.pair_clusters())
    assert old.equals(new)
    cfg = dict(header["config"])
    cfg["learner"] = {**cfg["learner"], "activation": "generalized_state"}
    monkeypatch.setitem(persistence._FORMAT_VERSIONS, "learner", 1)
    write_container(path, "learner", {**header, "config": cfg}, v1)
    monkeypatch.undo()
    with pytest.raises(ModelFormatError, match="cannot be migrated"):
        OILLearner.load(path)
