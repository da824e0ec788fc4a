"""The expert's file format (an :class:`~dbnoil.expert.dbn.ExpertDBN`'s parameters, training
record, online state and metadata), in the container of :mod:`dbnoil._core.persistence`.

Expert file, ``format = "dbnoil-expert"``, ``format_version = 3``
------------------------------------------------------------------
Version 2 is version 1 with an optional online state (``online`` below). A version 1 file
reads as a version 2 file without one (the container's migration adds ``"online":
null``). Version 3 is version 2 with the container's ``header_sha256`` (the digest of
``header.json``: an edited ``dt``, metadata or online state is refused); version 2 files
are read as they are.

Header keys besides the container's:

``dt`` (number > 0)
    Sampling time in seconds.
``n_clusters`` (int), ``dim`` (int)
    ``M`` and ``d`` (the generalized state has ``D = 2d`` components).
``cpds`` (list)
    The node/CPD layout of the 2-slice template, one object per CPD, in this order:
    ``{"name", "class", "kind", "nodes", "parents", "arrays"}`` where ``nodes`` is
    the list of template nodes ``[variable, slice]`` the CPD belongs to,
    ``parents`` the parents of the first node and ``arrays`` maps the CPD's
    parameter to its array name::

        initial      InitialCPD                    nodes S0      parents -        probabilities
        transition   TransitionCPD                 nodes S1      parents S0       matrix
        emission     ClusterGaussianCPD            nodes X0      parents S0       means, covariances
        dynamics     ConditionalLinearGaussianCPD  nodes X1      parents X0, S1   A, B, inputs, noise
        observation  LinearGaussianCPD             nodes Z0, Z1  parents X0       H, R

    A version 1 reader requires exactly this layout (:func:`expert_layout`).
``cluster_prior`` (str)
    The name of the prior's array, ``"cluster_prior"``.
``training`` (null or object)
    ``null`` when the model has no :class:`~dbnoil.expert.dbn.TrainingRecord`, else the map
    from each record field to its array name ``"training/<field>"``.
``metadata`` (object)
    The model's metadata, which must survive a JSON round trip unchanged.
``online`` (absent, null or object; version 2)
    ``null`` (or absent) when the model keeps no online state, else
    ``{"n_signals": int >= 0, "arrays": {name: "online/<name>"}}``: the
    :class:`~dbnoil.expert.online.OnlineState` (:data:`dbnoil.expert.online.STATE_ARRAYS`),
    GNG-U's signal count in the header and its arrays below.

Arrays (``M`` clusters, ``D = 2d``, ``k`` inputs per cluster, ``N`` training
steps, ``n`` trajectories, ``E`` topology edges):

=================================  ============  ===========================
name                               dtype         shape
=================================  ============  ===========================
``initial/probabilities``          float64       ``(M,)``
``transition/matrix``              float64       ``(M, M)``
``emission/means``                 float64       ``(M, D)``
``emission/covariances``           float64       ``(M, D, D)``
``dynamics/A``                     float64       ``(D, D)``
``dynamics/B``                     float64       ``(D, k)``
``dynamics/inputs``                float64       ``(M, k)``
``dynamics/noise``                 float64       ``(M, D, D)``
``observation/H``                  float64       ``(d, D)``
``observation/R``                  float64       ``(d, d)``
``cluster_prior``                  float64       ``(M,)``
``training/generalized_states``    int or float  ``(N, D)``, finite
``training/generalized_errors``    int or float  ``(N, D + d)``, finite
``training/labels``                int           ``(N,)``, values in ``[0, M)``
``training/lengths``               int           ``(n,)``, ``n >= 1``, each ``>= 1``,
                                                 summing to ``N``
``training/counts``                int or float  ``(M,)``, ``bincount(labels)``
``training/transition_counts``     int or float  ``(M, M)``, the ``s_t -> s_{t+1}``
                                                 counts within trajectories
``training/dwell_time``            int or float  ``(M,)``, mean run length (steps)
``training/edges``                 int           ``(E, 2)``, values in ``[0, M)``
=================================  ============  ===========================

and, with an online state (``F`` GNG-U features):

=================================  ============  ===========================
``online/gng/nodes``               float64       ``(M, F)``
``online/gng/ages``                int64         ``(M, M)`` symmetric, ``-1`` or ``>= 0``
``online/gng/errors``              float64       ``(M,)``
``online/gng/utilities``           float64       ``(M,)``
``online/weights``                 float64       ``(F,)``
``online/stats/counts``            float64       ``(M,)``, positive
``online/stats/means``             float64       ``(M, D)``
``online/stats/scatter``           float64       ``(M, D, D)``
``online/stats/first``             float64       ``(M,)``
``online/stats/transitions``       float64       ``(M, M)``
``online/stats/step_counts``       float64       ``(M,)``
``online/stats/step_sums``         float64       ``(M, D)``
``online/stats/step_squares``      float64       ``(M, D, D)``
=================================  ============  ===========================

The ``training/*`` arrays are present exactly when ``training`` is not null; the
training arrays keep the dtype they were saved with. The record must be the one
its labels imply: ``counts`` the members per cluster, ``transition_counts`` the
transitions between consecutive steps of the same trajectory (the ``lengths``
split the concatenated arrays), ``dwell_time`` each cluster's mean run length
within the trajectories (``0`` exactly for clusters without members); every
number finite, every count a non-negative integer. A loaded model is identical
to the saved one bit for bit: parameters, ``dt``, cluster prior, metadata and
training record.

Errors
------
:meth:`ExpertDBN.load <dbnoil.expert.dbn.ExpertDBN.load>` raises
:class:`~dbnoil.errors.ModelFormatError`, with the file named, for every way a file
can be wrong: the container's (see :mod:`dbnoil._core.persistence`), a missing or
unexpected array, a refused dtype, inconsistent shapes, or a model that fails
:meth:`~dbnoil.expert.dbn.ExpertDBN.check_model` (the :class:`~dbnoil.errors.ModelError`
is chained as the cause). :meth:`ExpertDBN.save <dbnoil.expert.dbn.ExpertDBN.save>` raises
:class:`~dbnoil.errors.ModelError` for a model that cannot be stored faithfully
(invalid parameters, metadata that is not JSON-ready, an inconsistent training
record) before it touches the file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from dbnoil._core.persistence import RESERVED_KEYS, format_error, register_format, same_layout
from dbnoil._core.validation import is_finite_number
from dbnoil.config import WorldConfig
from dbnoil.errors import ConfigError, ModelError
from dbnoil.expert.cpds import (
    ClusterGaussianCPD,
    ConditionalLinearGaussianCPD,
    InitialCPD,
    LinearGaussianCPD,
    TransitionCPD,
    check_model_cpds,
)
from dbnoil.expert.online import (
    STATE_ARRAYS,
    OnlineState,
    state_arrays,
    state_from_arrays,
    state_problems,
)
from dbnoil.expert.params import ExpertLike, ExpertParams, TrainingRecord, as_params

__all__ = [
    "EXPERT_FORMAT",
    "EXPERT_FORMAT_VERSION",
    "ExpertParts",
    "expert_layout",
    "expert_parts",
    "expert_payload",
]

PathLike = str | os.PathLike[str]

EXPERT_FORMAT = "dbnoil-expert"
EXPERT_FORMAT_VERSION = 3

_CPDS: tuple[tuple[str, type, tuple[tuple[str, int], ...]], ...] = (
    ("initial", InitialCPD, (("S", 0),)),
    ("transition", TransitionCPD, (("S", 1),)),
    ("emission", ClusterGaussianCPD, (("X", 0),)),
    ("dynamics", ConditionalLinearGaussianCPD, (("X", 1),)),
    ("observation", LinearGaussianCPD, (("Z", 0), ("Z", 1))),
)
_CPD_FIELDS: dict[str, tuple[str, ...]] = {
    "initial": ("probabilities",),
    "transition": ("matrix",),
    "emission": ("means", "covariances"),
    "dynamics": ("A", "B", "inputs", "noise"),
    "observation": ("H", "R"),
}
_TRAINING_FIELDS = (
    "generalized_states",
    "generalized_errors",
    "labels",
    "lengths",
    "counts",
    "transition_counts",
    "dwell_time",
    "edges",
)
_TRAINING_INT_FIELDS = frozenset({"labels", "lengths", "edges"})
_EXPERT_KEYS = ("dt", "n_clusters", "dim", "cpds", "cluster_prior", "training", "metadata")
#: Keys a header may hold beside :data:`_EXPERT_KEYS` (version 2).
_OPTIONAL_KEYS = ("online",)


def expert_layout() -> list[dict[str, Any]]:
    """The node/CPD layout stored in (and required of) a version 1 expert header."""
    out = []
    for name, cls, nodes in _CPDS:
        out.append(
            {
                "name": name,
                "class": cls.__name__,
                "kind": cls.kind,
                "nodes": [[v, t] for v, t in nodes],
                "parents": [[v, t] for v, t in cls.parents],
                "arrays": {field: f"{name}/{field}" for field in _CPD_FIELDS[name]},
            }
        )
    return out


def _training_names() -> dict[str, str]:
    return {field: f"training/{field}" for field in _TRAINING_FIELDS}


def _dtype_problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    problems = []
    for name, arr in arrays.items():
        dtype = arr.dtype
        if name.startswith("training/"):
            field = name.split("/", 1)[1]
            if field in _TRAINING_INT_FIELDS and dtype.kind not in "iu":
                problems.append(f"array {name!r} has dtype {dtype}, expected an integer dtype")
            elif dtype.kind not in "iuf":
                problems.append(
                    f"array {name!r} has dtype {dtype}, expected an integer or float dtype"
                )
        elif name == "online/gng/ages":
            if dtype != np.int64:
                problems.append(f"array {name!r} has dtype {dtype}, expected int64")
        elif dtype != np.float64:
            problems.append(f"array {name!r} has dtype {dtype}, expected float64")
    return problems


def _shape_problems(arrays: Mapping[str, np.ndarray], training: bool) -> list[str]:
    """Shapes and index ranges that the model's classes take for granted."""
    means = arrays["emission/means"]
    if means.ndim != 2 or means.shape[0] < 1 or means.shape[1] < 2 or means.shape[1] % 2:
        return [f"'emission/means' must be (M, 2d) with M >= 1 and d >= 1, got {means.shape}"]
    M, D = means.shape
    d = D // 2
    B = arrays["dynamics/B"]
    if B.ndim != 2:
        return [f"'dynamics/B' must be a matrix (D, k), got {B.shape}"]
    k = B.shape[1]
    expected: dict[str, tuple[int, ...]] = {
        "initial/probabilities": (M,),
        "transition/matrix": (M, M),
        "emission/covariances": (M, D, D),
        "dynamics/A": (D, D),
        "dynamics/B": (D, k),
        "dynamics/inputs": (M, k),
        "dynamics/noise": (M, D, D),
        "observation/H": (d, D),
        "observation/R": (d, d),
        "cluster_prior": (M,),
    }
    problems = [
        f"{name!r} is {arrays[name].shape}, expected {shape} (M={M}, D={D}, k={k})"
        for name, shape in expected.items()
        if arrays[name].shape != shape
    ]
    if not training or problems:
        return problems
    t = {field: arrays[f"training/{field}"] for field in _TRAINING_FIELDS}
    gs = t["generalized_states"]
    if gs.ndim != 2 or gs.shape[1] != D:
        return [f"'training/generalized_states' is {gs.shape}, expected (N, {D})"]
    N = gs.shape[0]
    ge = t["generalized_errors"]
    if ge.shape != (N, D + d):
        problems.append(f"'training/generalized_errors' is {ge.shape}, expected ({N}, {D + d})")
    for field, shape in (
        ("labels", (N,)),
        ("counts", (M,)),
        ("transition_counts", (M, M)),
        ("dwell_time", (M,)),
    ):
        if t[field].shape != shape:
            problems.append(f"'training/{field}' is {t[field].shape}, expected {shape}")
    lengths, edges, labels = t["lengths"], t["edges"], t["labels"]
    if lengths.ndim != 1:
        problems.append(f"'training/lengths' is {lengths.shape}, expected (n,)")
    if edges.ndim != 2 or edges.shape[1] != 2:
        problems.append(f"'training/edges' is {edges.shape}, expected (E, 2)")
    if problems or _dtype_problems({f"training/{f}": t[f] for f in _TRAINING_INT_FIELDS}):
        return problems
    # an exact sum: an int64 sum wraps (four lengths of 2^62 + N/4 "sum" to N)
    if lengths.size < 1 or (lengths < 1).any() or sum(lengths.tolist()) != N:
        problems.append(
            f"'training/lengths' must hold at least one trajectory, each of length >= 1, "
            f"summing to N = {N}"
        )
    if labels.size and (labels.min() < 0 or labels.max() >= M):
        problems.append(f"'training/labels' must lie in [0, {M})")
    if edges.size and (edges.min() < 0 or edges.max() >= M):
        problems.append(f"'training/edges' must lie in [0, {M})")
    return problems


