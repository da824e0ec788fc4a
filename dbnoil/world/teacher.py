"""The simulated teacher T of the paper's experiments (Section III-A).

T moves towards the goal G under the static velocity field of Campo et al. (2017,
the paper's ref. [11])::

    G(r) = (beta - lam * exp(-r^2 / psi)) * r_hat,

with ``r`` the distance to G and ``r_hat`` the unit vector pointing at G: cruise
speed ``beta`` far away, slowing to ``beta - lam`` at the goal (``lam <= beta``).
``teacher.swirl`` rotates that velocity by a fixed angle (0, the paper's radial
field, by default), so that the teacher spirals into the goal instead. In a world with
obstacles (``world.obstacles``) the field is then modulated to go around them
(:func:`dbnoil.world.obstacles.avoid_obstacles`).
Its motion is integrated with Euler steps of ``dt`` plus a small Gaussian
disturbance, and observed through a noisy odometry (the observations ``Z`` of
eq. (1)). :func:`simulate_demonstrations` turns ``n`` such runs from distinct
starts into :class:`~dbnoil.data.demonstrations.Demonstrations`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil._core.validation import finite_number
from dbnoil.config import Config
from dbnoil.data.demonstrations import MIN_LENGTH, Demonstrations
from dbnoil.errors import ConfigError
from dbnoil.world.arena import classify, obstacle_centers, sample_starts, validate_start
from dbnoil.world.obstacles import avoid_obstacles

__all__ = [
    "TeacherTrajectory",
    "force_field",
    "simulate_demonstrations",
    "teacher_paths",
    "teacher_trajectory",
]


def force_field(
    positions: Any,
    goal: Any,
    beta: float,
    lam: float,
    psi: float,
    swirl: float = 0.0,
    *,
    obstacles: Any = (),
    margin: float = 0.0,
) -> np.ndarray:
    """The teacher's velocity field, ``G(r) = (beta - lam exp(-r^2 / psi)) r_hat``.

    This is the velocity field model of the paper's Section III-A (from its
    ref. [11]): ``r`` is the distance from a position to the goal and ``r_hat`` the
    unit vector from the position to the goal.

    Parameters
    ----------
    positions:
        Positions, shape ``(..., d)`` with ``d`` in 1..3 (2 in the paper).
    goal:
        The goal, shape ``(2,)`` (or any shape that broadcasts with ``positions``).
    beta:
        Cruise speed far from the goal (``> 0``).
    lam:
        Slow-down at the goal (``0 <= lam <= beta``).
    psi:
        Squared length scale of the slow-down (``> 0``).
    swirl:
        Rotation of the velocity (degrees, counter-clockwise, ``|swirl| < 90``; 2-D
        positions only): ``R(swirl) G(r)``. 0 is the paper's radial field; any other
        angle keeps the speed and a radial component ``cos(swirl)`` of it, so the
        teacher spirals into the goal (a non-radial teacher for the experiments'
        ``swirl`` scenario).
    obstacles, margin:
        Disks ``(x, y, radius)`` to go around (``world.obstacles``; 2-D only) and the
        safety margin added to their radii (``teacher.obstacle_margin``): the velocity is
        then modulated by :func:`dbnoil.world.obstacles.avoid_obstacles`. None by
        default (the paper's field).

    Returns
    -------
    numpy.ndarray
        Velocities, float64, the broadcast shape of ``positions`` and ``goal``.
        The velocity is exactly zero at the goal (where ``r_hat`` is undefined);
        with ``lam == beta`` it also tends to zero as the goal is approached.

    Raises
    ------
    ConfigError
        If a parameter is out of range (``lam > beta`` included) or the last axes
        are not of one length in 1..3 (the field works in any of those dimensions).

    Examples
    --------
    Far from the goal the speed is ``beta``, pointing at the goal; at ``r^2 = psi`` it
    is ``beta - lam / e``:

    >>> force_field([[10.0, 0.0], [0.0, 2.0]], [0.0, 0.0], beta=2.0, lam=1.0, psi=4.0).round(4)
    array([[-2.    ,  0.    ],
           [ 0.    , -1.6321]])
    >>> v = force_field([10.0, 0.0], [0.0, 0.0], 2.0, 1.0, 4.0, swirl=60.0)  # spirals in
    >>> round(float(np.hypot(*v)), 4), v.round(4).tolist()
    (2.0, [-1.0, -1.7321])
    """
    beta = finite_number("beta", beta, positive=True)
    lam = finite_number("lam", lam)
    psi = finite_number("psi", psi, positive=True)
    swirl = finite_number("swirl", swirl, signed=True)
    if abs(swirl) >= 90.0:
        raise ConfigError(f"swirl must lie in (-90, 90) degrees, got {swirl}")
    if lam > beta:
        raise ConfigError(
            f"lam must not exceed beta (lambda <= beta in the paper's force field), "
            f"got lam={lam} > beta={beta}"
        )
    try:
        p = np.asarray(positions, dtype=np.float64)
        g = np.asarray(goal, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("positions and goal must be numeric arrays") from None
    if p.shape[-1:] not in ((1,), (2,), (3,)) or g.shape[-1:] != p.shape[-1:]:
        raise ConfigError(
            f"positions and goal must have the same last axis of length 1, 2 or 3, got "
            f"shapes {p.shape} and {g.shape}"
        )
    try:
        d = g - p
    except ValueError:
        raise ConfigError(
            f"positions {p.shape} and goal {g.shape} do not broadcast together"
        ) from None
    r = np.hypot(d[..., 0], d[..., 1]) if d.shape[-1] == 2 else np.sqrt((d * d).sum(-1))
    speed = beta - lam * np.exp(-(r**2) / psi)
    scale = np.divide(speed, r, out=np.zeros_like(r), where=r > 0)
    v = d * scale[..., None]
    if swirl != 0.0:
        if v.shape[-1] != 2:
            raise ConfigError("a swirl rotates plane velocities: positions must be 2-D")
        c, s = np.cos(np.radians(swirl)), np.sin(np.radians(swirl))
        v = np.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), axis=-1)
    if len(obstacles):
        v = avoid_obstacles(p, v, obstacles, margin)
    return v


@dataclass(frozen=True, eq=False)
class TeacherTrajectory:
    """One run of the teacher, start and final point included.

    Attributes
    ----------
    true_positions : numpy.ndarray
        The teacher's true positions ``x_0 .. x_K``, shape ``(K+1, 2)``.
    positions : numpy.ndarray
        The odometry: ``true_positions`` plus ``N(0, odometry_noise^2 I)``, shape ``(K+1, 2)``.
    times : numpy.ndarray
        ``k * dt`` for ``k = 0 .. K``, shape ``(K+1,)``.
    outcome : str
        How the run ended under :func:`dbnoil.world.arena.classify`: ``"success"``,
        ``"outside"`` or ``"lost"``.

    Examples
    --------
    >>> run = teacher_trajectory([10.0, 0.0], noise=False)
    >>> run.outcome, len(run), run.positions.shape
    ('success', 15, (15, 2))
    >>> bool((run.positions == run.true_positions).all()), run.times[:3].tolist()
    (True, [0.0, 0.5, 1.0])
    """

    true_positions: np.ndarray
    positions: np.ndarray
    times: np.ndarray
    outcome: str

    def __len__(self) -> int:
        """Number of samples ``K + 1``."""
        return len(self.times)


def teacher_trajectory(
    start: Any,
    config: Config | None = None,
    rng: SeedLike = None,
    *,
    noise: bool = True,
) -> TeacherTrajectory:
    """Run the teacher from ``start`` until the Stop condition.

    Euler steps ``x_{k+1} = x_k + dt G(x_k) + N(0, motion_noise^2 I)`` with
    :func:`force_field`'s ``G``, stopped as soon as :func:`dbnoil.world.arena.classify`
    returns an outcome for ``(x_{k+1}, k+1)`` (so at most ``max_steps`` steps).

    Parameters
    ----------
    start:
        The start ``(x, y)``, inside the arena.
    config:
        The configuration (``world`` and ``teacher`` sections); defaults if ``None``.
    rng:
        Source of the motion and odometry noise (see
        :func:`dbnoil._core.seeding.as_generator`); unused when ``noise`` is ``False``.
        The motion noise of every step is drawn first, then the odometry noise of
        all samples at once. A zero standard deviation draws nothing.
    noise:
        ``False`` turns off both noises: the motion is the deterministic Euler
        integration and the observed positions equal the true ones.

    Returns
    -------
    TeacherTrajectory
        Arrays are read-only.

    Raises
    ------
    ConfigError
        If ``start`` is not a finite point inside the arena, or ``config`` is not a Config.

    Examples
    --------
    >>> run = teacher_trajectory([10.0, 0.0], rng=0)     # the paper's teacher, noisy
    >>> run.outcome, len(run)
    ('success', 14)
    >>> bool(np.array_equal(run.positions, teacher_trajectory([10.0, 0.0], rng=0).positions))
    True
    """
    if config is None:
        config = Config()
    if not isinstance(config, Config):
        raise ConfigError(f"config must be a Config or None, got {type(config).__name__}")
    world, teacher = config.world, config.teacher
    x = validate_start(start, world)
    gen = as_generator(rng) if noise else None
    motion_sigma = teacher.motion_noise if noise else 0.0
    odometry_sigma = teacher.odometry_noise if noise else 0.0
    goal = np.asarray(world.goal, dtype=np.float64)
    dt = world.dt
    points = [x]
    outcome: str | None = None
    k = 0
    while outcome is None:
        v = force_field(
            x, goal, teacher.beta, teacher.lam, teacher.psi, teacher.swirl,
            obstacles=world.obstacles, margin=teacher.obstacle_margin,
        )  # fmt: skip
        x = x + dt * v
        if gen is not None and motion_sigma > 0:
            x = x + gen.normal(0.0, motion_sigma, size=x.shape[0])
        k += 1
        points.append(x)
        outcome = classify(x, k, world)
    true = np.array(points, dtype=np.float64)
    if gen is not None and odometry_sigma > 0:
        observed = true + gen.normal(0.0, odometry_sigma, size=true.shape)
    else:
        observed = true.copy()
    times = np.arange(len(true), dtype=np.float64) * dt
    for arr in (true, observed, times):
        arr.setflags(write=False)
    return TeacherTrajectory(true_positions=true, positions=observed, times=times, outcome=outcome)


def teacher_paths(starts: Any, config: Config | None = None) -> list[np.ndarray]:
    """The teacher's noise-free true paths from many starts at once.

    The same Euler steps and stop rule as ``teacher_trajectory(start, config,
    noise=False).true_positions``, all starts advanced together (one vectorised
    :func:`force_field` per step), for the experiments' references (STED and SSPD
    against the teacher from every test start). Equal to the one-start function up to
    the last bits of vectorised ``exp``.

    Parameters
    ----------
    starts:
        ``(n, d)`` start positions inside the arena.
    config:
        The configuration (``world`` and ``teacher``); defaults if ``None``.

    Returns
    -------
    list of numpy.ndarray
        ``n`` arrays ``(K_i + 1, d)``, start included.
    """
    if config is None:
        config = Config()
    world, teacher = config.world, config.teacher
    x = np.array([validate_start(s, world) for s in np.asarray(starts, dtype=float)])
    if x.size == 0:
        return []
    goals = np.asarray(world.goals, dtype=np.float64)
    center = np.asarray(world.arena_center, dtype=np.float64)
    goal = np.asarray(world.goal, dtype=np.float64)
    disks = obstacle_centers(world)
    radii = np.array([o[-1] for o in world.obstacles], dtype=np.float64)
    n = x.shape[0]
    paths: list[list[np.ndarray]] = [[p.copy()] for p in x]
    active = np.arange(n)
    k = 0
    while active.size:
        xa = x[active]
        xa = xa + world.dt * force_field(
            xa, goal, teacher.beta, teacher.lam, teacher.psi, teacher.swirl,
            obstacles=world.obstacles, margin=teacher.obstacle_margin,
        )  # fmt: skip
        x[active] = xa
        k += 1
        for i, p in zip(active, xa, strict=True):
            paths[i].append(p.copy())
        # the stop rule of dbnoil.world.arena.classify: outside, collision, success, lost
        outside = ~np.all(np.abs(xa - center) <= world.half_sizes, axis=1)
        if world.obstacles:
            rel = xa[:, None, :] - disks[None, :, :]
            sq = np.zeros(rel.shape[:2])
            for j in range(rel.shape[2]):  # squares added in coordinate order
                sq = sq + rel[:, :, j] * rel[:, :, j]
            outside |= np.any(sq <= radii * radii, axis=1)
        diff = xa[:, None, :] - goals[None, :, :]
        sq = np.zeros(diff.shape[:2])
        for j in range(diff.shape[2]):  # squares added in coordinate order
            sq = sq + diff[:, :, j] * diff[:, :, j]
        success = np.sqrt(sq).min(axis=1) <= world.goal_radius
        done = outside | success | (k >= world.max_steps)
        active = active[~done]
    return [np.array(p) for p in paths]


def simulate_demonstrations(
    n: int,
    seed: SeedLike = None,
    config: Config | None = None,
    *,
    noise: bool = True,
) -> Demonstrations:
    """Simulate ``n`` teacher demonstrations from distinct start positions.

    One generator, ``as_generator(seed)``, draws first the ``n`` starts
    (:func:`dbnoil.world.arena.sample_starts`, at least ``teacher.min_start_separation``
    apart), then the noise of trajectory 0, 1, ... in turn
    (:func:`teacher_trajectory`). The same ``seed`` and ``config`` give identical
    arrays.

    Parameters
    ----------
    n:
        Number of demonstrations (``>= 1``); their ids are ``0 .. n-1``.
    seed:
        Seed or generator.
    config:
        The configuration; defaults if ``None``.
    noise:
        Passed to :func:`teacher_trajectory`.

    Returns
    -------
    Demonstrations
        The odometry as ``positions``, with ``true_positions`` and times ``k * dt``.

    Raises
    ------
    ConfigError
        If ``n < 1``, if the starts cannot be placed, or if a run ends with fewer
        than 3 points (a start annulus reaching into the goal disk).

    Examples
    --------
    >>> demos = simulate_demonstrations(3, seed=0)
    >>> len(demos), demos.dt, [len(z) for z in demos.positions]
    (3, 0.5, [24, 20, 17])
    >>> again = simulate_demonstrations(3, seed=0)
    >>> all(np.array_equal(a, b) for a, b in zip(demos.positions, again.positions))
    True
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"n must be a positive integer, got {n!r}")
    if config is None:
        config = Config()
    if not isinstance(config, Config):
        raise ConfigError(f"config must be a Config or None, got {type(config).__name__}")
    gen = as_generator(seed)
    starts = sample_starts(int(n), gen, config.world, config.teacher.min_start_separation)
    runs = [teacher_trajectory(s, config, gen, noise=noise) for s in starts]
    for i, run in enumerate(runs):
        if len(run) < MIN_LENGTH:
            raise ConfigError(
                f"demonstration {i} from start {starts[i].tolist()} ended ({run.outcome!r}) after "
                f"{len(run) - 1} step(s); a demonstration needs at least {MIN_LENGTH} points. "
                f"Keep world.start_radius well away from world.goal_radius."
            )
    return Demonstrations(
        positions=tuple(r.positions for r in runs),
        times=tuple(r.times for r in runs),
        ids=tuple(range(len(runs))),
        true_positions=tuple(r.true_positions for r in runs),
    )
