"""A grid search that grows past its edges.

A tuning grid is a guess at where the good settings lie. Where the best setting of a
grid sits on the grid's edge (its discount is the grid's largest, say), the grid did not
bracket the optimum: :func:`grid_search` then tries one more value beyond that edge
(the other hyperparameters kept at the best setting's), and again while the new value
keeps winning, up to ``max_steps`` values per edge and never past the hyperparameter's
range (:data:`AXIS_RULES`). An axis with one value in the grid is not tuned and never
grows; neither does a non-numeric one.

The next value repeats the edge's own step in the hyperparameter's natural space
(:func:`beyond_edge`): on a log scale for the positive knobs (cost scale 1, 2, 4 -> 8;
k 9, 15 -> 25), on the logit scale for the discount and the learning rate, which live in
``(0, 1)`` (gamma 0.6, 0.95 -> 0.99, the range's bound), rounded to three significant
digits (integers to the nearest integer, at least one past the edge).

The search is pure: ``evaluate`` scores a batch of settings (lower is better; the
reproduction passes minus the mean validation success, then the mean STED), so one
round of every group's extensions runs in parallel, and a test drives it with a toy
score. Ties between equal scores go to the setting tried first (the grid's order,
then the extensions' order).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Generic, Literal, TypeVar

from dbnoil.baselines.hyperparameters import Hyperparameters
from dbnoil.errors import ConfigError

__all__ = [
    "AXIS_RULES",
    "AxisRule",
    "Extension",
    "SearchResult",
    "beyond_edge",
    "grid_search",
    "tuned_axes",
]

K = TypeVar("K", bound=Hashable)
#: A setting's score: compared as a tuple, lower is better.
Score = tuple[float, ...]
Side = Literal["low", "high"]


@dataclass(frozen=True)
class AxisRule:
    """How a hyperparameter's grid continues past an edge.

    Attributes
    ----------
    space:
        ``"log"`` (positive knobs) or ``"logit"`` (values in ``(0, 1)``): the space in
        which the edge's step is repeated.
    low, high:
        The range no extension leaves (a value past it is clipped onto it).
    integer:
        The hyperparameter is an integer.
    """

    space: Literal["log", "logit"]
    low: float
    high: float
    integer: bool = False


#: The range and spacing of every numeric hyperparameter a grid may extend.
AXIS_RULES: dict[str, AxisRule] = {
    "gamma": AxisRule("logit", 0.01, 0.99),
    "eta": AxisRule("logit", 0.01, 1.0),
    "cost_scale": AxisRule("log", 1.0 / 64.0, 64.0),
    "neighbours": AxisRule("log", 1, 100, integer=True),
    "width": AxisRule("log", 4, 256, integer=True),
    "epochs": AxisRule("log", 10, 3000, integer=True),
}


def _forward(space: str, v: float) -> float:
    if space == "log":
        return math.log(v)
    return math.log(v / (1.0 - v))


def _inverse(space: str, t: float) -> float:
    if space == "log":
        return math.exp(t)
    return 1.0 / (1.0 + math.exp(-t))


def _round3(v: float) -> float:
    """``v`` to three significant digits."""
    if v == 0 or not math.isfinite(v):
        return v
    return round(v, 2 - math.floor(math.log10(abs(v))))


def beyond_edge(values: Sequence[float], side: Side, rule: AxisRule) -> float | None:
    """The value one step past the ``side`` edge of an axis's ``values``.

    Parameters
    ----------
    values:
        The values of the axis tried so far (any order, at least two distinct).
    side:
        ``"low"`` or ``"high"``.
    rule:
        The axis's :class:`AxisRule`.

    Returns
    -------
    float or None
        The edge's outermost step repeated in ``rule.space`` past the edge, rounded to
        three significant digits (an integer axis: the nearest integer, at least one
        past the edge), clipped to ``[rule.low, rule.high]``; ``None`` where the edge is
        already the range's bound or the axis has fewer than two distinct values.

    Examples
    --------
    >>> from dbnoil.experiments.grid_search import AXIS_RULES, beyond_edge
    >>> beyond_edge([1.0, 2.0, 4.0], "high", AXIS_RULES["cost_scale"])
    8.0
    >>> beyond_edge([0.3, 0.6, 0.95], "high", AXIS_RULES["gamma"])  # clipped to the range
    0.99
    >>> beyond_edge([0.3, 0.6, 0.95], "low", AXIS_RULES["gamma"])
    0.109
    >>> beyond_edge([1, 3, 5, 9, 15], "low", AXIS_RULES["neighbours"]) is None  # k = 1 is the bound
    True
    """
    vs = sorted({float(v) for v in values})
    if len(vs) < 2:
        return None
    edge, inner = (vs[0], vs[1]) if side == "low" else (vs[-1], vs[-2])
    bound = rule.low if side == "low" else rule.high
    if (side == "low" and edge <= rule.low) or (side == "high" and edge >= rule.high):
        return None
    inside = [min(max(v, rule.low), rule.high) for v in (edge, inner)]
    if rule.space == "logit" and any(v <= 0.0 or v >= 1.0 for v in inside):
        # the logit of 0 or 1 is infinite: step half-way to the bound instead
        nxt = (edge + bound) / 2.0
    else:
        te, ti = (_forward(rule.space, v) for v in inside)
        nxt = _inverse(rule.space, te + (te - ti))
    nxt = min(max(nxt, rule.low), rule.high)
    if rule.integer:
        n = round(nxt)
        n = min(n, math.floor(edge) - 1) if side == "low" else max(n, math.ceil(edge) + 1)
        nxt = float(min(max(n, math.ceil(rule.low)), math.floor(rule.high)))
    else:
        nxt = min(max(_round3(nxt), rule.low), rule.high)
    if (side == "low" and nxt >= edge) or (side == "high" and nxt <= edge):
        return None
    return nxt


def tuned_axes(grid: Sequence[Hyperparameters]) -> tuple[str, ...]:
    """The hyperparameters a grid tunes: those of :data:`AXIS_RULES` with two or more
    distinct values among its settings (in :data:`AXIS_RULES`'s order)."""
    axes = []
    for name in AXIS_RULES:
        values = {getattr(h, name) for h in grid}
        if None not in values and len(values) >= 2:
            axes.append(name)
    return tuple(axes)


@dataclass(frozen=True)
class Extension:
    """One value tried past an edge: ``axis``, ``side``, the ``round`` it ran in (1 for the
    first extension) and the ``value``."""

    axis: str
    side: Side
    round: int
    value: float


@dataclass
class SearchResult(Generic[K]):
    """One group's search: every setting tried with its score, in the order tried.

    Attributes
    ----------
    key:
        The group (for the reproduction: ``(scenario, method)``).
    tried:
        The settings in the order tried (the grid's first).
    scores:
        Each setting's score.
    rounds:
        0 for the grid's settings, ``k`` for those of the ``k``-th extension round.
    extensions:
        Each value tried past an edge, by setting.
    stopped:
        One line per edge where the growth stopped at the range's bound or at
        ``max_steps`` while the edge still won (the choice may lie beyond it).
    """

    key: K
    tried: list[Hyperparameters] = field(default_factory=list)
    scores: dict[Hyperparameters, Score] = field(default_factory=dict)
    rounds: dict[Hyperparameters, int] = field(default_factory=dict)
    extensions: dict[Hyperparameters, Extension] = field(default_factory=dict)
    stopped: list[str] = field(default_factory=list)

    @property
    def best(self) -> Hyperparameters:
        """The setting of the lowest score (ties: the one tried first)."""
        order = {h: i for i, h in enumerate(self.tried)}
        return min(self.tried, key=lambda h: (self.scores[h], order[h]))


def _candidates(
    res: SearchResult[K], axes: Sequence[str], grown: dict[tuple[str, Side], int], max_steps: int
) -> list[tuple[Hyperparameters, Extension]]:
    """The settings one step past each edge that the best setting lies on."""
    best = res.best
    rnd = max(res.rounds.values()) + 1
    out: list[tuple[Hyperparameters, Extension]] = []
    for axis in axes:
        values = sorted({float(getattr(h, axis)) for h in res.tried})
        v = float(getattr(best, axis))
        for side in ("low", "high"):
            if v != (values[0] if side == "low" else values[-1]):
                continue
            label = f"{axis} {side}"
            nxt = beyond_edge(values, side, AXIS_RULES[axis])  # type: ignore[arg-type]
            why = ""
            if nxt is None:
                why = f"{label}: {v:g} is the range's bound"
            elif grown.get((axis, side), 0) >= max_steps:  # type: ignore[arg-type]
                why = f"{label}: {v:g} after {max_steps} extension(s)"
            if why or nxt is None:
                if why not in res.stopped:
                    res.stopped.append(why)
                continue
            value: float | int = int(nxt) if AXIS_RULES[axis].integer else nxt
            cand = best.replace(**{axis: value})
            if cand in res.scores:
                continue
            grown[(axis, side)] = grown.get((axis, side), 0) + 1  # type: ignore[index]
            out.append((cand, Extension(axis, side, rnd, float(value))))  # type: ignore[arg-type]
    return out


def grid_search(
    groups: Mapping[K, Sequence[Hyperparameters]],
    evaluate: Callable[[list[tuple[K, Hyperparameters]]], Sequence[Score]],
    *,
    max_steps: int = 3,
) -> dict[K, SearchResult[K]]:
    """Search every group's grid, growing it past each edge its best setting lies on.

    Parameters
    ----------
    groups:
        Each group's grid (settings in the grid's order). Each group is searched on
        its own; the groups' evaluations of one round go to ``evaluate`` together.
    evaluate:
        Scores a batch of ``(group, setting)`` pairs, in order (lower is better).
    max_steps:
        The most values added past one edge of one axis (0: no extension).

    Returns
    -------
    dict
        A :class:`SearchResult` per group.

    Raises
    ------
    ConfigError
        ``max_steps`` negative, an empty group, or ``evaluate`` returning another number
        of scores than asked.

    Examples
    --------
    A toy score whose best discount, 0.99, lies past the grid's edge: the grid grows
    three steps towards it and stops there (``max_steps``), saying so:

    >>> from dbnoil.baselines.hyperparameters import Hyperparameters
    >>> from dbnoil.experiments.grid_search import grid_search
    >>> grid = [Hyperparameters(gamma=g) for g in (0.3, 0.6, 0.8)]
    >>> def evaluate(batch):
    ...     return [(abs(h.gamma - 0.99),) for _, h in batch]
    >>> res = grid_search({"toy": grid}, evaluate)["toy"]
    >>> [h.gamma for h in res.tried], res.best.gamma
    ([0.3, 0.6, 0.8, 0.914, 0.966, 0.987], 0.987)
    >>> res.stopped
    ['gamma high: 0.987 after 3 extension(s)']
    """
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 0:
        raise ConfigError(f"max_steps must be a non-negative integer, got {max_steps!r}")
    results: dict[K, SearchResult[K]] = {}
    axes: dict[K, tuple[str, ...]] = {}
    grown: dict[K, dict[tuple[str, Side], int]] = {}
    batch: list[tuple[K, Hyperparameters]] = []
    for key, grid in groups.items():
        settings = list(dict.fromkeys(grid))
        if not settings:
            raise ConfigError(f"the grid of {key!r} is empty")
        results[key] = SearchResult(key)
        axes[key] = tuned_axes(settings)
        grown[key] = {}
        batch += [(key, h) for h in settings]
    pending: dict[tuple[K, Hyperparameters], Extension | None] = {b: None for b in batch}
    rnd = 0
    while batch:
        scores = list(evaluate(batch))
        if len(scores) != len(batch):
            raise ConfigError(f"evaluate gave {len(scores)} scores for {len(batch)} settings")
        for (key, h), s in zip(batch, scores, strict=True):
            res = results[key]
            res.tried.append(h)
            res.scores[h] = tuple(float(x) for x in s)
            res.rounds[h] = rnd
            ext = pending[(key, h)]
            if ext is not None:
                res.extensions[h] = ext
        rnd += 1
        batch, pending = [], {}
        for key, res in results.items():
            for cand, ext in _candidates(res, axes[key], grown[key], max_steps):
                batch.append((key, cand))
                pending[(key, cand)] = ext
    return results
