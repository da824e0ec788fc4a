"""Maximum Entropy IRL on a grid (dbnoil.baselines.irl): the MDP, the paths, the two passes, learning."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

import dbnoil
from dbnoil.baselines.irl import (
    MOVES,
    GridMDP,
    IRLResult,
    backward_pass,
    demonstrations_to_cells,
    feasible_cells,
    forward_pass,
    irl_reward_spec,
    log_likelihood_gradient,
    maxent_irl,
    normalized_reward,
)
from dbnoil.config import Config, WorldConfig
from dbnoil.errors import ConfigError, DataFormatError, DbnoilError


# ------------------------------------------------------------------ helpers
def straight_path(mdp: GridMDP, start: int, goal: int) -> np.ndarray:
    """A shortest (Chebyshev) path along the straight line, start and goal included."""
    gy = mdp.shape[1]
    (ax, ay), (bx, by) = divmod(start, gy), divmod(goal, gy)
    n = max(abs(bx - ax), abs(by - ay))
    k = np.arange(n + 1)
    xs = np.floor(ax + (bx - ax) * k / max(n, 1) + 0.5).astype(int)
    ys = np.floor(ay + (by - ay) * k / max(n, 1) + 0.5).astype(int)
    return xs * gy + ys


def enumerate_paths(mdp: GridMDP, s0: int, horizon: int) -> list[list[int]]:
    """Every path from s0 that ends at its first goal cell within horizon moves."""
    out: list[list[int]] = []

    def rec(path: list[int]) -> None:
        s = path[-1]
        if mdp.goal_mask[s]:
            out.append(path)
            return
        if len(path) - 1 == horizon:
            return
        for a in np.flatnonzero(mdp.valid[s]):
            rec([*path, int(mdp.next_state[s, a])])

    rec([s0])
    return out


def reference_values(mdp: GridMDP, r: np.ndarray, horizon: int) -> np.ndarray:
    """The backward pass written cell by cell with scipy.special.logsumexp."""
    v = np.full((horizon + 1, mdp.n_cells), -np.inf)
    for t in range(horizon, -1, -1):
        for s in range(mdp.n_cells):
            if mdp.goal_mask[s]:
                v[t, s] = r[s]
            elif t < horizon:
                nxt = [v[t + 1, mdp.next_state[s, a]] for a in np.flatnonzero(mdp.valid[s])]
                v[t, s] = r[s] + logsumexp(nxt) if nxt else -np.inf
    return v


def enumerate_fixed_paths(mdp: GridMDP, s0: int, horizon: int) -> list[list[int]]:
    """Every path of exactly horizon moves from s0 (an MDP with no goal cell)."""
    paths = [[s0]]
    for _ in range(horizon):
        paths = [
            [*p, int(mdp.next_state[p[-1], a])]
            for p in paths
            for a in np.flatnonzero(mdp.valid[p[-1]])
        ]
    return paths


def demonstrated(mdp: GridMDP, paths: list[np.ndarray]) -> np.ndarray:
    on = np.zeros(mdp.n_cells, dtype=bool)
    on[np.concatenate(paths)] = True
    return on


def chebyshev_to(mdp: GridMDP, mask: np.ndarray) -> np.ndarray:
    """Each cell's Chebyshev distance (in cells) to the nearest cell of ``mask``."""
    cx, cy = mdp.cell_coords(np.arange(mdp.n_cells))
    ox, oy = mdp.cell_coords(np.flatnonzero(mask))
    return np.min(np.maximum(np.abs(cx[:, None] - ox), np.abs(cy[:, None] - oy)), axis=1)


def model_visitation(res: IRLResult, reward: np.ndarray) -> np.ndarray:
    """Expected visits of the MaxEnt paths of ``reward``, recomputed from scratch."""
    _, policy = backward_pass(res.mdp, reward, res.horizon)
    return forward_pass(res.mdp, policy, res.start_distribution).sum(axis=0)


# The checks below look only at what the demonstrations determine: the raw
# reward (features @ theta) of feasible non-goal cells, differences of soft
# values between non-goal cells, path probabilities and visitations. They never
# look at IRLResult.reward of a goal cell, which is the top reward by convention
# (test_absorbing_goal_reward_is_set_by_convention). Each is run on a learned
# result and, in test_the_checks_fail_when_nothing_is_learned, on an unlearned
# one (iterations=0), where it must fail.
def check_visitation_matched(res: IRLResult, tol: float) -> None:
    """The learned reward's MaxEnt visitation matches the expert's within ``tol``."""
    visit = model_visitation(res, res.raw_reward)
    np.testing.assert_allclose(visit, res.expected_visitation, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(visit - res.expert_visitation)) < tol
    # the conventional reward changes no path probability: the same visitation
    np.testing.assert_allclose(model_visitation(res, res.reward), visit, rtol=1e-9, atol=1e-9)


