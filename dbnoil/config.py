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
* ``world.dt`` lies in ``[MIN_DT, MAX_DT]`` = ``[1e-6, 1e6]`` s and
  ``learner.cost_scale`` is at least :data:`MIN_COST_SCALE` (1e-6), since both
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
import numbers
import os
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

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
    "Config",
    "ExperimentConfig",
    "FilterConfig",
    "GNGUConfig",
    "LearnerConfig",
    "TeacherConfig",
    "VocabularyConfig",
    "WorldConfig",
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
#: Counts that size only loops.
MAX_COUNT = 10**9
#: Lengths (units) and speeds (units/s).
MAX_LENGTH = 1e6
#: Squared lengths and variances (units^2).
MAX_VARIANCE = MAX_LENGTH**2
#: Every other real number.
MAX_MAGNITUDE = 1e12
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


def _is_number(value: Any) -> bool:
    """A real number that is not a boolean (``True`` is not ``1`` here).

    Python and numpy ints and floats qualify (numpy's booleans are not
    :class:`numbers.Real`); strings, ``None`` and sequences do not.
    """
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _show(value: Any) -> str:
    """``repr(value)``, safe and short: an integer too long to print is described instead."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        v = int(value)
        if v.bit_length() > 128:
            digits = int(v.bit_length() * math.log10(2)) + 1
            return f"an integer of about {digits} digits"
    try:
        text = repr(value)
    except Exception:  # a repr that fails (or an int beyond Python's print limit)
        text = f"<{type(value).__name__}>"
    return text if len(text) <= 80 else text[:77] + "..."


def _describe(value: Any) -> str:
    return f"{_show(value)} ({type(value).__name__})"


def _to_float(name: str, value: Any, what: str) -> float:
    """``float(value)``, or a :class:`ConfigError` when it overflows or is not finite."""
    try:
        v = float(value)
    except (OverflowError, ValueError, TypeError) as exc:
        raise ConfigError(
            f"{name} must be {what}, got {_show(value)} (out of float range)"
        ) from exc
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be {what}, got {_show(value)}")
    return v


def _g(x: float) -> str:
    return f"{x:g}"


def _number(name: str, value: Any, *, maximum: float = MAX_MAGNITUDE) -> float:
    """``value`` as a finite float with ``|value| <= maximum``, or a :class:`ConfigError`."""
    what = f"a finite number in [-{_g(maximum)}, {_g(maximum)}]"
    if not _is_number(value):
        raise ConfigError(f"{name} must be {what}, got {_describe(value)}")
    v = _to_float(name, value, what)
    if abs(v) > maximum:
        raise ConfigError(f"{name} must be {what}, got {_show(value)}")
    return v


def _positive(
    name: str,
    value: Any,
    *,
    allow_zero: bool = False,
    maximum: float = MAX_MAGNITUDE,
    minimum: float | None = None,
) -> float:
    """``value`` as a finite float ``> 0`` (``>= 0`` with ``allow_zero``), at most ``maximum``.

    ``minimum``: a positive lower bound instead (for values that divide).
    """
    if minimum is not None:
        bound = f"in [{_g(minimum)}, {_g(maximum)}]"
    else:
        bound = f"{'>= 0' if allow_zero else '> 0'} and <= {_g(maximum)}"
    what = f"a finite number {bound}"
    if not _is_number(value):
        raise ConfigError(f"{name} must be {what}, got {_describe(value)}")
    v = _to_float(name, value, what)
    if minimum is not None:
        ok = minimum <= v <= maximum
    else:
        ok = (v >= 0 if allow_zero else v > 0) and v <= maximum
    if not ok:
        raise ConfigError(f"{name} must be {what}, got {_show(value)}")
    return v


def _unit(name: str, value: Any) -> float:
    """``value`` as a float in ``[0, 1]``."""
    if not _is_number(value):
        raise ConfigError(f"{name} must be a number in [0, 1], got {_describe(value)}")
    v = _to_float(name, value, "a number in [0, 1]")
    if not 0 <= v <= 1:
        raise ConfigError(f"{name} must lie in [0, 1], got {_show(value)}")
    return v


def _integer(
    name: str, value: Any, *, minimum: int, maximum: int, none_means: str | None = None
) -> int:
    """``value`` as an int in ``[minimum, maximum]`` (booleans and floats are refused)."""
    what = f"an integer in [{minimum}, {maximum:,}]"
    if none_means is not None:
        what += f" or None ({none_means})"
    if not isinstance(value, numbers.Integral) or isinstance(value, bool):
        raise ConfigError(f"{name} must be {what}, got {_describe(value)}")
    v = int(value)
    if not minimum <= v <= maximum:
        raise ConfigError(f"{name} must be {what}, got {_show(v)}")
    return v


def _pair(name: str, value: Any, *, maximum: float = MAX_LENGTH) -> tuple[float, float]:
    """``value`` as a pair of finite floats (a list or tuple of two numbers)."""
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()  # a numpy array of 2 numbers
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{name} must be a pair of numbers, got {_describe(value)}")
    if len(value) != 2:
        raise ConfigError(f"{name} must have 2 numbers, got {len(value)}: {_show(value)}")
    return (
        _number(f"{name}[0]", value[0], maximum=maximum),
        _number(f"{name}[1]", value[1], maximum=maximum),
    )


def _point(name: str, value: Any, dim: int, *, origin: bool = False) -> tuple[float, ...]:
    """``value`` as ``dim`` finite floats; ``None`` (or, with ``origin``, a zero point of
    another length) is the origin."""
    if value is None:
        return (0.0,) * dim
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{name} must be {dim} numbers, got {_describe(value)}")
    nums = tuple(_number(f"{name}[{i}]", v, maximum=MAX_LENGTH) for i, v in enumerate(value))
    if len(nums) != dim:
        if origin and all(v == 0 for v in nums):
            return (0.0,) * dim
        raise ConfigError(
            f"{name} must have {dim} numbers (world.dim = {dim}), got {len(nums)}: {_show(value)}"
        )
    return nums


#: ``world.extra_goals``, ``world.start_points``: at most this many points.
MAX_POINTS = 100_000


def _points(name: str, value: Any, dim: int) -> tuple[tuple[float, ...], ...]:
    """``value`` as a tuple of points of ``dim`` finite floats each."""
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{name} must be a list of points, got {_describe(value)}")
    if len(value) > MAX_POINTS:
        raise ConfigError(f"{name} holds {len(value)} points; at most {MAX_POINTS}")
    return tuple(_point(f"{name}[{i}]", p, dim) for i, p in enumerate(value))


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        known = ", ".join(repr(c) for c in choices[:-1]) + f" or {choices[-1]!r}"
        raise ConfigError(f"{name} must be {known}, got {_describe(value)}")
    return value


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _half_sizes(name: str, value: Any, dim: int) -> float | tuple[float, ...]:
    """An arena's half side: one number (the cube, a float) or ``dim`` numbers (the box,
    a tuple; ``dim`` equal numbers become the one number), each a length ``> 0``."""
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()  # a numpy scalar or array
    if not isinstance(value, (list, tuple)):
        return _positive(name, value, maximum=MAX_LENGTH)
    if len(value) != dim:
        raise ConfigError(
            f"{name} must be one number (a cube) or {dim} numbers (a box, one per axis: "
            f"world.dim = {dim}), got {len(value)}: {_show(value)}"
        )
    halves = tuple(_positive(f"{name}[{i}]", v, maximum=MAX_LENGTH) for i, v in enumerate(value))
    return halves[0] if all(h == halves[0] for h in halves) else halves


def _show_half(half: float | tuple[float, ...]) -> str:
    return _g(half) if isinstance(half, float) else "(" + ", ".join(_g(h) for h in half) + ")"


@dataclass(frozen=True)
class WorldConfig:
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

    ``goal`` defaults to the origin in ``dim`` dimensions (a zero ``goal`` of another
    length is read the same way).

    Examples
    --------
    >>> box = WorldConfig(dim=3, arena_half_size=(500.0, 500.0, 8.0), start_radius=(0.0, 5.0))
    >>> box.half_sizes.tolist(), box.is_cube, WorldConfig(arena_half_size=(30, 30)).arena_half_size
    ([500.0, 500.0, 8.0], False, 30.0)
    """

    arena_half_size: float | tuple[float, ...] = 25.0
    goal: tuple[float, ...] | None = None
    goal_radius: float = 1.5
    dt: float = 0.5
    max_steps: int = 200
    max_speed: float = 4.0
    start_radius: tuple[float, float] = (12.0, 22.0)
    dim: int = 2
    arena_center: tuple[float, ...] | None = None
    extra_goals: tuple[tuple[float, ...], ...] = ()
    start_points: tuple[tuple[float, ...], ...] = ()
    start_spread: float = 0.0

    def __post_init__(self) -> None:
        for name in ("goal_radius", "max_speed"):
            _set(self, name, _positive(f"world.{name}", getattr(self, name), maximum=MAX_LENGTH))
        _set(self, "dt", _positive("world.dt", self.dt, minimum=MIN_DT, maximum=MAX_DT))
        d = _integer("world.dim", self.dim, minimum=1, maximum=3)
        _set(self, "dim", d)
        half = _half_sizes("world.arena_half_size", self.arena_half_size, d)
        _set(self, "arena_half_size", half)
        halves = np.full(d, half) if isinstance(half, float) else np.array(half)
        halves.setflags(write=False)
        _set(self, "_half_sizes", halves)
        _set(self, "arena_center", _point("world.arena_center", self.arena_center, d, origin=True))
        _set(self, "goal", _point("world.goal", self.goal, d, origin=True))
        _set(self, "start_radius", _pair("world.start_radius", self.start_radius))
        v = _integer("world.max_steps", self.max_steps, minimum=1, maximum=MAX_STEPS)
        _set(self, "max_steps", v)
        _set(self, "extra_goals", _points("world.extra_goals", self.extra_goals, d))
        _set(self, "start_points", _points("world.start_points", self.start_points, d))
        v = _positive("world.start_spread", self.start_spread, maximum=MAX_LENGTH, allow_zero=True)
        _set(self, "start_spread", v)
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
    swirl:
        Rotation of the field's direction (degrees, counter-clockwise, at most 89 in
        absolute value): 0 is the paper's radial field; otherwise the teacher
        spirals into the goal (a non-radial teacher, :mod:`dbnoil.world.scenarios`).
    """

    beta: float = 2.0
    lam: float = 1.5
    psi: float = 30.0
    motion_noise: float = 0.05
    odometry_noise: float = 0.1
    min_start_separation: float = 0.5
    swirl: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "beta", _positive("teacher.beta", self.beta, maximum=MAX_LENGTH))
        _set(self, "swirl", _number("teacher.swirl", self.swirl, maximum=MAX_SWIRL))
        _set(self, "psi", _positive("teacher.psi", self.psi, maximum=MAX_VARIANCE))
        for name in ("lam", "motion_noise", "odometry_noise", "min_start_separation"):
            v = _positive(
                f"teacher.{name}", getattr(self, name), allow_zero=True, maximum=MAX_LENGTH
            )
            _set(self, name, v)
        if self.lam > self.beta:
            raise ConfigError(
                f"teacher.lam must not exceed teacher.beta (lambda <= beta in the paper's "
                f"force field), got lam={self.lam} > beta={self.beta}"
            )


@dataclass(frozen=True)
class FilterConfig:
    """Noise of the Null Force Filter (eqs. (1)-(3)).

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
            v = _positive(f"filter.{name}", getattr(self, name), maximum=MAX_VARIANCE)
            _set(self, name, v)


