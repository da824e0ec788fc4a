"""Every choice the paper leaves open, in one configuration object.

The paper (Section III) does not give the arena, the goal radius, the time limit,
the noise levels, the velocity field's ``beta``, ``lambda`` and ``psi``, the filter
noise or the GNG-U parameters. Each is a field here with a default and a reason;
the README's "Choices the paper leaves open" lists the same values.

Scale. Distances are in arbitrary *units* and time in seconds. The arena is the
square ``[-25, 25]^2`` with the goal at its centre, the teacher walks at up to
2 units/s sampled every 0.5 s (about 1 unit per step), and starts lie 12 to 22
units from the goal. The paper's Q-table thresholds ``rho = 1 .. 5`` (Table I) are
then one to five steps of motion: ``rho = 1`` tiles the arena with about 2,500
states, ``rho = 5`` with about 100.

All config classes are frozen dataclasses, validated on construction with a
:class:`~dbnoil.errors.ConfigError`; change one with :func:`dataclasses.replace`
or :meth:`Config.with_updates`. Every field declares its bound once, beside its default
(a :class:`Bound` in the field's metadata: ``dataclasses.fields(WorldConfig)[0].metadata
["bound"]``), and one function, :func:`check_fields`, checks them all; checks that
involve several fields follow.

Bounds. Every field has an upper bound as well as a lower one, chosen by one rule
from what a machine can hold, so that no single value can make dbnoil exhaust
memory, overflow a float or divide by zero:

* a count that sizes an array (``world.max_steps``: the per-episode buffers,
  ``gng.max_nodes`` and ``learner.qstar_max_nodes``: GNG's ``(n, n)`` edge-age
  matrix, ``gng.passes``: one permutation per pass, ``experiment.n_demonstrations``)
  is bounded so that the array it sizes stays within :data:`MAX_ARRAY_BYTES`
  (1 GiB) on the default problem: :data:`MAX_STEPS`, :data:`MAX_NODES`,
  :data:`MAX_PASSES`, :data:`MAX_DEMONSTRATIONS`;
* a count that only sizes a loop (``insertion_interval``, ``age_max``,
  ``epsilon_decay_episodes``, ``qstar_episodes``, ``irl_iterations``) by
  :data:`MAX_COUNT` (10^9);
* a length or a speed (units, units/s) by :data:`MAX_LENGTH` (10^6), so that squared
  distances (10^12) and sums of a million of them stay exact to 1e-4 relative and
  far from float overflow; a squared length or variance (``psi``, the filter's
  noise, covariance terms) by :data:`MAX_VARIANCE` = ``MAX_LENGTH**2``; every other
  real number by :data:`MAX_MAGNITUDE` (10^12);
* ``world.dt`` lies in ``[MIN_DT, MAX_DT]`` = ``[1e-6, 1e6]`` s,
  ``learner.cost_scale`` is at least :data:`MIN_COST_SCALE` (1e-6), and ``learner.rho``
  and ``experiment.irl_cell`` at least :data:`MIN_LENGTH` (1e-12 units), since they
  divide;
* seeds are at most ``2**63 - 1``;
* across sections, the IRL grid (``ceil(2 L_x / irl_cell) ceil(2 L_y / irl_cell)``
  cells, ``L`` the arena's half sides) has at most :data:`MAX_IRL_CELLS` cells.

Numbers that do not fit a float (an integer of 400 digits in a float field) and
integers too long to print are refused with the same :class:`ConfigError`, never
an ``OverflowError`` or ``ValueError``. The combined memory of a training run
(Q-table, episode buffers, logs, Q*) depends on several fields and on the number
of episodes together; :func:`dbnoil.learner.memory.check_learner_memory` estimates it
and compares it with the machine's memory. Config files are read with
:func:`load_config`, which refuses duplicate keys.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from dbnoil._core.bounds import (
    MAX_COUNT,
    MAX_LENGTH,
    MAX_MAGNITUDE,
    Bound,
    Choice,
    Disks,
    HalfSizes,
    Integer,
    Number,
    Numbers,
    Pair,
    Point,
    Points,
    Positive,
    Section,
    Unit,
    bounded,
    check_fields,
)
from dbnoil._core.safe_reading import parse_json, read_json_file
from dbnoil.errors import ConfigError

__all__ = [
    "MAX_ARRAY_BYTES",
    "MAX_COUNT",
    "MAX_DEMONSTRATIONS",
    "MAX_DT",
    "MAX_IRL_CELLS",
    "MAX_LENGTH",
    "MAX_MAGNITUDE",
    "MAX_NODES",
    "MAX_PASSES",
    "MAX_SEED",
    "MAX_STEPS",
    "MAX_SWIRL",
    "MAX_VARIANCE",
    "MIN_COST_SCALE",
    "MIN_DT",
    "MIN_LENGTH",
    "Bound",
    "Config",
    "ExperimentConfig",
    "FilterConfig",
    "GNGUConfig",
    "LearnerConfig",
    "TeacherConfig",
    "VocabularyConfig",
    "WorldConfig",
    "check_fields",
    "irl_grid_sides",
    "load_config",
    "parse_config",
]

#: The largest array one config field may size on the default problem (bytes).
MAX_ARRAY_BYTES = 2**30
#: ``world.max_steps``: an episode keeps about 100 bytes per step (positions, actions,
#: costs, states, clusters, three random streams), so 10^6 steps take about 100 MB.
MAX_STEPS = 10**6
#: ``gng.max_nodes``, ``learner.qstar_max_nodes``: GNG keeps an ``(n, n)`` int64
#: edge-age matrix, 800 MB at 10^4 nodes.
MAX_NODES = 10_000
#: ``gng.passes``: GNG draws one int64 permutation of the ``N`` signals per pass,
#: 400 MB for 10^4 passes over the default 5,000 training steps.
MAX_PASSES = 10_000
#: ``experiment.n_demonstrations``: the CLI's bound on demonstrations.
MAX_DEMONSTRATIONS = 100_000
#: Lengths that divide (``learner.rho``, ``experiment.irl_cell``): at least this, so that the
#: counts they size (``(2 arena_half_size / rho)^d`` Q-table cells) stay far from float overflow.
MIN_LENGTH = 1e-12
#: Squared lengths and variances (units^2).
MAX_VARIANCE = MAX_LENGTH**2
#: ``world.dt`` (s).
MIN_DT, MAX_DT = 1e-6, 1e6
#: ``learner.cost_scale``: distances are divided by it.
MIN_COST_SCALE = 1e-6
#: Seeds.
MAX_SEED = 2**63 - 1
#: ``teacher.swirl`` (degrees): at 90 the teacher would circle the goal forever.
MAX_SWIRL = 89.0
#: The IRL grid's cells, ``ceil(2 L_x / irl_cell) ceil(2 L_y / irl_cell)`` (:func:`irl_grid_sides`).
MAX_IRL_CELLS = 10**6


def _lists(value: Any) -> Any:
    """``value`` with every tuple, nested ones included, as a list (JSON's arrays)."""
    return [_lists(v) for v in value] if isinstance(value, tuple) else value


def _show_half(half: float | tuple[float, ...]) -> str:
    """An arena's half side as the config holds it: ``25`` or ``(500, 500, 8)``."""
    if isinstance(half, float):
        return f"{half:g}"
    return "(" + ", ".join(f"{h:g}" for h in half) + ")"


@dataclass(frozen=True)
class WorldConfig(Section):
    """The goal-tracking arena (Section III-A and III-C of the paper).

    Attributes
    ----------
    arena_half_size:
        The arena's half side ``L`` (units): one number for the square ``[-L, L]^2``
        (the cube ``[-L, L]^d``) around ``arena_center``, or ``dim`` numbers
        ``(L_1, ..., L_d)`` for the box ``[-L_1, L_1] x ... x [-L_d, L_d]`` (a world from
        recorded flights is hundreds of km wide and a few km high). ``dim`` equal numbers
        are stored as the one number: one arena, one spelling. Every consumer reads
        :attr:`half_sizes`. Leaving the arena ends an episode as ``"outside"``.
    goal:
        The fixed goal G (units).
    goal_radius:
        Success when the distance to G falls to this radius or below (units).
    dt:
        Sampling time (s): one environment step, one odometry sample.
    max_steps:
        Time limit in steps; reaching it ends an episode as ``"lost"``
        (``max_steps * dt`` = 100 s by default, well beyond the teacher's 20 to 30 s).
    max_speed:
        Bound of the environment's continuous action (a velocity command, units/s).
    start_radius:
        Start positions are drawn uniformly in area (volume in 3-D, length in 1-D) on
        the annulus (shell) with these inner and outer radii around G, unless
        ``start_points`` are given.
    dim:
        Dimension ``d`` of positions: 1, 2 (the paper's plane) or 3. The arena is the
        box of :attr:`half_sizes` around ``arena_center`` (the cube ``[-L, L]^d`` for one
        ``arena_half_size``); the learner has ``3^d - 1`` actions.
    arena_center:
        Centre of the arena (the origin by default). A zero point of another length
        means the origin in ``dim`` dimensions.
    extra_goals:
        Further goal points: success is within ``goal_radius`` of ``goal`` or of any
        of these (a world fitted from recorded tracks may have several goal regions).
    start_points, start_spread:
        When given, a start is one of these points, chosen uniformly, moved uniformly
        within ``start_spread`` of it (a world fitted from recorded tracks starts
        where its demonstrations started).
    obstacles:
        Disks ``(x, y, radius)`` (units; the plane only) that no one may enter:
        a position within ``radius`` of a centre (the circle included) ends an
        episode as ``"collision"``, a failure like ``"outside"``. Each disk lies
        inside the arena and clear of every goal disk (farther than ``radius +
        goal_radius`` from each goal). None by default; the teacher's field goes
        around them (:func:`dbnoil.world.teacher.force_field`).

    ``goal`` defaults to the origin in ``dim`` dimensions (a zero ``goal`` of another
    length is read the same way).

    Examples
    --------
    >>> world = WorldConfig(arena_half_size=30.0, goal=(5.0, 0.0))
    >>> world.goal, world.goals, world.max_steps * world.dt
    ((5.0, 0.0), ((5.0, 0.0),), 100.0)
    >>> WorldConfig(dt=0.0)
    Traceback (most recent call last):
    ...
    dbnoil.errors.ConfigError: world.dt must be a finite number in [1e-06, 1e+06], got 0.0
    >>> box = WorldConfig(dim=3, arena_half_size=(500.0, 500.0, 8.0), start_radius=(0.0, 5.0))
    >>> box.half_sizes.tolist(), box.is_cube, WorldConfig(arena_half_size=(30, 30)).arena_half_size
    ([500.0, 500.0, 8.0], False, 30.0)
    """

    SECTION: ClassVar[str] = "world"

    arena_half_size: float | tuple[float, ...] = bounded(25.0, HalfSizes())
    goal: tuple[float, ...] | None = bounded(None, Point(origin=True))
    goal_radius: float = bounded(1.5, Positive(MAX_LENGTH))
    dt: float = bounded(0.5, Positive(MAX_DT, minimum=MIN_DT))
    max_steps: int = bounded(200, Integer(1, MAX_STEPS))
    max_speed: float = bounded(4.0, Positive(MAX_LENGTH))
    start_radius: tuple[float, float] = bounded((12.0, 22.0), Pair(MAX_LENGTH))
    dim: int = bounded(2, Integer(1, 3))
    arena_center: tuple[float, ...] | None = bounded(None, Point(origin=True))
    extra_goals: tuple[tuple[float, ...], ...] = bounded((), Points())
    start_points: tuple[tuple[float, ...], ...] = bounded((), Points())
    start_spread: float = bounded(0.0, Positive(MAX_LENGTH, allow_zero=True))
    obstacles: tuple[tuple[float, ...], ...] = bounded((), Disks())

    def _relations(self) -> None:
        half = self.arena_half_size
        halves = np.full(self.dim, half) if isinstance(half, float) else np.array(half)
        halves.setflags(write=False)
        object.__setattr__(self, "_half_sizes", halves)
        Ls = tuple(float(v) for v in halves)
        c = self.arena_center
        for name, pts in (("goal", (self.goal,)), ("extra_goals", self.extra_goals)):
            for g in pts:
                if any(abs(gi - ci) >= L for gi, ci, L in zip(g, c, Ls, strict=True)):
                    raise ConfigError(
                        f"world.{name} must lie inside the arena (each coordinate within "
                        f"arena_half_size = {_show_half(half)} of arena_center {list(c)!r}), "
                        f"got {list(g)!r}"
                    )
        for g in self.start_points:
            if any(abs(gi - ci) > L for gi, ci, L in zip(g, c, Ls, strict=True)):
                raise ConfigError(
                    f"world.start_points must lie inside the arena, got {list(g)!r}"
                )
        self._check_obstacles(Ls)
        lo, hi = self.start_radius
        if not (0 <= lo <= hi) or hi <= self.goal_radius:
            raise ConfigError(
                f"world.start_radius must be (inner, outer) with 0 <= inner <= outer and "
                f"outer > goal_radius, got {self.start_radius!r}"
            )
        farthest_corner = math.sqrt(
            sum((L + abs(gi - ci)) ** 2 for gi, ci, L in zip(self.goal, c, Ls, strict=True))
        )
        if not self.start_points and lo >= farthest_corner:
            raise ConfigError(
                f"world.start_radius inner radius {lo} puts every start outside the arena "
                f"(its farthest corner is {farthest_corner:.3g} from the goal)"
            )

    def _check_obstacles(self, Ls: tuple[float, ...]) -> None:
        if not self.obstacles:
            return
        if self.dim != 2:
            raise ConfigError(
                f"world.obstacles are disks in the plane: world.dim must be 2, got {self.dim}"
            )
        c = self.arena_center
        for i, (*centre, r) in enumerate(self.obstacles):
            if any(abs(pi - ci) + r > L for pi, ci, L in zip(centre, c, Ls, strict=True)):
                raise ConfigError(
                    f"world.obstacles[{i}] (centre {centre!r}, radius {r:g}) must lie inside "
                    f"the arena (arena_half_size = {_show_half(self.arena_half_size)} around "
                    f"arena_center {list(c)!r})"
                )
            for g in self.goals:
                gap = math.dist(centre, g)  # type: ignore[arg-type]
                if gap <= r + self.goal_radius:
                    raise ConfigError(
                        f"world.obstacles[{i}] (centre {centre!r}, radius {r:g}) covers the goal "
                        f"{list(g)!r}: its centre must be farther than radius + goal_radius = "
                        f"{r + self.goal_radius:g} from every goal, got {gap:.6g}"
                    )

    @property
    def goals(self) -> tuple[tuple[float, ...], ...]:
        """Every goal point: ``goal`` then ``extra_goals``."""
        return (self.goal, *self.extra_goals)  # type: ignore[return-value]

    @property
    def half_sizes(self) -> np.ndarray:
        """The arena's half side along each axis, a read-only float64 ``(dim,)`` array:
        ``arena_half_size`` on every axis for a cube, its ``dim`` numbers for a box. The
        arena is every point whose coordinate ``i`` lies within ``half_sizes[i]`` of
        ``arena_center[i]``."""
        return self._half_sizes  # type: ignore[attr-defined, no-any-return]

    @property
    def is_cube(self) -> bool:
        """Whether the arena has one half side on every axis (``arena_half_size`` is one number)."""
        return isinstance(self.arena_half_size, float)


@dataclass(frozen=True)
class TeacherConfig(Section):
    """The teacher's static force field and its odometry (Section III-A).

    The teacher's velocity is ``G(r) = (beta - lam * exp(-r^2 / psi)) * r_hat`` with
    ``r`` the distance to the goal and ``r_hat`` the unit vector pointing at it
    (the field of Campo et al. 2017, the paper's ref. [11]): ``beta`` far away,
    slowing to ``beta - lam`` at the goal.

    Attributes
    ----------
    beta:
        Cruise speed far from the goal (units/s).
    lam:
        Slow-down near the goal (units/s); ``lam <= beta`` keeps the speed >= 0.
    psi:
        Squared length scale of the slow-down (units^2): it acts within about
        ``sqrt(psi)`` = 5.5 units of the goal.
    motion_noise:
        Standard deviation of the teacher's per-step position disturbance (units),
        so that no two demonstrations are identical rays.
    odometry_noise:
        Standard deviation of the odometry's position noise (units): the
        observations ``Z`` of eq. (1) are true positions plus ``N(0, odometry_noise^2 I)``.
    min_start_separation:
        Demonstrations start at distinct positions at least this far apart (units),
        as far as the annulus allows.
    swirl:
        Rotation of the field's direction (degrees, counter-clockwise, at most 89 in
        absolute value): 0 is the paper's radial field; otherwise the teacher
        spirals into the goal (a non-radial teacher, :mod:`dbnoil.world.scenarios`).
    obstacle_margin:
        Safety margin (units) the teacher keeps around each of ``world.obstacles``: its
        field is modulated to go around disks of radius ``radius + obstacle_margin``
        (:func:`dbnoil.world.obstacles.avoid_obstacles`), so its motion noise does not
        carry it into a disk. Unused in a world without obstacles.

    Examples
    --------
    >>> TeacherConfig().beta - TeacherConfig().lam  # the speed at the goal (units/s)
    0.5
    >>> TeacherConfig(lam=3.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    dbnoil.errors.ConfigError: teacher.lam must not exceed teacher.beta ... > beta=2.0
    """

    SECTION: ClassVar[str] = "teacher"

    beta: float = bounded(2.0, Positive(MAX_LENGTH))
    lam: float = bounded(1.5, Positive(MAX_LENGTH, allow_zero=True))
    psi: float = bounded(30.0, Positive(MAX_VARIANCE))
    motion_noise: float = bounded(0.05, Positive(MAX_LENGTH, allow_zero=True))
    odometry_noise: float = bounded(0.1, Positive(MAX_LENGTH, allow_zero=True))
    min_start_separation: float = bounded(0.5, Positive(MAX_LENGTH, allow_zero=True))
    swirl: float = bounded(0.0, Number(MAX_SWIRL))
    obstacle_margin: float = bounded(1.0, Positive(MAX_LENGTH, allow_zero=True))

    def _relations(self) -> None:
        if self.lam > self.beta:
            raise ConfigError(
                f"teacher.lam must not exceed teacher.beta (lambda <= beta in the paper's "
                f"force field), got lam={self.lam} > beta={self.beta}"
            )


@dataclass(frozen=True)
class FilterConfig(Section):
    """Noise of the Null Force Filter (eqs. (1)-(3)).

    ``Q = q_position I`` on the position block and ``q_velocity I`` on the velocity
    block, ``R = r I``, ``P0 = p0 I``. The null-force model predicts no motion, so
    ``q_position`` must absorb one step of real motion: with ``q_position = 0.04``
    and ``r = 0.01`` the steady-state Kalman gain is 0.83 and the filter follows a
    1 unit/step teacher with a constant lag of 0.17 units, which cancels in the
    velocity ``(X_t - X_{t-1}) / dt``. 0.04 is the value in the authors' group's
    public code; ``r = 0.01`` matches the default odometry noise (std 0.1).

    Examples
    --------
    >>> FilterConfig(r=0.04).r
    0.04
    """

    SECTION: ClassVar[str] = "filter"

    q_position: float = bounded(0.04, Positive(MAX_VARIANCE))
    q_velocity: float = bounded(0.04, Positive(MAX_VARIANCE))
    r: float = bounded(0.01, Positive(MAX_VARIANCE))
    p0: float = bounded(1.0, Positive(MAX_VARIANCE))


@dataclass(frozen=True)
class GNGUConfig(Section):
    """Growing Neural Gas with utility (Fritzke 1997); see :class:`dbnoil.expert.gng.GNGU`.

    Attributes
    ----------
    max_nodes:
        Largest number of nodes (the vocabulary size bound).
    eps_b, eps_n:
        Learning rates of the winner and of its topological neighbours.
    insertion_interval:
        Fritzke's ``lambda``: a node is inserted every this many input signals.
    alpha:
        Error reduction of the two nodes involved in an insertion (their utilities
        are kept; the new node gets the mean of theirs).
    decay:
        Fritzke's ``beta``/``d``: every error and utility is multiplied by
        ``1 - decay`` after every signal.
    age_max:
        Edges older than this are removed (and nodes left without edges).
    utility_k:
        The utility criterion: the node with the smallest utility ``U_i`` is removed
        when ``E_max / U_i > utility_k``. ``None`` turns the criterion off (plain GNG).
    passes:
        Number of passes over the (shuffled) training data.

    Examples
    --------
    >>> GNGUConfig(max_nodes=20, utility_k=None).utility_k is None  # plain GNG
    True
    """

    SECTION: ClassVar[str] = "gng"

    max_nodes: int = bounded(40, Integer(2, MAX_NODES))
    eps_b: float = bounded(0.05, Unit())
    eps_n: float = bounded(0.006, Unit())
    insertion_interval: int = bounded(200, Integer(1, MAX_COUNT))
    alpha: float = bounded(0.5, Unit())
    decay: float = bounded(0.0005, Unit())
    age_max: int = bounded(100, Integer(1, MAX_COUNT))
    utility_k: float | None = bounded(20.0, Positive(none_means="plain GNG"))
    passes: int = bounded(20, Integer(1, MAX_PASSES))


@dataclass(frozen=True)
class VocabularyConfig(Section):
    """How GNG-U's nodes become the DBN's vocabulary and transition matrix.

    Attributes
    ----------
    features:
        What GNG-U clusters: ``"generalized_error"`` (the paper: the couples
        ``(X~, innovation)`` of eq. (3), the innovation expressed as a velocity,
        i.e. divided by ``dt``) or ``"generalized_state"`` (``X~`` alone).
    velocity_weight:
        Weight of every velocity-like feature against the positions in GNG-U's
        distance (positions span about 40 units, velocities about 4 units/s).
    covariance_shrinkage:
        ``kappa``: each cluster's covariance is shrunk toward the pooled
        within-cluster covariance as ``(n S_m + kappa S_pool) / (n + kappa)``, so a
        cluster of one member is still a proper Gaussian.
    covariance_floor:
        ``floor * I`` is added after shrinkage (a last guarantee of positive
        definiteness).
    transition_smoothing:
        Additive (Laplace) pseudo-count added to every transition count.
    scale:
        How the quantities with a unit (``filter.r``, ``q_position``, ``q_velocity``,
        ``p0``, ``velocity_weight``, ``covariance_floor``) meet the data's units
        (:func:`dbnoil.expert.vocabulary.measure_scale`): ``"auto"`` (the default) measures
        the data's length and time scales against the paper arena's and rounds each
        ratio to a power of ten (a unit such as km or ms; exactly 1 for arena-sized
        data, so the simulated results are unchanged); ``"data"`` uses the ratios
        unrounded (equivariant under any change of units); ``"fixed"`` takes the
        values as they are.

    Examples
    --------
    >>> VocabularyConfig(features="generalized_state").features
    'generalized_state'
    """

    SECTION: ClassVar[str] = "vocabulary"

    features: Literal["generalized_error", "generalized_state"] = bounded(
        "generalized_error", Choice()
    )
    velocity_weight: float = bounded(4.0, Positive(1e6, minimum=1e-6))
    covariance_shrinkage: float = bounded(2.0, Positive(allow_zero=True))
    covariance_floor: float = bounded(1e-6, Positive(MAX_VARIANCE))
    transition_smoothing: float = bounded(0.0, Positive(allow_zero=True))
    scale: Literal["auto", "data", "fixed"] = bounded("auto", Choice())


@dataclass(frozen=True)
class LearnerConfig(Section):
    """The online phase: the OIL learner and its incremental Q-table (Section II-B).

    Attributes
    ----------
    policy:
        The imitation policy whose cost is the reward: ``"global"`` (``R_hat``,
        eq. (7), the mean of both costs), ``"action"`` (``P_dot`` alone, eq. (4)) or
        ``"state"`` (``P_ddot`` alone, eq. (6)).
    rho:
        A position farther than ``rho`` (units) from every recorded state becomes a
        new Q-table column (eq. (9)); otherwise it maps to the nearest recorded state.
    eta:
        Learning rate of eq. (11).
    gamma:
        Discount of eq. (11). eq. (11) bootstraps on probabilities, so its target
        ``(1 - R_hat) + gamma max_a P(a | s')`` saturates at 1 for every fairly good
        action when ``gamma`` is near 1; 0.3 keeps actions apart.
    epsilon_start, epsilon_end, epsilon_decay_episodes, epsilon_schedule:
        The exploration rate of episode ``e`` decays from ``epsilon_start`` to
        ``epsilon_end`` at episode ``epsilon_decay_episodes`` and stays there:
        geometrically (``"exponential"``; linearly when an end point is 0) or
        ``"linear"``-ly.
    abnormality:
        How a Mahalanobis distance ``d`` of a ``k``-dimensional block becomes an
        abnormality in ``[0, 1]``: ``"chi2"``, the chi-square CDF of ``(d/s)^2``
        with ``k`` degrees of freedom (the probability mass of the block's Gaussian
        closer to its mean than the point), or ``"exp"``, ``1 - exp(-(d/s)^2 / 2)``
        (the two coincide for ``k = 2``). ``s`` is ``cost_scale``.
    cost_scale:
        ``s`` above: distances are measured in units of ``s`` block standard
        deviations. The learner moves along 8 directions only, so even its best
        action is up to 22.5 degrees off the teacher's; 2 keeps such an action's
        cost low.
    activation:
        How the activated cluster of eq. (5) is found for the learner:
        ``"position"`` (nearest centroid by position, the default: the learner's
        velocity is its own last action) or ``"generalized_state"``.
    state_cost:
        The reading of eq. (6)'s ``g_s(s_{t|t-1})``: ``"clg_prediction"`` (the
        default), the position block of the DBN's one-step prediction
        ``P(X~_t | X~_{t-1}, S_{t-1})`` (the CLG dynamics mixed over the TM), or
        ``"predicted_cluster"``, the position Gaussian of the most probable next
        cluster ``argmax_m' P(m' | s_{t-1})`` under the TM. The paper says neither;
        the first compares the reached position with where the expert's dynamics
        would have gone, the second with where the expert's next cluster lies.
    qstar_max_nodes:
        Largest number of GNG clusters of the learner's state-action pairs (Q*, eq. (10)).
    qstar_episodes:
        Q* clusters the pairs of the most recent ``qstar_episodes`` episodes
        (``None``: all of them, as the paper words it). Pairs of the early,
        exploring episodes lie where the trained policy never goes and pull
        clusters there: with all 4,000 episodes' pairs greedy tests on Q* reached
        the goal in 57 to 74% of 300 starts (3 seeds), with the last 1,000 in 100%.
    current:
        A constant flow (units/s, 2 numbers in the plane; empty: none) added to every
        step of the learner: its world has a current the teacher's did not (the
        ``drift`` scenario). The learner's generalized state and its costs see the
        motion it reached, ``Psi * direction + current``.
    action_rotation:
        The learner's actuators rotated by this angle (degrees, counter-clockwise, in
        the plane): its action ``k`` moves along its direction ``k`` turned by it (the
        ``embodiment`` scenario). The actions keep their names (what a demonstration
        is labelled with); only where they move the learner changes.

    Examples
    --------
    >>> lc = LearnerConfig(rho=2.0, epsilon_decay_episodes=100)
    >>> lc.epsilon(0), round(lc.epsilon(100), 4)
    (1.0, 0.02)
    """

    SECTION: ClassVar[str] = "learner"

    policy: Literal["global", "action", "state"] = bounded("global", Choice())
    rho: float = bounded(3.0, Positive(MAX_LENGTH, minimum=MIN_LENGTH))
    eta: float = bounded(0.3, Unit())
    gamma: float = bounded(0.3, Unit())
    epsilon_start: float = bounded(1.0, Unit())
    epsilon_end: float = bounded(0.02, Unit())
    epsilon_decay_episodes: int = bounded(2000, Integer(1, MAX_COUNT))
    epsilon_schedule: Literal["exponential", "linear"] = bounded("exponential", Choice())
    abnormality: Literal["chi2", "exp"] = bounded("chi2", Choice())
    cost_scale: float = bounded(2.0, Positive(MAX_LENGTH, minimum=MIN_COST_SCALE))
    activation: Literal["position", "generalized_state"] = bounded("position", Choice())
    state_cost: Literal["clg_prediction", "predicted_cluster"] = bounded("clg_prediction", Choice())
    qstar_max_nodes: int = bounded(40, Integer(2, MAX_NODES))
    qstar_episodes: int | None = bounded(1000, Integer(1, MAX_COUNT, none_means="all episodes"))
    current: tuple[float, ...] = bounded(
        (), Numbers(2, MAX_LENGTH, lengths=(0, 2), meaning="the plane")
    )
    action_rotation: float = bounded(0.0, Number(180.0))

    def _relations(self) -> None:
        if self.epsilon_end > self.epsilon_start:
            raise ConfigError(
                f"learner.epsilon_end must not exceed learner.epsilon_start, got "
                f"epsilon_end={self.epsilon_end} > epsilon_start={self.epsilon_start}"
            )

    def epsilon(self, episode: int) -> float:
        """The exploration rate of (0-based) ``episode``."""
        frac = min(max(episode, 0) / self.epsilon_decay_episodes, 1.0)
        a, b = self.epsilon_start, self.epsilon_end
        if self.epsilon_schedule == "exponential" and a > 0 and b > 0:
            return float(a * (b / a) ** frac)
        return float(a + (b - a) * frac)  # linear (also the exponential's limit at b = 0)


@dataclass(frozen=True)
class ExperimentConfig(Section):
    """The baselines and the reproduction of Section III (see :mod:`dbnoil.experiments.runs`).

    The baselines share the OIL learner's world, actions, state table (``rho``),
    epsilon schedule and episode budget; they differ in their reward and, being
    value-based, use the Q-learning update with their own discount.

    Attributes
    ----------
    baseline_gamma:
        Discount of the Q-learning baselines (0.95: a sparse reward must survive
        the 20 to 40 steps from a start to the goal; OIL's eq.-11 discount of 0.3
        would cripple them).
    baseline_eta:
        Their learning rate.
    sparse_success, sparse_outside:
        The Q-learning baseline's cumulative task reward: ``sparse_success`` when
        the goal is reached, ``sparse_outside`` when the arena is left, 0 otherwise.
    irl_cell:
        Cell size (units) of the MaxEnt IRL grid over the arena.
    irl_iterations:
        Gradient iterations of MaxEnt IRL.
    n_demonstrations, demo_seed:
        The teacher's demonstrations behind the expert and IRL in a reproduction
        (the default expert of ``models/`` uses 100 and seed 0).
    test_seed:
        Test starts of seed ``s`` are drawn with seed ``test_seed + s``: every method
        of one seed is tested from the same starts.
    tuning_seed, validation_seed:
        The hyperparameter tuning (:mod:`dbnoil.experiments.tuning`) trains with the seeds
        ``tuning_seed + i`` and validates from starts drawn with ``validation_seed + i``;
        a reproduction refuses seeds that would overlap the reported seeds ``0 .. n-1``
        or their test starts.
    check_seed, check_start_seed:
        The check of the tuning's choice trains the chosen setting anew with the fresh
        seeds ``check_seed + i`` from starts drawn with ``check_start_seed + i``: neither
        tunes nor is reported (a reproduction refuses an overlap).
    new_start_gap:
        The "new starts" scenario tests from starts farther than
        ``world.start_radius[1] + new_start_gap`` from the goal (units), where no
        training episode or demonstration started.

    Examples
    --------
    >>> ExperimentConfig(n_demonstrations=50).n_demonstrations
    50
    """

    SECTION: ClassVar[str] = "experiment"

    baseline_gamma: float = bounded(0.95, Unit())
    baseline_eta: float = bounded(0.3, Unit())
    sparse_success: float = bounded(1.0, Number())
    sparse_outside: float = bounded(-1.0, Number())
    irl_cell: float = bounded(2.0, Positive(MAX_LENGTH, minimum=MIN_LENGTH))
    irl_iterations: int = bounded(150, Integer(1, MAX_COUNT))
    n_demonstrations: int = bounded(100, Integer(1, MAX_DEMONSTRATIONS))
    demo_seed: int = bounded(0, Integer(0, MAX_SEED))
    test_seed: int = bounded(10_000, Integer(0, MAX_SEED))
    tuning_seed: int = bounded(1_000_000, Integer(0, MAX_SEED))
    validation_seed: int = bounded(2_000_000, Integer(0, MAX_SEED))
    new_start_gap: float = bounded(1.0, Positive(MAX_LENGTH, allow_zero=True))
    check_seed: int = bounded(3_000_000, Integer(0, MAX_SEED))
    check_start_seed: int = bounded(4_000_000, Integer(0, MAX_SEED))


def irl_grid_sides(world: WorldConfig, cell: float) -> tuple[int, int]:
    """The cells ``(ceil(2 L_x / cell), ceil(2 L_y / cell))`` that :data:`MAX_IRL_CELLS`
    bounds: the IRL grid lies in the plane of the first two axes (a 1-D world counts its
    one axis twice, as a square)."""
    h = world.half_sizes
    hx, hy = float(h[0]), float(h[1] if h.size > 1 else h[0])
    return math.ceil(2 * hx / cell), math.ceil(2 * hy / cell)


_SECTIONS: dict[str, type] = {
    "world": WorldConfig,
    "teacher": TeacherConfig,
    "filter": FilterConfig,
    "gng": GNGUConfig,
    "vocabulary": VocabularyConfig,
    "learner": LearnerConfig,
    "experiment": ExperimentConfig,
}


@dataclass(frozen=True)
class Config:
    """All of dbnoil's open choices, by section.

    Every section checks its fields when it is built (each field's bound is declared
    once, beside its default) and :class:`Config` checks what spans sections (the IRL
    grid's size). Configurations are immutable: :meth:`with_updates` returns a new one.

    Attributes
    ----------
    world:
        The arena, its goal(s), ``dt`` and the starts (:class:`WorldConfig`).
    teacher:
        The teacher's force field and odometry (:class:`TeacherConfig`).
    filter:
        The Null Force Filter (:class:`FilterConfig`).
    gng:
        GNG-U (:class:`GNGUConfig`).
    vocabulary:
        How GNG-U's nodes become the clusters and the transition matrix
        (:class:`VocabularyConfig`).
    learner:
        The OIL learner (:class:`LearnerConfig`).
    experiment:
        The baselines and the experiments' seeds (:class:`ExperimentConfig`).

    Raises
    ------
    ConfigError
        A section that is not of its type, or an IRL grid over :data:`MAX_IRL_CELLS` cells.

    Examples
    --------
    >>> cfg = Config().with_updates(teacher={"beta": 3.0}, world={"dt": 0.25})
    >>> cfg.teacher.beta, cfg.world.dt
    (3.0, 0.25)
    >>> Config.from_dict(cfg.to_dict()) == cfg
    True
    """

    world: WorldConfig = field(default_factory=WorldConfig)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    gng: GNGUConfig = field(default_factory=GNGUConfig)
    vocabulary: VocabularyConfig = field(default_factory=VocabularyConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)

    def __post_init__(self) -> None:
        for name, section_cls in _SECTIONS.items():
            value = getattr(self, name)
            if not isinstance(value, section_cls):
                raise ConfigError(
                    f"Config.{name} must be a {section_cls.__name__}, got {type(value).__name__}"
                )
        gx, gy = irl_grid_sides(self.world, self.experiment.irl_cell)
        if gx * gy > MAX_IRL_CELLS:
            spans = " x ".join(f"{2 * h:g}" for h in self.world.half_sizes[:2])
            raise ConfigError(
                f"experiment.irl_cell = {self.experiment.irl_cell:g} cuts the arena "
                f"({spans}: 2 x world.arena_half_size) into {gx} x {gy} = {gx * gy:,} IRL "
                f"cells; at most {MAX_IRL_CELLS:,} are allowed"
            )

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """A JSON-ready nested dict (tuples, nested ones too, become lists)."""
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            section = dataclasses.asdict(getattr(self, name))
            out[name] = {k: _lists(v) for k, v in section.items()}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Config:
        """Build a config from :meth:`to_dict`'s output; unknown keys are an error."""
        if not isinstance(data, dict):
            raise ConfigError(f"a config must be a mapping, got {type(data).__name__}")
        unknown = set(data) - set(_SECTIONS)
        if unknown:
            raise ConfigError(
                f"unknown config section(s): {sorted(unknown, key=str)}; known: {list(_SECTIONS)}"
            )
        return cls().with_updates(**data)

    def with_updates(self, **sections: dict[str, Any]) -> Config:
        """Return a copy with some fields of some sections replaced."""
        kwargs: dict[str, Any] = {}
        for name, updates in sections.items():
            if name not in _SECTIONS:
                raise ConfigError(f"unknown config section {name!r}; known: {list(_SECTIONS)}")
            if not isinstance(updates, dict):
                raise ConfigError(
                    f"config section {name!r} must be a mapping of field names to values, "
                    f"got {type(updates).__name__}"
                )
            section_cls = _SECTIONS[name]
            known = {f.name for f in dataclasses.fields(section_cls)}
            bad = set(updates) - known
            if bad:
                raise ConfigError(
                    f"unknown field(s) {sorted(bad, key=str)} in config section {name!r}; "
                    f"known: {sorted(known)}"
                )
            # Every field is type-checked by its section's __post_init__ (a ConfigError
            # naming section.field); the unknown-name check above leaves replace()
            # no other way to fail.
            kwargs[name] = dataclasses.replace(getattr(self, name), **updates)
        return dataclasses.replace(self, **kwargs)


#: The largest config file read (bytes).
MAX_CONFIG_BYTES = 2**20


def parse_config(text: str | bytes, *, source: str = "config") -> Config:
    """A :class:`Config` from JSON text: strict JSON (unique keys, finite numbers), then bounds.

    ``source`` names the text in messages (a file name). Missing sections and
    fields keep their defaults; unknown ones are refused.

    >>> parse_config('{"world": {"dt": 0.25}}').world.dt
    0.25
    >>> parse_config('{"world": {"dt": 0.25, "dt": 0.5}}')
    Traceback (most recent call last):
    ...
    dbnoil.errors.ConfigError: config is not valid JSON (duplicate key 'dt')
    """
    data = parse_json(text, ConfigError, what=source)
    return _config_from(data, source)


def load_config(path: str | os.PathLike[str]) -> Config:
    """Read a JSON config file (a regular file of at most 1 MiB) with :func:`parse_config`'s rules.

    Raises
    ------
    ConfigError
        The file is missing, not a regular file (a FIFO, a device, a directory),
        too large, not strict JSON (duplicate keys included), or holds a value out
        of bounds; the message names the file.
    """
    data = read_json_file(path, ConfigError, max_bytes=MAX_CONFIG_BYTES)
    return _config_from(data, os.fspath(path))


def _config_from(data: Any, source: str) -> Config:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a config must be a JSON object, got {type(data).__name__}")
    try:
        return Config.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc
