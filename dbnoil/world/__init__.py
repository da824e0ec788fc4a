"""The goal-tracking world of Section III: arena, actions, teacher, scenarios, environment.

The arena's parameters, start positions and stop rule (:mod:`~dbnoil.world.arena`),
the learner's directions and the outcome codes (:mod:`~dbnoil.world.actions`), the
simulated teacher of Section III-A (:mod:`~dbnoil.world.teacher`), the worlds beside
the paper's (:mod:`~dbnoil.world.scenarios`), the world recorded tracks imply
(:mod:`~dbnoil.world.from_data`) and the Gymnasium environment
(:mod:`~dbnoil.world.environment`). Nothing here knows the expert model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dbnoil._core.lazy import lazy_exports

__all__ = [
    "ACTION_NAMES",
    "DIRECTIONS",
    "MAX_GOAL_REGIONS",
    "N_ACTIONS",
    "OUTCOMES",
    "OUTCOME_NAMES",
    "SCENARIOS",
    "GoalTrackingEnv",
    "Outcome",
    "Scenario",
    "StartSampler",
    "TeacherTrajectory",
    "classify",
    "force_field",
    "get_scenario",
    "sample_starts",
    "scenario_config",
    "simulate_demonstrations",
    "teacher_paths",
    "teacher_trajectory",
    "unit_directions",
    "validate_start",
    "world_fits",
    "world_from_demonstrations",
    "world_params",
]

_EXPORTS = {
    "ACTION_NAMES": "dbnoil.world.actions",
    "DIRECTIONS": "dbnoil.world.actions",
    "GoalTrackingEnv": "dbnoil.world.environment",
    "MAX_GOAL_REGIONS": "dbnoil.world.from_data",
    "N_ACTIONS": "dbnoil.world.actions",
    "OUTCOMES": "dbnoil.world.arena",
    "OUTCOME_NAMES": "dbnoil.world.actions",
    "Outcome": "dbnoil.world.arena",
    "SCENARIOS": "dbnoil.world.scenarios",
    "Scenario": "dbnoil.world.scenarios",
    "StartSampler": "dbnoil.world.arena",
    "TeacherTrajectory": "dbnoil.world.teacher",
    "classify": "dbnoil.world.arena",
    "force_field": "dbnoil.world.teacher",
    "get_scenario": "dbnoil.world.scenarios",
    "sample_starts": "dbnoil.world.arena",
    "scenario_config": "dbnoil.world.scenarios",
    "simulate_demonstrations": "dbnoil.world.teacher",
    "teacher_paths": "dbnoil.world.teacher",
    "teacher_trajectory": "dbnoil.world.teacher",
    "unit_directions": "dbnoil.world.actions",
    "validate_start": "dbnoil.world.arena",
    "world_fits": "dbnoil.world.from_data",
    "world_from_demonstrations": "dbnoil.world.from_data",
    "world_params": "dbnoil.world.arena",
}

#: Names this package's old module held, now defined elsewhere (deprecated paths).
_MOVED = {
    "LearnerActionsEnv": "dbnoil.learner.environment",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, _MOVED)

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.world.actions import (
        ACTION_NAMES,
        DIRECTIONS,
        N_ACTIONS,
        OUTCOME_NAMES,
        unit_directions,
    )
    from dbnoil.world.arena import (
        OUTCOMES,
        Outcome,
        StartSampler,
        classify,
        sample_starts,
        validate_start,
        world_params,
    )
    from dbnoil.world.environment import GoalTrackingEnv
    from dbnoil.world.from_data import MAX_GOAL_REGIONS, world_fits, world_from_demonstrations
    from dbnoil.world.scenarios import SCENARIOS, Scenario, get_scenario, scenario_config
    from dbnoil.world.teacher import (
        TeacherTrajectory,
        force_field,
        simulate_demonstrations,
        teacher_paths,
        teacher_trajectory,
    )
