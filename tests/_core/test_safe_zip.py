"""Bounded reading (dbnoil._core.safe_reading): regular files only, zip checks, .npy headers first, bombs."""

from __future__ import annotations

import hashlib
import io
import os
import struct
import threading
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from dbnoil._core.safe_reading import (
    MAX_MEMBER_BYTES,
    SafeZip,
    check_regular_file,
    load_npz,
    parse_json,
    read_json_file,
    read_regular_file,
)
from dbnoil.errors import DataFormatError, DbnoilError, ModelFormatError

PEAK_LIMIT = 400 * 2**20


# ----------------------------------------------------------------- helpers
def raw_zip(members: list[dict]) -> bytes:
    """A zip archive written by hand, so that sizes, names and flags can lie.

    Each member: ``name`` (str), ``data`` (the stored or deflated bytes), ``method``
    (0 or 8), ``crc``, ``size`` (declared uncompressed size), ``flags``.
    """
    local = b""
    central = b""
    for m in members:
        name = m["name"].encode("utf-8")
        data = m["data"]
        method = m.get("method", 0)
        size = m.get("size", len(data))
        crc = m.get("crc", zlib.crc32(data) if method == 0 else 0)
        flags = m.get("flags", 0)
        offset = len(local)
        local += (
            struct.pack(
                "<4sHHHHHIIIHH",
                b"PK\x03\x04", 20, flags, method, 0, 0x21, crc, len(data), size, len(name), 0,
            )
            + name
            + data
        )  # fmt: skip
        central += (
            struct.pack(
                "<4sHHHHHHIIIHHHHHII",
                b"PK\x01\x02", 20, 20, flags, method, 0, 0x21, crc, len(data), size,
                len(name), 0, 0, 0, 0, 0o644 << 16, offset,
            )
            + name
        )  # fmt: skip
    eocd = struct.pack(
        "<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(members), len(members), len(central), len(local), 0
    )
    return local + central + eocd


def deflate_zeros(n_chunks: int, chunk: int = 2**24) -> bytes:
    """A raw deflate stream of ``n_chunks * chunk`` zero bytes, built in a fraction of a second.

    Every chunk is compressed after a full flush, so each chunk's output is the
    same bytes; they are repeated instead of compressed again.
    """
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = c.compress(bytes(chunk)) + c.flush(zlib.Z_FULL_FLUSH)
    return block * n_chunks + c.flush()


def npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=False)
    return buf.getvalue()


def npy_header(shape: tuple, descr: str = "<f8", fortran: bool = False) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": fortran, "shape": shape}
    )
    return buf.getvalue()


def write(tmp_path: Path, data: bytes, name: str = "f.npz") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def peak_of(fn) -> tuple[int, BaseException | None]:
    """Peak traced memory (bytes) while ``fn`` runs, and what it raised."""
    tracemalloc.start()
    raised = None
    try:
        fn()
    except BaseException as exc:
        raised = exc
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak, raised


# ----------------------------------------------------------------- regular files
def test_regular_file_passes_and_returns_its_stat(tmp_path):
    path = write(tmp_path, b"abc", "a.bin")
    assert check_regular_file(path, 3, ModelFormatError).st_size == 3
    assert read_regular_file(path, 3, ModelFormatError) == b"abc"


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda p: p.mkdir(), "directory"),
        (lambda p: os.mkfifo(p), "FIFO"),
        (lambda p: p.symlink_to("/dev/zero"), "character device"),
        (lambda p: p.symlink_to(p.parent), "directory"),
        (lambda p: None, "no such file"),
        (lambda p: p.write_bytes(b"x" * 11), "too large"),
    ],
    ids=["directory", "fifo", "symlink-to-dev-zero", "symlink-to-dir", "missing", "oversize"],
)
@pytest.mark.parametrize("error_cls", [ModelFormatError, DataFormatError])
def test_non_regular_files_are_refused_naming_the_path(tmp_path, make, words, error_cls):
    path = tmp_path / "thing"
    make(path)
    for reader in (check_regular_file, read_regular_file):
        result: list[BaseException] = []

        def run(reader=reader, result=result):
            try:
                reader(path, 10, error_cls)
            except BaseException as exc:
                result.append(exc)

        worker = threading.Thread(target=run, daemon=True)
        worker.start()
        worker.join(5)  # a FIFO opened for reading would block here forever
        assert not worker.is_alive(), f"{reader.__name__} blocked on {words}"
        (err,) = result
        assert type(err) is error_cls
        assert str(path) in str(err) and words in str(err)


