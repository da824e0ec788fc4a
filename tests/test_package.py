"""The package as a whole: cheap, silent import; the console command; the config object."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dbnoil
from dbnoil._core.bounds import Numbers
from dbnoil.config import (
    Config,
    ExperimentConfig,
    FilterConfig,
    GNGUConfig,
    LearnerConfig,
    TeacherConfig,
    VocabularyConfig,
    WorldConfig,
)
from dbnoil.errors import ConfigError

HEAVY = ("matplotlib", "pgmpy", "numba", "scipy.stats", "torch", "pandas")


def test_import_is_silent_cheap_and_light() -> None:
    """Cheap means light: no heavy dependency is imported (the time itself is measured
    where timings belong, not asserted in a test on a shared machine)."""
    code = (
        "import sys, json; import dbnoil; "
        f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.count("\n") == 1 and out.stderr == ""  # prints nothing itself
    loaded = json.loads(out.stdout)
    assert loaded == [], f"import dbnoil pulled in {loaded}"


def test_environment_is_registered() -> None:
    import gymnasium

    assert "dbnoil/GoalTracking-v0" in gymnasium.registry


def test_the_flat_layout_paths_still_import_with_a_deprecation_warning() -> None:
    """dbnoil 0.1's module paths give the moved module itself, warning once per path."""
    code = (
        "import warnings, sys; warnings.simplefilter('error', DeprecationWarning)\n"
        "import dbnoil\n"
        "from dbnoil._core.compat import MOVED_MODULES\n"
        "import importlib\n"
        "for old, new in MOVED_MODULES.items():\n"
        "    try:\n"
        "        importlib.import_module(old)\n"
        "    except DeprecationWarning as w:\n"
        "        assert new in str(w), (old, w)\n"
        "    else:\n"
        "        raise SystemExit(f'{old}: no warning')\n"
        "warnings.simplefilter('ignore')\n"
        "for old, new in MOVED_MODULES.items():\n"
        "    assert importlib.import_module(old) is importlib.import_module(new), old\n"
        "from dbnoil.gng import GNGU\n"
        "from dbnoil.expert.gng import GNGU as G2\n"
        "assert GNGU is G2\n"
        "from dbnoil.learner import OILLearner, default_config, train_learner\n"
        "from dbnoil.world import GoalTrackingEnv, sample_starts\n"
        "from dbnoil.world import LearnerActionsEnv\n"
        "from dbnoil.learner.environment import LearnerActionsEnv as L2\n"
        "assert LearnerActionsEnv is L2\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout == "ok\n", out.stderr


def test_subpackage_exports_resolve() -> None:
    import importlib

    for pkg in ("data", "world", "evaluation", "expert", "learner", "baselines", "experiments"):
        module = importlib.import_module(f"dbnoil.{pkg}")
        for name in module.__all__:
            assert getattr(module, name) is not None, (pkg, name)
            assert name in dir(module)
        with pytest.raises(AttributeError):
            module.no_such_name  # noqa: B018


def test_public_names_resolve() -> None:
    for name in dbnoil.__all__:
        assert getattr(dbnoil, name) is not None
    with pytest.raises(AttributeError):
        dbnoil.no_such_name  # noqa: B018


def test_config_round_trip_and_validation() -> None:
    cfg = Config().with_updates(world={"goal": [1.0, 2.0]}, gng={"utility_k": None})
    assert Config.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ConfigError, match="unknown field"):
        Config().with_updates(world={"size": 3})
    with pytest.raises(ConfigError, match="unknown config section"):
        Config.from_dict({"wrld": {}})
    with pytest.raises(ConfigError, match="lam must not exceed"):
        Config().with_updates(teacher={"lam": 3.0, "beta": 2.0})
    with pytest.raises(ConfigError, match="dt"):
        Config().with_updates(world={"dt": 0})
    with pytest.raises(ConfigError, match="eps_b"):
        Config().with_updates(gng={"eps_b": 2.0})
    with pytest.raises(ConfigError, match="features"):
        Config().with_updates(vocabulary={"features": "positions"})


# ------------------------------------------------------------------ config value types
SECTIONS = {
    "world": WorldConfig,
    "teacher": TeacherConfig,
    "filter": FilterConfig,
    "gng": GNGUConfig,
    "vocabulary": VocabularyConfig,
    "learner": LearnerConfig,
    "experiment": ExperimentConfig,
}
NAN, INF = math.nan, math.inf
NOT_NUMBERS = ["x", "0.5", "", True, False, [1.0], (1.0,), {"v": 1.0}, b"1", 1j]
BAD_FLOATS = [*NOT_NUMBERS, NAN, INF, -INF]
BAD_INTS = [*BAD_FLOATS, 2.0, 1.5, "3"]
BAD_PAIRS = ["ab", "1,2", 3.0, True, [1.0], [1.0, 2.0, 3.0], ["a", 1.0], [True, 0.0],
             [NAN, 0.0], [0.0, INF], [None, 0.0], {"x": 1.0, "y": 2.0}]  # fmt: skip
BAD_CHOICES = [3, True, ["global"], ("global",), "", "nope", b"global"]


def _kind(section_cls: type, name: str) -> str:
    """``float``, ``int``, ``tuple`` or ``Literal`` (``X | None`` is ``X``)."""
    annotation = {f.name: f.type for f in dataclasses.fields(section_cls)}[name]
    return str(annotation).replace(" ", "").removesuffix("|None").split("[")[0]


