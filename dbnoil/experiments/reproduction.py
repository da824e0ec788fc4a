"""The reproduction's orchestration (Section III): prepare, fit the worlds, tune, run, aggregate.

:func:`reproduce` plans a profile's worlds, tuning runs and runs
(:mod:`dbnoil.experiments.runs`, :mod:`dbnoil.experiments.tuning`), runs them through
joblib with a lock on ``--out`` (:func:`run_all`), then aggregates them into tables,
figures and ``report.md`` (:func:`dbnoil.experiments.aggregation.aggregate`). PPO runs
through :mod:`dbnoil.experiments.deep`. This is the top of the experiments' layers:
nothing below imports it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from dbnoil._core.atomic import atomic_write
from dbnoil.config import Config
from dbnoil.errors import ConfigError, DataFormatError
from dbnoil.experiments.aggregation import aggregate
from dbnoil.experiments.deep import DEEP_BUDGETS, reproduce_deep
from dbnoil.experiments.files import (
    append_timing,
    check_reproduction_files,
    out_lock,
    read_run_result,
    read_tuning_result,
    watch_parent,
)
from dbnoil.experiments.results import RunResult, RunSpec, TuningChoice, TuningResult, TuningSpec
from dbnoil.experiments.runs import (
    IDLE_WORKER_TIMEOUT_S,
    PROFILES,
    FitSpec,
    Profile,
    check_world_files,
    checked_profile,
    execute_run,
    fit_is_done,
    fit_world,
    plan_fits,
    plan_runs,
    write_table,
)
from dbnoil.experiments.tuning import (
    CHECK_HEADER,
    TUNED_METHODS,
    TUNING_HEADER,
    check_disjoint,
    check_rows,
    check_seeds,
    execute_tuning_run,
    select,
    tune,
    tuning_seeds,
)

__all__ = ["Backend", "aggregate", "reproduce", "run_all"]

#: Where a reproduction's independent runs execute: local processes (``"loky"``, the
#: default), a Dask cluster or Ray (their extras installed).
Backend = Literal["loky", "dask", "ray"]
#: A job of :func:`run_all`.
Job = FitSpec | TuningSpec | RunSpec
#: What :func:`run_all` gives back per job (``None`` for a world).
JobResult = RunResult | TuningResult | None


def _run_is_done(spec: Job, out: Path) -> bool:
    """Whether the spec's result file holds this spec's finished run (a damaged one is rerun)."""
    if isinstance(spec, FitSpec):
        return fit_is_done(spec, out)
    try:
        if isinstance(spec, TuningSpec):
            path = out / "tuning" / f"{spec.key}.json"
            if not path.exists():
                return False
            read_tuning_result(path, spec)
        else:
            path = out / "runs" / f"{spec.key}.json"
            if not path.exists():
                return False
            read_run_result(path, spec)
    except DataFormatError:
        return False
    return True


def _execute_in_worker(spec: Job, out: str, parent: int | None) -> object:
    """Run one job in a worker that ends itself once process ``parent`` is gone."""
    if parent is not None:
        watch_parent(parent)
    if isinstance(spec, FitSpec):
        return fit_world(spec, out)
    if isinstance(spec, TuningSpec):
        return execute_tuning_run(spec, out)
    return execute_run(spec, out)


def _prepare(out: Path, profile: Profile, config: Config) -> None:
    """``config.json`` and ``profile.json`` of a reproduction (made once, checked on resume)."""
    out.mkdir(parents=True, exist_ok=True)
    cfg_text = json.dumps(config.to_dict(), indent=2) + "\n"
    prof_text = json.dumps(dataclasses.asdict(profile), indent=2) + "\n"
    for name, text in (("config.json", cfg_text), ("profile.json", prof_text)):
        path = out / name
        if path.exists() and path.read_text() != text:
            raise ConfigError(
                f"{out} holds a reproduction with another {name.split('.')[0]}; use another --out"
            )
        with atomic_write(path, "w") as fh:
            fh.write(text)


def run_all(
    specs: Sequence[Job],
    out: str | os.PathLike[str],
    *,
    n_jobs: int = 1,
    backend: Backend | None = None,
    progress: bool = False,
    desc: str = "runs",
) -> tuple[list[JobResult], int]:
    """Run the jobs not yet done (in parallel through joblib); return all results and the number run.

    Jobs are :class:`~dbnoil.experiments.results.RunSpec` (results read back from
    ``runs/``), :class:`~dbnoil.experiments.results.TuningSpec` (from ``tuning/``) or
    :class:`~dbnoil.experiments.runs.FitSpec` (worlds; their results are ``None``).
    """
    from joblib import Parallel, delayed, parallel_config

    outp = Path(out)
    todo = _longest_first([s for s in specs if not _run_is_done(s, outp)])
    # local worker processes (loky) watch this process and end with it
    parent = os.getpid() if backend in (None, "loky") else None
    if len(todo) == 1 and backend in (None, "loky"):
        # one job: run it here (a pool would start workers that never get a job, and so
        # never start the watchdog that ends them with this process)
        _execute_in_worker(todo[0], str(outp), None)
    elif todo:
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(todo), desc=desc, unit="job")
        # idle loky workers end after IDLE_WORKER_TIMEOUT_S (busy ones watch this process):
        # a killed reproduction leaves no worker waiting for tasks that never come
        local = backend in (None, "loky")
        with (
            parallel_config(backend="loky", idle_worker_timeout=IDLE_WORKER_TIMEOUT_S)
            if local
            else parallel_config(backend=backend)
        ):
            gen = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                delayed(_execute_in_worker)(s, str(outp), parent) for s in todo
            )
            for _ in gen:
                if bar is not None:
                    bar.update()
        if bar is not None:
            bar.close()
    results: list[JobResult] = []
    for s in specs:
        if isinstance(s, FitSpec):
            results.append(None)
        elif isinstance(s, TuningSpec):
            results.append(read_tuning_result(outp / "tuning" / f"{s.key}.json", s))
        else:
            results.append(read_run_result(outp / "runs" / f"{s.key}.json", s))
    return results, len(todo)


def _longest_first(todo: list[Job]) -> list[Job]:
    """The jobs in the order they are handed out: the behaviour-cloning networks first, the
    largest (``width^2 * epochs``) first, then the others as planned. A network of 2,700
    epochs takes as long as dozens of tabular runs; started last it would keep one core busy
    while the others wait for the next round. (Results are read back by key, in the planned
    order, whatever order the jobs ran in.)"""

    def cost(job: Job) -> float:
        hyper = getattr(job, "hyper", None)
        if getattr(job, "method", None) == "BC-MLP" and hyper is not None and hyper.width:
            return float(hyper.width) ** 2 * float(hyper.epochs or 1)
        return 0.0

    return sorted(todo, key=lambda job: -cost(job))  # stable: the others keep their order


def _tuning_results(results: Sequence[JobResult]) -> list[TuningResult]:
    return [r for r in results if isinstance(r, TuningResult)]


def _tuning_stage(
    outp: Path,
    prof: Profile,
    cfg: Config,
    seeds: int,
    n_jobs: int,
    backend: Backend | None,
    progress: bool,
) -> tuple[dict[str, dict[str, TuningChoice]], int]:
    """Run (or reuse) the tuning and its check; write ``tuning/chosen.json``,
    ``tables/tuning.csv`` and ``tables/tuning_check.csv``."""
    check_disjoint(seeds, prof.tuning_seeds, cfg, prof.check_seeds)
    n_run = 0

    def run(specs: Sequence[TuningSpec]) -> list[TuningResult]:
        nonlocal n_run
        got, n = run_all(
            specs, outp, n_jobs=n_jobs, backend=backend, progress=progress, desc="tuning"
        )
        n_run += n
        return _tuning_results(got)

    outcome = tune(prof, cfg, run, methods=TUNED_METHODS)
    chosen, rows = select(outcome.results, outcome.searches)
    (outp / "tables").mkdir(exist_ok=True)
    write_table(outp / "tables" / "tuning.csv", TUNING_HEADER, rows)
    write_table(
        outp / "tables" / "tuning_check.csv", CHECK_HEADER, check_rows(chosen, outcome.check)
    )
    stopped = [
        {"scenario": sc, "method": m, "edge": line}
        for (sc, m), search in outcome.searches.items()
        for line in search.stopped
    ]
    with atomic_write(outp / "tuning" / "chosen.json", "w") as fh:
        text = json.dumps(
            {sc: {m: c.to_dict() for m, c in by.items()} for sc, by in chosen.items()}, indent=1
        )
        fh.write(text + "\n")
    with atomic_write(outp / "tuning" / "edges.json", "w") as fh:
        fh.write(json.dumps(stopped, indent=1) + "\n")
    return chosen, n_run


def reproduce(
    profile: str | Profile = "quick",
    *,
    seeds: int | None = None,
    n_jobs: int = 1,
    out: str | os.PathLike[str] = "out/reproduce",
    config: Config | None = None,
    backend: Backend | None = None,
    progress: bool = False,
    deep: bool = False,
    status: Callable[[str], None] | None = None,
) -> Path:
    """Run (or resume) a whole reproduction and write ``out/report.md``.

    Parameters
    ----------
    profile:
        ``"quick"`` (the default), ``"paper"`` (the paper's budgets, 20 seeds),
        ``"tiny"`` (for tests), or a :class:`~dbnoil.experiments.runs.Profile`.
    seeds:
        Reported seeds (the profile's by default).
    n_jobs:
        Parallel jobs (``-1``: one per core).
    out:
        The output directory; a reproduction there of the same profile and
        configuration resumes from its finished runs.
    config:
        The configuration (``Config()`` by default).
    backend:
        ``"loky"`` (local processes, the default), ``"dask"`` or ``"ray"``.
    progress:
        Show progress bars.
    status:
        Called with one line of text as each stage ends (worlds, tuning, runs, report):
        what it did, how much it reused and its wall time (``dbnoil reproduce`` prints
        them when standard error is not a terminal, where no bar is drawn).
    deep:
        Also train PPO (:mod:`dbnoil.experiments.deep`, the optional ``deep`` extra)
        with its own budget after the runs, outside the profile's timing; without
        the extra the report says it skipped PPO and why.

    Returns
    -------
    Path
        ``out/report.md``.

    Raises
    ------
    ConfigError
        An unknown profile, bad ``seeds`` or ``n_jobs``, or an ``out`` that holds a
        reproduction of another profile or configuration.
    DataFormatError, ModelFormatError
        A damaged file in ``out``, named, before any run.
    ReproductionBusyError
        Another reproduction runs in ``out``.

    Examples
    --------
    The ``tiny`` profile (made for tests: 120 episodes per run, 2 seeds) runs every
    stage in about a minute:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from dbnoil.experiments.reproduction import reproduce
    >>> out = Path(tempfile.mkdtemp()) / "tiny"
    >>> report = reproduce("tiny", out=out)                    # doctest: +SKIP
    >>> report.name, (out / "tables" / "claims.csv").exists()  # doctest: +SKIP
    ('report.md', True)
    """
    if isinstance(profile, str) and profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    prof = checked_profile(PROFILES[profile] if isinstance(profile, str) else profile)
    if n_jobs == 0 or n_jobs < -1:
        raise ConfigError(f"n_jobs must be a positive integer or -1, got {n_jobs}")
    cfg = Config() if config is None else config
    n_seeds = prof.seeds if seeds is None else seeds
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, (int, np.integer)) or n_seeds < 1:
        raise ConfigError(f"seeds must be a positive integer, got {seeds!r}")
    outp = Path(out)
    if outp.exists() and not outp.is_dir():
        raise ConfigError(f"{outp} is not a directory")
    # one reproduction per directory; its files are checked before any run
    with out_lock(outp):
        t0 = time.perf_counter()
        check_reproduction_files(outp)
        # a scenario that refits its expert per seed does so for the tuning and check seeds too
        extra = tuning_seeds(prof.tuning_seeds, cfg) + check_seeds(prof.check_seeds, cfg)
        fits = plan_fits(prof, int(n_seeds), extra)
        check_world_files(outp, fits)
        _prepare(outp, prof, cfg)
        say = status if status is not None else (lambda _text: None)
        t = time.perf_counter()
        _, n_fit = run_all(
            fits, outp, n_jobs=n_jobs, backend=backend, progress=progress, desc="worlds"
        )
        say(_stage_line("worlds", n_fit, len(fits), time.perf_counter() - t, "world fits"))
        t = time.perf_counter()
        chosen, n_tuned = _tuning_stage(outp, prof, cfg, int(n_seeds), n_jobs, backend, progress)
        say(_stage_line("tuning", n_tuned, None, time.perf_counter() - t, "tuning runs"))
        specs = plan_runs(prof, int(n_seeds), chosen)
        t = time.perf_counter()
        got, n_run = run_all(specs, outp, n_jobs=n_jobs, backend=backend, progress=progress)
        say(_stage_line("runs", n_run, len(specs), time.perf_counter() - t, "runs"))
        elapsed = time.perf_counter() - t0
        append_timing(
            outp / "timing.json",
            {
                "runs_total": len(specs),
                "runs_executed": n_run,
                "wall_time_s": elapsed,
                "n_jobs": n_jobs,
                "cores": os.cpu_count(),
            },
        )
        if deep:
            t = time.perf_counter()
            reproduce_deep(outp, prof.name if prof.name in DEEP_BUDGETS else "tiny", n_jobs=n_jobs)
            say(f"deep: PPO done in {time.perf_counter() - t:.1f} s")
        t = time.perf_counter()
        report = aggregate(outp, [r for r in got if isinstance(r, RunResult)], n_jobs=n_jobs)
        say(f"report: tables, figures and {report.name} written in {time.perf_counter() - t:.1f} s")
        return report


def _stage_line(stage: str, done: int, total: int | None, seconds: float, what: str) -> str:
    """``"runs: 97 runs (0 reused) in 38.2 s"``: one stage's status line.

    >>> _stage_line("runs", 90, 97, 38.24, "runs")
    'runs: 97 runs (7 reused) in 38.2 s'
    """
    if total is None:
        return f"{stage}: {done} {what} executed in {seconds:.1f} s"
    return f"{stage}: {total} {what} ({total - done} reused) in {seconds:.1f} s"
