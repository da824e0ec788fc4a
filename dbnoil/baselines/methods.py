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
               in [-1, 0], of the tuned variant (``irl_reward``: per cell,
               smoothed, or distance features; :mod:`~dbnoil.baselines.
               irl_rewards`); leaving the arena costs ``-1 / (1 - gamma)``
SL             the decrease of the distance to the goal per unit step       Q-learning
=============  ===========================================================  =========

Two controls, neither using demonstrations, tell what IRL's reward adds to a reward
any task designer could write (:data:`CONTROLS`):

=============  ===========================================================  =========
control        reward                                                       update
=============  ===========================================================  =========
Step-cost      -1 per step, 0 on the step that reaches the goal; leaving    Q-learning
               the arena costs ``-1 / (1 - gamma)`` (IRL's reward with every
               cell alike)
Shaping        the task reward of Q-learning plus the potential-based       Q-learning
               shaping ``gamma * phi(s') - phi(s)`` with ``phi(s) =
               -(d(s) - goal_radius) / (dt * beta)`` (Ng, Harada and Russell
               1999), ``d`` the distance to the nearest goal, ``beta`` the
               teacher's cruise speed
=============  ===========================================================  =========

The shaping's potential is zero on the goal's rim, so that a path's shaped return is
its task return plus ``gamma^T phi(s_T) - phi(s_0)`` with ``phi(s_T)`` about zero at
the goal: the shaping leaves the task's optimal policies (nearly) as they are. On the
step that leaves the arena ``phi`` is taken at the reached position too (not the
absorbing state's zero, which would pay ``-phi(s)`` for leaving).

Behaviour cloning (``BC-kNN``, ``BC-MLP``) is no learner: it copies the demonstrated
actions with a classifier from positions to the learner's 8 directions
(:mod:`dbnoil.baselines.cloning`), with no environment interaction and no reward, and
acts at the same speed ``Psi`` through the same step rule.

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
from collections.abc import Mapping
from typing import TYPE_CHECKING, Literal

from dbnoil._core.seeding import SeedLike
from dbnoil.baselines.hyperparameters import HYPERPARAMETERS, Hyperparameters
from dbnoil.baselines.irl import IRLResult, irl_reward_spec
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.rewards import RewardSpec

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.expert.dbn import ExpertDBN

__all__ = [
    "CLONING_METHODS",
    "CONTROLS",
    "HYPERPARAMETERS",
    "IMITATION_METHODS",
    "METHODS",
    "VARIANTS",
    "Hyperparameters",
    "Method",
    "as_hyperparameters",
    "default_hyperparameters",
    "make_learner",
    "method_config",
    "oil_q_reward",
    "oil_reward",
    "q_learning_reward",
    "self_learning_reward",
    "shaping_reward",
    "step_cost_reward",
]

#: A method of the comparison or a documented variant.
Method = Literal[
    "OIL", "Q-learning", "IRL", "SL", "BC-kNN", "BC-MLP", "OIL-Q", "Step-cost", "Shaping"
]
#: The methods of the comparison, in report order: the paper's four, then behaviour
#: cloning (:mod:`dbnoil.baselines.cloning`), which learns from the demonstrations alone.
METHODS: tuple[Method, ...] = ("OIL", "Q-learning", "IRL", "SL", "BC-kNN", "BC-MLP")
#: Documented variants beside them (not the paper's methods).
VARIANTS: tuple[Method, ...] = ("OIL-Q",)
#: The controls of IRL: rewards with no demonstration behind them, trained and tuned like
#: the methods, reported in the tables (not in the claims against OIL).
CONTROLS: tuple[Method, ...] = ("Step-cost", "Shaping")
#: The methods rewarded by the imitation cost (the only ones whose cost scale is tuned).
IMITATION_METHODS: tuple[Method, ...] = ("OIL", "OIL-Q")
#: Behaviour cloning, by its classifier (no environment interaction, no Q-table).
CLONING_METHODS: dict[str, str] = {"BC-kNN": "knn", "BC-MLP": "mlp"}
#: Behaviour cloning's untuned defaults: ``k``; the network's width and epochs.
DEFAULT_NEIGHBOURS, DEFAULT_WIDTH, DEFAULT_EPOCHS = 5, 32, 200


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


def _exit_cost(config: Config) -> float:
    """``-1 / (1 - gamma)``: the return of paying the largest step cost forever."""
    gamma = config.learner.gamma
    return -1.0 / (1.0 - gamma) if gamma < 1 else -float(config.world.max_steps)


def step_cost_reward(config: Config | None = None) -> RewardSpec:
    """The constant step cost control: -1 per step (the time limit's step too), 0 on the
    step that reaches the goal, ``-1 / (1 - gamma)`` for leaving the arena (``gamma`` of
    ``config.learner``).

    Examples
    --------
    >>> from dbnoil.baselines.methods import step_cost_reward
    >>> from dbnoil.config import Config
    >>> step_cost_reward(Config().with_updates(learner={"gamma": 0.75})).outcome_rewards
    (-1.0, 0.0, -1.0, -4.0)
    """
    cfg = Config() if config is None else config
    return RewardSpec(
        kind="sparse",
        update="q_learning",
        outcome_rewards=(-1.0, 0.0, -1.0, _exit_cost(cfg)),
        name="Step-cost",
    )


def shaping_reward(config: Config | None = None) -> RewardSpec:
    """The distance shaping control: Q-learning's task reward plus ``gamma * phi(s') - phi(s)``.

    ``phi(s) = -(d(s) - goal_radius) / (dt * beta)`` (Ng, Harada and Russell 1999): ``d``
    the distance to the nearest goal, ``beta`` the teacher's cruise speed (so a step
    straight at the goal at that speed earns about ``gamma``), ``gamma`` the learner's
    discount (``config.learner``); the goal bonus and the exit cost are Q-learning's
    (``experiment.sparse_success`` and ``sparse_outside``).

    Examples
    --------
    >>> from dbnoil.baselines.methods import shaping_reward
    >>> from dbnoil.config import Config
    >>> r = shaping_reward(Config().with_updates(learner={"gamma": 0.9}))
    >>> r.kind, r.discount, r.outcome_rewards
    ('potential', 0.9, (0.0, 1.0, 0.0, -1.0))
    """
    cfg = Config() if config is None else config
    ex = cfg.experiment
    return RewardSpec(
        kind="potential",
        update="q_learning",
        outcome_rewards=(0.0, ex.sparse_success, 0.0, ex.sparse_outside),
        discount=cfg.learner.gamma,
        unit=cfg.world.dt * cfg.teacher.beta,
        name="Shaping",
    )


def oil_q_reward() -> RewardSpec:
    """OIL-Q: OIL's reward ``1 - cost`` with the standard Q-learning update (a variant)."""
    return RewardSpec(kind="imitation", update="q_learning", name="OIL-Q")


def as_hyperparameters(hyper: Hyperparameters | Mapping[str, float] | None) -> Hyperparameters:
    """``hyper`` as :class:`Hyperparameters` (a mapping of some of :data:`HYPERPARAMETERS`,
    or ``None`` for none of them)."""
    if hyper is None:
        return Hyperparameters()
    if isinstance(hyper, Hyperparameters):
        return hyper
    return Hyperparameters.from_mapping(hyper)


def default_hyperparameters(method: Method, config: Config) -> Hyperparameters:
    """What ``method`` trains with before any tuning: OIL and OIL-Q keep ``config.learner``'s
    discount and rate, the baselines take ``experiment.baseline_gamma`` and
    ``baseline_eta``; every method keeps ``learner.cost_scale`` (behaviour cloning's
    imitation costs, measured only, use it too); behaviour cloning adds its
    classifier's defaults."""
    _check_method(method)
    lc, ex = config.learner, config.experiment
    if method in IMITATION_METHODS:
        return Hyperparameters(lc.gamma, lc.eta, lc.cost_scale)
    h = Hyperparameters(ex.baseline_gamma, ex.baseline_eta, lc.cost_scale)
    if method == "BC-kNN":
        return h.replace(neighbours=DEFAULT_NEIGHBOURS)
    if method == "BC-MLP":
        return h.replace(width=DEFAULT_WIDTH, epochs=DEFAULT_EPOCHS)
    return h


def _check_method(method: str) -> None:
    known = METHODS + CONTROLS + VARIANTS
    if not isinstance(method, str) or method not in known:
        raise ConfigError(f"unknown method {method!r}; known: {', '.join(known)}")


def method_config(
    method: Method,
    config: Config,
    hyper: Hyperparameters | Mapping[str, float] | None = None,
) -> Config:
    """The configuration a method trains with.

    Without ``hyper``, OIL (and OIL-Q) keep ``config.learner``'s discount and rate
    and the baselines take the Q-learning ones (``experiment.baseline_gamma`` and
    ``baseline_eta``). ``hyper`` then sets any of :data:`HYPERPARAMETERS` (the
    tuned values of :mod:`dbnoil.experiments.tuning`).
    """
    _check_method(method)
    h = as_hyperparameters(hyper)
    cfg = config
    if method not in IMITATION_METHODS:
        ex = config.experiment
        cfg = config.with_updates(learner={"gamma": ex.baseline_gamma, "eta": ex.baseline_eta})
    updates = h.updates()
    if updates:
        cfg = cfg.with_updates(learner=updates)
    return cfg


def make_learner(
    method: Method,
    expert: ExpertDBN,
    config: Config | None = None,
    seed: SeedLike = None,
    *,
    irl: IRLResult | RewardSpec | None = None,
    hyper: Hyperparameters | Mapping[str, float] | None = None,
) -> OILLearner:
    """A learner for ``method`` (one of :data:`METHODS` or :data:`VARIANTS`).

    Parameters
    ----------
    method:
        ``"OIL"``, ``"Q-learning"``, ``"IRL"``, ``"SL"``, a control (``"Step-cost"``,
        ``"Shaping"``) or the variant ``"OIL-Q"``.
    expert:
        The expert DBN (every method computes the imitation costs and moves at its
        clusters' speed ``Psi``).
    config:
        The world and learner settings (``Config()`` by default).
    seed:
        The learner's seed.
    irl:
        IRL's learned reward: the result of :func:`dbnoil.baselines.irl.maxent_irl`, or
        the grid :class:`~dbnoil.learner.rewards.RewardSpec` made from it (IRL only).
    hyper:
        The method's discount, rate or cost scale (:class:`Hyperparameters`, or a
        mapping of some of :data:`HYPERPARAMETERS`; :func:`method_config`).

    Returns
    -------
    OILLearner
        The learner, untrained, with the method's reward.

    Raises
    ------
    ConfigError
        An unknown method or hyperparameter, or IRL without its reward.

    Examples
    --------
    >>> import dbnoil
    >>> from dbnoil.baselines.methods import Hyperparameters, make_learner
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    >>> sl = make_learner("SL", expert, seed=0, hyper=Hyperparameters(gamma=0.6, eta=0.3))
    >>> sl.reward.name, sl.config.learner.gamma
    ('SL', 0.6)
    >>> sl.learn(5).episode
    5
    """
    if method in CLONING_METHODS:
        raise ConfigError(
            f"{method} is behaviour cloning, not a learner: use "
            "dbnoil.baselines.cloning.fit_cloned_policy"
        )
    cfg = method_config(method, Config() if config is None else config, hyper)
    if method == "OIL":
        reward = oil_reward()
    elif method == "OIL-Q":
        reward = oil_q_reward()
    elif method == "Q-learning":
        reward = q_learning_reward(cfg)
    elif method == "SL":
        reward = self_learning_reward()
    elif method == "Step-cost":
        reward = step_cost_reward(cfg)
    elif method == "Shaping":
        reward = shaping_reward(cfg)
    else:
        if irl is None:
            raise ConfigError(
                "the IRL baseline needs the result of dbnoil.baselines.irl.maxent_irl"
            )
        if isinstance(irl, RewardSpec):
            reward = irl
        elif isinstance(irl, IRLResult):
            reward = irl_reward_spec(irl, name="IRL")
        else:
            raise ConfigError(f"irl must be an IRLResult or a RewardSpec, got {type(irl).__name__}")
        reward = dataclasses.replace(reward, outcome_rewards=(0.0, 0.0, 0.0, _exit_cost(cfg)))
    return OILLearner(expert, cfg, seed, reward=reward)
