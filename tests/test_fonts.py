"""Figures never depend on fonts a machine may lack: drawn under a matplotlib font cache
built without the STIX fonts, nothing looks a font up in vain (no ``findfont`` line)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def stixless_config(folder: Path) -> Path:
    """An MPLCONFIGDIR whose font cache lists every font matplotlib finds but STIX."""
    folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "MPLCONFIGDIR": str(folder), "MPLBACKEND": "Agg"}
    subprocess.run(
        [sys.executable, "-c", "import matplotlib.font_manager"], env=env, check=True, timeout=300
    )
    (cache,) = folder.glob("fontlist-*.json")
    data = json.loads(cache.read_text())
    for key in ("ttflist", "afmlist"):
        data[key] = [f for f in data[key] if "STIX" not in f["name"]]
    cache.write_text(json.dumps(data))
    return folder


def draw(code: str, config: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLCONFIGDIR": str(config), "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip


def test_figures_draw_without_stix_fonts(tmp_path, tiny_reproduction) -> None:
    config = stixless_config(tmp_path / "mpl")
    # the control: mathtext looks STIX up, and this cache makes that visible
    control = draw(
        "from matplotlib.figure import Figure\n"
        "fig = Figure(); fig.subplots().set_title(r'$\\mathring{E}$')\n"
        "fig.savefig('control.png')\n",
        config,
        tmp_path,
    )
    assert control.returncode == 0 and "findfont" in control.stderr
    # Fig. 2 and every figure of a reproduction (its runs reused, its report redrawn)
    out = tmp_path / "tiny"
    shutil.copytree(tiny_reproduction, out)
    shutil.rmtree(out / "figures", ignore_errors=True)
    code = (
        "import dbnoil\n"
        "from dbnoil.expert.plotting import plot_fig2, save_fig2_panels\n"
        f"e = dbnoil.ExpertDBN.load({str(REPO / 'models' / 'expert_default.npz')!r})\n"
        "plot_fig2(e, 'fig2.png'); save_fig2_panels(e, 'panels')\n"
        "from dbnoil.experiments.reproduction import reproduce\n"
        f"reproduce('tiny', out={str(out)!r})\n"
    )
    result = draw(code, config, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "findfont" not in result.stderr, result.stderr[-3000:]
    assert (tmp_path / "fig2.png").stat().st_size > 0
    assert any((out / "figures").glob("*.png"))


@pytest.mark.parametrize("module", ["dbnoil/expert/plotting.py", "dbnoil/experiments/figures.py"])
def test_no_mathtext_in_the_figure_modules(module) -> None:
    """Mathtext (``$...$``) in a label makes matplotlib look STIX fonts up."""
    text = (REPO / module).read_text()
    labels = [line for line in text.splitlines() if '"$' in line or "'$" in line or "$\\\\" in line]
    assert labels == []