def _training_problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """The training record's values (its shapes, dtypes and index ranges checked first).

    Everything must be finite and the counts and dwell times those that the labels
    and trajectory lengths imply (see the module docstring).
    """
    t = {field: arrays[f"training/{field}"] for field in _TRAINING_FIELDS}
    M = arrays["emission/means"].shape[0]
    problems = []
    for field in ("generalized_states", "generalized_errors"):
        bad = ~np.isfinite(t[field]).all(axis=1)
        if bad.any():
            problems.append(
                f"'training/{field}' has NaN or infinite values (first at row {int(np.argmax(bad))})"
            )
    labels = t["labels"].astype(np.int64)
    lengths = t["lengths"].astype(np.int64)

    def count_problem(field: str, expected: np.ndarray, what: str) -> None:
        arr = t[field]
        if not np.all(np.isfinite(arr)):
            problems.append(f"'training/{field}' has NaN or infinite values")
        elif (arr < 0).any() or not np.all(arr == np.floor(arr)):
            problems.append(f"'training/{field}' must hold non-negative integers")
        elif not np.array_equal(arr, expected):
            where = tuple(int(i) for i in np.argwhere(arr != expected)[0])
            index = where[0] if len(where) == 1 else where
            problems.append(
                f"'training/{field}' must be {what}; entry {index} is "
                f"{arr[where]:g}, the labels give {expected[where]:g}"
            )

    count_problem("counts", np.bincount(labels, minlength=M), "the members per cluster")
    traj = np.repeat(np.arange(lengths.size), lengths)
    same = traj[1:] == traj[:-1]
    tc = np.zeros((M, M), dtype=np.int64)
    np.add.at(tc, (labels[:-1][same], labels[1:][same]), 1)
    count_problem(
        "transition_counts", tc, "the s_t -> s_t+1 counts within the trajectories of the labels"
    )
    dwell = t["dwell_time"]
    if not np.all(np.isfinite(dwell)):
        problems.append("'training/dwell_time' has NaN or infinite values")
    elif (dwell < 0).any():
        problems.append("'training/dwell_time' must be non-negative")
    else:
        new_run = np.r_[True, ~same | (labels[1:] != labels[:-1])]
        runs = np.bincount(labels[new_run], minlength=M)
        members = np.bincount(labels, minlength=M)
        expected = np.zeros(M)
        np.divide(members, runs, out=expected, where=runs > 0)
        bad = ~np.isclose(dwell, expected, rtol=1e-9, atol=1e-12)
        if bad.any():
            m = int(np.argmax(bad))
            why = "it has no members" if members[m] == 0 else f"{members[m]} member(s)"
            problems.append(
                f"'training/dwell_time' must be each cluster's mean run length (steps; 0 "
                f"without members): cluster {m} has {float(dwell[m]):g}, the labels give "
                f"{expected[m]:g} ({why})"
            )
    return problems


