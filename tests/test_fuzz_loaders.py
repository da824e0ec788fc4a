"""Seeded fuzzing of every loader: only the project's errors, never silently altered content.

Five loaders, through their public entry points only (so the tests do not depend on
the module a format lives in): :meth:`dbnoil.ExpertDBN.load`,
:meth:`dbnoil.OILLearner.load`, :meth:`dbnoil.Demonstrations.load` on an ``.npz``
and on a ``.csv`` file, and the reproduction's own files
(:mod:`dbnoil.experiments.files`: the IRL reward, ``timing.json``,
``profile.json``; ``config.json`` through :func:`dbnoil.config.load_config`).

Every corrupted file must either raise a :class:`~dbnoil.errors.DbnoilError`
subclass or load *exactly* the original content (``equals`` / ``==``). Anything
else, another exception or different content, is a failure, listed with the
mutation that caused it (the mutations are seeded: a failure reproduces).

The mutations are of three kinds:

* bytes: bit flips, overwritten, inserted, deleted, duplicated or zeroed runs,
  truncation, appended garbage (on every binary file);
* archive structure, rebuilt with a hand-written zip writer so that sizes, names
  and CRCs can lie: duplicate members, traversal/absolute/backslash names,
  dropped and extra members, a CRC that does not match, a stored member whose
  sizes disagree, a member declaring gigabytes, ``.npy`` headers announcing
  ``10^12`` rows, object, complex or string dtypes, another shape; and for the
  digest-protected expert and learner files, ``header.json`` rewritten with
  duplicate keys, invalid values, out-of-range numbers or a truncated text;
* text (CSV and JSON): cuts inside the text or at a line boundary, dropped or
  duplicated lines, invalid numbers (``nan``, ``1e999``, words), broken
  separators, a wrong first line, duplicate keys, missing or unknown keys and
  values of the wrong type. Mutations that make another *valid* file (a digit
  changed in a CSV, which no checksum protects) are not made.

The bombs (a 1 MiB file inflating or declaring gigabytes, a header announcing
``10^12`` rows) are separate tests that also bound the traced peak memory.
"""

from __future__ import annotations

import functools
import io
import json
import math
import struct
import tracemalloc
import warnings
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import dbnoil
from dbnoil._core.persistence import header_digest
from dbnoil.errors import DbnoilError

SEED = 20261215
PEAK_LIMIT = 400 * 2**20
#: Cases per loader (the total is asserted to be at least 2,000).
N_CASES = {
    "expert": 520,
    "learner": 420,
    "demos_npz": 420,
    "demos_csv": 380,
    "irl_reward": 260,
    "timing": 110,
    "profile": 110,
    "config": 110,
}


# ===================================================================== base files
@dataclass
class Subject:
    """A loader, the original file and how to compare a loaded value with the original."""

    name: str
    suffix: str
    data: bytes
    load: Callable[[Path], object]
    same: Callable[[object], bool]
    kind: str  # "zip" (digest-protected or not), "csv" or "json"
    protected: bool = False  # the format holds a digest of every array (expert, learner)


def _expert():
    means = np.array([[0.0, 0, 1, 0], [10.0, 0, 0, 1], [0.0, 10, -1, 0]])
    covs = np.stack([np.diag([1.0, 2.0, 0.5, 0.25])] * 3)
    T = np.array([[0.5, 0.25, 0.25], [0.1, 0.8, 0.1], [0.2, 0.2, 0.6]])
    return dbnoil.ExpertDBN.from_parameters(means, covs, T)


