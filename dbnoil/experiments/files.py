"""The files of a reproduction's ``--out`` directory: validated readers, the lock, worker lifetime.

A reproduction (:func:`dbnoil.experiments.reproduction.reproduce`) keeps its state in its
output directory, and resumes from it. Every file it reads back goes through a
reader here, which reads only regular files within a size limit
(:mod:`dbnoil._core.safe_reading`), parses strict JSON (unique keys, finite numbers) and
checks every key and type, so that a damaged file gives one
:class:`~dbnoil.errors.DataFormatError` naming it (a ``config.json`` with a bad
value: :class:`~dbnoil.errors.ConfigError`), and :func:`check_reproduction_files`
checks them all *before* any run starts:

``config.json``
    The :class:`~dbnoil.config.Config` (:func:`dbnoil.config.load_config`).
``profile.json``
    The :class:`~dbnoil.experiments.runs.Profile`: exactly its fields (``name`` str,
    ``episodes``, ``test_starts``, ``seeds`` positive ints, ``rhos`` a non-empty
    list of positive numbers, ``main_rho`` a positive number; the behaviour-cloning
    grids, added later, may be absent).
``timing.json``
    A list of objects with exactly ``runs_total``, ``runs_executed`` (ints,
    ``0 <= runs_executed <= runs_total``), ``wall_time_s`` (a number >= 0),
    ``n_jobs`` (int) and ``cores`` (int or null). It is read and rewritten only
    under the lock, atomically (:func:`append_timing`).
``irl_reward.npz``
    The IRL reward: the arrays ``grid`` (float64, ``(gx * gy,)``, finite),
    ``raw_reward`` (float64, ``(gx * gy,)``, finite) and ``meta`` (uint8, UTF-8 JSON
    with exactly ``grid_origin`` (2 numbers), ``grid_cell`` (> 0) and
    ``grid_shape`` (2 positive ints)), read with the bounds of
    :func:`dbnoil._core.safe_reading.load_npz`.
``expert.npz``
    The expert (:meth:`dbnoil.ExpertDBN.load`).
``runs/<key>.json``, ``tuning/<key>.json``
    One finished run or tuning run (:func:`read_run_result`, :func:`read_tuning_result`:
    the layouts of :mod:`dbnoil.experiments.results`); a damaged one is run again.

The lock. A reproduction holds an exclusive :func:`fcntl.flock` on ``OUT/.lock``
(:func:`dbnoil._core.locking.output_lock`: never through a symlink, never on a file
dbnoil did not write) for as long as it runs, with its PID written in the file; a
second reproduction, or a ``dbnoil train``, on the same directory refuses at once with
:class:`ReproductionBusyError` naming that PID. The kernel releases the lock when the
process ends, however it ends.

Workers. A worker process of the local (loky) backend runs :func:`watch_parent`:
a daemon thread that ends the worker within about half a second once the
reproduction's process is gone (its parent PID changes, or the PID no longer
exists), so a ``kill -9`` of the reproduction leaves no worker behind.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dbnoil._core.atomic import atomic_write, remove_in_flight_temp_files
from dbnoil._core.locking import LOCK_NAME, OutputBusyError, output_lock
from dbnoil._core.safe_reading import load_npz, parse_json, read_json_file
from dbnoil.baselines.irl import irl_reward_spec
from dbnoil.baselines.irl_rewards import check_irl_reward
from dbnoil.config import load_config
from dbnoil.errors import DataFormatError
from dbnoil.experiments.results import RunResult, RunSpec, TuningResult, TuningSpec
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.learner.rewards import RewardSpec

__all__ = [
    "LOCK_NAME",
    "ReproductionBusyError",
    "append_timing",
    "check_reproduction_files",
    "grid_reward",
    "irl_reward_file",
    "out_lock",
    "read_irl_reward",
    "read_profile",
    "read_run_result",
    "read_timing",
    "read_tuning_result",
    "watch_parent",
    "write_irl_reward",
]

PathLike = str | os.PathLike[str]

#: Largest JSON file of a reproduction (bytes).
MAX_JSON_BYTES = 16 * 2**20
#: Largest IRL reward file (bytes).
MAX_IRL_BYTES = 256 * 2**20
#: Seconds between two looks of a worker's watchdog at its parent.
WATCH_INTERVAL_S = 0.5

_PROFILE_FIELDS = (
    "name",
    "episodes",
    "test_starts",
    "seeds",
    "rhos",
    "main_rho",
    "rho_seeds",
    "variant_seeds",
    "scenarios",
    "tuning_seeds",
    "validation_starts",
    "grid_gamma",
    "grid_eta",
    "grid_cost_scale",
)
#: Profile fields added later: a profile.json without them is read with their defaults.
_PROFILE_OPTIONAL = ("grid_neighbours", "grid_width", "grid_epochs")
#: The tuning's edge growth and check, added later still (both there or neither).
_PROFILE_TUNING = ("edge_steps", "check_seeds")
#: The successive halving over the tuning seeds, added last (without it: 1, none).
_PROFILE_HALVING = ("halving",)
_TIMING_FIELDS = ("runs_total", "runs_executed", "wall_time_s", "n_jobs", "cores")
_META_FIELDS = ("grid_origin", "grid_cell", "grid_shape")


class ReproductionBusyError(OutputBusyError):
    """Another dbnoil run (a reproduction or a train) holds the same output directory."""


def _err(path: PathLike, message: str) -> DataFormatError:
    return DataFormatError(message, path=os.fspath(path))


def _json(path: PathLike, expect: type) -> Any:
    return read_json_file(path, DataFormatError, max_bytes=MAX_JSON_BYTES, expect=expect)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    if isinstance(v, int):
        return abs(v) < 2**1000  # math.isfinite would overflow
    return math.isfinite(v)


def _exact_keys(path: PathLike, obj: Mapping[str, Any], keys: tuple[str, ...], where: str) -> None:
    if set(obj) != set(keys):
        missing = [k for k in keys if k not in obj]
        extra = sorted(k for k in obj if k not in keys)
        raise _err(
            path, f"{where} must have exactly {list(keys)} (missing {missing}, extra {extra})"
        )


# ===================================================================== readers
def read_profile(path: PathLike) -> dict[str, Any]:
    """The validated fields of ``profile.json`` (``rhos`` as a tuple), for ``Profile(**fields)``."""
    data = _json(path, dict)
    # the behaviour-cloning grids, added later, are all there or none (an old profile.json)
    present = _PROFILE_OPTIONAL if any(k in data for k in _PROFILE_OPTIONAL) else ()
    tuning = _PROFILE_TUNING if any(k in data for k in _PROFILE_TUNING) else ()
    halving = _PROFILE_HALVING if "halving" in data else ()
    _exact_keys(path, data, _PROFILE_FIELDS + present + tuning + halving, "profile.json")
    if halving and (not _is_int(data["halving"]) or not 1 <= data["halving"] <= 1000):
        raise _err(path, f"profile halving must be an integer in [1, 1000], got {data['halving']!r:.40}")
    for key in tuning:
        v = data[key]
        if not _is_int(v) or not 0 <= v <= 1000:
            raise _err(path, f"profile {key} must be an integer in [0, 1000], got {v!r:.40}")
    for key in present:
        g = data[key]
        if not (isinstance(g, list) and 1 <= len(g) <= 100):
            raise _err(path, f"profile {key} must be a list of 1 to 100 integers")
        if not all(_is_int(v) and 1 <= v <= 100_000 for v in g):
            raise _err(path, f"profile {key} values must be integers in [1, 100000]")
    if not isinstance(data["name"], str) or not data["name"]:
        raise _err(path, "profile name must be a non-empty string")
    for key in (
        "episodes",
        "test_starts",
        "seeds",
        "rho_seeds",
        "variant_seeds",
        "tuning_seeds",
        "validation_starts",
    ):
        v = data[key]
        if not _is_int(v) or not 1 <= v <= 10**9:
            raise _err(path, f"profile {key} must be an integer in [1, 10^9], got {v!r:.40}")
    sc = data["scenarios"]
    if not (isinstance(sc, list) and 1 <= len(sc) <= 100 and all(isinstance(s, str) for s in sc)):
        raise _err(path, "profile scenarios must be a list of 1 to 100 names")
    for key, hi in (("grid_gamma", 1.0), ("grid_eta", 1.0), ("grid_cost_scale", 1e6)):
        g = data[key]
        if not (isinstance(g, list) and 1 <= len(g) <= 100):
            raise _err(path, f"profile {key} must be a list of 1 to 100 numbers")
        for v in g:
            if not _is_number(v) or not 0 <= v <= hi:
                raise _err(
                    path, f"profile {key} values must be numbers in [0, {hi:g}], got {v!r:.40}"
                )
    rhos = data["rhos"]
    if not isinstance(rhos, list) or not rhos or len(rhos) > 1000:
        raise _err(path, "profile rhos must be a non-empty list (at most 1,000)")
    for v in [*rhos, data["main_rho"]]:
        if not _is_number(v) or not 0 < v <= 1e6:
            raise _err(
                path, f"profile rhos and main_rho must be numbers in (0, 1e6], got {v!r:.40}"
            )
    lists = ("scenarios", "grid_gamma", "grid_eta", "grid_cost_scale", *present)
    return {
        **data,
        **{k: tuple(data[k]) for k in lists},
        "rhos": tuple(float(r) for r in rhos),
        "main_rho": float(data["main_rho"]),
    }


def read_timing(path: PathLike) -> list[dict[str, Any]]:
    """The validated entries of ``timing.json`` (an empty list when the file does not exist)."""
    if not os.path.lexists(path):
        return []
    data = _json(path, list)
    for i, entry in enumerate(data):
        where = f"timing.json entry {i}"
        if not isinstance(entry, dict):
            raise _err(path, f"{where} must be an object")
        _exact_keys(path, entry, _TIMING_FIELDS, where)
        total, done = entry["runs_total"], entry["runs_executed"]
        if not (_is_int(total) and _is_int(done) and 0 <= done <= total):
            raise _err(
                path, f"{where}: runs_executed and runs_total must be ints, 0 <= executed <= total"
            )
        if not _is_number(entry["wall_time_s"]) or entry["wall_time_s"] < 0:
            raise _err(path, f"{where}: wall_time_s must be a number >= 0")
        if not _is_int(entry["n_jobs"]):
            raise _err(path, f"{where}: n_jobs must be an integer")
        if entry["cores"] is not None and not (_is_int(entry["cores"]) and entry["cores"] >= 1):
            raise _err(path, f"{where}: cores must be a positive integer or null")
    return data


def append_timing(path: PathLike, entry: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Append ``entry`` to ``timing.json`` atomically (call under :func:`out_lock`)."""
    timings = [*read_timing(path), dict(entry)]
    with atomic_write(path, "w") as fh:
        fh.write(json.dumps(timings, indent=1) + "\n")
    read_timing(path)  # what was written reads back
    return timings


