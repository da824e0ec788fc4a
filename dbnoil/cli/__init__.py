"""The ``dbnoil`` command line.

Every command has ``--help``. Every error is answered with one line on standard
error, never with a traceback (``dbnoil --debug COMMAND ...`` shows it), and an
exit status that says whose fault it was:

``0``
    Success.
``2``: a wrong argument
    Whatever changing the command line fixes: argparse's usage errors (an unknown
    command or option, a missing or unparsable value, a number out of range or
    beyond the caps below, a ``--profile`` that does not exist) and the checks
    argparse cannot make: ``query --state`` with unparsable, non-finite or the
    wrong number of values, ``train --resume`` without a checkpoint in ``--out``
    (or one past ``--episodes``), ``train`` into an ``--out`` that already holds a
    run, ``reproduce --scheduler`` without ``--backend dask``.
``1``: a bad file, model or data, or the environment
    A missing, unreadable, corrupted or invalid file named by an argument (a
    model, a learner, demonstrations, a ``--config`` file whose JSON or values are
    wrong), a model or data set the computation rejects, an optional dependency
    that is not installed, an operating-system error, and, as a last resort, any
    unexpected error (reported as ``internal error: TYPE: message``).
``130``
    Interrupted (Ctrl-C).
``143``
    Terminated (``SIGTERM``), after one line saying so; temporary files are removed.

Only regular files are read: a FIFO, a device, a directory (or a symlink to one)
named where a file is expected is refused in one line with exit 1, before anything
is opened. Output never turns a success into a failure: a closed pipe on standard
output (``dbnoil inspect MODEL --out figs | head``) silences the rest of the output
while the command finishes its work (exit 0), and characters the terminal cannot
encode (a file name that is not UTF-8) are written as escapes. Progress bars are
drawn only when standard error is a terminal.

Counts that size memory are capped: ``--starts`` at 100,000, ``--episodes`` at
10,000,000, ``--n`` at 100,000 demonstrations, ``--k`` at 10,000 steps and
``--seeds`` at 1,000 (the Python API takes larger values).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from dbnoil._core.atomic import atomic_write
from dbnoil._core.locking import LOCK_NAME, output_lock
from dbnoil._core.safe_reading import MAX_FILE_BYTES, check_regular_file, read_json_file
from dbnoil._version import __version__
from dbnoil.cli._arguments import (
    EXIT_DATA,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    MAX_DEMOS,
    MAX_EPISODES,
    MAX_K,
    MAX_SEEDS,
    MAX_STARTS,
    CLIError,
    UsageError,
    _bounded_int,
    _capped_n_jobs,
    _column_list,
    _demos_file,
    _n_jobs,
    _Parser,
    _position_columns,
    _positive_float,
    _positive_int,
    _seed,
)
from dbnoil.cli._output import (
    _error_line,
    _flush_stdout,
    _one_line,
    _print,
    _progress,
    _reset_output,
    _tolerant_streams,
    _warn,
)
from dbnoil.config import Config, load_config
from dbnoil.data.demonstrations import Demonstrations, DemonstrationsWarning
from dbnoil.errors import ConfigError, DataFormatError, DbnoilError, ModelFormatError
from dbnoil.experiments.comparison import compare_with_baselines
from dbnoil.experiments.reproduction import reproduce
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.explain import SIGNALS, Calibration, calibrate, explain, plot_explanation
from dbnoil.expert.fitting import fit_expert
from dbnoil.expert.inspection import query, query_lines
from dbnoil.expert.memory import check_fit_memory
from dbnoil.expert.plotting import save_fig2_panels
from dbnoil.learner.memory import check_learner_memory
from dbnoil.learner.oil import OILLearner, default_config
from dbnoil.world.teacher import simulate_demonstrations

__all__ = ["main"]

DEFAULT_MODEL = "models/expert_default.npz"
DEFAULT_N_DEMOS = 100
DEFAULT_SEED = 0


def _regular_file(path: str, what: str, error_cls: type[Exception] | None = None) -> None:
    """Refuse what is not a regular file (FIFO, device, directory, missing) in one line, exit 1."""

    try:
        check_regular_file(path, MAX_FILE_BYTES, error_cls or DbnoilError)  # type: ignore[arg-type]
    except DbnoilError as exc:
        raise CLIError(f"{what}: {_one_line(exc)}") from None


# ----------------------------------------------------------------- helpers
def _load_config(path: str | None) -> Any:
    """The config of ``--config`` (strict JSON, bounds, a regular file), else the defaults."""

    if path is None:
        return Config()
    try:
        return load_config(path)
    except ConfigError as exc:
        raise CLIError(f"config file {_one_line(exc)}") from None


def _config_sets(path: str | None, section: str, name: str) -> bool:
    """Whether the ``--config`` file sets ``section.name`` itself (it was read before)."""
    if path is None:
        return False
    try:
        data = read_json_file(path, ConfigError)
    except ConfigError:
        return False
    return isinstance(data, dict) and isinstance(data.get(section), dict) and name in data[section]


def _expert_config(expert: Any, path: str | None) -> Any:
    """:func:`dbnoil.learner.oil.default_config` of ``expert`` with ``--config``'s fields on top."""

    base = default_config(expert)
    if path is None:
        return base
    _load_config(path)  # the file's own checks and one-line errors
    try:
        data = read_json_file(path, ConfigError)
        return base.with_updates(**data)
    except ConfigError as exc:
        raise CLIError(f"config file {_one_line(exc)}") from None