@pytest.fixture(scope="module")
def subjects(tmp_path_factory) -> dict[str, Subject]:
    from dbnoil.config import Config, load_config
    from dbnoil.experiments.files import (
        append_timing,
        read_irl_reward,
        read_profile,
        read_timing,
    )

    d = tmp_path_factory.mktemp("fuzz-base")
    out: dict[str, Subject] = {}

    expert = _expert()
    expert.save(d / "e.npz")
    out["expert"] = Subject(
        "expert", ".npz", (d / "e.npz").read_bytes(), dbnoil.ExpertDBN.load,
        lambda v: isinstance(v, dbnoil.ExpertDBN) and v.equals(expert), "zip", True,
    )  # fmt: skip

    cfg = Config().with_updates(world={"max_steps": 30})
    learner = dbnoil.OILLearner(expert, cfg, seed=0)
    learner.learn(3)
    learner.save(d / "l.npz")
    out["learner"] = Subject(
        "learner", ".npz", (d / "l.npz").read_bytes(), dbnoil.OILLearner.load,
        lambda v: isinstance(v, dbnoil.OILLearner) and v.equals(learner), "zip", True,
    )  # fmt: skip

    demos = dbnoil.simulate_demonstrations(3, seed=0, config=cfg)
    for suffix in (".npz", ".csv"):
        demos.save(d / f"d{suffix}")
        name = "demos_npz" if suffix == ".npz" else "demos_csv"
        out[name] = Subject(
            name, suffix, (d / f"d{suffix}").read_bytes(), dbnoil.Demonstrations.load,
            lambda v: isinstance(v, dbnoil.Demonstrations) and v == demos,
            "zip" if suffix == ".npz" else "csv",
        )  # fmt: skip

    grid = np.linspace(-1.0, 0.0, 12)
    meta = {"grid_origin": [-25.0, -25.0], "grid_cell": 12.5, "grid_shape": [3, 4]}
    np.savez(
        d / "irl.npz", grid=grid, raw_reward=grid * 2.0,
        meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
    )  # fmt: skip
    g0, r0, m0 = read_irl_reward(d / "irl.npz")

    def same_irl(v: object) -> bool:
        g, r, m = v  # type: ignore[misc]
        return np.array_equal(g, g0) and np.array_equal(r, r0) and m == m0

    out["irl_reward"] = Subject(
        "irl_reward", ".npz", (d / "irl.npz").read_bytes(), read_irl_reward, same_irl, "zip"
    )

    entry = {"runs_total": 6, "runs_executed": 4, "wall_time_s": 1.5, "n_jobs": 2, "cores": 2}
    append_timing(d / "timing.json", entry)
    append_timing(d / "timing.json", {**entry, "runs_executed": 2, "cores": None})
    t0 = read_timing(d / "timing.json")
    out["timing"] = Subject(
        "timing", ".json", (d / "timing.json").read_bytes(), read_timing, lambda v: v == t0, "json"
    )
    import dataclasses

    from dbnoil.experiments.runs import PROFILES

    # written as a reproduction writes it, whatever fields a Profile has
    prof = dataclasses.asdict(PROFILES["tiny"])
    (d / "profile.json").write_text(json.dumps(prof, indent=2) + "\n")
    p0 = read_profile(d / "profile.json")
    out["profile"] = Subject(
        "profile", ".json", (d / "profile.json").read_bytes(), read_profile,
        lambda v: v == p0, "json",
    )  # fmt: skip
    c = Config().with_updates(world={"max_steps": 50}, learner={"rho": 2.0})
    (d / "config.json").write_text(json.dumps(c.to_dict(), indent=2) + "\n")
    out["config"] = Subject(
        "config", ".json", (d / "config.json").read_bytes(), load_config, lambda v: v == c, "json"
    )
    for s in out.values():  # the originals load, and equal themselves
        path = d / f"check-{s.name}{s.suffix}"
        path.write_bytes(s.data)
        assert s.same(s.load(path)), s.name
    return out


# ===================================================================== zip tools
def raw_zip(members: list[dict]) -> bytes:
    """A zip written by hand: ``name``, ``data`` (stored/deflated bytes), ``method``,
    ``crc``, ``size`` (declared uncompressed) may all lie."""
    local, central = b"", b""
    for m in members:
        name = m["name"].encode("utf-8", "surrogateescape")
        data, method = m["data"], m.get("method", 0)
        size = m.get("size", len(data))
        crc = m.get("crc", zlib.crc32(data) if method == 0 else 0)
        offset = len(local)
        local += struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc,
                             len(data), size, len(name), 0) + name + data  # fmt: skip
        central += struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21,
                               crc, len(data), size, len(name), 0, 0, 0, 0, 0o644 << 16,
                               offset) + name  # fmt: skip
    eocd = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(members), len(members),
                       len(central), len(local), 0)  # fmt: skip
    return local + central + eocd


