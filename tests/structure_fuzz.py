"""A structure-aware fuzzer of dbnoil's loaders: mutations that keep every digest consistent.

The byte-level fuzzer (``tests/test_fuzz_loaders.py``) mostly exercises the digests: a
flipped bit is refused because a SHA-256 no longer matches. This one edits what the files
*mean* and then recomputes every digest (an array's ``sha256`` in ``header.json``, the
header's own ``header_sha256``, the NPZ manifest, the CSV first line's SHA-256), so that
what is tested is the loaders' semantic checks: lengths, shapes, dtypes, values, metadata,
configuration, reproduction JSONs.

Each case is one mutation of one base file, made from ``(SEED, subject, index)`` alone (a
finding reproduces from its label). Its outcome is one of

``refused``
    The loader raised a :class:`~dbnoil.errors.DbnoilError` (one of the project's errors).
``loaded``
    It loaded, and what it loaded is what the file says (re-read independently of the
    loader: the arrays and header of a container, the rows of a CSV, the JSON document).
``foreign``
    Another exception escaped (a finding).
``silent``
    It loaded something other than what the file says, without a warning (a finding).
``crash``, ``hang``
    The process died (a signal) or a case ran past :data:`HANG_S` (findings).

The cases run in a child process (:func:`run_suite`): a crash ends the child, which is
restarted after the crashing case, and a hang is cut by an alarm (or, failing that, by
the parent's timeout). ``python benchmarks/bench_fuzz_loaders.py`` prints the counts and
the time; ``tests/test_structure_fuzz.py`` asserts them.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import hashlib
import io
import json
import shutil
import signal
import subprocess
import sys
import time
import warnings
import zipfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SEED = 20261219
#: Seconds one case may take before it counts as a hang.
HANG_S = 20
#: Cases per subject (at least 2,000 in all).
N_CASES = {
    "expert": 420,
    "learner": 360,
    "demos_npz": 340,
    "demos_npz_labels": 220,
    "demos_csv": 360,
    "run_json": 200,
    "tuning_json": 120,
    "profile_json": 100,
}
OUTCOMES = ("refused", "loaded", "foreign", "silent", "crash", "hang")
FINDINGS = ("foreign", "silent", "crash", "hang")


# ===================================================================== base files
def build_base(directory: Path, reproduction: Path | None = None) -> None:
    """Write the base files into ``directory`` (the reproduction's JSONs are copied from
    ``reproduction`` when given, else a micro reproduction is made there)."""
    import dbnoil
    from dbnoil.config import Config

    directory.mkdir(parents=True, exist_ok=True)
    cfg = Config().with_updates(world={"max_steps": 30}, gng={"max_nodes": 8, "passes": 2})
    demos = dbnoil.simulate_demonstrations(5, seed=0, config=cfg)
    expert = dbnoil.fit_expert(demos, cfg, seed=0)
    expert.save(directory / "expert.npz")
    learner = dbnoil.OILLearner(expert, cfg, seed=0)
    learner.learn(3)
    learner.build_qstar(seed=0)
    learner.save(directory / "learner.npz")
    demos.save(directory / "demos_npz.npz")
    demos.save(directory / "demos_csv.csv")
    labelled = dbnoil.Demonstrations.from_arrays(
        [np.asarray(z) for z in demos.positions[:3]],
        times=list(demos.times[:3]),
        ids=["vessel A", 17, "b#2"],
    )
    labelled.save(directory / "demos_npz_labels.npz")
    if reproduction is None:
        from dbnoil.experiments.reproduction import reproduce
        from dbnoil.experiments.runs import Profile

        reproduction = directory / "micro"
        micro = Profile("micro", episodes=6, test_starts=2, seeds=1, rhos=(3.0,))
        reproduce(
            micro,
            out=reproduction,
            config=Config().with_updates(
                experiment={"n_demonstrations": 10, "irl_iterations": 3}
            ),
        )
    run = sorted((reproduction / "runs").glob("*.json"))[0]
    shutil.copy(run, directory / "run_json.json")
    tuning = sorted((reproduction / "tuning").glob("*.json"))
    if tuning:
        shutil.copy(tuning[0], directory / "tuning_json.json")
    shutil.copy(reproduction / "profile.json", directory / "profile_json.json")


def _loader(name: str) -> Callable[[Path], Any]:
    import dbnoil
    from dbnoil.experiments import files

    return {
        "expert": dbnoil.ExpertDBN.load,
        "learner": dbnoil.OILLearner.load,
        "demos_npz": dbnoil.Demonstrations.load,
        "demos_npz_labels": dbnoil.Demonstrations.load,
        "demos_csv": dbnoil.Demonstrations.load,
        "run_json": files.read_run_result,
        "tuning_json": files.read_tuning_result,
        "profile_json": files.read_profile,
    }[name]


def _suffix(name: str) -> str:
    return ".csv" if name == "demos_csv" else ".json" if name.endswith("_json") else ".npz"


# ===================================================================== container files
def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=False)
    return buf.getvalue()


def _read_members(data: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist()}


def _write_members(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _arrays_of(members: dict[str, bytes]) -> dict[str, np.ndarray]:
    return {
        n[:-4]: np.load(io.BytesIO(d), allow_pickle=False)
        for n, d in members.items()
        if n.endswith(".npy")
    }


def _container(header: dict[str, Any], arrays: dict[str, np.ndarray]) -> bytes:
    """A container whose every digest matches: the table from ``arrays``, then the header's."""
    from dbnoil._core.persistence import header_digest

    members = {}
    table = []
    for name, arr in arrays.items():
        data = _npy(arr)
        members[f"{name}.npy"] = data
        table.append(
            {
                "name": name,
                "member": f"{name}.npy",
                "dtype": arr.dtype.str,
                "shape": [int(k) for k in arr.shape],
                "sha256": hashlib.sha256(data).hexdigest(),
            }
        )
    header = {**header, "arrays": table}
    header.pop("header_sha256", None)
    header["header_sha256"] = header_digest(header)
    return _write_members({"header.json": json.dumps(header).encode(), **members})