def check_corner_learning(mdp: GridMDP, paths: list[np.ndarray], res: IRLResult) -> None:
    r = res.raw_reward
    inner = res.feasible & ~mdp.goal_mask
    on = demonstrated(mdp, paths)
    off = inner & ~on
    next_to_goal = chebyshev_to(mdp, mdp.goal_mask) == 1
    assert off.sum() > 10 and np.all(on[next_to_goal])
    # a learned per-step cost: every feasible non-goal cell's reward is negative
    assert np.all(r[inner] < 0)
    # demonstrated cells are rewarded more than the cells model paths could cross instead
    assert r[on & inner].mean() > r[off].mean() + 1.0
    # and so is every (demonstrated) neighbour of the goal
    assert r[next_to_goal].min() > r[off].mean() + 0.5
    # the best non-goal cell lies on a demonstrated path
    assert on[np.argmax(np.where(inner, r, -np.inf))]
    # the soft value (log of the sum over the remaining paths) rises along every
    # demonstrated path toward the goal ...
    for p in paths:
        assert np.all(np.diff(res.values[np.arange(len(p)), p]) > 0)
    # ... and, over the non-goal cells, V_0 = log Z is highest next to the goal
    assert next_to_goal[np.argmax(np.where(inner, res.values[0], -np.inf))]
    # each demonstrated path is among the most probable of its start
    for p in paths:
        assert r[p].sum() - res.values[0, p[0]] > math.log(0.05)


def check_centre_learning(mdp: GridMDP, paths: list[np.ndarray], res: IRLResult) -> None:
    r = res.raw_reward
    inner = res.feasible & ~mdp.goal_mask
    assert np.all(r[inner] < 0)
    # (V_0 is highest next to the goal here too, but with this short horizon it is
    # so even for theta = 0: not a check of learning, so not asserted)
    for p in paths:
        assert np.all(np.diff(res.values[np.arange(len(p)), p]) > 0)
        # a straight path to the centre is the model's most likely one by far
        assert math.exp(r[p].sum() - res.values[0, p[0]]) > 0.5


def check_teacher_learning(mdp: GridMDP, paths: list[np.ndarray], res: IRLResult) -> None:
    r = res.raw_reward
    inner = res.feasible & ~mdp.goal_mask
    centres = mdp.cell_centers()
    near = (np.hypot(*centres.T) <= 3.0) & ~mdp.goal_mask  # the goal's neighbours
    far = inner & (chebyshev_to(mdp, demonstrated(mdp, paths)) >= 2)
    assert near.sum() == 8 and far.sum() > 50
    assert np.all(r[inner] < 0)
    # non-goal cells next to the goal score more than cells far from every demonstration
    assert r[near].mean() > r[far].mean() + 0.2
    # log Z is highest next to the goal
    assert near[np.argmax(np.where(inner, res.values[0], -np.inf))]


def check_fixed_horizon_learning(res: IRLResult, goal: int) -> None:
    r = res.raw_reward
    # the goal is no terminal here: its reward is learned, and it is the highest by far
    assert r[goal] > np.max(np.delete(r, goal)) + 3.0
    assert res.expert_visitation[goal] > 6.0
    assert abs(res.expected_visitation[goal] - res.expert_visitation[goal]) < 0.03


@pytest.fixture(scope="module")
def corner_case() -> tuple[GridMDP, list[np.ndarray], IRLResult]:
    """9 x 9 cells, the goal in the top-right corner, straight shortest paths."""
    mdp = GridMDP(shape=(9, 9), cell=1.0, goal_cells=(80,))
    starts = [0, 4, 8, 36, 72, 24, 56, 2, 18]
    paths = [straight_path(mdp, s, 80) for s in starts]
    return mdp, paths, maxent_irl(mdp, paths, l2=1e-4, iterations=400)


@pytest.fixture(scope="module")
def centre_case() -> tuple[GridMDP, list[np.ndarray], IRLResult]:
    """7 x 7 cells, the goal in the centre, straight paths from the border."""
    mdp = GridMDP(shape=(7, 7), cell=1.0, goal_cells=(24,))
    starts = [0, 3, 6, 21, 27, 42, 45, 48]
    paths = [straight_path(mdp, s, 24) for s in starts]
    return mdp, paths, maxent_irl(mdp, paths, l2=1e-3)


#: the fixed-horizon known answer: the goal cell (5, 4), no terminal cell
FIXED_GOAL = 5 * 7 + 4


def fixed_horizon_paths(mdp: GridMDP, horizon: int) -> list[np.ndarray]:
    """Straight to FIXED_GOAL, then stay there until the horizon."""
    out = []
    for s in (0, 3, 6, 21, 42, 45, 48, 27, 14):
        p = straight_path(mdp, s, FIXED_GOAL)
        out.append(np.concatenate([p, np.full(horizon + 1 - len(p), FIXED_GOAL)]))
    return out


@pytest.fixture(scope="module")
def fixed_case() -> tuple[GridMDP, list[np.ndarray], IRLResult]:
    mdp = GridMDP(shape=(7, 7), cell=1.0, goal_cells=(), stay=True)
    paths = fixed_horizon_paths(mdp, 9)
    return mdp, paths, maxent_irl(mdp, paths, l2=1e-3)


@pytest.fixture(scope="module")
def teacher_case() -> tuple[GridMDP, list[np.ndarray], IRLResult]:
    demos = dbnoil.simulate_demonstrations(40, seed=0)
    mdp = GridMDP.from_world(Config().world, cell=2.0)
    paths = demonstrations_to_cells(demos, mdp)
    return mdp, paths, maxent_irl(mdp, paths)


