"""A reproduction's own files: validated readers, checks before any run, the lock, worker lifetime."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dbnoil.config import Config
from dbnoil.errors import ConfigError, DataFormatError, DbnoilError
from dbnoil.experiments.files import (
    ReproductionBusyError,
    append_timing,
    check_reproduction_files,
    out_lock,
    read_irl_reward,
    read_profile,
    read_run_result,
    read_timing,
    read_tuning_result,
)
from dbnoil.experiments.reproduction import reproduce
from dbnoil.experiments.results import RunResult, json_safe
from dbnoil.experiments.runs import Profile, plan_runs

REPO = Path(__file__).resolve().parents[2]
MICRO = Profile("micro", episodes=6, test_starts=2, seeds=1, rhos=(3.0,))
MICRO_CONFIG = Config().with_updates(experiment={"n_demonstrations": 10, "irl_iterations": 3})
SCRIPT = """
import sys
from dbnoil.config import Config
from dbnoil.experiments.runs import Profile
from dbnoil.experiments.reproduction import reproduce
prof = Profile("micro", episodes=int(sys.argv[2]), test_starts=2, seeds=1, rhos=(3.0,))
cfg = Config().with_updates(experiment={"n_demonstrations": 10, "irl_iterations": 3})
reproduce(prof, out=sys.argv[1], config=cfg, n_jobs=int(sys.argv[3]))
"""


@pytest.fixture(scope="module")
def micro(tmp_path_factory) -> Path:
    """A finished micro reproduction (copy it before changing it)."""
    out = tmp_path_factory.mktemp("micro") / "run"
    reproduce(MICRO, out=out, config=MICRO_CONFIG)
    return out


def copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ----------------------------------------------------------------- readers
def test_readers_accept_what_a_reproduction_writes(micro):
    check_reproduction_files(micro)
    prof = read_profile(micro / "profile.json")
    assert Profile(**prof) == MICRO
    (entry,) = read_timing(micro / "timing.json")
    assert entry["runs_total"] == entry["runs_executed"] == len(plan_runs(MICRO))
    grid, raw, meta = read_irl_reward(micro / "irl_reward.npz")
    with np.load(micro / "irl_reward.npz", allow_pickle=False) as z:  # the reference reader
        np.testing.assert_array_equal(grid, z["grid"])
        np.testing.assert_array_equal(raw, z["raw_reward"])
        assert meta == json.loads(z["meta"].tobytes())
    for path in sorted((micro / "runs").glob("*.json")):
        run = read_run_result(path)
        assert path.name == f"{run.key}.json" == f"{run.spec.key}.json"
        # the typed result writes back the file it was read from, byte for byte
        text = json.dumps(json_safe(run.to_dict()), indent=1) + "\n"
        assert text == path.read_text()
    for path in sorted((micro / "tuning").glob("*_seed*.json")):
        result = read_tuning_result(path)
        assert path.read_text() == json.dumps(json_safe(result.to_dict()), indent=1) + "\n"


@pytest.mark.parametrize(
    ("name", "text", "words"),
    [
        ("timing.json", "[{", "not valid JSON"),
        ("timing.json", '{"runs_total": 1}', "must hold a JSON a list"),
        ("timing.json", '[{"runs_total": 2, "runs_total": 2}]', "duplicate key"),
        (
            "timing.json",
            '[{"runs_total": 1, "runs_executed": 2, "wall_time_s": 1, "n_jobs": 1, "cores": 2}]',
            "0 <= executed <= total",
        ),
        (
            "timing.json",
            '[{"runs_total": 1, "runs_executed": 1, "wall_time_s": -1, "n_jobs": 1, "cores": 2}]',
            "wall_time_s",
        ),
        ("timing.json", '[{"runs_total": 1}]', "must have exactly"),
        ("profile.json", '{"name": "x"}', "must have exactly"),
        (
            "profile.json",
            '{"name": "x", "episodes": true, "test_starts": 1, "seeds": 1, '
            '"rhos": [3], "main_rho": 3}',
            "episodes",
        ),
        (
            "profile.json",
            '{"name": "x", "episodes": 1, "test_starts": 1, "seeds": 1, "rhos": [], "main_rho": 3}',
            "rhos",
        ),
        (
            "profile.json",
            '{"name": "x", "episodes": 1, "test_starts": 1, "seeds": 1, '
            '"rhos": [1e400], "main_rho": 3}',
            "out of range",
        ),
    ],
)
def test_damaged_json_files_are_one_data_format_error(micro, tmp_path, name, text, words):
    out = copy(micro, tmp_path / "run")
    (out / name).write_text(text)
    reader = read_timing if name == "timing.json" else read_profile
    with pytest.raises(DataFormatError, match=words) as info:
        reader(out / name)
    assert str(out / name) in str(info.value)
    with pytest.raises(DataFormatError):
        check_reproduction_files(out)


def test_damaged_irl_reward(micro, tmp_path):
    out = copy(micro, tmp_path / "run")
    path = out / "irl_reward.npz"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError, match="truncated or corrupted") as info:
        read_irl_reward(path)
    assert str(path) in str(info.value)
    grid, raw, meta = read_irl_reward(micro / "irl_reward.npz")
    cases = {
        "extra array": {"grid": grid, "raw_reward": raw, "meta": _meta(meta), "x": grid},
        "wrong dtype": {"grid": grid.astype("<f4"), "raw_reward": raw, "meta": _meta(meta)},
        "wrong size": {"grid": grid[:-1], "raw_reward": raw, "meta": _meta(meta)},
        "non-finite": {"grid": np.full_like(grid, np.nan), "raw_reward": raw, "meta": _meta(meta)},
        "bad meta": {"grid": grid, "raw_reward": raw, "meta": _meta({**meta, "grid_cell": -1})},
        "meta keys": {"grid": grid, "raw_reward": raw, "meta": _meta({"grid_cell": 1})},
        "meta json": {"grid": grid, "raw_reward": raw, "meta": np.frombuffer(b"{", np.uint8)},
    }
    for what, arrays in cases.items():
        np.savez(path, **arrays)
        with pytest.raises(DataFormatError):
            read_irl_reward(path)
        assert what


#: A run file as the code before the typed results wrote it (``runs/OIL-global_rho3_seed0.json``
#: of a quick reproduction, its quarters cut to two): a resumed reproduction reads it as it is.
OLD_RUN = {
    "key": "OIL-global_rho3_seed0",
    "spec": {"method": "OIL", "policy": "global", "rho": 3.0, "seed": 0, "episodes": 1500,
             "test_starts": 100, "scenario": "paper", "state_cost": "clg_prediction",
             "gamma": 0.6, "eta": 0.1, "cost_scale": 1.0},
    "train": {"success": 0.9806666666666667, "lost": 0.014, "outside": 0.005333333333333333,
              "mean_actions": 33.281333333333336, "time_s": 0.37907040599998254,
              "n_states": 147, "r_hat_after_3k": None,
              "quarters": [{"epsilon": 0.44008932230152953, "success": 0.9226666666666666,
                            "r_hat": 0.7071620176992024, "p_dot": 0.7604986928891749,
                            "p_ddot": 0.65382534250923, "actions": 57.01866666666667},
                           {"epsilon": 0.062238028825440724, "success": 1.0,
                            "r_hat": 0.5817018109637158, "p_dot": 0.6507328593160535,
                            "p_ddot": 0.512670762611378, "actions": 26.162666666666667}]},
    "test": {"q": {"success": 1.0, "lost": 0.0, "outside": 0.0, "mean_actions": 24.15,
                   "r_hat": 0.6042670249138381, "best_cost": 0.40832074792186,
                   "picked_best": 0.6003999392745262, "sted": 1.0576566648101595,
                   "sspd": None},
             "qstar": {"success": 1.0, "lost": 0.0, "outside": 0.0, "mean_actions": 23.87,
                       "r_hat": 0.6165369887965202, "best_cost": 0.4083371026308885,
                       "picked_best": 0.5703849135020713, "sted": 1.0131440248821122,
                       "sspd": 0.7819869851979078},
             "teacher": {"r_hat": 0.12717438476895537, "r_hat_noisy": 0.2814251693014072}},
    "qstar_clusters": 40,
}  # fmt: skip


def test_a_run_file_of_the_earlier_layout_reads_and_writes_back_unchanged(tmp_path):
    path = tmp_path / "OIL-global_rho3_seed0.json"
    path.write_text(json.dumps(OLD_RUN, indent=1) + "\n")
    run = read_run_result(path, OLD_RUN["spec"])
    assert run.spec.hyper.cost_scale == 1.0 and run.train.n_states == 147
    assert run.test("qstar").sspd == 0.7819869851979078 and np.isnan(run.test("q").sspd)
    assert np.isnan(run.train.r_hat_after_3k) and run.teacher.r_hat_noisy == 0.2814251693014072
    assert json_safe(run.to_dict()) == OLD_RUN
    assert read_run_result(path, run.spec) == run  # a typed spec compares as its layout


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda d: d["train"].pop("n_states"), "train must have exactly"),
        (lambda d: d["test"]["qstar"].update(success="1"), "test.qstar.success must be a number"),
        (lambda d: d["test"].update(q_other={}), "unknown sets"),
        (lambda d: d["spec"].update(policy="everything"), "spec.policy"),
        (lambda d: d["spec"].update(gamma=1.5), "gamma must lie in"),
        (lambda d: d["train"]["quarters"][0].pop("p_dot"), r"train.quarters\[0\]"),
        (lambda d: d.pop("qstar_clusters"), "a run result must have exactly"),
    ],
)
def test_a_damaged_run_file_names_itself_and_the_field(tmp_path, change, words):
    data = json.loads(json.dumps(OLD_RUN))
    change(data)
    path = tmp_path / "run.json"
    path.write_text(json.dumps(data))
    with pytest.raises(DataFormatError, match=words) as info:
        read_run_result(path)
    assert str(path) in str(info.value)
    with pytest.raises(DataFormatError):
        RunResult.from_dict(data)


def _meta(meta: dict) -> np.ndarray:
    return np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)


def test_damaged_run_result_is_run_again(micro, tmp_path):
    out = copy(micro, tmp_path / "run")
    victim = sorted((out / "runs").glob("OIL-global*.json"))[0]
    victim.write_text('{"key": "x", "key": "y"}')
    with pytest.raises(DataFormatError, match="duplicate key"):
        read_run_result(victim)
    reproduce(MICRO, out=out, config=MICRO_CONFIG)
    assert read_timing(out / "timing.json")[-1]["runs_executed"] == 1
    assert read_run_result(victim).key == victim.stem


# ----------------------------------------------------------------- checked before any run
@pytest.mark.parametrize(
    ("name", "damage", "error"),
    [
        ("timing.json", lambda p: p.write_text("[{"), DataFormatError),
        ("irl_reward.npz", lambda p: p.write_bytes(p.read_bytes()[:100]), DataFormatError),
        ("config.json", lambda p: p.write_text('{"world": {"dt": 1, "dt": 2}}'), ConfigError),
        ("profile.json", lambda p: p.write_text("[]"), DataFormatError),
        ("expert.npz", lambda p: p.write_bytes(b"PK\x03\x04 cut"), DbnoilError),
    ],
)
def test_a_resume_checks_its_files_before_any_run(micro, tmp_path, name, damage, error):
    out = copy(micro, tmp_path / "run")
    missing = sorted((out / "runs").glob("*.json"))[0]
    missing.unlink()  # a resume would run this one first
    damage(out / name)
    with pytest.raises(error) as info:
        reproduce(MICRO, out=out, config=MICRO_CONFIG)
    assert name in str(info.value)
    assert not missing.exists()  # no run started


def test_cli_reports_a_corrupt_timing_in_one_line(micro, tmp_path, capsys):
    from dbnoil.cli import main

    out = copy(micro, tmp_path / "run")
    (out / "timing.json").write_text('{"a": 1, "a": 2}')
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "timing.json" in err[0] and "Traceback" not in err[0]


# ----------------------------------------------------------------- the lock
def test_append_timing_is_atomic_and_validated(tmp_path):
    path = tmp_path / "timing.json"
    entry = {"runs_total": 3, "runs_executed": 1, "wall_time_s": 0.5, "n_jobs": 2, "cores": None}
    append_timing(path, entry)
    append_timing(path, entry)
    assert read_timing(path) == [entry, entry]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["timing.json"]
    path.write_text("[1]")
    with pytest.raises(DataFormatError):
        append_timing(path, entry)
    assert path.read_text() == "[1]"


HOLDER = """
import sys, time
from dbnoil.experiments.files import out_lock
with out_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_a_second_reproduction_refuses_naming_the_first(tmp_path, capsys):
    out = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE,
                              text=True)  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ReproductionBusyError, match=f"pid {holder.pid}"):
            reproduce(MICRO, out=out, config=MICRO_CONFIG)
        assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing else touched
        from dbnoil.cli import main

        assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--quiet"]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"pid {holder.pid}" in err[0]
    finally:
        holder.kill()
        holder.wait(20)
    with out_lock(out):  # released by the kill
        assert (out / ".lock").read_text().strip() == str(os.getpid())


