"""What this process may use: the machine's memory and cores.

:func:`machine_memory_limit` is what every memory estimate of dbnoil is compared with
(a training run's, :mod:`dbnoil.learner.memory`; fitting an expert's,
:mod:`dbnoil.expert.memory`); :func:`available_cores` caps the command line's ``--n-jobs``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from dbnoil.errors import ConfigError

__all__ = ["MemoryEstimate", "available_cores", "format_bytes", "machine_memory_limit"]


def _read_limit(path: str) -> int | None:
    try:
        with open(path, "rb") as fh:
            text = fh.read(64).decode("ascii", "replace").strip()
    except OSError:
        return None
    if not text.isdigit():
        return None  # "max" (no limit)
    value = int(text)
    return value if 0 < value < 2**62 else None  # cgroup v1 writes ~2^63 for "no limit"


def machine_memory_limit() -> tuple[int, str]:
    """The memory this process may use: ``(bytes, where the limit comes from)``.

    The smallest of ``DBNOIL_MEMORY_LIMIT`` (if set), ``RLIMIT_AS``, the control
    group's memory limit and the physical memory.

    Examples
    --------
    >>> limit, source = machine_memory_limit()
    >>> limit > 0 and isinstance(source, str)
    True
    """
    limits: list[tuple[int, str]] = []
    env = os.environ.get("DBNOIL_MEMORY_LIMIT")
    if env:
        try:
            value = int(env)
        except ValueError:
            raise ConfigError(
                f"DBNOIL_MEMORY_LIMIT must be a number of bytes, got {env[:40]!r}"
            ) from None
        if value <= 0:
            raise ConfigError(f"DBNOIL_MEMORY_LIMIT must be positive, got {value}")
        limits.append((value, "DBNOIL_MEMORY_LIMIT"))
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
            limits.append((int(soft), "RLIMIT_AS"))
    except (ImportError, OSError, ValueError):
        pass
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        value = _read_limit(path)
        if value is not None:
            limits.append((value, f"the control group ({path})"))
            break
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        if physical > 0:
            limits.append((int(physical), "physical memory"))
    except (AttributeError, OSError, ValueError):
        pass
    if not limits:
        return 2**63 - 1, "unknown (no limit found)"
    return min(limits)


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count).

    >>> available_cores() >= 1
    True
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def format_bytes(n: float) -> str:
    """``n`` bytes for a reader: ``'25.2 GiB'``, ``'381.5 MiB'``, ``'12 bytes'``.

    >>> format_bytes(3 * 2**30), format_bytes(1536), format_bytes(12)
    ('3.0 GiB', '1.5 KiB', '12 bytes')
    """
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} bytes"


@dataclass(frozen=True)
class MemoryEstimate:
    """An upper estimate of a job's memory (a training run, a fit).

    Attributes
    ----------
    total:
        Bytes, the sum of ``parts``.
    parts:
        Bytes by item (see the estimating function's module docstring).

    Examples
    --------
    >>> str(MemoryEstimate(total=3 * 2**20, parts={"a": 2**21, "b": 2**20}))
    '3.0 MiB (a 2.0 MiB, b 1.0 MiB)'
    """

    total: int
    parts: dict[str, int] = field(default_factory=dict)

    def __str__(self) -> str:
        items = ", ".join(
            f"{name} {format_bytes(n)}"
            for name, n in sorted(self.parts.items(), key=lambda kv: -kv[1])
        )
        return f"{format_bytes(self.total)} ({items})"
