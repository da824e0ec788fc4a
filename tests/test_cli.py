"""The ``dbnoil`` command line: each command, and one-line errors for bad arguments.

Exit statuses (see :mod:`dbnoil.cli`): 2 for a wrong argument (argparse's usage errors
and the checks it cannot make), 1 for a bad file, model or data (a bad ``--config``
file included) and for any unexpected error, reported as ``internal error``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import dbnoil.cli
from dbnoil.cli import build_parser, main

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = REPO / "models" / "expert_default.npz"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse exits on usage errors and --help
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0], err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, err)


def subcommands() -> list[str]:
    parser = build_parser()
    (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(action.choices)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "expert.npz"
    assert main(["fit-expert", "--n", "30", "--seed", "1", "--out", str(path), "--quiet"]) == 0
    return path


def train_argv(model: Path, out: Path, episodes: int, *extra: str) -> list[str]:
    """A ``train`` command line; with ``--resume`` the run's own model is used (no ``--model``)."""
    model_arg = [] if "--resume" in extra else ["--model", str(model)]
    return [
        "train", *model_arg, "--episodes", str(episodes), "--checkpoint-every", "10",
        "--out", str(out), "--quiet", *extra,
    ]  # fmt: skip


@pytest.fixture(scope="module")
def run30(tmp_path_factory, model_path) -> Path:
    """A 30-episode training run directory (do not modify it: copy it)."""
    out = tmp_path_factory.mktemp("cli") / "run30"
    assert main(train_argv(model_path, out, 30)) == 0
    return out


# ------------------------------------------------------------------ the commands
def test_simulate_writes_loadable_demonstrations(tmp_path, capsys) -> None:
    from dbnoil.data.demonstrations import Demonstrations

    for suffix in ("npz", "csv"):
        out = tmp_path / f"demos.{suffix}"
        code, text, _ = run(capsys, "simulate", "--n", "5", "--seed", "2", "--out", str(out))
        assert code == 0 and "5 demonstrations" in text
        assert len(Demonstrations.load(out)) == 5


def test_fit_expert_from_a_demonstrations_file(tmp_path, capsys) -> None:
    from dbnoil.expert.dbn import ExpertDBN

    demos = tmp_path / "d.csv"
    assert main(["simulate", "--n", "15", "--seed", "3", "--out", str(demos)]) == 0
    out = tmp_path / "m.npz"
    code, text, _ = run(capsys, "fit-expert", "--demos", str(demos), "--out", str(out), "--quiet")
    assert code == 0 and "ExpertDBN" in text
    assert ExpertDBN.load(out).check_model()


def test_inspect_prints_summary_and_draws_fig2(tmp_path, capsys, model_path) -> None:
    code, text, _ = run(capsys, "inspect", str(model_path), "--out", str(tmp_path / "figs"))
    assert code == 0 and "clusters" in text
    pngs = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert pngs == [
        "fig2.png",
        "fig2a_clusters.png",
        "fig2b_mean_velocity.png",
        "fig2c_cluster_graph.png",
        "fig2d_transition_matrix.png",
    ]


def test_query_matches_the_python_api(capsys, model_path) -> None:
    from dbnoil.expert.dbn import ExpertDBN

    expert = ExpertDBN.load(model_path)
    code, text, _ = run(
        capsys, "query", str(model_path), "--state", "10,5,-1,-0.5", "--state=-3,8", "--k", "2",
        "--json",
    )  # fmt: skip
    assert code == 0
    res = json.loads(text)
    assert res[0]["activated_cluster"] == expert.activated_cluster(np.array([10, 5, -1, -0.5]))
    assert res[1]["activated_cluster"] == expert.activated_cluster(np.array([-3.0, 8.0]))
    nxt = expert.next_cluster_distribution(res[0]["activated_cluster"], 2)
    assert res[0]["next_cluster"] == int(np.argmax(nxt))
    pred = expert.predict(np.array([10, 5, -1, -0.5]), res[0]["activated_cluster"], 2)
    np.testing.assert_allclose(res[0]["predicted_state_mean"], pred.gaussian.mean)
    code, text, _ = run(capsys, "query", str(model_path), "--state", "1,2,0,0")
    assert code == 0 and "activated cluster" in text


