"""How much memory fitting an expert needs, estimated before anything is allocated.

Fitting (:func:`dbnoil.expert.fitting.fit_expert`) allocates in proportion to the
demonstrations' samples ``N`` and to config values: the Null Force Filter keeps every
step's state, covariance and innovation (eqs. (1)-(3)), GNG-U draws one permutation of
the ``N`` signals per pass (``gng.passes``) and keeps an ``(n, n)`` edge-age matrix
(``n = gng.max_nodes``), the vocabulary measures every sample against every node, and the
training record and the saved file hold the generalized states and errors again.
:func:`estimate_fit_memory` adds these up as an upper bound, and
:func:`check_fit_memory` refuses a fit whose estimate exceeds the machine's memory
(:func:`dbnoil._core.resources.machine_memory_limit`; ``DBNOIL_MEMORY_LIMIT`` lowers it)
with a :class:`~dbnoil.errors.ConfigError` that gives both numbers, as
:func:`dbnoil.learner.memory.check_learner_memory` does for training.

What is counted (bytes; ``d`` coordinates, ``D = 2d``, ``F = 3d`` features, ``n`` nodes,
``P`` passes), per sample: positions and times ``8 (d + 1)`` twice (the demonstrations and
their concatenation), the filter's states, covariances, innovations and their covariances
``8 (D + D^2 + d + d^2)``, generalized states and errors ``8 (D + F)`` three times (the
filter's output, the training record, the file), GNG's features ``8 F`` twice, its
permutations ``8 P``, the labels ``8`` twice and the distances to every node ``8 n``; and
once: the edge ages ``8 n^2`` twice (the kernel's and the result's), the vocabulary's
``n (F + D + D^2)`` floats three times, and :data:`FIXED_BYTES` for the rest (the
interpreter's share of a fit, and compiling the kernels the first time: measured at
0.1 MiB warm and 47 MiB cold).
"""

from __future__ import annotations

from dbnoil._core.resources import MemoryEstimate, format_bytes, machine_memory_limit
from dbnoil.config import Config
from dbnoil.errors import ConfigError

__all__ = ["FIXED_BYTES", "FitMemoryEstimate", "check_fit_memory", "estimate_fit_memory"]

#: Bytes a fit takes whatever its size (see the module docstring).
FIXED_BYTES = 64 * 2**20


#: A fit's memory estimate: the one type of :mod:`dbnoil._core.resources` (a training run's too).
FitMemoryEstimate = MemoryEstimate


def estimate_fit_memory(n_samples: int, dim: int, config: Config) -> FitMemoryEstimate:
    """The memory that fitting an expert on ``n_samples`` samples of dimension ``dim`` needs.

    Parameters
    ----------
    n_samples:
        The demonstrations' samples (``Demonstrations.n_samples``).
    dim:
        Their dimension ``d`` (1 to 3).
    config:
        The fit's configuration (``gng.max_nodes``, ``gng.passes``).

    Returns
    -------
    FitMemoryEstimate
        An upper bound, by item.

    Examples
    --------
    >>> est = estimate_fit_memory(5_000, 2, Config())
    >>> est.total < 2**30 and est.parts["GNG permutations"] == 8 * 5_000 * 20
    True
    """
    N, d = int(n_samples), int(dim)  # Python ints: exact, whatever the sizes
    D, F = 2 * d, 3 * d
    n, P = int(config.gng.max_nodes), int(config.gng.passes)
    parts = {
        "demonstrations": 2 * 8 * (d + 1) * N,
        "filter": 8 * (D + D * D + d + d * d) * N,
        "generalized states and errors": 3 * 8 * (D + F) * N,
        "GNG features": 2 * 8 * F * N,
        "GNG permutations": 8 * P * N,
        "labels and distances": 8 * (2 + n) * N,
        "GNG edge ages": 2 * 8 * n * n,
        "vocabulary": 3 * 8 * n * (F + D + D * D),
        "fixed": FIXED_BYTES,
    }
    return FitMemoryEstimate(total=sum(parts.values()), parts=parts)


def check_fit_memory(
    n_samples: int, dim: int, config: Config, *, limit: int | None = None
) -> FitMemoryEstimate:
    """Refuse a fit that would not fit in memory; return its estimate otherwise.

    Parameters
    ----------
    n_samples, dim, config:
        As for :func:`estimate_fit_memory`.
    limit:
        The memory allowed (bytes); default :func:`~dbnoil._core.resources.machine_memory_limit`.

    Raises
    ------
    ConfigError
        The estimate exceeds the limit; the message gives both, and the largest items.

    Examples
    --------
    >>> check_fit_memory(10_000_000, 2, Config(), limit=2**30)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    dbnoil.errors.ConfigError: fitting an expert on 10,000,000 samples needs an estimated ...
    """
    est = estimate_fit_memory(n_samples, dim, config)
    if limit is None:
        limit, source = machine_memory_limit()
    else:
        source = "the given limit"
    if est.total > limit:
        raise ConfigError(
            f"fitting an expert on {n_samples:,} samples needs an estimated {est}, more than "
            f"the {format_bytes(limit)} available ({source}); use fewer demonstrations, a "
            "longer resampling step, or a smaller gng.passes or gng.max_nodes"
        )
    return est