def _load_expert(path: str) -> Any:
    _regular_file(path, "model", ModelFormatError)

    return ExpertDBN.load(path)


def _parse_vector(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not values:
        raise UsageError(f"{what} is empty")
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"{what} must be finite numbers, got {text!r}")
    return values


# ----------------------------------------------------------------- commands
def _output_file(path: str, what: str) -> None:
    """A file to write must not name a directory (a wrong argument, exit 2)."""
    if Path(path).is_dir():
        raise UsageError(f"{what} {path} is a directory; name a file")


def cmd_simulate(args: argparse.Namespace) -> int:
    _output_file(args.out, "--out")
    cfg = _load_config(args.config)
    demos = simulate_demonstrations(args.n, seed=args.seed, config=cfg)
    demos.save(args.out)
    _print(
        f"wrote {len(demos)} demonstrations ({demos.n_samples} samples, dt = {demos.dt:g} s) "
        f"to {args.out}"
    )
    return 0


def cmd_fit_expert(args: argparse.Namespace) -> int:
    _output_file(args.out, "--out")
    cfg = _load_config(args.config)
    track_options = {
        "id_column": args.id_column,
        "time_column": args.time_column,
        "position_columns": args.position_columns,
        "resample": args.resample,
        "max_gap": args.max_gap,
        "coordinates": "lonlat" if args.lonlat else None,
        "jumps": args.jumps,
        "min_speed": args.min_speed,
    }
    flag = {"coordinates": "lonlat"}
    given = [f"--{flag.get(k, k).replace('_', '-')}" for k, v in track_options.items() if v]
    if args.ignore_columns:
        given.append("--ignore-columns")
    if given and not args.demos:
        raise UsageError(f"{', '.join(given)}: these options need a --demos file")
    columns = [g for g in given if g not in ("--resample", "--max-gap")]
    if columns and Path(args.demos).suffix.lower() == ".npz":
        raise UsageError(
            f"{', '.join(columns)}: column options apply to CSV files; {args.demos} is an .npz "
            "file in dbnoil's layout"
        )
    if args.demos:
        _regular_file(args.demos, "--demos", DataFormatError)
    with tqdm(total=2, desc="fit-expert", disable=not _progress(args), leave=False) as bar:
        if args.demos:
            bar.set_postfix_str(f"loading {args.demos}")
            options = {k: v for k, v in track_options.items() if v is not None}
            if args.ignore_columns:
                options["ignore_columns"] = args.ignore_columns
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", DemonstrationsWarning)
                demos = Demonstrations.load(args.demos, **options)
            for w in caught:
                _warn(f"warning: {_one_line(w.message)}")
        else:
            bar.set_postfix_str(f"simulating {args.n} demonstrations")
            demos = simulate_demonstrations(args.n, seed=args.seed, config=cfg)
        bar.update()
        bar.set_postfix_str("NFF + GNG-U + CPDs")
        check_fit_memory(demos.n_samples, demos.dim, cfg)  # before anything is allocated
        expert = fit_expert(demos, cfg, seed=args.seed, world=args.world)
        bar.update()
    expert.metadata["demonstrations"] = (
        str(args.demos) if args.demos else f"simulate_demonstrations({args.n}, seed={args.seed})"
    )
    expert.save(args.out)
    _print(f"wrote {expert!r} to {args.out}")
    world = expert.world
    if world is not None and args.demos:
        _print(
            f"its world: dt {world.dt:g} s, arena half sides "
            f"{[float(f'{h:.4g}') for h in world.half_sizes]} around "
            f"{[round(c, 4) for c in world.arena_center]}, {len(world.goals)} goal region(s), "
            f"time limit {world.max_steps} steps (dbnoil train --model {args.out} uses it)"
        )
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise UsageError(f"--out {args.out} is not a directory")
    expert = _load_expert(args.model)
    _print(expert.summary(top=args.top))
    if args.out:
        out = Path(args.out)
        paths = save_fig2_panels(expert, out)
        expert.plot_fig2(str(out / "fig2.png"))
        _print(f"\nwrote {len(paths) + 1} figures to {out}/")
    return 0


