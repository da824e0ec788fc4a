"""Magnitude checks: the parameters under which an expert's queries stay finite.

:meth:`~dbnoil.expert.dbn.ExpertDBN.check_model` asks that the parameters be a valid DBN
(finite, stochastic, positive definite). A valid model can still be absurd: with
``dynamics/A`` at ``1e300`` every prediction overflows to ``inf`` and the costs
built on them turn to NaN, silently. :func:`check_magnitudes` refuses such a model
at load, naming the parameter, by these rules (each derived from the float range,
``~1.8e308``, and the CLI's largest horizon, ``k = 10,000`` steps):

* every real entry (means, covariances, the dynamics ``A``, ``B``, inputs and
  noise, the observation ``H`` and ``R``, the training record's states and errors)
  is finite and at most :data:`MAX_PARAMETER` = ``1e50`` in magnitude, so that a
  product of up to six of them (a covariance propagated through ``A``, a squared
  Mahalanobis distance) stays below ``1e300``;
* every covariance (``emission/covariances``, ``dynamics/noise``,
  ``observation/R``) has eigenvalues in ``[MIN_EIGENVALUE, MAX_PARAMETER]`` =
  ``[1e-100, 1e50]``, so that its inverse is at most ``1e100`` and a Mahalanobis
  distance of the largest residual, ``1e50^2 * 1e100``, stays finite;
* the spectral radius of ``dynamics/A`` is at most :data:`MAX_SPECTRAL_RADIUS` =
  ``1.02``: a covariance grows like ``rho^(2k)`` over a ``k``-step prediction, and
  ``1.02^20000 * 1e50 < 1e300`` (the null-force model's ``A`` has radius 1);
* ``dt`` lies in ``[1e-6, 1e6]`` s (:data:`dbnoil.config.MIN_DT`, ``MAX_DT``).

It also answers where a query state stands: :func:`nearest_mahalanobis` and
:data:`FAR_MAHALANOBIS`. Beyond that distance from every cluster each emission
density is below the smallest float relative to its peak (``exp(-d^2 / 2) <
2.2e-308``): the model holds no information there, and the activated cluster
(eq. (5), the nearest centroid) and the posterior's mode (the smallest Mahalanobis
distance) may name different clusters; :func:`far_state_note` says so in words.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from dbnoil.config import MAX_DT, MIN_DT
from dbnoil.errors import DataFormatError, DbnoilError, ModelFormatError
from dbnoil.expert.inference import cluster_posterior, nearest_cluster
from dbnoil.expert.params import ExpertParams, HasParams, as_params

__all__ = [
    "FAR_MAHALANOBIS",
    "MAX_PARAMETER",
    "MAX_SPECTRAL_RADIUS",
    "MIN_EIGENVALUE",
    "check_magnitudes",
    "check_near_clusters",
    "expert_arrays",
    "far_state_note",
    "magnitude_problems",
    "nearest_mahalanobis",
]

#: Largest magnitude of any real parameter entry.
MAX_PARAMETER = 1e50
#: Smallest eigenvalue of any covariance.
MIN_EIGENVALUE = 1e-100
#: Largest spectral radius of ``dynamics/A``.
MAX_SPECTRAL_RADIUS = 1.02
#: Mahalanobis distance beyond which every density underflows relative to its peak:
#: ``sqrt(-2 log(2.2250738585072014e-308))``.
FAR_MAHALANOBIS = math.sqrt(-2.0 * math.log(2.2250738585072014e-308))

_COVARIANCES = ("emission/covariances", "dynamics/noise", "observation/R")
#: Each parameter's name in an expert file.
_FILE_NAMES = {
    "initial": "initial/probabilities",
    "transition": "transition/matrix",
    "means": "emission/means",
    "covariances": "emission/covariances",
    "A": "dynamics/A",
    "B": "dynamics/B",
    "inputs": "dynamics/inputs",
    "noise": "dynamics/noise",
    "H": "observation/H",
    "R": "observation/R",
    "cluster_prior": "cluster_prior",
}


def expert_arrays(expert: ExpertParams | HasParams) -> dict[str, np.ndarray]:
    """The expert's arrays under their file names (``"dynamics/A"``, ``"training/labels"``,
    ...): its parameters, and its training record when it has one."""
    p = as_params(expert)
    arrays = {name: np.asarray(getattr(p, field)) for field, name in _FILE_NAMES.items()}
    training = getattr(expert, "training", None)
    if training is not None:
        for field, value in training.arrays().items():
            arrays[f"training/{field}"] = np.asarray(value)
    return arrays


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def magnitude_problems(arrays: Mapping[str, Any], dt: float | None = None) -> list[str]:
    """What breaks the rules of the module docstring, one line per parameter (empty: none).

    Parameters
    ----------
    arrays:
        Parameter name (the expert file's, e.g. ``"dynamics/A"``) to array. Names
        the rules do not know are checked for finiteness and magnitude only.
    dt:
        The sampling time, when known.
    """
    problems: list[str] = []
    for name, value in arrays.items():
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf" or arr.size == 0:
            continue
        a = arr.astype(float, copy=False)
        if not np.all(np.isfinite(a)):
            problems.append(f"{name} has non-finite entries")
            continue
        big = float(np.abs(a).max())
        if big > MAX_PARAMETER:
            problems.append(
                f"{name} has entries of magnitude {_fmt(big)}, beyond {_fmt(MAX_PARAMETER)} "
                "(queries on it would overflow)"
            )
            continue
        if name in _COVARIANCES and a.ndim >= 2 and a.shape[-1] == a.shape[-2]:
            sym = 0.5 * (a + np.swapaxes(a, -1, -2))
            eig = np.linalg.eigvalsh(sym)
            lo, hi = float(eig.min()), float(eig.max())
            if lo < MIN_EIGENVALUE or hi > MAX_PARAMETER:
                problems.append(
                    f"{name} has eigenvalues in [{_fmt(lo)}, {_fmt(hi)}], outside "
                    f"[{_fmt(MIN_EIGENVALUE)}, {_fmt(MAX_PARAMETER)}] (its inverse or its "
                    "Mahalanobis distances would overflow)"
                )
        if name == "dynamics/A" and a.ndim == 2 and a.shape[0] == a.shape[1]:
            radius = float(np.abs(np.linalg.eigvals(a)).max()) if a.size else 0.0
            if radius > MAX_SPECTRAL_RADIUS:
                problems.append(
                    f"dynamics/A has spectral radius {_fmt(radius)} > {MAX_SPECTRAL_RADIUS} "
                    "(k-step predictions grow like radius^k and overflow)"
                )
    if dt is not None:
        try:
            v = float(dt)
        except (TypeError, ValueError, OverflowError):
            v = math.nan
        if not (MIN_DT <= v <= MAX_DT):
            problems.append(f"dt = {dt!r:.40} s is outside [{MIN_DT:g}, {MAX_DT:g}]")
    return problems


def check_magnitudes(
    model: Any,
    *,
    path: str | os.PathLike[str] | None = None,
    error_cls: type[DbnoilError] = ModelFormatError,
) -> None:
    """Refuse a model whose parameters are finite but absurd (see the module docstring).

    Parameters
    ----------
    model:
        An expert (its :class:`~dbnoil.expert.params.ExpertParams`, or the model), or a
        mapping of the expert file's array names to arrays (what a loader holds before
        building the model).
    path:
        The file, named in the message.
    error_cls:
        The exception raised (a loader's :class:`~dbnoil.errors.ModelFormatError`).

    Raises
    ------
    error_cls
        Naming every parameter out of bounds.

    Examples
    --------
    >>> import numpy as np
    >>> check_magnitudes({"dynamics/A": np.eye(2)})
    >>> check_magnitudes({"dynamics/A": np.full((2, 2), 1e300)})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    dbnoil.errors.ModelFormatError: dynamics/A has entries of magnitude 1e+300, beyond 1e+50 ...
    """
    if isinstance(model, Mapping):
        arrays, dt = model, None
    else:
        arrays, dt = expert_arrays(model), as_params(model).dt
    problems = magnitude_problems(arrays, dt)
    if problems:
        prefix = f"{os.fspath(path)}: " if path is not None else ""
        exc = error_cls(prefix + "; ".join(problems))
        exc.path = None if path is None else os.fspath(path)  # type: ignore[attr-defined]
        raise exc


def nearest_mahalanobis(expert: ExpertParams | HasParams, x: Any) -> np.ndarray | float:
    """The Mahalanobis distance from generalized state(s) ``x`` to the nearest cluster.

    ``x``: ``(D,)`` or ``(B, D)``. Computed on exactly rescaled residuals, so it is
    finite for every finite ``x`` whose whitened residuals fit a float (``inf``
    beyond). Returns a float for one state, ``(B,)`` otherwise.
    """
    p = as_params(expert)
    means = np.asarray(p.means, dtype=float)
    covs = np.asarray(p.covariances, dtype=float)
    xb = np.asarray(x, dtype=float)
    single = xb.ndim == 1
    xb = np.atleast_2d(xb)
    L = np.linalg.cholesky(covs)
    with np.errstate(over="ignore", invalid="ignore"):
        diff = xb[:, None, :] - means[None]
        y = np.linalg.solve(L[None], diff[..., None])[..., 0]  # (B, M, D)
        s = np.abs(y).max(axis=(1, 2))
        s = np.where((s > 0) & np.isfinite(s), s, 1.0)[:, None]
        d = s * np.sqrt(np.einsum("bmd,bmd->bm", y / s[:, :, None], y / s[:, :, None]))
    d = np.where(np.isfinite(d), d, np.inf).min(axis=1)
    return float(d[0]) if single else d


def far_state_note(expert: ExpertParams | HasParams, x: Any) -> str | None:
    """A sentence when ``x`` is beyond :data:`FAR_MAHALANOBIS` from every cluster, else None.

    It gives the distance, the activated cluster (eq. (5)) and the posterior's mode,
    which there need not agree.
    """
    d = nearest_mahalanobis(expert, x)
    if d <= FAR_MAHALANOBIS:
        return None
    p = as_params(expert)
    act = int(nearest_cluster(p.means, x))
    try:
        mode: str = str(int(np.argmax(cluster_posterior(p.means, p.covariances, p.cluster_prior, x))))
    except DbnoilError:
        mode = "undefined (the distances overflow)"
    dist = "beyond the float range" if not math.isfinite(d) else f"{d:.3g}"
    return (
        f"the state is far from every cluster (Mahalanobis distance {dist} > "
        f"{FAR_MAHALANOBIS:.1f}: every density underflows); the model says nothing there: "
        f"activated cluster (eq. (5), nearest centroid) {act}, posterior mode {mode}"
    )


def check_near_clusters(
    expert: ExpertParams | HasParams, x: Any, max_distance: float = FAR_MAHALANOBIS
) -> None:
    """Raise :class:`~dbnoil.errors.DataFormatError` for a state the model says nothing about.

    For callers that want an error rather than a note (:func:`far_state_note`)
    when generalized state(s) ``x`` lie beyond ``max_distance`` Mahalanobis units
    from every cluster; the message names the first such state and gives its
    distance, activated cluster and posterior mode.
    """
    xb = np.atleast_2d(np.asarray(x, dtype=float))
    d = np.atleast_1d(nearest_mahalanobis(expert, xb))
    far = np.flatnonzero(~(d <= max_distance))
    if far.size:
        i = int(far[0])
        note = far_state_note(expert, xb[i]) if max_distance == FAR_MAHALANOBIS else None
        what = note or f"the state is {d[i]:.3g} Mahalanobis units from every cluster"
        raise DataFormatError(f"x[{i}]: {what} (the limit is {max_distance:.3g})")