def _json_paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value of a JSON document."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _json_paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:6]):
            out += _json_paths(v, (*prefix, i))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _set(doc: Any, path: tuple, value: Any) -> None:
    for p in path[:-1]:
        doc = doc[p]
    doc[path[-1]] = value


def _delete(doc: Any, path: tuple) -> None:
    for p in path[:-1]:
        doc = doc[p]
    del doc[path[-1]]


#: Values a JSON field may be replaced with (the wrong type, the wrong range, huge, tiny).
JSON_VALUES: tuple[Any, ...] = (
    None, True, False, 0, -1, 1, 2, 3, 7, 2**31, 2**63, -(2**63), 10**30, 10**299,
    0.0, -0.0, 0.5, 1.5, -2.5, 1e-320, 5e-324, 1e-160, 1e300, 1e308, -1e308,
    "", "x", "global", "1", "nan", "PCG64", "2020-01-01T00:00:00", [], [1], [0, 0],
    [1.5, -1], ["a"], {}, {"a": 1}, [[1, 2], [3, 4]],
)  # fmt: skip


def _mutate_json(rng: np.random.Generator, doc: Any) -> tuple[str, Any]:
    """One semantic edit of a JSON document: a value replaced, a key dropped or added, a list
    shortened or lengthened."""
    doc = copy.deepcopy(doc)
    paths = _json_paths(doc)
    path = paths[int(rng.integers(len(paths)))]
    op = int(rng.integers(8))
    parent = _get(doc, path[:-1])
    if op == 0 and isinstance(parent, dict):
        _delete(doc, path)
        return f"drop {path}", doc
    if op == 1 and isinstance(parent, dict):
        parent[f"zz_{path[-1]}"] = 1
        return f"add a key beside {path}", doc
    value = _get(doc, path)
    if op == 2 and isinstance(value, list) and value:
        _set(doc, path, value[:-1])
        return f"shorten {path}", doc
    if op == 3 and isinstance(value, list) and value:
        _set(doc, path, [*value, value[-1]])
        return f"lengthen {path}", doc
    if op == 4 and isinstance(value, (int, float)) and not isinstance(value, bool):
        new = value * float(rng.choice([-1.0, 2.0, 1e6, 1e-6, 0.5]))
        if isinstance(value, int) and abs(new) < 2**62 and new == int(new):
            new = int(new)
        _set(doc, path, new)
        return f"scale {path}", doc
    new = JSON_VALUES[int(rng.integers(len(JSON_VALUES)))]
    _set(doc, path, copy.deepcopy(new))
    return f"{path} = {new!r:.30}", doc


