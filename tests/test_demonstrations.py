"""Tests of dbnoil.demonstrations: the container, its validation and its files."""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbnoil.demonstrations import Demonstrations, Trajectory
from dbnoil.errors import ConfigError, DataFormatError


def _demos(true: bool = False) -> Demonstrations:
    rng = np.random.default_rng(0)
    z = [rng.normal(size=(n, 2)) for n in (4, 3, 5)]
    true_z = [p + 0.1 for p in z] if true else None
    return Demonstrations.from_arrays(z, dt=0.5, ids=[7, 42, 3], true_positions=true_z)


# --------------------------------------------------------------------------- the container


def test_container_basics() -> None:
    d = _demos()
    assert len(d) == 3
    assert d.ids == (7, 42, 3)
    assert d.dim == 2
    assert d.lengths.tolist() == [4, 3, 5]
    assert d.n_samples == 12
    assert d.dt == 0.5
    np.testing.assert_array_equal(d.starts, [z[0] for z in d.positions])
    t = d[1]
    assert isinstance(t, Trajectory)
    assert t.id == 42 and len(t) == 3 and t.true_z is None
    np.testing.assert_array_equal(t.t, [0.0, 0.5, 1.0])
    assert d[-1].id == 3
    assert [tr.id for tr in d] == [7, 42, 3]
    with pytest.raises(IndexError):
        d[3]
    with pytest.raises(TypeError):
        d["a"]  # type: ignore[index]
    assert "n=3" in repr(d)


def test_arrays_are_read_only_copies() -> None:
    z = np.zeros((3, 2))
    d = Demonstrations.from_arrays([z], dt=1.0)
    z[0, 0] = 5.0
    assert d.positions[0][0, 0] == 0.0
    with pytest.raises(ValueError):
        d.positions[0][0, 0] = 1.0
    with pytest.raises(ValueError):
        d.times[0][0] = 1.0
    with pytest.raises(AttributeError):
        d.ids = (1,)  # type: ignore[misc]


def test_subset_shuffled_and_equality() -> None:
    d = _demos(true=True)
    s = d.subset([2, 0])
    assert s.ids == (3, 7)
    np.testing.assert_array_equal(s.positions[0], d.positions[2])
    np.testing.assert_array_equal(s.true_positions[1], d.true_positions[0])
    a = d.shuffled(1)
    b = d.shuffled(np.random.default_rng(1))
    assert a == b
    assert sorted(a.ids) == sorted(d.ids)
    assert d.subset(range(3)) == d
    assert d != s and d != _demos(true=False)
    with pytest.raises(DataFormatError, match="distinct"):
        d.subset([0, 0])
    with pytest.raises(DataFormatError, match="at least one"):
        d.subset([])


def test_from_arrays_with_times_and_argument_errors() -> None:
    z = [np.zeros((3, 2))]
    d = Demonstrations.from_arrays(z, times=[[1.0, 2.0, 4.0]])
    assert d.times[0].tolist() == [1.0, 2.0, 4.0] and d.ids == (0,)
    with pytest.raises(ConfigError):
        Demonstrations.from_arrays(z)
    with pytest.raises(ConfigError):
        Demonstrations.from_arrays(z, dt=1.0, times=[[0.0, 1.0, 2.0]])
    with pytest.raises(ConfigError):
        Demonstrations.from_arrays(z, dt=-1.0)
    with pytest.raises(DataFormatError, match="one \\(T_i, 2\\) array per trajectory"):
        Demonstrations.from_arrays(np.zeros((3, 2)), dt=1.0)


def test_dt_rejects_non_uniform_sampling() -> None:
    z = [np.zeros((4, 2)), np.zeros((4, 2))]
    d = Demonstrations.from_arrays(z, times=[[0, 1, 2, 3], [0, 1, 2.5, 3.5]], ids=[5, 9])
    with pytest.raises(DataFormatError, match="non-uniform sampling") as info:
        _ = d.dt
    assert info.value.trajectory == 9 and info.value.row == 2
    assert "trajectory 9" in str(info.value) and "row 2" in str(info.value)
    # Within 1% is fine.
    d = Demonstrations.from_arrays(z, times=[[0, 1, 2, 3], [0, 1, 2.005, 3.005]])
    assert d.dt == 1.0