# ------------------------------------------------------------------ the grid
@pytest.mark.parametrize("cell", [2.0, 1.0, 1.7, 3.0, 0.9])
def test_grid_index_agrees_with_the_episode_kernel(cell: float) -> None:
    world = WorldConfig()
    mdp = GridMDP.from_world(world, cell=cell)
    L = world.arena_half_size
    g = math.ceil(2 * L / cell - 1e-9)
    assert mdp.shape == (g, g)
    assert mdp.origin == (-L, -L)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1.2 * L, 1.2 * L, size=(500, 2))
    pts = np.vstack([pts, [[L, L], [-L, -L], [0.0, 0.0], [L, -L]]])
    got = mdp.cell_of(pts)
    try:
        from dbnoil._kernels.episode import cell_of as kernel_cell_of

        origin = np.asarray(mdp.origin, dtype=float)
        want = np.array([kernel_cell_of(x, y, origin, cell, g, g) for x, y in pts])
    except ImportError:  # pragma: no cover - numba missing: the documented formula
        cx = np.clip(np.floor((pts[:, 0] + L) / cell), 0, g - 1).astype(int)
        cy = np.clip(np.floor((pts[:, 1] + L) / cell), 0, g - 1).astype(int)
        want = cx * g + cy
    np.testing.assert_array_equal(got, want)
    # the centre of every cell maps back to that cell, in row-major order
    centres = mdp.cell_centers()
    np.testing.assert_array_equal(mdp.cell_of(centres), np.arange(mdp.n_cells))
    np.testing.assert_allclose(centres[1] - centres[0], [0.0, cell])
    np.testing.assert_allclose(centres[g] - centres[0], [cell, 0.0])


def test_the_grid_of_a_box_world_follows_each_axis_around_its_centre() -> None:
    world = WorldConfig(arena_half_size=(25.0, 10.0), arena_center=(3.0, -2.0), goal=(5.0, -1.0))
    mdp = GridMDP.from_world(world, cell=2.0)
    assert mdp.shape == (25, 10) and mdp.origin == (-22.0, -12.0)  # the cube would be (25, 25)
    centres = mdp.cell_centers()
    assert np.all(np.abs(centres - np.array(world.arena_center)) < world.half_sizes)
    assert mdp.goal_cells == (int(mdp.cell_of([5.0, -1.0])),)
    from dbnoil._kernels.episode import cell_of as kernel_cell_of

    rng = np.random.default_rng(2)
    pts = rng.uniform(-1.2, 1.2, (400, 2)) * world.half_sizes + np.array(world.arena_center)
    origin = np.asarray(mdp.origin, dtype=float)
    want = [kernel_cell_of(x, y, origin, 2.0, 25, 10) for x, y in pts]
    np.testing.assert_array_equal(mdp.cell_of(pts), want)
    demos = dbnoil.simulate_demonstrations(6, seed=0, config=Config(world=world))
    paths = demonstrations_to_cells(demos, mdp)
    assert all(mdp.goal_mask[p[-1]] for p in paths)
    spec = irl_reward_spec(maxent_irl(mdp, paths, iterations=3))
    assert tuple(spec.grid_shape) == (25, 10) and tuple(spec.grid_origin) == (-22.0, -12.0)
    with pytest.raises(ConfigError, match="plane"):
        GridMDP.from_world(WorldConfig(dim=3), cell=2.0)


def test_goal_cells_of_the_world() -> None:
    world = WorldConfig()
    mdp2 = GridMDP.from_world(world, cell=2.0)
    assert mdp2.goal_cells == (12 * 25 + 12,)  # the cell [-1, 1]^2
    mdp1 = GridMDP.from_world(world, cell=1.0)
    assert len(mdp1.goal_cells) == 4  # centres (+-0.5, +-0.5)
    np.testing.assert_allclose(np.abs(mdp1.cell_centers()[list(mdp1.goal_cells)]), 0.5)
    # a goal radius smaller than a cell: the cell that holds the goal
    small = GridMDP.from_world(WorldConfig(goal=(3.3, -7.1), goal_radius=0.1), cell=2.0)
    assert small.goal_cells == (int(small.cell_of([3.3, -7.1])),)
    # a large radius: every cell whose centre lies within it
    big = GridMDP.from_world(WorldConfig(goal_radius=5.0), cell=2.0)
    d = np.hypot(*big.cell_centers().T)
    assert set(big.goal_cells) == set(np.flatnonzero(d <= 5.0).tolist())
    assert GridMDP.from_world(None, cell=2.0) == mdp2


