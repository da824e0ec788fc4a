"""The red team's repros of hostile files and edges, through the command line.

Run as ``python benchmarks/bench_edges.py``. Each repro (the numbered findings of the
red-team pass on bounded resources: a wrapped ``training/lengths``, small files that cost
minutes, bombs in JSON headers, a 60,000-column CSV, a tiny resampling step, a numpy header
that breaks numpy's tokenizer, tiny config values, user files beside an output, a
symlinked lock, edited headers and first lines, a manifest's arrays removed, Unicode
digits, exit statuses) is run as its own ``dbnoil`` process. Printed per repro: the exit
status (1: a bad file, model or data; 2: a wrong argument; 0 where the command must
succeed), the wall time, the peak resident memory of the process (``VmHWM``) and the
first line of its standard error, then whether every expectation held (the expected exit
status, under 30 s and under 400 MiB).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import dbnoil  # noqa: E402
from dbnoil._core.persistence import header_digest  # noqa: E402
from dbnoil.config import Config  # noqa: E402

#: ``dbnoil``'s entry point, reporting the process's peak resident memory on exit (``VmHWM``:
#: ``ru_maxrss`` would start from the parent's at the fork).
_MAIN = (
    "import atexit, sys\n"
    "def peak():\n"
    "    for line in open('/proc/self/status'):\n"
    "        if line.startswith('VmHWM:'):\n"
    "            sys.stderr.write('\\nMAXRSS %s\\n' % line.split()[1])\n"
    "atexit.register(peak)\n"
    "from dbnoil.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def run(argv: list[str], *, stdout_closed: bool = False, **kw) -> tuple[int, float, int, str]:
    """``(exit status, seconds, peak RSS in MiB, first stderr line)`` of ``dbnoil argv``."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _MAIN, *argv],
        stdout=None if stdout_closed else subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=(lambda: os.close(1)) if stdout_closed else None,
        timeout=600,
        **kw,
    )
    seconds = time.perf_counter() - t0
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    peaks = [int(x.split()[1]) for x in lines if x.startswith("MAXRSS ")]
    lines = [x for x in lines if not x.startswith("MAXRSS ")]
    peak = peaks[-1] // 1024 if peaks else -1
    return proc.returncode, seconds, peak, lines[0] if lines else ""


def rezip(path: Path, change) -> None:
    """Edit a container's header and arrays, every digest recomputed (a consistent edit)."""
    import io

    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    header = json.loads(members["header.json"])
    arrays = {
        n[:-4]: np.load(io.BytesIO(d), allow_pickle=False)
        for n, d in members.items()
        if n.endswith(".npy")
    }
    change(header, arrays)
    import hashlib

    out = {}
    table = []
    for name, arr in arrays.items():
        buf = io.BytesIO()
        np.lib.format.write_array(buf, arr, allow_pickle=False)
        out[f"{name}.npy"] = buf.getvalue()
        digest = hashlib.sha256(buf.getvalue()).hexdigest()
        table.append({"name": name, "member": f"{name}.npy", "dtype": arr.dtype.str,
                      "shape": list(arr.shape), "sha256": digest})  # fmt: skip
    header["arrays"] = table
    header.pop("header_sha256", None)
    header["header_sha256"] = header_digest(header)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("header.json", json.dumps(header))
        for n, d in out.items():
            zf.writestr(n, d)


