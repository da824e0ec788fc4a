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
or :meth:`Config.with_updates`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from dbnoil.errors import ConfigError

__all__ = [
    "Config",
    "ExperimentConfig",
    "FilterConfig",
    "GNGUConfig",
    "LearnerConfig",
    "TeacherConfig",
    "VocabularyConfig",
    "WorldConfig",
]


def _positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    ok = value >= 0 if allow_zero else value > 0
    if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be a finite number {bound}, got {value!r}")


@dataclass(frozen=True)
class WorldConfig:
    """The goal-tracking arena (Section III-A and III-C of the paper).

    Attributes
    ----------
    arena_half_size:
        The arena is the square ``[-L, L]^2`` (units). Leaving it ends an episode as
        ``"outside"``.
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
        Start positions are drawn uniformly in area on the annulus with these inner
        and outer radii around G.
    """

    arena_half_size: float = 25.0
    goal: tuple[float, float] = (0.0, 0.0)
    goal_radius: float = 1.5
    dt: float = 0.5
    max_steps: int = 200
    max_speed: float = 4.0
    start_radius: tuple[float, float] = (12.0, 22.0)

    def __post_init__(self) -> None:
        _positive("world.arena_half_size", self.arena_half_size)
        _positive("world.goal_radius", self.goal_radius)
        _positive("world.dt", self.dt)
        _positive("world.max_speed", self.max_speed)
        object.__setattr__(self, "goal", tuple(float(g) for g in self.goal))
        object.__setattr__(self, "start_radius", tuple(float(r) for r in self.start_radius))
        if len(self.goal) != 2:
            raise ConfigError(f"world.goal must have 2 coordinates, got {self.goal!r}")
        if any(abs(g) >= self.arena_half_size for g in self.goal):
            raise ConfigError("world.goal must lie inside the arena")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ConfigError(f"world.max_steps must be a positive integer, got {self.max_steps!r}")
        lo, hi = self.start_radius
        if not (0 <= lo <= hi) or hi <= self.goal_radius:
            raise ConfigError(
                f"world.start_radius must be (inner, outer) with 0 <= inner <= outer and "
                f"outer > goal_radius, got {self.start_radius!r}"
            )
        L = self.arena_half_size
        farthest_corner = math.hypot(L + abs(self.goal[0]), L + abs(self.goal[1]))
        if lo >= farthest_corner:
            raise ConfigError(
                f"world.start_radius inner radius {lo} puts every start outside the arena "
                f"(its farthest corner is {farthest_corner:.3g} from the goal)"
            )


