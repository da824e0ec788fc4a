"""Compile dbnoil's numba kernels into their on-disk cache before the tests run.

``python tests/warm_kernels.py learner|inference`` runs small real workloads that call
every compiled kernel with the argument types the package uses, so that numba writes
them to ``dbnoil/__pycache__`` once. ``tests/conftest.py`` runs both halves side by side
at the start of an xdist session on a fresh checkout: otherwise each worker, each
notebook kernel and each CLI subprocess compiles the same kernels again (about 45 s of
a cold run on two cores). With the cache warm it only loads them (about a second).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's dbnoil, whose __pycache__ is warmed


def learner() -> None:
    """The episode loop (training, greedy tests, diagnostics), GNG for Q*, GNG-U."""
    from dbnoil.config import Config
    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.expert.gng import GNGU
    from dbnoil.learner.oil import OILLearner

    expert = ExpertDBN.load(REPO / "models" / "expert_default.npz")
    lrn = OILLearner(expert, Config(), seed=0)
    lrn.learn(3)
    lrn.build_qstar(seed=0)
    lrn.evaluate(n_starts=2, seed=0, table="qstar", diagnostics=True)
    lrn.evaluate(n_starts=2, seed=0)
    lrn.predict(np.array([15.0, 3.0, 0.0, 0.0]))
    # the environments' step rule, eq. (5) and the imitation reward, stepped from Python
    from dbnoil.learner.environment import LearnerActionsEnv
    from dbnoil.learner.wrappers import ImitationReward
    from dbnoil.world.environment import GoalTrackingEnv

    env = ImitationReward(GoalTrackingEnv(), expert)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    discrete = LearnerActionsEnv(expert)
    discrete.reset(seed=0)
    discrete.step(0)
    discrete.activated_cluster()
    X = np.random.default_rng(0).normal(size=(50, 4))
    GNGU(max_nodes=5, utility_k=3.0, passes=1, seed=0).fit(X)


def inference() -> None:
    """The sequence recursions (filter, smoother, Viterbi), the MJPF and the metrics."""
    import dbnoil
    from dbnoil.evaluation.metrics import cdist, sspd, sted
    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.expert.mjpf import markov_jump_particle_filter

    expert = ExpertDBN.load(REPO / "models" / "expert_default.npz")
    demos = dbnoil.simulate_demonstrations(2, seed=0)
    nff = dbnoil.NullForceFilter.from_config(dbnoil.Config(), dt=expert.dt)
    gs = nff.filter(demos).split("generalized_states")[0]
    positions = demos.positions[0]
    expert.filter_clusters(gs)
    expert.smooth_clusters(gs)
    expert.most_likely_clusters(gs)
    expert.log_likelihood(gs)
    markov_jump_particle_filter(expert, positions, n_particles=10, seed=0)
    a, b = gs[:, :2], gs[::2, :2]
    sspd(a, b)
    sted(a, b)
    cdist([a, b], [b], "sspd")
    cdist([a, b], [b], "sted")


if __name__ == "__main__":
    {"learner": learner, "inference": inference}[sys.argv[1]]()
