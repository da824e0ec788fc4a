"""The grid search that grows past its edges, against hand-computed values and toy scores."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.errors import ConfigError
from dbnoil.experiments.grid_search import AXIS_RULES, beyond_edge, grid_search, tuned_axes


def _logit(p: float) -> float:
    return math.log(p / (1 - p))


def test_the_next_value_repeats_the_edge_step_in_the_axis_space() -> None:
    scale, gamma, k = AXIS_RULES["cost_scale"], AXIS_RULES["gamma"], AXIS_RULES["neighbours"]
    assert beyond_edge([1.0, 2.0, 4.0], "high", scale) == 8.0
    assert beyond_edge([4.0, 1.0, 2.0], "low", scale) == 0.5
    # logit(0.3) - (logit(0.6) - logit(0.3)), back through the logistic, 3 digits
    want = 1 / (1 + math.exp(-(2 * _logit(0.3) - _logit(0.6))))
    assert beyond_edge([0.3, 0.6, 0.95], "low", gamma) == pytest.approx(want, abs=5e-4)
    assert beyond_edge([0.3, 0.6, 0.95], "high", gamma) == 0.99  # clipped onto the range
    assert beyond_edge([0.6, 0.99], "high", gamma) is None  # already the bound
    assert beyond_edge([9, 15], "high", k) == 25  # 15 * 15 / 9
    assert beyond_edge([1, 3], "low", k) is None
    assert beyond_edge([2, 3], "low", k) == 1  # an integer moves at least one
    assert beyond_edge([0.5], "high", scale) is None  # one value: not a tuned axis
    # eta may reach 1.0, where the logit is infinite: half-way to the bound, then the bound
    assert beyond_edge([0.3, 1.0], "high", AXIS_RULES["eta"]) is None


@given(
    st.sampled_from(sorted(AXIS_RULES)),
    st.lists(st.floats(0.0, 1.0), min_size=2, max_size=5, unique=True),
    st.sampled_from(["low", "high"]),
)
def test_the_next_value_lies_past_the_edge_and_inside_the_range(name, fractions, side) -> None:
    rule = AXIS_RULES[name]
    lo, hi = math.log(rule.low), math.log(rule.high)
    values = sorted({round(math.exp(lo + f * (hi - lo)), 6) for f in fractions})
    if rule.integer:
        values = sorted({float(round(v)) for v in values})
    if len(values) < 2:
        return
    nxt = beyond_edge(values, side, rule)
    if nxt is None:
        return
    assert rule.low <= nxt <= rule.high
    assert nxt < values[0] if side == "low" else nxt > values[-1]
    if rule.integer:
        assert nxt == int(nxt)


def _search(grid, best: dict[str, float], max_steps=3):
    """A toy score: the squared distance (in each axis's space) to ``best``."""
    calls: list[int] = []

    def evaluate(batch):
        calls.append(len(batch))
        out = []
        for _, h in batch:
            d = 0.0
            for name, target in best.items():
                v = getattr(h, name)
                d += (math.log(v) - math.log(target)) ** 2
            out.append((d,))
        return out

    return grid_search({"g": grid}, evaluate, max_steps=max_steps)["g"], calls


def test_a_grid_whose_best_is_on_its_edge_grows_while_the_new_value_wins() -> None:
    grid = [Hyperparameters(cost_scale=s) for s in (1.0, 2.0, 4.0)]
    res, calls = _search(grid, {"cost_scale": 20.0})
    assert [h.cost_scale for h in res.tried] == [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
    assert res.best.cost_scale == 16.0  # 32 lost to 16: the growth stopped there
    assert calls == [3, 1, 1, 1]  # the grid, then one value per round
    assert [res.rounds[h] for h in res.tried] == [0, 0, 0, 1, 2, 3]
    assert res.stopped == []


def test_a_grid_whose_best_is_inside_does_not_grow() -> None:
    grid = [Hyperparameters(cost_scale=s) for s in (1.0, 2.0, 4.0)]
    res, calls = _search(grid, {"cost_scale": 2.2})
    assert res.tried == grid and calls == [3] and res.best.cost_scale == 2.0


def test_the_growth_is_bounded_by_max_steps_and_the_range() -> None:
    grid = [Hyperparameters(cost_scale=s) for s in (1.0, 2.0)]
    res, _ = _search(grid, {"cost_scale": 1e6}, max_steps=2)
    assert [h.cost_scale for h in res.tried] == [1.0, 2.0, 4.0, 8.0]
    assert res.stopped == ["cost_scale high: 8 after 2 extension(s)"]
    res, _ = _search(grid, {"cost_scale": 1e6}, max_steps=100)
    assert res.tried[-1].cost_scale == AXIS_RULES["cost_scale"].high
    assert res.stopped == ["cost_scale high: 64 is the range's bound"]
    res, _ = _search(grid, {"cost_scale": 1e6}, max_steps=0)
    assert res.tried == grid


def test_each_axis_grows_at_the_best_setting_only_where_it_is_on_the_edge() -> None:
    grid = [
        Hyperparameters(gamma=g, eta=e, cost_scale=s)
        for g in (0.3, 0.6, 0.95)
        for e in (0.1, 0.3)
        for s in (1.0, 2.0, 4.0)
    ]
    assert tuned_axes(grid) == ("gamma", "eta", "cost_scale")

    def evaluate(batch):  # best gamma inside the grid, eta and the scale past the top
        return [
            ((_logit(h.gamma) - _logit(0.6)) ** 2 + (h.eta - 0.9) ** 2 - h.cost_scale,)
            for _, h in batch
        ]

    res = grid_search({"g": grid}, evaluate, max_steps=2)["g"]
    extra = res.tried[len(grid) :]
    assert {h.gamma for h in extra} == {0.6}  # the other knobs stay at the best's
    assert [h.eta for h in extra if h.cost_scale == 4.0][:1] == [pytest.approx(0.623, abs=1e-3)]
    assert {h.cost_scale for h in extra} >= {8.0, 16.0}
    assert res.best.cost_scale == 16.0 and res.best.gamma == 0.6
    assert {e.axis for e in res.extensions.values()} == {"eta", "cost_scale"}


def test_groups_are_searched_apart_and_a_wrong_evaluate_is_refused() -> None:
    grid = [Hyperparameters(cost_scale=s) for s in (1.0, 2.0, 4.0)]
    target = {"a": 1.0, "b": 8.0}

    def evaluate(batch):
        return [(abs(math.log(h.cost_scale / target[k])),) for k, h in batch]

    res = grid_search({"a": grid, "b": grid}, evaluate)
    assert res["a"].tried == [*grid, Hyperparameters(cost_scale=0.5)]
    assert res["a"].best.cost_scale == 1.0 and res["b"].best.cost_scale == 8.0
    with pytest.raises(ConfigError, match="scores"):
        grid_search({"a": grid}, lambda batch: [(0.0,)])
    with pytest.raises(ConfigError, match="empty"):
        grid_search({"a": []}, evaluate)
    with pytest.raises(ConfigError, match="max_steps"):
        grid_search({"a": grid}, evaluate, max_steps=-1)