@pytest.mark.parametrize(
    ("kwargs", "match", "trajectory", "row"),
    [
        ({"positions": [np.zeros((2, 2))], "times": [[0, 1]]}, "at least 3 points", 0, 0),
        ({"positions": [np.zeros((3, 3))]}, "2-D coordinates", 0, None),
        ({"positions": [np.zeros(3)]}, "2-D coordinates", 0, None),
        ({"positions": [[[0, 0], [1, np.nan], [2, 2]]]}, "not finite", 0, 1),
        ({"positions": [[[0, 0], [1, 1], [np.inf, 2]]]}, "not finite", 0, 2),
        ({"times": [[0.0, 1.0, 1.0]]}, "strictly increasing", 0, 2),
        ({"times": [[0.0, np.nan, 1.0]]}, "not finite", 0, 1),
        ({"times": [[0.0, 1.0]]}, "must have shape", 0, None),
        ({"positions": [[["a", "b"]] * 3]}, "floats", 0, None),
        ({"ids": (1.5,)}, "integers", None, None),
        (
            {"ids": (1, 1), "positions": [np.zeros((3, 2))] * 2, "times": [[0, 1, 2]] * 2},
            "distinct",
            1,
            None,
        ),
        ({"ids": (0, 1)}, "one entry per trajectory", None, None),
        ({"positions": ()}, "at least one trajectory", None, None),
        ({"positions": np.zeros((1, 3, 2))}, "sequence", None, None),
        ({"true_positions": [np.zeros((4, 2))]}, "shape", 0, None),
        ({"true_positions": [[[0, 0], [0, 0], [np.nan, 0]]]}, "not finite", 0, 2),
        ({"true_positions": [np.zeros((3, 2))] * 2}, "one entry per trajectory", None, None),
    ],
)
def test_constructor_validation(kwargs, match, trajectory, row) -> None:
    args = {"positions": [np.zeros((3, 2))], "times": [[0.0, 1.0, 2.0]], "ids": (0,)}
    args.update(kwargs)
    with pytest.raises(DataFormatError, match=match) as info:
        Demonstrations(**args)
    assert info.value.trajectory == trajectory
    assert info.value.row == row


# --------------------------------------------------------------------------- round trips


@st.composite
def demonstration_sets(draw):
    n = draw(st.integers(1, 4))
    ids = draw(st.lists(st.integers(-(2**63), 2**63 - 1), min_size=n, max_size=n, unique=True))
    coords = st.floats(allow_nan=False, allow_infinity=False)
    positions, times, trues = [], [], []
    with_true = draw(st.booleans())
    for _ in range(n):
        length = draw(st.integers(3, 7))
        t = draw(
            st.lists(
                st.floats(-1e9, 1e9, allow_nan=False), min_size=length, max_size=length, unique=True
            )
        )
        times.append(sorted(t))
        positions.append(
            draw(st.lists(st.tuples(coords, coords), min_size=length, max_size=length))
        )
        trues.append(draw(st.lists(st.tuples(coords, coords), min_size=length, max_size=length)))
    return Demonstrations(
        positions=tuple(positions),
        times=tuple(times),
        ids=tuple(ids),
        true_positions=tuple(trues) if with_true else None,
    )


def _bits_equal(a: Demonstrations, b: Demonstrations) -> bool:
    if a.ids != b.ids or (a.true_positions is None) != (b.true_positions is None):
        return False
    groups = [(a.positions, b.positions), (a.times, b.times)]
    if a.true_positions is not None:
        groups.append((a.true_positions, b.true_positions))
    return all(
        x.dtype == y.dtype == np.float64 and x.shape == y.shape and x.tobytes() == y.tobytes()
        for xs, ys in groups
        for x, y in zip(xs, ys, strict=True)
    )


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(demos=demonstration_sets())
def test_round_trip_is_exact(suffix: str, demos: Demonstrations) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"demos{suffix}"
        assert demos.save(path) == path
        back = Demonstrations.load(path)
    assert _bits_equal(demos, back)
    assert back == demos


def test_round_trip_of_str_paths_and_upper_case_suffix(tmp_path: Path) -> None:
    d = _demos(true=True)
    for name in ("a.NPZ", "b.Csv"):
        d.save(str(tmp_path / name))
        assert Demonstrations.load(str(tmp_path / name)) == d
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary file


