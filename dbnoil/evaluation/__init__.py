"""How trajectories and methods are compared: STED and SSPD, and paired statistics over seeds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "PairedTest",
    "cdist",
    "collapsed_seeds",
    "holm",
    "paired",
    "paired_comparison",
    "pdist",
    "spd",
    "sspd",
    "sted",
    "wilcoxon_signed_rank",
]

_EXPORTS = {
    "PairedTest": "dbnoil.evaluation.stats",
    "cdist": "dbnoil.evaluation.metrics",
    "collapsed_seeds": "dbnoil.evaluation.stats",
    "holm": "dbnoil.evaluation.stats",
    "paired": "dbnoil.evaluation.metrics",
    "paired_comparison": "dbnoil.evaluation.stats",
    "pdist": "dbnoil.evaluation.metrics",
    "spd": "dbnoil.evaluation.metrics",
    "sspd": "dbnoil.evaluation.metrics",
    "sted": "dbnoil.evaluation.metrics",
    "wilcoxon_signed_rank": "dbnoil.evaluation.stats",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.evaluation.metrics import cdist, paired, pdist, spd, sspd, sted
    from dbnoil.evaluation.stats import (
        PairedTest,
        collapsed_seeds,
        holm,
        paired_comparison,
        wilcoxon_signed_rank,
    )
