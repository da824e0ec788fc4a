"""What a reproduction's runs are and what they give: typed specs and results, and their JSON.

A run of a reproduction is planned as a :class:`RunSpec` (a tuning run as a
:class:`TuningSpec`), and gives a :class:`RunResult` (a :class:`TuningResult`): its
training summary (:class:`TrainSummary`, with one :class:`TrainingQuarter` per quarter
of its episodes) and one :class:`TestSummary` per set of greedy test runs. Each is a
small frozen dataclass whose ``to_dict`` is the layout of the JSON files a
reproduction writes (``runs/<key>.json``, ``tuning/<key>.json``) and whose
``from_dict`` reads it back, every key and type checked
(:mod:`dbnoil.experiments.files` reads the files through them). The layout is the one
reproductions have always written, so a reproduction begun by earlier code resumes.

A quantity that could not be measured (the SSPD of a test on the Q-table, the cost
of the best action without diagnostics) is ``nan`` here and ``null`` in the JSON
(:func:`json_safe`: strict JSON has no NaN).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from dbnoil.baselines.hyperparameters import (
    CLONING_HYPERPARAMETERS,
    IRL_HYPERPARAMETERS,
    LEARNER_HYPERPARAMETERS,
    Hyperparameters,
)
from dbnoil.errors import ConfigError, DataFormatError

__all__ = [
    "POLICIES",
    "STATE_COSTS",
    "TUNING_ROLES",
    "CurvePoint",
    "Policy",
    "RunResult",
    "RunSpec",
    "StateCost",
    "TeacherCosts",
    "TestSummary",
    "TrainSummary",
    "TrainingQuarter",
    "TuningChoice",
    "TuningResult",
    "TuningRole",
    "TuningSpec",
    "json_safe",
]

#: The imitation policy a run is trained with (``config.learner.policy``).
Policy = Literal["global", "action", "state"]
#: The reading of eq. (6) (``config.learner.state_cost``).
StateCost = Literal["clg_prediction", "predicted_cluster"]
POLICIES: tuple[Policy, ...] = ("global", "action", "state")
STATE_COSTS: tuple[StateCost, ...] = ("clg_prediction", "predicted_cluster")
#: A tuning spec's keys added after its first layout, in the order they came.
_LATER_TUNING_KEYS = ("table", "scenario", "role")
#: What a tuning run is for: choosing a setting (``"tune"``, on the tuning seeds) or checking
#: the chosen one on fresh seeds (``"check"``, :mod:`dbnoil.experiments.tuning`).
TuningRole = Literal["tune", "check"]
TUNING_ROLES: tuple[TuningRole, ...] = ("tune", "check")


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None`` (strict JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


# ===================================================================== checks
def _bad(path: str | None, message: str) -> DataFormatError:
    return DataFormatError(message, path=path)


def _obj(data: Any, where: str, keys: tuple[str, ...], path: str | None) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise _bad(path, f"{where} must be a JSON object")
    if set(data) != set(keys):
        missing = [k for k in keys if k not in data]
        extra = sorted(k for k in data if k not in keys)
        raise _bad(
            path, f"{where} must have exactly {list(keys)} (missing {missing}, extra {extra})"
        )
    return data


def _float(v: Any, where: str, path: str | None, *, optional: bool = False) -> float:
    """A finite JSON number as a float (``null`` as ``nan`` where ``optional``)."""
    if v is None and optional:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _bad(path, f"{where} must be a number" + (" or null" if optional else ""))
    if isinstance(v, int) and (abs(v) >= 2**1000 or float(v) != v):  # not exactly a float
        raise _bad(path, f"{where} is out of range")
    if not math.isfinite(v):
        raise _bad(path, f"{where} must be finite")
    return float(v)


def _int(v: Any, where: str, path: str | None) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 10**12:
        raise _bad(path, f"{where} must be an integer in [0, 10^12]")
    return v


def _str(v: Any, where: str, path: str | None) -> str:
    if not isinstance(v, str) or not v or len(v) > 200:
        raise _bad(path, f"{where} must be a non-empty string (at most 200 characters)")
    return v


def _fields(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def _floats_from(
    cls: type, data: Any, where: str, path: str | None, optional: bool = True
) -> dict[str, float]:
    names = _fields(cls)
    obj = _obj(data, where, names, path)
    return {k: _float(obj[k], f"{where}.{k}", path, optional=optional) for k in names}


def _hyper(values: dict[str, float | None], path: str | None) -> Hyperparameters:
    try:
        return Hyperparameters(**values)  # type: ignore[arg-type]
    except ConfigError as exc:  # out of range
        raise _bad(path, f"spec: {exc}") from None


def _hyper_layout(h: Hyperparameters) -> dict[str, Any]:
    """The hyperparameters' keys of a spec's JSON: the learner's always, the cloning
    policy's and IRL's only where one is set (a reinforcement learner's layout is the
    one the reproduction has always written)."""
    d = h.to_dict()
    keep = LEARNER_HYPERPARAMETERS
    for group in (CLONING_HYPERPARAMETERS, IRL_HYPERPARAMETERS):
        if any(d[k] is not None for k in group):
            keep = keep + group
    return {k: d[k] for k in keep}


def _hyper_keys(data: Any) -> tuple[str, ...]:
    """The hyperparameters' keys a spec's JSON has (the cloning ones all or none, IRL's too)."""
    keys = LEARNER_HYPERPARAMETERS
    for group in (CLONING_HYPERPARAMETERS, IRL_HYPERPARAMETERS):
        if isinstance(data, Mapping) and any(k in data for k in group):
            keys = keys + group
    return keys


def _hyper_values(obj: Mapping[str, Any], keys: tuple[str, ...], path: str | None) -> dict:
    """The hyperparameters' values of a spec's JSON (``null``: not set)."""
    return {
        k: None
        if obj[k] is None
        else _str(obj[k], f"spec.{k}", path)
        if k in IRL_HYPERPARAMETERS
        else _float(obj[k], f"spec.{k}", path)
        for k in keys
    }


# ===================================================================== specs
_DEFAULT_HYPER = Hyperparameters(gamma=0.3, eta=0.3, cost_scale=2.0)


@dataclass(frozen=True)
class RunSpec:
    """One independent training run of a reproduction (with the tuned hyperparameters).

    Attributes
    ----------
    method:
        The method (:data:`dbnoil.baselines.methods.METHODS` or a variant).
    policy:
        The imitation policy (``"global"``: R_hat, ``"action"``: P_dot, ``"state"``: P_ddot).
    rho:
        The Q-table threshold of eq. (9).
    seed:
        The learner's seed (also the seed of its test starts, ``experiment.test_seed + seed``).
    episodes, test_starts:
        Training episodes and greedy test runs.
    scenario:
        The world (:data:`dbnoil.world.scenarios.SCENARIOS`).
    state_cost:
        The reading of eq. (6).
    hyper:
        The discount, rate and cost scale it trains with (all three set).

    Its JSON layout (``spec`` of ``runs/<key>.json``) is flat: the fields above with
    ``hyper``'s fields in its place.
    """

    method: str
    policy: Policy
    rho: float
    seed: int
    episodes: int
    test_starts: int
    scenario: str = "paper"
    state_cost: StateCost = "clg_prediction"
    hyper: Hyperparameters = field(default=_DEFAULT_HYPER)

    def __post_init__(self) -> None:
        h = self.hyper
        if not isinstance(h, Hyperparameters) or None in (h.gamma, h.eta, h.cost_scale):
            raise DataFormatError(f"a run's learner hyperparameters are all set, got {h!r}")

    @property
    def key(self) -> str:
        """The run's file name (without ``.json``)."""
        rho = f"{self.rho:g}".replace(".", "p")
        pc = "-pc" if self.state_cost == "predicted_cluster" else ""
        where = "" if self.scenario == "paper" else f"{self.scenario}-"
        return f"{where}{self.method}-{self.policy}{pc}_rho{rho}_seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        """The flat JSON layout."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "hyper":
                out.update(_hyper_layout(self.hyper))
            else:
                out[f.name] = getattr(self, f.name)
        return out

    @classmethod
    def from_dict(cls, data: Any, path: str | None = None) -> RunSpec:
        """The inverse of :meth:`to_dict`, every key and type checked."""
        names = tuple(n for n in _fields(cls) if n != "hyper")
        hyper_names = _hyper_keys(data)
        obj = _obj(data, "spec", names + hyper_names, path)
        for k in ("method", "policy", "scenario", "state_cost"):
            _str(obj[k], f"spec.{k}", path)
        if obj["policy"] not in POLICIES:
            raise _bad(path, f"spec.policy must be one of {list(POLICIES)}")
        if obj["state_cost"] not in STATE_COSTS:
            raise _bad(path, f"spec.state_cost must be one of {list(STATE_COSTS)}")
        hyper = _hyper(_hyper_values(obj, hyper_names, path), path)
        if None in (hyper.gamma, hyper.eta, hyper.cost_scale):
            raise _bad(path, "spec.gamma, spec.eta and spec.cost_scale must be numbers")
        return cls(
            method=obj["method"],
            policy=obj["policy"],
            rho=_float(obj["rho"], "spec.rho", path),
            seed=_int(obj["seed"], "spec.seed", path),
            episodes=_int(obj["episodes"], "spec.episodes", path),
            test_starts=_int(obj["test_starts"], "spec.test_starts", path),
            scenario=obj["scenario"],
            state_cost=obj["state_cost"],
            hyper=hyper,
        )


@dataclass(frozen=True)
class TuningSpec:
    """One tuning run: a method with one configuration of the grid, on one tuning seed.

    ``hyper.cost_scale`` is ``None`` for the methods whose cost scale is not tuned
    (they keep the configuration's). ``table`` is the policy its validation tests:
    ``"q"``, the method's own greedy policy (files written before it existed tested
    ``"qstar"``; they read back as such, and a reproduction runs them again). ``scenario``
    is the world it trains in; ``role`` says whether it helps choose the setting
    (``"tune"``: a tuning seed) or checks the chosen one (``"check"``: a fresh seed, never
    used to choose nor reported). Its JSON layout is flat, as :class:`RunSpec`'s.
    """

    method: str
    hyper: Hyperparameters
    seed: int
    episodes: int
    validation_starts: int
    table: Literal["q", "qstar"] = "q"
    scenario: str = "paper"
    role: TuningRole = "tune"

    @property
    def key(self) -> str:
        """The run's file name (without ``.json``): ``[check-][<scenario>-]<method>_<knobs>_seed<n>``
        (the paper's world and the tuning role unprefixed, as before)."""
        return self._prefix() + self._setting_key()

    def _prefix(self) -> str:
        scenario = "" if self.scenario == "paper" else f"{self.scenario}-"
        return ("check-" if self.role == "check" else "") + scenario

    def _setting_key(self) -> str:
        h = self.hyper
        cloning = h.cloning()
        if cloning:
            knobs = "_".join(f"{k[0]}{v}" for k, v in cloning.items())
            return f"{self.method}_{knobs}_seed{self.seed}"
        s = "" if h.cost_scale is None else f"_s{h.cost_scale:g}"
        v = "" if h.irl_reward is None else f"_{h.irl_reward}"
        return f"{self.method}_g{h.gamma:g}_e{h.eta:g}{s}{v}_seed{self.seed}".replace(".", "p")

    def to_dict(self) -> dict[str, Any]:
        """The flat JSON layout: method, the hyperparameters, seed, episodes, validation_starts,
        table."""
        return {
            "method": self.method,
            **_hyper_layout(self.hyper),
            "seed": self.seed,
            "episodes": self.episodes,
            "validation_starts": self.validation_starts,
            "table": self.table,
            "scenario": self.scenario,
            "role": self.role,
        }

    @classmethod
    def from_dict(cls, data: Any, path: str | None = None) -> TuningSpec:
        """The inverse of :meth:`to_dict`, every key and type checked (a file written before
        ``table``, ``scenario`` or ``role`` existed reads as ``"qstar"``, ``"paper"``, ``"tune"``)."""
        hyper_names = _hyper_keys(data)
        keys = ("method", *hyper_names, "seed", "episodes", "validation_starts")
        later = [k for k in _LATER_TUNING_KEYS if isinstance(data, Mapping) and k in data]
        # the layouts every version wrote: none of them, 'table' alone, or all three
        if later not in ([], list(_LATER_TUNING_KEYS[:1]), list(_LATER_TUNING_KEYS)):
            raise _bad(path, "spec must have 'table' alone or 'table', 'scenario' and 'role'")
        obj = _obj(data, "a tuning result's spec", (*keys, *later), path)
        table = obj.get("table", "qstar")
        if table not in ("q", "qstar"):
            raise _bad(path, "spec.table must be 'q' or 'qstar'")
        scenario = _str(obj.get("scenario", "paper"), "spec.scenario", path)
        role = obj.get("role", "tune")
        if role not in TUNING_ROLES:
            raise _bad(path, f"spec.role must be one of {list(TUNING_ROLES)}")
        hyper = _hyper(_hyper_values(obj, hyper_names, path), path)
        return cls(
            method=_str(obj["method"], "spec.method", path),
            hyper=hyper,
            seed=_int(obj["seed"], "spec.seed", path),
            episodes=_int(obj["episodes"], "spec.episodes", path),
            validation_starts=_int(obj["validation_starts"], "spec.validation_starts", path),
            table=table,
            scenario=scenario,
            role=role,
        )


# ===================================================================== results
@dataclass(frozen=True)
class TestSummary:
    """Greedy test runs of a trained learner from one set of starts.

    Attributes
    ----------
    success, lost, outside:
        Fractions of the runs by outcome.
    mean_actions:
        Actions per run.
    r_hat:
        Mean R_hat along the runs (eq. (7)).
    best_cost, picked_best:
        With diagnostics: the mean cost of the best of the actions at every step of
        the learner's path, and the fraction of steps whose action had it (else nan).
    sted, sspd:
        Mean STED and SSPD to the teacher's noise-free paths from the same starts
        (SSPD nan where not computed).
    """

    __test__ = False  # a result, not a test class for pytest

    success: float
    lost: float
    outside: float
    mean_actions: float
    r_hat: float
    best_cost: float
    picked_best: float
    sted: float
    sspd: float

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str = "test", path: str | None = None) -> TestSummary:
        return cls(**_floats_from(cls, data, where, path))