def test_train_resumes_to_exactly_the_uninterrupted_run(
    tmp_path, capsys, model_path, run30
) -> None:
    from dbnoil.learner.oil import OILLearner

    assert sorted(p.name for p in run30.iterdir()) == [
        ".lock",  # the lock of the directory (dbnoil._core.locking), kept for the next run
        "checkpoint.npz",
        "config.json",
        "learner.npz",
        "run.json",
        "training_log.csv",
    ]
    assert OILLearner.load(run30 / "learner.npz").episode == 30
    resumed = tmp_path / "resumed"
    shutil.copytree(run30, resumed)
    code, text, _ = run(capsys, *train_argv(model_path, resumed, 50, "--resume"))
    assert code == 0 and "resuming from" in text and "episode 30" in text
    straight = tmp_path / "straight"
    # the resumed run keeps its own epsilon decay (fitted to its first 30 episodes)
    decay = json.loads((run30 / "config.json").read_text())["learner"]["epsilon_decay_episodes"]
    assert decay == 15
    cfg = tmp_path / "decay.json"
    cfg.write_text(json.dumps({"learner": {"epsilon_decay_episodes": decay}}))
    code, _, _ = run(capsys, *train_argv(model_path, straight, 50, "--config", str(cfg)))
    assert code == 0
    a = OILLearner.load(resumed / "learner.npz")
    b = OILLearner.load(straight / "learner.npz")
    assert a.episode == b.episode == 50
    assert a.q_table.shape == b.q_table.shape
    assert np.array_equal(a.q_table, b.q_table)

    def log(run_dir: Path) -> list[list[str]]:  # every column but the wall time
        rows = [line.split(",") for line in (run_dir / "training_log.csv").read_text().splitlines()]
        assert rows[0][-1] == "wall_time"
        return [row[:-1] for row in rows]

    assert log(resumed) == log(straight)
    assert len(log(resumed)) == 51  # a header and 50 episodes


def test_train_refuses_to_overwrite_a_run_and_to_resume_without_a_checkpoint(
    tmp_path, capsys, model_path, run30
) -> None:
    def files() -> dict[str, int]:  # every file but the lock, which the refusal takes
        return {p.name: p.stat().st_mtime_ns for p in run30.iterdir() if p.name != ".lock"}

    before = files()
    code, _, err = run(capsys, *train_argv(model_path, run30, 40))
    assert code == 2
    assert_one_line_error(err, "already holds a run", "--resume")
    assert files() == before
    code, _, err = run(capsys, *train_argv(model_path, run30, 20, "--resume"))
    assert code == 2  # the checkpoint is at 30 episodes, past --episodes 20
    assert_one_line_error(err, "--resume", "30")
    code, _, err = run(capsys, *train_argv(model_path, tmp_path / "empty", 40, "--resume"))
    assert code == 2
    assert_one_line_error(err, "--resume", "no checkpoint")
    assert not (tmp_path / "empty").exists()


def test_evaluate_prints_the_python_api_results(capsys, run30) -> None:
    from dbnoil.learner.oil import OILLearner

    learner = run30 / "learner.npz"
    code, text, _ = run(capsys, "evaluate", str(learner), "--starts", "6", "--seed", "4", "--json")
    assert code == 0
    summary = json.loads(text)
    assert set(summary) == {
        "learner", "table", "starts", "seed", "success", "lost", "outside", "mean_actions",
        "mean_r_hat", "reference", "held_out", "sted", "sspd", "baselines", "warnings",
    }  # fmt: skip
    assert summary["reference"] == "teacher" and summary["sted"] > 0
    assert summary["learner"] == str(learner) and summary["held_out"] is None
    # one default for Python and the command line: the Q-table
    assert (summary["table"], summary["starts"], summary["seed"]) == ("q", 6, 4)
    assert math.isclose(summary["success"] + summary["lost"] + summary["outside"], 1.0)
    assert summary["mean_actions"] >= 1 and 0 <= summary["mean_r_hat"] <= 1
    ref = OILLearner.load(learner).evaluate(6, seed=4)
    assert summary["success"] == ref.rate("success")
    assert summary["mean_actions"] == float(np.mean(ref.n_actions))
    names = [b["name"] for b in summary["baselines"]]
    assert names == ["random", "behaviour cloning", "nearest goal"]
    assert all(b["sted"] is not None and b["sspd"] is not None for b in summary["baselines"])
    code, text, _ = run(capsys, "evaluate", str(learner), "--starts", "3", "--table", "qstar")
    assert code == 0 and "3 test starts" in text and "table qstar" in text
    assert "  random: success" in text and "  nearest goal: success" in text
    assert "  behaviour cloning: success" in text


