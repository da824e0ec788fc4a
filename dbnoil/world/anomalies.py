"""The simulated teacher with an injected abnormality at a known step: a push, a stop, a
reversal.

Ground truth for the explanations of abnormal situations (:mod:`dbnoil.expert.explain`):
the teacher of :func:`dbnoil.world.teacher.teacher_trajectory` (Euler steps of its field
``G``, motion and odometry noise, the stop rule of :func:`dbnoil.world.arena.classify`),
except from the sample ``onset`` on:

``"push"``
    ``x_onset`` is displaced by ``magnitude`` units perpendicular to the teacher's
    heading (to its left), then the teacher goes on from there.
``"stop"``
    The teacher stands still for ``duration`` steps (``x_onset = .. = x_{onset +
    duration - 1} = x_{onset - 1}``), then goes on.
``"reversal"``
    For ``duration`` steps the teacher moves against its field, ``x_{k+1} = x_k - dt
    G(x_k)``, then goes on.

Every step outside the perturbation is the teacher's own, its noise drawn from ``rng``
the same way (one motion draw per step, then the odometry of every sample).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dbnoil._core.seeding import SeedLike, as_generator
from dbnoil._core.validation import finite_number, int_at_least
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.world.arena import classify, validate_start
from dbnoil.world.teacher import force_field

__all__ = ["ANOMALY_KINDS", "AnomalousTrajectory", "AnomalyKind", "anomalous_trajectory"]

AnomalyKind = Literal["push", "stop", "reversal"]
#: The injected abnormalities.
ANOMALY_KINDS: tuple[str, ...] = ("push", "stop", "reversal")


@dataclass(frozen=True, eq=False)
class AnomalousTrajectory:
    """One run of the teacher with an injected abnormality.

    Attributes
    ----------
    true_positions, positions, times:
        As :class:`~dbnoil.world.teacher.TeacherTrajectory`'s: ``(K + 1, d)``, ``(K + 1, d)``
        and ``(K + 1,)``.
    kind:
        ``"push"``, ``"stop"`` or ``"reversal"``.
    onset:
        The first abnormal sample (``true_positions[onset]`` is the first position the
        abnormality made).
    duration:
        How many samples it lasts (1 for a push).
    outcome:
        How the run ended (:func:`dbnoil.world.arena.classify`).
    """

    true_positions: np.ndarray
    positions: np.ndarray
    times: np.ndarray
    kind: str
    onset: int
    duration: int
    outcome: str

    def __len__(self) -> int:
        return len(self.times)


def anomalous_trajectory(
    start: Any,
    kind: AnomalyKind,
    onset: int,
    config: Config | None = None,
    rng: SeedLike = None,
    *,
    magnitude: float = 3.0,
    duration: int = 3,
) -> AnomalousTrajectory:
    """Run the teacher from ``start`` with the abnormality ``kind`` at sample ``onset``.

    Parameters
    ----------
    start:
        The start, inside the arena.
    kind:
        ``"push"``, ``"stop"`` or ``"reversal"`` (see the module docstring).
    onset:
        The first abnormal sample, ``>= 2`` (the run must last that long: a
        :class:`~dbnoil.errors.ConfigError` otherwise).
    config:
        The world and the teacher (``Config()`` by default).
    rng:
        Seed or Generator of the noise.
    magnitude:
        The push's displacement (units).
    duration:
        Steps of a stop or a reversal, ``>= 1``.

    Returns
    -------
    AnomalousTrajectory
        Arrays are read-only.

    Examples
    --------
    >>> run = anomalous_trajectory([10.0, 0.0], "stop", onset=4, rng=0)
    >>> run.kind, run.onset, bool((run.true_positions[4:7] == run.true_positions[3]).all())
    ('stop', 4, True)
    >>> push = anomalous_trajectory([10.0, 0.0], "push", onset=4, rng=0)
    >>> step = push.true_positions[4] - push.true_positions[3]
    >>> bool(abs(step[1]) > 2.5)  # heading -x: pushed 3 units along y
    True
    """
    if kind not in ANOMALY_KINDS:
        raise ConfigError(f"kind must be one of {ANOMALY_KINDS}, got {kind!r}")
    onset = int_at_least("onset", onset, 2)
    duration = 1 if kind == "push" else int_at_least("duration", duration, 1)
    magnitude = finite_number("magnitude", magnitude, positive=True)
    config = Config() if config is None else config
    if not isinstance(config, Config):
        raise ConfigError(f"config must be a Config or None, got {type(config).__name__}")
    world, teacher = config.world, config.teacher
    x = validate_start(start, world)
    gen = as_generator(rng)
    goal = np.asarray(world.goal, dtype=np.float64)
    dt = world.dt

    def field(p: np.ndarray) -> np.ndarray:
        return force_field(
            p, goal, teacher.beta, teacher.lam, teacher.psi, teacher.swirl,
            obstacles=world.obstacles, margin=teacher.obstacle_margin,
        )  # fmt: skip

    points = [x]
    outcome: str | None = None
    k = 0
    while outcome is None:
        v = field(x)
        if k + 1 == onset and kind == "push":
            heading = v / max(float(np.linalg.norm(v)), 1e-12)
            left = np.array([-heading[1], heading[0]]) if x.shape[0] == 2 else np.roll(heading, 1)
            x = x + dt * v + magnitude * left
        elif onset <= k + 1 < onset + duration and kind == "stop":
            x = x.copy()
        elif onset <= k + 1 < onset + duration and kind == "reversal":
            x = x - dt * v
        else:
            x = x + dt * v
            if teacher.motion_noise > 0:
                x = x + gen.normal(0.0, teacher.motion_noise, size=x.shape[0])
        k += 1
        points.append(x)
        outcome = classify(x, k, world)
    if k < onset + duration:
        raise ConfigError(
            f"the run from {np.asarray(start).tolist()} ended after {k} steps, before the "
            f"abnormality (samples {onset} .. {onset + duration - 1}) was over: start farther "
            "from the goal or inject it earlier"
        )
    true = np.array(points, dtype=np.float64)
    observed = true.copy()
    if teacher.odometry_noise > 0:
        observed = true + gen.normal(0.0, teacher.odometry_noise, size=true.shape)
    times = np.arange(len(true), dtype=np.float64) * dt
    for arr in (true, observed, times):
        arr.setflags(write=False)
    return AnomalousTrajectory(true, observed, times, kind, onset, duration, outcome)
