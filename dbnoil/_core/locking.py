"""The lock of an output directory: one dbnoil run at a time writes into it.

A run that writes into an output directory (``dbnoil reproduce --out``, ``dbnoil train
--out``) holds an exclusive :func:`fcntl.flock` on ``OUT/.lock`` for as long as it runs,
with its PID written in the file; a second run on the same directory, of either kind,
refuses at once with :class:`OutputBusyError` naming that PID. The kernel releases the
lock when the process ends, however it ends.

The lock file is never a way to touch someone else's file: it is opened with
``O_NOFOLLOW`` (a symlink at ``OUT/.lock`` is refused, never followed), and an
``OUT/.lock`` that is not a regular file, that has other hard links, or that holds
anything but a PID (a user's own file of that name) is refused too, before anything is
written to it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path

from dbnoil.errors import ConfigError, DbnoilError

__all__ = ["LOCK_NAME", "OutputBusyError", "output_lock"]

#: The lock file inside the output directory.
LOCK_NAME = ".lock"
#: What a lock file may hold: nothing, or the PID of its last holder.
_CONTENT_RE = re.compile(rb"\s*([0-9]{1,10})?\s*")


class OutputBusyError(DbnoilError, RuntimeError):
    """Another dbnoil run holds the lock of the output directory."""


def _holder(fd: int) -> str:
    """The PID written in the lock file, or ``"unknown"``."""
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        return "unknown"
    return text if text.isdigit() else "unknown"


def _open_lock_file(outp: Path) -> int:
    path = outp / LOCK_NAME
    flags = (
        os.O_RDWR
        | os.O_CREAT
        | getattr(os, "O_CLOEXEC", 0)
        | getattr(os, "O_NOFOLLOW", 0)
        | getattr(os, "O_NONBLOCK", 0)
    )
    if os.path.islink(path):  # also where O_NOFOLLOW is unknown
        raise ConfigError(f"{path} is a symbolic link; dbnoil never follows one (remove it)")
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ConfigError(
                f"{path} is a symbolic link; dbnoil never follows one (remove it)"
            ) from exc
        raise ConfigError(f"{outp}: cannot create the lock file ({exc.strerror or exc})") from exc
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{path} is not a regular file; remove it or use another --out")
        if st.st_nlink != 1:
            raise ConfigError(
                f"{path} has {st.st_nlink} hard links (another file's name); remove it or use "
                "another --out"
            )
        head = os.pread(fd, 65, 0)
        if len(head) > 64 or not _CONTENT_RE.fullmatch(head):
            raise ConfigError(
                f"{path} exists and is not a dbnoil lock file (it holds something other than a "
                "PID); remove it or use another --out"
            )
    except BaseException:
        os.close(fd)
        raise
    return fd


@contextlib.contextmanager
def output_lock(
    out: str | os.PathLike[str], *, error_cls: type[OutputBusyError] = OutputBusyError
) -> Iterator[Path]:
    """Hold the exclusive lock of the output directory ``out`` (created if needed).

    Parameters
    ----------
    out:
        The output directory.
    error_cls:
        The error raised when the lock is held (a subclass of :class:`OutputBusyError`).

    Yields
    ------
    pathlib.Path
        The lock file.

    Raises
    ------
    OutputBusyError
        Another process holds it; the message names its PID.
    ConfigError
        The lock file cannot be created, or ``OUT/.lock`` is a symlink, not a regular
        file, a hard link, or a file that dbnoil did not write.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     with output_lock(pathlib.Path(tmp) / "run") as lock:
    ...         lock.name
    '.lock'
    """
    outp = Path(out)
    try:
        outp.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{outp}: cannot create the directory ({exc.strerror or exc})") from exc
    import fcntl

    fd = _open_lock_file(outp)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise error_cls(
                f"{outp} is in use by another dbnoil run (pid {_holder(fd)}); "
                "wait for it to finish or use another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield outp / LOCK_NAME
    finally:
        os.close(fd)  # releases the lock
