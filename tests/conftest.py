"""Fixtures shared by the test modules: built once per test session (per worker)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parents[1]

# Matplotlib reads its configuration and font cache from MPLCONFIGDIR: the tests use a folder
# of this checkout (built once, ignored by git), so that no test depends on the user's
# matplotlibrc or on a font cache built elsewhere; a runner that sets MPLCONFIGDIR itself
# (to test with another font cache) keeps its own. The workers, the notebooks' kernels and
# the CLI subprocesses inherit both variables.
os.environ.setdefault("MPLCONFIGDIR", str(REPO / ".pytest_cache" / "mplconfig"))
os.environ.setdefault("MPLBACKEND", "Agg")
Path(os.environ["MPLCONFIGDIR"]).mkdir(parents=True, exist_ok=True)

# pytest-xdist runs one worker per core: each worker (and each notebook kernel it starts)
# keeps to one BLAS/OpenMP thread, or the workers' thread pools contend for the same
# two cores and spin (a notebook went from 10 s to 50 s that way).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
try:  # numpy is already imported by the plugins: limit its running pools too
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
except ImportError:  # pragma: no cover - threadpoolctl comes with the test extra's libraries
    pass


# Hypothesis draws its examples from a fixed seed (its "ci" profile's way), so that the
# suite tests the same cases on every run and a failure replays as it was seen; set
# HYPOTHESIS_PROFILE=explore to search new examples.
settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


@pytest.fixture(scope="session")
def repo() -> Path:
    """The repository's root (``models/``, ``notebooks/`` live there)."""
    return REPO


@pytest.fixture(scope="session")
def expert():
    """The committed default expert, ``models/expert_default.npz`` (read-only use)."""
    from dbnoil.expert.dbn import ExpertDBN

    return ExpertDBN.load(REPO / "models" / "expert_default.npz")


@pytest.fixture(scope="session")
def tiny_reproduction(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny reproduction (``reproduce("tiny")``) for every test that reads one.

    Tests must not change it; a test that needs to alter or resume one copies it.
    """
    from dbnoil.experiments.reproduction import reproduce

    out = tmp_path_factory.mktemp("repro") / "tiny"
    reproduce("tiny", out=out, n_jobs=1)
    return out


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every test that reads the tiny reproduction runs on one xdist worker (``--dist
    loadgroup``), so the session builds it once instead of once per worker."""
    for item in items:
        if "tiny_reproduction" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("tiny_reproduction"))


#: The warm-up's limit (it takes about 17 s cold on two cores): a hung one must not stall CI.
WARM_UP_TIMEOUT_S = 300


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session: pytest.Session) -> None:
    """Before xdist starts its workers: compile the numba kernels into their cache, in two
    processes side by side (``tests/warm_kernels.py``); a checkout whose cache is warm
    loads it in about a second. A failure here only warns: the tests report it."""
    config = session.config
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        return
    script = str(Path(__file__).with_name("warm_kernels.py"))
    procs = [
        subprocess.Popen(
            [sys.executable, script, part],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        for part in ("learner", "inference")
    ]
    import warnings

    for proc in procs:
        try:
            _, err = proc.communicate(timeout=WARM_UP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            warnings.warn(f"warming the numba cache took over {WARM_UP_TIMEOUT_S} s", stacklevel=1)
            continue
        if proc.returncode != 0:
            warnings.warn(
                f"warming the numba cache failed: {err.decode(errors='replace')[-2000:]}",
                stacklevel=1,
            )