def read_irl_reward(path: PathLike) -> tuple[Any, Any, dict[str, Any]]:
    """``(grid, raw_reward, meta)`` of ``irl_reward.npz``, every array and key checked."""
    arrays = load_npz(
        path,
        DataFormatError,
        expected={"grid": (None,), "raw_reward": (None,), "meta": (None,)},
        dtypes={"grid": "<f8", "raw_reward": "<f8", "meta": "|u1"},
        max_file_bytes=MAX_IRL_BYTES,
    )
    meta = parse_json(arrays["meta"].tobytes(), DataFormatError, path=path, what="array 'meta'")
    if not isinstance(meta, dict):
        raise _err(path, "array 'meta' must hold a JSON object")
    _exact_keys(path, meta, _META_FIELDS, "meta")
    origin, cell, shape = meta["grid_origin"], meta["grid_cell"], meta["grid_shape"]
    if not (isinstance(origin, list) and len(origin) == 2 and all(map(_is_number, origin))):
        raise _err(path, "meta grid_origin must be 2 finite numbers")
    if not _is_number(cell) or not 0 < cell <= 1e6:
        raise _err(path, "meta grid_cell must be a number in (0, 1e6]")
    if not (
        isinstance(shape, list) and len(shape) == 2 and all(_is_int(n) and n >= 1 for n in shape)
    ):
        raise _err(path, "meta grid_shape must be 2 positive integers")
    n = shape[0] * shape[1]
    for name in ("grid", "raw_reward"):
        arr = arrays[name]
        if arr.shape != (n,):
            raise _err(
                path, f"array {name!r} has {arr.shape[0]} cells, grid_shape {shape} needs {n}"
            )
        if not np.all(np.isfinite(arr)):
            raise _err(path, f"array {name!r} holds non-finite values")
    return arrays["grid"], arrays["raw_reward"], meta


