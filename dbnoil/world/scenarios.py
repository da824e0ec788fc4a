"""Worlds beside the paper's, where the methods of the comparison can differ.

The paper's radial world cannot tell the methods apart: any policy with a net
inward drift reaches the goal, test starts come from the training annulus, and
one expert serves every seed. A reproduction therefore also runs:

``paper``
    The paper's world: a radial teacher, one expert and one IRL reward fitted
    from ``experiment.n_demonstrations`` demonstrations, test starts from the
    training annulus.
``swirl``
    A non-radial teacher: its field rotated by ``SWIRL_DEGREES`` (60 degrees, so
    it spirals into the goal, ``teacher.swirl``); expert and IRL reward fitted
    from its own demonstrations. The straight line to the goal is no longer the
    teacher's motion.
``new_starts``
    The paper's trained learners tested from starts in a region where no
    training episode and no demonstration started: farther than
    ``world.start_radius[1] + experiment.new_start_gap`` from the goal, inside
    the arena (its corners), :func:`sample_region_starts`. Its runs are the
    ``paper`` runs, tested from these other starts.
``own_demos``
    The paper's world, but the expert and the IRL reward are refitted for every
    seed from that seed's own demonstrations (demonstration seed
    ``experiment.demo_seed + 1 + seed``), so the seed-to-seed spread includes the
    variability of the demonstrations.
``drift``
    The paper's teacher and demonstrations, but the learner's world has a current
    the teacher's did not: a constant flow of ``DRIFT_CURRENT`` (a third of the
    teacher's cruise speed, eastward) added to every learner step
    (``learner.current``). Copied actions now produce the wrong motion; costs on the
    reached motion can still be imitated.
``embodiment``
    The paper's teacher and demonstrations, but the learner's actuators are rotated
    by ``EMBODIMENT_DEGREES`` (45 degrees: its action "east" moves it north-east,
    ``learner.action_rotation``).
``obstacle``
    A world that discriminates on success: the two disks of ``OBSTACLES`` (radius 4.5,
    centred 7 units east and west of the goal, 1 unit clear of the goal disk) block
    the straight line to the goal from about half of the start annulus. Entering one
    ends an episode as ``"collision"``. The teacher's field goes around them
    (:func:`dbnoil.world.obstacles.avoid_obstacles`); expert and IRL reward are fitted
    from its own demonstrations, learners train and are tested in the same world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError

__all__ = [
    "DRIFT_CURRENT",
    "EMBODIMENT_DEGREES",
    "OBSTACLES",
    "SCENARIOS",
    "SWIRL_DEGREES",
    "Scenario",
    "demonstration_seed",
    "get_scenario",
    "region_inner_radius",
    "sample_region_starts",
    "scenario_config",
]

#: The swirl scenario's rotation of the teacher's field (degrees).
SWIRL_DEGREES = 60.0
#: The drift scenario's current (units/s): a third of the default teacher's cruise speed
#: (``teacher.beta = 2``), eastward.
DRIFT_CURRENT = (2.0 / 3.0, 0.0)
#: The embodiment scenario's rotation of the learner's actuators (degrees).
EMBODIMENT_DEGREES = 45.0
#: The obstacle scenario's disks ``(x, y, radius)`` (units), in the paper's arena around
#: its goal at the origin: from about half of the start annulus the straight line to the
#: goal runs through one of them.
OBSTACLES = ((7.0, 0.0, 4.5), (-7.0, 0.0, 4.5))

#: Starts are kept this fraction of the arena's half side away from its edge, on each
#: axis (as :func:`dbnoil.world.arena.sample_starts` does).
_MARGIN_FRACTION = 0.01


@dataclass(frozen=True)
class Scenario:
    """One world of a reproduction.

    Attributes
    ----------
    name:
        Its key (``tables/*.csv``'s ``scenario`` column).
    title:
        One line for the report.
    swirl:
        ``teacher.swirl`` in this world (degrees).
    own_demonstrations:
        The expert and the IRL reward are refitted per seed from that seed's own
        demonstrations.
    test_region:
        ``"annulus"``: test starts from the training annulus (``world.start_radius``);
        ``"outside_annulus"``: from beyond it (:func:`sample_region_starts`).
    trains_like:
        The scenario whose training runs this one reuses (its own name when it trains).
    current:
        ``learner.current`` in this world (a flow the teacher's world did not have).
    action_rotation:
        ``learner.action_rotation`` in this world (degrees).
    obstacles:
        ``world.obstacles`` in this world (the teacher's and the learner's): disks
        ``(x, y, radius)``.
    """

    name: str
    title: str
    swirl: float = 0.0
    own_demonstrations: bool = False
    test_region: Literal["annulus", "outside_annulus"] = "annulus"
    trains_like: str = ""
    current: tuple[float, ...] = ()
    action_rotation: float = 0.0
    obstacles: tuple[tuple[float, float, float], ...] = ()

    @property
    def trains(self) -> bool:
        """Whether it has training runs of its own."""
        return self.trains_like in ("", self.name)


SCENARIOS: dict[str, Scenario] = {
    "paper": Scenario("paper", "the paper's radial world"),
    "swirl": Scenario(
        "swirl",
        f"a non-radial teacher (its field rotated by {SWIRL_DEGREES:g} degrees)",
        swirl=SWIRL_DEGREES,
    ),
    "new_starts": Scenario(
        "new_starts",
        "test starts where no training episode started (beyond the training annulus)",
        test_region="outside_annulus",
        trains_like="paper",
    ),
    "own_demos": Scenario(
        "own_demos",
        "expert and IRL reward refitted per seed from the seed's own demonstrations",
        own_demonstrations=True,
    ),
    "drift": Scenario(
        "drift",
        f"the learner's world has a current the teacher's did not ({DRIFT_CURRENT[0]:.2f} "
        "units/s eastward, a third of the teacher's speed)",
        current=DRIFT_CURRENT,
    ),
    "embodiment": Scenario(
        "embodiment",
        f"the learner's actuators are rotated by {EMBODIMENT_DEGREES:g} degrees",
        action_rotation=EMBODIMENT_DEGREES,
    ),
    "obstacle": Scenario(
        "obstacle",
        "two disks block the straight line to the goal from about half of the starts; "
        "the teacher goes around them",
        obstacles=OBSTACLES,
    ),
}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name`` (a :class:`ConfigError` naming the known ones otherwise)."""
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def scenario_config(scenario: Scenario | str, config: Config) -> Config:
    """The configuration of ``scenario``: ``config`` with the scenario's teacher, its
    world's obstacles and the learner's dynamics (its world's current, its actuators)."""
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    updates: dict[str, dict[str, object]] = {}
    if sc.swirl != config.teacher.swirl:
        updates["teacher"] = {"swirl": sc.swirl}
    if sc.obstacles != config.world.obstacles:
        updates["world"] = {"obstacles": sc.obstacles}
    lc = config.learner
    if sc.current != lc.current or sc.action_rotation != lc.action_rotation:
        updates["learner"] = {"current": sc.current, "action_rotation": sc.action_rotation}
    return config.with_updates(**updates) if updates else config


def demonstration_seed(scenario: Scenario | str, config: Config, seed: int) -> int:
    """The seed of the demonstrations behind seed ``seed``'s expert in ``scenario``.

    ``experiment.demo_seed`` for a scenario with one shared expert;
    ``demo_seed + 1 + seed`` when it refits per seed (never the shared one's).
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    base = config.experiment.demo_seed
    return base + 1 + int(seed) if sc.own_demonstrations else base


def region_inner_radius(world: WorldConfig, gap: float) -> float:
    """The distance to the goal beyond which the new-start region lies."""
    return float(world.start_radius[1]) + float(gap)


def sample_region_starts(n: int, rng: SeedLike, world: WorldConfig, gap: float) -> np.ndarray:
    """``n`` starts uniform in area on the arena's part farther than ``r_out + gap`` from G.

    ``r_out`` is the training annulus's outer radius (``world.start_radius[1]``):
    no training episode (and no demonstration) starts there, so every start is at
    least ``gap`` from each of theirs. Candidates are drawn uniformly in the arena (a
    box: each axis within its half side) shrunk by 1% of each axis's half side on its
    sides (as training starts are) and kept when they lie in the region.

    Raises
    ------
    ConfigError
        If ``n`` is not a non-negative integer, ``world`` is not a plane, or the
        region holds less than 0.1% of the arena (no room for new starts).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ConfigError(f"n must be a non-negative integer, got {n!r}")
    if len(world.goal) != 2:
        raise ConfigError("new-start regions are defined for the plane (world.dim = 2)")
    gen = as_generator(rng)
    goal = np.asarray(world.goal, dtype=float)
    center = np.asarray(getattr(world, "arena_center", (0.0, 0.0)), dtype=float)
    bound = world.half_sizes * (1.0 - _MARGIN_FRACTION)  # per axis
    inner = region_inner_radius(world, gap)
    # the region's share of the arena, estimated on a fixed grid: refuse an empty region
    xx, yy = np.meshgrid(
        np.linspace(-bound[0], bound[0], 201) + center[0],
        np.linspace(-bound[1], bound[1], 201) + center[1],
    )
    share = float(np.mean(np.hypot(xx - goal[0], yy - goal[1]) > inner))
    if share < 1e-3:
        raise ConfigError(
            f"no room for new starts: the arena holds no point farther than {inner:g} from "
            f"the goal (world.start_radius[1] + experiment.new_start_gap)"
        )
    out = np.empty((int(n), 2))
    got = 0
    batch = max(256, math.ceil(4 * n / share))
    while got < n:
        cand = center + gen.uniform(-bound, bound, size=(batch, 2))
        keep = cand[np.hypot(cand[:, 0] - goal[0], cand[:, 1] - goal[1]) > inner]
        take = min(len(keep), n - got)
        out[got : got + take] = keep[:take]
        got += take
    return out
