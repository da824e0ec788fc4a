"""The ``dbnoil`` command line: each command, and one-line errors for bad arguments.

Exit statuses (see :mod:`dbnoil.cli`): 2 for a wrong argument (argparse's usage errors
and the checks it cannot make), 1 for a bad file, model or data (a bad ``--config``
file included) and for any unexpected error, reported as ``internal error``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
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
    from dbnoil.demonstrations import Demonstrations

    for suffix in ("npz", "csv"):
        out = tmp_path / f"demos.{suffix}"
        code, text, _ = run(capsys, "simulate", "--n", "5", "--seed", "2", "--out", str(out))
        assert code == 0 and "5 demonstrations" in text
        assert len(Demonstrations.load(out)) == 5


def test_fit_expert_from_a_demonstrations_file(tmp_path, capsys) -> None:
    from dbnoil.dbn import ExpertDBN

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
    from dbnoil.dbn import ExpertDBN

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
    from dbnoil.learner import OILLearner

    assert sorted(p.name for p in run30.iterdir()) == [
        "checkpoint.npz",
        "config.json",
        "learner.npz",
        "training_log.csv",
    ]
    assert OILLearner.load(run30 / "learner.npz").episode == 30
    resumed = tmp_path / "resumed"
    shutil.copytree(run30, resumed)
    code, text, _ = run(capsys, *train_argv(model_path, resumed, 50, "--resume"))
    assert code == 0 and "resuming from" in text and "episode 30" in text
    straight = tmp_path / "straight"
    code, _, _ = run(capsys, *train_argv(model_path, straight, 50))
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
    before = {p.name: p.stat().st_mtime_ns for p in run30.iterdir()}
    code, _, err = run(capsys, *train_argv(model_path, run30, 40))
    assert code == 2
    assert_one_line_error(err, "already holds a run", "--resume")
    assert {p.name: p.stat().st_mtime_ns for p in run30.iterdir()} == before
    code, _, err = run(capsys, *train_argv(model_path, run30, 20, "--resume"))
    assert code == 2  # the checkpoint is at 30 episodes, past --episodes 20
    assert_one_line_error(err, "--resume", "30")
    code, _, err = run(capsys, *train_argv(model_path, tmp_path / "empty", 40, "--resume"))
    assert code == 2
    assert_one_line_error(err, "--resume", "no checkpoint")
    assert not (tmp_path / "empty").exists()


def test_evaluate_prints_the_python_api_results(capsys, run30) -> None:
    from dbnoil.learner import OILLearner

    learner = run30 / "learner.npz"
    code, text, _ = run(capsys, "evaluate", str(learner), "--starts", "6", "--seed", "4", "--json")
    assert code == 0
    summary = json.loads(text)
    assert set(summary) == {
        "learner", "table", "starts", "seed", "success", "lost", "outside", "mean_actions",
        "mean_r_hat",
    }  # fmt: skip
    assert summary["learner"] == str(learner)
    assert (summary["table"], summary["starts"], summary["seed"]) == ("qstar", 6, 4)
    assert math.isclose(summary["success"] + summary["lost"] + summary["outside"], 1.0)
    assert summary["mean_actions"] >= 1 and 0 <= summary["mean_r_hat"] <= 1
    ref = OILLearner.load(learner).evaluate(6, seed=4, table="qstar")
    assert summary["success"] == ref.rate("success")
    assert summary["mean_actions"] == float(np.mean(ref.n_actions))
    code, text, _ = run(capsys, "evaluate", str(learner), "--starts", "3", "--table", "q")
    assert code == 0 and "3 test starts" in text and "table q" in text


def test_evaluate_a_bad_learner_file_exits_1(tmp_path, capsys, model_path) -> None:
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"PK\x03\x04 truncated")
    for path in (tmp_path / "missing.npz", garbage, model_path):  # an expert is not a learner
        code, _, err = run(capsys, "evaluate", str(path), "--starts", "2")
        assert code == 1, path
        assert_one_line_error(err, "dbnoil evaluate: error:")


def test_reproduce_tiny_end_to_end(tmp_path, capsys) -> None:
    out = tmp_path / "repro"
    code, text, _ = run(
        capsys, "reproduce", "--profile", "tiny", "--seeds", "1", "--out", str(out), "--quiet"
    )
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
        ["nonsense"],
        ["inspect"],
        [],
    ],
)
def test_bad_arguments_get_one_line_and_exit_2(tmp_path, capsys, model_path, argv) -> None:
    swap = {"MODEL": str(model_path), "OUT": str(tmp_path / "out")}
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
        ('{"world": {"dt": NaN}}', "world.dt"),
        ('{"world": {"max_speed": Infinity}}', "world.max_speed"),
        ('{"world": {"max_steps": true}}', "world.max_steps"),
        ('{"world": {"start_radius": null}}', "world.start_radius"),
        ('{"learner": {"rho": false}}', "learner.rho"),
        ('{"learner": {"policy": ["global"]}}', "learner.policy"),
        ('{"gng": {"max_nodes": 40.5}}', "gng.max_nodes"),
        ('{"experiment": {"demo_seed": "0"}}', "experiment.demo_seed"),
        ('{"world": {"size": 3}}', "size"),
        ('{"world": 3}', "world"),
        ('{"wrld": {}}', "wrld"),
        ("[1, 2]", "mapping"),
        ('{"world": ', "cannot read config file"),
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
    from dbnoil.dbn import ExpertDBN

    out = tmp_path / "expert_default.npz"
    assert main(["fit-expert", "--out", str(out), "--quiet"]) == 0
    regenerated = ExpertDBN.load(out)
    committed = ExpertDBN.load(DEFAULT_MODEL)
    assert regenerated.equals(committed)
    assert regenerated.metadata == committed.metadata


def test_train_outside_the_repository_fits_the_default_expert(
    tmp_path, monkeypatch, capsys
) -> None:
    from dbnoil.dbn import ExpertDBN
    from dbnoil.learner import OILLearner

    monkeypatch.chdir(tmp_path)
    code, text, _ = run(capsys, "train", "--episodes", "5", "--out", "run", "--quiet")
    assert code == 0 and "fitting the default expert" in text
    learner = OILLearner.load(tmp_path / "run" / "learner.npz")
    assert learner.expert.equals(ExpertDBN.load(DEFAULT_MODEL))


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