def test_dev_zero_is_refused_before_reading():
    peak, exc = peak_of(lambda: read_regular_file("/dev/zero", 2**30, ModelFormatError))
    assert isinstance(exc, ModelFormatError) and "character device" in str(exc)
    assert peak < 2**20


# ----------------------------------------------------------------- zip checks
def good_npz(tmp_path: Path) -> Path:
    path = tmp_path / "good.npz"
    np.savez_compressed(path, a=np.arange(6.0).reshape(2, 3), b=np.array([1, 2], dtype="<i4"))
    return path


def test_valid_npz_reads_as_numpy_reads_it(tmp_path):
    path = good_npz(tmp_path)
    got = load_npz(path, DataFormatError, expected={"a": (2, None), "b": None})
    with np.load(path, allow_pickle=False) as ref:
        assert set(got) == set(ref.files)
        for name in ref.files:
            assert got[name].dtype == ref[name].dtype
            np.testing.assert_array_equal(got[name], ref[name])
            assert got[name].flags.writeable


def test_expected_names_missing_and_extra(tmp_path):
    path = good_npz(tmp_path)
    with pytest.raises(DataFormatError, match=r"member 'c.npy': missing"):
        load_npz(path, DataFormatError, expected={"a": None, "b": None, "c": None})
    with pytest.raises(DataFormatError, match=r"unexpected member\(s\) \['b.npy'\]"):
        load_npz(path, DataFormatError, expected={"a": None})


@pytest.mark.parametrize(
    ("name", "why"),
    [
        ("../evil.npy", "'..'"),
        ("/abs.npy", "absolute"),
        ("a\\b.npy", "backslash"),
        ("C:x.npy", "drive letter"),
        ("dir/", "directory entry"),
        ("a//b.npy", "empty path component"),
        ("./a.npy", "'.'"),
    ],
)
def test_refused_member_names(tmp_path, name, why):
    path = write(tmp_path, raw_zip([{"name": name, "data": b"x"}]))
    with pytest.raises(ModelFormatError, match="refused member name") as info:
        SafeZip(path, ModelFormatError)
    assert why in str(info.value) and str(path) in str(info.value)


def test_duplicate_members_are_refused(tmp_path):
    data = npy_bytes(np.zeros(2))
    path = write(
        tmp_path, raw_zip([{"name": "a.npy", "data": data}, {"name": "a.npy", "data": data}])
    )
    with pytest.raises(DataFormatError, match=r"lists member 'a\.npy' twice"):
        load_npz(path, DataFormatError)


def test_encrypted_and_unknown_compression_are_refused(tmp_path):
    path = write(tmp_path, raw_zip([{"name": "a.npy", "data": b"x", "flags": 1}]))
    with pytest.raises(ModelFormatError, match="encrypted"):
        SafeZip(path, ModelFormatError)
    path = write(tmp_path, raw_zip([{"name": "a.npy", "data": b"x", "method": 12, "crc": 0}]))
    with pytest.raises(ModelFormatError, match="compression method 12"):
        SafeZip(path, ModelFormatError)


