"""Time and peak memory of every loader on hostile files (issue 11's bombs and paths).

Run as ``python benchmarks/bench_bounded_reading.py``. For each loader (expert, learner,
demonstrations NPZ, the reproduction's IRL reward) and each bomb, the median wall time
of 3 loads and the traced peak memory (``tracemalloc``, which sees numpy's allocations):

* ``declared``: about 1 MiB whose member inflates to 1 GiB and declares 3 GiB;
* ``honest``: about 0.5 MiB whose member honestly inflates to 512 MiB (every size
  true, and for the digest-protected expert and learner the header's table agrees);
* ``rows``: an ``.npy`` header announcing 10^12 rows.

and, for every loader, a FIFO, ``/dev/zero`` behind a symlink and a directory. Each load
must end in a :class:`dbnoil.errors.DbnoilError` (the ``error`` column).
"""

from __future__ import annotations

import io
import json
import math
import os
import struct
import sys
import tempfile
import threading
import time
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import pin_cores

import dbnoil
from dbnoil.config import Config
from dbnoil.errors import DbnoilError


def raw_zip(members: list[dict]) -> bytes:
    local, central = b"", b""
    for m in members:
        name = m["name"].encode()
        data, method, size, crc = m["data"], m.get("method", 8), m["size"], m["crc"]
        offset = len(local)
        local += struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc,
                             len(data), size, len(name), 0) + name + data  # fmt: skip
        central += struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21,
                               crc, len(data), size, len(name), 0, 0, 0, 0, 0o644 << 16,
                               offset) + name  # fmt: skip
    eocd = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(members), len(members),
                       len(central), len(local), 0)  # fmt: skip
    return local + central + eocd


def member(name: str, content: bytes) -> dict:
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    data = c.compress(content) + c.flush()
    return {"name": name, "data": data, "crc": zlib.crc32(content), "size": len(content)}


def zeros_stream(n_chunks: int, prefix: bytes = b"", chunk: int = 2**24) -> tuple[bytes, int]:
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(prefix) + c.flush(zlib.Z_FULL_FLUSH)
    block = c.compress(bytes(chunk)) + c.flush(zlib.Z_FULL_FLUSH)
    crc = zlib.crc32(prefix)
    zeros = bytes(chunk)
    for _ in range(n_chunks):
        crc = zlib.crc32(zeros, crc)
    return head + block * n_chunks + c.flush(), crc


def npy_header(shape: tuple, descr: str) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False,
                                               "shape": shape})  # fmt: skip
    return buf.getvalue()


