"""The ``dbnoil`` command line: each command, and one-line errors for bad arguments."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dbnoil.cli import main

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = REPO / "models" / "expert_default.npz"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse exits on usage errors and --help
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "expert.npz"
    assert main(["fit-expert", "--n", "30", "--seed", "1", "--out", str(path), "--quiet"]) == 0
    return path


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
    )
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


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--n", "0"],
        ["simulate", "--n", "many"],
        ["fit-expert", "--seed", "-3"],
        ["query", "MODEL"],  # --state missing
        ["nonsense"],
        ["inspect"],
    ],
)
def test_bad_arguments_get_one_line_and_exit_2(capsys, argv) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "error" in err


def test_bad_files_get_one_line_and_exit_1(tmp_path, capsys, model_path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a model")
    cases = [
        ["inspect", str(tmp_path / "missing.npz")],
        ["inspect", str(bad)],
        ["query", str(model_path), "--state", "1,2,3"],
        ["query", str(model_path), "--state", "a,b"],
        ["fit-expert", "--demos", str(tmp_path / "none.csv"), "--out", str(tmp_path / "m.npz")],
        ["simulate", "--config", str(tmp_path / "none.json")],
    ]
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"teacher": {"lam": 5.0}}))
    cases.append(["simulate", "--config", str(cfg), "--out", str(tmp_path / "x.npz")])
    for argv in cases:
        code, _, err = run(capsys, *argv)
        assert code == 1, argv
        assert len(err.strip().splitlines()) == 1 and "error" in err, (argv, err)


def test_help_on_every_command(capsys) -> None:
    for cmd in ("simulate", "fit-expert", "inspect", "query"):
        code, out, _ = run(capsys, cmd, "--help")
        assert code == 0 and "usage: dbnoil" in out


def test_console_script_is_installed() -> None:
    exe = shutil.which("dbnoil") or str(Path(sys.executable).with_name("dbnoil"))
    if not Path(exe).exists():
        pytest.skip("the console script is not installed in this environment")
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("dbnoil ")


def test_committed_default_model_regenerates_identically(tmp_path) -> None:
    """models/expert_default.npz is what `dbnoil fit-expert` produces with the defaults."""
    from dbnoil.dbn import ExpertDBN

    out = tmp_path / "expert_default.npz"
    assert main(["fit-expert", "--out", str(out), "--quiet"]) == 0
    regenerated = ExpertDBN.load(out)
    committed = ExpertDBN.load(DEFAULT_MODEL)
    assert regenerated.equals(committed)
    assert regenerated.metadata == committed.metadata