def _mutate_array(rng: np.random.Generator, name: str, arr: np.ndarray) -> tuple[str, Any]:
    """One edit of an array: a value, the dtype, the shape, the length; ``None`` drops it."""
    op = int(rng.integers(12))
    a = np.array(arr, copy=True)
    if op == 0 and a.size:
        i = tuple(int(rng.integers(k)) for k in a.shape)
        if a.dtype.kind == "f":
            a[i] = rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e300, 0.0, 5e-324])
        elif a.dtype.kind in "iu":
            info = np.iinfo(a.dtype)
            a[i] = rng.choice([info.max, info.min, -1 if info.min < 0 else 0, 0, 2])
        else:
            a[i] = not a[i]
        return f"{name}[{i}] changed", a
    if op == 1:
        target = rng.choice(["<i4", "<u8", "<f4", "<i1", "|b1", "<f8", "<i8", "<u1", ">f8"])
        with np.errstate(all="ignore"):
            return f"{name} as {target}", a.astype(target)
    if op == 2 and a.ndim >= 1 and len(a):
        return f"{name} lost a row", a[:-1]
    if op == 3 and a.ndim >= 1 and len(a):
        return f"{name} gained a row", np.concatenate([a, a[-1:]])
    if op == 4 and a.ndim == 2:
        return f"{name} transposed", np.ascontiguousarray(a.T)
    if op == 5:
        return f"{name} flattened", a.reshape(-1)
    if op == 6:
        return f"{name} with an axis", a[None]
    if op == 7 and a.size and a.dtype.kind in "iu":
        wrapped = np.array([2**62, 2**62, 2**62, 2**62 + int(a.sum())], dtype=np.int64)
        return f"{name} wrapping int64", wrapped if a.ndim == 1 else a
    if op == 8 and a.ndim >= 1 and a.size:
        return f"{name} reversed", a[::-1].copy()
    if op == 9 and a.ndim >= 1:
        return f"{name} emptied", a[:0]
    if op == 10:
        return f"{name} dropped", None
    if a.size and a.dtype.kind in "iuf":
        with np.errstate(all="ignore"):
            return f"{name} negated", (-a).astype(a.dtype)
    return f"{name} zeroed", np.zeros_like(a)


def _mutate_container(rng: np.random.Generator, data: bytes) -> tuple[str, bytes]:
    members = _read_members(data)
    header = json.loads(members["header.json"])
    arrays = _arrays_of(members)
    if rng.random() < 0.5:
        body = {k: v for k, v in header.items() if k not in ("arrays", "header_sha256")}
        label, body = _mutate_json(rng, body)
        return f"header: {label}", _container(body, arrays)
    name = str(rng.choice(sorted(arrays)))
    label, new = _mutate_array(rng, name, arrays[name])
    if new is None:
        del arrays[name]
    else:
        arrays[name] = new
    if rng.random() < 0.15 and name in arrays:  # two arrays of the same shape swapped
        same = [k for k in arrays if k != name and arrays[k].shape == arrays[name].shape]
        if same:
            other = str(rng.choice(same))
            arrays[name], arrays[other] = arrays[other], arrays[name]
            label += f", swapped with {other}"
    body = {k: v for k, v in header.items() if k not in ("arrays", "header_sha256")}
    return f"array: {label}", _container(body, arrays)