def write_irl_reward(path: PathLike, result: Any) -> None:
    """A learned IRL reward as ``irl_reward.npz`` (atomically): the grid the learner is
    rewarded with (:func:`~dbnoil.baselines.irl.irl_reward_spec`), the raw reward and the
    grid's geometry (``meta``)."""
    spec_r = irl_reward_spec(result)
    meta = {
        "grid_origin": list(spec_r.grid_origin),
        "grid_cell": spec_r.grid_cell,
        "grid_shape": list(spec_r.grid_shape),
    }
    with atomic_write(path, "wb") as fh:
        np.savez(
            fh,
            grid=np.asarray(spec_r.grid),
            raw_reward=np.asarray(result.raw_reward),
            meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        )


def irl_reward_file(directory: PathLike, variant: str | None) -> Path:
    """Where a world's IRL reward of ``variant`` is kept: ``irl_reward.npz`` for the
    per-cell reward the world was fitted with (``None``, ``"cells"``), else
    ``irl_reward_<variant>.npz``, written the first time a run asks for it."""
    if variant is None or variant == "cells":
        return Path(directory) / "irl_reward.npz"
    return Path(directory) / f"irl_reward_{check_irl_reward(variant)}.npz"


def grid_reward(path: PathLike) -> RewardSpec:
    """The IRL learner's reward from an ``irl_reward*.npz`` file (checked)."""
    grid, _, meta = read_irl_reward(path)
    return RewardSpec(
        kind="grid",
        update="q_learning",
        grid=grid,
        grid_origin=tuple(meta["grid_origin"]),
        grid_cell=float(meta["grid_cell"]),
        grid_shape=tuple(meta["grid_shape"]),
        name="IRL",
    )