@dataclass(frozen=True)
class GNGUConfig:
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
        v = _integer("gng.max_nodes", self.max_nodes, minimum=2, maximum=MAX_NODES)
        _set(self, "max_nodes", v)
        for name in ("eps_b", "eps_n", "alpha", "decay"):
            _set(self, name, _unit(f"gng.{name}", getattr(self, name)))
        for name in ("insertion_interval", "age_max"):
            v = _integer(f"gng.{name}", getattr(self, name), minimum=1, maximum=MAX_COUNT)
            _set(self, name, v)
        _set(self, "passes", _integer("gng.passes", self.passes, minimum=1, maximum=MAX_PASSES))
        if self.utility_k is not None:
            _set(self, "utility_k", _positive("gng.utility_k", self.utility_k))


@dataclass(frozen=True)
class VocabularyConfig:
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
    """

    features: Literal["generalized_error", "generalized_state"] = "generalized_error"
    velocity_weight: float = 4.0
    covariance_shrinkage: float = 2.0
    covariance_floor: float = 1e-6
    transition_smoothing: float = 0.0
    scale: Literal["auto", "data", "fixed"] = "auto"

    def __post_init__(self) -> None:
        _choice("vocabulary.features", self.features, ("generalized_error", "generalized_state"))
        _choice("vocabulary.scale", self.scale, ("auto", "data", "fixed"))
        v = _positive("vocabulary.velocity_weight", self.velocity_weight, minimum=1e-6, maximum=1e6)
        _set(self, "velocity_weight", v)
        v = _positive("vocabulary.covariance_floor", self.covariance_floor, maximum=MAX_VARIANCE)
        _set(self, "covariance_floor", v)
        for name in ("covariance_shrinkage", "transition_smoothing"):
            v = _positive(f"vocabulary.{name}", getattr(self, name), allow_zero=True)
            _set(self, name, v)


@dataclass(frozen=True)
class LearnerConfig:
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
        A constant flow (units/s, ``world.dim`` numbers; empty: none) added to every
        step of the learner: its world has a current the teacher's did not (the
        ``drift`` scenario). The learner's generalized state and its costs see the
        motion it reached, ``Psi * direction + current``.
    action_rotation:
        The learner's actuators rotated by this angle (degrees, counter-clockwise, in
        the plane): its action ``k`` moves along its direction ``k`` turned by it (the
        ``embodiment`` scenario). The actions keep their names (what a demonstration
        is labelled with); only where they move the learner changes.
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
    state_cost: Literal["clg_prediction", "predicted_cluster"] = "clg_prediction"
    qstar_max_nodes: int = 40
    qstar_episodes: int | None = 1000
    current: tuple[float, ...] = ()
    action_rotation: float = 0.0

    def __post_init__(self) -> None:
        _choice("learner.policy", self.policy, ("global", "action", "state"))
        _set(self, "rho", _positive("learner.rho", self.rho, maximum=MAX_LENGTH))
        for name in ("eta", "gamma", "epsilon_start", "epsilon_end"):
            _set(self, name, _unit(f"learner.{name}", getattr(self, name)))
        if self.epsilon_end > self.epsilon_start:
            raise ConfigError(
                f"learner.epsilon_end must not exceed learner.epsilon_start, got "
                f"epsilon_end={self.epsilon_end} > epsilon_start={self.epsilon_start}"
            )
        v = _integer(
            "learner.epsilon_decay_episodes",
            self.epsilon_decay_episodes,
            minimum=1,
            maximum=MAX_COUNT,
        )
        _set(self, "epsilon_decay_episodes", v)
        _choice("learner.epsilon_schedule", self.epsilon_schedule, ("exponential", "linear"))
        _choice("learner.abnormality", self.abnormality, ("chi2", "exp"))
        v = _positive(
            "learner.cost_scale", self.cost_scale, minimum=MIN_COST_SCALE, maximum=MAX_LENGTH
        )
        _set(self, "cost_scale", v)
        _choice("learner.activation", self.activation, ("position", "generalized_state"))
        _choice("learner.state_cost", self.state_cost, ("clg_prediction", "predicted_cluster"))
        v = _integer("learner.qstar_max_nodes", self.qstar_max_nodes, minimum=2, maximum=MAX_NODES)
        _set(self, "qstar_max_nodes", v)
        if self.qstar_episodes is not None:
            v = _integer(
                "learner.qstar_episodes",
                self.qstar_episodes,
                minimum=1,
                maximum=MAX_COUNT,
                none_means="all episodes",
            )
            _set(self, "qstar_episodes", v)
        cur = self.current
        if type(cur).__module__ == "numpy" and hasattr(cur, "tolist"):
            cur = cur.tolist()
        if not isinstance(cur, (list, tuple)) or len(cur) > 3:
            raise ConfigError(f"learner.current must be 0 to 3 numbers, got {_describe(cur)}")
        cur = tuple(_number(f"learner.current[{i}]", v, maximum=MAX_LENGTH) for i, v in enumerate(cur))
        _set(self, "current", cur)
        v = _number("learner.action_rotation", self.action_rotation, maximum=180.0)
        _set(self, "action_rotation", v)

    def epsilon(self, episode: int) -> float:
        """The exploration rate of (0-based) ``episode``."""
        frac = min(max(episode, 0) / self.epsilon_decay_episodes, 1.0)
        a, b = self.epsilon_start, self.epsilon_end
        if self.epsilon_schedule == "exponential" and a > 0 and b > 0:
            return float(a * (b / a) ** frac)
        return float(a + (b - a) * frac)  # linear (also the exponential's limit at b = 0)


@dataclass(frozen=True)
class ExperimentConfig:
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
    new_start_gap:
        The "new starts" scenario tests from starts farther than
        ``world.start_radius[1] + new_start_gap`` from the goal (units), where no
        training episode or demonstration started.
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
    tuning_seed: int = 1_000_000
    validation_seed: int = 2_000_000
    new_start_gap: float = 1.0

    def __post_init__(self) -> None:
        for name in ("baseline_gamma", "baseline_eta"):
            _set(self, name, _unit(f"experiment.{name}", getattr(self, name)))
        for name in ("sparse_success", "sparse_outside"):
            _set(self, name, _number(f"experiment.{name}", getattr(self, name)))
        _set(self, "irl_cell", _positive("experiment.irl_cell", self.irl_cell, maximum=MAX_LENGTH))
        v = _integer("experiment.irl_iterations", self.irl_iterations, minimum=1, maximum=MAX_COUNT)
        _set(self, "irl_iterations", v)
        v = _integer(
            "experiment.n_demonstrations",
            self.n_demonstrations,
            minimum=1,
            maximum=MAX_DEMONSTRATIONS,
        )
        _set(self, "n_demonstrations", v)
        for name in ("demo_seed", "test_seed", "tuning_seed", "validation_seed"):
            v = _integer(f"experiment.{name}", getattr(self, name), minimum=0, maximum=MAX_SEED)
            _set(self, name, v)
        v = _positive(
            "experiment.new_start_gap", self.new_start_gap, allow_zero=True, maximum=MAX_LENGTH
        )
        _set(self, "new_start_gap", v)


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
            spans = " x ".join(_g(2 * h) for h in self.world.half_sizes[:2])
            raise ConfigError(
                f"experiment.irl_cell = {self.experiment.irl_cell:g} cuts the arena "
                f"({spans}: 2 x world.arena_half_size) into {gx} x {gy} = {gx * gy:,} IRL "
                f"cells; at most {MAX_IRL_CELLS:,} are allowed"
            )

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
    from dbnoil._core.safe_reading import parse_json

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
    from dbnoil._core.safe_reading import read_json_file

    data = read_json_file(path, ConfigError, max_bytes=MAX_CONFIG_BYTES)
    return _config_from(data, os.fspath(path))


def _config_from(data: Any, source: str) -> Config:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a config must be a JSON object, got {type(data).__name__}")
    try:
        return Config.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc
