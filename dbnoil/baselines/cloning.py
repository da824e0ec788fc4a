"""Behaviour cloning: the field's standard baseline, in the learner's own action space.

Behaviour cloning (BC) learns a policy from the demonstrations alone, with no
environment interaction and no reward: every step of a demonstration becomes a
labelled pair (:func:`clone_labels`), the *position* the teacher was at and the
learner's action nearest to the motion it made there (the one of the learner's
directions with the largest cosine to ``z_{t+1} - z_t``; ties go to the lower
action, a step with no motion is left out). A classifier from positions to actions
is then the policy:

``"knn"``
    The majority action of the ``k`` demonstrated positions nearest the learner's
    (squared Euclidean distance; equal distances: the earlier pair first); a tie
    between actions goes to the action of the nearest neighbour among them.
``"mlp"``
    A small ReLU network ``positions / L -> width -> width -> A`` (``L`` the arena's
    half sides, coordinate by coordinate), trained by full-batch Adam on the mean cross-entropy for ``epochs``
    epochs from a He-uniform start drawn with the given seed; it acts by the argmax
    of its logits (ties: the lower action). It is numpy, not torch, so that every
    reproduction has it and the same seed gives the same bits on every machine; the
    tests check its gradient against torch's autograd.

The cloned policy acts like every other method of the comparison: it moves by
``Psi`` (the speed of the expert's activated cluster) times the direction of its
action, and is tested greedily from the same starts through the same step rule and
imitation costs (:mod:`dbnoil._kernels.cloning`; the readable twin is
:func:`reference_policy_episode`). Where the learner's world or actuators differ from
the teacher's, the copied actions are what go wrong: BC copies the actions the
teacher took, not the motion it reached.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil._core.validation import readonly
from dbnoil._kernels.params import (
    LOST,
    RUNNING,
    CostTables,
    EpisodeBuffers,
    PolicyParams,
    WorldParams,
)
from dbnoil.config import Config
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.learner.episode import feature_order_sums, new_buffers, reference_step_costs
from dbnoil.learner.imitation_cost import CostModel
from dbnoil.learner.oil import EvaluationResult
from dbnoil.world.actions import (
    OUTCOME_NAMES,
    actuator_directions,
    classify_code,
    unit_directions,
)
from dbnoil.world.arena import world_params

__all__ = [
    "CLONING_KINDS",
    "ClonedPolicy",
    "clone_labels",
    "fit_cloned_policy",
    "mlp_loss_and_gradients",
    "reference_policy_episode",
]

#: The classifiers of :func:`fit_cloned_policy`.
CloningKind = Literal["knn", "mlp"]
CLONING_KINDS: tuple[CloningKind, ...] = ("knn", "mlp")
_ADAM = (0.9, 0.999, 1e-8)


def clone_labels(
    demos: Demonstrations | list[np.ndarray], directions: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The demonstrations as labelled state-action pairs in the learner's action space.

    Parameters
    ----------
    demos:
        Demonstrations (their observed positions ``z``), or a list of ``(T, d)``
        position arrays.
    directions:
        ``(A, d)`` the learner's unit directions (the 8 of the plane by default).

    Returns
    -------
    (positions, actions)
        ``(N, d)`` the position of every step with motion and ``(N,)`` the action whose
        direction has the largest cosine to that step's motion (ties: the lower action).

    Raises
    ------
    DataFormatError
        No demonstration, a trajectory that is not ``(T, d)`` finite positions, or no
        step with motion at all.

    Examples
    --------
    East, north, north-west, then a step with no motion (left out):

    >>> import numpy as np
    >>> from dbnoil.baselines.cloning import clone_labels
    >>> z = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 2.0], [0.0, 2.0]])
    >>> pos, act = clone_labels([z])
    >>> pos.tolist(), act.tolist()
    ([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], [0, 2, 3])
    """
    trajs = [t.z for t in demos] if isinstance(demos, Demonstrations) else list(demos)
    if not trajs:
        raise DataFormatError("behaviour cloning needs at least one demonstration")
    dim = np.asarray(trajs[0]).shape[-1] if np.ndim(trajs[0]) == 2 else 2
    dirs = unit_directions(dim) if directions is None else np.asarray(directions, dtype=float)
    pos, act = [], []
    for i, raw in enumerate(trajs):
        z = np.asarray(raw, dtype=float)
        if z.ndim != 2 or z.shape[1] != dirs.shape[1] or not np.all(np.isfinite(z)):
            raise DataFormatError(
                f"a demonstration must be (T, {dirs.shape[1]}) finite positions, got {z.shape}",
                trajectory=i,
            )
        motion = np.diff(z, axis=0)
        norm = np.linalg.norm(motion, axis=1)
        moving = norm > 0
        cos = (motion[moving] @ dirs.T) / norm[moving, None]
        pos.append(z[:-1][moving])
        act.append(np.argmax(cos, axis=1).astype(np.int64))
    positions = np.concatenate(pos) if pos else np.zeros((0, dirs.shape[1]))
    actions = np.concatenate(act) if act else np.zeros(0, dtype=np.int64)
    if positions.shape[0] == 0:
        raise DataFormatError("the demonstrations never move: no state-action pair to clone")
    return positions, actions


# ===================================================================== the network
def _forward(
    weights: tuple[np.ndarray, ...], x: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    w1, b1, w2, b2, w3, b3 = weights
    a1 = x @ w1 + b1
    h1 = np.maximum(a1, 0.0)
    a2 = h1 @ w2 + b2
    h2 = np.maximum(a2, 0.0)
    return a1, h1, a2, h2, h2 @ w3 + b3


def mlp_loss_and_gradients(
    weights: tuple[np.ndarray, ...], x: np.ndarray, y: np.ndarray
) -> tuple[float, tuple[np.ndarray, ...]]:
    """The mean cross-entropy of the ReLU network ``weights = (w1, b1, w2, b2, w3, b3)`` on
    inputs ``x`` ``(N, d)`` and labels ``y`` ``(N,)``, and its gradient (backpropagation)."""
    w2, w3 = weights[2], weights[4]
    a1, h1, a2, h2, logits = _forward(weights, x)
    z = logits - logits.max(axis=1, keepdims=True)
    logsum = np.log(np.exp(z).sum(axis=1))
    n = x.shape[0]
    loss = float(np.mean(logsum - z[np.arange(n), y]))
    g = np.exp(z - logsum[:, None])
    g[np.arange(n), y] -= 1.0
    g /= n
    gw3, gb3 = h2.T @ g, g.sum(axis=0)
    g2 = (g @ w3.T) * (a2 > 0)
    gw2, gb2 = h1.T @ g2, g2.sum(axis=0)
    g1 = (g2 @ w2.T) * (a1 > 0)
    gw1, gb1 = x.T @ g1, g1.sum(axis=0)
    return loss, (gw1, gb1, gw2, gb2, gw3, gb3)


#: The network trains in single precision, as deep-learning libraries do by default (torch's
#: ``float32``): about twice as fast as double on these small matrices (1.9 against 3.3 ms per
#: full-batch step at width 32 here, 7.9 against 16.1 at width 128). The trained weights are
#: kept as float64 arrays (of float32 values), so the policy is evaluated in double.
TRAIN_DTYPE = np.float32


def _train_mlp(
    x: np.ndarray, y: np.ndarray, n_actions: int, width: int, epochs: int, lr: float, rng
) -> tuple[tuple[np.ndarray, ...], float]:
    d = x.shape[1]
    x = np.ascontiguousarray(x, dtype=TRAIN_DTYPE)
    shapes = [(d, width), (width,), (width, width), (width,), (width, n_actions), (n_actions,)]
    weights = []
    for s in shapes:
        if len(s) == 2:
            bound = math.sqrt(6.0 / s[0])  # He-uniform, drawn in double, then rounded
            weights.append(rng.uniform(-bound, bound, size=s).astype(TRAIN_DTYPE))
        else:
            weights.append(np.zeros(s, dtype=TRAIN_DTYPE))
    m = [np.zeros_like(w) for w in weights]
    v = [np.zeros_like(w) for w in weights]
    b1, b2, eps = _ADAM
    loss = math.nan
    done = 0
    key = _run_key(x, y, n_actions, lr, weights)
    earlier = _RUNS[key].resume(epochs) if key in _RUNS else None
    if earlier is not None:  # the same network from the same start, trained before: go on
        done, weights, m, v, loss = earlier
    with _one_blas_thread():
        for t in range(done + 1, epochs + 1):
            loss = _adam_step(weights, m, v, t, x, y, lr, b1, b2, eps)
    _RUNS.setdefault(key, _Run()).keep(epochs, weights, m, v, loss)
    while len(_RUNS) > _RUNS_KEPT:
        _RUNS.pop(next(iter(_RUNS)))
    return tuple(w.astype(np.float64) for w in weights), loss


class _Run:
    """One network's training from one start (one data set, rate and initial weights):
    its Adam state after each epoch count it reached. Full-batch Adam is deterministic, so
    ``epochs`` steps from epoch ``t``'s state give the bits of ``epochs`` steps from the
    start; a tuning that tries epochs 100, 300, 900 for one width and seed trains 900."""

    def __init__(self) -> None:
        self.states: dict[int, tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], float]] = {}

    def resume(
        self, epochs: int
    ) -> tuple[int, list[np.ndarray], list[np.ndarray], list[np.ndarray], float] | None:
        """The latest state at or before ``epochs`` (None when there is none: start over)."""
        done = max((t for t in self.states if t <= epochs), default=0)
        if done == 0:
            return None
        w, m, v, loss = self.states[done]
        return done, list(w), list(m), list(v), loss

    def keep(
        self, epochs: int, w: list[np.ndarray], m: list[np.ndarray], v: list[np.ndarray], loss: float
    ) -> None:
        # the steps make new arrays (none is written in place): the lists' arrays can be kept
        self.states[epochs] = (list(w), list(m), list(v), loss)


#: Trainings kept per process (:class:`_Run`), the oldest dropped first.
_RUNS_KEPT = 8
_RUNS: dict[tuple[Any, ...], _Run] = {}


def _run_key(
    x: np.ndarray, y: np.ndarray, n_actions: int, lr: float, weights: list[np.ndarray]
) -> tuple[Any, ...]:
    """What a training's path depends on: the data, the rate, the start."""
    h = hashlib.blake2b(digest_size=16)
    for a in (x, y, *weights):
        h.update(np.ascontiguousarray(a).tobytes())
        h.update(str(a.shape).encode())
    return (h.hexdigest(), int(n_actions), float(lr))


def _adam_step(
    weights: list[np.ndarray],
    m: list[np.ndarray],
    v: list[np.ndarray],
    t: int,
    x: np.ndarray,
    y: np.ndarray,
    lr: float,
    b1: float,
    b2: float,
    eps: float,
) -> float:
    """One full-batch Adam step (Kingma and Ba 2015) in place; returns the loss before it."""
    loss, grads = mlp_loss_and_gradients(tuple(weights), x, y)
    for i, g in enumerate(grads):
        m[i] = b1 * m[i] + (1 - b1) * g
        v[i] = b2 * v[i] + (1 - b2) * g * g
        mh = m[i] / (1 - b1**t)
        vh = v[i] / (1 - b2**t)
        weights[i] = weights[i] - lr * mh / (np.sqrt(vh) + eps)
    return loss


def _one_blas_thread() -> contextlib.AbstractContextManager[object]:
    """BLAS on one thread while the network trains: its matrices are small, and a
    reproduction runs one process per core (threads of several processes spinning on
    the same cores made a 200-epoch fit 15 times slower here). Without threadpoolctl
    (not a core dependency) BLAS keeps its own setting; the result is the same."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with the test extra
        return contextlib.nullcontext()
    return threadpool_limits(1)


# ===================================================================== the policy
@dataclass(frozen=True)
class ClonedPolicy:
    """A behaviour-cloning policy from positions to the learner's actions.

    Attributes
    ----------
    kind:
        ``"knn"`` or ``"mlp"``.
    points, labels:
        The cloned state-action pairs ``(N, d)`` and ``(N,)`` (:func:`clone_labels`).
    k:
        The neighbours of ``"knn"`` (0 for ``"mlp"``).
    n_actions:
        ``A``, the learner's actions.
    scale:
        ``"mlp"``: coordinate ``i`` of a position is divided by ``scale[i]`` (the arena's
        half side along that axis, ``world.half_sizes``); one number divides every axis.
    weights:
        ``"mlp"``: ``(w1, b1, w2, b2, w3, b3)`` (empty for ``"knn"``).
    train_loss:
        ``"mlp"``: the last epoch's mean cross-entropy (nan for ``"knn"``).
    """

    kind: CloningKind
    points: np.ndarray
    labels: np.ndarray
    k: int = 0
    n_actions: int = 8
    scale: float | np.ndarray = 1.0
    weights: tuple[np.ndarray, ...] = field(default=(), repr=False)
    train_loss: float = math.nan

    def params(self) -> PolicyParams:
        """The policy as the compiled episode loop takes it."""
        one = np.zeros((1, 1))
        w = self.weights if self.kind == "mlp" else (one, one[0], one, one[0], one, one[0])
        return PolicyParams(
            kind=0 if self.kind == "knn" else 1,
            points=np.ascontiguousarray(self.points, dtype=np.float64),
            labels=np.ascontiguousarray(self.labels, dtype=np.int64),
            k=int(self.k),
            n_actions=int(self.n_actions),
            scale=np.ascontiguousarray(
                np.broadcast_to(np.asarray(self.scale, dtype=np.float64), (self.points.shape[1],))
            ),
            w1=np.ascontiguousarray(w[0], dtype=np.float64),
            b1=np.ascontiguousarray(w[1], dtype=np.float64),
            w2=np.ascontiguousarray(w[2], dtype=np.float64),
            b2=np.ascontiguousarray(w[3], dtype=np.float64),
            w3=np.ascontiguousarray(w[4], dtype=np.float64),
            b3=np.ascontiguousarray(w[5], dtype=np.float64),
        )

    def act(self, positions: np.ndarray) -> np.ndarray:
        """The policy's action at each of ``positions`` ``(n, d)`` (the readable numpy
        version of the compiled loop's choice, the same bits)."""
        x = np.atleast_2d(np.asarray(positions, dtype=float))
        return np.array([_action(self, p) for p in x], dtype=np.int64)

    def evaluate(
        self,
        expert: object,
        config: Config,
        starts: np.ndarray,
        *,
        method: Literal["fast", "reference"] = "fast",
        directions: np.ndarray | None = None,
    ) -> EvaluationResult:
        """Greedy runs of the policy from ``starts`` in ``config``'s world with ``expert``'s
        speeds and costs (an :class:`~dbnoil.learner.oil.EvaluationResult` with ``table="bc"``).

        ``directions`` are where the learner's actions move it (its actuators:
        ``learner.action_rotation`` turns them, ``learner.current`` is added to every step);
        the policy's labels keep the unrotated names, as the demonstrations were labelled.
        """
        starts = np.asarray(starts, dtype=float)
        d = self.points.shape[1]
        if starts.ndim != 2 or starts.shape[1] != d or not np.all(np.isfinite(starts)):
            raise DataFormatError(f"starts must be an (n, {d}) array of finite positions")
        lc = config.learner
        costs = CostModel.from_expert(
            expert,  # type: ignore[arg-type]
            activation=lc.activation,
            kind=lc.abnormality,
            scale=lc.cost_scale,
            reading=lc.state_cost,
        ).tables()
        if directions is None:  # the learner's actuators and its world's current
            directions = actuator_directions(config.world.dim, lc.action_rotation)
        world = world_params(config.world, directions, lc.current)
        params = self.params()
        trajs, acts, outs, nacts, mean_costs = [], [], [], [], []
        for s in starts:
            out = new_buffers(s, world.max_steps)
            if method == "fast":
                from dbnoil._kernels.cloning import run_policy_episode

                outcome, n = run_policy_episode(world, costs, params, out)
            elif method == "reference":
                outcome, n = reference_policy_episode(world, costs, self, out)
            else:
                raise ConfigError(f"method must be 'fast' or 'reference', got {method!r}")
            trajs.append(out.positions[: n + 1].copy())
            acts.append(out.actions[:n].copy())
            outs.append(OUTCOME_NAMES[int(outcome)])
            nacts.append(int(n))
            mean_costs.append(out.costs[:n].mean(axis=0) if n else np.full(3, np.nan))
        return EvaluationResult(
            starts=starts,
            trajectories=trajs,
            actions=acts,
            outcomes=np.array(outs, dtype=object),
            n_actions=np.array(nacts, dtype=np.int64),
            costs=np.array(mean_costs).reshape(-1, 3),
            table="bc",
        )


def _knn(policy: ClonedPolicy, x: np.ndarray) -> int:
    diff = policy.points - x
    dd = np.zeros(policy.points.shape[0])
    for i in range(x.shape[0]):  # the kernel's order of additions
        dd = dd + diff[:, i] * diff[:, i]
    k = min(policy.k, dd.size)
    order = np.argsort(dd, kind="stable")[:k]
    labels = policy.labels[order]
    votes = np.bincount(labels, minlength=policy.n_actions)
    top = votes.max()
    return int(next(lab for lab in labels if votes[lab] == top))


def _mlp(policy: ClonedPolicy, x: np.ndarray) -> int:
    w1, b1, w2, b2, w3, b3 = policy.weights
    u = x / policy.scale
    h = b1.copy()
    for i in range(u.shape[0]):  # the kernel's order of additions
        h = h + u[i] * w1[i]
    h = np.maximum(h, 0.0)
    h2 = b2.copy()
    for i in range(h.shape[0]):
        h2 = h2 + h[i] * w2[i]
    h2 = np.maximum(h2, 0.0)
    logits = b3.copy()
    for i in range(h2.shape[0]):
        logits = logits + h2[i] * w3[i]
    return int(np.argmax(logits))


def _action(policy: ClonedPolicy, x: np.ndarray) -> int:
    return _knn(policy, x) if policy.kind == "knn" else _mlp(policy, x)


