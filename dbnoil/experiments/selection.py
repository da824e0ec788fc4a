"""Which finished runs make a row of a table or a side of a claim.

The aggregation (:mod:`dbnoil.experiments.aggregation`) and the claims
(:mod:`dbnoil.experiments.claims`) pick runs the same way, through these helpers:
by the fields of their :class:`~dbnoil.experiments.results.RunSpec`, sorted by seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from dbnoil.experiments.results import RunResult
from dbnoil.experiments.runs import Profile
from dbnoil.world.scenarios import get_scenario

__all__ = ["rho_sweep", "scenario_runs", "select_runs"]


def select_runs(results: Sequence[RunResult], **where: Any) -> list[RunResult]:
    """The runs whose spec has every field of ``where`` equal to its value, by seed."""
    sel = [r for r in results if all(getattr(r.spec, k) == v for k, v in where.items())]
    return sorted(sel, key=lambda r: r.spec.seed)


def scenario_runs(
    results: Sequence[RunResult],
    scenario: str,
    rho: float,
    *,
    method: str,
    policy: str = "global",
    state_cost: str = "clg_prediction",
) -> tuple[list[RunResult], str]:
    """A method's main runs behind a scenario, and the suffix of their test sets
    (``""``, or ``"_new"`` where the scenario tests another scenario's runs from new starts)."""
    sc = get_scenario(scenario)
    where = {"method": method, "policy": policy, "rho": rho, "state_cost": state_cost}
    if sc.trains:
        return select_runs(results, scenario=scenario, **where), ""
    return select_runs(results, scenario=sc.trains_like, **where), "_new"


def rho_sweep(results: Sequence[RunResult], profile: Profile) -> dict[float, list[RunResult]]:
    """Table I: OIL's runs in the paper's world per rho of the sweep (R_hat, eq. (6)'s default
    reading)."""
    return {
        float(rho): select_runs(
            results,
            scenario="paper",
            method="OIL",
            policy="global",
            rho=float(rho),
            state_cost="clg_prediction",
        )
        for rho in profile.rhos
    }