def test_not_a_zip_empty_and_truncated(tmp_path):
    with pytest.raises(ModelFormatError, match="not a zip archive"):
        SafeZip(write(tmp_path, b"hello world" * 10), ModelFormatError)
    with pytest.raises(ModelFormatError, match="empty"):
        SafeZip(write(tmp_path, b""), ModelFormatError)
    data = good_npz(tmp_path).read_bytes()
    with pytest.raises(ModelFormatError, match="truncated or corrupted"):
        SafeZip(write(tmp_path, data[: len(data) // 2], "t.npz"), ModelFormatError)


def test_crc_mismatch_is_a_project_error(tmp_path):
    data = npy_bytes(np.arange(4.0))
    path = write(tmp_path, raw_zip([{"name": "a.npy", "data": data, "crc": 1234}]))
    with pytest.raises(ModelFormatError, match=r"member 'a\.npy': corrupted"):
        load_npz(path, ModelFormatError)


def test_too_many_members_and_total_limit(tmp_path):
    members = [{"name": f"m{i}.npy", "data": npy_bytes(np.zeros(1))} for i in range(5)]
    path = write(tmp_path, raw_zip(members))
    with pytest.raises(ModelFormatError, match="too many members"):
        SafeZip(path, ModelFormatError, max_members=4)
    with pytest.raises(ModelFormatError, match="the limit is"):
        SafeZip(path, ModelFormatError, max_total_bytes=100)


# ----------------------------------------------------------------- bombs
def test_zip_bomb_declaring_gigabytes_fails_fast_and_small(tmp_path):
    """1 MiB on disk, a member that declares 3 GiB: refused from the directory alone."""
    stream = deflate_zeros(64)  # 1 GiB of zeros in about 1 MiB
    assert len(stream) < 1.1 * 2**20
    path = write(
        tmp_path,
        raw_zip([{"name": "positions.npy", "data": stream, "method": 8, "size": 3 * 2**30}]),
    )
    peak, exc = peak_of(lambda: load_npz(path, DataFormatError))
    assert isinstance(exc, DataFormatError), exc
    assert "positions.npy" in str(exc) and "limit per member" in str(exc)
    assert peak < PEAK_LIMIT


def test_zip_bomb_declaring_its_true_size_is_refused_by_the_ratio(tmp_path):
    """1 MiB on disk honestly inflating to 1 GiB: a ratio no dbnoil file has."""
    stream = deflate_zeros(64)
    size = 64 * 2**24
    crc = 0
    zeros = bytes(2**24)
    for _ in range(64):
        crc = zlib.crc32(zeros, crc)
    path = write(
        tmp_path,
        raw_zip([{"name": "header.json", "data": stream, "method": 8, "size": size, "crc": crc}]),
    )
    assert size <= MAX_MEMBER_BYTES
    peak, exc = peak_of(lambda: SafeZip(path, ModelFormatError).read_bytes("header.json"))
    assert isinstance(exc, ModelFormatError), exc
    assert "decompression bomb" in str(exc)
    assert peak < PEAK_LIMIT


def test_zip_bomb_lying_small_never_inflates_beyond_its_declared_size(tmp_path):
    """A member declaring 1 KiB whose stream inflates to 1 GiB: at most 1 KiB is produced."""
    stream = deflate_zeros(64)
    header = npy_header((128,))
    declared = len(header) + 1024
    path = write(
        tmp_path,
        raw_zip(
            [
                {"name": "blob", "data": stream, "method": 8, "size": 1024,
                 "crc": zlib.crc32(bytes(1024))},
                {"name": "bad.npy", "data": stream, "method": 8, "size": declared,
                 "crc": 0},
            ]
        ),
    )  # fmt: skip
    with SafeZip(path, ModelFormatError) as zf:
        peak, exc = peak_of(lambda: zf.read_bytes("blob"))
        assert exc is None and peak < 2**20
        assert zf.read_bytes("blob") == bytes(1024)
        peak, exc = peak_of(lambda: zf.read_npy("bad.npy"))
        assert isinstance(exc, ModelFormatError) and "bad.npy" in str(exc)
        assert peak < 2**20


def test_npy_header_announcing_a_trillion_rows_is_refused_before_allocating(tmp_path):
    data = npy_header((10**12, 2)) + bytes(160)
    path = write(tmp_path, raw_zip([{"name": "positions.npy", "data": data}]))
    peak, exc = peak_of(lambda: load_npz(path, DataFormatError))
    assert isinstance(exc, DataFormatError), exc
    assert "positions.npy" in str(exc) and "1000000000000" in str(exc)
    assert peak < PEAK_LIMIT
    # the same header with an honest-looking declared size: the element cap refuses it
    with SafeZip(path, DataFormatError) as zf:
        with pytest.raises(DataFormatError, match="the limit is 5"):
            zf.read_npy("positions.npy", max_elements=5)
        with pytest.raises(DataFormatError, match=r"expected \(\*, 3\)"):
            zf.read_npy("positions.npy", shape=(None, 3))


# ----------------------------------------------------------------- .npy members
def member_zip(tmp_path: Path, data: bytes, name: str = "x.npy") -> Path:
    return write(tmp_path, raw_zip([{"name": name, "data": data}]), "m.npz")


@pytest.mark.parametrize(
    "arr",
    [
        np.arange(12, dtype="<f8").reshape(3, 4),
        np.arange(12, dtype=">i4").reshape(3, 4),
        np.asfortranarray(np.arange(12.0).reshape(3, 4)),
        np.array([True, False]),
        np.zeros((0, 3), dtype=np.uint16),
        np.float32(3.5).reshape(()),
    ],
    ids=["f8", "big-endian-i4", "fortran", "bool", "empty", "scalar"],
)
def test_npy_round_trip_matches_numpy_and_digest(tmp_path, arr):
    data = npy_bytes(arr)
    with SafeZip(member_zip(tmp_path, data), ModelFormatError) as zf:
        got, digest = zf.read_npy("x.npy", digest=True)
    ref = np.load(io.BytesIO(data), allow_pickle=False)
    assert got.dtype == ref.dtype and got.shape == ref.shape
    np.testing.assert_array_equal(got, ref)
    assert digest == hashlib.sha256(data).hexdigest()


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (npy_header((2,), descr="|O") + bytes(16), "object arrays are refused"),
        (npy_header((2,), descr="<c16") + bytes(32), "only boolean, integer and floating"),
        (npy_header((2,), descr="<U3") + bytes(24), "only boolean, integer and floating"),
        (npy_header((2,)) + bytes(8), "announces 16 bytes of data"),
        (npy_header((2,)) + bytes(24), "announces 16 bytes of data"),
        (b"\x93NUMPY\x02\x00" + struct.pack("<I", 70000) + b" " * 70000, "the limit is 65536"),
        (b"\x93NUMPY\x09\x00", "unsupported .npy version"),
        (b"NOTNUMPY" * 4, "not a readable .npy array"),
        (b"\x93NUM", "truncated"),
        (b"\x93NUMPY\x01\x00\x10\x00{'descr': 1}    \n", "not a readable .npy array"),
    ],
    ids=["object", "complex", "unicode", "short", "long", "huge-header", "version",
         "magic", "cut-magic", "bad-header"],
)  # fmt: skip
def test_bad_npy_members_are_the_callers_error(tmp_path, data, words):
    with SafeZip(member_zip(tmp_path, data), DataFormatError) as zf:
        with pytest.raises(DataFormatError) as info:
            zf.read_npy("x.npy")
    assert words in str(info.value) and "x.npy" in str(info.value)
    assert isinstance(info.value, DbnoilError)


def test_npy_dtype_and_ndim_expectations(tmp_path):
    data = npy_bytes(np.zeros((2, 3), dtype="<i8"))
    with SafeZip(member_zip(tmp_path, data), ModelFormatError) as zf:
        with pytest.raises(ModelFormatError, match="expected <f8"):
            zf.read_npy("x.npy", dtype="<f8")
        with pytest.raises(ModelFormatError, match="expected 1"):
            zf.read_npy("x.npy", ndim=1)
        with pytest.raises(ModelFormatError, match=r"member 'y\.npy': missing"):
            zf.read_npy("y.npy")
        assert zf.read_npy("x.npy", shape=(2, 3), dtype="<i8").sum() == 0


def test_stored_member_with_lying_sizes(tmp_path):
    data = npy_bytes(np.zeros(4))
    path = write(tmp_path, raw_zip([{"name": "x.npy", "data": data, "size": len(data) + 8}]))
    with pytest.raises(ModelFormatError, match="stored member's sizes disagree"):
        SafeZip(path, ModelFormatError)


def test_read_bytes_limit(tmp_path):
    path = write(tmp_path, raw_zip([{"name": "header.json", "data": b"{}" * 100}]))
    with SafeZip(path, ModelFormatError) as zf:
        assert zf.read_bytes("header.json") == b"{}" * 100
        with pytest.raises(ModelFormatError, match="implausibly large"):
            zf.read_bytes("header.json", max_bytes=10)


def test_safe_zip_agrees_with_zipfile_on_a_real_archive(tmp_path):
    path = tmp_path / "z.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("header.json", b'{"a": 1}')
        zf.writestr("sub/arr.npy", npy_bytes(np.arange(5)))
    with SafeZip(path, ModelFormatError, names={"header.json", "sub/arr.npy"}) as sz:
        assert sz.names == ["header.json", "sub/arr.npy"]
        assert sz.read_bytes("header.json") == b'{"a": 1}'
        np.testing.assert_array_equal(sz.read_npy("sub/arr.npy", shape=(5,)), np.arange(5))


# ----------------------------------------------------------------- JSON
@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('{"a": 1, "a": 2}', "duplicate key 'a'"),
        ('{"a": NaN}', "non-finite"),
        ('{"a": 1e400}', "out of range"),
        ('{"a": ' + "9" * 5000 + "}", "5000 digits"),
        ("[" * 100_000 + "]" * 100_000, "not valid JSON"),
        (b"\xff\xfe", "not valid JSON"),
        ("{", "not valid JSON"),
    ],
    ids=["duplicate", "nan", "overflow", "digits", "deep", "utf8", "cut"],
)
def test_strict_json(text, words):
    with pytest.raises(ModelFormatError, match="not valid JSON") as info:
        parse_json(text, ModelFormatError, path="h.json")
    assert words in str(info.value) and "h.json" in str(info.value)


