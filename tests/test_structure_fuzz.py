"""The structure-aware fuzz suite (``tests/structure_fuzz.py``): at least 2,000 cases whose
digests are consistent, so that the loaders' semantic checks are what is tested; no foreign
exception, no crash, no silent change, no hang. ``python benchmarks/bench_fuzz_loaders.py``
prints the same counts with the time."""

from __future__ import annotations

import pytest

from tests import structure_fuzz


@pytest.fixture(scope="module")
def fuzz_base(tmp_path_factory, tiny_reproduction):
    base = tmp_path_factory.mktemp("structure-fuzz")
    structure_fuzz.build_base(base, reproduction=tiny_reproduction)
    return base


def test_the_suite_has_at_least_2000_cases_over_every_loader() -> None:
    assert sum(structure_fuzz.N_CASES.values()) >= 2000
    assert len(structure_fuzz.N_CASES) == 8


def test_structure_aware_mutations_give_project_errors_or_what_the_file_says(fuzz_base) -> None:
    result = structure_fuzz.run_suite(fuzz_base)
    assert result["cases"] == sum(structure_fuzz.N_CASES.values())
    shown = "\n".join(" ".join(map(str, f)) for f in result["findings"][:20])
    for outcome in structure_fuzz.FINDINGS:
        assert result["total"][outcome] == 0, f"{result['total']}\n{shown}"
    for name, counts in result["counts"].items():  # both sides of every loader are exercised
        assert counts["refused"] > 0 and counts["loaded"] > 0, (name, counts)


def test_a_crash_and_a_hang_are_detected(tmp_path, monkeypatch) -> None:
    """The harness itself: a case that kills its process is a crash, one that sleeps past
    the limit a hang, and the cases after them still run."""
    import json

    base = tmp_path
    (base / "config_json.json").write_text(json.dumps({"world": {"dt": 0.5}}))
    code = (
        "import os, signal, time\n"
        "from tests import structure_fuzz as f\n"
        "real = f.run_case\n"
        "def case(name, base, i, d):\n"
        "    if i == 1: os.kill(os.getpid(), signal.SIGSEGV)\n"
        "    if i == 3: time.sleep(60)\n"
        "    return 'refused', 'x', ''\n"
        "f.run_case = case\n"
    )
    (base / "sitecustomize.py").write_text(code)
    monkeypatch.setattr(structure_fuzz, "HANG_S", 1)
    monkeypatch.setenv("PYTHONPATH", f"{base}:{structure_fuzz.REPO}")
    result = structure_fuzz.run_suite(base, {"config_json": 6}, hang_s=1)
    kinds = sorted((f[1], f[2]) for f in result["findings"])
    assert kinds == [(1, "crash"), (3, "hang")], result
    assert result["counts"]["config_json"]["refused"] == 4