def cmd_query(args: argparse.Namespace) -> int:
    expert = _load_expert(args.model)
    D = 2 * expert.dim
    states = [_parse_vector(s, "--state") for s in args.state]
    for s in states:
        if len(s) not in (D, expert.dim):
            raise UsageError(
                f"--state needs {D} numbers (position and velocity) or {expert.dim} (position), "
                f"got {len(s)}: {s}"
            )
    results = [query(expert, s, k=args.k, top=args.top) for s in states]
    if args.json:
        _print(json.dumps(results, indent=2))
    else:
        for e in results:
            for line in query_lines(e):
                _print(line)
    return 0


def cmd_explain(args: argparse.Namespace) -> int:
    """Events of each trajectory of --demos, explained (dbnoil.expert.explain)."""
    if (args.held_out is None) == (args.threshold is None):
        raise UsageError("give exactly one of --held-out (to calibrate on) and --threshold")
    expert = _load_expert(args.model)
    demos = Demonstrations.load(args.demos)
    if args.held_out is not None:
        cal = calibrate(expert, Demonstrations.load(args.held_out), false_alarm=args.false_alarm,
                        signal=args.signal, seed=args.seed)
    else:
        cal = Calibration(args.signal, args.threshold, float("nan"), 0, 0, args.seed)
    found = explain(expert, demos, calibration=cal)
    if args.json:
        out = [{"id": i, **e.to_dict()} for i, e in zip(demos.ids, found, strict=True)]
        _print(json.dumps(out, allow_nan=False))
    else:
        for i, e in zip(demos.ids, found, strict=True):
            _print(f"trajectory {i}: {e.table()}\n")
    if args.figure:
        plot_explanation(found[0], expert=expert, path=args.figure)
    return 0


#: The episodes of a new ``train`` run without ``--episodes``.
DEFAULT_EPISODES = 4000
#: The share of a run's episodes over which epsilon decays by default
#: (``learner.epsilon_decay_episodes`` = 2,000 of the paper's 4,000 episodes).
EPSILON_DECAY_SHARE = 0.5
#: A ``train`` run's own record: its target episodes (read by ``--resume``).
RUN_FILE = "run.json"


def _write_run_file(out: Path, episodes: int) -> None:
    with atomic_write(out / RUN_FILE, "w") as fh:
        fh.write(json.dumps({"format": "dbnoil-train-run", "episodes": episodes}, indent=2) + "\n")


def _read_run_target(out: Path) -> int | None:
    """The target episodes recorded in ``out/run.json``, or None for a run without one."""

    path = out / RUN_FILE
    if not path.exists():
        return None
    data = read_json_file(path, DataFormatError, max_bytes=2**16, expect=dict)
    episodes = data.get("episodes")
    if (
        data.get("format") != "dbnoil-train-run"
        or not isinstance(episodes, int)
        or isinstance(episodes, bool)
        or not 1 <= episodes <= MAX_EPISODES
    ):
        raise CLIError(
            f"{path}: not a train run record (format and episodes in 1..{MAX_EPISODES:,})"
        )
    return episodes