def test_evaluate_on_held_out_tracks_compares_every_policy_with_them(
    capsys, run30, tmp_path
) -> None:
    from dbnoil.world.teacher import simulate_demonstrations

    held = tmp_path / "held.csv"
    simulate_demonstrations(4, seed=99).save(held)
    code, text, err = run(
        capsys, "evaluate", str(run30 / "learner.npz"), "--held-out", str(held), "--json"
    )
    assert code == 0, err
    summary = json.loads(text)
    assert summary["reference"] == "held-out tracks" and summary["starts"] == 4
    assert summary["held_out"] == str(held) and summary["sted"] > 0
    assert [b["name"] for b in summary["baselines"]] == ["random", "behaviour cloning", "nearest goal"]
    code, _, err = run(capsys, "evaluate", str(run30 / "learner.npz"), "--id-column", "id")
    assert code == 2 and "--held-out" in err


def test_evaluate_a_bad_learner_file_exits_1(tmp_path, capsys, model_path) -> None:
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"PK\x03\x04 truncated")
    for path in (tmp_path / "missing.npz", garbage, model_path):  # an expert is not a learner
        code, _, err = run(capsys, "evaluate", str(path), "--starts", "2")
        assert code == 1, path
        assert_one_line_error(err, "dbnoil evaluate: error:")


def test_reproduce_tiny_end_to_end(tmp_path, capsys, tiny_reproduction) -> None:
    """The command on the session's tiny reproduction (its runs are reused, the tables,
    figures and report are written again): the CLI's path, without running it twice."""
    out = tmp_path / "repro"
    shutil.copytree(tiny_reproduction, out)
    (out / "report.md").unlink()
    code, text, _ = run(capsys, "reproduce", "--profile", "tiny", "--out", str(out), "--quiet")
    assert code == 0 and str(out / "report.md") in text
    report = (out / "report.md").read_text()
    assert report.startswith("#") and "OIL" in report


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--n", "0"],
        ["simulate", "--n", "many"],
        ["simulate", "--n", "1000000000"],
        ["fit-expert", "--seed", "-3"],
        ["query", "MODEL"],  # --state missing
        ["query", "MODEL", "--state", "1,2,3"],  # neither 2 nor 4 numbers
        ["query", "MODEL", "--state", "a,b"],
        ["query", "MODEL", "--state", "nan,1"],
        ["query", "MODEL", "--state", ","],
        ["query", "MODEL", "--state", "1,2", "--k", "1000000"],
        ["train", "--out", "OUT", "--episodes", "100000000"],
        ["train", "--out", "OUT", "--rho", "nan"],
        ["evaluate", "MODEL", "--starts", "1000000000"],
        ["evaluate", "MODEL", "--starts", "-1"],
        ["reproduce", "--profile", "nope"],
        ["reproduce", "--profile", "tiny", "--scheduler", "tcp://nowhere:1", "--out", "OUT"],
        ["reproduce", "--seeds", "1000000"],
        ["reproduce", "--n-jobs", "0"],
        ["train", "--model", "MODEL", "--out", "OUT", "--episodes", "2", "--rho", "1e7"],
        ["fit-expert", "--demos", "demos.npz", "--id-column", "vessel", "--out", "OUT"],
        ["fit-expert", "--demos", "demos.csv", "--position-columns", "a,b,c,d"],
        ["simulate", "--seed", "99999999999999999999", "--out", "OUT"],
        ["train", "--out", "OUT", "--seed", str(2**63)],
        ["simulate", "--out", "x.txt"],
        ["fit-expert", "--demos", "demos.txt"],
        ["inspect", "MODEL", "--out", "FILE"],
        ["train", "--out", "FILE", "--episodes", "2"],
        ["reproduce", "--profile", "tiny", "--out", "FILE"],
        ["simulate", "--n", "2", "--out", "DIR"],
        ["fit-expert", "--n", "2", "--out", "DIR"],
        ["nonsense"],
        ["inspect"],
        [],
    ],
)
def test_bad_arguments_get_one_line_and_exit_2(tmp_path, capsys, model_path, argv) -> None:
    (tmp_path / "file").write_text("a file, not a directory")
    (tmp_path / "dir.npz").mkdir()
    swap = {
        "MODEL": str(model_path),
        "OUT": str(tmp_path / "out"),
        "FILE": str(tmp_path / "file"),
        "DIR": str(tmp_path / "dir.npz"),
    }
    code, out, err = run(capsys, *(swap.get(a, a) for a in argv))
    assert code == 2
    if argv:
        assert_one_line_error(err)
    else:
        assert "usage: dbnoil" in out  # no command: the help
    assert not (tmp_path / "out").exists()


