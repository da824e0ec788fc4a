"""The command line's arguments: exit statuses, the caps on counts, argparse types and parser."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from dbnoil._core.resources import available_cores
from dbnoil.cli._output import _warn
from dbnoil.config import MAX_SEED
from dbnoil.data.demonstrations import MAX_DIM

#: Caps on the counts that size memory or time (the Python API has none).
MAX_STARTS = 100_000
MAX_EPISODES = 10_000_000
MAX_DEMOS = 100_000
MAX_K = 10_000
MAX_SEEDS = 1_000
EXIT_DATA = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 128 + 15  # SIGTERM


class CLIError(Exception):
    """An error about a file, model, data or the environment, reported in one line (exit 1)."""

    exit_status = EXIT_DATA


class UsageError(CLIError):
    """An error about the command's arguments, reported in one line (exit 2, as argparse's)."""

    exit_status = EXIT_USAGE


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help that ends every option's text with its default (unless the text gives it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or "default" in text
            or default is None
            or default is False
            or default is argparse.SUPPRESS
            or action.option_strings == []
        ):
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line and shows defaults in its help."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


# ----------------------------------------------------------------- parser
def _int_arg(
    what: str, minimum: int, maximum: int | None = None, also: int | None = None
) -> Callable[[str], int]:
    """An argparse type: an integer in ``[minimum, maximum]`` (or equal to ``also``)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if v != also and v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"expected at most {maximum:,}, got {v:,}")
        return v

    return parse


_positive_int = _int_arg("a positive integer", 1)


_n_jobs = _int_arg("a positive integer or -1", 1, also=-1)


_seed = _int_arg("a non-negative integer seed", 0, MAX_SEED)


def _bounded_int(maximum: int) -> Callable[[str], int]:
    """A positive integer of at most ``maximum`` (argparse type)."""
    return _int_arg("a positive integer", 1, maximum)


def _demos_file(text: str) -> str:
    """A demonstrations file name: ``.npz`` or ``.csv`` (argparse type)."""
    if Path(text).suffix.lower() not in (".npz", ".csv"):
        raise argparse.ArgumentTypeError(f"demonstrations are stored as .npz or .csv, got {text!r}")
    return text


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return v


def _column_list(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected comma-separated column names, got {text!r}")
    return names


def _position_columns(text: str) -> list[str]:
    """1 to 3 comma-separated column names (argparse type)."""
    names = _column_list(text)
    if not 1 <= len(names) <= MAX_DIM:
        raise argparse.ArgumentTypeError(
            f"expected 1 to {MAX_DIM} position columns, got {len(names)}: {text!r}"
        )
    return names


def _capped_n_jobs(n_jobs: int, force: bool) -> int:
    """``--n-jobs``, at most :func:`available_cores` unless ``force`` (with a warning line)."""
    cores = available_cores()
    if n_jobs > cores and not force:
        _warn(
            f"warning: --n-jobs {n_jobs} is more than the {cores} core(s) here; using {cores} "
            "(--force-n-jobs starts them all)"
        )
        return cores
    return n_jobs
