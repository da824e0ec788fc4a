"""Fixtures shared by the test modules: built once per test session (per worker)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo() -> Path:
    """The repository's root (``models/``, ``notebooks/`` live there)."""
    return REPO


@pytest.fixture(scope="session")
def expert():
    """The committed default expert, ``models/expert_default.npz`` (read-only use)."""
    from dbnoil.dbn import ExpertDBN

    return ExpertDBN.load(REPO / "models" / "expert_default.npz")


@pytest.fixture(scope="session")
def tiny_reproduction(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny reproduction (``reproduce("tiny")``) for every test that reads one.

    Tests must not change it; a test that needs to alter or resume one copies it.
    """
    from dbnoil.experiments import reproduce

    out = tmp_path_factory.mktemp("repro") / "tiny"
    reproduce("tiny", out=out, n_jobs=1)
    return out
