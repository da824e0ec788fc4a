"""The command line with recorded tracks: loading options, the expert's world, evaluate --json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import dbnoil
from dbnoil.cli import main


def run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse exits on usage errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def ais_csv(tmp_path_factory) -> Path:
    """Teacher tracks as a recorded file: string ids, metres off the origin, a 60 s clock
    with jitter (so it must be resampled), and an extra column."""
    d = dbnoil.simulate_demonstrations(40, seed=3)
    rows = []
    for k, z in enumerate(d.positions):
        for i, p in enumerate(z):
            jitter = 7.0 if i % 3 == 0 and 0 < i < len(z) - 1 else 0.0
            rows.append(
                {"vessel": f"V{k:03d}", "t": 60.0 * i + jitter, "x_m": p[0] * 1000 + 52_000,
                 "y_m": p[1] * 1000 - 13_000, "sog": 1.0}
            )  # fmt: skip
    path = tmp_path_factory.mktemp("ais") / "ais.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def test_fit_expert_reads_recorded_tracks_and_train_uses_their_world(
    ais_csv, tmp_path, capsys
) -> None:
    model = tmp_path / "ais.npz"
    args = ["fit-expert", "--demos", str(ais_csv), "--id-column", "vessel", "--time-column", "t",
            "--position-columns", "x_m,y_m", "--resample", "60", "--out", str(model)]  # fmt: skip
    code, out, err = run(capsys, *args)
    assert code == 0, err
    assert "sog" in err and err.startswith("warning:")  # the unused column is named
    assert "its world: dt 60 s" in out
    expert = dbnoil.ExpertDBN.load(model)
    assert expert.dt == 60.0 and expert.world is not None and expert.world.dt == 60.0
    code, out, err = run(capsys, *args, "--ignore-columns", "sog")
    assert code == 0 and "warning" not in err
    code, out, err = run(capsys, "train", "--model", str(model), "--episodes", "300",
                         "--out", str(tmp_path / "run"), "--quiet")  # fmt: skip
    assert code == 0, err
    learner = dbnoil.OILLearner.load(tmp_path / "run" / "learner.npz")
    assert learner.config.world == expert.world
    assert learner.config.learner.rho == 3.0 * expert.metadata["data_scale"]["length"]
    code, out, err = run(capsys, "evaluate", str(tmp_path / "run" / "learner.npz"),
                         "--starts", "20", "--json")  # fmt: skip
    assert code == 0, err
    summary = json.loads(out)
    assert summary["reference"] == "training demonstrations"
    for key in ("success", "lost", "outside", "mean_actions", "sted", "sspd"):
        assert np.isfinite(summary[key]), key
    # in a world from data: said, and read beside the baselines from the same starts
    assert "fitted on" in err and any("fitted on" in w for w in summary["warnings"])
    assert [b["name"] for b in summary["baselines"]] == ["random", "behaviour cloning", "nearest goal"]
    assert abs(summary["success"] + summary["lost"] + summary["outside"] - 1) < 1e-12


def test_evaluate_json_compares_with_the_teacher_in_its_world(tmp_path, capsys) -> None:
    model = Path(__file__).resolve().parents[1] / "models" / "expert_default.npz"
    code, _, err = run(capsys, "train", "--model", str(model), "--episodes", "200",
                       "--out", str(tmp_path / "run"), "--quiet")  # fmt: skip
    assert code == 0, err
    code, out, err = run(capsys, "evaluate", str(tmp_path / "run" / "learner.npz"),
                         "--starts", "10", "--json", "--table", "q")  # fmt: skip
    summary = json.loads(out)
    assert code == 0 and summary["reference"] == "teacher"
    assert summary["sted"] > 0 and summary["sspd"] > 0


@pytest.mark.parametrize(
    "argv",
    [
        ["fit-expert", "--id-column", "vessel"],
        ["fit-expert", "--demos", "x.csv", "--resample", "-1"],
        ["fit-expert", "--demos", "x.csv", "--position-columns", "x,,y"],
        ["fit-expert", "--world", "elsewhere"],
    ],
)
def test_wrong_loading_arguments_exit_2_in_one_line(argv, tmp_path, capsys) -> None:
    (tmp_path / "x.csv").write_text("trajectory_id,t,x,y\n")
    code, _, err = run(capsys, *[a if a != "x.csv" else str(tmp_path / a) for a in argv],
                         "--out", str(tmp_path / "m.npz"))  # fmt: skip
    assert code == 2
    assert len(err.strip().splitlines()) == 1 or "usage" in err


def test_the_harbour_export_fits_with_lonlat_and_fig2_lies_in_its_world(tmp_path, capsys) -> None:
    """Issue 18's harbour: raw lon/lat, ISO times, string ids, 1- and 2-row tracks, moored
    vessels (a documented synthetic export: no AIS file ships in a package here)."""
    from dbnoil.expert.plotting import plot_fig2
    from tests.data.synthetic_tracks import harbour_csv

    csv = harbour_csv(tmp_path / "harbour.csv")
    model = tmp_path / "harbour.npz"
    code, _, err = run(capsys, "fit-expert", "--demos", str(csv), "--lonlat", "--id-column",
                         "mmsi", "--time-column", "time", "--position-columns", "lon,lat",
                         "--ignore-columns", "sog,cog", "--resample", "60", "--min-speed", "1",
                         "--out", str(model))  # fmt: skip
    assert code == 0, err
    assert "dropped 2 track(s) with fewer than 3 distinct rows: '366000001', '366000002'" in err
    assert "dropped 30 of 42 track(s) whose median speed is below min_speed" in err
    expert = dbnoil.ExpertDBN.load(model)
    assert expert.metadata["projection"]["kind"] == "azimuthal_equidistant"
    world = expert.world
    center, half = np.asarray(world.arena_center), world.half_sizes
    fig = plot_fig2(expert)
    for ax in fig.axes[:3]:  # the three spatial panels
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert center[0] - half[0] <= x0 < x1 <= center[0] + half[0], (x0, x1)
        assert center[1] - half[1] <= y0 < y1 <= center[1] + half[1], (y0, y1)
        assert ax.get_xlabel() == "x (m)"


def test_held_out_lonlat_tracks_land_in_the_experts_frame(tmp_path, capsys) -> None:
    from tests.data.synthetic_tracks import harbour_csv

    fit = harbour_csv(tmp_path / "fit.csv", seed=0)
    held = harbour_csv(tmp_path / "held.csv", n_moving=6, n_moored=0, seed=5)
    cols = ["--id-column", "mmsi", "--time-column", "time", "--position-columns", "lon,lat",
            "--ignore-columns", "sog,cog"]  # fmt: skip
    model, run_dir = tmp_path / "h.npz", tmp_path / "run"
    code, _, err = run(capsys, "fit-expert", "--demos", str(fit), "--lonlat", *cols,
                       "--resample", "60", "--min-speed", "1", "--out", str(model))  # fmt: skip
    assert code == 0, err
    code, _, err = run(capsys, "train", "--model", str(model), "--episodes", "100",
                       "--out", str(run_dir), "--quiet")  # fmt: skip
    assert code == 0, err
    code, out, err = run(capsys, "evaluate", str(run_dir / "learner.npz"), "--held-out",
                         str(held), "--lonlat", *cols, "--json")  # fmt: skip
    assert code == 0, err
    summary = json.loads(out)
    assert summary["reference"] == "held-out tracks" and summary["starts"] == 6
    assert summary["sted"] is not None and summary["sted"] < 1e5  # metres, the same frame
    code, _, err = run(capsys, "evaluate", str(run_dir / "learner.npz"), "--lonlat")
    assert code == 2 and "--held-out" in err
