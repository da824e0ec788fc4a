"""The versioned expert file format (dbnoil._core.persistence): round trips, failure modes, fuzzing."""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbnoil._core import persistence
from dbnoil.errors import ModelError, ModelFormatError
from dbnoil.expert import file_format as expert_format
from dbnoil.expert.dbn import ExpertDBN, TrainingRecord
from dbnoil.expert.vocabulary import dwell_times, transition_counts


# ----------------------------------------------------------------------------- helpers
def make_model(M: int = 3, d: int = 2, seed: int = 0, *, metadata: dict | None = None) -> ExpertDBN:
    rng = np.random.default_rng(seed)
    D = 2 * d
    means = rng.normal(size=(M, D)) * 5
    L = rng.normal(size=(M, D, D))
    covs = L @ np.swapaxes(L, 1, 2) + 0.5 * np.eye(D)
    T = rng.random((M, M)) + 0.1
    T /= T.sum(1, keepdims=True)
    p0 = rng.random(M) + 0.1
    p0 /= p0.sum()
    prior = rng.random(M) + 0.1
    prior /= prior.sum()
    return ExpertDBN.from_parameters(
        means,
        covs,
        T,
        dt=0.25,
        initial_probabilities=p0,
        process_noise=0.3,
        R=0.02,
        cluster_prior=prior,
        metadata=metadata
        if metadata is not None
        else {"note": "hand-built", "seed": seed, "x": [1, 2.5]},
    )


def _save_expert(model, path):
    """The expert writer, as ExpertDBN.save calls it."""
    return ExpertDBN.save(model, path)


def make_record(model: ExpertDBN, seed: int = 0, n: int = 3) -> TrainingRecord:
    rng = np.random.default_rng(seed)
    M, D, d = model.n_clusters, 2 * model.dim, model.dim
    lengths = rng.integers(1, 6, size=n).astype(np.int64)
    N = int(lengths.sum())
    labels = rng.integers(0, M, size=N).astype(np.int64)
    per_traj = np.split(labels, np.cumsum(lengths)[:-1])
    return TrainingRecord(
        generalized_states=rng.normal(size=(N, D)),
        generalized_errors=rng.normal(size=(N, D + d)),
        labels=labels,
        lengths=lengths,
        counts=np.bincount(labels, minlength=M).astype(np.int64),
        transition_counts=transition_counts(per_traj, M),
        dwell_time=dwell_times(per_traj, M),
        edges=np.array([[0, M - 1]], dtype=np.int64) if M > 1 else np.zeros((0, 2), dtype=np.int64),
    )


def with_training(model: ExpertDBN, record: TrainingRecord) -> ExpertDBN:
    return ExpertDBN(
        *model.get_cpds(),
        dt=model.dt,
        cluster_prior=model.cluster_prior,
        training=record,
        metadata=model.metadata,
    )


def assert_same(a: ExpertDBN, b: ExpertDBN) -> None:
    assert a.equals(b)
    assert a.dt == b.dt
    assert a.metadata == b.metadata
    assert json.dumps(a.metadata) == json.dumps(b.metadata)
    for ca, cb in zip(a.get_cpds(), b.get_cpds(), strict=True):
        assert type(ca) is type(cb)
        for key, arr in ca.arrays().items():
            other = cb.arrays()[key]
            assert arr.dtype == other.dtype and arr.shape == other.shape
            assert arr.tobytes() == other.tobytes()  # bit for bit (signed zeros, NaN payloads)
    assert a.cluster_prior.tobytes() == b.cluster_prior.tobytes()
    if a.training is None:
        assert b.training is None
    else:
        assert b.training is not None
        for key, arr in a.training.arrays().items():
            other = b.training.arrays()[key]
            assert arr.dtype == other.dtype and arr.shape == other.shape, key
            assert np.asarray(arr).tobytes() == other.tobytes(), key


def read_zip(path: Path) -> tuple[dict[str, Any], dict[str, bytes]]:
    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    return json.loads(members.pop("header.json")), members


def write_zip(
    path: Path,
    header: Any,
    members: dict[str, bytes],
    *,
    raw_header: bytes | None = None,
    compression: int = zipfile.ZIP_DEFLATED,
) -> None:
    if isinstance(header, dict) and "header_sha256" in header:
        # keep the digest consistent, so that the loader's own checks are what is tested
        header["header_sha256"] = persistence.header_digest(header)
    with zipfile.ZipFile(path, "w", compression=compression) as zf:
        zf.writestr("header.json", raw_header if raw_header is not None else json.dumps(header))
        for name, data in members.items():
            zf.writestr(name, data)


