"""Demonstrations as a Minari dataset of the goal-tracking environment, and back.

Minari is Gymnasium's format for offline RL data sets. :func:`to_minari` writes one
episode per demonstration in the terms of :class:`~dbnoil.world.environment.GoalTrackingEnv`
of a world (the expert's, or the paper's arena): observations are the generalized states
``[x_t, v_{t-1}]`` (``v_{-1} = 0``, as the environment starts), actions the velocity
commands ``(x_{t+1} - x_t) / (dt * max_speed)`` (float32, clipped to ``[-1, 1]``, as the
environment clips them), rewards the environment's task reward (``+1`` on reaching a goal,
``-1`` on leaving the arena, else 0). The environment's stop rule
(:func:`~dbnoil.world.arena.classify`) is applied along each recorded path: an episode ends
(terminated) at the first sample in a goal disk or outside the arena, or is truncated at
the time limit or at the track's end; samples after that point are not part of it.
:func:`from_minari` reads the positions back from the observations (exactly; the clipped
actions are not needed). Minari is
optional (``pip install minari h5py``) and imported only here, when called.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from gymnasium import spaces

from dbnoil.config import WorldConfig
from dbnoil.data.demonstrations import Demonstrations
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.world.arena import _as_world, classify

__all__ = ["from_minari", "to_minari"]


def _minari() -> Any:
    try:
        import minari
        from minari.data_collector.episode_buffer import EpisodeBuffer
    except ImportError:
        raise ConfigError("Minari is not installed: pip install minari h5py") from None
    return minari, EpisodeBuffer


def to_minari(
    demos: Demonstrations,
    dataset_id: str,
    world: Any = None,
    *,
    author: str | None = None,
    description: str | None = None,
) -> Any:
    """Write ``demos`` as the Minari dataset ``dataset_id`` (``"namespace/name-v0"``).

    Parameters
    ----------
    demos:
        Uniformly sampled demonstrations (``demos.dt`` must be the world's ``dt``).
    dataset_id:
        Minari's id; the dataset goes where Minari keeps them (``MINARI_DATASETS_PATH``).
    world:
        A :class:`~dbnoil.config.WorldConfig`, a :class:`~dbnoil.config.Config`, an expert
        (its own world) or None (the paper's arena), as
        :class:`~dbnoil.world.environment.GoalTrackingEnv` takes it.
    author, description:
        Recorded in the dataset.

    Returns
    -------
    minari.MinariDataset

    Raises
    ------
    DataFormatError
        If the demonstrations' dimension or ``dt`` is not the world's.
    ConfigError
        If Minari is not installed.
    """
    minari, EpisodeBuffer = _minari()
    w: WorldConfig = _as_world(world)
    if demos.dim != w.dim:
        raise DataFormatError(f"the demonstrations are {demos.dim}-D, the world {w.dim}-D")
    if abs(demos.dt - w.dt) > 1e-9 * max(demos.dt, w.dt):
        raise DataFormatError(f"the demonstrations' dt {demos.dt:g} s is not the world's {w.dt:g} s")
    d = w.dim
    buffers = []
    for i, z in enumerate(demos.positions):
        z = np.asarray(z, dtype=np.float64)
        outcome = None
        for k in range(1, len(z)):  # the environment's stop rule along the recorded path
            outcome = classify(z[k], k, w)
            if outcome is not None:
                z = z[: k + 1]  # the rest is no longer an episode of this environment
                break
        v = np.diff(z, axis=0) / w.dt
        obs = np.hstack([z, np.vstack([np.zeros((1, d)), v])])
        actions = np.clip(v / w.max_speed, -1.0, 1.0).astype(np.float32)
        n = len(v)
        rewards = np.zeros(n)
        rewards[-1] = {"success": 1.0, "outside": -1.0, "collision": -1.0}.get(outcome or "", 0.0)
        ends = outcome in ("success", "outside", "collision")
        term = np.zeros(n, dtype=bool)
        trunc = np.zeros(n, dtype=bool)
        (term if ends else trunc)[-1] = True
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations=obs,
                actions=actions,
                rewards=rewards,
                terminations=term,
                truncations=trunc,
            )
        )
    reach = w.half_sizes + w.max_speed * w.dt
    center = np.asarray(w.arena_center, dtype=np.float64)
    obs_space = spaces.Box(
        np.concatenate([center - reach, np.full(d, -np.inf)]),
        np.concatenate([center + reach, np.full(d, np.inf)]),
        dtype=np.float64,
    )
    with warnings.catch_warnings():
        # Minari's advice on optional metadata (permalink, e-mail, eval env), not the data's
        warnings.filterwarnings("ignore", category=UserWarning, module=r"minari\.")
        return minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            observation_space=obs_space,
            action_space=spaces.Box(-1.0, 1.0, shape=(d,), dtype=np.float32),
            algorithm_name="recorded demonstrations (dbnoil)",
            author=author,
            description=description
            or f"{len(demos)} demonstrations in dbnoil's goal-tracking world (dt {w.dt:g} s)",
        )


def from_minari(dataset: Any, dt: float) -> Demonstrations:
    """Demonstrations from a dataset :func:`to_minari` wrote (``dataset`` or its id).

    The positions are the observations' first half; times are ``k * dt``; ids are the
    episodes' ids.
    """
    minari, _ = _minari()
    ds = minari.load_dataset(dataset) if isinstance(dataset, str) else dataset
    positions, ids = [], []
    for ep in ds.iterate_episodes():
        obs = np.asarray(ep.observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] % 2:
            raise DataFormatError(
                f"episode {ep.id}: observations of shape {obs.shape} are not generalized states"
            )
        positions.append(obs[:, : obs.shape[1] // 2])
        ids.append(int(ep.id))
    return Demonstrations.from_arrays(positions, dt=dt, ids=ids)