def test_bad_files_get_one_line_and_exit_1(tmp_path, capsys, model_path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    cases = [
        ["inspect", str(tmp_path / "missing.npz")],
        ["inspect", str(bad)],
        ["query", str(bad), "--state", "1,2"],
        ["train", "--model", str(bad), "--out", str(tmp_path / "run")],
        ["fit-expert", "--demos", str(tmp_path / "none.csv"), "--out", str(tmp_path / "m.npz")],
        ["simulate", "--config", str(tmp_path / "none.json")],
    ]
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"teacher": {"lam": 5.0}}))
    cases.append(["simulate", "--config", str(cfg), "--out", str(tmp_path / "x.npz")])
    for argv in cases:
        code, _, err = run(capsys, *argv)
        assert code == 1, argv
        assert_one_line_error(err)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('{"world": {"goal": "ab"}}', "world.goal"),
        ('{"world": {"goal": [1, 2, 3]}}', "world.goal"),
        ('{"world": {"dt": "x"}}', "world.dt"),
        ('{"world": {"dt": "0.5"}}', "world.dt"),
        ('{"world": {"dt": NaN}}', "non-finite number NaN"),
        ('{"world": {"max_speed": Infinity}}', "non-finite number Infinity"),
        ('{"world": {"max_steps": true}}', "world.max_steps"),
        ('{"world": {"start_radius": null}}', "world.start_radius"),
        ('{"learner": {"rho": false}}', "learner.rho"),
        ('{"learner": {"policy": ["global"]}}', "learner.policy"),
        ('{"gng": {"max_nodes": 40.5}}', "gng.max_nodes"),
        ('{"experiment": {"demo_seed": "0"}}', "experiment.demo_seed"),
        ('{"world": {"size": 3}}', "size"),
        ('{"world": 3}', "world"),
        ('{"wrld": {}}', "wrld"),
        ("[1, 2]", "JSON object"),
        ('{"world": ', "not valid JSON"),
        ('{"world": {"dt": 0.25, "dt": 0.5}}', "duplicate key 'dt'"),
        ('{"learner": {"cost_scale": 1e-300}}', "learner.cost_scale"),
        ('{"world": {"max_steps": 1000000000}}', "world.max_steps"),
        ('{"world": {"max_steps": ' + "7" * 5000 + "}}", "digits"),
    ],
)
def test_bad_config_files_get_one_line_and_exit_1(tmp_path, capsys, text, field) -> None:
    """A --config file is a file: its bad values are exit 1, naming the file and the field."""
    cfg = tmp_path / "cfg.json"
    cfg.write_text(text)
    out = tmp_path / "x.npz"
    for cmd in (["simulate", "--n", "2"], ["train", "--model", str(DEFAULT_MODEL)]):
        code, _, err = run(capsys, *cmd, "--config", str(cfg), "--out", str(out))
        assert code == 1, (cmd, text)
        assert_one_line_error(err, str(cfg), field)
        assert not out.exists()


def test_unexpected_errors_get_one_line_unless_debug(capsys, monkeypatch) -> None:
    def boom(args):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(dbnoil.cli, "cmd_simulate", boom)
    code, _, err = run(capsys, "simulate")
    assert code == 1
    assert err.strip() == (
        "dbnoil simulate: internal error: RuntimeError: boom second line "
        "(rerun with --debug for the traceback)"
    )
    for argv in (["--debug", "simulate"], ["simulate", "--debug"]):
        with pytest.raises(RuntimeError, match="boom"):
            main(argv)

    def oom(args):
        raise MemoryError

    monkeypatch.setattr(dbnoil.cli, "cmd_evaluate", oom)
    code, _, err = run(capsys, "evaluate", "learner.npz")
    assert code == 1
    assert err.strip().startswith("dbnoil evaluate: internal error: MemoryError (rerun with")