def npy(arr: np.ndarray, *, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def replace_array(
    path: Path, name: str, arr: np.ndarray, *, fix_table: bool = True, **kw: Any
) -> None:
    """Put ``arr`` in member ``name``.npy, updating the header's table unless told not to."""
    header, members = read_zip(path)
    data = npy(arr, **kw)
    members[f"{name}.npy"] = data
    if fix_table:
        for entry in header["arrays"]:
            if entry["name"] == name:
                entry.update(
                    dtype=arr.dtype.str,
                    shape=list(arr.shape),
                    sha256=hashlib.sha256(data).hexdigest(),
                )
    write_zip(path, header, members)


def edit_header(path: Path, fn: Any) -> None:
    header, members = read_zip(path)
    fn(header)
    write_zip(path, header, members)


def expect_error(path: Path, *fragments: str) -> ModelFormatError:
    with pytest.raises(ModelFormatError) as info:
        ExpertDBN.load(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return info.value


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    path = tmp_path / "expert.npz"
    _save_expert(make_model(), path)
    return path


@pytest.fixture
def saved_training(tmp_path: Path) -> Path:
    model = make_model(seed=2)
    path = tmp_path / "expert_t.npz"
    _save_expert(with_training(model, make_record(model, seed=3)), path)
    return path


# ----------------------------------------------------------------------------- round trips
def test_round_trip_hand_built(tmp_path: Path) -> None:
    model = make_model()
    path = tmp_path / "m.npz"
    _save_expert(model, path)
    loaded = ExpertDBN.load(path)
    assert_same(model, loaded)
    assert loaded.training is None
    assert loaded.check_model()


def test_round_trip_with_training_record(tmp_path: Path) -> None:
    base = make_model(M=4, d=2, seed=5)
    model = with_training(base, make_record(base, seed=6))
    path = tmp_path / "m.npz"
    model.save(str(path))  # through the ExpertDBN methods
    loaded = ExpertDBN.load(str(path))
    assert_same(model, loaded)
    assert loaded.training is not None


def test_round_trip_pathlike_and_str(tmp_path: Path) -> None:
    model = make_model(M=1, d=1)
    _save_expert(model, str(tmp_path / "a.npz"))
    assert_same(model, ExpertDBN.load(tmp_path / "a.npz"))


def test_saving_is_deterministic_and_overwrites(tmp_path: Path) -> None:
    model = make_model()
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    _save_expert(model, a)
    _save_expert(model, b)
    assert a.read_bytes() == b.read_bytes()
    other = make_model(seed=9)
    _save_expert(other, a)
    assert_same(other, ExpertDBN.load(a))


def test_file_is_a_plain_npz_with_documented_header(saved: Path) -> None:
    header, members = read_zip(saved)
    assert header["format"] == "dbnoil-expert"
    assert header["format_version"] == expert_format.EXPERT_FORMAT_VERSION == 3
    assert isinstance(header["dbnoil_version"], str)
    assert header["header_sha256"] == persistence.header_digest(header)
    assert header["cpds"] == expert_format.expert_layout()
    assert "online" not in header  # a model without an online state: version 1's keys
    assert header["training"] is None
    names = [e["name"] for e in header["arrays"]]
    assert names == [
        "initial/probabilities",
        "transition/matrix",
        "emission/means",
        "emission/covariances",
        "dynamics/A",
        "dynamics/B",
        "dynamics/inputs",
        "dynamics/noise",
        "observation/H",
        "observation/R",
        "cluster_prior",
    ]
    assert set(members) == {f"{n}.npy" for n in names}
    for entry in header["arrays"]:
        assert hashlib.sha256(members[entry["member"]]).hexdigest() == entry["sha256"]
    with np.load(saved, allow_pickle=False) as npz:
        np.testing.assert_array_equal(npz["emission/means"], make_model().means)


def test_fitted_model_round_trip(tmp_path: Path) -> None:
    import dbnoil
    from dbnoil.expert.fitting import fit_expert

    model = fit_expert(dbnoil.simulate_demonstrations(20, seed=0), seed=0)
    path = tmp_path / "fitted.npz"
    _save_expert(model, path)
    loaded = ExpertDBN.load(path)
    assert_same(model, loaded)
    assert loaded.training is not None and loaded.metadata["seed"] == 0


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=5), children, max_size=3)
    ),
    max_leaves=10,
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    M=st.integers(1, 4),
    d=st.integers(1, 3),
    seed=st.integers(0, 2**32 - 1),
    dt=st.floats(1e-3, 10.0),
    scale=st.sampled_from([1e-300, 1e-3, 1.0, 1e6]),
    signed_zero=st.booleans(),
    training=st.booleans(),
    metadata=st.dictionaries(st.text(max_size=6), json_values, max_size=4),
)
def test_hypothesis_round_trip(
    M: int,
    d: int,
    seed: int,
    dt: float,
    scale: float,
    signed_zero: bool,
    training: bool,
    metadata: dict,
) -> None:
    base = make_model(M, d, seed, metadata=metadata)
    means = base.means * scale
    if signed_zero:
        means = means.copy()
        means[0, 0] = -0.0
    model = ExpertDBN.from_parameters(
        means,
        base.covariances,
        base.transition_matrix,
        dt=dt,
        initial_probabilities=base.initial_probabilities,
        cluster_prior=base.cluster_prior,
        metadata=metadata,
    )
    if training:
        model = with_training(model, make_record(model, seed=seed % 1000))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.npz"
        _save_expert(model, path)
        assert_same(model, ExpertDBN.load(path))