#: The summary of a test a run does not have.
NOT_MEASURED = TestSummary(*([math.nan] * 9))


@dataclass(frozen=True)
class TrainingQuarter:
    """Means over one quarter of the training episodes (Fig. 4)."""

    epsilon: float
    success: float
    r_hat: float
    p_dot: float
    p_ddot: float
    actions: float

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str, path: str | None = None) -> TrainingQuarter:
        return cls(**_floats_from(cls, data, where, path))


@dataclass(frozen=True)
class TrainSummary:
    """A run's training: outcome fractions, actions, time, the Q-table's size, per quarter.

    ``r_hat_after_3k``: the mean R_hat after episode 3,000 (Fig. 5's number; nan for a
    shorter run).
    """

    success: float
    lost: float
    outside: float
    mean_actions: float
    time_s: float
    n_states: int
    r_hat_after_3k: float
    quarters: tuple[TrainingQuarter, ...]

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["quarters"] = [q.to_dict() for q in self.quarters]
        return out

    @classmethod
    def from_dict(cls, data: Any, path: str | None = None) -> TrainSummary:
        obj = _obj(data, "train", _fields(cls), path)
        q = obj["quarters"]
        if not isinstance(q, list) or len(q) > 100:
            raise _bad(path, "train.quarters must be a list (at most 100)")
        return cls(
            **{
                k: _float(obj[k], f"train.{k}", path, optional=True)
                for k in ("success", "lost", "outside", "mean_actions", "time_s", "r_hat_after_3k")
            },
            n_states=_int(obj["n_states"], "train.n_states", path),
            quarters=tuple(
                TrainingQuarter.from_dict(x, f"train.quarters[{i}]", path) for i, x in enumerate(q)
            ),
        )