# ===================================================================== NPZ and CSV demonstrations
def _npz_with_manifest(arrays: dict[str, np.ndarray]) -> bytes:
    from dbnoil.data.files import npz_arrays_and_manifest

    arrays = {k: v for k, v in arrays.items() if k != "manifest_utf8"}
    return _write_members(dict(npz_arrays_and_manifest(arrays)))


def _mutate_npz(rng: np.random.Generator, data: bytes) -> tuple[str, bytes]:
    arrays = _arrays_of(_read_members(data))
    arrays.pop("manifest_utf8", None)
    name = str(rng.choice(sorted(arrays)))
    label, new = _mutate_array(rng, name, arrays[name])
    if new is None:
        del arrays[name]
    else:
        arrays[name] = new
    if rng.random() < 0.15 and "true_positions" in arrays and "positions" in arrays:
        arrays["positions"], arrays["true_positions"] = arrays["true_positions"], arrays["positions"]
        label += ", positions swapped with true_positions"
    return label, _npz_with_manifest(arrays)


CSV_CELLS = (
    "nan", "inf", "-inf", "1e999", "", " ", "abc", "0x10", "1e", "--1", "\u0661", "\uff11",
    "1.5\u00a0", "1,5", "0", "-0", "1e308", "5e-324", "999999999999999999999", "2020-01-01",
    "2020-01-01T00:00:00Z", "3", "-3", "17",
)  # fmt: skip


def _csv_with_digest(first: str, rows: list[list[str]]) -> bytes:
    from dbnoil.data.files import csv_first_line

    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    body = out.getvalue().encode()
    fields = dict(tok.split("=", 1) for tok in first.split()[2:] if "=" in tok)
    line = csv_first_line(
        int(fields["rows"]) if fields.get("rows", "").isdigit() else 0,
        int(fields["trajectories"]) if fields.get("trajectories", "").isdigit() else 0,
        fields.get("ids", "int"),
        fields.get("time_origin"),
        body,
    )
    return line.encode() + body


def _mutate_csv(rng: np.random.Generator, data: bytes) -> tuple[str, bytes]:
    text = data.decode()
    first, _, rest = text.partition("\n")
    rows = list(csv.reader(io.StringIO(rest)))
    header, body = rows[0], rows[1:]
    op = int(rng.integers(9))
    counts = {"rows": len(body), "trajectories": len({r[0] for r in body})}
    first_fields = dict(tok.split("=", 1) for tok in first.split()[2:] if "=" in tok)
    if op == 0:
        r, c = int(rng.integers(len(body))), int(rng.integers(len(header)))
        cell = str(rng.choice(CSV_CELLS))
        body[r][c] = cell
        label = f"row {r} {header[c]} = {cell!r}"
    elif op == 1:
        r = int(rng.integers(len(body)))
        body.insert(r, list(body[r]))
        label = f"row {r} duplicated"
    elif op == 2:
        r = int(rng.integers(1, len(body)))
        body[r - 1], body[r] = body[r], body[r - 1]
        label = f"rows {r - 1} and {r} swapped"
    elif op == 3:
        r = int(rng.integers(len(body)))
        del body[r]
        label = f"row {r} dropped"
    elif op == 4:
        c = int(rng.integers(len(header)))
        header = [*header[:c], *header[c + 1 :]]
        body = [[*row[:c], *row[c + 1 :]] for row in body]
        label = "a column dropped"
    elif op == 5:
        header = [*header, str(rng.choice(["x", "altitude", "", "t"]))]
        body = [[*row, "1.0"] for row in body]
        label = f"column {header[-1]!r} added"
    elif op == 6:
        key = str(rng.choice(["ids", "time_origin", "rows", "trajectories"]))
        value = str(rng.choice(["int", "str", "mixed", "other", "not-a-date",
                                "2020-01-01T00:00:00", "0", "99", "-1", "x"]))  # fmt: skip
        first_fields[key] = value
        label = f"first line {key}={value}"
    elif op == 7:
        r = int(rng.integers(len(body)))
        body[r][1] = body[max(r - 1, 0)][1]
        label = f"row {r} time repeats the row before"
    else:
        r = int(rng.integers(len(body)))
        body[r][0] = str(rng.choice(["label", "-5", "1.5", "9223372036854775808", " 3", "7"]))
        label = f"row {r} id = {body[r][0]!r}"
    if op not in (6,):
        first_fields.update({k: str(v) for k, v in counts.items()} if rng.random() < 0.5 else {})
    line = "# dbnoil " + " ".join(f"{k}={v}" for k, v in first_fields.items())
    return label, _csv_with_digest(line, [header, *body])


