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


def test_temp_name_holds_the_writer_pid(tmp_path):
    target = tmp_path / "checkpoint.npz"
    with atomic_write(target) as fh:
        fh.write(b"x")
        (tmp,) = [p.name for p in tmp_path.iterdir()]
        assert re.fullmatch(rf"\.checkpoint\.npz\.{os.getpid()}\.[a-z0-9_]{{8}}\.tmp", tmp), tmp
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.npz"]
    with atomic_path(tmp_path / "figures" / "fig1.png") as p:
        assert re.fullmatch(rf"\.fig1\.png\.{os.getpid()}\.[a-z0-9_]{{8}}\.tmp", p.name)
        p.write_bytes(b"png")
    assert sorted(x.name for x in (tmp_path / "figures").iterdir()) == ["fig1.png"]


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
        # removed: dead writer past the grace period; anyone's past STALE_AFTER_S;
        # the pid-less names of older versions past STALE_AFTER_S
        f".checkpoint.npz.{dead}.abcd_123.tmp": DEAD_WRITER_GRACE_S + 5,
        f".fig1.png.{live}.zzzzzzzz.tmp": STALE_AFTER_S + 5,
        ".checkpoint.npz.k2j4h5g6.tmp": STALE_AFTER_S + 5,
        # kept: a dead writer's fresh file, a live writer's file, files of other names
        f".fresh.npz.{dead}.aaaaaaaa.tmp": 1,
        f".live.npz.{live}.bbbbbbbb.tmp": 600,
        ".notes.tmp": STALE_AFTER_S + 5,
        "checkpoint.npz.tmp": STALE_AFTER_S + 5,
        ".x.npz.ABCDEFGH.tmp": STALE_AFTER_S + 5,
        "data.csv": STALE_AFTER_S + 5,
    }
    for name, seconds in make.items():
        (tmp_path / name).write_bytes(b"t")
        age(tmp_path / name, seconds)
    (tmp_path / f".dir.npz.{dead}.cccccccc.tmp").mkdir()
    os.symlink("data.csv", tmp_path / f".link.npz.{dead}.dddddddd.tmp")
    os.utime(tmp_path / f".link.npz.{dead}.dddddddd.tmp", (0, 0), follow_symlinks=False)
    with atomic_write(tmp_path / "new.bin") as fh:
        fh.write(b"n")
    left = sorted(p.name for p in tmp_path.iterdir())
    expected = sorted(
        [
            f".fresh.npz.{dead}.aaaaaaaa.tmp",
            f".live.npz.{live}.bbbbbbbb.tmp",
            ".notes.tmp",
            "checkpoint.npz.tmp",
            ".x.npz.ABCDEFGH.tmp",
            "data.csv",
            f".dir.npz.{dead}.cccccccc.tmp",
            f".link.npz.{dead}.dddddddd.tmp",
            "new.bin",
        ]
    )
    assert left == expected


def test_remove_stale_temp_files_reports_and_tolerates_missing_dirs(tmp_path):
    stale = tmp_path / f".a.npz.{dead_pid()}.abcdefgh.tmp"
    stale.write_bytes(b"")
    age(stale, 60)
    assert remove_stale_temp_files(tmp_path) == [stale]
    assert remove_stale_temp_files(tmp_path / "missing") == []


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
    assert len(list(tmp_path.glob(".checkpoint.npz.*.tmp"))) == 1
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == -signal.SIGTERM  # still dies of the signal
    assert list(tmp_path.iterdir()) == []


def test_kill_9_leftover_is_removed_by_the_next_write(tmp_path):
    target = tmp_path / "checkpoint.npz"
    proc = _start_writer(target)
    proc.kill()
    assert proc.wait(20) == -signal.SIGKILL
    (left,) = tmp_path.glob(".checkpoint.npz.*.tmp")
    assert f".{proc.pid}." in left.name
    with atomic_write(target) as fh:  # within the grace period: kept
        fh.write(b"one")
    assert left.exists()
    age(left, DEAD_WRITER_GRACE_S + 1)
    with atomic_write(target) as fh:
        fh.write(b"two")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.npz"]
    assert target.read_bytes() == b"two"