@dataclass(frozen=True)
class TeacherCosts:
    """The teacher's own R_hat along its noise-free and its noisy paths from the test starts."""

    r_hat: float
    r_hat_noisy: float

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, path: str | None = None) -> TeacherCosts:
        return cls(**_floats_from(cls, data, "test.teacher", path))


@dataclass(frozen=True)
class CurvePoint:
    """Sample efficiency: the greedy test of the own policy after ``episodes`` training episodes."""

    episodes: int
    success: float
    sted: float

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str, path: str | None = None) -> CurvePoint:
        obj = _obj(data, where, _fields(cls), path)
        return cls(
            episodes=_int(obj["episodes"], f"{where}.episodes", path),
            success=_float(obj["success"], f"{where}.success", path, optional=True),
            sted=_float(obj["sted"], f"{where}.sted", path, optional=True),
        )


#: The test sets a run may hold: the table it acted on, ``_new`` for the new-start region.
TEST_TABLES = ("q", "qstar", "q_new", "qstar_new")


@dataclass(frozen=True)
class RunResult:
    """A finished run: its spec, training summary and test summaries.

    Attributes
    ----------
    key:
        :attr:`RunSpec.key`.
    spec:
        The run.
    train:
        The training summary.
    tests:
        One :class:`TestSummary` per test set: ``"q"`` (greedy on the method's own
        policy: the Q-table of eq. (9), or the cloned policy of behaviour cloning),
        ``"qstar"`` (on Q*, eq. (10), tabular methods only), and ``"q_new"``,
        ``"qstar_new"`` from the new-start region where a scenario reuses the run.
    teacher:
        The teacher's own costs from the same starts (the R_hat gap; OIL's main runs
        in the paper's world), else ``None``.
    qstar_clusters:
        The number of Q*'s clusters.
    curve:
        Sample efficiency: the own policy's test success and STED after each of the
        profile's checkpoints of training (empty for files written before it existed).
    """

    key: str
    spec: RunSpec
    train: TrainSummary
    tests: Mapping[str, TestSummary]
    teacher: TeacherCosts | None = None
    qstar_clusters: int = 0
    curve: tuple[CurvePoint, ...] = ()

    def test(self, table: str, suffix: str = "") -> TestSummary:
        """The test summary of ``table`` (``"q"`` or ``"qstar"``) with ``suffix`` (``"_new"``);
        every value nan where the run has no such test (Q* of behaviour cloning)."""
        return self.tests.get(table + suffix, NOT_MEASURED)

    def to_dict(self) -> dict[str, Any]:
        """The layout of ``runs/<key>.json`` (non-finite numbers still to be nulled,
        :func:`json_safe`)."""
        test: dict[str, Any] = {k: v.to_dict() for k, v in self.tests.items()}
        if self.teacher is not None:
            test["teacher"] = self.teacher.to_dict()
        out = {
            "key": self.key,
            "spec": self.spec.to_dict(),
            "train": self.train.to_dict(),
            "test": test,
            "qstar_clusters": self.qstar_clusters,
        }
        if self.curve:
            out["curve"] = [c.to_dict() for c in self.curve]
        return out

    @classmethod
    def from_dict(cls, data: Any, path: str | None = None) -> RunResult:
        """The inverse of :meth:`to_dict`, every key and type checked."""
        keys = ("key", "spec", "train", "test", "qstar_clusters")
        if isinstance(data, Mapping) and "curve" in data:
            keys = (*keys, "curve")
        obj = _obj(data, "a run result", keys, path)
        raw_curve = obj.get("curve", [])
        if not isinstance(raw_curve, list) or len(raw_curve) > 100:
            raise _bad(path, "run result curve must be a list (at most 100 points)")
        test = obj["test"]
        if not isinstance(test, Mapping):
            raise _bad(path, "run result 'test' must be a JSON object")
        if not isinstance(test.get("q"), Mapping):
            raise _bad(path, "run result test.q must be an object")
        extra = sorted(set(test) - {*TEST_TABLES, "teacher"})
        if extra:
            raise _bad(path, f"run result test has unknown sets {extra}")
        tests = {
            k: TestSummary.from_dict(test[k], f"test.{k}", path) for k in TEST_TABLES if k in test
        }
        teacher = TeacherCosts.from_dict(test["teacher"], path) if "teacher" in test else None
        return cls(
            key=_str(obj["key"], "key", path),
            spec=RunSpec.from_dict(obj["spec"], path),
            train=TrainSummary.from_dict(obj["train"], path),
            tests=tests,
            teacher=teacher,
            qstar_clusters=_int(obj["qstar_clusters"], "qstar_clusters", path),
            curve=tuple(
                CurvePoint.from_dict(c, f"curve[{i}]", path) for i, c in enumerate(raw_curve)
            ),
        )


