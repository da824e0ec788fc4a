"""The paper's experiments (Section III), rerunnable, fair and with paired statistics.

Profiles, plans and one run (:mod:`~dbnoil.experiments.runs`), the typed specs and
results of the runs (:mod:`~dbnoil.experiments.results`), tuning
(:mod:`~dbnoil.experiments.tuning`), the orchestration
(:mod:`~dbnoil.experiments.reproduction`), the tables and the claims' paired tests
(:mod:`~dbnoil.experiments.aggregation`, :mod:`~dbnoil.experiments.claims`,
:mod:`~dbnoil.experiments.selection`), the files of ``--out``
(:mod:`~dbnoil.experiments.files`), the report and its figures
(:mod:`~dbnoil.experiments.report`, :mod:`~dbnoil.experiments.figures`) and the
optional PPO reference (:mod:`~dbnoil.experiments.deep`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "PAPER",
    "POLICIES",
    "POLICY_LABEL",
    "PROFILES",
    "FitSpec",
    "Profile",
    "RunResult",
    "RunSpec",
    "TestSummary",
    "TrainSummary",
    "TuningResult",
    "TuningSpec",
    "aggregate",
    "execute_run",
    "markdown_table",
    "mean_ci",
    "plan_fits",
    "plan_runs",
    "read_csv",
    "reproduce",
    "run_all",
    "starts_for",
    "write_report",
]

_EXPORTS = {
    "FitSpec": "dbnoil.experiments.runs",
    "PAPER": "dbnoil.experiments.runs",
    "POLICIES": "dbnoil.experiments.results",
    "POLICY_LABEL": "dbnoil.experiments.runs",
    "PROFILES": "dbnoil.experiments.runs",
    "Profile": "dbnoil.experiments.runs",
    "RunResult": "dbnoil.experiments.results",
    "RunSpec": "dbnoil.experiments.results",
    "TestSummary": "dbnoil.experiments.results",
    "TrainSummary": "dbnoil.experiments.results",
    "TuningResult": "dbnoil.experiments.results",
    "TuningSpec": "dbnoil.experiments.results",
    "aggregate": "dbnoil.experiments.aggregation",
    "execute_run": "dbnoil.experiments.runs",
    "markdown_table": "dbnoil.experiments.runs",
    "mean_ci": "dbnoil.experiments.runs",
    "plan_fits": "dbnoil.experiments.runs",
    "plan_runs": "dbnoil.experiments.runs",
    "read_csv": "dbnoil.experiments.runs",
    "reproduce": "dbnoil.experiments.reproduction",
    "run_all": "dbnoil.experiments.reproduction",
    "starts_for": "dbnoil.experiments.runs",
    "write_report": "dbnoil.experiments.report",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.experiments.aggregation import aggregate
    from dbnoil.experiments.report import write_report
    from dbnoil.experiments.reproduction import reproduce, run_all
    from dbnoil.experiments.results import (
        POLICIES,
        RunResult,
        RunSpec,
        TestSummary,
        TrainSummary,
        TuningResult,
        TuningSpec,
    )
    from dbnoil.experiments.runs import (
        PAPER,
        POLICY_LABEL,
        PROFILES,
        FitSpec,
        Profile,
        execute_run,
        markdown_table,
        mean_ci,
        plan_fits,
        plan_runs,
        read_csv,
        starts_for,
    )