def deflated(data: bytes) -> bytes:
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    return c.compress(data) + c.flush()


def member(name: str, content: bytes, **lie) -> dict:
    """A deflated member with a correct CRC and size unless ``lie`` says otherwise."""
    return {"name": name, "data": deflated(content), "method": 8, "crc": zlib.crc32(content),
            "size": len(content), **lie}  # fmt: skip


def members_of(data: bytes) -> list[tuple[str, bytes]]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return [(i.filename, zf.read(i)) for i in zf.infolist()]


def npy_header(shape: tuple, descr: str = "<f8", fortran: bool = False) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": fortran, "shape": shape}
    )
    return buf.getvalue()


def npy_parts(content: bytes) -> tuple[dict, bytes] | None:
    """The header dict and data of an ``.npy`` member (None if it is not one)."""
    fh = io.BytesIO(content)
    try:
        version = np.lib.format.read_magic(fh)
        reader = {(1, 0): np.lib.format.read_array_header_1_0,
                  (2, 0): np.lib.format.read_array_header_2_0}[version]  # fmt: skip
        shape, fortran, dtype = reader(fh)
    except Exception:
        return None
    return {"shape": shape, "fortran": fortran, "descr": dtype.str}, content[fh.tell() :]


@functools.lru_cache(maxsize=8)
def zeros_stream(n_chunks: int, prefix: bytes = b"", chunk: int = 2**24) -> tuple[bytes, int]:
    """A raw deflate stream of ``prefix`` + ``n_chunks * chunk`` zero bytes, and its CRC-32
    (built from one compressed chunk repeated: every chunk follows a full flush)."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(prefix) + c.flush(zlib.Z_FULL_FLUSH)
    block = c.compress(bytes(chunk)) + c.flush(zlib.Z_FULL_FLUSH)
    crc = zlib.crc32(prefix)
    zeros = bytes(chunk)
    for _ in range(n_chunks):
        crc = zlib.crc32(zeros, crc)
    return head + block * n_chunks + c.flush(), crc


# ===================================================================== mutations
#: Members whose absence makes another valid file (demonstrations without true positions).
OPTIONAL_MEMBERS = {"true_positions.npy", "time_origin_utf8.npy"}
#: JSON keys whose absence makes another valid file (a profile's optional grids).
OPTIONAL_KEYS = {"profile": {"grid_neighbours", "grid_width", "grid_epochs"}}
BAD_NAMES = ["../{}", "/{}", "a\\{}", "C:{}", "dir//{}", "./{}", "{}/", "x/../../{}"]
BAD_JSON_VALUES = ["1e999", "NaN", "Infinity", "-Infinity", "9" * 5000, "1" + "0" * 400]


def byte_mutation(rng: np.random.Generator, data: bytes) -> tuple[str, bytes]:
    b = bytearray(data)
    n = len(b)
    op = rng.integers(9)
    i = int(rng.integers(n))
    k = int(rng.integers(1, 17))
    if op == 0:
        for _ in range(int(rng.integers(1, 9))):
            j = int(rng.integers(n))
            b[j] ^= 1 << int(rng.integers(8))
        return "bit flips", bytes(b)
    if op == 1:
        b[i : i + k] = rng.integers(0, 256, min(k, n - i), dtype=np.uint8).tobytes()
        return f"overwrite {k} at {i}", bytes(b)
    if op == 2:
        return f"truncate at {i}", bytes(b[:i])
    if op == 3:
        return f"insert {k} at {i}", bytes(b[:i]) + rng.bytes(k) + bytes(b[i:])
    if op == 4:
        return f"delete {k} at {i}", bytes(b[:i] + b[i + k :])
    if op == 5:
        return f"duplicate {k} at {i}", bytes(b[: i + k] + b[i : i + k] + b[i + k :])
    if op == 6:
        b[i : i + k] = bytes(min(k, n - i))
        return f"zero {k} at {i}", bytes(b)
    if op == 7:
        return f"append {k}", bytes(b) + rng.bytes(k)
    return f"truncate to {k}", bytes(b[:k])


def _header_mutation(rng: np.random.Generator, text: str) -> tuple[str, str]:
    """An invalid ``header.json``: duplicate keys, invalid values, cuts."""
    header = json.loads(text)
    op = int(rng.integers(7))
    if op == 0:
        key = str(rng.choice(list(header)))
        return f"duplicate key {key}", '{"' + key + '": 0, ' + text.lstrip()[1:]
    if op == 1:
        cut = int(rng.integers(1, len(text.rstrip())))
        return f"cut header at {cut}", text[:cut]
    if op == 2:
        key = str(rng.choice(["format", "format_version", "arrays"]))
        header.pop(key, None)
        return f"drop {key}", json.dumps(header)
    if op == 3:
        key = str(rng.choice(list(header)))
        bad = str(rng.choice(BAD_JSON_VALUES))
        body = json.dumps({**header, key: "@@"}).replace('"@@"', bad)
        return f"{key} = {bad[:8]}", body
    if op == 4:  # a container key of the wrong type or range
        key, values = [
            ("format", ["dbnoil-other", 3, None]),
            ("format_version", [0, 99, "1", 1.5, True, -1, 10**30]),
            ("arrays", [{}, "x", [1], None]),
        ][int(rng.integers(3))]
        value = values[int(rng.integers(len(values)))]
        return f"{key} = {value!r:.20}", json.dumps({**header, key: value})
    table = header.get("arrays") or [{}]
    i = int(rng.integers(len(table)))
    field, values = [
        ("shape", [[-1], [10**12, 2], "x", [1.5], [], [10**30]]),
        ("dtype", ["|O", "<c16", "<U3", "x", 5, "V8"]),
        ("sha256", ["0" * 64, "x", None]),
        ("member", ["../x.npy", "y.npy", "/abs.npy"]),
        ("name", ["", "a b", "../x", 3]),
    ][int(rng.integers(5))]
    if op == 5:
        value = values[int(rng.integers(len(values)))]
        table[i] = {**table[i], field: value}
        return f"arrays[{i}].{field} = {value!r:.20}", json.dumps({**header, "arrays": table})
    table.append(dict(table[i]))  # an array listed twice
    return f"arrays[{i}] listed twice", json.dumps({**header, "arrays": table})


def zip_mutation(rng: np.random.Generator, subject: Subject) -> tuple[str, bytes]:
    parts = members_of(subject.data)
    names = [n for n, _ in parts]
    npys = [i for i, (n, _) in enumerate(parts) if n.endswith(".npy")]
    i = int(rng.integers(len(parts)))
    j = int(rng.choice(npys)) if npys else i
    ops = ["dup", "dup-other", "bad-name", "drop", "extra", "crc", "stored-size", "declared-huge",
           "npy-rows", "npy-object", "npy-dtype", "npy-shape", "npy-cut", "npy-swap"]  # fmt: skip
    if subject.protected:
        ops += ["header"] * 6 + ["npy-byteorder", "npy-reshape", "swap-content"]
    op = str(rng.choice(ops))
    ms = [member(n, c) for n, c in parts]
    if op == "dup":
        ms.insert(int(rng.integers(len(ms) + 1)), member(*parts[i]))
    elif op == "dup-other":
        other = parts[(i + 1) % len(parts)][1]
        ms.append(member(names[i], other))
    elif op == "bad-name":
        pattern = BAD_NAMES[int(rng.integers(len(BAD_NAMES)))]
        ms[i] = member(pattern.format(names[i]), parts[i][1])
    elif op == "drop":
        if names[i] in OPTIONAL_MEMBERS:  # dropping it makes another valid file
            i = next(k for k, n in enumerate(names) if n not in OPTIONAL_MEMBERS)
        del ms[i]
        if not ms:
            return "drop the only member", b""
    elif op == "extra":
        ms.insert(int(rng.integers(len(ms) + 1)), member("extra.npy", npy_header((1,)) + bytes(8)))
    elif op == "crc":
        ms[i] = {**ms[i], "crc": (ms[i]["crc"] + 1) % 2**32}
    elif op == "stored-size":
        ms[i] = {"name": names[i], "data": parts[i][1], "method": 0, "size": len(parts[i][1]) + 8,
                 "crc": zlib.crc32(parts[i][1])}  # fmt: skip
    elif op == "declared-huge":
        ms[i] = {**ms[i], "size": int(rng.choice([2**31, 3 * 2**30, 2**32 - 1]))}
    elif op.startswith("npy-") or op == "swap-content":
        found = npy_parts(parts[j][1])
        if found is None:
            return op + " (not an npy)", subject.data[: len(subject.data) // 2]
        head, body = found
        shape = head["shape"]
        if op == "npy-rows":
            new = npy_header((10**12, *shape[1:]), head["descr"]) + body
        elif op == "npy-object":
            new = npy_header(shape, "|O") + body
        elif op == "npy-dtype":
            new = npy_header(shape, str(rng.choice(["<c16", "<U2", "|V8", "<M8[s]"]))) + body
        elif op == "npy-shape":
            new = npy_header((*shape, 2) if shape else (2,), head["descr"]) + body
        elif op == "npy-cut":
            new = npy_header(shape, head["descr"]) + body[: len(body) // 2]
        elif op == "npy-swap":  # the npy of another member, under this name
            k = int(rng.choice(npys))
            if parts[k][1] == parts[j][1] or npy_parts(parts[k][1])[0] == head:  # type: ignore[index]
                new = npy_header((len(body) + 1,), "|u1") + body + b"\0"
            else:
                new = parts[k][1]
        elif op == "npy-byteorder":
            swapped = head["descr"].replace("<", ">") if "<" in head["descr"] else ">i8"
            new = npy_header(shape, swapped) + body
        elif op == "npy-reshape":
            total = math.prod(shape)
            new = npy_header((total,) if len(shape) != 1 else (1, total), head["descr"]) + body
        else:  # swap-content: another member's npy data under this header
            k = int(rng.choice(npys))
            other = npy_parts(parts[k][1])
            body2 = other[1] if other is not None else b""
            if len(body2) == len(body) and body2 == body:
                body2 = bytes(len(body))
                if body2 == body:
                    body2 = b"\x01" * len(body)
            new = npy_header(shape, head["descr"]) + body2[: len(body)].ljust(len(body), b"\0")
        if new == parts[j][1]:
            return op + " (no change)", subject.data[:-1]
        ms[j] = member(names[j], new)
    elif op == "header":
        k = names.index("header.json")
        label, text = _header_mutation(rng, parts[k][1].decode())
        if text.encode() == parts[k][1]:
            return "header (no change)", subject.data[:-1]
        ms[k] = member("header.json", text.encode())
        op = f"header: {label}"
    return f"{op} ({names[i]}, {names[j]})", raw_zip(ms)


def csv_mutation(rng: np.random.Generator, data: bytes) -> tuple[str, bytes]:
    text = data.decode()
    lines = text.split("\n")
    body = [k for k in range(2, len(lines)) if lines[k]]  # data lines (after comment, header)
    op = int(rng.integers(10))
    if op == 0:
        cut = int(rng.integers(1, len(text) - 1))
        return f"cut at byte {cut}", text[:cut].encode()
    if op == 9 and "crc32=" in lines[0]:  # a digit changed: only the first line's CRC tells
        positions = [p for p, ch in enumerate(text) if ch.isdigit() and p > len(lines[0])]
        p = int(rng.choice(positions))
        ch = str((int(text[p]) + int(rng.integers(1, 10))) % 10)
        return f"digit {p} -> {ch}", (text[:p] + ch + text[p + 1 :]).encode()
    if op == 1:
        k = int(rng.choice(body))
        return f"cut before line {k}", "\n".join(lines[:k]).encode() + b"\n"
    if op == 2:
        k = int(rng.choice(body))
        return f"drop line {k}", "\n".join(lines[:k] + lines[k + 1 :]).encode()
    if op == 3:
        k = int(rng.choice(body))
        return f"duplicate line {k}", "\n".join(lines[: k + 1] + lines[k:]).encode()
    if op == 4:
        k = int(rng.choice(body))
        fields = lines[k].split(",")
        f = int(rng.integers(len(fields)))
        fields[f] = str(rng.choice(["nan", "inf", "-inf", "1e999", "abc", "", "1e", "0x10",
                                    "--1", "1..0", "NaN"]))  # fmt: skip
        return f"line {k} field {f} = {fields[f]}", "\n".join(
            [*lines[:k], ",".join(fields), *lines[k + 1 :]]
        ).encode()
    if op == 5:  # a separator or structure character broken (never a digit or sign)
        positions = [p for p, ch in enumerate(text) if ch in ",.\ne" and p > len(lines[0])]
        p = int(rng.choice(positions))
        ch = str(rng.choice([";", "\x00", "#", "a", "|", '"', ",", "\n", "."]))
        if ch == text[p]:
            ch = ";"
        return f"char {p} {text[p]!r} -> {ch!r}", (text[:p] + ch + text[p + 1 :]).encode()
    if op == 6:  # the first line's counts lie
        first = lines[0]
        for key in ("rows=", "trajectories="):
            if key in first and rng.integers(2):
                start = first.index(key) + len(key)
                end = start
                while end < len(first) and first[end].isdigit():
                    end += 1
                n = int(first[start:end])
                new = str(rng.choice([n + 1, n - 1, 0, "x", 10**30, -1]))
                first = first[:start] + new + first[end:]
                return f"first line {key}{new}", "\n".join([first, *lines[1:]]).encode()
        return "first line garbled", "\n".join(["# dbnoil rows=", *lines[1:]]).encode()
    if op == 7:  # a header column renamed to an unknown one or dropped
        header = lines[1].split(",")
        c = int(rng.integers(len(header)))
        if rng.integers(2):
            header[c] = "foo"
        else:
            del header[c]
        return f"header {header}", "\n".join([lines[0], ",".join(header), *lines[2:]]).encode()
    bad = rng.bytes(int(rng.integers(1, 8))).replace(b"\n", b"\x00")
    return "appended garbage", text.encode() + bad


def _json_insert(text: str, rng: np.random.Generator, kind: str) -> tuple[str, str]:
    """Duplicate, drop, retype or add a key of one object of a JSON document (textually)."""
    doc = json.loads(text)
    objs: list[dict] = []

    def walk(v: object) -> None:
        if isinstance(v, dict):
            objs.append(v)
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)

    walk(doc)
    target = objs[int(rng.integers(len(objs)))]
    key = str(rng.choice(list(target)))
    op = int(rng.integers(4)) if kind != "config" else int(rng.choice([0, 2, 3]))
    if op == 0:
        original = target[key]
        target[key] = "@@dup@@"
        body = json.dumps(doc).replace(
            json.dumps(key) + ': "@@dup@@"',
            f"{json.dumps(key)}: 1, {json.dumps(key)}: " + json.dumps(original),
            1,
        )
        return f"duplicate {key}", body
    if op == 1 and key in OPTIONAL_KEYS.get(kind, ()):  # dropping it makes another valid file
        op = 2
    if op == 1:
        del target[key]
        return f"drop {key}", json.dumps(doc)
    if op == 2:
        bad = [True, "x", [1], {}, 10**400, "@NaN@", "@1e999@"][int(rng.integers(7))]
        target[key] = bad
        body = json.dumps(doc).replace('"@NaN@"', "NaN").replace('"@1e999@"', "1e999")
        return f"{key} = {str(bad)[:10]}", body
    target["zz_unknown"] = 1
    return "unknown key", json.dumps(doc)


def json_mutation(rng: np.random.Generator, subject: Subject) -> tuple[str, bytes]:
    text = subject.data.decode()
    op = int(rng.integers(5))
    if op == 0:
        cut = int(rng.integers(1, len(text.rstrip())))
        return f"cut at {cut}", text[:cut].encode()
    if op == 1:  # a structural character replaced
        positions = [p for p, ch in enumerate(text) if ch in '{}[]:,"']
        p = int(rng.choice(positions))
        ch = str(rng.choice(list('{}[]:,"x')))
        if ch == text[p]:
            ch = "x"
        return f"char {p} -> {ch!r}", (text[:p] + ch + text[p + 1 :]).encode()
    if op == 2:
        doc = json.loads(text)
        other = [] if isinstance(doc, dict) else {}
        return "another type", json.dumps(other).encode()
    label, body = _json_insert(text, rng, subject.name)
    if body == text or json.loads(text) == _try_json(body):
        return label + " (no change)", text[:-3].encode()
    return label, body.encode()


def _try_json(text: str) -> object:
    try:
        return json.loads(text)
    except ValueError:
        return None


def cases(subject: Subject, n: int) -> list[tuple[str, bytes]]:
    rng = np.random.default_rng([SEED, sum(map(ord, subject.name))])
    out = []
    for _ in range(n):
        if subject.kind == "zip":
            label, data = (byte_mutation(rng, subject.data) if rng.random() < 0.45
                           else zip_mutation(rng, subject))  # fmt: skip
        elif subject.kind == "csv":
            label, data = csv_mutation(rng, subject.data)
        else:
            label, data = json_mutation(rng, subject)
        out.append((label, data))
    return out


# ===================================================================== the tests
def _outcome(subject: Subject, path: Path) -> str | None:
    """None when the load is acceptable, else what went wrong."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            value = subject.load(path)
        except DbnoilError:
            return None
        except Exception as exc:  # the finding: not a project error
            return f"{type(exc).__name__}: {str(exc)[:160]}"
    if subject.same(value):
        return None
    if caught:  # a change announced by a warning is not silent
        return None
    return "loaded with altered content, silently"


