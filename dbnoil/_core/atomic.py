"""Atomic file writes: a crash mid-write leaves the old file or none, never half of one.

A write goes to a temporary file beside its target, named
``.<target name>.<writer pid>.<8 random characters>.tmp``, which is renamed over
the target once complete (:func:`atomic_write`, :func:`atomic_path`).

No temporary file is left behind:

* a write that fails, or is interrupted by ``Ctrl-C``, removes its temporary file;
* a process ended by ``SIGTERM`` or ``SIGHUP`` (when it has not installed its own
  handler for them) or exiting normally removes the temporary files of the writes
  it had in flight, then dies of the same signal;
* what a ``kill -9`` or a power cut leaves behind is removed by the next write in
  the same directory (:func:`remove_stale_temp_files`): a temporary file whose
  writer process no longer exists and that is older than
  :data:`DEAD_WRITER_GRACE_S` (10 s), or any temporary file older than
  :data:`STALE_AFTER_S` (1 hour; this covers writers of another PID namespace and
  the names of older dbnoil versions, ``.<target>.<8 random characters>.tmp``).
  Only regular files whose names match those patterns exactly are touched.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import signal
import stat
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "DEAD_WRITER_GRACE_S",
    "STALE_AFTER_S",
    "atomic_path",
    "atomic_write",
    "remove_stale_temp_files",
]

#: A temporary file of a dead writer is removed once this old (seconds since its last change).
DEAD_WRITER_GRACE_S = 10.0
#: Any temporary file of the atomic writer is removed once this old.
STALE_AFTER_S = 3600.0

# ".<name>.<pid>.<8 of [a-z0-9_]>.tmp" (this version) and ".<name>.<8>.tmp" (before)
_TEMP_RE = re.compile(r"\.(?P<name>.+?)\.(?:(?P<pid>[0-9]{1,10})\.)?(?P<rand>[a-z0-9_]{8})\.tmp")

_in_flight: set[str] = set()
_in_flight_lock = threading.Lock()
_handlers_installed = False
_atexit_installed = False


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists, owned by someone else
    return True


def remove_stale_temp_files(
    directory: str | os.PathLike[str], *, now: float | None = None
) -> list[Path]:
    """Remove the atomic writer's stale temporary files in ``directory``; return them.

    Stale: the writer process (the PID in the name) is gone and the file is
    older than :data:`DEAD_WRITER_GRACE_S`, or the file is older than
    :data:`STALE_AFTER_S` whoever wrote it. Files being written by this process
    are never removed. Errors (a file removed meanwhile, a directory that cannot
    be listed) are ignored: cleaning up never makes a write fail.
    """
    now = time.time() if now is None else now
    removed: list[Path] = []
    with _in_flight_lock:
        mine = set(_in_flight)
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        match = _TEMP_RE.fullmatch(entry.name)
        if match is None or entry.path in mine:
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode):
            continue
        age = now - st.st_mtime
        pid = match.group("pid")
        dead = pid is not None and not _pid_alive(int(pid))
        if (dead and age > DEAD_WRITER_GRACE_S) or age > STALE_AFTER_S:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def _cleanup_in_flight() -> None:
    with _in_flight_lock:
        paths = list(_in_flight)
        _in_flight.clear()
    for tmp in paths:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _on_signal(signum: int, frame: Any) -> None:
    _cleanup_in_flight()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def _install_handlers() -> None:
    """Once per process: clean up in-flight temporary files at exit and on SIGTERM/SIGHUP."""
    global _handlers_installed, _atexit_installed
    if _handlers_installed:
        return
    if not _atexit_installed:
        _atexit_installed = True
        atexit.register(_cleanup_in_flight)
    if threading.current_thread() is not threading.main_thread():
        return  # signal handlers only from the main thread (a later write there installs them)
    _handlers_installed = True
    for name in ("SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is None:
            continue
        try:
            if signal.getsignal(signum) == signal.SIG_DFL:
                signal.signal(signum, _on_signal)
        except (ValueError, OSError):  # not the main thread of the main interpreter
            pass


def _new_temp(path: Path) -> tuple[int, str]:
    """Create the temporary file of a write to ``path`` (after removing stale ones)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(path.parent)
    _install_handlers()
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent
    )
    with _in_flight_lock:
        _in_flight.add(tmp)
    return fd, tmp


def _done(tmp: str) -> None:
    with _in_flight_lock:
        _in_flight.discard(tmp)


def _target_mode(path: Path) -> int:
    """The mode the file would get from ``open``: the old file's, else 0o666 less the umask."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync it and rename it over ``path``.

    If the body raises, the temporary file is removed and ``path`` is untouched.
    ``os.replace`` is atomic on POSIX and Windows within one file system.
    """
    path = Path(path)
    fd, tmp = _new_temp(path)
    try:
        os.chmod(tmp, _target_mode(path))
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        _done(tmp)
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable (POSIX); a no-op where a directory cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` for writers that want a file name.

    For libraries that open the file themselves (matplotlib's ``savefig``,
    pgmpy's writers): on success the temporary file is renamed over ``path``; on
    failure it is removed and ``path`` is untouched.
    """
    path = Path(path)
    fd, tmp = _new_temp(path)
    os.close(fd)
    try:
        os.chmod(tmp, _target_mode(path))
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        _done(tmp)
    _fsync_dir(path.parent)
