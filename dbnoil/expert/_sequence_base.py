"""The helpers shared by :mod:`dbnoil.expert.sequence`, :mod:`dbnoil.expert.em` and
:mod:`dbnoil.expert._torch_backend` (kept apart so that none of them imports another in a
cycle): the choices of ``view=`` and ``backend=``, the checked parameters of a query, the
sequences as arrays, their emissions and their padded batches."""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import numpy as np

from dbnoil._core.validation import real_array
from dbnoil.errors import ConfigError, DataFormatError, ModelError
from dbnoil.expert._deprecation import UNSET, warn
from dbnoil.expert.gaussian import cholesky_factors, factored_logpdf
from dbnoil.expert.hmm import check_initial, check_transition
from dbnoil.expert.inference import Initial, initial_distribution
from dbnoil.expert.params import ExpertParams, HasParams, as_params

__all__ = ["BACKENDS", "VIEWS", "Backend", "View"]

View = Literal["hmm", "switching"]
Backend = Literal["numpy", "torch"]
#: The two views of the DBN given the generalized states (see :mod:`dbnoil.expert.sequence`).
VIEWS = ("hmm", "switching")
#: The computation backends.
BACKENDS = ("numpy", "torch")

def view_of(view: Any, model: Any, where: str) -> View:
    """``view``, or the deprecated ``model=`` keyword's value (with a DeprecationWarning)."""
    if model is not UNSET:
        warn(
            f"{where}(model=...) is deprecated: the keyword is view= ('hmm' or 'switching')",
        )
        view = model
    return _check_choice(view, "view", VIEWS)  # type: ignore[return-value]


class SequenceParams(NamedTuple):
    """Deprecated: the sequence queries take an :class:`~dbnoil.expert.params.ExpertParams`
    (``expert.params``) and ``initial=``. A SequenceParams is still accepted for one
    release (its ``initial`` is the first step's distribution, its ``offsets`` the CLG's
    ``B u_m``)."""

    initial: np.ndarray
    transition: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    A: np.ndarray
    offsets: np.ndarray
    noise: np.ndarray


def _from_sequence_params(p: SequenceParams) -> ExpertParams:
    warn(
        "SequenceParams is deprecated: pass an ExpertParams (expert.params) and initial=",
    )
    means = real_array(p.means, "the cluster means", ModelError)
    M, D = means.shape
    d = D // 2
    return ExpertParams(
        initial=p.initial,
        transition=p.transition,
        means=means,
        covariances=p.covariances,
        A=p.A,
        B=np.eye(D),
        inputs=np.asarray(p.offsets, dtype=float),
        noise=p.noise,
        H=np.hstack([np.eye(d), np.zeros((d, D - d))]),
        R=np.eye(d),
        cluster_prior=np.full(M, 1.0 / M),
        dt=1.0,
    )


def query_params(
    params: ExpertParams | HasParams | SequenceParams, initial: Initial
) -> ExpertParams:
    """The parameters of a query, checked, with ``initial`` resolved into ``initial``
    (:func:`~dbnoil.expert.inference.initial_distribution`). A deprecated
    :class:`SequenceParams` brings its own first-step distribution (``initial`` unused)."""
    if isinstance(params, SequenceParams):
        p = _from_sequence_params(params)
        p0 = p.initial
    else:
        p = as_params(params)
        p0 = None
    T = check_transition(p.transition)
    M = T.shape[0]
    if p0 is None:
        p0 = initial_distribution(initial, p)
    return p._replace(initial=check_initial(p0, M), transition=T)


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
        a = real_array(x, name)
        if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] != D:
            raise DataFormatError(f"{name} must be (T, {D}) with T >= 1, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise DataFormatError(f"{name} has NaN or infinite entries")
        out.append(a)
    return out, single


def _emissions_of(params: ExpertParams, seqs: list[np.ndarray], view: str) -> list[np.ndarray]:
    """Per-sequence ``(T_i, M)`` log-likelihoods, with one factorisation for the list."""
    means = np.asarray(params.means, dtype=float)
    covs = np.asarray(params.covariances, dtype=float)
    lengths = [len(x) for x in seqs]
    cuts = np.cumsum(lengths)[:-1]
    if view == "hmm":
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