def test_help_on_every_command(capsys) -> None:
    commands = subcommands()
    assert {"simulate", "fit-expert", "inspect", "query", "train", "evaluate", "reproduce"} <= set(
        commands
    )
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "usage: dbnoil" in out and "--debug" in out
    for cmd in commands:
        assert cmd in out
        code, out_cmd, _ = run(capsys, cmd, "--help")
        assert code == 0 and f"usage: dbnoil {cmd}" in out_cmd, cmd


def test_the_command_line_starts_without_heavy_imports() -> None:
    """The CLI imports its commands at module top; ``dbnoil --help`` (and every
    command's ``--help``) must still load none of the heavy dependencies."""
    heavy = ("numba", "matplotlib", "pgmpy", "scipy.stats", "torch", "pandas")
    code = (
        "import sys, json, contextlib, io\n"
        "from dbnoil.cli import main\n"
        "for argv in (['--help'], ['train', '--help'], ['reproduce', '--help']):\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        try:\n"
        "            main(argv)\n"
        "        except SystemExit:\n"
        "            pass\n"
        f"print(json.dumps([m for m in {heavy!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == [], f"dbnoil --help imported {out.stdout}"


def test_console_script_is_installed() -> None:
    exe = shutil.which("dbnoil") or str(Path(sys.executable).with_name("dbnoil"))
    if not Path(exe).exists():
        pytest.skip("the console script is not installed in this environment")
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("dbnoil ")
    bad = subprocess.run([exe, "evaluate", "x.npz", "--starts", "1000000000"], capture_output=True)
    assert bad.returncode == 2 and len(bad.stderr.decode().strip().splitlines()) == 1


def test_committed_default_model_regenerates_identically(tmp_path) -> None:
    """models/expert_default.npz is what `dbnoil fit-expert` produces with the defaults."""
    from dbnoil.expert.dbn import ExpertDBN

    out = tmp_path / "expert_default.npz"
    assert main(["fit-expert", "--out", str(out), "--quiet"]) == 0
    regenerated = ExpertDBN.load(out)
    committed = ExpertDBN.load(DEFAULT_MODEL)
    # the same clustering, counts and transition matrix exactly; the Gaussians to the
    # last bits a numpy or BLAS build rounds differently (numpy 2.4 on this machine
    # differs from the build that wrote the file by at most 1.1e-16 in 39 covariances)
    assert regenerated.equals(committed, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(regenerated.training.labels, committed.training.labels)
    np.testing.assert_array_equal(regenerated.transition_matrix, committed.transition_matrix)
    assert regenerated.metadata == committed.metadata


def test_train_outside_the_repository_fits_the_default_expert(
    tmp_path, monkeypatch, capsys
) -> None:
    from dbnoil.expert.dbn import ExpertDBN
    from dbnoil.learner.oil import OILLearner

    monkeypatch.chdir(tmp_path)
    code, text, _ = run(capsys, "train", "--episodes", "5", "--out", "run", "--quiet")
    assert code == 0 and "fitting the default expert" in text
    learner = OILLearner.load(tmp_path / "run" / "learner.npz")
    assert learner.expert.equals(ExpertDBN.load(DEFAULT_MODEL), rtol=1e-12, atol=1e-15)


def test_resume_refuses_settings_it_would_ignore(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert (
        main(["train", "--episodes", "10", "--checkpoint-every", "5", "--out", str(out), "--quiet"])
        == 0
    )
    for extra in (["--rho", "2"], ["--policy", "state"], ["--seed", "3"]):
        code, _, err = run(
            capsys, "train", "--episodes", "20", "--out", str(out), "--resume", "--quiet", *extra
        )
        assert code == 2 and extra[0] in err
    code, _, _ = run(capsys, "train", "--episodes", "20", "--out", str(out), "--resume", "--quiet")
    assert code == 0


# ------------------------------------------------------------------ issue 11 and 12 edges
def _in_thread(fn, timeout: float = 20.0):
    """Run ``fn`` in a daemon thread; fail (not hang) if it does not return in ``timeout`` s."""
    import threading

    box: list = []
    worker = threading.Thread(target=lambda: box.append(fn()), daemon=True)
    worker.start()
    worker.join(timeout)
    assert not worker.is_alive(), "the command blocked"
    return box[0]


@pytest.fixture()
def not_files(tmp_path) -> dict[str, Path]:
    """A FIFO, a directory, /dev/zero and a symlink to it, all with a file suffix."""
    import os

    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)
    directory = tmp_path / "dir.npz"
    directory.mkdir()
    link = tmp_path / "zero.npz"
    link.symlink_to("/dev/zero")
    return {"fifo": fifo, "directory": directory, "dev-zero": Path("/dev/zero"), "link": link}


@pytest.mark.parametrize(
    "argv",
    [
        ["inspect", "PATH"],
        ["evaluate", "PATH", "--starts", "2"],
        ["query", "PATH", "--state", "1,2"],
        ["fit-expert", "--demos", "DEMOS", "--out", "OUT"],
        ["train", "--model", "PATH", "--out", "OUT", "--episodes", "2"],
        ["simulate", "--config", "PATH", "--out", "OUT"],
    ],
    ids=lambda a: a[0],
)
def test_non_regular_files_get_one_line_and_exit_1_at_once(tmp_path, capsys, not_files, argv):
    import time

    for kind, path in not_files.items():
        demos = path if path.suffix else tmp_path / "dev-zero.csv"
        if not path.suffix:  # /dev/zero itself: a .csv symlink name for --demos
            demos.symlink_to("/dev/zero")
        swap = {"PATH": str(path), "DEMOS": str(demos), "OUT": str(tmp_path / "o.npz")}
        t0 = time.perf_counter()
        code, _, err = _in_thread(lambda swap=swap: run(capsys, *(swap.get(a, a) for a in argv)))
        assert time.perf_counter() - t0 < 10
        assert code == 1, (kind, argv, err)
        assert_one_line_error(err)
        words = {"fifo": "FIFO", "directory": "directory", "dev-zero": "device", "link": "device"}
        assert words[kind] in err, (kind, err)
        assert not (tmp_path / "o.npz").exists()
        if not path.suffix:
            demos.unlink()


def test_resume_without_episodes_continues_to_the_runs_target(
    tmp_path, capsys, model_path, monkeypatch
):
    """An interrupted 24-episode run resumed without --episodes ends where the straight run ends."""
    import dbnoil
    from dbnoil.learner.oil import OILLearner as Learner

    real_learn = dbnoil.OILLearner.learn
    interrupted = tmp_path / "interrupted"

    def stop_after_ten(self, episodes, **kwargs):
        real_learn(self, min(episodes, 10), **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(dbnoil.OILLearner, "learn", stop_after_ten)
    argv = ["train", "--model", str(model_path), "--episodes", "24", "--checkpoint-every", "5"]
    code, _, _ = run(capsys, *argv, "--out", str(interrupted), "--quiet")
    assert code == 130
    monkeypatch.setattr(dbnoil.OILLearner, "learn", real_learn)
    assert Learner.load(interrupted / "checkpoint.npz").episode == 10
    assert json.loads((interrupted / "run.json").read_text())["episodes"] == 24
    code, text, _ = run(capsys, "train", "--out", str(interrupted), "--resume", "--quiet")
    assert code == 0 and "episode 10 (target 24)" in text
    straight = tmp_path / "straight"
    assert main([*argv, "--out", str(straight), "--quiet"]) == 0
    a = Learner.load(interrupted / "learner.npz")
    b = Learner.load(straight / "learner.npz")
    assert a.episode == b.episode == 24
    assert np.array_equal(a.q_table, b.q_table)
    # a finished run leaves a final checkpoint (24 is no multiple of 5): resuming goes on from it
    assert Learner.load(straight / "checkpoint.npz").episode == 24
    code, text, _ = run(capsys, "train", "--out", str(straight), "--resume", "--episodes", "26",
                        "--quiet")  # fmt: skip
    assert code == 0 and "episode 24 (target 26)" in text
    assert json.loads((straight / "run.json").read_text())["episodes"] == 26
    # a run without a recorded target needs --episodes
    (straight / "run.json").unlink()
    code, _, err = run(capsys, "train", "--out", str(straight), "--resume", "--quiet")
    assert code == 2
    assert_one_line_error(err, "--episodes")


def test_epsilon_decay_follows_the_episodes(tmp_path, capsys, model_path):
    out = tmp_path / "short"
    assert main(["train", "--model", str(model_path), "--episodes", "30", "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["learner"]["epsilon_decay_episodes"] == 15
    from dbnoil.config import Config

    eps = Config.from_dict(cfg).learner
    log = (out / "training_log.csv").read_text().splitlines()
    column = log[0].split(",").index("epsilon")
    last = float(log[-1].split(",")[column])
    assert last == pytest.approx(eps.epsilon_end)  # fully decayed by the end of the run
    own = tmp_path / "cfg.json"
    own.write_text('{"learner": {"epsilon_decay_episodes": 7}}')
    out2 = tmp_path / "own"
    assert main(["train", "--model", str(model_path), "--episodes", "8", "--config", str(own),
                 "--out", str(out2), "--quiet"]) == 0  # fmt: skip
    assert json.loads((out2 / "config.json").read_text())["learner"]["epsilon_decay_episodes"] == 7


def test_help_shows_the_defaults(capsys):
    code, text, _ = run(capsys, "train", "--help")
    text = " ".join(text.split())  # undo the line wrapping
    assert code == 0 and "(default: 500)" in text and "default: 4,000" in text
    code, text, _ = run(capsys, "evaluate", "--help")
    text = " ".join(text.split())
    assert "(default: 300)" in text and "(default: 12345)" in text and "(default: q)" in text
    code, text, _ = run(capsys, "reproduce", "--help")
    text = " ".join(text.split())
    assert "(default: quick)" in text and "(default: loky)" in text
    parser = build_parser()
    (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in action.choices.items():
        helps = " ".join(sub.format_help().split())
        for a in sub._actions:
            if a.option_strings and a.default not in (None, False, argparse.SUPPRESS):
                assert a.help and ("default" in a.help or f"(default: {a.default})" in helps), (
                    name,
                    a.dest,
                )


def test_no_progress_bar_off_a_terminal(tmp_path, capsys, model_path):
    code, _, err = run(capsys, "train", "--model", str(model_path), "--episodes", "3",
                       "--out", str(tmp_path / "r"))  # fmt: skip
    assert code == 0 and err == ""  # no --quiet: stderr is not a terminal here


def _dbnoil(*argv, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dbnoil", *argv], cwd=REPO, **kwargs)


def test_closed_stdout_is_no_failure_and_the_figures_are_written(tmp_path, model_path):
    """`dbnoil inspect MODEL --out figs | head`: exit 0, no "Broken pipe", figures written."""
    figs = tmp_path / "figs"
    proc = _dbnoil("inspect", str(model_path), "--out", str(figs), stdout=subprocess.PIPE,
                   stderr=subprocess.PIPE)  # fmt: skip
    proc.stdout.close()  # the reader goes away before anything is written
    err = proc.stderr.read().decode()
    assert proc.wait(120) == 0, err
    assert "Broken pipe" not in err and err == ""
    assert len(list(figs.glob("*.png"))) == 5
    # output far beyond a pipe's buffer: the write fails mid-command, which goes on
    states = [f"--state={i % 20 - 10},{i % 7},0.5,0.25" for i in range(400)]
    proc = _dbnoil("query", str(model_path), *states, "--json", stdout=subprocess.PIPE,
                   stderr=subprocess.PIPE)  # fmt: skip
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(120) == 0 and err == "" and first.startswith(b"[")


def test_unencodable_output_is_no_failure(tmp_path):
    """A file name that is not UTF-8, or an ASCII-only stdout: exit 0, the file written."""
    import os

    name = os.fsencode(tmp_path) + b"/\xff\xfe.npz"
    proc = _dbnoil("simulate", "--n", "2", "--out", name, stdout=subprocess.PIPE,
                   stderr=subprocess.PIPE)  # fmt: skip
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert b"\\udcff" in out and os.path.exists(name)
    env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    target = tmp_path / "d\u00e9mos.csv"
    proc = _dbnoil("simulate", "--n", "2", "--out", str(target), stdout=subprocess.PIPE,
                   stderr=subprocess.PIPE, env=env)  # fmt: skip
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert target.exists() and b"d\\xe9mos.csv" in out


def test_train_and_evaluate_refuse_what_memory_cannot_hold(tmp_path, capsys, monkeypatch, run30):
    model = str(DEFAULT_MODEL)
    monkeypatch.setenv("DBNOIL_MEMORY_LIMIT", str(2**20))  # 1 MiB
    out = tmp_path / "run"
    code, _, err = run(capsys, "train", "--model", model, "--episodes", "50", "--out", str(out))
    assert code == 1
    assert_one_line_error(err, "needs an estimated", "1.0 MiB available", "DBNOIL_MEMORY_LIMIT")
    assert not out.exists()
    code, _, err = run(capsys, "evaluate", str(run30 / "learner.npz"), "--starts", "100000")
    assert code == 1
    assert_one_line_error(err, "needs an estimated")


# ------------------------------------------------------------------ locks, signals, streams
HOLD_LOCK = """
import sys, time
from dbnoil._core.locking import output_lock
with output_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_train_takes_the_lock_of_its_out_directory(tmp_path, capsys, model_path) -> None:
    """A second train (or a reproduction) into the --out of a running one refuses at once,
    naming the first; nothing is written."""
    out = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out)], stdout=subprocess.PIPE,
                              text=True)  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        code, _, err = run(capsys, *train_argv(model_path, out, 5))
        assert code == 1
        assert_one_line_error(err, f"pid {holder.pid}", "in use")
        assert sorted(p.name for p in out.iterdir()) == [".lock"]
    finally:
        holder.kill()
        holder.wait(20)


def test_a_symlinked_lock_is_never_followed(tmp_path, capsys, model_path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / ".lock")
    for argv in (
        ["reproduce", "--profile", "tiny", "--out", str(out), "--quiet"],
        train_argv(model_path, out, 5),
    ):
        code, _, err = run(capsys, *argv)
        assert code == 1
        assert_one_line_error(err, "symbolic link")
        assert victim.read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_a_closed_stdout_is_no_failure(tmp_path) -> None:
    """``dbnoil simulate ... >&-``: the file is written, exit 0, nothing on stderr."""
    out = tmp_path / "x.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "dbnoil", "simulate", "--n", "3", "--out", str(out)],
        preexec_fn=lambda: os.close(1),
        capture_output=False,
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert out.exists()


def test_sigterm_gets_one_line_and_exit_143(tmp_path, model_path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dbnoil", *train_argv(model_path, out, 100_000)],
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not (out / "config.json").exists():  # under the lock, training started
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143
    lines = err.strip().splitlines()
    assert lines == ["dbnoil train: terminated (SIGTERM)"], err
    assert not [p for p in out.iterdir() if p.name.endswith(".dbnoil-tmp")]


def test_n_jobs_is_capped_at_the_cores_unless_forced(capsys, monkeypatch) -> None:
    from dbnoil.cli import _arguments

    monkeypatch.setattr(_arguments, "available_cores", lambda: 2)
    assert _arguments._capped_n_jobs(12, force=False) == 2
    assert "using 2" in capsys.readouterr().err
    assert _arguments._capped_n_jobs(12, force=True) == 12
    assert _arguments._capped_n_jobs(2, force=False) == 2
    assert _arguments._capped_n_jobs(-1, force=False) == -1  # joblib's "all cores"
    assert capsys.readouterr().err == ""
    assert 1 <= _arguments.available_cores() <= (os.cpu_count() or 1)


def test_reproduce_off_a_terminal_prints_one_status_line_per_stage(
    capsys, tiny_reproduction, tmp_path
) -> None:
    import shutil

    out = tmp_path / "tiny"
    shutil.copytree(tiny_reproduction, out)  # every run reused: the stages are quick
    code, text, _ = run(capsys, "reproduce", "--profile", "tiny", "--out", str(out))
    assert code == 0
    stages = [line.split(":")[0] for line in text.splitlines() if ": " in line]
    assert stages[:4] == ["worlds", "tuning", "runs", "report"], text
    assert "reused" in text and text.strip().endswith("report.md")
    code, text, _ = run(capsys, "reproduce", "--profile", "tiny", "--out", str(out), "--quiet")
    assert code == 0 and "worlds:" not in text


def test_query_explains_an_activation_that_differs_from_the_posterior_mode(
    capsys, model_path
) -> None:
    from dbnoil.expert.dbn import ExpertDBN

    expert = ExpertDBN.load(model_path)
    rng = np.random.default_rng(0)
    for x in rng.uniform(-20, 20, (400, 4)) * np.array([1, 1, 0.2, 0.2]):
        if int(expert.activated_cluster(x)) != int(np.argmax(expert.cluster_posterior(x))):
            break
    else:
        pytest.skip("no state where eq. (5) and the posterior mode differ")
    state = ",".join(f"{v:.6f}" for v in x)
    code, text, _ = run(capsys, "query", str(model_path), f"--state={state}")
    assert code == 0 and "the posterior's mode is" in text and "nearest centroid" in text