def _bad_cases() -> list:
    cases = []
    for section, section_cls in SECTIONS.items():
        for f in dataclasses.fields(section_cls):
            kind = str(f.type).replace(" ", "")
            if kind.startswith("Literal"):
                bad = BAD_CHOICES
            elif isinstance(f.metadata.get("bound"), Numbers):  # 0 to n numbers
                bad = ["x", 5, [1.0, "a"], [math.nan], [1.0] * (f.metadata["bound"].max_count + 1)]
            elif kind.startswith("tuple"):
                bad = BAD_PAIRS
            elif kind.startswith("int"):
                bad = BAD_INTS
            else:
                assert kind.startswith("float"), (section, f.name, kind)
                bad = BAD_FLOATS
            if "None" not in kind:
                bad = [*bad, None]
            cases += [pytest.param(section, f.name, v, id=f"{section}.{f.name}={v!r}") for v in bad]
    return cases


@pytest.mark.parametrize(("section", "name", "value"), _bad_cases())
def test_every_config_field_rejects_values_of_the_wrong_type(section, name, value) -> None:
    """Strings, bools, NaN, inf, None, sequences: a ConfigError naming section.field."""
    where = re.escape(f"{section}.{name}")
    with pytest.raises(ConfigError, match=where):
        SECTIONS[section](**{name: value})
    with pytest.raises(ConfigError, match=where):
        Config().with_updates(**{section: {name: value}})
    jsonable = list(value) if isinstance(value, tuple) else value
    with pytest.raises(ConfigError, match=where):
        Config.from_dict({section: {name: jsonable}})


@settings(max_examples=150, deadline=None)
@given(
    section=st.sampled_from(sorted(SECTIONS)),
    data=st.data(),
    value=st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(10**20), 10**20),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=5),
        st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=2)), max_size=3),
        st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    ),
)
def test_any_config_value_is_accepted_or_a_config_error(section, data, value) -> None:
    """Nothing a config file holds gets past as a TypeError, a ValueError or a coercion."""
    name = data.draw(st.sampled_from([f.name for f in dataclasses.fields(SECTIONS[section])]))
    try:
        cfg = Config.from_dict({section: {name: value}})
    except ConfigError as exc:
        assert f"{section}." in str(exc)
        return
    got = getattr(getattr(cfg, section), name)
    kind = _kind(SECTIONS[section], name)
    if got is None:
        assert value is None
    elif kind == "tuple":
        assert isinstance(got, tuple) and all(type(v) is float and math.isfinite(v) for v in got)
    elif kind == "int":
        assert type(got) is int and type(value) is int and got == value
    elif kind == "float":
        assert type(got) is float and math.isfinite(got) and not isinstance(value, bool)
        assert got == float(value)
    else:
        assert kind == "Literal" and isinstance(got, str) and got == value


def test_config_numbers_are_normalised_and_bools_refused() -> None:
    import numpy as np

    w = WorldConfig(
        dt=1, goal=np.array([1, 2]), max_steps=np.int64(50), arena_half_size=np.float32(20)
    )
    assert type(w.dt) is float and w.dt == 1.0
    assert w.goal == (1.0, 2.0) and all(type(g) is float for g in w.goal)
    assert type(w.max_steps) is int and w.max_steps == 50
    assert type(w.arena_half_size) is float
    json.dumps(Config(world=w).to_dict())  # numpy scalars would not serialise
    assert Config.from_dict({"world": {"goal": [1, 2]}}).world.goal == (1.0, 2.0)
    for kwargs in ({"max_steps": True}, {"dt": True}, {"goal": (True, False)}):
        with pytest.raises(ConfigError, match="bool"):
            WorldConfig(**kwargs)
    with pytest.raises(ConfigError, match="bool"):
        GNGUConfig(utility_k=True)
    assert GNGUConfig(utility_k=None).utility_k is None
    assert LearnerConfig(qstar_episodes=None).qstar_episodes is None
    with pytest.raises(ConfigError, match=r"learner\.qstar_episodes.*or None"):
        LearnerConfig(qstar_episodes=0)


def test_config_sections_and_mappings_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"Config\.world must be a WorldConfig"):
        Config(world={"dt": 0.5})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"Config\.learner must be a LearnerConfig"):
        Config(learner=WorldConfig())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="'world' must be a mapping"):
        Config.from_dict({"world": [["dt", 0.5]]})
    with pytest.raises(ConfigError, match="must be a mapping"):
        Config.from_dict([("world", {})])  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown field"):
        Config().with_updates(world={1: 2, "size": 3})  # mixed key types still one message
    with pytest.raises(ConfigError, match="unknown config section"):
        Config.from_dict({1: {}, "wrld": {}})
    with pytest.raises(ConfigError, match=r"world\.goal must lie inside the arena"):
        Config.from_dict({"world": {"goal": [30, 0]}})
    with pytest.raises(ConfigError, match=r"learner\.epsilon_end must not exceed"):
        Config.from_dict({"learner": {"epsilon_start": 0.1, "epsilon_end": 0.5}})


def test_seeding_helper() -> None:
    import numpy as np

    from dbnoil._core.seeding import as_generator, spawn

    a, b = as_generator(5).random(3), as_generator(5).random(3)
    np.testing.assert_array_equal(a, b)
    g = np.random.default_rng(1)
    assert as_generator(g) is g
    with pytest.raises(ConfigError):
        as_generator(-1)
    with pytest.raises(ConfigError):
        as_generator("seed")  # type: ignore[arg-type]
    s1, s2 = spawn(3, 2)
    assert not np.array_equal(s1.random(4), s2.random(4))


def test_atomic_write_leaves_old_file_on_failure(tmp_path) -> None:
    from dbnoil._core.atomic import atomic_write

    target = tmp_path / "f.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_write(target) as fh:
        fh.write(b"half")
        raise RuntimeError("crash")
    assert target.read_bytes() == b"old"
    assert list(tmp_path.iterdir()) == [target]
    with atomic_write(target) as fh:
        fh.write(b"new")
    assert target.read_bytes() == b"new"