def cmd_train(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is not a directory")
    if args.resume:
        given = [
            f"--{name}"
            for name in ("model", "policy", "rho", "seed", "config")
            if getattr(args, name) is not None
        ]
        if given:
            raise UsageError(
                f"--resume continues the checkpoint's own settings; drop {', '.join(given)}"
            )
    created = not os.path.lexists(out)
    try:
        # the lock of reproduce's --out too: one run at a time writes into a directory
        with output_lock(out):
            return _train(args, out)
    except BaseException:
        if created:
            _remove_if_only_the_lock(out)
        raise


def _remove_if_only_the_lock(out: Path) -> None:
    """Remove the directory a failed command created, when it holds nothing but the lock."""
    try:
        if os.listdir(out) == [LOCK_NAME]:
            os.unlink(out / LOCK_NAME)
            os.rmdir(out)
    except OSError:
        pass


def _train(args: argparse.Namespace, out: Path) -> int:
    """``dbnoil train`` under the lock of ``out``."""
    ckpt = out / "checkpoint.npz"
    final = out / "learner.npz"
    if args.resume:
        if not ckpt.exists() and not os.path.lexists(ckpt):
            raise UsageError(f"--resume: no checkpoint at {ckpt} (is --out the run's directory?)")
        _regular_file(str(ckpt), "checkpoint", ModelFormatError)
        target = args.episodes
        if target is None:
            target = _read_run_target(out)
            if target is None:
                raise UsageError(
                    f"--resume: {out} records no target (a run of an older dbnoil); give --episodes"
                )
        learner = OILLearner.load(ckpt)
        if learner.episode > target:
            raise UsageError(
                f"--resume: the checkpoint has {learner.episode} episodes, more than --episodes "
                f"{target}"
            )
        episodes = target
        check_learner_memory(learner.config, episodes, expert=learner.expert)
        if args.episodes is not None:
            _write_run_file(out, episodes)
        _print(f"resuming from {ckpt} at episode {learner.episode} (target {episodes})")
    else:
        if final.exists() or ckpt.exists():
            raise UsageError(f"{out} already holds a run; use --resume or another --out")
        episodes = DEFAULT_EPISODES if args.episodes is None else args.episodes
        model = args.model or DEFAULT_MODEL
        seed = DEFAULT_SEED if args.seed is None else args.seed
        if args.model is None and not Path(DEFAULT_MODEL).exists():
            # outside the repository: the default expert is the defaults' fit, made on the spot

            _print(f"{DEFAULT_MODEL} not found here; fitting the default expert (seed 0)")
            demos = simulate_demonstrations(DEFAULT_N_DEMOS, seed=DEFAULT_SEED)
            expert = fit_expert(demos, seed=DEFAULT_SEED)
        else:
            expert = _load_expert(model)
        # the expert's own world and units, with --config's overrides on top
        cfg = _expert_config(expert, args.config)
        updates: dict[str, Any] = {"policy": args.policy or "global"}
        if args.rho is not None:
            updates["rho"] = args.rho
        if not _config_sets(args.config, "learner", "epsilon_decay_episodes"):
            # epsilon decays over the same share of the run as the 2,000 of 4,000 default
            updates["epsilon_decay_episodes"] = max(1, round(EPSILON_DECAY_SHARE * episodes))
        try:
            cfg = cfg.with_updates(learner=updates)
        except ConfigError as exc:  # --rho (the config file's own values were checked above)
            raise UsageError(f"--rho: {_one_line(exc)}") from None
        check_learner_memory(cfg, episodes, expert=expert)
        learner = OILLearner(expert, cfg, seed=seed)
        with atomic_write(out / "config.json", "w") as fh:
            fh.write(json.dumps(cfg.to_dict(), indent=2) + "\n")
        _write_run_file(out, episodes)
    remaining = episodes - learner.episode
    learner.learn(
        remaining,
        progress_bar=_progress(args),
        checkpoint_every=args.checkpoint_every,
        checkpoint_path=ckpt,
    )
    # learn() wrote the final checkpoint too, so that a later --resume continues from here
    learner.build_qstar(seed=DEFAULT_SEED if learner.seed is None else learner.seed)
    learner.save(final)
    learner.log.to_csv(out / "training_log.csv")
    last = min(len(learner.log), 500)
    _print(
        f"trained {learner!r}; success over the last {last} episodes: "
        f"{learner.log.success_rate(last):.3f}; wrote {final} and {out / 'training_log.csv'}"
    )
    return 0


def _held_out(args: argparse.Namespace, learner: OILLearner) -> Demonstrations | None:
    """The ``--held-out`` tracks, read with the track options, resampled to the learner's dt."""
    names = ("id_column", "time_column", "position_columns", "max_gap", "ignore_columns")
    options = {k: getattr(args, k) for k in names if getattr(args, k)}
    given = [f"--{k.replace('_', '-')}" for k in options] + (["--lonlat"] if args.lonlat else [])
    if not args.held_out:
        if given:
            raise UsageError(f"{', '.join(given)}: these options need a --held-out file")
        return None
    if args.lonlat:  # lon/lat into the expert's own frame, the projection fitting recorded
        projection = learner.expert.metadata.get("projection")
        if projection is None:
            raise UsageError("--lonlat: the learner's expert records no projection (fit it with --lonlat)")
        options.update(coordinates="lonlat", projection=projection)
    _regular_file(args.held_out, "--held-out", DataFormatError)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DemonstrationsWarning)
        demos = Demonstrations.load(args.held_out, **options).resample(learner.config.world.dt)
    for w in caught:
        _warn(f"warning: {_one_line(w.message)}")
    return demos


