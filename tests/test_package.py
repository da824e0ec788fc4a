"""The package as a whole: cheap, silent import; the console command; the config object."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import dbnoil
from dbnoil.config import Config
from dbnoil.errors import ConfigError

HEAVY = ("matplotlib", "pgmpy", "numba", "scipy.stats", "torch", "pandas")


def test_import_is_silent_cheap_and_light() -> None:
    code = (
        "import time, sys, json; t = time.perf_counter(); import dbnoil; "
        "dt = time.perf_counter() - t; "
        f"print(json.dumps([dt, [m for m in {HEAVY!r} if m in sys.modules]]))"
    )
    times = []
    for _ in range(3):
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        )
        assert out.stderr == ""
        dt, loaded = json.loads(out.stdout)
        assert loaded == [], f"import dbnoil pulled in {loaded}"
        times.append(dt)
    assert min(times) < 0.5


def test_environment_is_registered() -> None:
    import gymnasium

    assert "dbnoil/GoalTracking-v0" in gymnasium.registry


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


def test_seeding_helper() -> None:
    import numpy as np

    from dbnoil.seeding import as_generator, spawn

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
    from dbnoil.atomic import atomic_write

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
