"""The expert's discrete layer for pgmpy: a ``DynamicBayesianNetwork``, and BIF files.

pgmpy's :class:`~pgmpy.models.DynamicBayesianNetwork` takes tabular CPDs only, so the
export is the discrete level of Fig. 1, ``S_0 -> S_1`` (optionally with a discrete
observed node), which pgmpy's ``DBNInference`` can query and its ``simulate`` sample.
pgmpy is imported inside these functions only (importing this module stays cheap).
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Literal

import numpy as np

from dbnoil._core.atomic import atomic_path
from dbnoil.errors import ConfigError, ModelError
from dbnoil.expert.inference import Initial, initial_distribution
from dbnoil.expert.params import ExpertParams, HasParams, as_params

__all__ = ["network_name", "save_bif", "to_pgmpy"]


def network_name(metadata: Any, n_clusters: int) -> str:
    """The network's name: ``metadata["name"]`` when the model has one, else
    ``"dbnoil_expert_{M}_clusters"``."""
    stored = metadata.get("name") if isinstance(metadata, dict) else None
    return stored if isinstance(stored, str) and stored else f"dbnoil_expert_{n_clusters}_clusters"


def _export_initial(params: ExpertParams, initial: Initial | Literal["auto"]) -> np.ndarray:
    """``P(S_0)`` of the export. ``"auto"``: the cluster prior when it is positive for
    every cluster (a fitted model's is), else the uniform distribution, so that evidence
    ``("S", 0) = m`` is possible, and pgmpy's answers finite, for every cluster ``m``."""
    if isinstance(initial, str) and initial == "auto":
        prior = np.asarray(params.cluster_prior, dtype=float)
        if (prior > 0).all():
            return initial_distribution("prior", params)
        return initial_distribution("uniform", params)
    return np.array(initial_distribution(initial, params), dtype=float)


def to_pgmpy(
    params: ExpertParams | HasParams,
    *,
    initial: Initial | Literal["auto"] = "auto",
    state_names: Literal["index", "label"] = "index",
    name: str | None = None,
    emission: np.ndarray | None = None,
    emission_name: str = "O",
) -> Any:
    """The discrete layer as a pgmpy ``DynamicBayesianNetwork``.

    Nodes ``("S", 0)`` and ``("S", 1)`` with :class:`pgmpy.factors.discrete.TabularCPD`
    (pgmpy's layout: one *column* per parent state, so the transition CPD's
    values are ``T.T``). An optional discrete emission table ``(M, K)``,
    ``P(O_t = k | S_t = m)``, adds an observed node ``O`` so that pgmpy's
    ``DBNInference`` can filter discrete evidence.

    Parameters
    ----------
    params:
        The expert's parameters (``expert.params``, or the expert).
    initial:
        The CPD of ``("S", 0)``. ``"auto"`` (the default): the cluster prior, positive
        for every cluster of a fitted model, or the uniform distribution where the prior
        has a zero: evidence ``("S", 0) = m`` from *any* cluster then has a finite
        answer, ``next_cluster_distribution(m, k)``. ``"start"`` (``P(S_0)``, the
        demonstrations' first clusters: zero for most clusters of a fitted model, and
        pgmpy's evidence queries from such a cluster are ``0 / 0 = NaN``), ``"prior"``,
        ``"stationary"`` (zero on the transient clusters of a reducible chain),
        ``"uniform"`` or an ``(M,)`` array
        (:func:`~dbnoil.expert.inference.initial_distribution`).
    state_names:
        ``"index"``: the cluster indices ``0 .. M-1`` (and ``0 .. K-1`` for ``O``),
        which pgmpy's ``simulate`` accepts (its sampler cannot take string states
        under numpy 2); ``"label"``: ``"s0" .. "s{M-1}"`` (and ``"o0" ..``).
    name:
        The network's name (``dbn.name``); by default ``"dbnoil_expert_{M}_clusters"``
        (:meth:`~dbnoil.expert.dbn.ExpertDBN.to_pgmpy` passes :func:`network_name`).
    emission, emission_name:
        The optional ``(M, K)`` table of ``P(O_t = k | S_t = m)`` and its node's name.

    Returns
    -------
    pgmpy.models.DynamicBayesianNetwork
        Checked by pgmpy (``check_model``).

    Raises
    ------
    ConfigError
        A bad ``state_names`` or ``initial``.
    ModelError
        An ``emission`` table of the wrong shape.

    Examples
    --------
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(
    ...     np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1]]), np.stack([np.eye(4)] * 2),
    ...     [[0.9, 0.1], [0.0, 1.0]], initial_probabilities=[1.0, 0.0])
    >>> dbn = to_pgmpy(model.params)
    >>> sorted(dbn.get_cpds(), key=lambda c: str(c.variable))[1].variable
    ('S', 1)
    >>> dbn.get_cpds(("S", 0)).get_values().ravel()  # the cluster prior, positive
    array([0.5, 0.5])
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        from pgmpy.factors.discrete import TabularCPD
        from pgmpy.models import DynamicBayesianNetwork

    p = as_params(params)
    M = p.n_clusters
    if state_names not in ("index", "label"):
        raise ConfigError(f"state_names must be 'index' or 'label', got {state_names!r}")
    p0 = _export_initial(p, initial)
    names: list[Any] = list(range(M)) if state_names == "index" else [f"s{m}" for m in range(M)]
    edges = [(("S", 0), ("S", 1))]
    if emission is not None:
        emission = np.asarray(emission, dtype=float)
        if emission.ndim != 2 or emission.shape[0] != M:
            raise ModelError(f"emission must be ({M}, K), got shape {emission.shape}")
        edges += [(("S", 0), (emission_name, 0)), (("S", 1), (emission_name, 1))]
    dbn = DynamicBayesianNetwork(edges)
    dbn.name = str(network_name(None, M) if name is None else name)
    cpds = [
        TabularCPD(("S", 0), M, p0.reshape(M, 1), state_names={("S", 0): names}),
        TabularCPD(
            ("S", 1),
            M,
            np.asarray(p.transition).T,
            evidence=[("S", 0)],
            evidence_card=[M],
            state_names={("S", 1): names, ("S", 0): names},
        ),
    ]
    if emission is not None:
        K = emission.shape[1]
        onames: list[Any] = list(range(K)) if state_names == "index" else [f"o{k}" for k in range(K)]
        for t in (0, 1):
            cpds.append(
                TabularCPD(
                    (emission_name, t),
                    K,
                    emission.T,
                    evidence=[("S", t)],
                    evidence_card=[M],
                    state_names={(emission_name, t): onames, ("S", t): names},
                )
            )
    dbn.add_cpds(*cpds)
    dbn.check_model()
    return dbn


def save_bif(
    params: ExpertParams | HasParams,
    path: str | os.PathLike[str],
    *,
    name: str | None = None,
    initial: Initial | Literal["auto"] = "auto",
) -> None:
    """Save the discrete layer (its 2-slice unrolled Bayesian network,
    :func:`to_pgmpy`'s ``get_constant_bn()``) as BIF through pgmpy, atomically.

    ``name`` and ``initial`` as in :func:`to_pgmpy`. pgmpy writes no DBN, so the file
    holds the network of ``S_0`` and ``S_1`` (nodes ``S_0``, ``S_1``).

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from dbnoil.expert.dbn import ExpertDBN
    >>> model = ExpertDBN.from_parameters(np.zeros((2, 2)) + [[0, 0], [3, 0]],
    ...                                   np.stack([np.eye(2)] * 2), [[0.5, 0.5], [0, 1.0]])
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     save_bif(model, os.path.join(tmp, "expert.bif"))
    ...     text = open(os.path.join(tmp, "expert.bif")).read()
    >>> "variable S_1" in text
    True
    """
    dbn = to_pgmpy(params, name=name, initial=initial)
    bn = dbn.get_constant_bn()
    bn.name = dbn.name  # get_constant_bn drops the network's name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        from pgmpy.readwrite import BIFWriter
    with atomic_path(path) as tmp:
        BIFWriter(bn).write(str(tmp))