def test_csv_layout(tmp_path: Path) -> None:
    path = _demos().save(tmp_path / "d.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == "trajectory_id,t,x,y"
    assert lines[1].split(",")[:2] == ["7", "0.0"]
    assert len(lines) == 1 + 12


def test_csv_columns_in_any_order_and_extra_columns(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    path.write_text(
        'y,comment,t,trajectory_id,x\n1.0,"a, b",0.0,4,10.0\n2.0,,0.5,4,11.0\n\n3.0,c,1.0,4,12.0\n'
    )
    d = Demonstrations.load(path)
    assert d.ids == (4,)
    np.testing.assert_array_equal(d.positions[0], [[10, 1], [11, 2], [12, 3]])
    np.testing.assert_array_equal(d.times[0], [0.0, 0.5, 1.0])


def test_npz_layout(tmp_path: Path) -> None:
    path = _demos(true=True).save(tmp_path / "d.npz")
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {
            "format_version",
            "trajectory_id",
            "t",
            "positions",
            "true_positions",
        }
        assert int(data["format_version"]) == 1
        assert data["trajectory_id"].tolist() == [7] * 4 + [42] * 3 + [3] * 5
        assert data["positions"].shape == (12, 2)


def test_unknown_suffix(tmp_path: Path) -> None:
    d = _demos()
    with pytest.raises(DataFormatError, match="unknown file suffix") as info:
        d.save(tmp_path / "d.json")
    assert "d.json" in str(info.value)
    (tmp_path / "d.txt").write_text("x")
    with pytest.raises(DataFormatError, match="unknown file suffix"):
        Demonstrations.load(tmp_path / "d.txt")


# --------------------------------------------------------------------------- bad CSV files

GOOD_ROWS = [
    "trajectory_id,t,x,y",
    "7,0.0,1.0,2.0",
    "7,0.5,1.5,2.5",
    "7,1.0,2.0,3.0",
    "42,0.0,5.0,5.0",
    "42,0.5,5.5,5.5",
    "42,1.0,6.0,6.0",
    "42,1.5,6.5,6.5",
]


def _csv(tmp_path: Path, lines: list[str], name: str = "bad_demos.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _replace(line_no: int, text: str) -> list[str]:
    """GOOD_ROWS with file line ``line_no`` (1-based, header = 1) replaced."""
    rows = list(GOOD_ROWS)
    rows[line_no - 1] = text
    return rows


def _expect(
    path: Path, *, trajectory, row, field=None, match: str | None = None
) -> DataFormatError:
    with pytest.raises(DataFormatError, match=match) as info:
        Demonstrations.load(path)
    err = info.value
    message = str(err)
    assert path.name in message and err.path == str(path)
    assert err.trajectory == trajectory and err.row == row
    if trajectory is not None:
        assert f"trajectory {trajectory}" in message
    if row is not None:
        assert f"row {row}" in message
    if field is not None:
        assert err.field == field and repr(field) in message
    return err


def test_good_csv_loads(tmp_path: Path) -> None:
    d = Demonstrations.load(_csv(tmp_path, GOOD_ROWS))
    assert d.ids == (7, 42) and d.lengths.tolist() == [3, 4]


def test_csv_missing_column(tmp_path: Path) -> None:
    rows = [r.rsplit(",", 1)[0] for r in GOOD_ROWS]  # drop y
    _expect(_csv(tmp_path, rows), trajectory=None, row=1, field="y", match="missing column")


def test_csv_missing_true_y_when_true_x_is_given(tmp_path: Path) -> None:
    rows = [GOOD_ROWS[0] + ",true_x"] + [r + ",0.0" for r in GOOD_ROWS[1:]]
    _expect(_csv(tmp_path, rows), trajectory=None, row=1, field="true_y", match="missing column")


def test_csv_unparsable_number(tmp_path: Path) -> None:
    path = _csv(tmp_path, _replace(6, "42,0.5,5.5x,5.5"))
    _expect(path, trajectory=42, row=6, field="x", match="cannot parse '5.5x'")


def test_csv_unparsable_trajectory_id(tmp_path: Path) -> None:
    path = _csv(tmp_path, _replace(3, "seven,0.5,1.5,2.5"))
    _expect(path, trajectory=None, row=3, field="trajectory_id", match="integer trajectory id")


@pytest.mark.parametrize("bad", ["nan", "inf", "-Infinity", "1e999"])
def test_csv_nan_or_inf(tmp_path: Path, bad: str) -> None:
    path = _csv(tmp_path, _replace(7, f"42,1.0,6.0,{bad}"))
    _expect(path, trajectory=42, row=7, field="y", match="not finite")


def test_csv_nan_time(tmp_path: Path) -> None:
    path = _csv(tmp_path, _replace(3, "7,nan,1.5,2.5"))
    _expect(path, trajectory=7, row=3, field="t", match="not finite")


@pytest.mark.parametrize("t", ["0.5", "0.25"])
def test_csv_t_not_increasing(tmp_path: Path, t: str) -> None:
    path = _csv(tmp_path, _replace(7, f"42,{t},6.0,6.0"))
    _expect(path, trajectory=42, row=7, field="t", match="strictly increasing")


def test_csv_too_few_points(tmp_path: Path) -> None:
    rows = [*GOOD_ROWS, "9,0.0,1.0,1.0", "9,0.5,1.0,1.0"]
    _expect(_csv(tmp_path, rows), trajectory=9, row=9, match="at least 3 points")


def test_csv_wrong_dimension(tmp_path: Path) -> None:
    rows = [GOOD_ROWS[0] + ",z"] + [r + ",0.0" for r in GOOD_ROWS[1:]]
    _expect(_csv(tmp_path, rows), trajectory=None, row=1, field="z", match="third coordinate")


@pytest.mark.parametrize("content", [b"", b"\n\n  \n"])
def test_csv_empty_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "empty.csv"
    path.write_bytes(content)
    _expect(path, trajectory=None, row=None, match="empty")


def test_csv_header_only(tmp_path: Path) -> None:
    _expect(_csv(tmp_path, GOOD_ROWS[:1]), trajectory=None, row=1, match="no data rows")


def test_csv_truncated_last_line(tmp_path: Path) -> None:
    path = tmp_path / "cut.csv"
    path.write_text("\n".join(GOOD_ROWS)[:-4])  # "42,1.5,6.5,6.5" -> "42,1.5,6."
    _expect(path, trajectory=42, row=8, match="fields but the header has")


def test_csv_non_contiguous_trajectory(tmp_path: Path) -> None:
    rows = [*GOOD_ROWS, "7,1.5,2.5,3.5", "7,2.0,2.5,3.5", "7,2.5,2.5,3.5"]
    _expect(_csv(tmp_path, rows), trajectory=7, row=9, field="trajectory_id", match="contiguous")


def test_csv_duplicate_column(tmp_path: Path) -> None:
    rows = [GOOD_ROWS[0] + ",x"] + [r + ",0.0" for r in GOOD_ROWS[1:]]
    _expect(_csv(tmp_path, rows), trajectory=None, row=1, field="x", match="more than once")


def test_csv_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin.csv"
    path.write_bytes(b"trajectory_id,t,x,y\n1,0.0,\xe9,1\n")
    _expect(path, trajectory=None, row=None, match="UTF-8")


def test_missing_file(tmp_path: Path) -> None:
    _expect(tmp_path / "nowhere.csv", trajectory=None, row=None, match="cannot read")


# --------------------------------------------------------------------------- bad NPZ files


def _npz(tmp_path: Path, name: str = "bad_demos.npz", **changes) -> Path:
    arrays = {
        "format_version": np.array(1),
        "trajectory_id": np.array([7, 7, 7, 42, 42, 42, 42]),
        "t": np.array([0.0, 0.5, 1.0, 0.0, 0.5, 1.0, 1.5]),
        "positions": np.arange(14, dtype=np.float64).reshape(7, 2),
    }
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def test_good_npz_loads(tmp_path: Path) -> None:
    d = Demonstrations.load(_npz(tmp_path))
    assert d.ids == (7, 42) and d.lengths.tolist() == [3, 4]


@pytest.mark.parametrize("key", ["format_version", "trajectory_id", "t", "positions"])
def test_npz_missing_array(tmp_path: Path, key: str) -> None:
    _expect(_npz(tmp_path, **{key: None}), trajectory=None, row=None, field=key, match="missing")


def test_npz_wrong_format_version(tmp_path: Path) -> None:
    path = _npz(tmp_path, format_version=np.array(2))
    _expect(path, trajectory=None, row=None, field="format_version", match="unsupported")


def test_npz_nan_and_inf(tmp_path: Path) -> None:
    pos = np.arange(14, dtype=np.float64).reshape(7, 2)
    pos[5, 1] = np.nan
    _expect(
        _npz(tmp_path, positions=pos), trajectory=42, row=5, field="positions", match="not finite"
    )
    t = np.array([0.0, np.inf, 1.0, 0.0, 0.5, 1.0, 1.5])
    _expect(_npz(tmp_path, t=t), trajectory=7, row=1, field="t", match="not finite")


def test_npz_t_not_increasing(tmp_path: Path) -> None:
    t = np.array([0.0, 0.5, 1.0, 0.0, 0.5, 0.4, 1.5])
    _expect(_npz(tmp_path, t=t), trajectory=42, row=5, field="t", match="strictly increasing")


def test_npz_too_few_points(tmp_path: Path) -> None:
    path = _npz(tmp_path, trajectory_id=np.array([7, 7, 7, 42, 42, 9, 9]))
    _expect(path, trajectory=42, row=3, match="at least 3 points")


def test_npz_non_contiguous_trajectory(tmp_path: Path) -> None:
    path = _npz(tmp_path, trajectory_id=np.array([7, 7, 7, 42, 42, 42, 7]))
    _expect(path, trajectory=7, row=6, field="trajectory_id", match="contiguous")


@pytest.mark.parametrize("shape", [(7, 3), (7,), (7, 2, 1)])
def test_npz_wrong_dimension(tmp_path: Path, shape) -> None:
    path = _npz(tmp_path, positions=np.zeros(shape))
    _expect(path, trajectory=None, row=None, field="positions", match="wrong dimension")


def test_npz_mismatched_lengths(tmp_path: Path) -> None:
    path = _npz(tmp_path, t=np.array([0.0, 0.5, 1.0, 0.0, 0.5]))
    _expect(path, trajectory=None, row=5, field="t", match="mismatched lengths")
    path = _npz(tmp_path, true_positions=np.zeros((9, 2)))
    _expect(path, trajectory=None, row=7, field="trajectory_id", match="mismatched lengths")


def test_npz_wrong_dtypes(tmp_path: Path) -> None:
    path = _npz(tmp_path, trajectory_id=np.array([7.0] * 7))
    _expect(path, trajectory=None, row=None, field="trajectory_id", match="integer")
    path = _npz(tmp_path, t=np.array(["a"] * 7))
    _expect(path, trajectory=None, row=None, field="t", match="real numbers")


def test_npz_no_samples(tmp_path: Path) -> None:
    path = _npz(
        tmp_path,
        trajectory_id=np.zeros(0, dtype=np.int64),
        t=np.zeros(0),
        positions=np.zeros((0, 2)),
    )
    _expect(path, trajectory=None, row=None, match="no samples")


def test_npz_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.npz"
    path.write_bytes(b"")
    _expect(path, trajectory=None, row=None, match="empty")


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.95])
def test_npz_truncated(tmp_path: Path, keep: float) -> None:
    good = _npz(tmp_path, name="good.npz").read_bytes()
    path = tmp_path / "truncated.npz"
    path.write_bytes(good[: int(len(good) * keep)])
    _expect(path, trajectory=None, row=None, match="truncated or corrupted")


def test_npz_corrupt_member(tmp_path: Path) -> None:
    good = bytearray(_npz(tmp_path, name="good.npz").read_bytes())
    # Flip bytes inside the stored data of the positions member: the CRC check fails.
    with zipfile.ZipFile(tmp_path / "good.npz") as zf:
        info = zf.getinfo("positions.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 140
    good[start : start + 8] = b"\xff" * 8
    path = tmp_path / "corrupt.npz"
    path.write_bytes(bytes(good))
    err = _expect(path, trajectory=None, row=None, field="positions", match="corrupted")
    assert err.__cause__ is not None


@pytest.mark.parametrize(
    "content",
    [b"this is not a zip archive at all", b"PK\x03\x04garbage", b"\x93NUMPY garbage"],
)
def test_npz_garbage(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "garbage.npz"
    path.write_bytes(content)
    _expect(path, trajectory=None, row=None)


def test_npz_holding_a_single_npy_array(tmp_path: Path) -> None:
    path = tmp_path / "single.npz"
    with path.open("wb") as fh:
        np.save(fh, np.zeros((3, 2)))
    _expect(path, trajectory=None, row=None, match="not an .npz archive")
