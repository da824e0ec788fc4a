"""The knobs every method of the comparison is tuned on, declared once.

:class:`Hyperparameters` is what :func:`dbnoil.baselines.methods.make_learner` takes as
``hyper``, what a reproduction's run and tuning specs carry
(:mod:`dbnoil.experiments.results`) and what its tuning chooses
(:mod:`dbnoil.experiments.tuning`). Its field names are the names of the
:class:`~dbnoil.config.LearnerConfig` fields they set; :data:`HYPERPARAMETERS` lists
them, read from the dataclass itself, so no other module repeats them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from dbnoil.baselines.irl_rewards import check_irl_reward
from dbnoil.errors import ConfigError

__all__ = [
    "CLONING_HYPERPARAMETERS",
    "HYPERPARAMETERS",
    "IRL_HYPERPARAMETERS",
    "LEARNER_HYPERPARAMETERS",
    "Hyperparameters",
]

_INTEGERS = ("neighbours", "width", "epochs")


@dataclass(frozen=True)
class Hyperparameters:
    """A method's discount, learning rate and (for the imitation reward) cost scale.

    Each field sets the :class:`~dbnoil.config.LearnerConfig` field of the same name;
    ``None`` keeps the value the method would use without tuning
    (:func:`dbnoil.baselines.methods.method_config`).

    Parameters
    ----------
    gamma:
        The discount of eq. (11) or of the Q-learning update, in ``[0, 1]``.
    eta:
        The learning rate, in ``[0, 1]``.
    cost_scale:
        The scale of the imitation costs (``learner.cost_scale``, positive): OIL's
        and OIL-Q's only method-specific knob.
    neighbours:
        Behaviour cloning by k-nearest neighbours: ``k`` (:mod:`dbnoil.baselines.cloning`).
    width, epochs:
        Behaviour cloning by a network: its hidden width and training epochs.
    irl_reward:
        The IRL baseline's reward variant, one of
        :data:`dbnoil.baselines.irl_rewards.IRL_REWARDS` (``None``: ``"cells"``, the
        reward of the world's ``irl_reward.npz``).

    The first three are :class:`~dbnoil.config.LearnerConfig` fields
    (:data:`LEARNER_HYPERPARAMETERS`, :meth:`updates`); the next three are the
    cloning policy's (:data:`CLONING_HYPERPARAMETERS`); the last is IRL's
    (:data:`IRL_HYPERPARAMETERS`).

    Raises
    ------
    ConfigError
        A value that is not a finite number in its range.

    Examples
    --------
    >>> from dbnoil.baselines.hyperparameters import Hyperparameters
    >>> h = Hyperparameters(gamma=0.3, eta=0.1)
    >>> h.updates()
    {'gamma': 0.3, 'eta': 0.1}
    >>> Hyperparameters.from_mapping({"gamma": 0.95, "cost_scale": 2}).updates()
    {'gamma': 0.95, 'cost_scale': 2.0}
    >>> Hyperparameters(neighbours=5).cloning()
    {'neighbours': 5}
    >>> Hyperparameters(gamma=0.95, irl_reward="goal").irl_reward
    'goal'
    """

    gamma: float | None = None
    eta: float | None = None
    cost_scale: float | None = None
    neighbours: int | None = None
    width: int | None = None
    epochs: int | None = None
    irl_reward: str | None = None

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if f.name == "irl_reward":
                check_irl_reward(v)
                continue
            if f.name in _INTEGERS:
                if isinstance(v, float) and v.is_integer():
                    v = int(v)
                if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100_000:
                    raise ConfigError(
                        f"hyperparameter {f.name} must be an integer in [1, 100000], got {v!r}"
                    )
                object.__setattr__(self, f.name, v)
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"hyperparameter {f.name} must be a finite number, got {v!r}")
            v = float(v)
            if f.name == "cost_scale":
                if v <= 0:
                    raise ConfigError(f"hyperparameter cost_scale must be positive, got {v:g}")
            elif not 0.0 <= v <= 1.0:
                raise ConfigError(f"hyperparameter {f.name} must lie in [0, 1], got {v:g}")
            object.__setattr__(self, f.name, v)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> Hyperparameters:
        """Hyperparameters from a mapping of some of :data:`HYPERPARAMETERS` (unknown keys refused)."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"hyperparameters must be a mapping, got {type(data).__name__}")
        bad = sorted(set(data) - set(HYPERPARAMETERS))
        if bad:
            raise ConfigError(f"unknown hyperparameter(s) {bad}; known: {list(HYPERPARAMETERS)}")
        return cls(**dict(data))

    def updates(self) -> dict[str, float]:
        """The :class:`~dbnoil.config.LearnerConfig` updates these values make (``None`` and
        the cloning hyperparameters left out)."""
        return {
            k: v  # type: ignore[misc]
            for k, v in self.to_dict().items()
            if v is not None and k in LEARNER_HYPERPARAMETERS
        }

    def cloning(self) -> dict[str, int]:
        """The cloning policy's hyperparameters that are set."""
        return {
            k: int(v)  # type: ignore[arg-type]
            for k, v in self.to_dict().items()
            if v is not None and k in CLONING_HYPERPARAMETERS
        }

    def to_dict(self) -> dict[str, float | str | None]:
        """Every field by name, ``None`` included."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self, **changes: float | str | None) -> Hyperparameters:
        """A copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)


#: The hyperparameters a method may be tuned on.
HYPERPARAMETERS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Hyperparameters))
#: Those that are ``config.learner`` fields.
LEARNER_HYPERPARAMETERS: tuple[str, ...] = HYPERPARAMETERS[:3]
#: Those of the cloning policies (:mod:`dbnoil.baselines.cloning`).
CLONING_HYPERPARAMETERS: tuple[str, ...] = HYPERPARAMETERS[3:6]
#: IRL's reward variant (:mod:`dbnoil.baselines.irl_rewards`).
IRL_HYPERPARAMETERS: tuple[str, ...] = HYPERPARAMETERS[6:]
