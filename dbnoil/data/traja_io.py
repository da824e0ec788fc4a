"""Demonstrations to and from traja, the trajectory-analysis library users may already have.

:func:`to_traja` gives one :class:`traja.TrajaDataFrame` (traja's ``x``, ``y`` and
``time`` columns, and an ``id`` column, the layout ``traja.TrajaCollection`` groups by);
:func:`from_traja` reads such a frame back through
:meth:`Demonstrations.from_dataframe <dbnoil.data.demonstrations.Demonstrations.from_dataframe>`
(so its checks and cleaning options apply). traja works in the plane: demonstrations of
another dimension are refused. traja is optional (``pip install traja``) and imported
only here, when called.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError

__all__ = ["from_traja", "to_traja"]


def _traja() -> Any:
    try:
        import traja
    except ImportError:
        raise ConfigError("traja is not installed: pip install traja") from None
    return traja


def to_traja(demos: Demonstrations, *, id_column: str = "id") -> Any:
    """All demonstrations as one :class:`traja.TrajaDataFrame`, one row per sample.

    Parameters
    ----------
    demos:
        2-D demonstrations.
    id_column:
        The name of the trajectory id column.

    Returns
    -------
    traja.TrajaDataFrame
        Columns ``id_column``, ``x``, ``y``, ``time`` (seconds), in the demonstrations'
        order.

    Raises
    ------
    DataFormatError
        If the positions are not 2-D.
    ConfigError
        If traja is not installed.

    Examples
    --------
    >>> import dbnoil
    >>> demos = dbnoil.simulate_demonstrations(3, seed=0)
    >>> frame = to_traja(demos)
    >>> list(frame.columns), len(frame) == demos.n_samples
    (['id', 'x', 'y', 'time'], True)
    >>> back = from_traja(frame)
    >>> back.ids == demos.ids
    True
    >>> all(np.array_equal(a, b) for a, b in zip(back.positions, demos.positions))
    True
    """
    traja = _traja()
    if demos.dim != 2:
        raise DataFormatError(f"traja works in the plane; these demonstrations are {demos.dim}-D")
    ids = np.concatenate([[i] * len(z) for i, z in zip(demos.ids, demos.positions, strict=True)])
    z = np.concatenate(demos.positions)
    t = np.concatenate(demos.times)
    return traja.TrajaDataFrame(
        {id_column: list(ids) if ids.dtype == object else ids, "x": z[:, 0], "y": z[:, 1], "time": t}
    )


def from_traja(frame: Any, *, id_column: str = "id", **options: Any) -> Demonstrations:
    """Demonstrations from a traja frame with ``x``, ``y``, ``time`` and an id column.

    ``options`` go to :meth:`Demonstrations.from_dataframe
    <dbnoil.data.demonstrations.Demonstrations.from_dataframe>` (``resample``,
    ``max_gap``, ``jumps``, ``min_speed``, ...). A frame without an id column is one
    trajectory (id 0).
    """
    try:
        columns = list(frame.columns)
    except AttributeError:
        raise DataFormatError(f"expected a traja DataFrame, got {type(frame).__name__}") from None
    if id_column not in columns:
        frame = frame.assign(**{id_column: 0})
    ignore = [c for c in frame.columns if c not in (id_column, "x", "y", "time")]
    return Demonstrations.from_dataframe(
        frame, id_column, "time", ["x", "y"], ignore_columns=ignore, **options
    )
