"""Atomic writes leave no temporary file behind: failures, SIGTERM, and stale files after kill -9."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dbnoil._core.atomic import (
    DEAD_WRITER_GRACE_S,
    STALE_AFTER_S,
    TEMP_PREFIX,
    TEMP_SUFFIX,
    atomic_path,
    atomic_write,
    remove_stale_temp_files,
)


def dead_pid() -> int:
    """The PID of a process that has exited (and been reaped)."""
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], check=True,
                          capture_output=True, text=True)  # fmt: skip
    pid = int(proc.stdout)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid
    pytest.skip("the PID was reused at once")


def age(path: Path, seconds: float) -> Path:
    t = time.time() - seconds
    os.utime(path, (t, t))
    return path


def temp_name(target: str, pid: int, rand: str) -> str:
    """The name of a temporary file of dbnoil's atomic writer."""
    return f"{TEMP_PREFIX}{pid}.{rand}.{target}{TEMP_SUFFIX}"


def test_temp_name_holds_the_writer_pid_a_dbnoil_prefix_and_suffix(tmp_path):
    pid = os.getpid()
    target = tmp_path / "checkpoint.npz"
    with atomic_write(target) as fh:
        fh.write(b"x")
        (tmp,) = [p.name for p in tmp_path.iterdir()]
        assert re.fullmatch(rf"\.dbnoil\.{pid}\.[a-z0-9_]{{8}}\.checkpoint\.npz\.dbnoil-tmp", tmp)
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.npz"]
    with atomic_path(tmp_path / "figures" / "fig1.png") as p:
        assert re.fullmatch(rf"\.dbnoil\.{pid}\.[a-z0-9_]{{8}}\.fig1\.png\.dbnoil-tmp", p.name)
        p.write_bytes(b"png")
    assert sorted(x.name for x in (tmp_path / "figures").iterdir()) == ["fig1.png"]
    long = "n" * 255  # the longest name a file system allows still gets a temporary file
    with atomic_write(tmp_path / long) as fh:
        fh.write(b"y")
    assert (tmp_path / long).read_bytes() == b"y"


def test_failed_write_removes_its_temp_file(tmp_path):
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt), atomic_write(target) as fh:
        fh.write(b"new")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_next_write_removes_stale_temp_files_only(tmp_path):
    dead = dead_pid()
    live = os.getppid()
    make = {
        # removed: dead writer past the grace period; anyone's past STALE_AFTER_S
        temp_name("checkpoint.npz", dead, "abcd_123"): DEAD_WRITER_GRACE_S + 5,
        temp_name("fig1.png", live, "zzzzzzzz"): STALE_AFTER_S + 5,
        # kept: a dead writer's fresh file, a live writer's file, files of other names
        temp_name("fresh.npz", dead, "aaaaaaaa"): 1,
        temp_name("live.npz", live, "bbbbbbbb"): 600,
        ".notes.tmp": STALE_AFTER_S + 5,
        "checkpoint.npz.tmp": STALE_AFTER_S + 5,
        ".x.npz.ABCDEFGH.tmp": STALE_AFTER_S + 5,
        "data.csv": STALE_AFTER_S + 5,
        temp_name("x.npz", dead, "ABCDEFGH"): STALE_AFTER_S + 5,
        f".dbnoil.{dead}.abcdefgh.x.npz.tmp": STALE_AFTER_S + 5,
        f"dbnoil.{dead}.abcdefgh.x.npz.dbnoil-tmp": STALE_AFTER_S + 5,
    }
    for name, seconds in make.items():
        (tmp_path / name).write_bytes(b"t")
        age(tmp_path / name, seconds)
    (tmp_path / temp_name("dir.npz", dead, "cccccccc")).mkdir()
    link = tmp_path / temp_name("link.npz", dead, "dddddddd")
    os.symlink("data.csv", link)
    os.utime(link, (0, 0), follow_symlinks=False)
    with atomic_write(tmp_path / "new.bin") as fh:
        fh.write(b"n")
    left = sorted(p.name for p in tmp_path.iterdir())
    removed = {
        temp_name("checkpoint.npz", dead, "abcd_123"),
        temp_name("fig1.png", live, "zzzzzzzz"),
    }
    expected = sorted(
        [n for n in make if n not in removed]
        + [temp_name("dir.npz", dead, "cccccccc"), link.name, "new.bin"]
    )
    assert left == expected