def test_moves_are_the_eight_neighbours_and_leaving_is_disallowed() -> None:
    mdp = GridMDP(shape=(4, 5), cell=1.0, goal_cells=(7,))
    gy = 5
    assert mdp.n_actions == 8
    np.testing.assert_array_equal(mdp.moves, MOVES)
    nvalid = mdp.valid.sum(axis=1)
    assert nvalid[0] == 3  # a corner
    assert nvalid[2] == 5  # a border cell
    assert nvalid[1 * gy + 1] == 8  # interior
    assert nvalid[7] == 0  # the goal: no outgoing move
    for s in range(mdp.n_cells):
        cx, cy = divmod(s, gy)
        for a in np.flatnonzero(mdp.valid[s]):
            nx, ny = divmod(int(mdp.next_state[s, a]), gy)
            assert (nx - cx, ny - cy) == tuple(MOVES[a])
    stay = GridMDP(shape=(4, 5), cell=1.0, goal_cells=(7,), stay=True)
    assert stay.n_actions == 9
    assert stay.valid[0].sum() == 4
    assert stay.next_state[0, 8] == 0
    assert bool(stay.is_legal(3, 3)) and not bool(mdp.is_legal(3, 3))
    assert not bool(mdp.is_legal(0, 2))  # a jump of two cells
    assert not bool(mdp.is_legal(7, 8))  # out of a goal cell
    assert not bool(mdp.is_legal(0, 99))


# ------------------------------------------------------------------ paths
@settings(max_examples=60, deadline=None)
@given(
    cell=st.sampled_from([1.0, 2.0, 3.5]),
    seed=st.integers(0, 2**31 - 1),
    jump=st.floats(0.1, 12.0),
    n=st.integers(1, 30),
)
def test_demonstrations_to_cells_gives_only_legal_moves(
    cell: float, seed: int, jump: float, n: int
) -> None:
    world = WorldConfig()
    mdp = GridMDP.from_world(world, cell=cell)
    rng = np.random.default_rng(seed)
    start = rng.uniform(-30.0, 30.0, size=2)  # may start outside the arena
    positions = start + np.cumsum(rng.normal(0.0, jump, size=(n, 2)), axis=0)
    (path,) = demonstrations_to_cells([positions], mdp)
    assert path.dtype == np.int64 and path.ndim == 1
    assert path[0] == mdp.cell_of(positions[0])
    assert np.all(mdp.is_legal(path[:-1], path[1:]))
    assert mdp.goal_mask[path[-1]] and not np.any(mdp.goal_mask[path[:-1]])
    assert np.all(path[1:] != path[:-1])
    # and maxent_irl's own validation agrees
    maxent_irl(mdp, [path], iterations=0)


def test_demonstrations_to_cells_collapses_fills_and_cuts() -> None:
    mdp = GridMDP(shape=(6, 6), cell=1.0, goal_cells=(5 * 6 + 5,))
    pos = np.array([[0.5, 0.5], [0.6, 0.4], [3.5, 1.5], [5.5, 5.5], [4.5, 4.5], [0.5, 0.5]])
    (path,) = demonstrations_to_cells([pos], mdp)
    # (0,0) [duplicate dropped] -> (3,1) filled by (1,0), (2,1) -> (5,5) filled by
    # (4,2), (4,3), (5,4); the goal cell ends the path
    cx, cy = mdp.cell_coords(path)
    np.testing.assert_array_equal(cx, [0, 1, 2, 3, 4, 4, 5, 5])
    np.testing.assert_array_equal(cy, [0, 0, 1, 1, 2, 3, 4, 5])
    assert path[0] == 0 and path[-1] == 35 and np.all(mdp.is_legal(path[:-1], path[1:]))
    # cut at the first goal cell: what follows is dropped
    assert np.count_nonzero(path == 35) == 1
    # a path that stops short of the goal cells is completed to the nearest one
    (short,) = demonstrations_to_cells([np.array([[0.5, 0.5], [2.5, 2.5], [3.5, 3.4]])], mdp)
    assert short[-1] == 35 and np.all(mdp.is_legal(short[:-1], short[1:]))
    # a path that starts in a goal cell is that cell alone
    (one,) = demonstrations_to_cells([np.array([[5.5, 5.5], [1.0, 1.0], [2.0, 2.0]])], mdp)
    np.testing.assert_array_equal(one, [35])


def test_teacher_demonstrations_become_legal_goal_paths(teacher_case) -> None:
    mdp, paths, _ = teacher_case
    demos = dbnoil.simulate_demonstrations(40, seed=0)
    assert len(paths) == 40
    for path, z in zip(paths, demos.positions, strict=True):
        assert path[0] == mdp.cell_of(z[0])
        assert np.all(mdp.is_legal(path[:-1], path[1:]))
        assert mdp.goal_mask[path[-1]] and not np.any(mdp.goal_mask[path[:-1]])
    true_paths = demonstrations_to_cells(demos, mdp, use_true_positions=True)
    assert len(true_paths) == 40