def test_concurrent_reproductions_run_every_run_once(micro, tmp_path):
    """While one reproduction runs, a second on the same --out refuses; each run ran once."""
    out = copy(micro, tmp_path / "run")
    todo = sorted((out / "runs").glob("*.json"))[:2]
    for path in todo:  # the first reproduction has these two runs to do
        path.unlink()
    first = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out), "6", "1"],
                             stderr=subprocess.PIPE)  # fmt: skip
    deadline = time.monotonic() + 60
    while (out / ".lock").read_text().strip() != str(first.pid):
        assert time.monotonic() < deadline and first.poll() is None
        time.sleep(0.02)
    with pytest.raises(ReproductionBusyError, match=f"pid {first.pid}"):
        reproduce(MICRO, out=out, config=MICRO_CONFIG)
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err.decode()
    timings = read_timing(out / "timing.json")
    assert [t["runs_executed"] for t in timings] == [len(plan_runs(MICRO)), 2]
    assert all(read_run_result(p).key == p.stem for p in todo)


# ----------------------------------------------------------------- workers die with the parent
def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        parents[int(entry)] = int(fields[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier and p not in found}
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_kill_9_of_a_two_worker_reproduction_leaves_no_process(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out), "3000", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        workers: set[int] = set()
        while len(workers) < 2:  # loky's workers (and its resource tracker)
            assert time.monotonic() < deadline and proc.poll() is None, "no workers started"
            time.sleep(0.2)
            workers = _children(proc.pid)
        time.sleep(1.0)  # the workers are inside their first run
        workers = _children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(20)
        t0 = time.monotonic()
        while any(_alive(p) for p in workers) and time.monotonic() - t0 < 15:
            time.sleep(0.2)
        left = sorted(p for p in workers if _alive(p))
        assert not left, f"{len(left)} of {len(workers)} processes outlived the kill by 15 s"
    finally:  # whatever happened, leave nothing behind (the session's process group)
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass
        proc.wait(20)
