"""The command line's output: standard output that survives a closed pipe, one-line errors,
characters the terminal cannot encode written as escapes, progress bars only on a terminal."""

from __future__ import annotations

import argparse
import os
import sys

_stdout_closed = False


def _silence_stdout() -> None:
    """Standard output's reader went away: send the rest of the output nowhere."""
    global _stdout_closed
    _stdout_closed = True
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
        sys.stdout = open(os.devnull, "w")  # lives as long as the process


def _print(*parts: object, sep: str = " ", end: str = "\n", flush: bool = False) -> None:
    """``print`` to standard output that survives a closed pipe (the command goes on)."""
    if _stdout_closed:
        return
    try:
        print(*parts, sep=sep, end=end, flush=flush)
    except BrokenPipeError:
        _silence_stdout()


def _warn(text: str) -> None:
    """One line on standard error (never fails the command)."""
    try:
        print(text, file=sys.stderr)
    except (OSError, ValueError):
        pass


def _flush_stdout() -> None:
    if _stdout_closed or sys.stdout is None:  # None: started with standard output closed
        return
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
    except (OSError, ValueError):
        pass


def _tolerant_streams() -> None:
    """Characters the streams cannot encode become escapes instead of UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is None:
            continue
        try:
            reconfigure(errors="backslashreplace")
        except (ValueError, OSError, TypeError, AttributeError):
            pass


def _progress(args: argparse.Namespace) -> bool:
    """Draw progress bars: not ``--quiet``, and standard error is a terminal."""
    if getattr(args, "quiet", False):
        return False
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError, OSError):
        return False


def _one_line(exc: BaseException) -> str:
    return " ".join(part.strip() for part in str(exc).splitlines() if part.strip())


def _error_line(text: str) -> None:
    """One line on standard error; a closed or unencodable stderr cannot raise."""
    try:
        print(text, file=sys.stderr)
        sys.stderr.flush()
    except (OSError, ValueError, UnicodeError):
        pass


def _reset_output() -> None:
    """A new command: standard output is open again (as far as this module knows)."""
    global _stdout_closed
    _stdout_closed = False