# ------------------------------------------------------------------ the passes
@pytest.mark.parametrize(
    ("shape", "goals", "horizon", "stay"),
    [
        ((3, 1), (2,), 3, False),
        ((3, 1), (2,), 6, False),
        ((1, 4), (0,), 5, True),
        ((3, 3), (4,), 4, False),
        ((3, 3), (8,), 4, True),
        ((2, 3), (0, 5), 4, False),
    ],
)
def test_backward_pass_against_brute_force(shape, goals, horizon, stay) -> None:
    mdp = GridMDP(shape=shape, cell=1.0, goal_cells=goals, stay=stay)
    rng = np.random.default_rng(sum(shape) + horizon)
    r = rng.normal(0.0, 1.0, size=mdp.n_cells)
    values, policy = backward_pass(mdp, r, horizon)
    assert values.shape == (horizon + 1, mdp.n_cells)
    assert policy.shape == (horizon, mdp.n_cells, mdp.n_actions)
    np.testing.assert_allclose(values, reference_values(mdp, r, horizon), rtol=1e-12, atol=1e-12)
    for s0 in range(mdp.n_cells):
        if mdp.goal_mask[s0]:
            continue
        paths = enumerate_paths(mdp, s0, horizon)
        assert paths, "every start reaches a goal in these grids"
        # the MaxEnt path distribution P(path) ~ exp(sum of its rewards)
        logw = np.array([r[p].sum() for p in paths])
        np.testing.assert_allclose(values[0, s0], logsumexp(logw), rtol=1e-12)
        want = np.exp(logw - logsumexp(logw))
        # ... against the product of the policy's action probabilities
        got = np.ones(len(paths))
        for i, p in enumerate(paths):
            for k in range(len(p) - 1):
                (a,) = np.flatnonzero(mdp.valid[p[k]] & (mdp.next_state[p[k]] == p[k + 1]))
                got[i] *= policy[k, p[k], a]
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-14)
        assert math.isclose(got.sum(), 1.0, rel_tol=1e-12)
        # the forward pass gives the expected visits of that distribution
        start = np.zeros(mdp.n_cells)
        start[s0] = 1.0
        visits = forward_pass(mdp, policy, start).sum(axis=0)
        ref = sum(
            w * np.bincount(p, minlength=mdp.n_cells) for w, p in zip(want, paths, strict=True)
        )
        np.testing.assert_allclose(visits, ref, rtol=1e-10, atol=1e-13)
    # goal rows have no move; every other row with a finite value is a distribution
    assert np.all(policy[:, mdp.goal_mask] == 0)
    rows = policy[:, ~mdp.goal_mask].sum(axis=-1)
    np.testing.assert_allclose(rows, 1.0, rtol=1e-12)


def _brute_force_likelihood(mdp, paths, feats, theta, horizon) -> tuple[float, np.ndarray]:
    """The mean log-likelihood and its gradient by enumerating every model path."""
    r = feats @ theta
    ll, grad = 0.0, np.zeros(len(theta))
    for p in paths:
        every = enumerate_paths(mdp, int(p[0]), horizon)
        f = np.array([feats[q].sum(axis=0) for q in every])  # each path's feature counts
        logw = f @ theta
        w = np.exp(logw - logsumexp(logw))
        ll += float(r[p].sum() - logsumexp(logw))
        grad += feats[p].sum(axis=0) - w @ f
    return ll / len(paths), grad / len(paths)


@pytest.mark.parametrize(("shape", "goals", "horizon"), [((3, 3), (8,), 5), ((4, 2), (7,), 5)])
def test_maxent_gradient_against_brute_force_path_enumeration(shape, goals, horizon) -> None:
    mdp = GridMDP(shape=shape, cell=1.0, goal_cells=goals)
    goal = goals[0]
    paths = [straight_path(mdp, s, goal) for s in (0, 1, mdp.shape[1])]
    paths.append(np.array([0, 1, mdp.shape[1] + 1, goal - mdp.shape[1], goal]))
    paths = [p for p in paths if mdp.is_legal(p[:-1], p[1:]).all()]
    rng = np.random.default_rng(7)
    for feats in (np.eye(mdp.n_cells), rng.normal(size=(mdp.n_cells, 3))):
        theta = rng.normal(0.0, 0.5, size=feats.shape[1])
        onehot = feats.shape[1] == mdp.n_cells and np.array_equal(feats, np.eye(mdp.n_cells))
        ll, grad = log_likelihood_gradient(
            mdp, paths, theta, features=None if onehot else feats, horizon=horizon
        )
        ll_ref, grad_ref = _brute_force_likelihood(mdp, paths, feats, theta, horizon)
        assert math.isclose(ll, ll_ref, rel_tol=1e-10, abs_tol=1e-10)
        np.testing.assert_allclose(grad, grad_ref, rtol=1e-9, atol=1e-11)
        # ... and it is the derivative of the log-likelihood (central differences)
        h = 1e-6
        for i in range(len(theta)):
            e = np.zeros_like(theta)
            e[i] = h
            up = _brute_force_likelihood(mdp, paths, feats, theta + e, horizon)[0]
            down = _brute_force_likelihood(mdp, paths, feats, theta - e, horizon)[0]
            assert math.isclose(grad[i], (up - down) / (2 * h), abs_tol=1e-6)
    # maxent_irl ascends this very gradient: its first record is the gap at theta = 0
    res = maxent_irl(mdp, paths, horizon=horizon, iterations=0)
    ll0, g0 = log_likelihood_gradient(mdp, paths, np.zeros(mdp.n_cells), horizon=horizon)
    assert res.history["log_likelihood"][0] == ll0
    assert res.history["gap"][0] == float(np.max(np.abs(g0)))


