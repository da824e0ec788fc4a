"""The online phase (Section II-B): the OIL learner and its incremental Q-table.

The learner ``L`` moves in the goal-tracking world by 8 cardinal and ordinal unit
directions times ``Psi``, the speed of the expert's activated cluster (II-B.2);
it picks them epsilon-greedily from a probabilistic Q-table (eqs. 8, 9) that
grows as it explores (threshold ``rho``), and is rewarded by ``1 - R_hat``, the
imitation cost that the expert DBN's queries assign to its motion (eqs. 4-7,
:mod:`dbnoil.imitation_cost`), with the probabilistic update of eq. (11). After
training its recorded state-action pairs are clustered with GNG into ``Q*``
(eq. 10), and its own transition matrix is counted (Fig. 7).

The same machinery trains the baselines of the experiments (Q-learning with a
sparse reward, IRL, self-learning): only :class:`RewardSpec` differs.

Usage, in the manner of Stable-Baselines3::

    learner = OILLearner(expert, config, seed=0)
    learner.learn(4000, progress_bar=True, checkpoint_every=500, checkpoint_path="run.npz")
    result = learner.evaluate(300, seed=1)
    learner.save("learner.npz")
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from dbnoil.config import Config
from dbnoil.errors import ConfigError, ModelFormatError
from dbnoil.imitation_cost import CostModel
from dbnoil.qtable import ACTION_NAMES, DIRECTIONS, N_ACTIONS, QTable
from dbnoil.seeding import SeedLike, as_generator

if TYPE_CHECKING:  # pragma: no cover
    from dbnoil.dbn import ExpertDBN

__all__ = [
    "ACTION_NAMES",
    "DIRECTIONS",
    "OUTCOME_NAMES",
    "Callback",
    "EvaluationResult",
    "OILLearner",
    "QStar",
    "RewardSpec",
    "StopOnSuccessRate",
    "TrainingLog",
    "train_learner",
]

#: Outcome codes of the compiled loop (index) and their names.
OUTCOME_NAMES = ("running", "success", "lost", "outside")
_POLICY_CODE = {"global": 0, "action": 1, "state": 2}
_REWARD_CODE = {"imitation": 0, "sparse": 1, "distance": 2, "grid": 3}
_UPDATE_CODE = {"probabilistic": 0, "q_learning": 1}
LEARNER_FORMAT_VERSION = 1


# ===================================================================== rewards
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
        position (e.g. learned by IRL) plus the outcome rewards.
    update:
        ``"probabilistic"`` (eq. 11, the column renormalised: rewards must lie in
        ``[0, 1]``) or ``"q_learning"`` (``Q += eta (r + gamma max Q' - Q)``).
    outcome_rewards:
        Added on the step that ends an episode as ``(running, success, lost, outside)``.
    scale, shift:
        The reward used is ``scale * r + shift``.
    grid, grid_origin, grid_cell:
        The ``"grid"`` reward: a row-major ``(gx * gy,)`` array over cells of size
        ``grid_cell`` starting at ``grid_origin`` (the same layout as
        :class:`~dbnoil.qtable.QTable`'s index).
    name:
        A label for reports.
    """

    kind: Literal["imitation", "sparse", "distance", "grid"] = "imitation"
    update: Literal["probabilistic", "q_learning"] = "probabilistic"
    outcome_rewards: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    scale: float = 1.0
    shift: float = 0.0
    grid: np.ndarray | None = field(default=None, compare=False)
    grid_origin: tuple[float, float] = (0.0, 0.0)
    grid_cell: float = 1.0
    grid_shape: tuple[int, int] = (1, 1)
    name: str = "OIL"

    def __post_init__(self) -> None:
        if self.kind not in _REWARD_CODE:
            raise ConfigError(
                f"reward kind must be one of {sorted(_REWARD_CODE)}, got {self.kind!r}"
            )
        if self.update not in _UPDATE_CODE:
            raise ConfigError(f"update must be one of {sorted(_UPDATE_CODE)}, got {self.update!r}")
        if len(self.outcome_rewards) != 4:
            raise ConfigError("outcome_rewards must be (running, success, lost, outside)")
        object.__setattr__(self, "outcome_rewards", tuple(float(v) for v in self.outcome_rewards))
        if self.kind == "grid":
            if self.grid is None:
                raise ConfigError("a 'grid' reward needs its grid")
            g = np.ascontiguousarray(self.grid, dtype=float).ravel()
            gx, gy = (int(v) for v in self.grid_shape)
            if g.size != gx * gy or not np.all(np.isfinite(g)):
                raise ConfigError(
                    "the reward grid must be finite with grid_shape[0] * grid_shape[1] cells"
                )
            object.__setattr__(self, "grid", g)
        if self.update == "probabilistic" and self.kind == "sparse":
            raise ConfigError("the probabilistic update needs rewards in [0, 1]; use q_learning")

    def to_dict(self) -> dict[str, Any]:
        return {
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

    @classmethod
    def from_dict(cls, data: dict[str, Any], grid: np.ndarray | None = None) -> RewardSpec:
        try:
            return cls(
                kind=data["kind"],
                update=data["update"],
                outcome_rewards=tuple(data["outcome_rewards"]),
                scale=float(data["scale"]),
                shift=float(data["shift"]),
                grid=grid,
                grid_origin=tuple(data["grid_origin"]),
                grid_cell=float(data["grid_cell"]),
                grid_shape=tuple(data["grid_shape"]),
                name=str(data["name"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFormatError(f"invalid reward specification: {exc}") from None


# ===================================================================== log
_LOG_COLUMNS = (
    "episode",
    "outcome",
    "n_actions",
    "p_dot",
    "p_ddot",
    "r_hat",
    "return",
    "epsilon",
    "n_states",
    "final_distance",
    "wall_time",
)


class TrainingLog:
    """Per-episode statistics of training, as columns.

    Columns: ``episode``, ``outcome`` (``"success"``, ``"lost"``, ``"outside"``),
    ``n_actions``, the episode means of ``p_dot``, ``p_ddot`` and ``r_hat``,
    ``return`` (sum of rewards), ``epsilon``, ``n_states`` (Q-table size at the
    end of the episode), ``final_distance`` to the goal and ``wall_time`` (s).
    """

    columns = _LOG_COLUMNS

    def __init__(self) -> None:
        self._rows: list[tuple] = []

    def append(self, row: dict[str, Any]) -> None:
        self._rows.append(tuple(row[c] for c in _LOG_COLUMNS))

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, column: str) -> np.ndarray:
        if column not in _LOG_COLUMNS:
            raise KeyError(f"no column {column!r}; columns are {_LOG_COLUMNS}")
        i = _LOG_COLUMNS.index(column)
        vals = [r[i] for r in self._rows]
        if column == "outcome":
            return np.array(vals, dtype=object)
        dtype = np.int64 if column in ("episode", "n_actions", "n_states") else float
        return np.array(vals, dtype=dtype)

    def row(self, i: int) -> dict[str, Any]:
        return dict(zip(_LOG_COLUMNS, self._rows[i], strict=True))

    def success_rate(self, last: int | None = None) -> float:
        """Fraction of successes over the last ``last`` episodes (all when None)."""
        out = self["outcome"]
        if last is not None:
            out = out[-last:]
        return float(np.mean(out == "success")) if out.size else float("nan")

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write the log as CSV, atomically."""
        from dbnoil.atomic import atomic_write

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(_LOG_COLUMNS)
        for r in self._rows:
            w.writerow([repr(v) if isinstance(v, float) else v for v in r])
        with atomic_write(path, "w") as fh:
            fh.write(buf.getvalue())

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for c in _LOG_COLUMNS:
            if c == "outcome":
                out[c] = np.array([OUTCOME_NAMES.index(v) for v in self["outcome"]], dtype=np.int8)
            else:
                out[c] = self[c]
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> TrainingLog:
        log = cls()
        n = {len(arrays[c]) for c in _LOG_COLUMNS}
        if len(n) != 1:
            raise ModelFormatError("training log columns have different lengths")
        codes = arrays["outcome"]
        if codes.size and (codes.min() < 1 or codes.max() > 3):
            raise ModelFormatError("training log holds an unknown outcome code")
        for i in range(n.pop()):
            row = {}
            for c in _LOG_COLUMNS:
                v = arrays[c][i]
                if c == "outcome":
                    row[c] = OUTCOME_NAMES[int(v)]
                elif c in ("episode", "n_actions", "n_states"):
                    row[c] = int(v)
                else:
                    row[c] = float(v)
            log.append(row)
        return log


# ===================================================================== callbacks
class Callback:
    """Hooks called during :meth:`OILLearner.learn` (Stable-Baselines3 style).

    Override :meth:`on_episode_end` and return False to stop training.
    """

    def on_training_start(self, learner: OILLearner) -> None:
        """Called once before the first episode."""

    def on_episode_end(self, learner: OILLearner, row: dict[str, Any]) -> bool:
        """Called after every episode with its log row; False stops training."""
        return True

    def on_training_end(self, learner: OILLearner) -> None:
        """Called once after the last episode (also when stopped early)."""


class _FunctionCallback(Callback):
    def __init__(self, fn: Callable[[OILLearner, dict[str, Any]], bool | None]) -> None:
        self.fn = fn

    def on_episode_end(self, learner: OILLearner, row: dict[str, Any]) -> bool:
        return self.fn(learner, row) is not False


class StopOnSuccessRate(Callback):
    """Stop once the success rate over the last ``window`` episodes reaches ``threshold``."""

    def __init__(self, threshold: float = 0.95, window: int = 100) -> None:
        self.threshold = float(threshold)
        self.window = int(window)

    def on_episode_end(self, learner: OILLearner, row: dict[str, Any]) -> bool:
        log = learner.log
        if len(log) < self.window:
            return True
        return log.success_rate(self.window) < self.threshold


def _as_callbacks(callback: Any) -> list[Callback]:
    if callback is None:
        return []
    if isinstance(callback, Callback):
        return [callback]
    if isinstance(callback, (list, tuple)):
        return [c for cb in callback for c in _as_callbacks(cb)]
    if callable(callback):
        return [_FunctionCallback(callback)]
    raise ConfigError(
        f"callback must be a Callback, a callable or a list of them, got {callback!r}"
    )


# ===================================================================== results
@dataclass(frozen=True)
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
        ``"q"`` (eq. 9) or ``"qstar"`` (eq. 10): the table that chose the actions.
    """

    starts: np.ndarray
    trajectories: list[np.ndarray]
    actions: list[np.ndarray]
    outcomes: np.ndarray
    n_actions: np.ndarray
    costs: np.ndarray
    table: str

    def rate(self, outcome: str) -> float:
        """Fraction of runs that ended with ``outcome``."""
        return float(np.mean(self.outcomes == outcome))

    @property
    def success_rate(self) -> float:
        return self.rate("success")


@dataclass(frozen=True)
class QStar:
    """The learner's clustered state-action representation, eq. (10), and its TM (Fig. 7).

    Attributes
    ----------
    centers:
        ``(K, 2)`` mean position of each cluster ``S^_k``.
    mean_actions:
        ``(K, 2)`` mean action (velocity) ``a._k`` of each cluster.
    values:
        ``(K, 8)`` ``P(a_n | S^_k)``: the visit-weighted mean of the Q columns of
        the recorded states nearest to the cluster (each row sums to 1); for a
        cluster with no recorded state, the frequency of its pairs' actions.
    counts:
        ``(K,)`` state-action pairs per cluster.
    transition_matrix:
        ``(K, K)`` the learner's own ``P(S^_{t+1} | S^_t)``, counted along its
        episodes (never across their ends).
    labels:
        ``(N,)`` cluster of every recorded pair.
    edges:
        ``(E, 2)`` GNG's topology between clusters.
    first_episode:
        The pairs of episodes ``first_episode ..`` were clustered (``labels``
        follows :meth:`OILLearner.pairs` from there).
    """

    centers: np.ndarray
    mean_actions: np.ndarray
    values: np.ndarray
    counts: np.ndarray
    transition_matrix: np.ndarray
    labels: np.ndarray
    edges: np.ndarray
    first_episode: int = 0

    @property
    def n_clusters(self) -> int:
        return int(self.centers.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "centers": self.centers,
            "mean_actions": self.mean_actions,
            "values": self.values,
            "counts": self.counts,
            "transition_matrix": self.transition_matrix,
            "labels": self.labels,
            "edges": self.edges,
            "first_episode": np.array(self.first_episode, dtype=np.int64),
        }


# ===================================================================== learner
class OILLearner:
    """The online imitation learner (OIL) of Section II-B.

    Parameters
    ----------
    expert:
        The expert DBN whose queries define the imitation costs and ``Psi``.
    config:
        ``config.world`` (arena, goal, ``dt``, time limit) and ``config.learner``
        (policy, ``rho``, ``eta``, ``gamma``, epsilon schedule, cost function).
    seed:
        Seed of all randomness (starts, exploration, tie breaking).
    reward:
        What rewards the learner; the OIL reward by default. The baselines of the
        experiments change only this.
    """

    def __init__(
        self,
        expert: ExpertDBN,
        config: Config | None = None,
        seed: SeedLike = None,
        *,
        reward: RewardSpec | None = None,
    ) -> None:
        from dbnoil.dbn import ExpertDBN

        if not isinstance(expert, ExpertDBN):
            raise ConfigError(f"expert must be an ExpertDBN, got {type(expert).__name__}")
        if expert.dim != 2:
            raise ConfigError(
                f"the learner moves in the plane; the expert has dimension {expert.dim}"
            )
        self.expert = expert
        self.config = Config() if config is None else config
        if not isinstance(self.config, Config):
            raise ConfigError(f"config must be a dbnoil.Config, got {type(self.config).__name__}")
        self.reward = RewardSpec() if reward is None else reward
        lc = self.config.learner
        self.costs = CostModel.from_expert(
            expert, activation=lc.activation, kind=lc.abnormality, scale=lc.cost_scale
        )
        self.seed = seed if isinstance(seed, (int, type(None))) else None
        self.rng = as_generator(seed)
        init = 1.0 / N_ACTIONS if self.reward.update == "probabilistic" else 0.0
        self.table = QTable(
            rho=lc.rho, half_size=self.config.world.arena_half_size, init_value=init
        )
        self.log = TrainingLog()
        self.episode = 0
        self._pairs_pos: list[np.ndarray] = []
        self._pairs_act: list[np.ndarray] = []
        self._pairs_ep: list[np.ndarray] = []
        self.qstar: QStar | None = None

    # ------------------------------------------------------------ properties
    @property
    def n_states(self) -> int:
        """Number of columns of the Q-table."""
        return self.table.n_states

    @property
    def q_table(self) -> np.ndarray:
        """``(n_states, 8)``: ``q_table[m, n] = P(a_n | s+_m)`` (eq. 9, transposed)."""
        return self.table.q

    @property
    def state_positions(self) -> np.ndarray:
        """``(n_states, 2)`` the recorded states ``s+``."""
        return self.table.state_positions

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All recorded state-action pairs: positions ``(N, 2)``, actions ``(N,)``, episodes ``(N,)``."""
        if not self._pairs_pos:
            return np.zeros((0, 2)), np.zeros(0, dtype=np.int8), np.zeros(0, dtype=np.int64)
        return (
            np.concatenate(self._pairs_pos),
            np.concatenate(self._pairs_act),
            np.concatenate(self._pairs_ep),
        )

    # ------------------------------------------------------------ one episode
    def _run(
        self,
        start: np.ndarray,
        table: QTable,
        epsilon: float,
        learn: bool,
        rng: np.random.Generator,
    ) -> tuple[int, int, dict[str, np.ndarray]]:
        from dbnoil import _episode_kernel as K

        w = self.config.world
        T = w.max_steps
        u_eps = rng.random(T)
        rand_act = rng.integers(0, N_ACTIONS, T).astype(np.int64)
        u_tie = rng.random(T)
        if learn:
            table.ensure_capacity(T + 2)
        out = {
            "pos": np.empty((T + 1, 2)),
            "act": np.empty(T, dtype=np.int64),
            "cost": np.empty((T, 3)),
            "state": np.empty(T, dtype=np.int64),
            "cluster": np.empty(T, dtype=np.int64),
        }
        c = self.costs
        r = self.reward
        lc = self.config.learner
        grid = r.grid if r.grid is not None else np.zeros(1)
        outcome, n = K.run_episode(
            np.asarray(start, dtype=float),
            np.asarray(w.goal, dtype=float),
            w.arena_half_size,
            w.goal_radius,
            T,
            w.dt,
            c.centers,
            c.speeds,
            c.action_mean,
            c.action_icholesky,
            c.dynamics,
            c.prediction_offset,
            c.prediction_icholesky,
            c.scale,
            *table.kernel_args(),
            epsilon,
            lc.eta,
            lc.gamma,
            _POLICY_CODE[lc.policy],
            _REWARD_CODE[r.kind],
            _UPDATE_CODE[r.update],
            learn,
            np.asarray(r.outcome_rewards, dtype=float),
            grid,
            np.asarray(r.grid_origin, dtype=float),
            r.grid_cell,
            int(r.grid_shape[0]),
            int(r.grid_shape[1]),
            r.scale,
            r.shift,
            u_eps,
            rand_act,
            u_tie,
            out["pos"],
            out["act"],
            out["cost"],
            out["state"],
            out["cluster"],
        )
        return int(outcome), int(n), out

    def _episode_reward(self, out: dict[str, np.ndarray], n: int, outcome: int) -> float:
        """Sum of the rewards of an episode (recomputed from its costs for the log)."""
        r = self.reward
        if r.kind == "imitation":
            col = {"global": 2, "action": 0, "state": 1}[self.config.learner.policy]
            base = float(np.sum(1.0 - out["cost"][:n, col]))
            return r.scale * base + r.shift * n
        return float("nan")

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
        callback:
            A :class:`Callback`, a callable ``(learner, row) -> bool | None``, or a
            list of them; returning False stops training after that episode.
        progress_bar:
            Show a tqdm bar with the recent success rate.
        checkpoint_every, checkpoint_path:
            Save the whole learner (Q-table, log, random state) to
            ``checkpoint_path`` every ``checkpoint_every`` episodes, atomically;
            :meth:`load` and :meth:`learn` resume it exactly.
        """
        if not isinstance(episodes, (int, np.integer)) or episodes < 0:
            raise ConfigError(f"episodes must be a non-negative integer, got {episodes!r}")
        if (checkpoint_every is None) != (checkpoint_path is None):
            raise ConfigError("checkpoint_every and checkpoint_path go together")
        if checkpoint_every is not None and checkpoint_every < 1:
            raise ConfigError("checkpoint_every must be a positive integer")
        callbacks = _as_callbacks(callback)
        for cb in callbacks:
            cb.on_training_start(self)
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm

            bar = tqdm(total=int(episodes), desc=f"{self.reward.name} training", unit="ep")
        w = self.config.world
        lc = self.config.learner
        goal = np.asarray(w.goal, dtype=float)
        try:
            for _ in range(int(episodes)):
                t0 = time.perf_counter()
                from dbnoil.world import sample_starts

                start = sample_starts(1, self.rng, w)[0]
                eps = lc.epsilon(self.episode)
                outcome, n, out = self._run(start, self.table, eps, True, self.rng)
                self._pairs_pos.append(out["pos"][:n].copy())
                self._pairs_act.append(out["act"][:n].astype(np.int8))
                self._pairs_ep.append(np.full(n, self.episode, dtype=np.int64))
                cost = out["cost"][:n]
                means = cost.mean(axis=0) if n else np.full(3, np.nan)
                row = {
                    "episode": self.episode,
                    "outcome": OUTCOME_NAMES[outcome],
                    "n_actions": n,
                    "p_dot": float(means[0]),
                    "p_ddot": float(means[1]),
                    "r_hat": float(means[2]),
                    "return": self._episode_reward(out, n, outcome),
                    "epsilon": eps,
                    "n_states": self.table.n_states,
                    "final_distance": float(np.linalg.norm(out["pos"][n] - goal)),
                    "wall_time": time.perf_counter() - t0,
                }
                self.log.append(row)
                self.episode += 1
                self.qstar = None
                if checkpoint_every is not None and self.episode % checkpoint_every == 0:
                    self.save(checkpoint_path)  # type: ignore[arg-type]
                if bar is not None:
                    bar.update()
                    if self.episode % 50 == 0:
                        bar.set_postfix(
                            success=f"{self.log.success_rate(100):.2f}", states=self.n_states
                        )
                if not all([cb.on_episode_end(self, row) for cb in callbacks]):
                    break
        finally:
            if bar is not None:
                bar.close()
            for cb in callbacks:
                cb.on_training_end(self)
        return self

    # ------------------------------------------------------------ Q*
    def build_qstar(self, seed: SeedLike = 0, *, last_episodes: int | str | None = "config") -> QStar:
        """Cluster the recorded state-action pairs with GNG into Q* (eq. 10) and count the TM.

        Pairs are ``[position, velocity of the action]``, the velocity weighted
        like the expert's vocabulary (``config.vocabulary.velocity_weight``).
        ``last_episodes`` restricts them to the most recent episodes
        (``config.learner.qstar_episodes`` by default; ``None`` takes all, as the
        paper words it).
        """
        from dbnoil.gng import GNGU
        from dbnoil.vocabulary import transition_counts, transition_matrix

        pos, act, ep = self.pairs()
        if last_episodes == "config":
            last_episodes = self.config.learner.qstar_episodes
        first = 0
        if last_episodes is not None:
            first = max(self.episode - int(last_episodes), 0)
            keep = ep >= first
            pos, act, ep = pos[keep], act[keep], ep[keep]
        if pos.shape[0] < 2:
            raise ConfigError("Q* needs at least 2 recorded state-action pairs; train first")
        m = self.costs.activated(np.column_stack([pos, np.zeros_like(pos)]))
        vel = self.costs.speeds[m][:, None] * DIRECTIONS[act]
        X = np.column_stack([pos, vel])
        wv = self.config.vocabulary.velocity_weight
        # plain GNG (no utility criterion), as the paper says for Q*
        gcfg = dataclasses.replace(
            self.config.gng, max_nodes=self.config.learner.qstar_max_nodes, utility_k=None
        )
        res = GNGU.from_config(gcfg, weights=np.array([1.0, 1.0, wv, wv]), seed=seed).fit(X)
        raw = res.labels
        used = np.unique(raw)
        remap = -np.ones(res.nodes.shape[0], dtype=np.int64)
        remap[used] = np.arange(used.size)
        labels = remap[raw]
        K_ = used.size
        counts = np.bincount(labels, minlength=K_)
        centers = np.zeros((K_, 2))
        mean_act = np.zeros((K_, 2))
        np.add.at(centers, labels, pos)
        np.add.at(mean_act, labels, vel)
        centers /= counts[:, None]
        mean_act /= counts[:, None]
        # P(a | S^_k): visit-weighted Q columns of the recorded states nearest to each cluster
        sp = self.state_positions
        owner = (
            np.argmin(((sp[:, None, :] - centers[None]) ** 2).sum(-1), axis=1) if len(sp) else []
        )
        values = np.zeros((K_, N_ACTIONS))
        weight = np.zeros(K_)
        q = self.q_table
        if self.reward.update == "probabilistic":
            col = q
        else:  # Q-learning values: a softmax-free greedy distribution (1 on the argmax)
            col = (q == q.max(axis=1, keepdims=True)).astype(float)
            col /= col.sum(axis=1, keepdims=True)
        vis = self.table.visit_counts.astype(float)
        for i, k in enumerate(owner):
            values[k] += vis[i] * col[i]
            weight[k] += vis[i]
        freq = np.zeros((K_, N_ACTIONS))
        np.add.at(freq, (labels, act.astype(np.int64)), 1.0)
        empty = weight == 0
        values[empty] = freq[empty]
        values /= values.sum(axis=1, keepdims=True)
        # the learner's TM, within episodes
        bounds = np.nonzero(np.diff(ep))[0] + 1
        seqs = np.split(labels, bounds)
        C = transition_counts(seqs, K_)
        P = transition_matrix(C, 0.0)
        edges = np.array(
            sorted(
                (int(remap[a]), int(remap[b]))
                for a, b in res.edges.edges
                if remap[a] >= 0 and remap[b] >= 0
            ),
            dtype=np.int64,
        ).reshape(-1, 2)
        self.qstar = QStar(centers, mean_act, values, counts, P, labels, edges, first)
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
    ) -> EvaluationResult:
        """Greedy runs (epsilon = 0, no learning) from ``n_starts`` new start positions.

        ``table="q"`` acts on the Q-table (eq. 9); ``"qstar"`` on Q* (eq. 10; built
        with seed 0 if needed), as the paper's testing stage does. Ties between
        equal values are broken with the generator seeded by ``seed``.
        """
        from dbnoil.world import sample_starts

        rng = as_generator(seed)
        if starts is None:
            starts = sample_starts(int(n_starts), rng, self.config.world, min_separation)
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        if table == "q":
            tab = self.table
            if tab.n_states == 0:
                raise ConfigError("the learner has no recorded state yet; train it first")
        elif table == "qstar":
            qs = self.qstar if self.qstar is not None else self.build_qstar(0)
            tab = QTable.from_arrays(
                self.config.learner.rho,
                self.config.world.arena_half_size,
                self.table.init_value,
                qs.centers,
                qs.values,
                qs.counts.astype(np.int64),
            )
        else:
            raise ConfigError(f"table must be 'q' or 'qstar', got {table!r}")
        trajs, acts, outs, nacts, costs = [], [], [], [], []
        for s in starts:
            outcome, n, out = self._run(s, tab, 0.0, False, rng)
            trajs.append(out["pos"][: n + 1].copy())
            acts.append(out["act"][:n].copy())
            outs.append(OUTCOME_NAMES[outcome])
            nacts.append(n)
            costs.append(out["cost"][:n].mean(axis=0) if n else np.full(3, np.nan))
        return EvaluationResult(
            starts=starts,
            trajectories=trajs,
            actions=acts,
            outcomes=np.array(outs, dtype=object),
            n_actions=np.array(nacts, dtype=np.int64),
            costs=np.array(costs).reshape(-1, 3),
            table=table,
        )

    # ------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> None:
        """Save the learner, its expert and its random state in the versioned
        ``dbnoil-learner`` format (no pickle), atomically. See :mod:`dbnoil.persistence`."""
        from dbnoil.persistence import _write_container, expert_payload

        eh, ea = expert_payload(self.expert, path)
        arrays: dict[str, np.ndarray] = {f"expert/{k}": v for k, v in ea.items()}
        for k, v in self.table.arrays().items():
            arrays[f"q/{k}"] = v
        pos, act, ep = self.pairs()
        arrays["pairs/positions"] = pos
        arrays["pairs/actions"] = act.astype(np.int8)
        arrays["pairs/episodes"] = ep.astype(np.int64)
        for k, v in self.log.to_arrays().items():
            arrays[f"log/{k}"] = v
        if self.reward.grid is not None:
            arrays["reward/grid"] = np.asarray(self.reward.grid)
        if self.qstar is not None:
            for k, v in self.qstar.arrays().items():
                arrays[f"qstar/{k}"] = np.asarray(v)
        state = self.rng.bit_generator.state
        header = {
            "expert": eh,
            "config": self.config.to_dict(),
            "reward": self.reward.to_dict(),
            "episode": int(self.episode),
            "seed": self.seed,
            "rng_state": state,
            "has_qstar": self.qstar is not None,
        }
        _write_container(path, "learner", header, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> OILLearner:
        """Load a learner saved by :meth:`save` (a checkpoint resumes exactly).

        Every problem with the file raises :class:`~dbnoil.errors.ModelFormatError`.
        """
        from dbnoil.persistence import _error, _read_container, expert_from_payload

        header, arrays = _read_container(path, "learner")
        need = ("expert", "config", "reward", "episode", "rng_state", "has_qstar", "seed")
        missing = [k for k in need if k not in header]
        if missing:
            raise _error(path, f"header.json lacks {missing}")
        ea = {k[len("expert/") :]: v for k, v in arrays.items() if k.startswith("expert/")}
        if not isinstance(header["expert"], dict):
            raise _error(path, "header.json: expert must be an object")
        expert = expert_from_payload(path, header["expert"], ea)
        try:
            config = Config.from_dict(header["config"])
        except ConfigError as exc:
            raise _error(path, f"invalid configuration: {exc}") from None
        reward = RewardSpec.from_dict(header["reward"], arrays.get("reward/grid"))
        learner = cls(expert, config, None, reward=reward)
        learner.seed = header["seed"] if isinstance(header["seed"], int) else None
        try:
            bg = np.random.PCG64()
            bg.state = header["rng_state"]
            learner.rng = np.random.Generator(bg)
        except (TypeError, ValueError, KeyError) as exc:
            raise _error(path, f"invalid random state: {exc}") from None
        try:
            for name in (
                "q/states",
                "q/values",
                "q/visits",
                "pairs/positions",
                "pairs/actions",
                "pairs/episodes",
            ):
                if name not in arrays:
                    raise ModelFormatError(f"missing array {name!r}")
            learner.table = QTable.from_arrays(
                config.learner.rho,
                config.world.arena_half_size,
                learner.table.init_value,
                arrays["q/states"],
                arrays["q/values"],
                arrays["q/visits"],
            )
            log_arrays = {}
            for c in _LOG_COLUMNS:
                if f"log/{c}" not in arrays:
                    raise ModelFormatError(f"missing array 'log/{c}'")
                log_arrays[c] = arrays[f"log/{c}"]
            learner.log = TrainingLog.from_arrays(log_arrays)
        except ModelFormatError as exc:
            raise _error(path, str(exc)) from None
        ep = header["episode"]
        if not isinstance(ep, int) or ep != len(learner.log):
            raise _error(
                path, f"episode counter {ep!r} does not match the log ({len(learner.log)} rows)"
            )
        learner.episode = ep
        pos, act, eps = arrays["pairs/positions"], arrays["pairs/actions"], arrays["pairs/episodes"]
        if (
            pos.ndim != 2
            or pos.shape[1:] != (2,)
            or act.shape != (pos.shape[0],)
            or eps.shape != act.shape
        ):
            raise _error(path, "inconsistent state-action pair arrays")
        if pos.shape[0]:
            learner._pairs_pos = [np.asarray(pos, dtype=float)]
            learner._pairs_act = [np.asarray(act, dtype=np.int8)]
            learner._pairs_ep = [np.asarray(eps, dtype=np.int64)]
        if header["has_qstar"]:
            try:
                learner.qstar = QStar(
                    **{k: arrays[f"qstar/{k}"] for k in QStar.__dataclass_fields__}
                )
            except KeyError as exc:
                raise _error(path, f"missing Q* array {exc}") from None
        return learner

    def __repr__(self) -> str:
        return (
            f"OILLearner(policy={self.config.learner.policy!r}, reward={self.reward.name!r}, "
            f"episodes={self.episode}, states={self.n_states})"
        )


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

    >>> import dbnoil
    >>> from dbnoil.learner import train_learner
    >>> expert = dbnoil.ExpertDBN.load("models/expert_default.npz")  # doctest: +SKIP
    >>> learner = train_learner(expert, seed=0, episodes=200)  # doctest: +SKIP
    """
    return OILLearner(expert, config, seed).learn(
        episodes, progress_bar=progress_bar, callback=callback
    )
