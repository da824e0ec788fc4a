"""The structure-aware fuzz suite's counts and time (``tests/structure_fuzz.py``).

Run as ``python benchmarks/bench_fuzz_loaders.py [--cases-per-loader N]``. It writes the base
files (an expert with its training record, a learner with Q*, demonstrations as NPZ with
integer ids and with labels and as CSV, and a micro reproduction's run, tuning and profile
JSONs), then runs every case in child processes and prints, per loader, how many cases were
refused with one of the project's errors, loaded as the file says, or were findings (a
foreign exception, a silent change, a crash, a hang), then the wall time. The test suite
asserts the same counts (``tests/test_structure_fuzz.py``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests import structure_fuzz  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases-per-loader", type=int, default=None, help="default: the suite's")
    args = parser.parse_args()
    n = None
    if args.cases_per_loader is not None:
        n = dict.fromkeys(structure_fuzz.N_CASES, args.cases_per_loader)
    with tempfile.TemporaryDirectory(prefix="dbnoil-fuzz-") as tmp:
        base = Path(tmp)
        print("writing the base files (a micro reproduction for the JSONs) ...", flush=True)
        structure_fuzz.build_base(base)
        result = structure_fuzz.run_suite(base, n)
    structure_fuzz.print_report(result)
    findings = sum(result["total"][o] for o in structure_fuzz.FINDINGS)
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