def test_cleanup_never_removes_a_users_tmp_files(tmp_path):
    """User files that look like temporary files (even like dbnoil 0.1's, with a dead
    "pid" in them) are never removed, however old."""
    dead = dead_pid()
    users = {
        ".thesis.draft_v2.tmp": 2 * 3600,
        ".mydata.20240101.tmp": 2 * 3600,
        f".notes.{dead}.abcdefgh.tmp": 60,
        ".checkpoint.npz.k2j4h5g6.tmp": 10 * STALE_AFTER_S,
        f".results.csv.{dead}.abcdefgh.tmp": 10 * STALE_AFTER_S,
    }
    for name, seconds in users.items():
        (tmp_path / name).write_text("mine")
        age(tmp_path / name, seconds)
    out = tmp_path / "d.csv"
    with atomic_write(out, "w") as fh:
        fh.write("x")
    assert remove_stale_temp_files(tmp_path, now=time.time() + 10 * STALE_AFTER_S) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*users, "d.csv"])
    assert all((tmp_path / n).read_text() == "mine" for n in users)


def test_remove_stale_temp_files_reports_and_tolerates_missing_dirs(tmp_path):
    stale = tmp_path / temp_name("a.npz", dead_pid(), "abcdefgh")
    stale.write_bytes(b"")
    age(stale, 60)
    assert remove_stale_temp_files(tmp_path) == [stale]
    assert remove_stale_temp_files(tmp_path / "missing") == []


def test_a_full_disk_is_reported_with_the_files_name(tmp_path, monkeypatch):
    """An OSError that names no file (ENOSPC from write or fsync) names the target."""
    import errno

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    target = tmp_path / "demos.csv"
    with pytest.raises(OSError) as info, atomic_write(target, "w") as fh:
        fh.write("data")
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert "No space left on device" in str(info.value) and "demos.csv" in str(info.value)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(PermissionError) as denied, atomic_path(target):  # the subclass stays
        raise PermissionError(errno.EACCES, "Permission denied")
    assert denied.value.filename == str(target)


WRITER = """
import sys, time
from dbnoil._core.atomic import atomic_write
with atomic_write(sys.argv[1]) as fh:
    fh.write(b"partial")
    fh.flush()
    print("writing", flush=True)
    time.sleep(60)
"""


def _start_writer(target: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    return proc


def test_sigterm_mid_write_removes_the_temp_file(tmp_path):
    target = tmp_path / "checkpoint.npz"
    proc = _start_writer(target)
    assert len(list(tmp_path.glob(f"{TEMP_PREFIX}*.checkpoint.npz{TEMP_SUFFIX}"))) == 1
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == -signal.SIGTERM  # still dies of the signal
    assert list(tmp_path.iterdir()) == []


def test_kill_9_leftover_is_removed_by_the_next_write(tmp_path):
    target = tmp_path / "checkpoint.npz"
    proc = _start_writer(target)
    proc.kill()
    assert proc.wait(20) == -signal.SIGKILL
    (left,) = tmp_path.glob(f"{TEMP_PREFIX}*.checkpoint.npz{TEMP_SUFFIX}")
    assert left.name.startswith(f"{TEMP_PREFIX}{proc.pid}.")
    with atomic_write(target) as fh:  # within the grace period: kept
        fh.write(b"one")
    assert left.exists()
    age(left, DEAD_WRITER_GRACE_S + 1)
    with atomic_write(target) as fh:
        fh.write(b"two")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.npz"]
    assert target.read_bytes() == b"two"
