"""The expert's deprecated spellings, kept working for one release with a DeprecationWarning.

=====================================  ==========================================
old                                    now
=====================================  ==========================================
``model="hmm" | "switching"``          ``view="hmm" | "switching"``
``initial="model"``                    ``initial="start"`` (``P(S_0)``)
``initial_distribution(model=p0)``     ``initial_distribution(start=p0)``
=====================================  ==========================================

The moved names (``inference.filter_clusters``, ``inference.log_emissions``,
``sequence.SequenceParams``, ``em.refine``, methods of ``ExpertDBN``) warn where they are
served.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Any

__all__ = ["UNSET", "warn"]


class _Unset:
    """The default of a deprecated keyword: not given."""

    def __repr__(self) -> str:
        return "UNSET"


UNSET: Any = _Unset()


#: The package's folder: a warning points at the first frame outside it (the user's call).
_PACKAGE = str(Path(__file__).resolve().parents[1])


def _user_stacklevel() -> int:
    """The ``stacklevel`` of the innermost frame outside dbnoil (counted from the caller of
    :func:`warnings.warn`, i.e. from :func:`warn`)."""
    frame = sys._getframe(2)
    level = 2
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE):
        frame = frame.f_back  # type: ignore[assignment]
        level += 1
    return level


def warn(message: str, stacklevel: int | None = None) -> None:
    """A :class:`DeprecationWarning`, pointing at the user's line (the first frame
    outside the package) unless ``stacklevel`` says otherwise."""
    level = _user_stacklevel() if stacklevel is None else stacklevel
    warnings.warn(message, DeprecationWarning, stacklevel=level)


def initial_name(initial: Any) -> Any:
    """``initial``, with the deprecated name ``"model"`` turned into ``"start"``."""
    if isinstance(initial, str) and initial == "model":
        warn("initial='model' is deprecated: it is called initial='start' (P(S_0))")
        return "start"
    return initial