# ===================================================================== oracles
def _same_arrays(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    if set(a) != set(b):
        return False
    for k in a:
        x, y = a[k], b[k]
        if x.shape != y.shape:
            return False
        if x.dtype.kind == "b" or y.dtype.kind == "b":
            if not np.array_equal(x.astype(bool), y.astype(bool)) or x.dtype.kind != y.dtype.kind:
                return False
        elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f" and y.dtype.kind == "f"):
            return False
    return True


def _container_says(data: bytes, kind: str) -> tuple[dict, dict]:
    members = _read_members(data)
    header = json.loads(members["header.json"])
    header = {k: v for k, v in header.items() if k not in _VOLATILE}
    return header, _arrays_of(members)


_VOLATILE = ("arrays", "header_sha256", "format_version", "dbnoil_version")


def _container_oracle(value: Any, data: bytes, directory: Path, kind: str) -> bool:
    """The loaded model, saved again, holds what the mutated file holds."""
    path = directory / f"resaved-{kind}.npz"
    value.save(path)
    said_header, said_arrays = _container_says(data, kind)
    got_header, got_arrays = _container_says(path.read_bytes(), kind)
    if kind == "learner":  # a config's missing fields take their defaults (documented)
        from dbnoil.config import Config

        with contextlib.suppress(Exception):
            said_header["config"] = Config.from_dict(said_header["config"]).to_dict()
    return said_header == got_header and _same_arrays(said_arrays, got_arrays)


def _demos_rows(demos: Any) -> list[tuple]:
    out = []
    for k, tid in enumerate(demos.ids):
        t, z = demos.times[k], demos.positions[k]
        tz = None if demos.true_positions is None else demos.true_positions[k]
        for j in range(len(t)):
            row = (tid, float(t[j]), *map(float, z[j]))
            if tz is not None:
                row += tuple(map(float, tz[j]))
            out.append(row)
    return sorted(out, key=repr)


def _npz_oracle(value: Any, data: bytes) -> bool:
    arrays = _arrays_of(_read_members(data))
    ids = arrays["trajectory_id"]
    if "labels_utf8" in arrays:
        raw, off = arrays["labels_utf8"].tobytes(), arrays["labels_offsets"]
        table = [
            raw[int(off[j]) : int(off[j + 1])].decode()
            if arrays["labels_kind"][j] == 1
            else int(raw[int(off[j]) : int(off[j + 1])].decode())
            for j in range(len(arrays["labels_kind"]))
        ]
        ids = [table[int(i)] for i in ids]
    else:
        ids = [int(i) for i in ids]
    t, z = arrays["t"].astype(float), arrays["positions"].astype(float)
    tz = arrays["true_positions"].astype(float) if "true_positions" in arrays else None
    rows = []
    for i in range(len(ids)):
        row = (ids[i], float(t[i]), *map(float, z[i]))
        if tz is not None:
            row += tuple(map(float, tz[i]))
        rows.append(row)
    return sorted(set(rows), key=repr) == sorted(set(_demos_rows(value)), key=repr) and len(
        rows
    ) == value.n_samples


def _csv_oracle(value: Any, data: bytes) -> bool:
    rows = list(csv.reader(io.StringIO(data.decode().partition("\n")[2])))
    header, body = rows[0], rows[1:]
    col = {name: header.index(name) for name in header}
    used = ["t", *[c for c in ("x", "y", "z") if c in col]]
    used += [f"true_{c}" for c in used[1:] if f"true_{c}" in col]
    said = set()
    for r in body:
        tid_text = r[col["trajectory_id"]].strip()
        tid: Any = int(tid_text) if tid_text.lstrip("+-").isdigit() else tid_text
        said.add((tid, *(float(r[col[c]]) for c in used)))
    # ids compared as text: the first line's ids= (digested) says whether "7" is 7
    got = {(str(g[0]), *g[1:]) for g in _demos_rows(value)}
    said = {(str(s[0]), *s[1:]) for s in said}
    return said == got


def _plain(v: Any) -> Any:
    """A loaded JSON-like value as its file writes it: tuples as lists, NaN as null."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, float) and v != v:
        return None
    return v


def _json_oracle(value: Any, data: bytes) -> bool:
    got = value.to_dict() if hasattr(value, "to_dict") else value
    return bool(_plain(got) == _plain(json.loads(data)))


def _agrees(name: str, value: Any, data: bytes, directory: Path) -> bool:
    if name in ("expert", "learner"):
        return _container_oracle(value, data, directory, name)
    if name.startswith("demos_npz"):
        return _npz_oracle(value, data)
    if name == "demos_csv":
        return _csv_oracle(value, data)
    return _json_oracle(value, data)


# ===================================================================== cases
def make_case(name: str, base: bytes, index: int) -> tuple[str, bytes]:
    """Case ``index`` of subject ``name``: a label and the mutated file."""
    rng = np.random.default_rng([SEED, sum(map(ord, name)), index])
    if name in ("expert", "learner"):
        return _mutate_container(rng, base)
    if name.startswith("demos_npz"):
        return _mutate_npz(rng, base)
    if name == "demos_csv":
        return _mutate_csv(rng, base)
    label, doc = _mutate_json(rng, json.loads(base))
    return label, json.dumps(doc).encode()


class _Hang(BaseException):
    pass


def _on_alarm(signum: int, frame: Any) -> None:
    raise _Hang


def run_case(name: str, base: bytes, index: int, directory: Path) -> tuple[str, str, str]:
    """``(outcome, label, detail)`` of one case (see the module docstring)."""
    from dbnoil.errors import DbnoilError

    label, data = make_case(name, base, index)
    path = directory / f"case{_suffix(name)}"
    path.write_bytes(data)
    load = _loader(name)
    signal.signal(signal.SIGALRM, _on_alarm)
    signal.alarm(HANG_S)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                value = load(path)
            except DbnoilError:
                return "refused", label, ""
            except _Hang:
                return "hang", label, f"over {HANG_S} s"
            except Exception as exc:
                return "foreign", label, f"{type(exc).__name__}: {str(exc)[:200]}"
        try:
            ok = _agrees(name, value, data, directory)
        except _Hang:
            return "hang", label, "the oracle"
        except Exception as exc:  # the oracle could not read what loaded: not the loader's
            return "silent", label, f"oracle: {type(exc).__name__}: {str(exc)[:160]}"
        if ok or caught:
            return "loaded", label, ""
        return "silent", label, "loaded content differs from the file"
    finally:
        signal.alarm(0)


def _child(base_dir: Path, plan: list[tuple[str, int, int]], progress: Path) -> None:
    """Run ``plan`` (subject, first index, last index + 1), one line per case in ``progress``."""
    work = base_dir / "work"
    work.mkdir(exist_ok=True)
    bases = {name: (base_dir / f"{name}{_suffix(name)}").read_bytes() for name, _, _ in plan}
    with open(progress, "a", buffering=1) as out:
        for name, start, stop in plan:
            for i in range(start, stop):
                out.write(json.dumps(["start", name, i]) + "\n")
                outcome, label, detail = run_case(name, bases[name], i, work)
                out.write(json.dumps(["done", name, i, outcome, label, detail]) + "\n")


def run_suite(
    base_dir: Path,
    n_cases: dict[str, int] | None = None,
    *,
    timeout_s: float = 1800.0,
    hang_s: float = HANG_S,
) -> dict[str, Any]:
    """Run every case in child processes; return the counts, the findings and the time.

    A child that dies (a crash) or stops reporting for ``2 * hang_s`` (a hang the alarm
    could not cut) is replaced by a new one that starts after that case.
    """
    n_cases = dict(N_CASES if n_cases is None else n_cases)
    names = [n for n in n_cases if (base_dir / f"{n}{_suffix(n)}").exists()]
    counts: dict[str, Counter] = {n: Counter() for n in names}
    findings: list[list[Any]] = []
    done: dict[str, int] = dict.fromkeys(names, 0)
    progress = base_dir / "progress.jsonl"
    t0 = time.perf_counter()
    while any(done[n] < n_cases[n] for n in names):
        if time.perf_counter() - t0 > timeout_s:
            raise TimeoutError(f"the fuzz suite ran past {timeout_s} s")
        plan = [(n, done[n], n_cases[n]) for n in names if done[n] < n_cases[n]]
        progress.write_text("")
        code = (
            "import sys, json; from pathlib import Path; from tests import structure_fuzz as f; "
            "f._child(Path(sys.argv[1]), json.loads(sys.argv[2]), Path(sys.argv[3]))"
        )
        proc = subprocess.Popen(
            [sys.executable, "-c", code, str(base_dir), json.dumps(plan), str(progress)],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        last_size, last_change = -1, time.perf_counter()
        while proc.poll() is None:
            time.sleep(0.05)
            size = progress.stat().st_size
            if size != last_size:
                last_size, last_change = size, time.perf_counter()
            elif time.perf_counter() - last_change > 2 * hang_s:
                proc.kill()
                proc.wait()
                break
        returncode = proc.wait()
        stderr = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        if proc.stderr:
            proc.stderr.close()
        started: tuple[str, int] | None = None
        for line in progress.read_text().splitlines():
            entry = json.loads(line)
            if entry[0] == "start":
                started = (entry[1], entry[2])
                continue
            _, name, i, outcome, label, detail = entry
            counts[name][outcome] += 1
            done[name] = i + 1
            started = None
            if outcome in FINDINGS:
                findings.append([name, i, outcome, label, detail])
        if returncode > 0:  # a Python error of the fuzzer itself, not of a loader
            raise RuntimeError(f"the fuzz child failed ({returncode}): {stderr[-2000:]}")
        if started is not None:  # the child died of a signal, or hung, inside this case
            name, i = started
            outcome = "hang" if returncode == -signal.SIGKILL else "crash"
            counts[name][outcome] += 1
            findings.append([name, i, outcome, "", f"exit {returncode}: {stderr[-300:]}"])
            done[name] = i + 1
    elapsed = time.perf_counter() - t0
    total = Counter()
    for c in counts.values():
        total.update(c)
    return {
        "cases": sum(total.values()),
        "counts": {n: {o: counts[n][o] for o in OUTCOMES} for n in names},
        "total": {o: total[o] for o in OUTCOMES},
        "findings": findings,
        "seconds": elapsed,
    }


def print_report(result: dict[str, Any]) -> None:
    """The counts as a table, then the findings."""
    width = max(len(n) for n in result["counts"])
    head = f"{'loader':<{width}}  " + "  ".join(f"{o:>8}" for o in OUTCOMES) + "     cases"
    print(head)
    print("-" * len(head))
    for name, c in result["counts"].items():
        cells = "  ".join(f"{c[o]:>8}" for o in OUTCOMES)
        print(f"{name:<{width}}  {cells}  {sum(c.values()):>8}")
    cells = "  ".join(f"{result['total'][o]:>8}" for o in OUTCOMES)
    print(f"{'all':<{width}}  {cells}  {result['cases']:>8}")
    print(f"\n{result['cases']} cases in {result['seconds']:.1f} s")
    for f in result["findings"][:40]:
        print("finding:", *f)


if __name__ == "__main__":  # pragma: no cover
    with contextlib.suppress(KeyboardInterrupt):
        base = Path(sys.argv[1])
        print_report(run_suite(base))
