"""Small argument checks shared by the modules (the config has its own, per field)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dbnoil.errors import ConfigError

__all__ = ["finite_number"]


def finite_number(name: str, value: Any, *, positive: bool = False) -> float:
    """``value`` as a float if it is a real, finite number ``>= 0`` (``> 0`` when
    ``positive``); booleans are refused. Otherwise a :class:`ConfigError` naming ``name``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )
    if ok:
        value = float(value)
        ok = math.isfinite(value) and (value > 0 if positive else value >= 0)
    if not ok:
        bound = "> 0" if positive else ">= 0"
        raise ConfigError(f"{name} must be a finite number {bound}, got {value!r}")
    return float(value)