@dataclass(frozen=True)
class TeacherConfig:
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
    """

    beta: float = 2.0
    lam: float = 1.5
    psi: float = 30.0
    motion_noise: float = 0.05
    odometry_noise: float = 0.1
    min_start_separation: float = 0.5

    def __post_init__(self) -> None:
        _positive("teacher.beta", self.beta)
        _positive("teacher.lam", self.lam, allow_zero=True)
        _positive("teacher.psi", self.psi)
        _positive("teacher.motion_noise", self.motion_noise, allow_zero=True)
        _positive("teacher.odometry_noise", self.odometry_noise, allow_zero=True)
        _positive("teacher.min_start_separation", self.min_start_separation, allow_zero=True)
        if self.lam > self.beta:
            raise ConfigError(
                f"teacher.lam must not exceed teacher.beta (lambda <= beta in the paper's "
                f"force field), got lam={self.lam} > beta={self.beta}"
            )


@dataclass(frozen=True)
class FilterConfig:
    """Noise of the Null Force Filter (eqs. 1-3).

    ``Q = q_position I`` on the position block and ``q_velocity I`` on the velocity
    block, ``R = r I``, ``P0 = p0 I``. The null-force model predicts no motion, so
    ``q_position`` must absorb one step of real motion: with ``q_position = 0.04``
    and ``r = 0.01`` the steady-state Kalman gain is 0.83 and the filter follows a
    1 unit/step teacher with a constant lag of 0.17 units, which cancels in the
    velocity ``(X_t - X_{t-1}) / dt``. 0.04 is the value in the authors' group's
    public code; ``r = 0.01`` matches the default odometry noise (std 0.1).
    """

    q_position: float = 0.04
    q_velocity: float = 0.04
    r: float = 0.01
    p0: float = 1.0

    def __post_init__(self) -> None:
        for name in ("q_position", "q_velocity", "r", "p0"):
            _positive(f"filter.{name}", getattr(self, name))


@dataclass(frozen=True)
class GNGUConfig:
    """Growing Neural Gas with utility (Fritzke 1997); see :class:`dbnoil.gng.GNGU`.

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
    """

    max_nodes: int = 40
    eps_b: float = 0.05
    eps_n: float = 0.006
    insertion_interval: int = 200
    alpha: float = 0.5
    decay: float = 0.0005
    age_max: int = 100
    utility_k: float | None = 20.0
    passes: int = 20

    def __post_init__(self) -> None:
        if not isinstance(self.max_nodes, int) or self.max_nodes < 2:
            raise ConfigError(f"gng.max_nodes must be an integer >= 2, got {self.max_nodes!r}")
        for name in ("eps_b", "eps_n", "alpha", "decay"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                raise ConfigError(f"gng.{name} must lie in [0, 1], got {v!r}")
        for name in ("insertion_interval", "age_max", "passes"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"gng.{name} must be a positive integer, got {v!r}")
        if self.utility_k is not None:
            _positive("gng.utility_k", self.utility_k)


@dataclass(frozen=True)
class VocabularyConfig:
    """How GNG-U's nodes become the DBN's vocabulary and transition matrix.

    Attributes
    ----------
    features:
        What GNG-U clusters: ``"generalized_error"`` (the paper: the couples
        ``(X~, innovation)`` of eq. 3, the innovation expressed as a velocity,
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
    """

    features: Literal["generalized_error", "generalized_state"] = "generalized_error"
    velocity_weight: float = 4.0
    covariance_shrinkage: float = 2.0
    covariance_floor: float = 1e-6
    transition_smoothing: float = 0.0

    def __post_init__(self) -> None:
        if self.features not in ("generalized_error", "generalized_state"):
            raise ConfigError(
                "vocabulary.features must be 'generalized_error' or 'generalized_state', "
                f"got {self.features!r}"
            )
        _positive("vocabulary.velocity_weight", self.velocity_weight)
        _positive("vocabulary.covariance_shrinkage", self.covariance_shrinkage, allow_zero=True)
        _positive("vocabulary.covariance_floor", self.covariance_floor)
        _positive("vocabulary.transition_smoothing", self.transition_smoothing, allow_zero=True)


@dataclass(frozen=True)
class LearnerConfig:
    """The online phase: the OIL learner and its incremental Q-table (Section II-B).

    Attributes
    ----------
    policy:
        The imitation policy whose cost is the reward: ``"global"`` (``R_hat``,
        eq. 7, the mean of both costs), ``"action"`` (``P_dot`` alone, eq. 4) or
        ``"state"`` (``P_ddot`` alone, eq. 6).
    rho:
        A position farther than ``rho`` (units) from every recorded state becomes a
        new Q-table column (eq. 9); otherwise it maps to the nearest recorded state.
    eta:
        Learning rate of eq. (11).
    gamma:
        Discount of eq. (11). Eq. (11) bootstraps on probabilities, so its target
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
    qstar_max_nodes:
        Largest number of GNG clusters of the learner's state-action pairs (Q*, eq. 10).
    qstar_episodes:
        Q* clusters the pairs of the most recent ``qstar_episodes`` episodes
        (``None``: all of them, as the paper words it). Pairs of the early,
        exploring episodes lie where the trained policy never goes and pull
        clusters there: with all 4,000 episodes' pairs greedy tests on Q* reached
        the goal in 57 to 74% of 300 starts (3 seeds), with the last 1,000 in 100%.
    """

    policy: Literal["global", "action", "state"] = "global"
    rho: float = 3.0
    eta: float = 0.3
    gamma: float = 0.3
    epsilon_start: float = 1.0
    epsilon_end: float = 0.02
    epsilon_decay_episodes: int = 2000
    epsilon_schedule: Literal["exponential", "linear"] = "exponential"
    abnormality: Literal["chi2", "exp"] = "chi2"
    cost_scale: float = 2.0
    activation: Literal["position", "generalized_state"] = "position"
    qstar_max_nodes: int = 40
    qstar_episodes: int | None = 1000

    def __post_init__(self) -> None:
        if self.policy not in ("global", "action", "state"):
            raise ConfigError(
                f"learner.policy must be 'global', 'action' or 'state', got {self.policy!r}"
            )
        _positive("learner.rho", self.rho)
        for name in ("eta", "gamma", "epsilon_start", "epsilon_end"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                raise ConfigError(f"learner.{name} must lie in [0, 1], got {v!r}")
        if self.epsilon_end > self.epsilon_start:
            raise ConfigError("learner.epsilon_end must not exceed learner.epsilon_start")
        if not isinstance(self.epsilon_decay_episodes, int) or self.epsilon_decay_episodes < 1:
            raise ConfigError("learner.epsilon_decay_episodes must be a positive integer")
        if self.epsilon_schedule not in ("exponential", "linear"):
            raise ConfigError("learner.epsilon_schedule must be 'exponential' or 'linear'")
        if self.abnormality not in ("chi2", "exp"):
            raise ConfigError("learner.abnormality must be 'chi2' or 'exp'")
        _positive("learner.cost_scale", self.cost_scale)
        if self.activation not in ("position", "generalized_state"):
            raise ConfigError("learner.activation must be 'position' or 'generalized_state'")
        if not isinstance(self.qstar_max_nodes, int) or self.qstar_max_nodes < 2:
            raise ConfigError("learner.qstar_max_nodes must be an integer >= 2")
        if self.qstar_episodes is not None and (
            not isinstance(self.qstar_episodes, int) or self.qstar_episodes < 1
        ):
            raise ConfigError("learner.qstar_episodes must be a positive integer or None")

    def epsilon(self, episode: int) -> float:
        """The exploration rate of (0-based) ``episode``."""
        frac = min(max(episode, 0) / self.epsilon_decay_episodes, 1.0)
        a, b = self.epsilon_start, self.epsilon_end
        if self.epsilon_schedule == "exponential" and a > 0 and b > 0:
            return float(a * (b / a) ** frac)
        return float(a + (b - a) * frac)  # linear (also the exponential's limit at b = 0)


@dataclass(frozen=True)
class ExperimentConfig:
    """The baselines and the reproduction of Section III (see :mod:`dbnoil.experiments`).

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
    """

    baseline_gamma: float = 0.95
    baseline_eta: float = 0.3
    sparse_success: float = 1.0
    sparse_outside: float = -1.0
    irl_cell: float = 2.0
    irl_iterations: int = 150
    n_demonstrations: int = 100
    demo_seed: int = 0
    test_seed: int = 10_000

    def __post_init__(self) -> None:
        for name in ("baseline_gamma", "baseline_eta"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                raise ConfigError(f"experiment.{name} must lie in [0, 1], got {v!r}")
        _positive("experiment.irl_cell", self.irl_cell)
        for name in ("irl_iterations", "n_demonstrations"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"experiment.{name} must be a positive integer, got {v!r}")
        for name in ("demo_seed", "test_seed"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise ConfigError(f"experiment.{name} must be a non-negative integer, got {v!r}")
        if not (math.isfinite(self.sparse_success) and math.isfinite(self.sparse_outside)):
            raise ConfigError("experiment sparse rewards must be finite")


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

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """A JSON-ready nested dict (tuples become lists)."""
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            section = dataclasses.asdict(getattr(self, name))
            out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in section.items()}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Config:
        """Build a config from :meth:`to_dict`'s output; unknown keys are an error."""
        if not isinstance(data, dict):
            raise ConfigError(f"a config must be a mapping, got {type(data).__name__}")
        unknown = set(data) - set(_SECTIONS)
        if unknown:
            raise ConfigError(f"unknown config section(s): {sorted(unknown)}")
        return cls().with_updates(**data)

    def with_updates(self, **sections: dict[str, Any]) -> Config:
        """Return a copy with some fields of some sections replaced."""
        kwargs: dict[str, Any] = {}
        for name, updates in sections.items():
            if name not in _SECTIONS:
                raise ConfigError(f"unknown config section {name!r}; known: {sorted(_SECTIONS)}")
            if not isinstance(updates, dict):
                raise ConfigError(f"config section {name!r} must be a mapping")
            section_cls = _SECTIONS[name]
            known = {f.name for f in dataclasses.fields(section_cls)}
            bad = set(updates) - known
            if bad:
                raise ConfigError(
                    f"unknown field(s) {sorted(bad)} in config section {name!r}; known: {sorted(known)}"
                )
            fixed = {k: tuple(v) if isinstance(v, list) else v for k, v in updates.items()}
            try:
                kwargs[name] = dataclasses.replace(getattr(self, name), **fixed)
            except TypeError as exc:  # pragma: no cover - guarded by the check above
                raise ConfigError(str(exc)) from None
        return dataclasses.replace(self, **kwargs)
