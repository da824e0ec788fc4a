"""Atomic file writes: a crash mid-write leaves the old file or none, never half of one.

A write goes to a temporary file beside its target, named
``.dbnoil.<writer pid>.<8 random characters>.<target name>.dbnoil-tmp`` (a prefix and a
suffix that only dbnoil uses; the target's name is cut to its first
:data:`MAX_NAME_IN_TEMP` characters), which is renamed over the target once complete
(:func:`atomic_write`, :func:`atomic_path`).

No temporary file is left behind:

* a write that fails, or is interrupted by ``Ctrl-C``, removes its temporary file;
* a process ended by ``SIGTERM`` or ``SIGHUP`` (when it has not installed its own
  handler for them) or exiting normally removes the temporary files of the writes
  it had in flight (:func:`remove_in_flight_temp_files`), then dies of the same signal;
* what a ``kill -9`` or a power cut leaves behind is removed by the next write in
  the same directory (:func:`remove_stale_temp_files`): a temporary file whose
  writer process no longer exists and that is older than
  :data:`DEAD_WRITER_GRACE_S` (10 s), or any temporary file older than
  :data:`STALE_AFTER_S` (1 hour; this covers writers of another PID namespace).

Only regular files whose names match the pattern above exactly are ever removed: a
user's ``*.tmp`` files (``.thesis.draft_v2.tmp``, ``.notes.12345.abcdefgh.tmp``) are
never touched, whatever their age. (The temporary files of dbnoil 0.1,
``.<target>.<pid>.<8 characters>.tmp``, could not be told from a user's and are left
alone too.)

A write that fails with an operating-system error that names no file (a full disk:
``[Errno 28] No space left on device``) is reported with the target's name.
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
from typing import IO, Any, Literal

__all__ = [
    "DEAD_WRITER_GRACE_S",
    "MAX_NAME_IN_TEMP",
    "STALE_AFTER_S",
    "TEMP_PREFIX",
    "TEMP_SUFFIX",
    "atomic_path",
    "atomic_write",
    "remove_in_flight_temp_files",
    "remove_stale_temp_files",
]

#: A temporary file of a dead writer is removed once this old (seconds since its last change).
DEAD_WRITER_GRACE_S = 10.0
#: Any temporary file of the atomic writer is removed once this old.
STALE_AFTER_S = 3600.0
#: Every temporary file's name starts with this, then the writer's pid.
TEMP_PREFIX = ".dbnoil."
#: Every temporary file's name ends with this.
TEMP_SUFFIX = ".dbnoil-tmp"
#: At most this many characters of the target's name go into a temporary file's name
#: (so that a target of the longest name allowed still gets a temporary file).
MAX_NAME_IN_TEMP = 160

# ".dbnoil.<pid>.<8 of [a-z0-9_]>.<name>.dbnoil-tmp": the names tempfile.mkstemp makes here
_TEMP_RE = re.compile(
    re.escape(TEMP_PREFIX)
    + r"(?P<pid>[0-9]{1,10})\.(?P<rand>[a-z0-9_]{8})\.(?P<name>.+)"
    + re.escape(TEMP_SUFFIX)
)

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
    :data:`STALE_AFTER_S` whoever wrote it. Only names of the pattern of the module
    docstring are considered, and only regular files (never a symlink or a directory);
    files of this process are never removed. Errors (a file removed meanwhile, a directory that cannot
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
        if match is None or entry.path in mine or int(match.group("pid")) == os.getpid():
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode):
            continue
        age = now - st.st_mtime
        dead = not _pid_alive(int(match.group("pid")))
        if (dead and age > DEAD_WRITER_GRACE_S) or age > STALE_AFTER_S:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def remove_in_flight_temp_files() -> None:
    """Remove the temporary files of this process's writes in flight (their targets stay
    untouched). Called at exit and on ``SIGTERM``/``SIGHUP``; a worker process that ends
    itself with :func:`os._exit` calls it first."""
    with _in_flight_lock:
        paths = list(_in_flight)
        _in_flight.clear()
    for tmp in paths:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _on_signal(signum: int, frame: Any) -> None:
    remove_in_flight_temp_files()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def _install_handlers() -> None:
    """Once per process: clean up in-flight temporary files at exit and on SIGTERM/SIGHUP."""
    global _handlers_installed, _atexit_installed
    if _handlers_installed:
        return
    if not _atexit_installed:
        _atexit_installed = True
        atexit.register(remove_in_flight_temp_files)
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
        prefix=f"{TEMP_PREFIX}{os.getpid()}.",
        suffix=f".{path.name[:MAX_NAME_IN_TEMP]}{TEMP_SUFFIX}",
        dir=path.parent,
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


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` with ``path`` as its file name when it names none (a full disk's ``ENOSPC``)."""
    if exc.filename is not None or exc.errno is None:
        return exc
    return OSError(exc.errno, exc.strerror or os.strerror(exc.errno), os.fspath(path))


@contextlib.contextmanager
def _replacing(path: Path) -> Iterator[tuple[int, str]]:
    """A temporary file beside ``path`` (its descriptor and name), renamed over ``path`` when
    the body succeeds, removed when it fails; then the directory is synced."""
    try:
        fd, tmp = _new_temp(path)
    except OSError as exc:
        raise _named(exc, path) from exc
    try:
        try:
            os.chmod(tmp, _target_mode(path))
        except BaseException:
            os.close(fd)
            raise
        yield fd, tmp
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            named = _named(exc, path)
            if named is not exc:
                raise named from exc
        raise
    finally:
        _done(tmp)
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: Literal["wb", "w"] = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync it and rename it over ``path``.

    If the body raises, the temporary file is removed and ``path`` is untouched.
    ``os.replace`` is atomic on POSIX and Windows within one file system.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     with atomic_write(pathlib.Path(tmp) / "a.txt", "w") as fh:
    ...         _ = fh.write("done")
    ...     sorted(p.name for p in pathlib.Path(tmp).iterdir())
    ['a.txt']
    """
    with _replacing(Path(path)) as (fd, _), os.fdopen(fd, mode) as fh:
        yield fh
        fh.flush()
        os.fsync(fh.fileno())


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
    with _replacing(Path(path)) as (fd, tmp):
        os.close(fd)
        yield Path(tmp)
