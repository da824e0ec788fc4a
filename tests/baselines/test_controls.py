"""IRL's two controls: a constant step cost and potential-based distance shaping.

Their rewards on a goal-reaching and a wandering path, against closed forms: the step
cost's return is a geometric sum, the shaping's telescopes to ``gamma^T phi(s_T) -
phi(s_0)`` (Ng et al. 1999) plus the discounted goal bonus; the compiled kernel's step
reward equals the numpy reference's on every step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbnoil._kernels import episode as kernel
from dbnoil.baselines.methods import (
    CONTROLS,
    METHODS,
    make_learner,
    shaping_reward,
    step_cost_reward,
)
from dbnoil.config import Config
from dbnoil.errors import ConfigError
from dbnoil.learner.oil import OILLearner
from dbnoil.learner.rewards import RewardSpec, step_reward
from dbnoil.world.actions import LOST, OUTSIDE, RUNNING, SUCCESS
from dbnoil.world.arena import world_params

GAMMA = 0.9


def _config(gamma: float = GAMMA) -> Config:
    return Config().with_updates(learner={"gamma": gamma})


def _goal_path(cfg: Config, start: tuple[float, float], step: float) -> np.ndarray:
    """Straight at the goal in steps of ``step`` until inside the goal disk."""
    goal = np.asarray(cfg.world.goal, dtype=float)
    x = np.asarray(start, dtype=float)
    pts = [x.copy()]
    while np.linalg.norm(x - goal) > cfg.world.goal_radius:
        d = goal - x
        x = x + step * d / np.linalg.norm(d)
        pts.append(x.copy())
    return np.array(pts)


def _wander_path(start: tuple[float, float], n: int) -> np.ndarray:
    """Back and forth along x around ``start``, never nearer the goal than it began."""
    x0 = np.asarray(start, dtype=float)
    return np.array([x0 + np.array([0.5 * (t % 2), 0.0]) for t in range(n + 1)])


def _rewards(reward: RewardSpec, path: np.ndarray, outcome: int, cfg: Config) -> np.ndarray:
    """Every step's reward by the reference and, checked equal, by the compiled kernel."""
    world = world_params(cfg.world)
    params = reward.params()
    out = []
    costs = np.zeros(3)
    for t in range(len(path) - 1):
        o = outcome if t == len(path) - 2 else RUNNING
        ref = step_reward(params, costs, 2, o, path[t], path[t + 1], 1.0, world)
        fast = kernel.step_reward(params, costs, 2, o, path[t], path[t + 1], 1.0, world)
        assert math.isclose(ref, fast, rel_tol=1e-12, abs_tol=1e-12)
        out.append(ref)
    return np.array(out)


def _discounted(r: np.ndarray, gamma: float) -> float:
    return float(sum(gamma**t * v for t, v in enumerate(r)))


def test_step_cost_pays_one_per_step_and_nothing_on_the_goal_step() -> None:
    cfg = _config()
    spec = step_cost_reward(cfg)
    assert spec.kind == "sparse" and spec.update == "q_learning"
    goal = _goal_path(cfg, (12.0, 5.0), 1.0)
    wander = _wander_path((12.0, 5.0), 40)
    rg = _rewards(spec, goal, SUCCESS, cfg)
    rw = _rewards(spec, wander, LOST, cfg)
    np.testing.assert_array_equal(rg[:-1], -1.0)
    assert rg[-1] == 0.0
    np.testing.assert_array_equal(rw, -1.0)
    T = len(goal) - 1
    # the return of a path of T steps that ends at the goal: -(1 - gamma^(T-1)) / (1 - gamma)
    assert math.isclose(_discounted(rg, GAMMA), -(1 - GAMMA ** (T - 1)) / (1 - GAMMA))
    assert _discounted(rg, GAMMA) > _discounted(rw, GAMMA)
    # leaving the arena costs what paying every step's cost forever would
    out = _rewards(spec, np.array([[24.0, 0.0], [26.0, 0.0]]), OUTSIDE, cfg)
    assert math.isclose(out[0], -1.0 / (1.0 - GAMMA))