@dataclass(frozen=True)
class TuningResult:
    """A finished tuning run: its spec, training success and validation test (on ``spec.table``)."""

    key: str
    spec: TuningSpec
    train_success: float
    validation: TestSummary

    def to_dict(self) -> dict[str, Any]:
        """The layout of ``tuning/<key>.json``."""
        return {
            "key": self.key,
            "spec": self.spec.to_dict(),
            "train_success": self.train_success,
            "validation": self.validation.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Any, path: str | None = None) -> TuningResult:
        """The inverse of :meth:`to_dict`, every key and type checked."""
        obj = _obj(data, "a tuning result", ("key", "spec", "train_success", "validation"), path)
        validation = TestSummary.from_dict(obj["validation"], "validation", path)
        for k in ("success", "sted", "mean_actions"):
            if not math.isfinite(getattr(validation, k)):
                raise _bad(path, f"validation.{k} must be a finite number")
        return cls(
            key=_str(obj["key"], "key", path),
            spec=TuningSpec.from_dict(obj["spec"], path),
            train_success=_float(obj["train_success"], "train_success", path, optional=True),
            validation=validation,
        )


@dataclass(frozen=True)
class TuningChoice:
    """The configuration a method's tuning chose, with its mean validation scores."""

    hyper: Hyperparameters
    success: float
    sted: float

    def to_dict(self) -> dict[str, Any]:
        """The layout of one entry of ``tuning/chosen.json``."""
        return {**_hyper_layout(self.hyper), "success": self.success, "sted": self.sted}

    @classmethod
    def from_dict(cls, data: Any, path: str | None = None) -> TuningChoice:
        """The inverse of :meth:`to_dict`, every key and type checked."""
        names = _hyper_keys(data)
        obj = _obj(data, "a tuning choice", (*names, "success", "sted"), path)
        return cls(
            hyper=_hyper(_hyper_values(obj, names, path), path),
            success=_float(obj["success"], "success", path),
            sted=_float(obj["sted"], "sted", path),
        )
