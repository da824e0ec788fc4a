"""PyTorch backend of the batched sequence queries and of EM's E-step.

``backend="torch"`` in :mod:`dbnoil.expert.sequence` and :func:`dbnoil.expert.em.refine` runs the
same algorithms as the numpy code (emissions through one Cholesky factor per
cluster, the scaled forward-backward recursions and max-product on padded batches)
with torch tensors, in float64 by default, on the ``device`` the caller gives
(``"cpu"`` by default, e.g. ``"cuda"``). Results come back as numpy arrays, equal to
the numpy backend's to rounding (about ``1e-12``).

PyTorch is an optional dependency (the ``torch`` extra, ``pip install 'dbnoil[torch]'``
or ``pip install torch==2.13.0`` for the CPU build); it is imported only here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert._sequence_base import _chunks, _emissions_of
from dbnoil.expert.hmm import ClusterFilterResult, SmoothedClusters, ViterbiPath
from dbnoil.expert.params import ExpertParams

__all__ = ["expected_statistics", "run"]

_LOG_2PI = math.log(2.0 * math.pi)
#: Padded elements per batch on an accelerator (every call there has a fixed cost) and on
#: the CPU (where blocks that stay in cache are faster, as for numpy).
BATCH_ELEMENTS = 1 << 24
CPU_BATCH_ELEMENTS = 1 << 22
#: Elements of the whitened ``(points, M D)`` block of the emissions.
_EMISSION_BLOCK = 1 << 20


def _torch() -> Any:
    try:
        import torch
    except ImportError:
        raise ConfigError(
            "backend='torch' needs PyTorch, which is not installed: pip install torch==2.13.0 "
            "(the CPU build), or install dbnoil's 'torch' extra (pip install 'dbnoil[torch]')"
        ) from None
    return torch


def _setup(device: Any, dtype: Any) -> tuple[Any, Any, Any]:
    torch = _torch()
    try:
        dev = torch.device("cpu" if device is None else device)
    except (RuntimeError, TypeError) as exc:
        raise ConfigError(f"device must name a torch device, got {device!r} ({exc})") from None
    if dtype is None:
        dt = torch.float64
    elif dtype in (torch.float64, "float64"):
        dt = torch.float64
    elif dtype in (torch.float32, "float32"):
        dt = torch.float32
    else:
        raise ConfigError(f"dtype must be torch.float64 or torch.float32, got {dtype!r}")
    return torch, dev, dt


def _budget(dev: Any) -> int:
    return CPU_BATCH_ELEMENTS if dev.type == "cpu" else BATCH_ELEMENTS


def _factors(torch: Any, means: np.ndarray, covs: np.ndarray, dev: Any, dt: Any) -> tuple:
    """``L_m^{-1}`` (rows stacked ``(M D, D)``), the shift ``L_m^{-1} (mean_m - c)`` and the
    log normalisers, with the centre ``c`` (the means' average)."""
    M, D = means.shape
    center = means.mean(axis=0)
    C = torch.as_tensor(np.array(covs, dtype=float), dtype=torch.float64, device=dev)
    L = torch.linalg.cholesky(C)
    eye = torch.eye(D, dtype=torch.float64, device=dev).expand(M, D, D)
    inv = torch.linalg.solve_triangular(L, eye, upper=False)
    mu = torch.as_tensor(means - center, dtype=torch.float64, device=dev)
    shift = torch.einsum("mij,mj->mi", inv, mu).reshape(M * D)
    logdet = 2.0 * torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(-1)
    log_norm = -0.5 * (logdet + D * _LOG_2PI)
    return (
        inv.reshape(M * D, D).to(dt),
        shift.to(dt),
        log_norm.to(dt),
        torch.as_tensor(center, dtype=dt, device=dev),
    )


def _logpdf(torch: Any, fac: tuple, X: Any) -> Any:
    """``(..., M)`` log-densities of ``(..., D)`` points ``X``, in blocks of points."""
    W, shift, log_norm, center = fac
    M = log_norm.shape[0]
    flat = X.reshape(-1, X.shape[-1])
    out = torch.empty((flat.shape[0], M), dtype=X.dtype, device=X.device)
    D = W.shape[0] // M
    # sum of squares over each cluster's D whitened coordinates as one product (torch's
    # reductions over a last axis of size D are slow)
    blocks = torch.repeat_interleave(torch.eye(M, dtype=X.dtype, device=X.device), D, dim=0)
    step = max(1, _EMISSION_BLOCK // W.shape[0])
    for lo in range(0, flat.shape[0], step):
        y = (flat[lo : lo + step] - center) @ W.T - shift
        out[lo : lo + step] = log_norm - 0.5 * ((y * y) @ blocks)
    return out.reshape(*X.shape[:-1], M)


def _padded(torch: Any, seqs: list[np.ndarray], dev: Any, dt: Any) -> tuple[Any, Any]:
    B, D = len(seqs), seqs[0].shape[1]
    n = max(len(x) for x in seqs)
    X = np.zeros((B, n, D))
    valid = np.zeros((B, n), dtype=bool)
    for i, x in enumerate(seqs):
        X[i, : len(x)] = x
        valid[i, : len(x)] = True
    return torch.as_tensor(X, dtype=dt, device=dev), torch.as_tensor(valid, device=dev)


def _emissions(
    torch: Any,
    params: ExpertParams,
    seqs: list[np.ndarray],
    view: str,
    facs: dict[str, tuple],
    dev: Any,
    dt: Any,
) -> tuple[Any, Any, Any]:
    """Padded ``(B, T, M)`` log-likelihoods (0 on padding), the mask and the states."""
    X, valid = _padded(torch, seqs, dev, dt)
    if view == "hmm":
        L = _logpdf(torch, facs["cluster"], X)
    else:
        A = torch.as_tensor(np.array(params.A), dtype=dt, device=dev)
        first = _logpdf(torch, facs["cluster"], X[:, :1])
        rest = _logpdf(torch, facs["noise"], X[:, 1:] - X[:, :-1] @ A.T)
        L = torch.cat([first, rest], dim=1)
    L = torch.where(valid[:, :, None], L, torch.zeros((), dtype=dt, device=dev))
    if not bool(torch.isfinite(L).all()):  # far from every Gaussian: numpy's exact path
        exact = _emissions_of(params, seqs, view)
        Ln = np.zeros(tuple(L.shape))
        for i, x in enumerate(exact):
            Ln[i, : len(x)] = x
        L = torch.as_tensor(Ln, dtype=dt, device=dev)
    return L, valid, X


def _forward_backward(
    torch: Any, p0: Any, Tm: Any, L: Any, valid: Any, index: np.ndarray, backward: bool
) -> dict[str, Any]:
    """The scaled recursions of :func:`dbnoil.expert.sequence._forward_backward`, in torch."""
    B, n, M = L.shape
    if bool(torch.isnan(L).any()) or bool(torch.isposinf(L).any()):
        raise DataFormatError("log-likelihoods contain NaN or +inf")
    mx = torch.where(valid, L.max(dim=2).values, torch.zeros((), dtype=L.dtype, device=L.device))
    if not bool(torch.isfinite(mx).all()):
        b_, t_ = (~torch.isfinite(mx)).nonzero()[0].tolist()
        raise DataFormatError(
            f"evidence at step {t_} of sequence {int(index[b_])} is impossible under every cluster"
        )
    # time-major (n, B, M): each step's block is contiguous
    b = torch.exp(L - mx[:, :, None]).transpose(0, 1).contiguous()
    vt = valid.T.contiguous()
    alpha = torch.empty_like(b)
    c = torch.ones((n, B), dtype=L.dtype, device=L.device)
    one = torch.ones((), dtype=L.dtype, device=L.device)
    a = p0[None, :] * b[0]
    for t in range(n):
        if t:
            a = torch.mm(alpha[t - 1], Tm) * b[t]
        ct = torch.where(vt[t], a.sum(dim=1), one)
        c[t] = ct
        torch.div(a, ct[:, None], out=alpha[t])
    bad = vt & ~(c > 0)
    if bool(bad.any()):
        t_, b_ = bad.nonzero()[0].tolist()
        raise DataFormatError(
            f"evidence at step {t_} of sequence {int(index[b_])} is impossible given the past"
        )
    log_c = torch.where(vt, torch.log(c) + mx.T, torch.zeros_like(c))
    out = {"alpha": alpha.transpose(0, 1), "log_c": log_c.T}
    if not backward:
        return out
    beta = torch.ones_like(b)
    g = torch.zeros_like(b)
    TmT = Tm.T.contiguous()
    zero = torch.zeros((), dtype=L.dtype, device=L.device)
    for t in range(n - 1, 0, -1):
        v = vt[t, :, None]
        g[t] = torch.where(v, b[t] * beta[t] / c[t, :, None], zero)
        beta[t - 1] = torch.where(v, torch.mm(g[t], TmT), one)
    gamma = alpha * beta
    gamma = gamma / gamma.sum(dim=2, keepdim=True)
    out["gamma"] = gamma.transpose(0, 1)
    out["xi"] = (alpha[:-1].reshape(-1, M).T @ g[1:].reshape(-1, M)) * Tm
    return out


def _viterbi(
    torch: Any, p0: Any, Tm: Any, L: Any, valid: Any, index: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    B, n, M = L.shape
    logT = torch.log(Tm)
    delta = torch.log(p0)[None, :] + L[:, 0]
    back = torch.empty((B, n, M), dtype=torch.int64, device=L.device)
    ident = torch.arange(M, device=L.device)[None, :].expand(B, M)
    back[:, 0] = ident
    for t in range(1, n):
        scores = delta[:, :, None] + logT[None]
        best_val, best = scores.max(dim=1)
        v = valid[:, t, None]
        back[:, t] = torch.where(v, best, ident)
        delta = torch.where(v, best_val + L[:, t], delta)
    logp = delta.max(dim=1).values
    if not bool(torch.isfinite(logp).all()):
        i = int((~torch.isfinite(logp)).nonzero()[0, 0])
        raise DataFormatError(f"sequence {int(index[i])} has probability 0 under every path")
    paths = torch.empty((B, n), dtype=torch.int64, device=L.device)
    paths[:, -1] = delta.argmax(dim=1)
    rows = torch.arange(B, device=L.device)
    for t in range(n - 1, 0, -1):
        paths[:, t - 1] = back[rows, t, paths[:, t]]
    return paths.cpu().numpy(), logp.cpu().numpy()


def _prepared(params: ExpertParams, view: str, device: Any, dtype: Any) -> tuple:
    torch, dev, dt = _setup(device, dtype)
    facs = {
        "cluster": _factors(torch, np.array(params.means), np.array(params.covariances), dev, dt)
    }
    if view == "switching":
        facs["noise"] = _factors(torch, np.array(params.offsets), np.array(params.noise), dev, dt)
    p0 = torch.as_tensor(np.array(params.initial), dtype=dt, device=dev)
    Tm = torch.as_tensor(np.array(params.transition), dtype=dt, device=dev)
    return torch, dev, dt, facs, p0, Tm


def run(
    params: ExpertParams,
    seqs: list[np.ndarray],
    view: str,
    what: str,
    *,
    device: Any = None,
    dtype: Any = None,
) -> list[Any]:
    """Per-sequence results of ``what`` (``"filter"``, ``"smooth"``, ``"viterbi"``,
    ``"loglik"``), as the numpy backend returns them."""
    torch, dev, dt, facs, p0, Tm = _prepared(params, view, device, dtype)
    M = p0.shape[0]
    lengths = np.array([len(x) for x in seqs])
    results: list[Any] = [None] * len(seqs)
    per_step = M * (M if what == "viterbi" else 3)
    with torch.no_grad():
        for idx in _chunks(lengths, per_step, _budget(dev)):
            L, valid, _ = _emissions(torch, params, [seqs[i] for i in idx], view, facs, dev, dt)
            if what == "viterbi":
                paths, logp = _viterbi(torch, p0, Tm, L, valid, idx)
                for j, i in enumerate(idx):
                    results[i] = ViterbiPath(paths[j, : lengths[i]].copy(), float(logp[j]))
                continue
            fb = _forward_backward(torch, p0, Tm, L, valid, idx, backward=what == "smooth")
            log_c = fb["log_c"].double().cpu().numpy()
            alpha = fb["alpha"].double().cpu().numpy() if what != "loglik" else None
            gamma = fb["gamma"].double().cpu().numpy() if what == "smooth" else None
            for j, i in enumerate(idx):
                n = lengths[i]
                steps = log_c[j, :n].copy()
                ll = float(steps.sum())
                if what == "loglik":
                    results[i] = ll
                elif what == "filter":
                    results[i] = ClusterFilterResult(alpha[j, :n].copy(), ll, steps)
                else:
                    results[i] = SmoothedClusters(
                        gamma[j, :n].copy(), alpha[j, :n].copy(), ll, steps
                    )
    return results


def expected_statistics(
    params: ExpertParams,
    seqs: list[np.ndarray],
    view: str,
    center: np.ndarray,
    *,
    device: Any = None,
    dtype: Any = None,
) -> tuple:
    """One E-step of :func:`dbnoil.expert.em.refine` in torch: the fields of
    :class:`dbnoil.expert.em.SufficientStatistics`, in order (see
    :func:`dbnoil.expert.em.expected_statistics`)."""
    torch, dev, dt, facs, p0, Tm = _prepared(params, view, device, dtype)
    M, D = np.shape(params.means)
    lengths = np.array([len(x) for x in seqs])
    A = torch.as_tensor(np.array(params.A), dtype=dt, device=dev)
    ctr = torch.as_tensor(center, dtype=dt, device=dev)
    acc = {
        "ll": torch.zeros((), dtype=dt, device=dev),
        "first": torch.zeros(M, dtype=dt, device=dev),
        "trans": torch.zeros((M, M), dtype=dt, device=dev),
        "w": torch.zeros(M, dtype=dt, device=dev),
        "sums": torch.zeros((M, D), dtype=dt, device=dev),
        "squares": torch.zeros((M, D * D), dtype=dt, device=dev),
        "occ": torch.zeros(M, dtype=dt, device=dev),
    }
    with torch.no_grad():
        for idx in _chunks(lengths, 3 * M + D * D, _budget(dev)):
            L, valid, X = _emissions(torch, params, [seqs[i] for i in idx], view, facs, dev, dt)
            fb = _forward_backward(torch, p0, Tm, L, valid, idx, backward=True)
            gamma = fb["gamma"] * valid[:, :, None]
            acc["ll"] += fb["log_c"].sum()
            acc["first"] += gamma[:, 0].sum(0)
            acc["trans"] += fb["xi"]
            acc["occ"] += gamma.sum((0, 1))
            if view == "hmm":
                g, y = gamma.reshape(-1, M), (X - ctr).reshape(-1, D)
            else:
                g, y = gamma[:, 1:].reshape(-1, M), (X[:, 1:] - X[:, :-1] @ A.T).reshape(-1, D)
            acc["w"] += g.sum(0)
            acc["sums"] += g.T @ y
            acc["squares"] += g.T @ (y[:, :, None] * y[:, None, :]).reshape(-1, D * D)
    a = {k: v.double().cpu().numpy() for k, v in acc.items()}
    return (
        float(a["ll"]),
        a["first"],
        a["trans"],
        a["w"],
        a["sums"],
        a["squares"].reshape(M, D, D),
        a["occ"],
        len(seqs),
        int(lengths.sum()),
    )
