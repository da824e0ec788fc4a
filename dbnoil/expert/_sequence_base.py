"""The types and helpers shared by :mod:`dbnoil.expert.sequence`, :mod:`dbnoil.expert.em` and
:mod:`dbnoil.expert._torch_backend` (kept apart so that none of them imports another in a
cycle). The public names are re-exported by :mod:`dbnoil.expert.sequence`."""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert.gaussian import cholesky_factors, factored_logpdf
from dbnoil.expert.inference import _real_array

__all__ = ["BACKENDS", "MODELS", "SequenceParams", "SmoothedClusters", "ViterbiPath"]

Model = Literal["hmm", "switching"]
Backend = Literal["numpy", "torch"]
#: The sequence models (see the module docstring).
MODELS = ("hmm", "switching")
#: The computation backends.
BACKENDS = ("numpy", "torch")


# ------------------------------------------------------------------ parameters and results
class SequenceParams(NamedTuple):
    """The parameters the sequence queries read, ``M`` clusters, ``D = 2d``.

    Attributes
    ----------
    initial:
        ``(M,)`` the first step's cluster distribution ``P(S_0)``.
    transition:
        ``(M, M)`` ``T[i, j] = P(S_{t+1} = j | S_t = i)``.
    means, covariances:
        ``(M, D)``, ``(M, D, D)`` the cluster Gaussians ``N(xi~_m, Sigma~_m)``.
    A:
        ``(D, D)`` the CLG dynamics.
    offsets:
        ``(M, D)`` ``B u_m``.
    noise:
        ``(M, D, D)`` ``Q_m``.
    """

    initial: np.ndarray
    transition: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    A: np.ndarray
    offsets: np.ndarray
    noise: np.ndarray


class SmoothedClusters(NamedTuple):
    """Forward-backward smoothing of one sequence of ``T`` steps.

    Attributes
    ----------
    posteriors:
        ``(T, M)`` ``P(S_t | X~_{1:T})``, the smoothed cluster distributions.
    filtered:
        ``(T, M)`` ``P(S_t | X~_{1:t})``.
    log_likelihood:
        ``log p(X~_{1:T})`` under the model the query used.
    step_log_likelihood:
        ``(T,)`` ``log p(X~_t | X~_{1:t-1})``.
    """

    posteriors: np.ndarray
    filtered: np.ndarray
    log_likelihood: float
    step_log_likelihood: np.ndarray

    @property
    def map_clusters(self) -> np.ndarray:
        """``(T,)`` the most probable cluster of each step (marginally; see
        :class:`ViterbiPath` for the most probable *path*)."""
        return np.argmax(self.posteriors, axis=1)


class ViterbiPath(NamedTuple):
    """The most probable cluster path (Viterbi).

    Attributes
    ----------
    path:
        ``(T,)`` ``argmax_s P(S_{1:T} = s | X~_{1:T})``.
    log_probability:
        ``log max_s p(S_{1:T} = s, X~_{1:T})``, the joint log-probability of the path
        and the evidence (subtract the log-likelihood for ``log P(path | X~)``).
    """

    path: np.ndarray
    log_probability: float


def _check_choice(value: Any, name: str, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def _as_sequences(gs: Any, D: int) -> tuple[list[np.ndarray], bool]:
    """``gs`` as a list of finite ``(T_i, D)`` arrays, and whether it was one array."""
    if isinstance(gs, (list, tuple)):
        if not gs:
            raise DataFormatError("the list of generalized-state sequences is empty")
        items, single = list(gs), False
    else:
        items, single = [gs], True
    out = []
    for i, x in enumerate(items):
        name = "generalized states" if single else f"generalized states [{i}]"
        a = _real_array(x, name)
        if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] != D:
            raise DataFormatError(f"{name} must be (T, {D}) with T >= 1, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise DataFormatError(f"{name} has NaN or infinite entries")
        out.append(a)
    return out, single


def _emissions_of(params: SequenceParams, seqs: list[np.ndarray], model: str) -> list[np.ndarray]:
    """Per-sequence ``(T_i, M)`` log-likelihoods, with one factorisation for the list."""
    means = np.asarray(params.means, dtype=float)
    covs = np.asarray(params.covariances, dtype=float)
    lengths = [len(x) for x in seqs]
    cuts = np.cumsum(lengths)[:-1]
    if model == "hmm":
        le = factored_logpdf(cholesky_factors(means, covs), np.concatenate(seqs))
        return np.split(le, cuts)
    A = np.asarray(params.A, dtype=float)
    first = factored_logpdf(cholesky_factors(means, covs), np.stack([x[0] for x in seqs]))
    resid = [x[1:] - x[:-1] @ A.T for x in seqs]
    rest = factored_logpdf(
        cholesky_factors(np.asarray(params.offsets, float), np.asarray(params.noise, float)),
        np.concatenate(resid) if sum(lengths) > len(seqs) else np.zeros((0, means.shape[1])),
    )
    rest_parts = np.split(rest, np.cumsum([n - 1 for n in lengths])[:-1])
    return [np.vstack([first[i : i + 1], rest_parts[i]]) for i in range(len(seqs))]


def _pad(L: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack ``(T_i, M)`` log-likelihoods into ``(B, T_max, M)`` (zeros after each end) and
    the ``(B, T_max)`` mask of real steps. A padded step has emission 1 for every
    cluster, which leaves the forward-backward posteriors of the real steps exact."""
    B, M = len(L), L[0].shape[1]
    Tmax = max(len(x) for x in L)
    out = np.zeros((B, Tmax, M))
    valid = np.zeros((B, Tmax), dtype=bool)
    for i, x in enumerate(L):
        out[i, : len(x)] = x
        valid[i, : len(x)] = True
    return out, valid


def _chunks(lengths: np.ndarray, per_step: int, budget: int) -> list[np.ndarray]:
    """Indices of the sequences, sorted by length and cut into batches of at most about
    ``budget`` padded elements (``per_step`` elements per step and sequence)."""
    order = np.argsort(lengths, kind="stable")
    out: list[np.ndarray] = []
    start = 0
    for stop in range(1, len(order) + 1):
        if stop == len(order) or (stop - start + 1) * int(lengths[order[stop]]) * per_step > (
            budget
        ):
            out.append(order[start:stop])
            start = stop
    return out