def reference_policy_episode(
    world: WorldParams, costs: CostTables, policy: ClonedPolicy, out: EpisodeBuffers
) -> tuple[int, int]:
    """:func:`dbnoil._kernels.cloning.run_policy_episode` written plainly in numpy.

    Per step: ``m`` the activated cluster (eq. (5)), ``a`` the policy's action at the
    position, ``v = Psi_m A[a]``, ``x' = x + dt v`` and the stop rule, then the costs of
    eqs. (4), (6), (7) as the learner's episode computes them.
    """
    d = out.positions.shape[1]
    D = costs.dynamics.shape[0]
    gs = np.zeros(D)
    x = out.positions[0].copy()
    gs[:d] = x
    outcome = RUNNING
    t = 0
    while t < world.max_steps:
        m = int(np.argmin(feature_order_sums(gs, costs.centers)))
        a = _action(policy, x)
        v = float(costs.speeds[m]) * world.directions[a] + world.current
        new = x + world.dt * v
        outcome = classify_code(new, t + 1, world)
        out.actions[t] = a
        out.costs[t] = reference_step_costs(costs, gs, m, v, new)
        out.rewards[t] = 0.0
        out.states[t] = -1
        out.clusters[t] = m
        out.positions[t + 1] = new
        t += 1
        x = new
        gs[:d] = new
        if D >= 2 * d:
            gs[d : 2 * d] = v
        if outcome != RUNNING:
            break
    return (LOST if outcome == RUNNING else outcome), t


def fit_cloned_policy(
    demos: Demonstrations | list[np.ndarray],
    config: Config | None = None,
    *,
    kind: CloningKind = "knn",
    k: int = 5,
    width: int = 32,
    epochs: int = 200,
    learning_rate: float = 0.01,
    seed: SeedLike = None,
) -> ClonedPolicy:
    """Clone the demonstrations into a policy over the learner's actions.

    Parameters
    ----------
    demos:
        The teacher's demonstrations (:func:`clone_labels`).
    config:
        The world (its dimension and half side); ``Config()`` by default.
    kind:
        ``"knn"`` (``k`` neighbours) or ``"mlp"`` (a ReLU network of two hidden layers
        of ``width`` units, ``epochs`` full-batch Adam steps at ``learning_rate``,
        initialised from ``seed``).

    Returns
    -------
    ClonedPolicy

    Raises
    ------
    ConfigError
        An unknown kind, or a ``k``, ``width``, ``epochs`` or ``learning_rate`` out of range.
    DataFormatError
        Demonstrations with no motion (:func:`clone_labels`).

    Examples
    --------
    >>> import dbnoil
    >>> from dbnoil.baselines.cloning import fit_cloned_policy
    >>> demos = dbnoil.simulate_demonstrations(20, seed=1)
    >>> policy = fit_cloned_policy(demos, kind="knn", k=5)
    >>> policy.act([[15.0, 0.0], [0.0, -15.0]]).tolist()   # west, then north: toward the goal
    [4, 2]
    >>> net = fit_cloned_policy(demos, kind="mlp", width=16, epochs=300, seed=0)
    >>> net.act([[15.0, 0.0], [0.0, -15.0]]).tolist()
    [4, 2]
    """
    cfg = Config() if config is None else config
    if kind not in CLONING_KINDS:
        raise ConfigError(f"kind must be one of {list(CLONING_KINDS)}, got {kind!r}")
    dirs = unit_directions(cfg.world.dim)
    points, labels = clone_labels(demos, dirs)
    if kind == "knn":
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= 10_000:
            raise ConfigError(f"k must be an integer in [1, 10000], got {k!r}")
        return ClonedPolicy("knn", readonly(points), readonly(labels), int(k), int(dirs.shape[0]))
    for name, v, hi in (("width", width, 4096), ("epochs", epochs, 100_000)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= hi:
            raise ConfigError(f"{name} must be an integer in [1, {hi}], got {v!r}")
    if not (isinstance(learning_rate, (int, float)) and 0 < learning_rate <= 1):
        raise ConfigError(f"learning_rate must lie in (0, 1], got {learning_rate!r}")
    scale = readonly(np.array(cfg.world.half_sizes, dtype=np.float64))
    weights, loss = _train_mlp(
        points / scale,
        labels,
        int(dirs.shape[0]),
        int(width),
        int(epochs),
        float(learning_rate),
        as_generator(seed),
    )
    return ClonedPolicy(
        "mlp",
        readonly(points),
        readonly(labels),
        0,
        int(dirs.shape[0]),
        scale,
        tuple(readonly(w) for w in weights),
        loss,
    )
