"""Demonstrations: a teacher's trajectories, simulated or recorded, in memory and on disk.

The bottom of the paper's data flow (``Z_1:T`` per trajectory): the container
(:mod:`~dbnoil.data.demonstrations`), one trajectory and the load report
(:mod:`~dbnoil.data.trajectory`), reading recorded tracks (:mod:`~dbnoil.data.tracks`)
and dbnoil's CSV and NPZ layouts (:mod:`~dbnoil.data.files`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "DataSource",
    "Demonstrations",
    "DemonstrationsWarning",
    "LoadReport",
    "Trajectory",
    "check_moves",
]

_EXPORTS = {
    "DataSource": "dbnoil.data.trajectory",
    "Demonstrations": "dbnoil.data.demonstrations",
    "DemonstrationsWarning": "dbnoil.data.trajectory",
    "LoadReport": "dbnoil.data.trajectory",
    "Trajectory": "dbnoil.data.trajectory",
    "check_moves": "dbnoil.data.demonstrations",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.data.demonstrations import Demonstrations, check_moves
    from dbnoil.data.trajectory import DataSource, DemonstrationsWarning, LoadReport, Trajectory
