"""Execute every tutorial notebook in ``notebooks/`` and fail on any cell error.

Each notebook runs top to bottom in a fresh ``python3`` kernel (nbclient), with
the ``notebooks/`` folder as working directory (so ``Path("..") / "models"`` finds
the repository's models) and ``MPLBACKEND=Agg`` (no display needed). New
notebooks are picked up automatically. The kernel must be the interpreter running
the tests: with ipykernel installed in the virtual environment, the ``python3``
kernelspec resolves to ``sys.executable`` (checked by
:func:`test_kernel_runs_this_interpreter`).

The committed notebooks keep their outputs cleared; that is checked too.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
CELL_TIMEOUT_S = 300
KERNEL_NAME = "python3"


@pytest.fixture
def kernel_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The environment the kernel inherits: a headless Matplotlib backend, and Jupyter's
    and IPython's runtime files in a temporary folder instead of the home directory."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "jupyter_runtime"))
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))  # the kernel's temporary files


def _execute(nb: object) -> object:
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name=KERNEL_NAME,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
    )
    return client.execute()  # raises CellExecutionError on the first failing cell


def _visible_files(folder: Path) -> set[Path]:
    return {
        p
        for p in folder.rglob("*")
        if not any(part.startswith(".") for part in p.relative_to(folder).parts)
    }


@pytest.mark.usefixtures("kernel_env")
def test_kernel_runs_this_interpreter() -> None:
    """The ``python3`` kernel is the Python (and virtual environment) running pytest."""
    nb = nbformat.v4.new_notebook()
    nb.cells.append(
        nbformat.v4.new_code_cell(
            "import json, os, sys\n"
            "print(json.dumps({'executable': sys.executable, 'prefix': sys.prefix,"
            " 'cwd': os.getcwd(), 'backend': os.environ.get('MPLBACKEND')}))"
        )
    )
    _execute(nb)
    outputs = nb.cells[0].outputs
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    info = json.loads(text)
    assert Path(info["prefix"]).resolve() == Path(sys.prefix).resolve(), info
    assert Path(info["executable"]).resolve() == Path(sys.executable).resolve(), info
    assert Path(info["cwd"]).resolve() == NOTEBOOK_DIR, info
    assert info["backend"] == "Agg", info


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_committed_clean(path: Path) -> None:
    """nbformat 4, the ``python3`` kernel, and no stored outputs (the tests produce them)."""
    nb = nbformat.read(path, as_version=nbformat.NO_CONVERT)
    nbformat.validate(nb)
    assert nb.nbformat == 4
    assert nb.metadata.get("kernelspec", {}).get("name") == KERNEL_NAME
    dirty = [
        i
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code"
        and (cell.get("outputs") or cell.get("execution_count") is not None)
    ]
    assert not dirty, f"{path.name}: clear the outputs of cell(s) {dirty} before committing"


@pytest.mark.usefixtures("kernel_env")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path: Path, tmp_path: Path) -> None:
    """Every cell runs without error, nothing is written next to the notebooks, and no
    temporary file or folder is left behind."""
    nb = nbformat.read(path, as_version=4)
    before = _visible_files(NOTEBOOK_DIR)
    _execute(nb)
    created = sorted(
        str(p.relative_to(NOTEBOOK_DIR)) for p in _visible_files(NOTEBOOK_DIR) - before
    )
    assert not created, (
        f"{path.name} wrote {created} into {NOTEBOOK_DIR}; use a temporary directory"
    )
    left = sorted(p.name for p in (tmp_path / "tmp").iterdir())
    assert not left, f"{path.name} left {left} in the temporary directory; remove them"