def test_the_suite_has_at_least_2000_cases():
    assert sum(N_CASES.values()) >= 2000


def _with_header(data: bytes, change: Callable[[dict], None]) -> bytes:
    """The archive with its header.json changed by ``change`` (every other member kept)."""
    parts = members_of(data)
    out = []
    for name, content in parts:
        if name == "header.json":
            header = json.loads(content)
            change(header)
            if "header_sha256" in header:  # the digest kept consistent with the edit
                header["header_sha256"] = header_digest(header)
            content = json.dumps(header).encode()
        out.append(member(name, content))
    return raw_zip(out)


@pytest.mark.parametrize(
    ("where", "value"),
    [
        (("world", "max_steps"), 1_000_000_000),
        (("learner", "cost_scale"), 1e-300),
        (("world", "start_radius"), [0, 1e300]),
        (("gng", "max_nodes"), 10**12),
        (("world", "dt"), 10**400),
    ],
)
def test_a_learner_header_goes_through_the_config_bounds(subjects, tmp_path, where, value):
    """The config inside a learner file meets the same bounds as any config."""

    def change(header: dict) -> None:
        found = []

        def walk(v: object) -> None:
            if isinstance(v, dict):
                if where[0] in v and isinstance(v[where[0]], dict) and where[1] in v[where[0]]:
                    found.append(v[where[0]])
                for x in v.values():
                    walk(x)

        walk(header)
        assert found, f"no {where} in the learner header"
        for section in found:
            section[where[1]] = value

    path = tmp_path / "l.npz"
    path.write_bytes(_with_header(subjects["learner"].data, change))
    with pytest.raises(DbnoilError) as info:
        dbnoil.OILLearner.load(path)
    # a bound names its field; a 401-digit integer is refused by the strict JSON reader itself
    assert where[1] in str(info.value) or "digits is out of range" in str(info.value)