def _metadata_json(metadata: Any) -> str:
    if not isinstance(metadata, dict):
        raise ModelError(f"metadata must be a dict, got {type(metadata).__name__}")
    try:
        text = json.dumps(metadata, allow_nan=False)
    except (TypeError, ValueError, RecursionError) as exc:
        raise ModelError(f"metadata is not JSON-ready ({exc})") from exc
    if json.loads(text) != metadata:
        raise ModelError(
            "metadata would not survive JSON unchanged (tuples, non-string keys or "
            "other non-JSON values); use lists, string keys, str, int, float, bool, None"
        )
    return text


class ExpertParts(NamedTuple):
    """What an expert file holds: the parameters, the training record (or None), the
    metadata and the online state (or None) (:func:`expert_parts`)."""

    params: ExpertParams
    training: TrainingRecord | None
    metadata: dict[str, Any]
    online: OnlineState | None = None


def _online_names() -> dict[str, str]:
    return {name: f"online/{name}" for name in STATE_ARRAYS}


def _cpds_of(params: ExpertParams) -> list[Any]:
    return [
        InitialCPD(params.initial),
        TransitionCPD(params.transition),
        ClusterGaussianCPD(params.means, params.covariances),
        ConditionalLinearGaussianCPD(params.A, params.B, params.inputs, params.noise),
        LinearGaussianCPD(params.H, params.R),
    ]


