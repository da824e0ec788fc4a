"""Short reprs for result containers: arrays shown by shape and dtype, never dumped."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


def brief(value: Any) -> str:
    """``value`` for a repr: arrays as ``array(shape, dtype)``, long lists by length."""
    if isinstance(value, np.ndarray):
        return f"array({value.shape}, {value.dtype})"
    if isinstance(value, (list, tuple)) and len(value) > 4:
        return f"<{type(value).__name__} of {len(value)}>"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return f"{type(value).__name__}(...)"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def dataclass_repr(obj: Any) -> str:
    """``Name(field=..., ...)`` with every field through :func:`brief`.

    >>> from dataclasses import dataclass
    >>> @dataclass(repr=False)
    ... class R:
    ...     x: np.ndarray
    ...     n: int
    ...     __repr__ = dataclass_repr
    >>> R(np.zeros((3, 2)), 4)
    R(x=array((3, 2), float64), n=4)
    """
    fields = ", ".join(
        f"{f.name}={brief(getattr(obj, f.name))}" for f in dataclasses.fields(obj) if f.repr
    )
    return f"{type(obj).__name__}({fields})"
