"""The online phase (Section II-B): the OIL learner.

The learner ``L`` moves in the goal-tracking world by 8 cardinal and ordinal unit
directions times ``Psi``, the speed of the expert's activated cluster (II-B.2); it
picks them epsilon-greedily from a probabilistic Q-table (eqs. (8), (9),
:mod:`dbnoil.learner.qtable`) that grows as it explores (threshold ``rho``), and is rewarded
by ``1 - R_hat``, the imitation cost that the expert DBN's queries assign to its
motion (eqs. (4)-(7), :mod:`dbnoil.learner.imitation_cost`), with the probabilistic update of
eq. (11) (:func:`dbnoil.learner.qtable.probabilistic_update`). One episode is
:func:`dbnoil.learner.episode.run_episode`. After training its recorded state-action pairs
are clustered with GNG into ``Q*`` (eq. (10), :mod:`dbnoil.learner.qstar`), and its own
transition matrix is counted (Fig. 7).

The same machinery trains the baselines of the experiments (Q-learning with a
sparse reward, IRL, self-learning): only the :class:`~dbnoil.learner.rewards.RewardSpec`
differs. The learner's file format is described in :mod:`dbnoil.learner.file_format`.

Usage, in the manner of Stable-Baselines3::

    learner = OILLearner(expert, config, seed=0)
    learner.learn(4000, progress_bar=True, checkpoint_every=500, checkpoint_path="run.npz")
    learner.build_qstar(seed=0)
    result = learner.evaluate(300, seed=1, table="qstar")
    learner.save("learner.npz")
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dbnoil._core.persistence import format_error
from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil._kernels.params import EpisodeBuffers, LearningParams, WorldParams
from dbnoil.config import Config
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.vocabulary import DataScale, scaled_config
from dbnoil.learner.callbacks import Callback, StopOnSuccessRate, as_callbacks
from dbnoil.learner.episode import (
    batch_records,
    draw,
    fill_batch,
    fill_batch_on_shell,
    new_batch,
    new_buffers,
    run_episode,
    run_episodes,
)
from dbnoil.learner.file_format import load_learner, save_learner
from dbnoil.learner.imitation_cost import CostModel
from dbnoil.learner.memory import check_learner_memory
from dbnoil.learner.qstar import QStar, build_qstar
from dbnoil.learner.qtable import QTable
from dbnoil.learner.rewards import POLICY_COST_COLUMN, UPDATE_CODE, RewardSpec
from dbnoil.learner.state import LearnerState, Pairs, empty_pairs, initial_q_value
from dbnoil.learner.training_log import TrainingLog
from dbnoil.world.actions import (
    ACTION_NAMES,
    DIRECTIONS,
    OUTCOME_NAMES,
    actuator_directions,
    goal_distance,
    unit_directions,
)
from dbnoil.world.arena import StartSampler, check_expert_world, sample_starts, world_params

__all__ = [
    "ACTION_NAMES",
    "DIRECTIONS",
    "OUTCOME_NAMES",
    "Callback",
    "EvaluationResult",
    "LearnerPolicy",
    "OILLearner",
    "QStar",
    "RewardSpec",
    "StopOnSuccessRate",
    "TrainingLog",
    "default_config",
    "train_learner",
]


@dataclass(frozen=True, repr=False)
class EvaluationResult:
    """Greedy test runs (epsilon = 0) from new starts.

    Attributes
    ----------
    starts:
        ``(n, 2)`` start positions.
    trajectories:
        ``n`` arrays ``(T_i + 1, 2)`` of positions, start included.
    actions:
        ``n`` arrays ``(T_i,)`` of action indices.
    outcomes:
        ``(n,)`` ``"success"``, ``"lost"`` or ``"outside"``.
    n_actions:
        ``(n,)`` number of actions taken.
    costs:
        ``(n, 3)`` episode means of ``p_dot``, ``p_ddot``, ``r_hat``.
    table:
        ``"q"`` (eq. (9)) or ``"qstar"`` (eq. (10)): the table that chose the actions.
    best_costs:
        With ``diagnostics``: ``n`` arrays ``(T_i,)``, per step the smallest cost of the
        policy that any of the 8 actions would have had (None otherwise).
    picked_best:
        With ``diagnostics``: ``(n,)`` per run, the fraction of steps whose action had
        that smallest cost (None otherwise).
    """

    starts: np.ndarray
    trajectories: list[np.ndarray]
    actions: list[np.ndarray]
    outcomes: np.ndarray
    n_actions: np.ndarray
    costs: np.ndarray
    table: str
    best_costs: list[np.ndarray] | None = None
    picked_best: np.ndarray | None = None

    def rate(self, outcome: str) -> float:
        """Fraction of runs that ended with ``outcome``."""
        return float(np.mean(self.outcomes == outcome))

    @property
    def success_rate(self) -> float:
        return self.rate("success")

    def __repr__(self) -> str:
        rates = ", ".join(f"{o}={self.rate(o):.3f}" for o in OUTCOME_NAMES[1:])
        return (
            f"EvaluationResult(table={self.table!r}, n={self.outcomes.shape[0]}, {rates}, "
            f"mean_actions={float(np.mean(self.n_actions)) if self.n_actions.size else 0:.1f})"
        )


@dataclass(frozen=True)
class LearnerPolicy:
    """A learner's greedy policy (eq. (8)) with Stable-Baselines3's ``predict`` signature.

    Made by :meth:`OILLearner.as_policy`; ``predict(obs, state, episode_start,
    deterministic)`` is :meth:`OILLearner.predict` with this object's ``actions`` and
    ``table``, so that ``stable_baselines3.common.evaluation.evaluate_policy(policy, env)``
    runs the learner on :class:`~dbnoil.world.environment.GoalTrackingEnv` (``actions =
    "velocity"``) or :class:`~dbnoil.learner.environment.LearnerActionsEnv`
    (``"discrete"``).

    Attributes
    ----------
    learner : OILLearner
        The learner (its tables at the time of each call).
    actions : str
        ``"discrete"`` or ``"velocity"``.
    table : str
        ``"q"`` or ``"qstar"``.
    deterministic : bool
        Used when a caller passes ``deterministic=None``.
    """

    learner: OILLearner
    actions: Literal["discrete", "velocity"]
    table: Literal["q", "qstar"]
    deterministic: bool = True

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool | None = None,
    ) -> tuple[np.ndarray, None]:
        """The greedy action for ``observation`` (see :meth:`OILLearner.predict`)."""
        det = self.deterministic if deterministic is None else bool(deterministic)
        return self.learner.predict(
            observation, state, episode_start, det, table=self.table, actions=self.actions
        )


class OILLearner:
    """The online imitation learner (OIL) of Section II-B.

    Parameters
    ----------
    expert:
        The expert DBN whose queries define the imitation costs and ``Psi``.
    config:
        ``config.world`` (arena, goal, ``dt``, time limit) and ``config.learner``
        (policy, ``rho``, ``eta``, ``gamma``, epsilon schedule, cost function).
        ``config.world.dt`` must be the expert's ``dt`` and its arena must hold the
        expert's clusters. ``None``: :func:`default_config`, the world the expert's
        demonstrations imply with the defaults read in the data's units.
    seed:
        Seed of all randomness (starts, exploration, tie breaking).
    reward:
        What rewards the learner; the OIL reward by default. The baselines of the
        experiments change only this.
    method:
        ``"fast"`` (the compiled episode loop) or ``"reference"`` (its numpy
        reference, :func:`dbnoil.learner.episode.reference_episode`: the same bits, slower).

    Raises
    ------
    ConfigError
        If ``expert`` is not an :class:`~dbnoil.expert.dbn.ExpertDBN`, the world does
        not fit it (:func:`dbnoil.world.arena.check_expert_world`: dimension, ``dt``,
        extent), or ``reward`` or ``method`` is invalid.

    Examples
    --------
    >>> import dbnoil
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
    >>> learner = OILLearner(expert, seed=0).learn(30)
    >>> learner
    OILLearner(policy='global', reward='OIL', episodes=30, states=122)
    >>> result = learner.evaluate(5, seed=1)             # greedy, on the Q-table
    >>> result.outcomes.shape, 0.0 <= result.success_rate <= 1.0
    ((5,), True)
    >>> OILLearner(expert, seed=0).learn(30).equals(learner)   # same seed, same bits
    True
    """

    def __init__(
        self,
        expert: ExpertDBN,
        config: Config | None = None,
        seed: SeedLike = None,
        *,
        reward: RewardSpec | None = None,
        method: Literal["fast", "reference"] = "fast",
    ) -> None:
        if not isinstance(expert, ExpertDBN):
            raise ConfigError(f"expert must be an ExpertDBN, got {type(expert).__name__}")
        self.expert = expert
        self.config = default_config(expert) if config is None else config
        if not isinstance(self.config, Config):
            raise ConfigError(f"config must be a dbnoil.Config, got {type(self.config).__name__}")
        check_expert_world(
            self.config.world,
            dim=expert.dim,
            dt=expert.dt,
            positions=expert.means[:, : expert.dim],
        )
        if method not in ("fast", "reference"):
            raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")
        self.method = method
        self.reward = RewardSpec() if reward is None else reward
        if not isinstance(self.reward, RewardSpec):
            raise ConfigError(f"reward must be a RewardSpec, got {type(self.reward).__name__}")
        if self.reward.kind == "grid" and expert.dim != 2:
            raise ConfigError("a 'grid' reward (IRL) is defined in the plane only (world.dim = 2)")
        #: ``(A, d)`` the unit directions of the actions: the paper's 8 in the plane,
        #: ``3^d - 1`` in ``d`` dimensions (:func:`dbnoil.world.actions.unit_directions`).
        self.directions = unit_directions(expert.dim)
        lc = self.config.learner
        self.costs = CostModel.from_expert(
            expert,
            activation=lc.activation,
            kind=lc.abnormality,
            scale=lc.cost_scale,
            reading=lc.state_cost,
        )
        self.seed = (
            int(seed)
            if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
            else None
        )
        self.rng = as_generator(seed)
        n_actions = self.directions.shape[0]
        init = initial_q_value(self.reward, n_actions)
        self.table = QTable(
            rho=lc.rho,
            half_size=self.config.world.half_sizes,
            init_value=init,
            dim=expert.dim,
            n_actions=n_actions,
            center=self.config.world.arena_center,
        )
        self.log = TrainingLog()
        self.episode = 0
        self._pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        #: Q* (eq. (10)) once :meth:`build_qstar` made it; training more discards it (stale).
        self.qstar: QStar | None = None
        # the reward's, the costs' and the world's kernel bundles, made once (immutable)
        self._bundles: tuple[RewardSpec, Any, Any] | None = None
        self._world_bundle: tuple[Any, WorldParams] | None = None

    # ------------------------------------------------------------ properties
    @property
    def n_states(self) -> int:
        """Number of columns of the Q-table."""
        return self.table.n_states

    @property
    def q_table(self) -> np.ndarray:
        """``(n_states, A)``: ``q_table[m, n] = P(a_n | s+_m)`` (eq. (9), transposed)."""
        return self.table.q

    @property
    def state_positions(self) -> np.ndarray:
        """``(n_states, d)`` the recorded states ``s+``."""
        return self.table.state_positions

    @property
    def n_actions(self) -> int:
        """``A``: 8 in the plane, ``3^d - 1`` in ``d`` dimensions."""
        return int(self.directions.shape[0])

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All recorded state-action pairs: positions ``(N, d)``, actions ``(N,)``, episodes ``(N,)``."""
        pos, act, ep, _ = self._all_pairs()
        return pos, act, ep

    def pair_clusters(self) -> np.ndarray:
        """``(N,)`` the expert's cluster the episode loop activated for each recorded pair."""
        return self._all_pairs()[3]

    def _all_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self._pairs:
            return empty_pairs(self.expert.dim).as_tuple()
        if len(self._pairs) > 1:
            self._pairs = [tuple(np.concatenate(c) for c in zip(*self._pairs, strict=True))]
        return self._pairs[0]

    # ------------------------------------------------------------ one episode
    def _world_params(self) -> WorldParams:
        """The world as the episode loop takes it: the learner's actuators (its directions,
        turned by ``learner.action_rotation``) and the world's current (``learner.current``)."""
        w, lc = self.config.world, self.config.learner
        key = (w, lc.current, lc.action_rotation)
        if self._world_bundle is None or self._world_bundle[0] != key:
            dirs = self.directions
            if lc.action_rotation != 0.0:
                dirs = actuator_directions(w.dim, lc.action_rotation)
            self._world_bundle = (key, world_params(w, dirs, lc.current))
        return self._world_bundle[1]

    def _learning_params(
        self, epsilon: float, learn: bool, diagnostics: bool = False
    ) -> LearningParams:
        lc = self.config.learner
        return LearningParams(
            epsilon=float(epsilon),
            eta=float(lc.eta),
            gamma=float(lc.gamma),
            cost_column=POLICY_COST_COLUMN[lc.policy],
            update=UPDATE_CODE[self.reward.update],
            learn=bool(learn),
            diagnostics=bool(diagnostics),
        )

    def _run(
        self,
        start: np.ndarray,
        table: QTable,
        epsilon: float,
        learn: bool,
        rng: np.random.Generator,
        diagnostics: bool = False,
    ) -> tuple[int, int, EpisodeBuffers]:
        """One episode from ``start``: ``(outcome code, number of actions, buffers)``."""
        T = self.config.world.max_steps
        draws = draw(rng, T, self.n_actions)
        if learn:
            table.ensure_capacity(T + 2)
        out = new_buffers(start, T)
        if self._bundles is None or self._bundles[0] is not self.reward:
            self._bundles = (self.reward, self.reward.params(), self.costs.tables())
        outcome, n = run_episode(
            self._world_params(),
            self._bundles[2],
            table.arrays_view(),
            self._learning_params(epsilon, learn, diagnostics),
            self._bundles[1],
            draws,
            out,
            method=self.method,
        )
        return outcome, n, out

    # ------------------------------------------------------------ training
    def learn(
        self,
        episodes: int,
        *,
        callback: Any = None,
        progress_bar: bool = False,
        checkpoint_every: int | None = None,
        checkpoint_path: str | os.PathLike[str] | None = None,
    ) -> OILLearner:
        """Train for ``episodes`` more episodes.

        Parameters
        ----------
        episodes:
            Number of episodes to run now (training continues where it stopped).
            A Q* built before is discarded once an episode has run (it would be
            stale); build it again with :meth:`build_qstar`.
        callback:
            A :class:`~dbnoil.learner.callbacks.Callback`, a callable ``(learner, row) -> bool
            | None``, or a list of them; returning False stops training after that
            episode.
        progress_bar:
            Show a tqdm bar with the recent success rate.
        checkpoint_every, checkpoint_path:
            Save the whole learner (Q-table, log, random state) to
            ``checkpoint_path`` every ``checkpoint_every`` episodes and once more when
            training ends (also after an early stop), atomically; :meth:`load` and
            :meth:`learn` resume it exactly.
        """
        if (
            not isinstance(episodes, (int, np.integer))
            or isinstance(episodes, bool)
            or episodes < 0
        ):
            raise ConfigError(f"episodes must be a non-negative integer, got {episodes!r}")
        if (checkpoint_every is None) != (checkpoint_path is None):
            raise ConfigError("checkpoint_every and checkpoint_path go together")
        if checkpoint_every is not None and (
            not isinstance(checkpoint_every, (int, np.integer)) or checkpoint_every < 1
        ):
            raise ConfigError("checkpoint_every must be a positive integer")
        # refuse a run the machine cannot hold, before anything is allocated
        check_learner_memory(self.config, self.episode + int(episodes), expert=self.expert)
        callbacks = as_callbacks(callback)
        for cb in callbacks:
            cb.on_training_start(self)
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm

            bar = tqdm(total=int(episodes), desc=f"{self.reward.name} training", unit="ep")
        w = self.config.world
        lc = self.config.learner
        world = self._world_params()
        sample_start = StartSampler(w)
        saved_at = self.episode
        finished = False
        try:
            if not callbacks and checkpoint_every is None and bar is None:
                # nothing looks at an episode before the next starts: a batch per kernel call
                self._learn_batched(int(episodes), sample_start, world)
                episodes = 0
            for _ in range(int(episodes)):
                t0 = time.perf_counter()
                start = sample_start(1, self.rng)[0]
                eps = lc.epsilon(self.episode)
                outcome, n, out = self._run(start, self.table, eps, True, self.rng)
                self._pairs.append(
                    (
                        out.positions[:n].copy(),
                        out.actions[:n].astype(np.int8),
                        np.full(n, self.episode, dtype=np.int64),
                        out.clusters[:n].copy(),
                    )
                )
                means = out.costs[:n].mean(axis=0) if n else np.full(3, np.nan)
                row = {
                    "episode": self.episode,
                    "outcome": OUTCOME_NAMES[outcome],
                    "n_actions": n,
                    "p_dot": float(means[0]),
                    "p_ddot": float(means[1]),
                    "r_hat": float(means[2]),
                    "return": float(np.sum(out.rewards[:n])),
                    "epsilon": eps,
                    "n_states": self.table.n_states,
                    "final_distance": goal_distance(world, out.positions[n]),
                    "wall_time": time.perf_counter() - t0,
                }
                self.log.append(row)
                self.episode += 1
                self.qstar = None
                if checkpoint_every is not None and self.episode % checkpoint_every == 0:
                    self.save(checkpoint_path)  # type: ignore[arg-type]
                    saved_at = self.episode
                if bar is not None:
                    bar.update()
                    if self.episode % 50 == 0:
                        bar.set_postfix(
                            success=f"{self.log.success_rate(100):.2f}", states=self.n_states
                        )
                if not all([cb.on_episode_end(self, row) for cb in callbacks]):
                    break
            finished = True
        finally:
            if bar is not None:
                bar.close()
            if finished and checkpoint_path is not None and saved_at != self.episode:
                self.save(checkpoint_path)  # the final checkpoint
            for cb in callbacks:
                cb.on_training_end(self)
        return self

    def _run_batch(self, batch: Any, table: QTable, learning: LearningParams, world: Any) -> None:
        """One compiled call for a filled batch of episodes (:func:`run_episodes`)."""
        if self._bundles is None or self._bundles[0] is not self.reward:
            self._bundles = (self.reward, self.reward.params(), self.costs.tables())
        b = self._bundles
        run_episodes(world, b[2], table.arrays_view(), learning, b[1], batch, method=self.method)

    #: Episodes per compiled call of the batched training and test paths.
    TRAINING_BATCH = 64

    def _learn_batched(self, episodes: int, sample_start: StartSampler, world: WorldParams) -> None:
        """:meth:`learn`'s loop, :data:`TRAINING_BATCH` episodes per compiled call: the same
        draws in the same order (each episode's start, then its draws), the same table, log
        and pairs, bit for bit; each episode's ``wall_time`` is its batch's share."""
        T, d = self.config.world.max_steps, self.config.world.dim
        learning = self._learning_params(0.0, True)
        shell = sample_start.plane_shell()
        done = 0
        while done < episodes:
            t0 = time.perf_counter()
            b = min(self.TRAINING_BATCH, episodes - done)
            batch = new_batch(b, T, d)
            epsilon = lambda i: self.config.learner.epsilon(self.episode + i)  # noqa: E731
            if shell is None or self.method != "fast":
                fill_batch(
                    batch, self.rng, self.n_actions, lambda _i: sample_start(1, self.rng)[0],
                    epsilon,
                )  # fmt: skip
            else:
                failed = fill_batch_on_shell(batch, self.rng, self.n_actions, shell, epsilon)
                if failed >= 0:
                    raise sample_start.placement_error(1, 0.0, 0, sample_start.max_tries(1))
            self.table.ensure_capacity(b * (T + 2))
            self._run_batch(batch, self.table, learning, world)
            share = (time.perf_counter() - t0) / b
            pairs, columns = batch_records(batch, self.episode, share, method=self.method)
            self._pairs.append(pairs)
            self.log.extend(columns)
            self.episode += b
            self.qstar = None
            done += b

    # ------------------------------------------------------------ Q*
    def build_qstar(
        self, seed: SeedLike = 0, *, last_episodes: int | str | None = "config"
    ) -> QStar:
        """Cluster the recorded state-action pairs with GNG into Q* (eq. (10)) and count the TM.

        Pairs are ``[position, velocity of the action]``, the velocity weighted
        like the expert's vocabulary (``config.vocabulary.velocity_weight``); the
        velocity is ``Psi`` of the cluster the episode loop activated for the pair
        times the action's direction (:func:`dbnoil.learner.qstar.build_qstar`).
        ``last_episodes`` restricts them to the most recent episodes
        (``config.learner.qstar_episodes`` by default; ``None`` takes all, as the
        paper words it). The result is kept as :attr:`qstar` and saved with the learner.
        """
        pos, act, ep, clusters = self._all_pairs()
        if last_episodes == "config":
            last_episodes = self.config.learner.qstar_episodes
        first = 0
        if last_episodes is not None:
            first = max(self.episode - int(last_episodes), 0)
            keep = ep >= first
            pos, act, ep, clusters = pos[keep], act[keep], ep[keep], clusters[keep]
        self.qstar = build_qstar(
            pos,
            act,
            ep,
            clusters,
            self.costs.speeds,
            self.table,
            self.config,
            directions=self.directions,
            probabilistic=self.reward.update == "probabilistic",
            first_episode=first,
            seed=seed,
        )
        return self.qstar

    # ------------------------------------------------------------ testing
    def evaluate(
        self,
        n_starts: int = 300,
        *,
        seed: SeedLike = None,
        starts: np.ndarray | None = None,
        table: Literal["q", "qstar"] = "q",
        min_separation: float = 0.0,
        diagnostics: bool = False,
        epsilon: float = 0.0,
    ) -> EvaluationResult:
        """Greedy runs (epsilon = 0, no learning) from ``n_starts`` new start positions.

        ``table="q"`` acts on the Q-table (eq. (9)); ``"qstar"`` on Q* (eq. (10)), as
        the paper's testing stage does: build it first with :meth:`build_qstar`
        (its seed is yours to choose). ``starts``, when given, is an ``(n, 2)`` array
        of finite positions. Ties between equal values are broken with the
        generator seeded by ``seed``. ``diagnostics=True`` also evaluates, at every
        step, the policy's cost of each of the 8 actions (:attr:`EvaluationResult.best_costs`,
        :attr:`EvaluationResult.picked_best`): how much of the cost the action set
        leaves and how often greedy picks the cheapest action. ``epsilon`` > 0 acts
        epsilon-greedily instead (no learning); ``epsilon=1`` is the random policy of the
        learner's own actions (a uniform direction at the activated cluster's speed
        ``Psi``), the chance level a learner should beat.
        """
        if (
            isinstance(epsilon, bool)
            or not isinstance(epsilon, (int, float, np.floating))
            or not 0.0 <= float(epsilon) <= 1.0
        ):
            raise ConfigError(f"epsilon must be a number in [0, 1], got {epsilon!r}")
        rng = as_generator(seed)
        if starts is None:
            starts = sample_starts(int(n_starts), rng, self.config.world, min_separation)
        else:
            starts = _checked_starts(starts, self.expert.dim)
        tab = self._acting_table(table)
        trajs, acts, outs, nacts, costs = [], [], [], [], []
        best: list[np.ndarray] = []
        picked: list[float] = []
        learning = self._learning_params(float(epsilon), False, diagnostics)
        # the starts in batches, one compiled call each (the same bits as one call per start)
        for lo in range(0, len(starts), self.TRAINING_BATCH):
            chunk = starts[lo : lo + self.TRAINING_BATCH]
            batch = new_batch(len(chunk), self.config.world.max_steps, chunk.shape[1])
            fill_batch(batch, rng, self.n_actions, chunk.__getitem__, lambda _i: float(epsilon))
            self._run_batch(batch, tab, learning, self._world_params())
            out = batch.out
            for i in range(len(chunk)):
                n = int(batch.counts[i])
                if diagnostics:
                    best.append(out.best_costs[i, :n].copy())
                    picked.append(float(np.mean(out.chose_best[i, :n])) if n else float("nan"))
                trajs.append(out.positions[i, : n + 1].copy())
                acts.append(out.actions[i, :n].copy())
                outs.append(OUTCOME_NAMES[int(batch.outcomes[i])])
                nacts.append(n)
                costs.append(out.costs[i, :n].mean(axis=0) if n else np.full(3, np.nan))
        return EvaluationResult(
            starts=starts,
            trajectories=trajs,
            actions=acts,
            outcomes=np.array(outs, dtype=object),
            n_actions=np.array(nacts, dtype=np.int64),
            costs=np.array(costs).reshape(-1, 3),
            table=table,
            best_costs=best if diagnostics else None,
            picked_best=np.array(picked) if diagnostics else None,
        )

    # ------------------------------------------------------------ acting in an env
    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
        *,
        table: Literal["q", "qstar"] = "q",
        actions: Literal["discrete", "velocity"] = "discrete",
    ) -> tuple[np.ndarray, None]:
        """The greedy action (eq. (8)) for generalized-state observations, Stable-Baselines3's way.

        Parameters
        ----------
        observation:
            ``(2 d,)`` or ``(n, 2 d)`` generalized states ``[x, v]``, as
            :class:`~dbnoil.world.environment.GoalTrackingEnv` and
            :class:`~dbnoil.learner.environment.LearnerActionsEnv` observe them.
        state, episode_start:
            Ignored (the policy has no memory); accepted so that SB3's
            ``evaluate_policy`` can call this.
        deterministic:
            Break ties between equal values at the lowest action (True) or uniformly
            at random with the learner's generator (False, as :meth:`evaluate` does).
        table:
            ``"q"`` (eq. (9)) or ``"qstar"`` (eq. (10); :meth:`build_qstar` first).
        actions:
            ``"discrete"``: action indices for :class:`~dbnoil.learner.environment.LearnerActionsEnv`;
            ``"velocity"``: float32 commands for :class:`~dbnoil.world.environment.GoalTrackingEnv`,
            ``Psi * direction / max_speed`` (``Psi`` of the activated cluster, eq. (5)).

        Returns
        -------
        (actions, None)
            ``int`` / ``(n,)`` indices, or ``(d,)`` / ``(n, d)`` float32 commands.
        """
        from dbnoil._kernels import episode as K

        d = self.expert.dim
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        if obs.ndim != 2 or obs.shape[1] != 2 * d or not np.all(np.isfinite(obs)):
            raise DataFormatError(
                f"observations must be finite generalized states of {2 * d} numbers, "
                f"got shape {np.shape(observation)}"
            )
        if actions not in ("discrete", "velocity"):
            raise ConfigError(f"actions must be 'discrete' or 'velocity', got {actions!r}")
        tab = self._acting_table(table)
        view = tab.arrays_view()
        picks = np.empty(obs.shape[0], dtype=np.int64)
        for i, gs in enumerate(obs):
            k, _ = K.nearest_any(view, np.ascontiguousarray(gs[:d]))
            q = tab.values[k]
            best = np.flatnonzero(q == q.max())
            picks[i] = best[0] if deterministic else best[self.rng.integers(best.size)]
        if actions == "discrete":
            return (int(picks[0]) if single else picks), None
        tables = self.costs.tables()
        m = np.array([K.nearest_center(tables.centers, g) for g in obs], dtype=np.int64)
        velocity = self.costs.speeds[m][:, None] * self.directions[picks]
        command = (velocity / self.config.world.max_speed).astype(np.float32)
        return (command[0] if single else command), None

    def as_policy(
        self,
        *,
        actions: Literal["discrete", "velocity"] = "discrete",
        table: Literal["q", "qstar"] = "q",
        deterministic: bool = True,
    ) -> LearnerPolicy:
        """The greedy policy as an object with SB3's ``predict`` for either action space.

        Stable-Baselines3's ``evaluate_policy(model, env)`` calls ``model.predict(obs,
        state=..., episode_start=..., deterministic=...)`` with no way to pass
        :meth:`predict`'s ``actions`` or ``table``: the returned
        :class:`LearnerPolicy` fixes them.

        Parameters
        ----------
        actions:
            ``"discrete"`` for :class:`~dbnoil.learner.environment.LearnerActionsEnv`,
            ``"velocity"`` for :class:`~dbnoil.world.environment.GoalTrackingEnv`.
        table:
            ``"q"`` (eq. (9)) or ``"qstar"`` (eq. (10); :meth:`build_qstar` first).
        deterministic:
            Used when the caller passes ``deterministic=None``; see :meth:`predict`.

        Returns
        -------
        LearnerPolicy

        Examples
        --------
        >>> import dbnoil
        >>> from dbnoil.world.environment import GoalTrackingEnv
        >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
        >>> policy = dbnoil.OILLearner(expert, seed=0).learn(20).as_policy(actions="velocity")
        >>> env = GoalTrackingEnv(expert)
        >>> obs, _ = env.reset(seed=0)
        >>> action, _ = policy.predict(obs)
        >>> env.action_space.contains(action)
        True
        """
        if actions not in ("discrete", "velocity"):
            raise ConfigError(f"actions must be 'discrete' or 'velocity', got {actions!r}")
        self._acting_table(table)  # the same error now as at the first predict
        return LearnerPolicy(self, actions, table, bool(deterministic))

    def _acting_table(self, table: str) -> QTable:
        if table == "q":
            if self.table.n_states == 0:
                raise ConfigError("the learner has no recorded state yet; train it first")
            return self.table
        if table == "qstar":
            if self.qstar is None:
                raise ConfigError(
                    "no Q* yet: call learner.build_qstar(seed=...) before acting on it"
                    + (" (training since the last one discarded it)" if self.episode else "")
                )
            qs = self.qstar
            return QTable.from_arrays(
                self.config.learner.rho,
                self.config.world.half_sizes,
                self.table.init_value,
                qs.centers,
                qs.values,
                qs.counts.astype(np.int64),
                center=self.config.world.arena_center,
            )
        raise ConfigError(f"table must be 'q' or 'qstar', got {table!r}")

    # ------------------------------------------------------------ persistence
    def state(self) -> LearnerState:
        """The learner's whole state as one typed value (what :meth:`save` writes).

        The arrays are the learner's own (not copies): treat them as read-only.

        Examples
        --------
        >>> import dbnoil
        >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(5, seed=1), seed=1)
        >>> learner = dbnoil.OILLearner(expert, seed=0).learn(3)
        >>> state = learner.state()
        >>> state.episode, len(state.log), len(state.pairs) == int(state.log["n_actions"].sum())
        (3, 3, True)
        >>> OILLearner.from_state(state).equals(learner)
        True
        """
        return LearnerState(
            expert=self.expert,
            config=self.config,
            reward=self.reward,
            episode=self.episode,
            seed=self.seed,
            rng=self.rng,
            table=self.table,
            log=self.log,
            pairs=Pairs(*self._all_pairs()),
            qstar=self.qstar,
        )

    @classmethod
    def from_state(
        cls, state: LearnerState, *, method: Literal["fast", "reference"] = "fast"
    ) -> OILLearner:
        """A learner that continues from ``state`` exactly (its generator included).

        The state's expert, config and reward are checked as the constructor checks
        them (:class:`~dbnoil.errors.ConfigError`); the learner takes the state's
        Q-table, log, pairs and generator as they are (not copies).
        """
        if not isinstance(state, LearnerState):
            raise ConfigError(f"state must be a LearnerState, got {type(state).__name__}")
        learner = cls(state.expert, state.config, None, reward=state.reward, method=method)
        learner.seed = state.seed
        learner.rng = state.rng
        learner.table = state.table
        learner.log = state.log
        learner.episode = int(state.episode)
        learner._pairs = [state.pairs.as_tuple()] if len(state.pairs) else []
        learner.qstar = state.qstar
        return learner

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Save the learner, its expert and its random state in the versioned
        ``dbnoil-learner`` format (:mod:`dbnoil.learner.file_format`; no pickle), atomically.

        The same seed and training give the same bytes (wall times are not stored).
        Returns the path written.
        """
        save_learner(self.state(), path)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> OILLearner:
        """Load a learner saved by :meth:`save` (a checkpoint resumes exactly).

        Runs no code from the file. Every problem with the file raises
        :class:`~dbnoil.errors.ModelFormatError` naming ``path`` and what is wrong.
        """
        state = load_learner(path)
        try:
            return cls.from_state(state)
        except (ConfigError, ValueError, TypeError, ArithmeticError) as exc:
            raise format_error(path, f"the stored learner is invalid: {exc}") from None

    def equals(self, other: OILLearner) -> bool:
        """True when both learners hold the same state bit for bit: expert, config,
        reward, Q-table, recorded pairs, log (wall times aside), Q*, episode counter
        and random state."""
        if not isinstance(other, OILLearner):
            return False
        if (
            self.episode != other.episode
            or self.config != other.config
            or self.reward.to_dict() != other.reward.to_dict()
            or not _same_arrays(self.reward.grid, other.reward.grid)
            or self.rng.bit_generator.state != other.rng.bit_generator.state
            or not self.expert.equals(other.expert)
        ):
            return False
        mine = [*self.table.arrays().values(), *self._all_pairs()]
        theirs = [*other.table.arrays().values(), *other._all_pairs()]
        mine += list(self.log.to_arrays(timing=False).values())
        theirs += list(other.log.to_arrays(timing=False).values())
        if (self.qstar is None) != (other.qstar is None):
            return False
        if self.qstar is not None and other.qstar is not None:
            mine += list(self.qstar.arrays().values())
            theirs += list(other.qstar.arrays().values())
        return len(mine) == len(theirs) and all(
            _same_arrays(a, b) for a, b in zip(mine, theirs, strict=True)
        )

    def __repr__(self) -> str:
        return (
            f"OILLearner(policy={self.config.learner.policy!r}, reward={self.reward.name!r}, "
            f"episodes={self.episode}, states={self.n_states})"
        )


def default_config(expert: ExpertDBN) -> Config:
    """The configuration a learner of ``expert`` uses by default.

    The world is the expert's (:attr:`ExpertDBN.world <dbnoil.expert.dbn.ExpertDBN.world>`: the
    world its demonstrations imply; the paper's arena for the simulated teacher), and
    the unit-bearing defaults are read in the data's units as fitting read them
    (``metadata["data_scale"]``): the filter and vocabulary settings by
    :func:`dbnoil.expert.vocabulary.scaled_config`, and ``learner.rho`` times the length unit.
    For the paper's arena both units are 1: this is ``Config()``.
    """
    cfg = Config()
    world = expert.world
    if world is not None and world != cfg.world:
        # the IRL grid keeps the default arena's 25 cells along the arena's longest side
        cell = 2 * float(world.half_sizes.max()) / 25
        cfg = Config(world=world, experiment=dataclasses.replace(cfg.experiment, irl_cell=cell))
    meta = expert.metadata.get("data_scale") if isinstance(expert.metadata, dict) else None
    if isinstance(meta, dict):
        try:
            scale = DataScale(**meta)
        except TypeError:
            scale = None
        if scale is not None and (scale.length != 1.0 or scale.time != 1.0):
            cfg = scaled_config(cfg, scale)
            cfg = cfg.with_updates(learner={"rho": cfg.learner.rho * scale.length})
    return cfg


def _same_arrays(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))


def _checked_starts(starts: Any, dim: int) -> np.ndarray:
    """``starts`` as an ``(n, dim)`` float array of finite positions, else a DataFormatError."""
    try:
        arr = np.asarray(starts, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataFormatError(f"starts must be an (n, {dim}) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] == 0:
        raise DataFormatError(
            f"starts must be an (n, {dim}) array of positions with n >= 1, got shape {arr.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise DataFormatError(f"starts must be finite; row {int(bad[0])} is {arr[bad[0]].tolist()}")
    return arr


def train_learner(
    expert: ExpertDBN,
    config: Config | None = None,
    seed: SeedLike = None,
    *,
    episodes: int = 4000,
    progress_bar: bool = False,
    callback: Any = None,
) -> OILLearner:
    """Build an :class:`OILLearner` and train it for ``episodes`` episodes.

    Parameters
    ----------
    expert, config, seed:
        As :class:`OILLearner`.
    episodes:
        Training episodes (the paper's 4,000 by default).
    progress_bar, callback:
        As :meth:`OILLearner.learn`.

    Returns
    -------
    OILLearner
        The trained learner.

    Examples
    --------
    >>> import dbnoil
    >>> from dbnoil.learner.oil import train_learner
    >>> expert = dbnoil.fit_expert(dbnoil.simulate_demonstrations(20, seed=1), seed=1)
    >>> learner = train_learner(expert, seed=0, episodes=20)
    >>> learner.episode
    20
    """
    return OILLearner(expert, config, seed).learn(
        episodes, progress_bar=progress_bar, callback=callback
    )