@pytest.mark.parametrize("field", ["dt"])
def test_an_expert_header_dt_beyond_float_range(subjects, tmp_path, field):
    path = tmp_path / "e.npz"
    path.write_bytes(_with_header(subjects["expert"].data, lambda h: h.__setitem__(field, 10**400)))
    with pytest.raises(DbnoilError):
        dbnoil.ExpertDBN.load(path)


@pytest.mark.parametrize("name", list(N_CASES))
def test_corrupted_files_give_project_errors_or_the_same_content(subjects, tmp_path, name):
    subject = subjects[name]
    path = tmp_path / f"fuzzed{subject.suffix}"
    failures = []
    for label, data in cases(subject, N_CASES[name]):
        path.write_bytes(data)
        problem = _outcome(subject, path)
        if problem is not None:
            failures.append(f"{label}: {problem}")
    assert not failures, (
        f"{len(failures)} of {N_CASES[name]} corrupted {name} files:\n  "
        + "\n  ".join(failures[:25])
    )


# ----------------------------------------------------------------- bombs
def _bomb_members(subject: Subject, kind: str) -> bytes:
    """A copy of the subject with one ``.npy`` member replaced by a bomb."""
    parts = members_of(subject.data)
    ms = [member(n, c) for n, c in parts]
    j = max(
        (k for k, (n, _) in enumerate(parts) if n.endswith(".npy")),
        key=lambda k: len(parts[k][1]),
    )
    name = parts[j][0]
    head, _ = npy_parts(parts[j][1])  # type: ignore[misc]
    if kind == "declared":  # 1 MiB that inflates to 1 GiB, declaring 3 GiB
        stream, _ = zeros_stream(64)
        ms[j] = {"name": name, "data": stream, "method": 8, "crc": 0, "size": 3 * 2**30}
    elif kind == "honest":  # 512 MiB of zeros in about 0.5 MiB, every size true
        rows = 2**26 // max(1, math.prod(head["shape"][1:]))
        shape = (rows, *head["shape"][1:])
        prefix = npy_header(shape, head["descr"])
        itemsize = np.dtype(head["descr"]).itemsize
        n_bytes = math.prod(shape) * itemsize
        stream, crc = zeros_stream(n_bytes // 2**24, prefix)
        ms[j] = {"name": name, "data": stream, "method": 8, "crc": crc,
                 "size": len(prefix) + n_bytes}  # fmt: skip
        if subject.protected:  # the header's table announces the same shape (digest aside)
            k = [n for n, _ in parts].index("header.json")
            header = json.loads(parts[k][1])
            for entry in header["arrays"]:
                if entry["member"] == name:
                    entry["shape"] = list(shape)
            ms[k] = member("header.json", json.dumps(header).encode())
    else:  # a header announcing 10^12 rows, over the original data
        new = npy_header((10**12, *head["shape"][1:]), head["descr"]) + parts[j][1][-64:]
        ms[j] = member(name, new)
    return raw_zip(ms)


@pytest.mark.parametrize("kind", ["declared", "honest", "rows"])
@pytest.mark.parametrize("name", ["expert", "learner", "demos_npz", "irl_reward"])
def test_bombs_fail_fast_with_bounded_memory(subjects, tmp_path, name, kind):
    subject = subjects[name]
    data = _bomb_members(subject, kind)
    assert len(data) < 1.2 * 2**20
    path = tmp_path / f"bomb{subject.suffix}"
    path.write_bytes(data)
    tracemalloc.start()
    try:
        try:
            subject.load(path)
            raised: BaseException | None = None
        except BaseException as exc:
            raised = exc
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert isinstance(raised, DbnoilError), f"{name}/{kind}: {raised!r:.300}"
    assert peak < PEAK_LIMIT, f"{name}/{kind}: peak {peak / 2**20:.0f} MiB"


# ----------------------------------------------------------------- paths that are not files
@pytest.mark.parametrize(
    "name",
    [
        "expert",
        "learner",
        "demos_npz",
        "demos_csv",
        "irl_reward",
        "timing",
        "profile",
        "config",
    ],
)
def test_non_regular_paths_are_refused_at_once(subjects, tmp_path, name):
    """A directory, a FIFO and /dev/zero (behind a symlink): one project error, no blocking."""
    import os
    import threading

    subject = subjects[name]
    directory = tmp_path / f"dir{subject.suffix}"
    directory.mkdir()
    with pytest.raises(DbnoilError):
        subject.load(directory)
    fifo = tmp_path / f"fifo{subject.suffix}"
    os.mkfifo(fifo)
    box: list[BaseException | None] = []

    def load() -> None:
        try:
            subject.load(fifo)
            box.append(None)
        except BaseException as exc:
            box.append(exc)

    worker = threading.Thread(target=load, daemon=True)
    worker.start()
    worker.join(2.0)
    if worker.is_alive():  # blocked in open(): give it an end of file, then fail
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        worker.join(10.0)
        pytest.fail(f"{name}: loading a FIFO blocked")
    assert isinstance(box[0], DbnoilError), repr(box[0])
    # only now is /dev/zero safe to try in this process: the same check refuses it
    zero = tmp_path / f"zero{subject.suffix}"
    zero.symlink_to("/dev/zero")
    with pytest.raises(DbnoilError, match="device"):
        subject.load(zero)
