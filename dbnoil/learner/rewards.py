"""What rewards a learner: the imitation reward of OIL and the baselines' rewards.

OIL is rewarded by ``1 - cost`` of its imitation policy (eq. (11)'s normalised reward
``1 - R_hat``, or ``1 - P_dot`` / ``1 - P_ddot`` when trained with one policy alone,
Section III-C.2). The baselines of the experiments are the same learner with another
:class:`RewardSpec`: a sparse task reward (Q-learning), the decrease of the distance to
the goal (self-learning) or a reward per grid cell learned by IRL.

:func:`step_reward` is the readable definition of one step's reward; the compiled
episode loop computes the same (``dbnoil._kernels.episode.step_reward``) and writes it
per step, so nothing recomputes rewards after an episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from dbnoil._core.validation import finite_number, finite_numbers
from dbnoil._kernels.params import COLLISION, OUTSIDE, RewardParams
from dbnoil.errors import ConfigError, ModelFormatError
from dbnoil.world.actions import goal_distance

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil._kernels.params import WorldParams

__all__ = ["POLICY_COST_COLUMN", "REWARD_CODE", "UPDATE_CODE", "RewardSpec", "step_reward"]

#: Reward kinds and table updates as the episode loop codes them.
REWARD_CODE = {"imitation": 0, "sparse": 1, "distance": 2, "grid": 3, "potential": 4}
UPDATE_CODE = {"probabilistic": 0, "q_learning": 1}

#: The imitation policy (``config.learner.policy``) -> the cost it minimises, as a column
#: of the per-step costs ``(P_dot, P_ddot, R_hat)`` (eqs. (4), (6), (7)).
POLICY_COST_COLUMN = {"action": 0, "state": 1, "global": 2}


@dataclass(frozen=True)
class RewardSpec:
    """What rewards the learner and how its table is updated.

    Attributes
    ----------
    kind:
        ``"imitation"``: ``1 - cost`` of the learner's imitation policy (OIL);
        ``"sparse"``: only the outcome rewards below; ``"distance"``: the decrease
        of the distance to the goal per unit of step length (in ``[-1, 1]``) plus
        the outcome rewards; ``"grid"``: a reward per grid cell of the reached
        position (e.g. learned by IRL) plus the outcome rewards; ``"potential"``: the
        potential-based shaping ``discount * phi(s') - phi(s)`` of ``phi(s) = -(d(s) -
        goal_radius) / unit`` (Ng, Harada and Russell 1999; ``d`` the distance to the
        nearest goal, so ``phi`` is zero on the goal's rim) plus the outcome rewards.
    update:
        ``"probabilistic"`` (eq. (11), the column renormalised: rewards must lie in
        ``[0, 1]``) or ``"q_learning"`` (``Q += eta (r + gamma max Q' - Q)``).
    outcome_rewards:
        Added on the step that ends an episode as ``(running, success, lost, outside)``;
        a collision (an obstacle entered, ``world.obstacles``) earns ``outside``'s.
    scale, shift:
        The reward used is ``scale * r + shift``.
    grid, grid_origin, grid_cell:
        The ``"grid"`` reward: a row-major ``(gx * gy,)`` array over cells of size
        ``grid_cell`` starting at ``grid_origin`` (the same layout as
        :class:`~dbnoil.learner.qtable.QTable`'s index).
    name:
        A label for reports.
    discount, unit:
        The ``"potential"`` reward's discount (the learner's ``gamma``, for the shaping
        to leave the optimal policies of the outcome rewards as they are) and its unit
        length (``> 0``). Other kinds keep the defaults (1, 1).

    Raises
    ------
    ConfigError
        If a field is out of range, or the probabilistic update would get rewards
        outside ``[0, 1]`` (:meth:`reward_bounds`).

    Examples
    --------
    The OIL reward (``1 - R_hat``, eq. (11)'s update), and the baselines' sparse reward:

    >>> RewardSpec().reward_bounds()
    (0.0, 1.0)
    >>> q = RewardSpec(kind="sparse", update="q_learning", outcome_rewards=(0, 1, 0, -1))
    >>> q.kind, q.reward_bounds()
    ('sparse', (-1.0, 1.0))
    """

    kind: Literal["imitation", "sparse", "distance", "grid", "potential"] = "imitation"
    update: Literal["probabilistic", "q_learning"] = "probabilistic"
    outcome_rewards: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    scale: float = 1.0
    shift: float = 0.0
    grid: np.ndarray | None = field(default=None, compare=False)
    grid_origin: tuple[float, float] = (0.0, 0.0)
    grid_cell: float = 1.0
    grid_shape: tuple[int, int] = (1, 1)
    name: str = "OIL"
    discount: float = 1.0
    unit: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str) or self.kind not in REWARD_CODE:
            raise ConfigError(
                f"reward kind must be one of {sorted(REWARD_CODE)}, got {self.kind!r}"
            )
        if not isinstance(self.update, str) or self.update not in UPDATE_CODE:
            raise ConfigError(f"update must be one of {sorted(UPDATE_CODE)}, got {self.update!r}")
        outcome = finite_numbers("outcome_rewards", self.outcome_rewards, 4)
        object.__setattr__(self, "outcome_rewards", outcome)
        for name in ("scale", "shift"):
            object.__setattr__(self, name, finite_number(name, getattr(self, name), signed=True))
        object.__setattr__(self, "grid_origin", finite_numbers("grid_origin", self.grid_origin, 2))
        cell = finite_number("grid_cell", self.grid_cell, positive=True)
        object.__setattr__(self, "grid_cell", cell)
        shape = self.grid_shape
        if (
            not isinstance(shape, (list, tuple))
            or len(shape) != 2
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in shape)
            or min(int(v) for v in shape) < 1
        ):
            raise ConfigError(f"grid_shape must be 2 integers >= 1, got {shape!r}")
        object.__setattr__(self, "grid_shape", tuple(int(v) for v in shape))
        discount = finite_number("discount", self.discount)
        if discount > 1.0:
            raise ConfigError(f"discount must lie in [0, 1], got {discount:g}")
        object.__setattr__(self, "discount", discount)
        object.__setattr__(self, "unit", finite_number("unit", self.unit, positive=True))
        if self.kind != "potential" and (self.discount, self.unit) != (1.0, 1.0):
            raise ConfigError("discount and unit belong to the 'potential' reward")
        if not isinstance(self.name, str):
            raise ConfigError(f"name must be a string, got {self.name!r}")
        if self.kind == "grid":
            if self.grid is None:
                raise ConfigError("a 'grid' reward needs its grid")
            g = np.ascontiguousarray(self.grid, dtype=float).ravel()
            gx, gy = self.grid_shape
            if g.size != gx * gy or not np.all(np.isfinite(g)):
                raise ConfigError(
                    "the reward grid must be finite with grid_shape[0] * grid_shape[1] cells"
                )
            object.__setattr__(self, "grid", g)
        if self.update == "probabilistic" and self.kind in ("sparse", "potential"):
            raise ConfigError("the probabilistic update needs rewards in [0, 1]; use q_learning")
        if self.update == "probabilistic":
            lo, hi = self.reward_bounds()
            if not (lo >= 0.0 and hi <= 1.0):
                raise ConfigError(
                    f"the probabilistic update needs rewards in [0, 1]; this {self.kind!r} "
                    f"reward spans [{lo:g}, {hi:g}] (use scale/shift or q_learning)"
                )

    def reward_bounds(self) -> tuple[float, float]:
        """The smallest and largest reward of one step (after ``scale`` and ``shift``)."""
        o = self.outcome_rewards
        if self.kind == "imitation":
            lo, hi = 0.0, 1.0  # 1 - cost; no outcome rewards
        elif self.kind == "sparse":
            lo, hi = min(o), max(o)
        elif self.kind == "distance":
            lo, hi = -1.0 + min(o), 1.0 + max(o)
        elif self.kind == "potential":
            # (d0 - discount d1) / unit: unbounded in the arena's size
            lo, hi = -math.inf, math.inf
        else:
            g = np.asarray(self.grid, dtype=float)
            lo, hi = float(g.min()) + min(o), float(g.max()) + max(o)
        a, b = self.scale * lo + self.shift, self.scale * hi + self.shift
        return (min(a, b), max(a, b))

    def params(self) -> RewardParams:
        """This reward as the episode loop takes it (:class:`dbnoil.learner.episode.RewardParams`)."""
        return RewardParams(
            kind=REWARD_CODE[self.kind],
            outcome_rewards=np.asarray(self.outcome_rewards, dtype=float),
            grid=self.grid if self.grid is not None else np.zeros(1),
            grid_origin=np.asarray(self.grid_origin, dtype=float),
            grid_cell=float(self.grid_cell),
            grid_gx=int(self.grid_shape[0]),
            grid_gy=int(self.grid_shape[1]),
            scale=float(self.scale),
            shift=float(self.shift),
            discount=float(self.discount),
            unit=float(self.unit),
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON layout (``discount`` and ``unit`` only for the ``"potential"`` kind: the
        other kinds keep the layout they had before it)."""
        out: dict[str, Any] = {
            "kind": self.kind,
            "update": self.update,
            "outcome_rewards": list(self.outcome_rewards),
            "scale": self.scale,
            "shift": self.shift,
            "grid_origin": list(self.grid_origin),
            "grid_cell": self.grid_cell,
            "grid_shape": list(self.grid_shape),
            "name": self.name,
        }
        if self.kind == "potential":
            out.update(discount=self.discount, unit=self.unit)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], grid: np.ndarray | None = None) -> RewardSpec:
        """The inverse of :meth:`to_dict` (``grid`` for a ``"grid"`` reward).

        Exactly the keys of :meth:`to_dict` with values of their types; anything
        else raises :class:`~dbnoil.errors.ModelFormatError`.
        """
        if not isinstance(data, dict):
            raise ModelFormatError(
                f"invalid reward specification: must be an object, got {type(data).__name__}"
            )
        keys = _REWARD_KEYS + (_POTENTIAL_KEYS if data.get("kind") == "potential" else ())
        missing = [k for k in keys if k not in data]
        unknown = sorted(set(data) - set(keys))
        if missing or unknown:
            raise ModelFormatError(
                f"invalid reward specification: missing key(s) {missing}, unknown key(s) {unknown}"
            )
        for key in ("outcome_rewards", "grid_origin", "grid_shape"):
            if not isinstance(data[key], list):
                raise ModelFormatError(
                    f"invalid reward specification: {key} must be a list, got {data[key]!r}"
                )
        try:
            return cls(
                kind=data["kind"],
                update=data["update"],
                outcome_rewards=tuple(data["outcome_rewards"]),  # type: ignore[arg-type]
                scale=data["scale"],
                shift=data["shift"],
                grid=grid,
                grid_origin=tuple(data["grid_origin"]),  # type: ignore[arg-type]
                grid_cell=data["grid_cell"],
                grid_shape=tuple(data["grid_shape"]),  # type: ignore[arg-type]
                name=data["name"],
                **{k: data[k] for k in _POTENTIAL_KEYS if k in data},
            )
        except (ConfigError, TypeError, ValueError) as exc:
            raise ModelFormatError(f"invalid reward specification: {exc}") from None


_REWARD_KEYS = (
    "kind",
    "update",
    "outcome_rewards",
    "scale",
    "shift",
    "grid_origin",
    "grid_cell",
    "grid_shape",
    "name",
)
_POTENTIAL_KEYS = ("discount", "unit")


def step_reward(
    reward: RewardParams,
    costs: np.ndarray,
    cost_column: int,
    outcome: int,
    position: np.ndarray,
    reached: np.ndarray,
    step_length: float,
    world: WorldParams,
) -> float:
    """The reward of one step from ``position`` to ``reached`` that ended with ``outcome``.

    ``costs`` are the step's ``(P_dot, P_ddot, R_hat)``. ``"imitation"``: ``1 -
    costs[cost_column]``; ``"sparse"``: the outcome's reward; ``"distance"``: the
    decrease of the distance to the nearest goal divided by the step's length ``dt * Psi``, plus the
    outcome's reward; ``"grid"``: the reward of the reached position's cell plus the
    outcome's reward; ``"potential"``: ``(d0' - discount * d1') / unit`` with ``d'`` the
    distance to the nearest goal less the goal radius, plus the outcome's reward. Then
    ``scale * r + shift``. A collision (an obstacle entered) earns the outcome reward of
    ``outside``.
    """
    o = reward.outcome_rewards
    if outcome == COLLISION:
        outcome = OUTSIDE
    if reward.kind == 0:
        r = 1.0 - float(costs[cost_column])
    elif reward.kind == 1:
        r = float(o[outcome])
    elif reward.kind == 2:
        d0 = goal_distance(world, position)
        d1 = goal_distance(world, reached)
        r = (d0 - d1) / step_length if step_length > 0 else 0.0
        r += float(o[outcome])
    elif reward.kind == 4:
        d0 = goal_distance(world, position) - world.goal_radius
        d1 = goal_distance(world, reached) - world.goal_radius
        r = (d0 - reward.discount * d1) / reward.unit + float(o[outcome])
    else:
        cx = min(max(math.floor((reached[0] - reward.grid_origin[0]) / reward.grid_cell), 0),
                 reward.grid_gx - 1)  # fmt: skip
        cy = min(max(math.floor((reached[1] - reward.grid_origin[1]) / reward.grid_cell), 0),
                 reward.grid_gy - 1)  # fmt: skip
        r = float(reward.grid[cx * reward.grid_gy + cy]) + float(o[outcome])
    return reward.scale * r + reward.shift