#: Each CPD's parameter (the file's ``<cpd>/<field>``) in the parameters bundle.
_PARAMS_FIELD = {
    "initial/probabilities": "initial",
    "transition/matrix": "transition",
    "emission/means": "means",
    "emission/covariances": "covariances",
    "dynamics/A": "A",
    "dynamics/B": "B",
    "dynamics/inputs": "inputs",
    "dynamics/noise": "noise",
    "observation/H": "H",
    "observation/R": "R",
    "cluster_prior": "cluster_prior",
}


def expert_payload(
    expert: ExpertLike, path: PathLike = "<memory>"
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The expert's header keys and arrays, as ``ExpertDBN.save`` stores them.

    ``expert`` is a model (its ``params``, ``training`` and ``metadata``). Other file
    kinds (a learner's checkpoint) embed an expert with these, under their own prefix;
    :func:`expert_parts` reads them back. ``path`` only names the destination in error
    messages. Raises :class:`~dbnoil.errors.ModelError` for a model that cannot be stored
    faithfully.
    """
    where = f"cannot save {os.fspath(path)}"
    try:
        params = as_params(expert)
        if not is_finite_number(params.dt) or not params.dt > 0:
            raise ModelError(f"dt must be a positive number, got {params.dt!r}")
        check_model_cpds(*_cpds_of(params), cluster_prior=np.asarray(params.cluster_prior))
        metadata_text = _metadata_json(getattr(expert, "metadata", None))
    except ModelError as exc:
        raise ModelError(f"{where}: {exc}") from exc
    arrays: dict[str, np.ndarray] = {
        name: np.asarray(getattr(params, field)) for name, field in _PARAMS_FIELD.items()
    }
    record_obj = getattr(expert, "training", None)
    training = None
    if record_obj is not None:
        if not isinstance(record_obj, TrainingRecord):
            raise ModelError(f"{where}: training must be a TrainingRecord")
        training = _training_names()
        record = record_obj.arrays()
        for field, name in training.items():
            arrays[name] = np.asarray(record[field])
    problems = _dtype_problems(arrays)
    if not problems:
        problems = _shape_problems(arrays, training is not None)
    if not problems and training is not None:
        problems = _training_problems(arrays)
    if problems:
        raise ModelError(f"{where}:\n  - " + "\n  - ".join(problems))
    online = getattr(expert, "online", None)
    online_header = None
    if online is not None:
        if not isinstance(online, OnlineState):
            raise ModelError(f"{where}: online must be an OnlineState")
        problems = state_problems(online, params.n_clusters, np.shape(params.means)[1])
        if problems:
            raise ModelError(f"{where}:\n  - " + "\n  - ".join(problems))
        for name, arr in state_arrays(online).items():
            arrays[f"online/{name}"] = arr
        online_header = {"n_signals": int(online.gng.n_signals), "arrays": _online_names()}
    header = {
        "dt": float(params.dt),
        "n_clusters": int(params.n_clusters),
        "dim": int(params.dim),
        "cpds": expert_layout(),
        "cluster_prior": "cluster_prior",
        "training": training,
        "metadata": json.loads(metadata_text),
    }
    if online_header is not None:  # a model without one keeps version 1's header keys
        header["online"] = online_header
    return header, arrays


def expert_parts(
    path: PathLike, header: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
) -> ExpertParts:
    """Validate an expert's header keys and arrays; return what builds the model.

    The inverse of :func:`expert_payload`: the :class:`ExpertParts` (parameters,
    training record or None, metadata);
    :func:`dbnoil.expert.dbn.expert_from_payload` builds the model from them. Every
    problem raises :class:`~dbnoil.errors.ModelFormatError` naming ``path``.
    """
    missing = [key for key in _EXPERT_KEYS if key not in header]
    if missing:
        raise format_error(path, f"header.json lacks {', '.join(repr(k) for k in missing)}")
    unknown = sorted(set(header) - set(_EXPERT_KEYS) - set(_OPTIONAL_KEYS) - set(RESERVED_KEYS))
    if unknown:
        raise format_error(path, f"header.json has unknown key(s) {unknown}")
    dt = header["dt"]
    if (
        not isinstance(dt, (int, float))
        or not is_finite_number(dt)  # also an integer beyond the float range
        or not dt > 0
    ):
        raise format_error(path, f"header.json: dt must be a positive number, got {dt!r}")
    if not isinstance(header["metadata"], dict):
        raise format_error(path, "header.json: metadata must be a JSON object")
    world = header["metadata"].get("world")
    if world is not None:  # checked here, so that train never meets a bad one unnamed
        try:
            if not isinstance(world, dict):
                raise ConfigError(f"must be a JSON object, got {type(world).__name__}")
            WorldConfig(**world)
        except (ConfigError, TypeError) as exc:
            raise format_error(path, f"header.json: metadata['world'] is not a world ({exc})") from exc
    if header["cpds"] != expert_layout():
        raise format_error(path, "header.json: the node/CPD layout differs from format version 1's")
    if header["cluster_prior"] != "cluster_prior":
        raise format_error(path, "header.json: cluster_prior must name the array 'cluster_prior'")
    has_training = header["training"] is not None
    if has_training and header["training"] != _training_names():
        raise format_error(
            path,
            "header.json: training must be null or map each record field to 'training/<field>'",
        )
    online_header = header.get("online")
    has_online = online_header is not None
    if has_online:
        n_signals = online_header.get("n_signals") if isinstance(online_header, dict) else None
        if (
            not isinstance(online_header, dict)
            or set(online_header) != {"n_signals", "arrays"}
            or online_header["arrays"] != _online_names()
            or type(n_signals) is not int
            or n_signals < 0
        ):
            raise format_error(
                path,
                "header.json: online must be null or {n_signals: int >= 0, arrays: "
                "{name: 'online/<name>'}}",
            )
    needed = [f"{name}/{field}" for name, _, _ in _CPDS for field in _CPD_FIELDS[name]]
    needed.append("cluster_prior")
    if has_training:
        needed += list(_training_names().values())
    if has_online:
        needed += list(_online_names().values())
    absent = [name for name in needed if name not in arrays]
    if absent:
        raise format_error(path, f"missing array(s) {absent}")
    extra = sorted(set(arrays) - set(needed))
    if extra:
        raise format_error(path, f"unexpected array(s) {extra}")
    problems = _dtype_problems(arrays)
    if problems:
        raise format_error(path, "wrong dtype: " + "; ".join(problems))
    problems = _shape_problems(arrays, has_training)
    if problems:
        raise format_error(path, "inconsistent shapes: " + "; ".join(problems))
    if has_training:
        problems = _training_problems(arrays)
        if problems:
            raise format_error(path, "invalid training record: " + "; ".join(problems))
    M, d = arrays["emission/means"].shape[0], arrays["observation/H"].shape[0]
    if (
        type(header["n_clusters"]) is not int
        or type(header["dim"]) is not int
        or header["n_clusters"] != M
        or header["dim"] != d
    ):
        raise format_error(
            path,
            f"inconsistent shapes: header.json says n_clusters={header['n_clusters']!r}, "
            f"dim={header['dim']!r} but the arrays have M={M}, d={d}",
        )
    training = None
    if has_training:
        training = TrainingRecord(
            **{field: arrays[f"training/{field}"] for field in _TRAINING_FIELDS}
        )
    params = ExpertParams(**{f: arrays[n] for n, f in _PARAMS_FIELD.items()}, dt=float(dt))
    online = None
    if has_online:
        online_arrays = {name: arrays[f"online/{name}"] for name in STATE_ARRAYS}
        online = state_from_arrays(online_arrays, online_header["n_signals"])
        problems = state_problems(online, M, arrays["emission/means"].shape[1])
        if problems:
            raise format_error(path, "invalid online state: " + "; ".join(problems))
    return ExpertParts(params, training, header["metadata"], online)


def _v1_to_v2(
    header: dict[str, Any], arrays: dict[str, np.ndarray]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A version 1 file is a version 2 file without an online state."""
    return {**header, "online": None}, arrays


register_format(
    "expert", EXPERT_FORMAT_VERSION, {1: _v1_to_v2, 2: same_layout}, header_digest_since=3
)