def test_feasible_cells() -> None:
    mdp = GridMDP(shape=(5, 1), cell=1.0, goal_cells=(4,))
    np.testing.assert_array_equal(feasible_cells(mdp, [2], 2), [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(feasible_cells(mdp, [2], 4), [0, 1, 1, 1, 1])
    np.testing.assert_array_equal(feasible_cells(mdp, [0], 3), [0, 0, 0, 0, 0])


@pytest.mark.parametrize(
    ("shape", "horizon", "stay"), [((2, 2), 3, True), ((3, 1), 4, False), ((1, 3), 3, True)]
)
def test_fixed_horizon_passes_against_brute_force(shape, horizon, stay) -> None:
    """With no goal cell a path is any sequence of exactly ``horizon`` moves."""
    mdp = GridMDP(shape=shape, cell=1.0, goal_cells=(), stay=stay)
    rng = np.random.default_rng(horizon)
    r = rng.normal(0.0, 1.0, size=mdp.n_cells)
    values, policy = backward_pass(mdp, r, horizon)
    np.testing.assert_array_equal(values[horizon], r)
    for s0 in range(mdp.n_cells):
        paths = enumerate_fixed_paths(mdp, s0, horizon)
        logw = np.array([r[p].sum() for p in paths])
        np.testing.assert_allclose(values[0, s0], logsumexp(logw), rtol=1e-12)
        want = np.exp(logw - logsumexp(logw))
        start = np.zeros(mdp.n_cells)
        start[s0] = 1.0
        visits = forward_pass(mdp, policy, start).sum(axis=0)
        ref = sum(
            w * np.bincount(p, minlength=mdp.n_cells) for w, p in zip(want, paths, strict=True)
        )
        np.testing.assert_allclose(visits, ref, rtol=1e-10, atol=1e-13)
        assert math.isclose(visits.sum(), horizon + 1, rel_tol=1e-12)
        # every cell that a path of exactly horizon moves from s0 visits is feasible
        on = np.zeros(mdp.n_cells, dtype=bool)
        on[np.concatenate(paths)] = True
        np.testing.assert_array_equal(feasible_cells(mdp, [s0], horizon), on)


# ------------------------------------------------------------------ learning
def test_corner_goal_learns_a_step_cost_that_favours_the_demonstrated_paths(corner_case) -> None:
    mdp, paths, res = corner_case
    check_corner_learning(mdp, paths, res)


def test_centre_goal_soft_value_rises_to_the_goal_along_likely_paths(centre_case) -> None:
    mdp, paths, res = centre_case
    check_centre_learning(mdp, paths, res)
    check_visitation_matched(res, 5e-3)


def test_raw_reward_peaks_at_a_goal_that_is_not_absorbing(fixed_case) -> None:
    """The known answer: with no terminal cell the goal's reward is identifiable."""
    mdp, _, res = fixed_case
    assert mdp.goal_cells == () and res.horizon == 9
    check_fixed_horizon_learning(res, FIXED_GOAL)
    check_visitation_matched(res, 0.03)
    assert res.gap < 0.03 < 6.0 < res.history["gap"][0]
    # every cell is feasible, so the convention changes nothing here
    assert res.feasible.all()
    np.testing.assert_array_equal(res.reward, res.raw_reward)
    np.testing.assert_array_equal(res.raw_reward, res.theta)


def test_absorbing_goal_reward_is_set_by_convention(corner_case) -> None:
    """IRLResult.reward's top goal reward is put there, not learned."""
    mdp, _, res = corner_case
    goal = mdp.goal_mask
    inner = res.feasible & ~goal
    # the convention: raw reward on feasible non-goal cells, the top one at the goal
    np.testing.assert_array_equal(res.reward[inner], res.raw_reward[inner])
    assert res.reward[80] == res.reward[inner].max() == res.reward.max()
    # what was learned there: the gradient at an absorbing goal is always zero
    # (every path visits it once), so the L2 prior leaves it at the mean reward,
    # nowhere near the top
    assert math.isclose(res.raw_reward[80], res.raw_reward.mean(), abs_tol=0.05)
    assert res.raw_reward[80] < np.max(res.raw_reward[inner]) - 3.0
    # and indeed no goal level changes a path probability or the fit
    for shift in (-50.0, 7.0):
        r = res.raw_reward + shift * goal
        values, policy = backward_pass(mdp, r, res.horizon)
        np.testing.assert_allclose(policy, res.policy, atol=1e-12)
        np.testing.assert_allclose(values[:, ~goal] - shift, res.values[:, ~goal], rtol=1e-12)


def test_expert_visitation_is_matched(corner_case) -> None:
    mdp, paths, res = corner_case
    want = np.bincount(np.concatenate(paths), minlength=mdp.n_cells) / len(paths)
    np.testing.assert_allclose(res.expert_visitation, want)
    np.testing.assert_allclose(res.start_distribution.sum(), 1.0)
    check_visitation_matched(res, 5e-3)
    gap = res.history["gap"]
    assert len(gap) == 401
    assert gap[0] > 0.3
    assert gap[-1] < 5e-3
    np.testing.assert_allclose(
        np.max(np.abs(res.expert_visitation - res.expected_visitation)), gap[-1]
    )
    # it falls over the iterations (Adam is not monotone step by step: compare stretches)
    assert gap[100] < gap[10] < gap[0]
    assert np.max(gap[300:]) < np.min(gap[:100])
    ll = res.history["log_likelihood"]
    assert ll[-1] > ll[0] + 3.0
    # the model's paths, like the demonstrations, end at the goal with probability 1
    assert math.isclose(res.expected_visitation[80], 1.0, rel_tol=1e-9)


def test_the_checks_fail_when_nothing_is_learned(
    corner_case, centre_case, fixed_case, teacher_case
) -> None:
    """The learning checks can fail: they do on theta = 0 (iterations=0)."""
    for case, check, tol in (
        (corner_case, check_corner_learning, 5e-3),
        (centre_case, check_centre_learning, 5e-3),
        (teacher_case, check_teacher_learning, 0.02),
    ):
        mdp, paths = case[0], case[1]
        unlearned = maxent_irl(mdp, paths, horizon=case[2].horizon, iterations=0)
        with pytest.raises(AssertionError):
            check(mdp, paths, unlearned)
        with pytest.raises(AssertionError):
            check_visitation_matched(unlearned, tol)
    mdp, paths, _ = fixed_case
    unlearned = maxent_irl(mdp, paths, iterations=0)
    with pytest.raises(AssertionError):
        check_fixed_horizon_learning(unlearned, FIXED_GOAL)
    with pytest.raises(AssertionError):
        check_visitation_matched(unlearned, 0.03)


def test_regularised_optimum_is_stationary(teacher_case) -> None:
    _, _, res = teacher_case
    gn = res.history["grad_norm"]
    assert gn[-1] < 1e-4 * gn[0]
    # at the optimum f_expert - E[f] = l2 (theta - mean theta)
    diff = res.expert_visitation - res.expected_visitation
    np.testing.assert_allclose(diff, 1e-2 * (res.theta - res.theta.mean()), atol=1e-5)


def test_real_teacher_reward_is_higher_next_to_the_goal_than_far_from_the_demonstrations(
    teacher_case,
) -> None:
    mdp, paths, res = teacher_case
    assert mdp.shape == (25, 25) and res.reward.shape == res.raw_reward.shape == (625,)
    assert res.policy.shape == (res.horizon, 625, 8)
    check_teacher_learning(mdp, paths, res)
    check_visitation_matched(res, 0.02)


def test_default_horizon_and_its_bounds(corner_case) -> None:
    mdp, paths, res = corner_case
    longest = max(len(p) - 1 for p in paths)
    assert res.horizon == math.ceil(1.25 * longest) + 2
    assert maxent_irl(mdp, paths, horizon=longest, iterations=2).horizon == longest
    with pytest.raises(ConfigError, match="shorter than the longest demonstration"):
        maxent_irl(mdp, paths, horizon=longest - 1)


def test_user_features() -> None:
    mdp = GridMDP(shape=(5, 5), cell=1.0, goal_cells=(24,))
    paths = [straight_path(mdp, s, 24) for s in (0, 2, 10, 4, 20)]
    one_hot = maxent_irl(mdp, paths, iterations=60)
    same = maxent_irl(mdp, paths, features=np.eye(25), iterations=60, shrink_to="mean")
    np.testing.assert_allclose(same.theta, one_hot.theta, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(same.reward, one_hot.reward, rtol=1e-10, atol=1e-12)
    # two features: a constant (a step cost) and the distance to the goal
    d = np.hypot(*(mdp.cell_centers() - mdp.cell_centers()[24]).T)
    feats = np.column_stack([np.ones(25), d])
    res = maxent_irl(mdp, paths, features=feats, iterations=200)
    assert res.theta.shape == (2,)
    inner = res.feasible & ~mdp.goal_mask
    np.testing.assert_allclose(res.raw_reward, feats @ res.theta)
    np.testing.assert_array_equal(res.reward[inner], res.raw_reward[inner])
    assert res.history["log_likelihood"][-1] > res.history["log_likelihood"][0]


def test_determinism(corner_case) -> None:
    mdp, paths, _ = corner_case
    a = maxent_irl(mdp, paths, iterations=50)
    b = maxent_irl(mdp, [p.copy() for p in paths], iterations=50)
    for name in ("theta", "reward", "raw_reward", "policy", "expected_visitation", "values"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    for key in a.history:
        assert a.history[key].tobytes() == b.history[key].tobytes()
    c = maxent_irl(mdp, paths, iterations=50, seed=3)
    d = maxent_irl(mdp, paths, iterations=50, seed=3)
    assert c.theta.tobytes() == d.theta.tobytes()
    assert c.theta.tobytes() != a.theta.tobytes()
    assert not a.theta.flags.writeable and not a.policy.flags.writeable


# ------------------------------------------------------------------ for the learner
def test_irl_reward_spec(teacher_case) -> None:
    from dbnoil.learner.rewards import RewardSpec

    mdp, _, res = teacher_case
    spec = irl_reward_spec(res)
    assert isinstance(spec, RewardSpec)
    assert (spec.kind, spec.update, spec.name) == ("grid", "q_learning", "IRL")
    assert spec.grid_shape == (25, 25) and spec.grid_cell == 2.0
    assert spec.grid_origin == (-25.0, -25.0)
    g = spec.grid
    assert g.min() == -1.0 and g.max() == 0.0
    r = res.reward
    np.testing.assert_allclose(g, (r - r.max()) / (r.max() - r.min()))
    assert np.all(g[list(mdp.goal_cells)] == 0.0)  # by the convention on res.reward
    assert irl_reward_spec(res, name="MaxEnt").name == "MaxEnt"
    np.testing.assert_array_equal(normalized_reward(res), g)


# ------------------------------------------------------------------ bad input
def test_bad_input_raises_clear_errors() -> None:
    mdp = GridMDP(shape=(4, 4), cell=1.0, goal_cells=(15,))
    good = [np.array([0, 5, 10, 15])]
    with pytest.raises(DataFormatError, match="no demonstrations"):
        maxent_irl(mdp, [])
    with pytest.raises(DataFormatError, match="no demonstrations"):
        demonstrations_to_cells([], mdp)
    with pytest.raises(DataFormatError, match=r"illegal move from cell 0 .* to cell 10"):
        maxent_irl(mdp, [np.array([0, 10, 15])])
    maxent_irl(mdp, [np.array([0, 10, 15])], validate=False, iterations=2)
    with pytest.raises(DataFormatError, match="consecutive duplicates"):
        maxent_irl(mdp, [np.array([0, 0, 5, 10, 15])])
    with pytest.raises(DataFormatError, match="not at a goal cell"):
        maxent_irl(mdp, [np.array([0, 5, 10])])
    with pytest.raises(DataFormatError, match="after reaching goal"):
        maxent_irl(mdp, [np.array([0, 5, 10, 15, 10])])
    with pytest.raises(DataFormatError, match="outside the grid"):
        maxent_irl(mdp, [np.array([0, 5, 16])])
    with pytest.raises(DataFormatError, match="integers"):
        maxent_irl(mdp, [np.array([0.0, 5.5, 15.0])])
    with pytest.raises(DataFormatError, match="non-empty"):
        maxent_irl(mdp, [np.array([], dtype=int)])
    with pytest.raises(DataFormatError, match="finite"):
        demonstrations_to_cells([np.array([[0.0, 0.0], [np.nan, 1.0]])], mdp)
    with pytest.raises(DataFormatError, match=r"\(T, 2\)"):
        demonstrations_to_cells([np.zeros((3, 3))], mdp)
    no_truth = dbnoil.Demonstrations.from_arrays([np.zeros((4, 2))], dt=0.5)
    with pytest.raises(DataFormatError, match="no true positions"):
        demonstrations_to_cells(no_truth, mdp, use_true_positions=True)
    for cell in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match="cell must be a finite number > 0"):
            GridMDP.from_world(WorldConfig(), cell=cell)
        with pytest.raises(ConfigError, match="cell"):
            GridMDP(shape=(3, 3), cell=cell)
    free = GridMDP(shape=(3, 3), cell=1.0, goal_cells=(), stay=True)  # fixed horizon
    with pytest.raises(ConfigError, match="needs an MDP with goal cells"):
        demonstrations_to_cells([np.zeros((3, 2))], free)
    with pytest.raises(DataFormatError, match="exactly horizon = 3 moves, this one takes 2"):
        maxent_irl(free, [np.array([0, 1, 2, 2]), np.array([0, 1, 2])])
    with pytest.raises(DataFormatError, match="exactly horizon = 4 moves"):
        maxent_irl(free, [np.array([0, 1, 2, 2])], horizon=4)
    with pytest.raises(DataFormatError, match="illegal move"):
        maxent_irl(free, [np.array([0, 2, 2])])
    with pytest.raises(ConfigError, match="goal cells must lie"):
        GridMDP(shape=(3, 3), cell=1.0, goal_cells=(9,))
    with pytest.raises(ConfigError, match="shape"):
        GridMDP(shape=(0, 3), cell=1.0)
    with pytest.raises(ConfigError, match="features must have shape"):
        maxent_irl(mdp, good, features=np.ones((15, 2)))
    with pytest.raises(ConfigError, match="finite"):
        maxent_irl(mdp, good, features=np.full((16, 1), np.nan))
    with pytest.raises(ConfigError, match="iterations"):
        maxent_irl(mdp, good, iterations=-1)
    with pytest.raises(ConfigError, match="learning_rate"):
        maxent_irl(mdp, good, learning_rate=0.0)
    with pytest.raises(ConfigError, match="l2"):
        maxent_irl(mdp, good, l2=-1.0)
    with pytest.raises(ConfigError, match="horizon"):
        maxent_irl(mdp, good, horizon=0)
    with pytest.raises(ConfigError, match="shrink_to"):
        maxent_irl(mdp, good, shrink_to="median")
    with pytest.raises(ConfigError, match="IRLResult"):
        irl_reward_spec("not a result")  # type: ignore[arg-type]
    # every one of them is a DbnoilError
    with pytest.raises(DbnoilError):
        maxent_irl(mdp, [])