@pytest.mark.parametrize("gamma", [0.3, 0.9, 0.95, 1.0])
def test_shaping_telescopes_to_the_potentials_of_the_ends(gamma: float) -> None:
    cfg = _config(gamma)
    spec = shaping_reward(cfg)
    assert (spec.kind, spec.discount, spec.unit) == ("potential", gamma, cfg.world.dt * 2.0)
    w = cfg.world

    def phi(x: np.ndarray) -> float:
        return -(math.dist(x, w.goal) - w.goal_radius) / spec.unit

    bonus = cfg.experiment.sparse_success
    for path, outcome in (
        (_goal_path(cfg, (12.0, 5.0), 1.0), SUCCESS),
        (_goal_path(cfg, (-3.0, -15.0), 0.7), SUCCESS),
        (_wander_path((12.0, 5.0), 30), LOST),
    ):
        r = _rewards(spec, path, outcome, cfg)
        T = len(path) - 1
        end = bonus if outcome == SUCCESS else 0.0
        want = gamma**T * phi(path[-1]) - phi(path[0]) + gamma ** (T - 1) * end
        assert math.isclose(_discounted(r, gamma), want, rel_tol=1e-9, abs_tol=1e-9)


def test_shaping_rewards_heading_for_the_goal_over_wandering() -> None:
    cfg = _config(0.95)
    spec = shaping_reward(cfg)
    goal = _goal_path(cfg, (12.0, 5.0), 1.0)
    wander = _wander_path((12.0, 5.0), len(goal) - 1)
    rg = _rewards(spec, goal, SUCCESS, cfg)
    rw = _rewards(spec, wander, RUNNING, cfg)
    # a step straight at the goal at the teacher's cruise step earns about gamma
    assert np.all(rg[:-1] > 0.9)
    assert _discounted(rg, 0.95) > _discounted(rw, 0.95) + 5
    # with gamma = 1 the shaping is the plain decrease of the distance: away is negative
    flat = shaping_reward(_config(1.0))
    away = _rewards(flat, np.array([[5.0, 0.0], [6.0, 0.0]]), RUNNING, cfg)
    assert away[0] == pytest.approx(-1.0 / flat.unit)
    # on the goal's rim the potential is zero: a step along it earns nothing
    rim = cfg.world.goal_radius
    along = _rewards(flat, np.array([[rim, 0.0], [0.0, rim]]), RUNNING, cfg)
    assert along[0] == pytest.approx(0.0, abs=1e-12)


def test_controls_are_methods_of_the_reproduction_not_of_the_claims(expert) -> None:
    assert CONTROLS == ("Step-cost", "Shaping")
    assert not set(CONTROLS) & set(METHODS)
    cfg = Config()
    for name, kind in (("Step-cost", "sparse"), ("Shaping", "potential")):
        lrn = make_learner(name, expert, cfg, seed=0, hyper={"gamma": 0.6, "eta": 0.3})  # type: ignore[arg-type]
        assert lrn.reward.kind == kind and lrn.reward.name == name
        assert lrn.config.learner.gamma == 0.6
        # the reward's discount (the shaping) and exit cost follow the tuned gamma
        if name == "Shaping":
            assert lrn.reward.discount == 0.6
        else:
            assert lrn.reward.outcome_rewards[3] == pytest.approx(-1.0 / 0.4)
        lrn.learn(3)
        assert np.all(np.isfinite(lrn.q_table))


def test_a_shaping_learner_round_trips_through_its_file(expert, tmp_path) -> None:
    lrn = make_learner("Shaping", expert, Config(), seed=1, hyper={"gamma": 0.8, "eta": 0.3})
    lrn.learn(5)
    lrn.save(tmp_path / "shaping.npz")
    back = OILLearner.load(tmp_path / "shaping.npz")
    assert back.reward == lrn.reward
    np.testing.assert_array_equal(back.q_table, lrn.q_table)
    # the other kinds keep the layout they always had: no discount or unit key
    assert "discount" not in RewardSpec(kind="sparse", update="q_learning").to_dict()


def test_the_potential_reward_refuses_what_it_cannot_be() -> None:
    with pytest.raises(ConfigError, match="probabilistic"):
        RewardSpec(kind="potential", update="probabilistic")
    with pytest.raises(ConfigError, match="discount"):
        RewardSpec(kind="potential", update="q_learning", discount=1.5)
    with pytest.raises(ConfigError, match="unit"):
        RewardSpec(kind="potential", update="q_learning", unit=0.0)
    with pytest.raises(ConfigError, match="belong to the 'potential' reward"):
        RewardSpec(kind="distance", update="q_learning", discount=0.5)