def test_read_json_file_types_and_fifo(tmp_path):
    path = write(tmp_path, b'{"spec": [1, 2.5, "x", null]}', "a.json")
    assert read_json_file(path, DataFormatError, expect=dict) == {"spec": [1, 2.5, "x", None]}
    with pytest.raises(DataFormatError, match="must hold a JSON a list"):
        read_json_file(path, DataFormatError, expect=list)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(DataFormatError, match="FIFO"):
        read_json_file(fifo, DataFormatError)


def test_a_directory_of_millions_of_entries_is_refused_before_it_is_parsed(tmp_path):
    """The end record declares the count: refused without building one object per entry."""
    entry = raw_zip([{"name": "a.npy", "data": b"x"}])
    eocd = entry[-22:]
    lying = eocd[:8] + struct.pack("<HH", 60000, 60000) + eocd[12:]
    path = write(tmp_path, entry[:-22] + lying)
    peak, exc = peak_of(lambda: SafeZip(path, ModelFormatError))
    assert isinstance(exc, ModelFormatError) and "60000 declared" in str(exc)
    assert peak < 2**20
    # zip64: the count is in the zip64 record the locator points to
    cd_start = len(entry) - 22 - (len(entry) - 22 - entry.index(b"PK\x01\x02"))
    body = entry[:-22]
    z64_offset = len(body)
    z64 = struct.pack("<4sQHHIIQQQQ", b"PK\x06\x06", 44, 45, 45, 0, 0, 10**7, 10**7,
                      len(body) - cd_start, cd_start)  # fmt: skip
    locator = struct.pack("<4sIQI", b"PK\x06\x07", 0, z64_offset, 1)
    end = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF,
                      0xFFFFFFFF, 0)  # fmt: skip
    path = write(tmp_path, body + z64 + locator + end, "z64.npz")
    with pytest.raises(ModelFormatError, match="10000000 declared"):
        SafeZip(path, ModelFormatError)
    # an honest archive still opens
    assert SafeZip(write(tmp_path, entry, "ok.npz"), ModelFormatError).names == ["a.npy"]