def read_run_result(path: PathLike, spec: RunSpec | Mapping[str, Any] | None = None) -> RunResult:
    """A finished run's ``runs/<key>.json``: every key and type checked
    (:meth:`RunResult.from_dict <dbnoil.experiments.results.RunResult.from_dict>`), and its
    spec equal to ``spec`` when given.

    Raises
    ------
    DataFormatError
        Naming the file and what is wrong with it.
    """
    data = _json(path, dict)
    result = RunResult.from_dict(data, os.fspath(path))
    if spec is not None:
        want = spec.to_dict() if isinstance(spec, RunSpec) else dict(spec)
        if data["spec"] != want:
            raise _err(path, "the run's spec differs from the one planned")
    return result


def read_tuning_result(
    path: PathLike, spec: TuningSpec | Mapping[str, Any] | None = None
) -> TuningResult:
    """A tuning run's ``tuning/<key>.json``: every key and type checked, and its spec equal
    to ``spec`` when given.

    Raises
    ------
    DataFormatError
        Naming the file and what is wrong with it.
    """
    data = read_json_file(path, DataFormatError, max_bytes=2**20, expect=dict)
    result = TuningResult.from_dict(data, os.fspath(path))
    if spec is not None:
        want = spec.to_dict() if isinstance(spec, TuningSpec) else dict(spec)
        if data["spec"] != want:
            raise _err(path, "the tuning run's spec differs from the one planned")
    return result


def check_reproduction_files(out: PathLike) -> None:
    """Validate every file a resumed reproduction will read; a missing file is no error.

    Raises
    ------
    DataFormatError, ConfigError, ModelFormatError
        Naming the first damaged file, before any run starts.
    """
    outp = Path(out)
    if os.path.lexists(outp / "config.json"):
        load_config(outp / "config.json")
    if os.path.lexists(outp / "profile.json"):
        read_profile(outp / "profile.json")
    read_timing(outp / "timing.json")
    if os.path.lexists(outp / "irl_reward.npz"):
        read_irl_reward(outp / "irl_reward.npz")
    if os.path.lexists(outp / "expert.npz"):
        ExpertDBN.load(outp / "expert.npz")


# ===================================================================== the lock
def out_lock(out: PathLike) -> contextlib.AbstractContextManager[Path]:
    """Hold the exclusive lock of the output directory ``out`` (created if needed):
    :func:`dbnoil._core.locking.output_lock`, which ``dbnoil train --out`` takes too.

    Raises
    ------
    ReproductionBusyError
        Another process holds it; the message names its PID.
    """
    return output_lock(out, error_cls=ReproductionBusyError)


# ===================================================================== workers
_watched: int | None = None
_watch_lock = threading.Lock()


def _parent_gone(parent: int, first_ppid: int) -> bool:
    if first_ppid == parent:
        return os.getppid() != parent  # reparented: the parent died (no PID-reuse race)
    try:
        os.kill(parent, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False
    return False


def _end_worker() -> None:
    try:
        remove_in_flight_temp_files()
    finally:
        os._exit(1)


def watch_parent(parent: int, interval: float = WATCH_INTERVAL_S) -> bool:
    """End this (worker) process once process ``parent`` is gone; idempotent per process.

    Returns True when a watchdog was started now, False when one already runs or
    ``parent`` is this process.
    """
    global _watched
    if parent == os.getpid():
        return False
    with _watch_lock:
        if _watched is not None:
            return False
        _watched = parent
    first_ppid = os.getppid()

    def loop() -> None:
        while True:
            if _parent_gone(parent, first_ppid):
                _end_worker()
            time.sleep(interval)

    threading.Thread(target=loop, name="dbnoil-parent-watchdog", daemon=True).start()
    return True
