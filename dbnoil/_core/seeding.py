"""The single place where seeds become random generators.

Randomness in dbnoil enters only through an explicit :class:`numpy.random.Generator`.
Functions accept ``seed: SeedLike`` and call :func:`as_generator` once; nothing
seeds numpy's global state.
"""

from __future__ import annotations

import numpy as np

from dbnoil.errors import ConfigError

__all__ = ["SeedLike", "as_generator", "spawn"]

SeedLike = int | np.random.Generator | np.random.SeedSequence | None


def as_generator(seed: SeedLike) -> np.random.Generator:
    """Turn ``seed`` into a :class:`numpy.random.Generator`.

    Parameters
    ----------
    seed:
        An ``int`` or :class:`numpy.random.SeedSequence` (a new PCG64 generator is
        made from it), an existing generator (returned as is, so that its stream
        continues) or ``None`` (fresh OS entropy: not reproducible).
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or isinstance(seed, (int, np.integer, np.random.SeedSequence)):
        if isinstance(seed, (int, np.integer)) and seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed}")
        return np.random.default_rng(seed)
    raise ConfigError(
        f"seed must be an int, a numpy Generator, a SeedSequence or None, got {seed!r}"
    )


def spawn(seed: SeedLike, n: int) -> list[np.random.Generator]:
    """Return ``n`` independent generators derived from ``seed``.

    Independent streams for parallel or per-component work: the same ``seed``
    gives the same ``n`` streams.
    """
    return list(as_generator(seed).spawn(n))
