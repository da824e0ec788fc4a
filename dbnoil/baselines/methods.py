"""The methods the paper compares OIL with (Section III-C), on equal terms.

Every method is the same learner (:class:`dbnoil.learner.oil.OILLearner`): the same
world, the same 8 actions of magnitude ``Psi``, the same incremental state table
(``rho``), the same epsilon schedule and episode budget. They differ in their
reward (:class:`~dbnoil.learner.oil.RewardSpec`):

=============  ===========================================================  =========
method         reward                                                       update
=============  ===========================================================  =========
OIL            ``1 - cost`` of the imitation policy (eqs. (4)-(7))              eq. (11)
Q-learning     cumulative task reward: +1 at the goal, -1 outside, else 0   Q-learning
IRL            the reward MaxEnt IRL learns from the teacher (grid cells)   Q-learning
               in [-1, 0]; leaving the arena costs ``-1 / (1 - gamma)``
SL             the decrease of the distance to the goal per unit step       Q-learning
=============  ===========================================================  =========

``OIL-Q`` is a documented variant, not one of the paper's methods: OIL's reward
(``1 - cost``, in ``[0, 1]``) with the standard Q-learning update instead of the
renormalised eq. (11). eq. (11) renormalises a column after every update, so the
first action that earns a good-enough reward keeps growing and the column locks
in on it; the standard update compares actions by their own values and has no
such fixed point.

Every method's discount and learning rate (and OIL's cost scale) can be set per
method with ``hyper`` (:func:`make_learner`); the reproduction tunes them on one
grid for every method (:mod:`dbnoil.experiments.tuning`).

IRL's reward is a cost per step (MaxEnt rewards are defined up to a constant;
a positive one would make the agent wander until the time limit). The IRL
model has no way out of the arena, so an episode that leaves it would end its
costs early: leaving is charged ``-1 / (1 - gamma)``, the return of paying the
largest cost forever, which is what the IRL model's walls amount to.

The three baselines are value-based and use the standard Q-learning update with
their own discount (``config.experiment.baseline_gamma``, 0.95): eq. (11)'s
probabilistic form needs rewards in ``[0, 1]`` and its small discount would
cripple a sparse reward, which would weaken them. The imitation costs are still
computed for every method, so their imitation loss can be compared too.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.rewards import RewardSpec

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil._core.seeding import SeedLike
    from dbnoil.baselines.irl import IRLResult
    from dbnoil.expert.dbn import ExpertDBN

__all__ = [
    "HYPERPARAMETERS",
    "METHODS",
    "VARIANTS",
    "make_learner",
    "method_config",
    "oil_q_reward",
    "oil_reward",
    "q_learning_reward",
    "self_learning_reward",
]

#: The methods of the comparison, in report order.
METHODS = ("OIL", "Q-learning", "IRL", "SL")
#: Documented variants beside them (not the paper's methods).
VARIANTS = ("OIL-Q",)
#: The hyperparameters ``hyper`` may set, as ``config.learner`` fields.
HYPERPARAMETERS = ("gamma", "eta", "cost_scale")


def oil_reward() -> RewardSpec:
    """OIL: ``1 - cost`` of ``config.learner.policy`` with the probabilistic eq. (11)."""
    return RewardSpec(kind="imitation", update="probabilistic", name="OIL")


def q_learning_reward(config: Config | None = None) -> RewardSpec:
    """Q-learning on the cumulative task reward (``sparse_success`` / ``sparse_outside``)."""
    ex = (Config() if config is None else config).experiment
    return RewardSpec(
        kind="sparse",
        update="q_learning",
        outcome_rewards=(0.0, ex.sparse_success, 0.0, ex.sparse_outside),
        name="Q-learning",
    )


def self_learning_reward() -> RewardSpec:
    """Self-learning: reward the decrease of the distance to the goal, per unit step, in [-1, 1]."""
    return RewardSpec(kind="distance", update="q_learning", name="SL")


def oil_q_reward() -> RewardSpec:
    """OIL-Q: OIL's reward ``1 - cost`` with the standard Q-learning update (a variant)."""
    return RewardSpec(kind="imitation", update="q_learning", name="OIL-Q")


def method_config(method: str, config: Config, hyper: dict[str, float] | None = None) -> Config:
    """The configuration a method trains with.

    Without ``hyper``, OIL (and OIL-Q) keep ``config.learner``'s discount and rate
    and the baselines take the Q-learning ones (``experiment.baseline_gamma`` and
    ``baseline_eta``). ``hyper`` then sets any of :data:`HYPERPARAMETERS` (the
    tuned values of :mod:`dbnoil.experiments.tuning`).
    """
    if method not in METHODS and method not in VARIANTS:
        raise ConfigError(f"unknown method {method!r}; known: {', '.join(METHODS + VARIANTS)}")
    cfg = config
    if method not in ("OIL", "OIL-Q"):
        ex = config.experiment
        cfg = config.with_updates(learner={"gamma": ex.baseline_gamma, "eta": ex.baseline_eta})
    if hyper:
        bad = sorted(set(hyper) - set(HYPERPARAMETERS))
        if bad:
            raise ConfigError(f"unknown hyperparameter(s) {bad}; known: {list(HYPERPARAMETERS)}")
        cfg = cfg.with_updates(learner=dict(hyper))
    return cfg


def make_learner(
    method: str,
    expert: ExpertDBN,
    config: Config | None = None,
    seed: SeedLike = None,
    *,
    irl: IRLResult | RewardSpec | None = None,
    hyper: dict[str, float] | None = None,
) -> OILLearner:
    """A learner for ``method`` (one of :data:`METHODS` or :data:`VARIANTS`).

    IRL needs its learned reward: the result of :func:`dbnoil.baselines.irl.maxent_irl`, or
    the grid :class:`~dbnoil.learner.oil.RewardSpec` made from it. ``hyper`` sets the
    method's discount, rate or cost scale (:func:`method_config`).
    """
    cfg = method_config(method, Config() if config is None else config, hyper)
    if method == "OIL":
        reward = oil_reward()
    elif method == "OIL-Q":
        reward = oil_q_reward()
    elif method == "Q-learning":
        reward = q_learning_reward(cfg)
    elif method == "SL":
        reward = self_learning_reward()
    else:
        if irl is None:
            raise ConfigError("the IRL baseline needs the result of dbnoil.baselines.irl.maxent_irl")
        if isinstance(irl, RewardSpec):
            reward = irl
        else:
            from dbnoil.baselines.irl import irl_reward_spec

            reward = irl_reward_spec(irl, name="IRL")
        gamma = cfg.learner.gamma
        exit_cost = -1.0 / (1.0 - gamma) if gamma < 1 else -float(cfg.world.max_steps)
        reward = dataclasses.replace(reward, outcome_rewards=(0.0, 0.0, 0.0, exit_cost))
    return OILLearner(expert, cfg, seed, reward=reward)