def test_an_npy_header_that_breaks_numpys_tokenizer_is_the_callers_error(tmp_path):
    """One bit flip turns ``{'descr'`` into ``s'descr'``: numpy's header parser raises
    tokenize.TokenError, which must reach the caller as its own error."""
    buf = io.BytesIO()
    np.save(buf, np.arange(3.0))
    npy = buf.getvalue().replace(b"{'descr'", b"s'descr'")
    path = tmp_path / "t.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("a.npy", npy)
    for error_cls in (DataFormatError, ModelFormatError):
        with pytest.raises(error_cls, match=r"not a readable \.npy array"):
            load_npz(path, error_cls)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[" + ",".join(["{}"] * 1_000_001) + "]", "more than 1,000,000 values"),
        ('{"a": ' + "1" * 301 + "}", "integer of 301 digits"),
    ],
)
def test_json_values_and_integers_are_capped(text, words):
    """A million ``{}`` or an integer beyond every float (a 350-digit success rate
    overflowed math.isfinite) are refused by the reader itself."""
    with pytest.raises(DbnoilError, match=words):
        parse_json(text)
    assert parse_json("[" + ",".join(["{}"] * 400_000) + "]")[:1] == [{}]  # 800,001 tokens
    assert parse_json('{"a": ' + "1" * 300 + "}")["a"] == int("1" * 300)