def cmd_evaluate(args: argparse.Namespace) -> int:
    _regular_file(args.learner, "learner", ModelFormatError)
    learner = OILLearner.load(args.learner)
    held_out = _held_out(args, learner)
    n_starts = len(held_out) if held_out is not None else args.starts
    check_learner_memory(learner.config, learner.episode, n_starts=n_starts, expert=learner.expert)
    # the learner's runs are learner.evaluate(n_starts, seed=args.seed)'s, bit for bit
    comparison = compare_with_baselines(
        learner, held_out, n_starts=args.starts, seed=args.seed, table=args.table, warn=False
    )
    me = comparison.scores[0]
    summary: dict[str, Any] = {
        "learner": str(args.learner),
        "table": args.table,
        "starts": comparison.n_starts,
        "seed": args.seed,
        **{k: getattr(me, k) for k in ("success", "lost", "outside", "mean_actions")},
        "mean_r_hat": me.mean_r_hat,
        "reference": comparison.reference,
        "held_out": str(args.held_out) if args.held_out else None,
        "sted": me.sted,
        "sspd": me.sspd,
        "baselines": [asdict(s) for s in comparison.scores[1:]],
        "warnings": list(comparison.warnings),
    }
    for text in comparison.warnings:
        _warn(f"warning: {text}")
    if args.json:
        _print(json.dumps(summary, indent=2))
        return 0
    shapes = (
        f"; against the {comparison.reference}: STED {me.sted:.4g}, SSPD {me.sspd:.4g}"
        if me.sted is not None
        else ""
    )
    _print(
        f"{comparison.n_starts} test starts (epsilon = 0, table {args.table}): success "
        f"{me.success:.3f}, lost {me.lost:.3f}, outside {me.outside:.3f}, "
        f"{me.mean_actions:.1f} actions per episode, mean R_hat {me.mean_r_hat or math.nan:.3f}{shapes}"
    )
    for b in comparison.scores[1:]:
        _print(f"  {b.line()}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    backend = None if args.backend == "loky" else args.backend
    if args.scheduler and backend != "dask":
        raise UsageError("--scheduler only goes with --backend dask")
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise UsageError(f"--out {args.out} is not a directory")
    cfg = _load_config(args.config)
    n_jobs = _capped_n_jobs(args.n_jobs, args.force_n_jobs)
    client = None
    if backend == "dask":
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise CLIError(
                "--backend dask needs dask.distributed: pip install 'dbnoil[cluster]'"
            ) from None
        if args.scheduler:
            client = Client(args.scheduler)
        else:
            workers = n_jobs if n_jobs > 0 else None
            client = Client(LocalCluster(n_workers=workers, threads_per_worker=1))
    elif backend == "ray":
        try:
            from ray.util.joblib import register_ray
        except ImportError:
            raise CLIError("--backend ray needs ray: pip install ray") from None
        register_ray()
    try:
        path = reproduce(
            args.profile,
            seeds=args.seeds,
            n_jobs=n_jobs,
            out=args.out,
            config=cfg,
            backend=backend,
            progress=_progress(args),
            deep=args.deep,
            # off a terminal (no bars): one line per stage, unless --quiet
            status=None if _progress(args) or args.quiet else lambda t: _print(t, flush=True),
        )
    finally:
        if client is not None:
            client.close()
    if args.deep:
        summary = json.loads((Path(args.out) / "deep" / "summary.json").read_text())
        if "skipped" in summary:
            _print(f"PPO skipped: {summary['skipped']}")
    _print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``dbnoil`` command."""

    p = _Parser(
        prog="dbnoil",
        description="Probabilistic incremental imitation learning with Dynamic Bayesian Networks.",
    )
    p.add_argument("--version", action="version", version=f"dbnoil {__version__}")
    debug_help = "show the traceback of an error instead of a one-line message"
    p.add_argument("--debug", action="store_true", help=debug_help)
    # --debug is also accepted after the command; SUPPRESS keeps an absent one from
    # overriding `dbnoil --debug COMMAND`.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=debug_help)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser(
        "simulate", help="simulate teacher demonstrations and save them", parents=[common]
    )
    s.add_argument(
        "--n",
        type=_bounded_int(MAX_DEMOS),
        default=DEFAULT_N_DEMOS,
        help=f"number of demonstrations (at most {MAX_DEMOS:,})",
    )
    s.add_argument("--seed", type=_seed, default=DEFAULT_SEED, help="random seed")
    s.add_argument("--config", help="JSON file with configuration overrides (see Config.to_dict)")
    s.add_argument(
        "--out", type=_demos_file, default="demos.npz", help="output file (.npz or .csv)"
    )
    s.set_defaults(func=cmd_simulate)

    f = sub.add_parser(
        "fit-expert", help="fit the expert DBN from demonstrations", parents=[common]
    )
    f.add_argument(
        "--demos",
        type=_demos_file,
        help="demonstrations file (.npz or .csv); default: simulate them",
    )
    f.add_argument(
        "--n",
        type=_bounded_int(MAX_DEMOS),
        default=DEFAULT_N_DEMOS,
        help=f"demonstrations to simulate (at most {MAX_DEMOS:,})",
    )
    f.add_argument("--id-column", help="--demos: the column of trajectory ids (strings allowed)")
    f.add_argument("--time-column", help="--demos: the column of times (seconds or ISO 8601)")
    f.add_argument(
        "--position-columns",
        type=_position_columns,
        help="--demos: the position columns, comma-separated (1 to 3: x,y or x,y,altitude)",
    )
    f.add_argument(
        "--resample", type=_positive_float, help="--demos: resample every track to this dt (s)"
    )
    f.add_argument(
        "--max-gap", type=_positive_float, help="--demos: split tracks at longer gaps (s)"
    )
    f.add_argument(
        "--ignore-columns",
        type=_column_list,
        help="--demos: further columns that are meant to be unused (comma-separated)",
    )
    f.add_argument("--lonlat", action="store_true", help="--demos: the first two position "
                   "columns are longitude, latitude (degrees), projected to metres")  # fmt: skip
    f.add_argument("--jumps", choices=["warn", "split", "drop"], help="--demos: tracks that "
                   "jump (a step 20x their and the data's median speed): warn, split or drop")  # fmt: skip
    f.add_argument("--min-speed", type=_positive_float, help="--demos: drop tracks whose "
                   "median speed is below this (units/s; m/s with --lonlat)")  # fmt: skip
    f.add_argument(
        "--world",
        choices=["auto", "config", "data"],
        default="auto",
        help="the world the expert carries: the config's, the data's, or the config's when "
        "the data fit in it",
    )
    f.add_argument("--seed", type=_seed, default=DEFAULT_SEED, help="seed for simulation and GNG-U")
    f.add_argument("--config", help="JSON file with configuration overrides")
    f.add_argument("--out", default=DEFAULT_MODEL, help=f"output model (default {DEFAULT_MODEL})")
    f.add_argument(
        "--quiet", action="store_true", help="no progress bar (none is shown off a terminal)"
    )
    f.set_defaults(func=cmd_fit_expert)

    i = sub.add_parser("inspect", help="print a model's summary and draw Fig. 2", parents=[common])
    i.add_argument("model", help="a saved expert model (.npz)")
    i.add_argument("--out", help="directory for the Fig. 2 PNGs (none drawn without it)")
    i.add_argument(
        "--top", type=_positive_int, default=3, help="likely transitions listed per cluster"
    )
    i.set_defaults(func=cmd_inspect)

    q = sub.add_parser(
        "query", help="activated cluster, next-cluster and state predictions", parents=[common]
    )
    q.add_argument("model", help="a saved expert model (.npz)")
    q.add_argument(
        "--state",
        action="append",
        required=True,
        help="a generalized state 'x,y,vx,vy' (or a position 'x,y'); repeat for a batch; "
        "write --state=-3,8 when the first number is negative",
    )
    q.add_argument(
        "--k",
        type=_bounded_int(MAX_K),
        default=1,
        help=f"prediction horizon in steps (at most {MAX_K:,})",
    )
    q.add_argument("--top", type=_positive_int, default=3, help="entries listed per distribution")
    q.add_argument("--json", action="store_true", help="print JSON")
    q.set_defaults(func=cmd_query)

    t = sub.add_parser(
        "train", help="train the OIL learner online from an expert model", parents=[common]
    )
    t.add_argument("--model", default=None, help=f"expert model (default {DEFAULT_MODEL})")
    t.add_argument(
        "--policy",
        choices=["global", "action", "state"],
        default=None,
        help="imitation policy: R_hat (eq. (7), the default), P_dot (eq. (4)) or P_ddot (eq. (6))",
    )
    t.add_argument(
        "--episodes",
        type=_bounded_int(MAX_EPISODES),
        default=None,
        help=f"total training episodes (at most {MAX_EPISODES:,}; default: {DEFAULT_EPISODES:,} "
        "for a new run, the run's own target with --resume); epsilon decays over half of them "
        "unless --config sets learner.epsilon_decay_episodes",
    )
    t.add_argument(
        "--rho",
        type=_positive_float,
        default=None,
        help="Q-table state threshold (units; default: the config's learner.rho, 3)",
    )
    t.add_argument("--seed", type=_seed, default=None, help=f"random seed (default {DEFAULT_SEED})")
    t.add_argument("--config", help="JSON file with configuration overrides")
    t.add_argument("--out", required=True, help="run directory (learner.npz, checkpoint.npz, log)")
    t.add_argument(
        "--checkpoint-every", type=_positive_int, default=500, help="episodes between checkpoints"
    )
    t.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its checkpoint"
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser(
        "evaluate", help="test a trained learner greedily from new starts", parents=[common]
    )
    e.add_argument("learner", help="a saved learner (.npz)")
    e.add_argument(
        "--starts",
        type=_bounded_int(MAX_STARTS),
        default=300,
        help=f"number of test starts (at most {MAX_STARTS:,})",
    )
    e.add_argument("--seed", type=_seed, default=12345, help="seed of the test starts")
    e.add_argument(
        "--table",
        choices=["q", "qstar"],
        default="q",
        help="act on the Q-table (eq. (9), as OILLearner.evaluate does) or on Q* "
        "(eq. (10), the paper's testing stage)",
    )
    e.add_argument(
        "--held-out",
        type=_demos_file,
        help="recorded tracks the expert was not fitted on (.csv or .npz, in the learner's "
        "units): every policy starts where each track starts and is compared with it "
        "(STED, SSPD); resampled to the learner's dt",
    )
    for flag, kind, what in (
        ("--id-column", str, "the column of trajectory ids"),
        ("--time-column", str, "the column of times (s or ISO 8601)"),
        ("--position-columns", _column_list, "the position columns"),
        ("--max-gap", _positive_float, "split tracks at longer gaps (s)"),
        ("--ignore-columns", _column_list, "columns meant to be unused"),
    ):
        e.add_argument(flag, type=kind, help=f"--held-out: {what}")
    e.add_argument("--lonlat", action="store_true", help="--held-out: lon/lat, projected as the expert's")
    e.add_argument(
        "--json",
        action="store_true",
        help="print JSON: success, lost, outside, mean actions, R_hat, and STED and SSPD against "
        "the held-out tracks, the teacher (simulated worlds) or the nearest-starting "
        "demonstration (recorded ones); the same for the baselines (random, behaviour "
        "cloning, nearest goal), and the warnings",
    )
    e.set_defaults(func=cmd_evaluate)

    x = sub.add_parser("explain", help="find and explain abnormal steps of trajectories", parents=[common])
    x.add_argument("model", help="an expert model (.npz)")
    x.add_argument("--demos", type=_demos_file, required=True, help="trajectories to explain (.csv, .npz)")
    x.add_argument("--held-out", type=_demos_file, help="normal demonstrations to calibrate the threshold on")
    x.add_argument("--threshold", type=float, help="the threshold itself, instead of --held-out")
    x.add_argument("--false-alarm", type=float, default=0.01, help="false alarms per step (default 0.01)")
    x.add_argument("--signal", choices=list(SIGNALS), default="log_density", help="the abnormality score")
    x.add_argument("--seed", type=_seed, default=0, help="the MJPF's seed (--signal mjpf)")
    x.add_argument("--figure", help="draw the first trajectory's explanation here (.png)")
    x.add_argument("--json", action="store_true", help="print the events as JSON")
    x.set_defaults(func=cmd_explain)

    r = sub.add_parser(
        "reproduce", help="rerun the paper's experiments and write report.md", parents=[common]
    )
    r.add_argument(
        "--profile",
        choices=["tiny", "quick", "paper"],
        default="quick",
        help="budgets: quick (5 seeds, a first look) or paper (20 seeds, 4,000 episodes, 300 "
        "starts); each tunes every method in each scenario (dbnoil.world.scenarios), then runs them",
    )
    r.add_argument(
        "--seeds",
        type=_bounded_int(MAX_SEEDS),
        default=None,
        help="number of reported seeds (default: 5 for quick, 20 for paper)",
    )
    r.add_argument(
        "--n-jobs",
        type=_n_jobs,
        default=1,
        help="parallel runs (-1: all cores; more than the machine's cores are capped to them "
        "unless --force-n-jobs)",
    )
    r.add_argument(
        "--force-n-jobs",
        action="store_true",
        help="start --n-jobs workers even beyond the machine's cores (e.g. for a remote cluster)",
    )
    r.add_argument("--out", default="out/reproduce", help="output directory (resumed if it exists)")
    r.add_argument("--config", help="JSON file with configuration overrides")
    r.add_argument(
        "--backend",
        choices=["loky", "dask", "ray"],
        default="loky",
        help="joblib backend: local processes, a Dask cluster or Ray",
    )
    r.add_argument("--scheduler", help="address of a running Dask scheduler (with --backend dask)")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no status lines")
    r.add_argument(
        "--deep",
        action="store_true",
        help="also train PPO (Stable-Baselines3, the optional 'deep' extra) with its own budget, "
        "not counted in the profile's time; skipped with the reason when it is not installed",
    )
    r.set_defaults(func=cmd_reproduce)
    return p


def _report(exc: Exception) -> tuple[int, str]:
    """The exit status and the one-line message for an error a command raised."""

    if isinstance(exc, CLIError):
        return exc.exit_status, f"error: {_one_line(exc) or type(exc).__name__}"
    if isinstance(exc, (DbnoilError, OSError)):
        return EXIT_DATA, f"error: {_one_line(exc) or type(exc).__name__}"
    msg = _one_line(exc)
    what = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    return EXIT_DATA, f"internal error: {what} (rerun with --debug for the traceback)"


class _Terminated(BaseException):
    """``SIGTERM`` arrived: the command unwinds as on ``Ctrl-C`` (its temporary files are
    removed on the way), then exits with 143 after one line."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated


def _catch_sigterm() -> Any:
    """Turn ``SIGTERM`` into :class:`_Terminated`; return the previous handler (or None)."""
    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, OSError, AttributeError):  # not the main thread; no SIGTERM
        return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dbnoil`` console command (exit statuses: see the module docstring)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_USAGE
    _reset_output()
    debug = bool(getattr(args, "debug", False))
    _tolerant_streams()
    previous = _catch_sigterm()
    try:
        code = func(args)
        _flush_stdout()
        return code
    except KeyboardInterrupt:
        if debug:
            raise
        _error_line(f"dbnoil {args.command}: interrupted")
        return EXIT_INTERRUPTED
    except _Terminated:
        if debug:
            raise
        _error_line(f"dbnoil {args.command}: terminated (SIGTERM)")
        return EXIT_TERMINATED
    except Exception as exc:  # the last resort: one line, never a traceback
        if debug:
            raise
        code, message = _report(exc)
        _flush_stdout()
        _error_line(f"dbnoil {args.command}: {message}")
        return code
    finally:
        if previous is not None:
            with contextlib.suppress(ValueError, OSError):
                signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