def bomb(data: bytes, kind: str, protected: bool) -> bytes:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        parts = [(i.filename, zf.read(i)) for i in zf.infolist()]
    ms = [member(n, c) for n, c in parts]
    j = max((k for k, (n, _) in enumerate(parts) if n.endswith(".npy")),
            key=lambda k: len(parts[k][1]))  # fmt: skip
    name = parts[j][0]
    fh = io.BytesIO(parts[j][1])
    np.lib.format.read_magic(fh)
    shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
    if kind == "declared":
        stream, _ = zeros_stream(64)
        ms[j] = {"name": name, "data": stream, "crc": 0, "size": 3 * 2**30}
    elif kind == "honest":
        new_shape = (2**26 // max(1, math.prod(shape[1:])), *shape[1:])
        prefix = npy_header(new_shape, dtype.str)
        n_bytes = math.prod(new_shape) * dtype.itemsize
        stream, crc = zeros_stream(n_bytes // 2**24, prefix)
        ms[j] = {"name": name, "data": stream, "crc": crc, "size": len(prefix) + n_bytes}
        if protected:
            k = [n for n, _ in parts].index("header.json")
            header = json.loads(parts[k][1])
            for entry in header["arrays"]:
                if entry["member"] == name:
                    entry["shape"] = list(new_shape)
            ms[k] = member("header.json", json.dumps(header).encode())
    else:
        ms[j] = member(name, npy_header((10**12, *shape[1:]), dtype.str) + parts[j][1][-64:])
    return raw_zip(ms)


def measure(load, path: Path, repeats: int = 3) -> tuple[float, float, str]:
    times, peak, error = [], 0, ""
    for _ in range(repeats):
        tracemalloc.start()
        t0 = time.perf_counter()
        try:
            load(path)
            error = "LOADED"
        except DbnoilError as exc:
            error = type(exc).__name__
        except Exception as exc:  # a finding: not a project error
            error = f"NOT A PROJECT ERROR: {type(exc).__name__}"
        times.append(time.perf_counter() - t0)
        peak = max(peak, tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    return float(np.median(times)), peak / 2**20, error


def fifo_case(load, path: Path) -> tuple[float, float, str]:
    box: list[str] = []

    def run() -> None:
        try:
            load(path)
            box.append("LOADED")
        except DbnoilError as exc:
            box.append(type(exc).__name__)
        except Exception as exc:
            box.append(f"NOT A PROJECT ERROR: {type(exc).__name__}")

    t0 = time.perf_counter()
    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(5.0)
    if worker.is_alive():
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        worker.join(5.0)
        return time.perf_counter() - t0, math.nan, "BLOCKED (> 5 s)"
    return time.perf_counter() - t0, math.nan, box[0]


def main() -> None:
    pin_cores(1)
    d = Path(tempfile.mkdtemp(prefix="bench-bounded-"))
    means = np.array([[0.0, 0, 1, 0], [10.0, 0, 0, 1], [0.0, 10, -1, 0]])
    expert = dbnoil.ExpertDBN.from_parameters(means, np.stack([np.eye(4)] * 3), np.eye(3))
    expert.save(d / "e.npz")
    learner = dbnoil.OILLearner(expert, Config().with_updates(world={"max_steps": 30}), seed=0)
    learner.learn(3)
    learner.save(d / "l.npz")
    dbnoil.simulate_demonstrations(3, seed=0).save(d / "d.npz")
    grid = np.linspace(-1.0, 0.0, 12)
    meta = {"grid_origin": [-25.0, -25.0], "grid_cell": 12.5, "grid_shape": [3, 4]}
    np.savez(d / "irl.npz", grid=grid, raw_reward=grid,
             meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))  # fmt: skip
    from dbnoil.experiments.files import read_irl_reward

    loaders = {
        "expert": (dbnoil.ExpertDBN.load, d / "e.npz", True),
        "learner": (dbnoil.OILLearner.load, d / "l.npz", True),
        "demos npz": (dbnoil.Demonstrations.load, d / "d.npz", False),
        "irl_reward": (read_irl_reward, d / "irl.npz", False),
    }
    rows = []
    for name, (load, path, protected) in loaders.items():
        for kind in ("declared", "honest", "rows"):
            target = d / f"bomb-{kind}-{path.name}"
            target.write_bytes(bomb(path.read_bytes(), kind, protected))
            size = target.stat().st_size / 2**20
            rows.append((name, f"{kind} ({size:.2f} MiB)", *measure(load, target)))
        fifo = d / f"fifo-{path.name}"
        os.mkfifo(fifo)
        rows.append((name, "FIFO", *fifo_case(load, fifo)))
        zero = d / f"zero-{path.name}"
        zero.symlink_to("/dev/zero")
        if rows[-1][-1].startswith("BLOCKED"):
            rows.append(
                (name, "/dev/zero (symlink)", math.nan, math.nan, "not tried (reads it all)")
            )
        else:
            rows.append((name, "/dev/zero (symlink)", *measure(load, zero)))
        directory = d / f"dir-{path.name}"
        directory.mkdir()
        rows.append((name, "directory", *measure(load, directory)))
    print(f"{'loader':<11} {'input':<26} {'median s':>9} {'peak MiB':>9}  error")
    for name, what, t, peak, error in rows:
        print(f"{name:<11} {what:<26} {t:>9.3f} {peak:>9.1f}  {error}")


if __name__ == "__main__":
    main()