# ----------------------------------------------------------------------------- fuzzing
def _load_or_format_error(path: Path) -> None:
    try:
        model = ExpertDBN.load(path)
    except ModelFormatError as exc:
        assert str(path) in str(exc)
        return
    assert model.check_model()


def test_truncation_at_many_positions(saved_training: Path, tmp_path: Path) -> None:
    data = saved_training.read_bytes()
    n = len(data)
    edges = {0, 1, 2, 3, 4, 30, n - 1, n - 2, n - 21, n - 22, n - 23}
    positions = set(range(0, n, max(1, n // 200))) | edges
    target = tmp_path / "cut.npz"
    for cut in sorted(p for p in positions if 0 <= p < n):
        target.write_bytes(data[:cut])
        with pytest.raises(ModelFormatError) as info:
            ExpertDBN.load(target)
        assert str(target) in str(info.value)


def test_random_byte_flips(saved_training: Path, tmp_path: Path) -> None:
    data = saved_training.read_bytes()
    rng = np.random.default_rng(20240601)
    target = tmp_path / "flipped.npz"
    outcomes = {"error": 0, "loaded": 0}
    for _ in range(300):
        buf = bytearray(data)
        for pos in rng.integers(0, len(buf), size=int(rng.integers(1, 4))):
            buf[pos] ^= int(rng.integers(1, 256))
        target.write_bytes(bytes(buf))
        try:
            model = ExpertDBN.load(target)
        except ModelFormatError as exc:
            assert str(target) in str(exc)
            outcomes["error"] += 1
        else:
            assert model.check_model()
            outcomes["loaded"] += 1
    assert outcomes["error"] > 200


def test_byte_flips_in_header_member(saved: Path, tmp_path: Path) -> None:
    """Flips inside stored (uncompressed) header bytes: the zip CRC must catch them."""
    header, members = read_zip(saved)
    stored = tmp_path / "stored.npz"
    write_zip(stored, header, members, compression=zipfile.ZIP_STORED)
    ExpertDBN.load(stored)  # sanity: a stored archive is fine
    data = stored.read_bytes()
    with zipfile.ZipFile(stored) as zf:
        info = zf.getinfo("header.json")
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    target = tmp_path / "flipped.npz"
    rng = np.random.default_rng(7)
    for pos in rng.integers(start, start + info.compress_size, size=60):
        buf = bytearray(data)
        buf[pos] ^= int(rng.integers(1, 256))
        target.write_bytes(bytes(buf))
        expect_error(target, "corrupted")


# ----------------------------------------------------------------------------- failure modes
def test_missing_file(tmp_path: Path) -> None:
    expect_error(tmp_path / "nope.npz", "no such file")


def test_directory(tmp_path: Path) -> None:
    expect_error(tmp_path, "directory")


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.npz"
    path.write_bytes(b"")
    expect_error(path, "empty")


def test_not_a_zip(tmp_path: Path) -> None:
    path = tmp_path / "text.npz"
    path.write_text("hello, this is not a model\n")
    expect_error(path, "not a zip")


def test_plain_npy_is_not_a_model(tmp_path: Path) -> None:
    path = tmp_path / "plain.npy"
    np.save(path, np.arange(3))
    expect_error(path, "not a zip")


def test_zip_without_header(tmp_path: Path) -> None:
    path = tmp_path / "other.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("readme.txt", "hi")
    expect_error(path, "header.json")


def test_truncated(saved: Path) -> None:
    data = saved.read_bytes()
    saved.write_bytes(data[: len(data) // 2])
    expect_error(saved, "truncated")


def test_zip_crc_error(saved: Path, tmp_path: Path) -> None:
    header, members = read_zip(saved)
    stored = tmp_path / "stored.npz"
    write_zip(stored, header, members, compression=zipfile.ZIP_STORED)
    with zipfile.ZipFile(stored) as zf:
        info = zf.getinfo("emission/means.npy")
    data = bytearray(stored.read_bytes())
    data[
        info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size - 3
    ] ^= 0xFF
    stored.write_bytes(bytes(data))
    exc = expect_error(stored, "corrupted", "emission/means.npy")
    assert "CRC" in str(exc)


def test_bad_json(saved: Path) -> None:
    _, members = read_zip(saved)
    write_zip(saved, None, members, raw_header=b'{"format": "dbnoil-expert", ')
    expect_error(saved, "corrupted", "not valid JSON")


def test_header_not_utf8(saved: Path) -> None:
    _, members = read_zip(saved)
    write_zip(saved, None, members, raw_header=b'{"format": "\xff\xfe"}')
    expect_error(saved, "not valid JSON")


def test_header_with_nan_or_duplicate_keys(saved: Path) -> None:
    header, members = read_zip(saved)
    text = json.dumps(header).replace('"dt": 0.25', '"dt": NaN')
    write_zip(saved, None, members, raw_header=text.encode())
    expect_error(saved, "not valid JSON")
    text = json.dumps(header)[:-1] + ', "dt": 1.0}'
    write_zip(saved, None, members, raw_header=text.encode())
    expect_error(saved, "duplicate key")


def test_header_not_an_object(saved: Path) -> None:
    _, members = read_zip(saved)
    write_zip(saved, None, members, raw_header=b"[1, 2]")
    expect_error(saved, "not a JSON object")


def test_digest_mismatch(saved: Path) -> None:
    model = make_model()
    means = model.means.copy()
    means[0, 0] += 1.0
    replace_array(saved, "emission/means", means, fix_table=False)
    expect_error(saved, "corrupted", "emission/means", "SHA-256")


@pytest.mark.parametrize(
    ("fmt", "fragment"),
    [
        ("dbnoil-learner", "'dbnoil-learner'"),
        ("something-else", "wrong format"),
        (None, "wrong format"),
    ],
)
def test_wrong_format_name(saved: Path, fmt: str | None, fragment: str) -> None:
    edit_header(saved, lambda h: h.update(format=fmt))
    expect_error(saved, "wrong format", fragment)


def test_format_name_missing(saved: Path) -> None:
    edit_header(saved, lambda h: h.pop("format"))
    expect_error(saved, "wrong format")


def test_newer_format_version(saved: Path) -> None:
    edit_header(saved, lambda h: h.update(format_version=4, dbnoil_version="9.0.0"))
    expect_error(saved, "saved by a newer dbnoil; format version 4, this dbnoil reads 3", "9.0.0")


def test_a_version_1_expert_file_loads_through_its_migration(saved: Path) -> None:
    """Version 1 had no online state (header key "online") and no digest: the migrations
    add none."""
    before = ExpertDBN.load(saved)
    edit_header(
        saved,
        lambda h: (h.update(format_version=1), h.pop("online", None), h.pop("header_sha256")),
    )
    after = ExpertDBN.load(saved)
    assert after.equals(before) and after.online is None


@pytest.mark.parametrize("version", [0, -1, "1", 1.0, True, None])
def test_unknown_format_version(saved: Path, version: Any) -> None:
    edit_header(saved, lambda h: h.update(format_version=version))
    expect_error(saved, "unknown format version")


def test_older_versions_go_through_migrations(saved: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Pretend this dbnoil reads version 4 and version 3 needs a migration."""
    calls = []

    def migrate(header: dict, arrays: dict) -> tuple[dict, dict]:
        calls.append(header["format_version"])
        header["metadata"] = {**header["metadata"], "migrated": True}
        return header, arrays

    monkeypatch.setitem(persistence._FORMAT_VERSIONS, "expert", 4)
    monkeypatch.setitem(persistence._MIGRATIONS, ("expert", 3), migrate)
    model = ExpertDBN.load(saved)
    assert calls == [3] and model.metadata["migrated"] is True
    monkeypatch.delitem(persistence._MIGRATIONS, ("expert", 3))
    expect_error(saved, "no migration")


# ----------------------------------------------------------------- the header's digest
def raw_edit_header(path: Path, fn: Any) -> None:
    """Edit ``header.json`` and leave its digest as it was."""
    header, members = read_zip(path)
    fn(header)
    write_zip(path, None, members, raw_header=json.dumps(header).encode())


@pytest.mark.parametrize(
    "edit",
    [
        lambda h: h.update(dt=h["dt"] * 2),
        lambda h: h["metadata"].update(world={"dt": 0.1}),
        lambda h: h.update(dbnoil_version="0.0.1"),
        lambda h: h["arrays"].reverse(),
    ],
    ids=["dt", "metadata", "dbnoil_version", "arrays-order"],
)
def test_an_edited_header_is_refused_as_corrupted(saved: Path, edit: Any) -> None:
    raw_edit_header(saved, edit)
    expect_error(saved, "does not match its header_sha256 digest")


def test_a_header_without_its_digest_is_refused(saved: Path) -> None:
    raw_edit_header(saved, lambda h: h.pop("header_sha256"))
    expect_error(saved, "lacks its header_sha256")
    raw_edit_header(saved, lambda h: h.update(header_sha256="00" * 31))
    expect_error(saved, "lacks its header_sha256")


def test_files_of_format_version_1_still_load(saved: Path, tmp_path: Path) -> None:
    """dbnoil 0.1's expert files (no digest) load as before; one with a digest is refused."""
    committed = ExpertDBN.load(Path(__file__).resolve().parents[2] / "models/expert_default.npz")
    assert committed.n_clusters > 1
    model = ExpertDBN.load(saved)
    raw_edit_header(
        saved, lambda h: (h.pop("header_sha256"), h.pop("online", None), h.update(format_version=1))
    )
    assert_same(ExpertDBN.load(saved), model)
    raw_edit_header(saved, lambda h: h.update(header_sha256="0" * 64))
    expect_error(saved, "format version 1 has no header_sha256")


def test_a_header_of_many_values_is_refused_quickly(saved: Path) -> None:
    """Ten million ``{}`` in the metadata (30 MB, a few KiB compressed): refused before
    parsing, in well under a second."""
    import time

    header, members = read_zip(saved)
    text = json.dumps(header)
    at = text.index('"metadata": {') + len('"metadata": {')
    raw = (text[:at] + '"x": [' + ",".join(["{}"] * 2_000_000) + "], " + text[at:]).encode()
    write_zip(saved, None, members, raw_header=raw)
    t0 = time.perf_counter()
    expect_error(saved, "header.json", "more than 1,000,000 values")
    assert time.perf_counter() - t0 < 5


def test_lengths_whose_int64_sum_wraps_are_refused(saved_training: Path) -> None:
    """Four lengths of about 2^62 "sum" to N in int64: refused (np.repeat crashed on them),
    also as uint64; in a child process, so that a crash is a failure and not the end of
    the test run."""
    import subprocess
    import sys

    with np.load(saved_training, allow_pickle=False) as npz:
        n = int(npz["training/lengths"].sum())
    wrapped = np.array([2**62, 2**62, 2**62, 2**62 + n], dtype=np.int64)
    for dtype in (np.int64, np.uint64):
        replace_array(saved_training, "training/lengths", wrapped.astype(dtype))
        code = (
            "import sys\n"
            "from dbnoil.expert.dbn import ExpertDBN\n"
            "from dbnoil.errors import ModelFormatError\n"
            "try:\n"
            "    ExpertDBN.load(sys.argv[1])\n"
            "except ModelFormatError as exc:\n"
            "    print(exc)\n"
        )
        out = subprocess.run(
            [sys.executable, "-c", code, str(saved_training)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0, (dtype, out.returncode, out.stderr[-500:])
        assert "training/lengths" in out.stdout and "summing to N" in out.stdout


def test_missing_array_member(saved: Path) -> None:
    header, members = read_zip(saved)
    del members["dynamics/A.npy"]
    write_zip(saved, header, members)
    expect_error(saved, "missing array 'dynamics/A'")


def test_missing_array_entirely(saved: Path) -> None:
    header, members = read_zip(saved)
    del members["observation/R.npy"]
    header["arrays"] = [e for e in header["arrays"] if e["name"] != "observation/R"]
    write_zip(saved, header, members)
    expect_error(saved, "missing array", "observation/R")


def test_missing_training_array(saved_training: Path) -> None:
    header, members = read_zip(saved_training)
    del members["training/labels.npy"]
    header["arrays"] = [e for e in header["arrays"] if e["name"] != "training/labels"]
    write_zip(saved_training, header, members)
    expect_error(saved_training, "missing array", "training/labels")


def test_unexpected_member_and_array(saved: Path) -> None:
    header, members = read_zip(saved)
    members["evil.py"] = b"print('hi')"
    write_zip(saved, header, members)
    expect_error(saved, "unexpected member", "evil.py")
    header, members = read_zip(saved)
    del members["evil.py"]
    extra = np.zeros(3)
    members["extra.npy"] = npy(extra)
    header["arrays"].append(
        {
            "name": "extra",
            "member": "extra.npy",
            "dtype": extra.dtype.str,
            "shape": [3],
            "sha256": hashlib.sha256(members["extra.npy"]).hexdigest(),
        }
    )
    write_zip(saved, header, members)
    expect_error(saved, "unexpected array", "extra")


@pytest.mark.parametrize("dtype", [np.float32, np.int64, np.bool_])
def test_wrong_dtype(saved: Path, dtype: type) -> None:
    replace_array(saved, "emission/means", make_model().means.astype(dtype))
    expect_error(saved, "wrong dtype", "emission/means", np.dtype(dtype).name)


def test_wrong_training_dtype(saved_training: Path) -> None:
    header, _ = read_zip(saved_training)
    shape = next(e["shape"] for e in header["arrays"] if e["name"] == "training/labels")
    replace_array(saved_training, "training/labels", np.zeros(shape, dtype=np.float64))
    expect_error(saved_training, "wrong dtype", "training/labels", "integer")


def test_string_dtype_refused(saved: Path) -> None:
    replace_array(saved, "cluster_prior", np.array(["a", "b", "c"]))
    expect_error(saved, "cluster_prior", "refused")


_RAN: list[str] = []


def _mark_ran() -> str:  # pragma: no cover - must never run
    _RAN.append("pickle code ran")
    return "boom"


class _Payload:
    def __reduce__(self) -> tuple:
        return (_mark_ran, ())


def test_pickled_object_array_refused(saved: Path) -> None:
    evil = np.array([_Payload(), _Payload(), _Payload()], dtype=object)
    replace_array(saved, "cluster_prior", evil, allow_pickle=True)
    expect_error(saved, "cluster_prior", "object", "refused")
    assert not _RAN


def test_pickled_object_array_disguised_as_float(saved: Path) -> None:
    """The table claims float64 and the digest matches: the .npy header still gives it away."""
    header, members = read_zip(saved)
    data = npy(np.array([_Payload(), _Payload(), _Payload()], dtype=object), allow_pickle=True)
    members["cluster_prior.npy"] = data
    for entry in header["arrays"]:
        if entry["name"] == "cluster_prior":
            entry["sha256"] = hashlib.sha256(data).hexdigest()
    write_zip(saved, header, members)
    expect_error(saved, "cluster_prior", "object", "refused")
    assert not _RAN


def test_raw_pickle_member_refused(saved: Path) -> None:
    header, members = read_zip(saved)
    data = pickle.dumps(_Payload())
    members["cluster_prior.npy"] = data
    for entry in header["arrays"]:
        if entry["name"] == "cluster_prior":
            entry["sha256"] = hashlib.sha256(data).hexdigest()
    write_zip(saved, header, members)
    expect_error(saved, "cluster_prior", "not a readable .npy")
    assert not _RAN


def test_npy_data_shorter_than_its_shape(saved: Path) -> None:
    header, members = read_zip(saved)
    data = members["emission/means.npy"]
    data = data.replace(b"(3, 4)", b"(9, 9)")[:-8]  # a consistent digest, a lying .npy header
    members["emission/means.npy"] = data
    for entry in header["arrays"]:
        if entry["name"] == "emission/means":
            entry.update(shape=[9, 9], sha256=hashlib.sha256(data).hexdigest())
    write_zip(saved, header, members)
    expect_error(saved, "emission/means", "announces")


def test_member_larger_than_its_table_entry(saved: Path) -> None:
    header, members = read_zip(saved)
    for entry in header["arrays"]:
        if entry["name"] == "emission/means":
            entry["shape"] = [0, 4]  # the member holds (3, 4): more bytes than the table allows
    members["emission/means.npy"] = members["emission/means.npy"] + b" " * (2**20 + 1)
    write_zip(saved, header, members)
    expect_error(saved, "emission/means", "in its .npy header, expected")


def test_shape_differs_from_table(saved: Path) -> None:
    header, members = read_zip(saved)
    for entry in header["arrays"]:
        if entry["name"] == "emission/means":
            entry["shape"] = [4, 4]
    write_zip(saved, header, members)
    expect_error(saved, "has shape (3, 4) in its .npy header", "emission/means")


def test_dtype_differs_from_table(saved: Path) -> None:
    header, members = read_zip(saved)
    for entry in header["arrays"]:
        if entry["name"] == "emission/means":
            entry["dtype"] = "<i8"
    write_zip(saved, header, members)
    expect_error(saved, "emission/means", "dtype")


def test_inconsistent_shapes_between_arrays(saved: Path) -> None:
    covs = np.stack([np.eye(4)] * 5)  # 5 clusters, the model has 3
    replace_array(saved, "emission/covariances", covs)
    expect_error(saved, "inconsistent shapes", "emission/covariances")


def test_degenerate_dimension(saved: Path) -> None:
    replace_array(saved, "emission/means", np.zeros((3, 0)))
    expect_error(saved, "inconsistent shapes", "emission/means")


def test_inconsistent_training_shapes(saved_training: Path) -> None:
    header, _ = read_zip(saved_training)
    n = next(e["shape"] for e in header["arrays"] if e["name"] == "training/labels")[0]
    replace_array(saved_training, "training/labels", np.zeros(n + 1, dtype=np.int64))
    expect_error(saved_training, "inconsistent shapes", "training/labels")


def test_training_labels_out_of_range(saved_training: Path) -> None:
    header, _ = read_zip(saved_training)
    n = next(e["shape"] for e in header["arrays"] if e["name"] == "training/labels")[0]
    replace_array(saved_training, "training/labels", np.full(n, 99, dtype=np.int64))
    expect_error(saved_training, "inconsistent shapes", "training/labels")


def _nan_first(a: np.ndarray) -> np.ndarray:
    a = a.astype(float)
    a.flat[0] = np.nan
    return a


def _add_to_first(delta: float) -> Any:
    def edit(a: np.ndarray) -> np.ndarray:
        a = a.astype(float) if isinstance(delta, float) else a.copy()
        a.flat[0] += delta
        return a

    return edit


@pytest.mark.parametrize(
    ("field", "edit", "fragments"),
    [
        ("dwell_time", _nan_first, ("invalid training record", "NaN")),
        ("dwell_time", lambda a: np.full_like(a, np.inf), ("invalid training record", "NaN")),
        ("dwell_time", lambda a: -np.abs(a) - 1, ("non-negative",)),
        ("dwell_time", np.zeros_like, ("mean run length", "member")),
        ("dwell_time", lambda a: a + 0.5, ("mean run length",)),
        ("generalized_states", _nan_first, ("invalid training record", "row 0")),
        ("generalized_errors", lambda a: np.where(a > 0, np.inf, a), ("NaN or infinite",)),
        ("generalized_errors", lambda a: a[:, :1].copy(), ("inconsistent shapes", ", 6)")),
        ("generalized_errors", lambda a: np.hstack([a, a]), ("inconsistent shapes",)),
        ("counts", np.zeros_like, ("members per cluster",)),
        ("counts", lambda a: a.astype(float) + 0.5, ("non-negative integers",)),
        ("counts", lambda a: -a, ("non-negative integers",)),
        ("counts", _nan_first, ("NaN",)),
        ("transition_counts", lambda a: -a - 1, ("non-negative integers",)),
        ("transition_counts", lambda a: a.astype(float) * 0.5 + 0.25, ("non-negative integers",)),
        ("transition_counts", _add_to_first(1), ("within the trajectories",)),
        ("transition_counts", np.zeros_like, ("within the trajectories",)),
        ("transition_counts", _nan_first, ("NaN",)),
        ("edges", lambda a: a + 50, ("inconsistent shapes", "[0, 3)")),
        ("edges", lambda a: a - 50, ("inconsistent shapes", "[0, 3)")),
    ],
)
def test_training_record_values_are_validated(
    saved_training: Path, field: str, edit: Any, fragments: tuple[str, ...]
) -> None:
    with np.load(saved_training, allow_pickle=False) as npz:
        arr = npz[f"training/{field}"]
    replace_array(saved_training, f"training/{field}", np.ascontiguousarray(edit(arr)))
    expect_error(saved_training, f"training/{field}", *fragments)


@pytest.mark.parametrize(
    "lengths",
    [
        lambda a: np.r_[a[:-1], 0, a[-1]],  # an empty trajectory
        lambda a: np.r_[a[:-1], a[-1] + 1],  # does not sum to N
        lambda a: np.r_[a[0] + a[1], -a[1], a[2:]],  # a negative length
        lambda a: np.zeros(0, dtype=np.int64),  # no trajectory at all
    ],
)
def test_training_lengths_are_validated(saved_training: Path, lengths: Any) -> None:
    with np.load(saved_training, allow_pickle=False) as npz:
        arr = npz["training/lengths"]
    replace_array(saved_training, "training/lengths", np.asarray(lengths(arr), dtype=np.int64))
    expect_error(saved_training, "training/lengths", "length >= 1")


def test_training_lengths_must_split_the_counts(tmp_path: Path) -> None:
    """The same labels split into other trajectories imply other transition counts."""
    base = make_model(M=3, seed=1)
    labels = np.array([0, 1, 2, 0, 1, 2], dtype=np.int64)
    per = [labels[:3], labels[3:]]
    record = TrainingRecord(
        generalized_states=np.zeros((6, 4)),
        generalized_errors=np.zeros((6, 6)),
        labels=labels,
        lengths=np.array([3, 3], dtype=np.int64),
        counts=np.bincount(labels, minlength=3),
        transition_counts=transition_counts(per, 3),
        dwell_time=dwell_times(per, 3),
        edges=np.array([[0, 1]], dtype=np.int64),
    )
    path = tmp_path / "m.npz"
    _save_expert(with_training(base, record), path)
    assert_same(with_training(base, record), ExpertDBN.load(path))
    replace_array(path, "training/lengths", np.array([2, 4], dtype=np.int64))  # 2 -> 0 inside
    expect_error(path, "invalid training record", "training/transition_counts", "entry (1, 2)")


def test_training_record_with_float_counts_round_trips(tmp_path: Path) -> None:
    """Integer-valued float counts (allowed by the format) are accepted."""
    base = make_model(seed=4)
    record = make_record(base, seed=4)
    floats = TrainingRecord(
        **{
            **record.arrays(),
            "counts": record.counts.astype(float),
            "transition_counts": record.transition_counts.astype(float),
        }
    )
    path = tmp_path / "m.npz"
    _save_expert(with_training(base, floats), path)
    assert_same(with_training(base, floats), ExpertDBN.load(path))


def test_default_expert_training_record_is_valid() -> None:
    model = ExpertDBN.load(Path(__file__).resolve().parents[2] / "models" / "expert_default.npz")
    assert model.training is not None


def test_save_refuses_an_invalid_training_record(tmp_path: Path) -> None:
    base = make_model()
    record = make_record(base)
    for field, value in (
        ("dwell_time", np.full(3, np.nan)),
        ("counts", np.zeros(3, dtype=np.int64)),
        ("generalized_errors", record.generalized_errors[:, :1]),
    ):
        bad = TrainingRecord(**{**record.arrays(), field: value})
        with pytest.raises(ModelError, match=f"training/{field}"):
            _save_expert(with_training(base, bad), tmp_path / "m.npz")
    assert not list(tmp_path.iterdir())


def test_header_n_clusters_disagrees(saved: Path) -> None:
    edit_header(saved, lambda h: h.update(n_clusters=7))
    expect_error(saved, "inconsistent shapes", "n_clusters")


def test_model_fails_check_model(saved: Path) -> None:
    T = np.full((3, 3), 0.5)  # rows sum to 1.5
    replace_array(saved, "transition/matrix", T)
    exc = expect_error(saved, "invalid", "do not sum to 1")
    assert isinstance(exc.__cause__, ModelError)


def test_non_positive_definite_covariance(saved: Path) -> None:
    replace_array(saved, "emission/covariances", -np.stack([np.eye(4)] * 3))
    expect_error(saved, "invalid", "positive definite")


@pytest.mark.parametrize("dt", [0, -1.0, "0.5", True, None])
def test_bad_dt(saved: Path, dt: Any) -> None:
    edit_header(saved, lambda h: h.update(dt=dt))
    expect_error(saved, "dt")


@pytest.mark.parametrize("key", ["dt", "metadata", "cpds", "training"])
def test_header_key_missing(saved: Path, key: str) -> None:
    edit_header(saved, lambda h: h.pop(key))
    expect_error(saved, "lacks", key)


def test_layout_tampered(saved: Path) -> None:
    edit_header(saved, lambda h: h["cpds"].reverse())
    expect_error(saved, "layout")


def test_metadata_not_an_object(saved: Path) -> None:
    edit_header(saved, lambda h: h.update(metadata=[1, 2]))
    expect_error(saved, "metadata")


def test_bad_array_table(saved: Path) -> None:
    edit_header(saved, lambda h: h.update(arrays={"a": 1}))
    expect_error(saved, "'arrays' must be a list")
    edit_header(saved, lambda h: h.update(arrays=[{"name": "../x"}]))
    expect_error(saved, "arrays[0]")


# ----------------------------------------------------------------------------- saving
def test_save_refuses_non_json_metadata(tmp_path: Path) -> None:
    path = tmp_path / "m.npz"
    for bad in (
        {"t": (1, 2)},
        {1: "int key"},
        {"x": np.float32(1.0)},
        {"x": float("nan")},
        {"f": object()},
    ):
        model = make_model()
        model.metadata = bad
        with pytest.raises(ModelError, match="metadata"):
            _save_expert(model, path)
    assert not path.exists()


def test_save_refuses_inconsistent_training(tmp_path: Path) -> None:
    base = make_model()
    record = make_record(base)
    bad = TrainingRecord(**{**record.arrays(), "labels": record.labels[:-1]})
    with pytest.raises(ModelError, match="training/labels"):
        _save_expert(with_training(base, bad), tmp_path / "m.npz")
    obj = TrainingRecord(**{**record.arrays(), "dwell_time": np.array([None] * 3, dtype=object)})
    with pytest.raises(ModelError, match="dwell_time"):
        _save_expert(with_training(base, obj), tmp_path / "m.npz")
    assert not list(tmp_path.iterdir())


def test_save_refuses_non_model(tmp_path: Path) -> None:
    with pytest.raises(ModelError):
        _save_expert("not a model", tmp_path / "m.npz")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- atomicity
def _fail_on_third_writestr(monkeypatch: pytest.MonkeyPatch) -> None:
    real = zipfile.ZipFile.writestr
    calls = {"n": 0}

    def flaky(self: zipfile.ZipFile, *args: Any, **kwargs: Any) -> None:
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("simulated crash mid-write")
        real(self, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "writestr", flaky)


def test_crash_mid_write_keeps_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "m.npz"
    old = make_model(seed=1)
    _save_expert(old, path)
    before = path.read_bytes()
    _fail_on_third_writestr(monkeypatch)
    with pytest.raises(OSError, match="simulated crash"):
        _save_expert(make_model(seed=2), path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["m.npz"]  # no temporary file left behind
    assert_same(old, ExpertDBN.load(path))


def test_crash_mid_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "sub" / "m.npz"
    _fail_on_third_writestr(monkeypatch)
    with pytest.raises(OSError, match="simulated crash"):
        _save_expert(make_model(), path)
    assert not path.exists()
    assert os.listdir(tmp_path / "sub") == []


@pytest.mark.parametrize("world", [{"dt": -1.0}, {"colour": 1}, [1, 2], "x"])
def test_a_bad_world_in_the_metadata_is_refused_on_load_naming_the_file(saved, world) -> None:
    """A digest-consistent metadata['world'] that is no world failed later, at train,
    without naming the file."""
    edit_header(saved, lambda h: h["metadata"].update(world=world))
    expect_error(saved, "metadata['world'] is not a world")