def main() -> int:
    rows: list[tuple[str, int, set[int], float, int, str, bool]] = []
    with tempfile.TemporaryDirectory(prefix="dbnoil-edges-") as tmp:
        d = Path(tmp)
        cfg = Config().with_updates(world={"max_steps": 40})
        demos = dbnoil.simulate_demonstrations(20, seed=0, config=cfg)
        expert = dbnoil.fit_expert(demos, cfg, seed=0)
        expert.save(d / "expert.npz")
        learner = dbnoil.OILLearner(expert, cfg, seed=0)
        learner.learn(3)
        learner.save(d / "learner.npz")

        def case(name: str, argv: list[str], want: set[int], check=lambda: True, **kw) -> None:
            code, seconds, peak, line = run(argv, **kw)
            ok = code in want and check() and seconds < 30 and peak < 400
            rows.append((name, code, want, seconds, peak, line, ok))

        # 1. training/lengths whose int64 sum wraps (np.repeat crashed the interpreter)
        wrap = d / "wrap.npz"
        wrap.write_bytes((d / "expert.npz").read_bytes())
        n = int(expert.training.lengths.sum())
        rezip(wrap, lambda h, a: a.update({"training/lengths": np.array(
            [2**62, 2**62, 2**62, 2**62 + n], dtype=np.int64)}))  # fmt: skip
        case("1 lengths wrap int64 (was exit 139)", ["inspect", str(wrap)], {1})
        # 2. small files that cost minutes and gigabytes
        m = 4_000_000
        np.savez_compressed(d / "rows.npz", format_version=np.array(1),
                            trajectory_id=np.zeros(m, np.int8), t=np.zeros(m, np.int8),
                            positions=np.zeros((m, 2), np.int8))  # fmt: skip
        case("2 16 KiB NPZ of 4M rows (was 49 s, 646 MiB)",
             ["fit-expert", "--demos", str(d / "rows.npz"), "--out", str(d / "x.npz")], {1})  # fmt: skip
        big = d / "bigheader.npz"
        big.write_bytes((d / "expert.npz").read_bytes())
        rezip(big, lambda h, a: h["metadata"].update(x=[{}] * 10_000_000))
        case("2 expert header of 10M {} (was 9.5 s, 801 MiB)", ["inspect", str(big)], {1})
        lbig = d / "biglearner.npz"
        lbig.write_bytes((d / "learner.npz").read_bytes())
        rezip(lbig, lambda h, a: h.update(seed=None) or h["expert"]["metadata"].update(x=[[]] * 15_000_000))
        case("2 learner header of 15M [] (was 94 s, 2.4 GiB)", ["evaluate", str(lbig)], {1})
        cols = ["trajectory_id", "t", "x", "y"] + [f"c{i}" for i in range(60_000)]
        lines = [",".join(cols)] + [",".join([str(k // 5), str(k % 5), str(k), "0"] + ["0"] * 60_000)
                                     for k in range(10)]  # fmt: skip
        (d / "wide.csv").write_text("\n".join(lines) + "\n")
        case("2 CSV header of 60k columns (was 142 s)",
             ["fit-expert", "--demos", str(d / "wide.csv"), "--out", str(d / "w.npz"), "--quiet"],
             {0, 1})  # fmt: skip
        track = ["trajectory_id,t,x,y"] + [f"{k},{j * 1.0},{j * 0.5},{k}" for k in range(20)
                                           for j in range(30)]  # fmt: skip
        (d / "tracks.csv").write_text("\n".join(track) + "\n")
        case("2 fit-expert --resample 2.25e-5 (was 240 s, 5.3 GiB)",
             ["fit-expert", "--demos", str(d / "tracks.csv"), "--resample", "2.25e-5",
              "--out", str(d / "r.npz")], {1})  # fmt: skip
        # 4. a bit flip that breaks numpy's header tokenizer
        demos.save(d / "demos.npz")
        flip = (d / "demos.npz").read_bytes().replace(b"{'descr'", b"s'descr'", 1)
        (d / "flip.npz").write_bytes(flip)
        case("4 NPZ header tokenizer (was internal error)",
             ["fit-expert", "--demos", str(d / "flip.npz"), "--out", str(d / "f.npz")], {1})  # fmt: skip
        # 6. tiny positive config values
        (d / "tiny.json").write_text('{"experiment": {"irl_cell": 1e-310}}')
        case("6 irl_cell = 1e-310 (was OverflowError)",
             ["simulate", "--config", str(d / "tiny.json"), "--out", str(d / "s.csv")], {1})  # fmt: skip
        case("6 train --rho 1e-200 (was internal error)",
             ["train", "--model", str(d / "expert.npz"), "--rho", "1e-200", "--episodes", "2",
              "--out", str(d / "rho")], {2})  # fmt: skip
        # 7. user files beside an output are never removed
        user = d / "mine"
        user.mkdir()
        old = time.time() - 7200
        for nm in (".thesis.draft_v2.tmp", ".mydata.20240101.tmp", ".notes.12345.abcdefgh.tmp"):
            (user / nm).write_text("mine")
            os.utime(user / nm, (old, old))
        case("7 simulate beside user *.tmp files (they were deleted)",
             ["simulate", "--n", "3", "--out", str(user / "d.csv")], {0},
             check=lambda: len(list(user.glob(".*.tmp"))) == 3)  # fmt: skip
        # 8. a symlinked lock
        victim = d / "victim.txt"
        victim.write_text("precious")
        (d / "out").mkdir()
        os.symlink(victim, d / "out" / ".lock")
        case("8 reproduce with a symlinked .lock (victim truncated)",
             ["reproduce", "--profile", "tiny", "--out", str(d / "out"), "--quiet"], {1},
             check=lambda: victim.read_text() == "precious")  # fmt: skip
        # 10. digests over everything that changes meaning
        demos.save(d / "demos.csv")
        text = (d / "demos.csv").read_text()
        (d / "ids.csv").write_text(text.replace("ids=int", "ids=str", 1))
        case("10 CSV first line ids=int -> ids=str (loaded string ids)",
             ["fit-expert", "--demos", str(d / "ids.csv"), "--out", str(d / "i.npz")], {1})  # fmt: skip
        edited = d / "dt.npz"
        with zipfile.ZipFile(d / "expert.npz") as zf:
            members = {nm: zf.read(nm) for nm in zf.namelist()}
        header = json.loads(members["header.json"])
        header["dt"] = header["dt"] * 2
        members["header.json"] = json.dumps(header).encode()
        with zipfile.ZipFile(edited, "w") as zf:
            for nm, data in members.items():
                zf.writestr(nm, data)
        case("10 header.json dt edited (loaded)", ["inspect", str(edited)], {1})
        with np.load(d / "demos.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k not in ("true_positions",)}
        np.savez(d / "notrue.npz", **arrays)
        case("10 NPZ true_positions removed (loaded)",
             ["fit-expert", "--demos", str(d / "notrue.npz"), "--out", str(d / "n.npz")], {1})  # fmt: skip
        (d / "digits.csv").write_text("trajectory_id,t,x,y\n1,0,0,0\n1,1,\u0661,0\n1,2,2,0\n")
        case("10 Unicode digit in a CSV (parsed as 1)",
             ["fit-expert", "--demos", str(d / "digits.csv"), "--out", str(d / "u.npz")], {1})  # fmt: skip
        # 11. exit statuses
        case("11 simulate >&- (was exit 1, traceback)",
             ["simulate", "--n", "3", "--out", str(d / "closed.csv")], {0},
             check=lambda: (d / "closed.csv").exists(), stdout_closed=True)  # fmt: skip
        case("11 train --rho 1e7 (was exit 1)",
             ["train", "--model", str(d / "expert.npz"), "--rho", "1e7", "--episodes", "2",
              "--out", str(d / "r7")], {2})  # fmt: skip
        case("11 --position-columns a,b,c,d (was exit 1)",
             ["fit-expert", "--demos", str(d / "demos.csv"), "--position-columns", "a,b,c,d"], {2})
        case("11 --id-column with an .npz (was exit 1)",
             ["fit-expert", "--demos", str(d / "demos.npz"), "--id-column", "id"], {2})
        case("11 --seed 99999999999999999999 (was accepted)",
             ["simulate", "--seed", "99999999999999999999", "--out", str(d / "seed.csv")], {2})
        proc = subprocess.Popen([sys.executable, "-m", "dbnoil", "train", "--model",
                                 str(d / "expert.npz"), "--episodes", "100000", "--out",
                                 str(d / "term"), "--quiet"], stderr=subprocess.PIPE, text=True)  # fmt: skip
        t0 = time.perf_counter()
        while not (d / "term" / "config.json").exists() and proc.poll() is None:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        rows.append(("11 SIGTERM (was 143 without a message)", proc.returncode, {143},
                     time.perf_counter() - t0, 0, err.strip(), proc.returncode == 143
                     and "terminated" in err))  # fmt: skip
    width = max(len(r[0]) for r in rows)
    print(f"{'repro':<{width}}  exit  want      time   peak MiB  first line of stderr")
    for name, code, want, seconds, peak, line, ok in rows:
        mark = "ok " if ok else "BAD"
        print(f"{name:<{width}}  {code:>4}  {sorted(want)!s:<8} {seconds:6.2f} s  {peak:>7}  "
              f"{mark} {line[:110]}")  # fmt: skip
    bad = [r for r in rows if not r[-1]]
    print(f"\n{len(rows) - len(bad)} of {len(rows)} repros as expected")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
