"""Tests of dbnoil.data.demonstrations: the container, its validation and its files."""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbnoil.data.demonstrations import (
    Demonstrations,
    DemonstrationsWarning,
    Trajectory,
    check_moves,
)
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
    np.testing.assert_array_equal(d.ends, [z[-1] for z in d.positions])
    np.testing.assert_array_equal(d.durations, [1.5, 1.0, 2.0])
    lo, hi = d.bounds
    np.testing.assert_array_equal(lo, np.concatenate(d.positions).min(axis=0))
    np.testing.assert_array_equal(hi, np.concatenate(d.positions).max(axis=0))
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
    with pytest.raises(DataFormatError, match="one \\(T_i, d\\) array per trajectory"):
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
        ({"positions": [np.zeros((3, 4))]}, "dimension 1 to 3", 0, None),
        ({"positions": [np.zeros(3)]}, "dimension 1 to 3", 0, None),
        (
            {
                "ids": (0, 1),
                "positions": [np.zeros((3, 2)), np.zeros((3, 3))],
                "times": [[0, 1, 2]] * 2,
            },
            "dimension 3, but the first",
            1,
            None,
        ),
        ({"ids": ("",)}, "empty label", None, None),
        ({"ids": (" a",)}, "white space", None, None),
        ({"ids": ("a\nb",)}, "control character", None, None),
        ({"positions": [[[0, 0], [1, np.nan], [2, 2]]]}, "not finite", 0, 1),
        ({"positions": [[[0, 0], [1, 1], [np.inf, 2]]]}, "not finite", 0, 2),
        ({"times": [[0.0, 1.0, 1.0]]}, "strictly increasing", 0, 2),
        ({"times": [[0.0, np.nan, 1.0]]}, "not finite", 0, 1),
        ({"times": [[0.0, 1.0]]}, "must have shape", 0, None),
        ({"positions": [[["a", "b"]] * 3]}, "floats", 0, None),
        ({"ids": (1.5,)}, "integers or strings", None, None),
        ({"ids": (2**64 - 1,)}, "64-bit", None, None),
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
    labels = st.text(
        st.characters(blacklist_categories=("Cc", "Cs", "Zs", "Zl", "Zp")), min_size=1, max_size=8
    ).filter(lambda s: not s.lstrip("+-").isdigit())  # labels that read back as labels
    kind = draw(st.sampled_from(["int", "str", "mixed"]))
    id_strategy = {
        "int": st.integers(-(2**63), 2**63 - 1),
        "str": labels,
        "mixed": st.one_of(st.integers(-(2**63), 2**63 - 1), labels),
    }[kind]
    ids = draw(st.lists(id_strategy, min_size=n, max_size=n, unique=True))
    dim = draw(st.integers(1, 3))
    coords = st.floats(allow_nan=False, allow_infinity=False)
    point = st.tuples(*([coords] * dim))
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
        positions.append(draw(st.lists(point, min_size=length, max_size=length)))
        trues.append(draw(st.lists(point, min_size=length, max_size=length)))
    return Demonstrations(
        positions=tuple(positions),
        times=tuple(times),
        ids=tuple(ids),
        true_positions=tuple(trues) if with_true else None,
    )


def _bits_equal(a: Demonstrations, b: Demonstrations) -> bool:
    if [(type(i), i) for i in a.ids] != [(type(i), i) for i in b.ids]:
        return False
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
    text = path.read_text()
    lines = text.splitlines()
    body = text.split("\n", 1)[1].encode()
    head = "# dbnoil format_version=2 rows=12 trajectories=3 ids=int"
    digest = hashlib.sha256(head.encode() + b"\n" + body).hexdigest()
    assert lines[0] == f"{head} sha256={digest}"
    assert lines[1] == "trajectory_id,t,x,y"
    assert lines[2].split(",")[:2] == ["7", "0.0"]
    assert len(lines) == 2 + 12 and text.endswith("\n")


def test_csv_columns_in_any_order_and_extra_columns(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    path.write_text(
        'y,comment,t,trajectory_id,x\n1.0,"a, b",0.0,4,10.0\n2.0,,0.5,4,11.0\n\n3.0,c,1.0,4,12.0\n'
    )
    with pytest.warns(DemonstrationsWarning, match="'comment'"):
        d = Demonstrations.load(path)
    assert d.ids == (4,) and d.report.unused_columns == ("comment",)
    np.testing.assert_array_equal(d.positions[0], [[10, 1], [11, 2], [12, 3]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert Demonstrations.load(path, ignore_columns=["comment"]) == d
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
            "manifest_utf8",
        }
        assert int(data["format_version"]) == 3
        manifest = json.loads(data["manifest_utf8"].tobytes())
        assert manifest["ids"] == "int" and sorted(manifest["arrays"]) == sorted(
            set(data.files) - {"manifest_utf8"}
        )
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
    rows = [",".join(r.split(",")[:2] + r.split(",")[3:]) for r in GOOD_ROWS]  # drop x
    _expect(_csv(tmp_path, rows), trajectory=None, row=1, field="x", match="missing column")
    rows = [r.rsplit(",", 1)[0] for r in GOOD_ROWS]  # drop y: 1-D positions
    assert Demonstrations.load(_csv(tmp_path, rows, name="one_d.csv")).dim == 1
    with pytest.raises(DataFormatError, match="missing column 'lat'") as info:
        Demonstrations.load(_csv(tmp_path, GOOD_ROWS), position_columns=["lat", "lon"])
    assert info.value.field == "lat" and info.value.row == 1


def test_csv_missing_true_y_when_true_x_is_given(tmp_path: Path) -> None:
    rows = [GOOD_ROWS[0] + ",true_x"] + [r + ",0.0" for r in GOOD_ROWS[1:]]
    _expect(_csv(tmp_path, rows), trajectory=None, row=1, field="true_y", match="missing column")


def test_csv_unparsable_number(tmp_path: Path) -> None:
    path = _csv(tmp_path, _replace(6, "42,0.5,5.5x,5.5"))
    _expect(path, trajectory=42, row=6, field="x", match="cannot parse '5.5x'")


def test_csv_trajectory_ids_integers_or_labels(tmp_path: Path) -> None:
    # one non-integer id makes every id of the column a label, kept as its text
    rows = [GOOD_ROWS[0]] + [r.replace("7,", "seven,", 1) for r in GOOD_ROWS[1:4]] + GOOD_ROWS[4:]
    d = Demonstrations.load(_csv(tmp_path, rows))
    assert d.ids == ("seven", "42")
    path = _csv(tmp_path, _replace(3, "18446744073709551615,0.5,1.5,2.5"))
    _expect(path, trajectory=None, row=3, field="trajectory_id", match="does not fit in a 64-bit")


@pytest.mark.parametrize("bad", ["nan", "inf", "-Infinity", "1e999"])
def test_csv_nan_or_inf(tmp_path: Path, bad: str) -> None:
    path = _csv(tmp_path, _replace(7, f"42,1.0,6.0,{bad}"))
    _expect(path, trajectory=42, row=7, field="y", match="not finite")


def test_csv_nan_time(tmp_path: Path) -> None:
    path = _csv(tmp_path, _replace(3, "7,nan,1.5,2.5"))
    _expect(path, trajectory=7, row=3, field="t", match="not finite")


def test_csv_conflicting_and_exact_duplicates(tmp_path: Path) -> None:
    path = _csv(tmp_path, _replace(7, "42,0.5,6.0,6.0"))  # t = 0.5 again, another position
    err = _expect(path, trajectory=42, row=7, field="x", match="conflicting duplicate")
    assert "rows 6 and 7" in str(err)
    path = _csv(tmp_path, [*GOOD_ROWS, "42,0.5,5.5,5.5"])  # an exact copy of row 6
    with pytest.warns(DemonstrationsWarning, match="1 exact duplicate"):
        d = Demonstrations.load(path)
    assert d.report.n_duplicates == 1 and d.lengths.tolist() == [3, 4]
    assert d == Demonstrations.load(_csv(tmp_path, GOOD_ROWS, name="good.csv"))


def test_csv_rows_sorted_by_time_and_grouped_by_id(tmp_path: Path) -> None:
    rows = [GOOD_ROWS[0], *reversed(GOOD_ROWS[1:])]  # interleaved? no: reversed in time
    d = Demonstrations.load(_csv(tmp_path, rows))
    assert d.ids == (42, 7) and d.report.n_reordered == 2
    np.testing.assert_array_equal(d.times[1], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(d.positions[1], [[1, 2], [1.5, 2.5], [2, 3]])
    mixed = [GOOD_ROWS[0], GOOD_ROWS[1], GOOD_ROWS[4], GOOD_ROWS[2], GOOD_ROWS[5], GOOD_ROWS[3]]
    d = Demonstrations.load(_csv(tmp_path, [*mixed, *GOOD_ROWS[6:]], name="mixed.csv"))
    assert d.ids == (7, 42) and d.lengths.tolist() == [3, 4]


def test_csv_too_few_points(tmp_path: Path) -> None:
    """A recorded track of 1 or 2 rows is dropped with a warning naming it (as pieces are);
    with nothing left it is an error."""
    rows = [*GOOD_ROWS, "9,0.0,1.0,1.0", "9,0.5,1.0,1.0", "8,0.0,2.0,2.0"]
    with pytest.warns(DemonstrationsWarning, match=r"dropped 2 track\(s\) with fewer than 3 .*'9', '8'"):
        d = Demonstrations.load(_csv(tmp_path, rows))
    assert 9 not in d.ids and 8 not in d.ids and d.report.short == ("9", "8")
    only_short = [GOOD_ROWS[0], "9,0.0,1.0,1.0", "9,0.5,1.0,1.0"]
    with pytest.warns(DemonstrationsWarning), pytest.raises(DataFormatError, match="1 short track"):
        Demonstrations.load(_csv(tmp_path, only_short))


def test_csv_third_coordinate_and_too_many(tmp_path: Path) -> None:
    rows = [GOOD_ROWS[0] + ",z"] + [r + ",0.25" for r in GOOD_ROWS[1:]]
    d = Demonstrations.load(_csv(tmp_path, rows))
    assert d.dim == 3 and d.positions[0][:, 2].tolist() == [0.25] * 3
    rows = [GOOD_ROWS[0] + ",z,w"] + [r + ",0.25,1" for r in GOOD_ROWS[1:]]
    with pytest.raises(ConfigError, match="1 to 3"):
        Demonstrations.load(_csv(tmp_path, rows), position_columns="x,y,z,w")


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


def test_csv_interrupted_trajectory_is_one_trajectory(tmp_path: Path) -> None:
    rows = [*GOOD_ROWS, "7,1.5,2.5,3.5", "7,2.0,2.5,3.5", "7,2.5,2.5,3.5"]
    d = Demonstrations.load(_csv(tmp_path, rows))
    assert d.ids == (7, 42) and d.lengths.tolist() == [6, 4]
    assert d.source.rows[0].tolist() == [2, 3, 4, 9, 10, 11]


def test_csv_duplicate_column(tmp_path: Path) -> None:
    rows = [GOOD_ROWS[0] + ",x"] + [r + ",0.0" for r in GOOD_ROWS[1:]]
    _expect(_csv(tmp_path, rows), trajectory=None, row=1, field="x", match="more than once")


def test_csv_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin.csv"
    path.write_bytes(b"trajectory_id,t,x,y\n1,0.0,\xe9,1\n")
    _expect(path, trajectory=None, row=None, match="UTF-8")


def test_missing_file_and_not_a_regular_file(tmp_path: Path) -> None:
    _expect(tmp_path / "nowhere.csv", trajectory=None, row=None, match="no such file")
    (tmp_path / "dir.csv").mkdir()
    _expect(tmp_path / "dir.csv", trajectory=None, row=None, match="directory")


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
    path = _npz(tmp_path, format_version=np.array(4))
    _expect(path, trajectory=None, row=None, field="format_version", match="unsupported")
    path = _npz(tmp_path, format_version=np.array(3))  # version 3 needs its manifest
    _expect(path, trajectory=None, row=None, field="manifest_utf8", match="missing array")
    path = _npz(tmp_path, format_version=np.array(2))  # version 2 needs its label table
    _expect(path, trajectory=None, row=None, field="labels_utf8", match="missing array")


def test_npz_nan_and_inf(tmp_path: Path) -> None:
    pos = np.arange(14, dtype=np.float64).reshape(7, 2)
    pos[5, 1] = np.nan
    _expect(
        _npz(tmp_path, positions=pos), trajectory=42, row=5, field="positions", match="not finite"
    )
    t = np.array([0.0, np.inf, 1.0, 0.0, 0.5, 1.0, 1.5])
    _expect(_npz(tmp_path, t=t), trajectory=7, row=1, field="t", match="not finite")


def test_npz_conflicting_duplicate(tmp_path: Path) -> None:
    t = np.array([0.0, 0.5, 1.0, 0.0, 0.5, 0.5, 1.5])
    err = _expect(_npz(tmp_path, t=t), trajectory=42, row=5, field="positions[0]", match="conflict")
    assert "rows 4 and 5" in str(err)


def test_npz_too_few_points(tmp_path: Path) -> None:
    path = _npz(tmp_path, trajectory_id=np.array([7, 7, 7, 42, 42, 9, 9]))
    _expect(path, trajectory=42, row=3, field="t", match="at least 3 points")


def test_npz_interrupted_trajectory_is_grouped(tmp_path: Path) -> None:
    path = _npz(tmp_path, trajectory_id=np.array([7, 7, 42, 42, 42, 7, 42]))
    d = Demonstrations.load(path)
    assert d.ids == (7, 42) and d.source.rows[0].tolist() == [0, 1, 5]


@pytest.mark.parametrize("shape", [(7, 4), (7,), (7, 2, 1), (7, 0)])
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
    _expect(path, trajectory=None, row=None, field="t", match="dtype")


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
    _expect(path, trajectory=None, row=None, match="truncated|corrupted")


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
    _expect(path, trajectory=None, row=None, match="not a zip archive")


# --------------------------------------------------------------------------- recorded tracks

MESSY = """vessel,time,east,north,altitude,name
A1,2020-06-30T00:00:00Z,0,0,5,x
A1,2020-06-30T00:01:10Z,70,-35,5,x
B2,2020-06-30T00:00:30Z,100,100,7,y
A1,2020-06-30T00:02:30Z,150,-75,5,x
A1,2020-06-30T00:02:30Z,150,-75,5,x
B2,2020-06-30T00:02:00Z,190,100,7,y
B2,2020-06-30T00:04:50Z,360,100,7,y
A1,2020-06-30T01:00:00Z,3600,-1800,5,x
A1,2020-06-30T01:01:00Z,3660,-1830,5,x
A1,2020-06-30T01:02:30Z,3750,-1875,5,x
A1,2020-06-30T01:03:00Z,3780,-1890,5,x
A1,2020-06-30T01:30:00Z,5400,-2700,5,x
"""
# A1 moves at (1, -0.5) m/s, B2 at (1, 0) m/s from t = 30 s, so linear interpolation is exact.


def _messy(tmp_path: Path, text: str = MESSY, name: str = "ais.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _load_messy(path: Path, **kwargs) -> Demonstrations:
    args = {
        "id_column": "vessel",
        "time_column": "time",
        "position_columns": "east,north",
        "ignore_columns": ["altitude", "name"],
    }
    args.update(kwargs)
    return Demonstrations.load(path, **args)


def test_messy_tracks_resampled_and_split(tmp_path: Path) -> None:
    path = _messy(tmp_path)
    with pytest.warns(DemonstrationsWarning) as record:
        d = _load_messy(path, resample=60, max_gap=600)
    messages = " | ".join(str(w.message) for w in record)
    assert "1 exact duplicate" in messages and "'A1#3'" in messages  # dropped: 1 sample
    assert d.ids == ("A1#1", "A1#2", "B2")
    rep = d.report
    assert (rep.n_rows, rep.n_trajectories, rep.n_duplicates, rep.n_splits) == (12, 2, 1, 2)
    assert rep.dropped == ("A1#3",) and rep.unused_columns == ()
    assert d.source.time_origin == "2020-06-30T00:00:00+00:00"
    assert d.dt == 60.0
    for tr in d:
        v = np.array([1.0, 0.0]) if tr.id == "B2" else np.array([1.0, -0.5])
        t0, z0 = (30.0, np.array([100.0, 100.0])) if tr.id == "B2" else (0.0, np.zeros(2))
        np.testing.assert_allclose(tr.z, z0 + (tr.t - t0)[:, None] * v[None, :], atol=1e-9)
    np.testing.assert_array_equal(d[0].t, [0.0, 60.0, 120.0])
    np.testing.assert_array_equal(d[1].t, [3600.0, 3660.0, 3720.0, 3780.0])
    np.testing.assert_array_equal(d[2].t, [30.0, 90.0, 150.0, 210.0, 270.0])
    # round trips keep labels, values and the time origin
    for suffix in (".csv", ".npz"):
        back = Demonstrations.load(d.save(tmp_path / f"back{suffix}"))
        assert _bits_equal(back, d) and back.source.time_origin == d.source.time_origin


def test_non_uniform_error_names_file_label_row_and_column(tmp_path: Path) -> None:
    path = _messy(tmp_path)
    with pytest.warns(DemonstrationsWarning, match="duplicate"):
        d = _load_messy(path)
    with pytest.raises(DataFormatError, match=r"non-uniform sampling.*resample=") as info:
        _ = d.dt
    err = info.value
    assert (err.path, err.trajectory, err.row, err.field) == (str(path), "A1", 3, "time")
    assert f"file {path}" in str(err) and "'time'" in str(err) and "trajectory A1" in str(err)


def test_unused_altitude_column_warns_or_becomes_a_coordinate(tmp_path: Path) -> None:
    path = _messy(tmp_path)
    with pytest.warns(DemonstrationsWarning, match=r"\['altitude'\] not used"):
        d = _load_messy(path, ignore_columns=["name"], max_gap=600, resample=60)
    assert d.report.unused_columns == ("altitude",) and d.dim == 2
    with pytest.warns(DemonstrationsWarning, match="duplicate"):
        d3 = _load_messy(
            path,
            position_columns=["east", "north", "altitude"],
            ignore_columns="name",
            resample=60,
            max_gap=600,
        )
    assert d3.dim == 3 and d3.positions[2][:, 2].tolist() == [7.0] * 5
    with pytest.raises(DataFormatError, match="missing column 'speed'"):
        _load_messy(path, ignore_columns=["speed"])
    for suffix in (".csv", ".npz"):  # 3-D round trip
        assert _bits_equal(Demonstrations.load(d3.save(tmp_path / f"d3{suffix}")), d3)


def test_conflicting_duplicate_in_recorded_tracks(tmp_path: Path) -> None:
    lines = MESSY.splitlines(keepends=True)
    lines[5] = lines[5].replace("150,-75", "150,-76")  # line 6 repeats line 5's time
    path = _messy(tmp_path, "".join(lines))
    with pytest.raises(DataFormatError, match="conflicting duplicate") as info:
        _load_messy(path)
    err = info.value
    assert (err.path, err.trajectory, err.row, err.field) == (str(path), "A1", 6, "north")
    assert "rows 5 and 6" in str(err) and "-75.0 and -76.0" in str(err)


@pytest.mark.parametrize(
    ("old", "new", "row", "field", "match"),
    [
        ("A1,2020-06-30T00:01:10Z,70", "A1,2020-06-30T00:01:10,70", 3, "time", "offset"),
        ("B2,2020-06-30T00:02:00Z", "B2,120", 7, "time", "cannot parse '120' as a time"),
        ("B2,2020-06-30T00:02:00Z,190", "B2,2020-06-30T00:02:00Z,1x9", 7, "east", "'1x9'"),
        (
            "B2,2020-06-30T00:02:00Z,190,100",
            "B2,2020-06-30T00:02:00Z,190,nan",
            7,
            "north",
            "finite",
        ),
    ],
)
def test_recorded_track_errors_name_file_label_row_column(tmp_path, old, new, row, field, match):
    path = _messy(tmp_path, MESSY.replace(old, new, 1))
    with pytest.raises(DataFormatError, match=match) as info:
        _load_messy(path)
    err = info.value
    label = "A1" if new.startswith("A1") else "B2"
    assert (err.path, err.trajectory, err.row, err.field) == (str(path), label, row, field)
    assert str(path) in str(err) and f"trajectory {label}" in str(err) and repr(field) in str(err)


def test_resample_is_bounded(tmp_path: Path) -> None:
    text = "trajectory_id,t,x\n" + "".join(f"a,{t},{t}\n" for t in (0, 1, 1e9))
    start = time.perf_counter()
    with pytest.raises(DataFormatError, match="would make more than") as info:
        Demonstrations.load(_messy(tmp_path, text), resample=1.0)
    assert time.perf_counter() - start < 1.0 and info.value.trajectory == "a"


def test_loader_argument_errors(tmp_path: Path) -> None:
    path = _messy(tmp_path)
    for kwargs in ({"resample": 0}, {"max_gap": -1.0}, {"resample": "1"}, {"max_gap": np.nan}):
        with pytest.raises(ConfigError):
            _load_messy(path, **kwargs)
    with pytest.raises(ConfigError, match="two roles"):
        _load_messy(path, position_columns=["east", "east"])
    npz = _demos().save(tmp_path / "d.npz")
    with pytest.raises(ConfigError, match="CSV"):
        Demonstrations.load(npz, id_column="vessel")


def test_split_label_colliding_with_an_id_is_refused(tmp_path: Path) -> None:
    text = (
        "trajectory_id,t,x\n"
        + "".join(f"a,{t},{t}\n" for t in (0, 1, 2, 10, 11, 12))
        + "".join(f"a#2,{t},{t}\n" for t in (0, 1, 2))
    )
    with pytest.raises(DataFormatError, match="'a#2', which is already an id") as info:
        Demonstrations.load(_messy(tmp_path, text), max_gap=5)
    assert info.value.row == 5 and info.value.field == "trajectory_id"


def test_indexing_with_slices_and_arrays() -> None:
    d = _demos(true=True)
    assert d[:2].ids == (7, 42) and d[::-1].ids == (3, 42, 7)
    assert d[1:].ids == (42, 3)
    assert d[np.array([2, 0])].ids == (3, 7) and d[[1]].ids == (42,)
    assert d[np.array([True, False, True])].ids == (7, 3)
    assert d[np.int64(1)].id == 42
    assert isinstance(d[:2], Demonstrations)
    with pytest.raises(DataFormatError, match="at least one"):
        d[3:]
    with pytest.raises(IndexError):
        d[np.array([True, False])]
    with pytest.raises(IndexError):
        d[np.array([5])]
    with pytest.raises(TypeError):
        d[np.array([0.5])]


def test_loaded_selection_keeps_its_rows(tmp_path: Path) -> None:
    d = Demonstrations.load(_csv(tmp_path, GOOD_ROWS))
    sub = d[1:]
    assert sub.source.rows[0].tolist() == [5, 6, 7, 8] and sub.source.path == d.source.path


def test_dataframe_round_trip_with_labels_and_datetimes() -> None:
    import pandas as pd

    t0 = pd.Timestamp("2021-03-01T12:00:00Z")
    frame = pd.DataFrame(
        {
            "ship": ["b", "a", "b", "a", "b", "a"],
            "when": [t0 + pd.Timedelta(seconds=s) for s in (0, 5, 10, 15, 20, 25)],
            "lon": [0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            "lat": [1.0, 1.0, 1.0, 2.0, 2.0, 2.0],
        }
    )
    d = Demonstrations.from_dataframe(frame, "ship", "when", ["lon", "lat"])
    assert d.ids == ("b", "a") and d.dt == 10.0
    np.testing.assert_array_equal(d.times[1], [5.0, 15.0, 25.0])
    assert d.source.time_origin == "2021-03-01T12:00:00+00:00"
    out = d.to_dataframe()
    assert list(out.columns) == ["ship", "when", "lon", "lat"]
    assert Demonstrations.from_dataframe(out, "ship", "when", ["lon", "lat"]) == d
    stamped = d.to_dataframe(datetimes=True)
    assert stamped["when"].iloc[0] == t0 and stamped["when"].iloc[-1] == t0 + pd.Timedelta(
        seconds=25
    )
    back = Demonstrations.from_dataframe(stamped, "ship", "when", ["lon", "lat"])
    assert back == d and back.source.time_origin == d.source.time_origin
    with pytest.raises(ConfigError, match="time origin"):
        _demos().to_dataframe(datetimes=True)
    bad = frame.assign(lat=[1.0, 1.0, None, 2.0, 2.0, 2.0])
    with pytest.raises(DataFormatError, match="not finite") as info:
        Demonstrations.from_dataframe(bad, "ship", "when", ["lon", "lat"])
    assert (info.value.trajectory, info.value.row, info.value.field) == ("b", 2, "lat")
    ints = _demos(true=True)
    assert Demonstrations.from_dataframe(ints.to_dataframe()) == ints
    mixed = Demonstrations.from_arrays([np.zeros((3, 1))] * 3, dt=1.0, ids=[5, "17", "b"])
    back = Demonstrations.from_dataframe(mixed.to_dataframe())
    assert back == mixed and [type(i) for i in back.ids] == [int, str, str]
    with pytest.raises(DataFormatError, match="DataFrame"):
        Demonstrations.from_dataframe([1, 2, 3])


# --------------------------------------------------------------------------- truncation


def test_csv_first_line_detects_truncation(tmp_path: Path) -> None:
    path = _demos(true=True).save(tmp_path / "d.csv")
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    cut = tmp_path / "cut.csv"
    for n_lines in (len(lines) - 1, len(lines) - 5):  # cut at a line boundary
        cut.write_text("".join(lines[:n_lines]))
        with pytest.raises(DataFormatError, match="truncated or altered") as info:
            Demonstrations.load(cut)
        assert info.value.path == str(cut)
    cut.write_text(text[:-3])  # cut inside the last number, which still parses
    with pytest.raises(DataFormatError, match="truncated"):
        Demonstrations.load(cut)
    # the same rows without the first line: read as they are (a file from another tool)
    cut.write_text("".join(lines[1:-1]))
    assert len(Demonstrations.load(cut)) == 3
    # one digit changed: the digest
    cut.write_text(text.replace("\n3,", "\n42,", 1))
    with pytest.raises(DataFormatError, match="SHA-256") as info:
        Demonstrations.load(cut)
    assert info.value.row == 1
    # a first line without a checksum (written by hand, format version 1): the counts still
    # catch a lost trajectory
    first = lines[0].rsplit(" sha256=", 1)[0].replace(" format_version=2", "") + "\n"
    cut.write_text(first + "".join(lines[1:]).replace("\n3,", "\n42,"))
    with pytest.raises(DataFormatError, match="2 trajectories"):
        Demonstrations.load(cut)
    cut.write_text(first + "".join(lines[1:]))
    assert Demonstrations.load(cut) == _demos(true=True)
    for first in (
        "# dbnoil rows=x trajectories=1",
        "# dbnoil rows=1 trajectories=1 colour=red",
        "# dbnoil rows=12 trajectories=3 crc32=xyz",
    ):
        cut.write_text(first + "\n" + "".join(lines[1:]))
        with pytest.raises(DataFormatError) as info:
            Demonstrations.load(cut)
        assert info.value.row == 1


def test_csv_mixed_ids_round_trip_or_refusal(tmp_path: Path) -> None:
    d = Demonstrations.from_arrays([np.zeros((3, 1))] * 3, dt=1.0, ids=[5, "5a", "b#2"])
    for suffix in (".csv", ".npz"):
        back = Demonstrations.load(d.save(tmp_path / f"m{suffix}"))
        assert [type(i) for i in back.ids] == [int, str, str] and back == d
    clash = Demonstrations.from_arrays([np.zeros((3, 1))] * 2, dt=1.0, ids=[5, "17"])
    with pytest.raises(DataFormatError, match="read back as an integer"):
        clash.save(tmp_path / "clash.csv")
    back = Demonstrations.load(clash.save(tmp_path / "clash.npz"))
    assert back.ids == (5, "17") and isinstance(back.ids[1], str)
    labels = Demonstrations.from_arrays([np.zeros((3, 1))] * 2, dt=1.0, ids=["007", "12"])
    back = Demonstrations.load(labels.save(tmp_path / "labels.csv"))
    assert back.ids == ("007", "12")  # ids=str in the first line keeps them labels


# --------------------------------------------------------------------------- hostile NPZ


def test_npz_uint64_ids_outside_int64_are_refused(tmp_path: Path) -> None:
    ids = np.array([7, 7, 7, 2**64 - 1, 2**64 - 1, 2**64 - 1, 2**64 - 1], dtype=np.uint64)
    err = _expect(_npz(tmp_path, trajectory_id=ids), trajectory=None, row=3, field="trajectory_id")
    assert "64-bit" in str(err) and "id -1" not in str(err)  # refused, not wrapped to -1
    ok = np.array([7, 7, 7, 2**63 - 1, 2**63 - 1, 2**63 - 1, 2**63 - 1], dtype=np.uint64)
    assert Demonstrations.load(_npz(tmp_path, name="ok.npz", trajectory_id=ok)).ids == (
        7,
        2**63 - 1,
    )


def test_npz_duplicate_and_unknown_members_are_refused(tmp_path: Path) -> None:
    good = _npz(tmp_path, name="good.npz")
    dup = tmp_path / "dup.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(dup, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, src.read(name))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # zipfile warns about the duplicate name
            dst.writestr("positions.npy", src.read("positions.npy"))
    _expect(dup, trajectory=None, row=None, match="twice")
    extra = _npz(tmp_path, name="extra.npz", altitude=np.zeros(7))
    _expect(extra, trajectory=None, row=None, field="altitude", match="unknown member")


def _npy_header(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


def test_npz_header_announcing_huge_arrays_fails_fast(tmp_path: Path) -> None:
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("format_version.npy", _npy_header((), "<i8") + np.int64(1).tobytes())
        zf.writestr("trajectory_id.npy", _npy_header((10**12,), "<i8") + b"\0" * 64)
        zf.writestr("t.npy", _npy_header((10**12,)) + b"\0" * 64)
        zf.writestr("positions.npy", _npy_header((10**12, 2)) + b"\0" * 64)
    start = time.perf_counter()
    err = _expect(path, trajectory=None, row=None, field="trajectory_id")
    assert time.perf_counter() - start < 1.0 and "10000000000" in str(err)


def test_npz_zip_bomb_fails_fast(tmp_path: Path) -> None:
    path = tmp_path / "bomb.npz"
    n_mib = 200  # past safe_zip's allowance of 128 MiB + 100 x the file size (~0.2 MiB)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        zf.writestr("format_version.npy", _npy_header((), "<i8") + np.int64(1).tobytes())
        zf.writestr("trajectory_id.npy", _npy_header((3,), "<i8") + bytes(24))
        zf.writestr("t.npy", _npy_header((3,)) + bytes(24))
        with zf.open("positions.npy", "w", force_zip64=True) as fh:
            fh.write(_npy_header((n_mib * 2**20 // 16, 2)))
            chunk = bytes(2**20)
            for _ in range(n_mib):
                fh.write(chunk)
    assert path.stat().st_size < 2**20
    start = time.perf_counter()
    _expect(path, trajectory=None, row=None, match="bomb")
    assert time.perf_counter() - start < 1.0


# --------------------------------------------------------------------------- motion


def test_check_moves_refuses_motionless_demonstrations(tmp_path: Path) -> None:
    still = Demonstrations.from_arrays([np.full((5, 2), 3.0), np.full((4, 2), -1.0)], dt=0.5)
    with pytest.raises(DataFormatError, match="do not move"):
        still.check_moves()
    path = still.save(tmp_path / "still.csv")
    with pytest.raises(DataFormatError, match="do not move") as info:
        check_moves(Demonstrations.load(path))
    assert info.value.path == str(path) and str(path) in str(info.value)
    moving = Demonstrations.from_arrays(
        [np.full((5, 2), 3.0), np.arange(8.0).reshape(4, 2)], dt=0.5
    )
    moving.check_moves()  # one moving trajectory is enough
    big = Demonstrations.from_arrays([np.full((3, 1), 1e9) + np.array([[0.0], [1.0], [2.0]])], dt=1)
    big.check_moves()




def test_resample_method_in_memory_and_loaded(tmp_path: Path) -> None:
    z = np.c_[np.arange(8.0), -np.arange(8.0)]
    t = np.array([0.0, 1.0, 2.0, 3.0, 10.0, 11.0, 12.5, 13.0])
    d = Demonstrations.from_arrays(
        [z, z[:4]], times=[t, t[:4]], ids=[3, "b"], true_positions=[z, z[:4]]
    )
    r = d.resample(0.5, max_gap=5.0)
    assert r.ids == ("3#1", "3#2", "b") and r.source is None and r.dt == 0.5
    np.testing.assert_allclose(r[1].z[:, 0], np.interp(r[1].t, t, z[:, 0]))
    np.testing.assert_allclose(r[1].true_z, r[1].z)
    assert d.resample(max_gap=5.0).lengths.tolist() == [4, 4, 4]
    with pytest.warns(DemonstrationsWarning, match="'3#2'"):
        assert d.resample(max_gap=1.2).ids == ("3#1", "b")  # 3#2 = rows 10, 11 only
    with pytest.raises(ConfigError):
        d.resample()
    loaded = Demonstrations.load(_csv(tmp_path, GOOD_ROWS))
    fine = loaded.resample(0.25)
    assert fine.source.path == loaded.source.path and fine.source.rows == (None, None)
    assert fine.lengths.tolist() == [5, 7] and fine.report.resample == 0.25
    with pytest.raises(DataFormatError, match="non-uniform") as info:  # rows are the file's
        _ = Demonstrations.load(_csv(tmp_path, [*GOOD_ROWS, "42,2.5,7.0,7.0"], name="gap.csv")).dt
    assert info.value.row == 9
    kept = Demonstrations.load(tmp_path / "gap.csv").resample(max_gap=0.75)
    assert kept.ids == (7, "42#1") and kept.source.rows[1].tolist() == [5, 6, 7, 8]


def test_source_rows_must_match() -> None:
    from dbnoil.data.demonstrations import DataSource

    z, t = [np.zeros((3, 2))], [[0.0, 1.0, 2.0]]
    ok = DataSource(path="f.csv", rows=(np.array([2, 3, 4]),))
    assert Demonstrations(positions=z, times=t, ids=(0,), source=ok).source.path == "f.csv"
    for rows in ((np.array([2, 3]),), (None, None)):
        with pytest.raises(DataFormatError, match=r"source\.rows"):
            Demonstrations(positions=z, times=t, ids=(0,), source=DataSource(path=None, rows=rows))
    with pytest.raises(DataFormatError, match="DataSource"):
        Demonstrations(positions=z, times=t, ids=(0,), source="f.csv")


# --------------------------------------------------------------------------- digests and caps
def _v1_csv(d: Demonstrations) -> str:
    """The CSV dbnoil 0.1 wrote: a first line with a CRC-32 of the body only."""
    body = d._csv_text().split("\n", 1)[1]
    crc = zlib.crc32(body.encode())
    return f"# dbnoil rows={d.n_samples} trajectories={len(d)} ids=int crc32={crc:08x}\n" + body


def test_files_of_the_previous_layouts_still_load(tmp_path: Path) -> None:
    """CSV with dbnoil 0.1's first line (CRC-32 of the body), NPZ of format 1 and 2 (numpy's
    savez, no manifest)."""
    d = _demos(true=True)
    (tmp_path / "v1.csv").write_text(_v1_csv(d))
    assert Demonstrations.load(tmp_path / "v1.csv") == d
    arrays = d._npz_arrays()
    arrays["format_version"] = np.array(1)
    np.savez(tmp_path / "v1.npz", **arrays)
    assert Demonstrations.load(tmp_path / "v1.npz") == d
    labelled = Demonstrations.from_arrays([np.zeros((3, 2))] * 2, dt=1.0, ids=["a", 5])
    arrays = labelled._npz_arrays()
    arrays["format_version"] = np.array(2)
    np.savez(tmp_path / "v2.npz", **arrays)
    assert Demonstrations.load(tmp_path / "v2.npz") == labelled
    np.savez(tmp_path / "v2m.npz", **arrays, manifest_utf8=np.zeros(2, dtype=np.uint8))
    with pytest.raises(DataFormatError, match="belongs to format version 3"):
        Demonstrations.load(tmp_path / "v2m.npz")


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("ids=int", "ids=str"),
        ("rows=12", "rows=13"),
        ("trajectories=3", "trajectories=4"),
        (" ids=int", " ids=int time_origin=2020-01-01T00:00:00"),
    ],
)
def test_the_csv_first_lines_own_fields_are_digested(tmp_path: Path, old: str, new: str) -> None:
    path = _demos().save(tmp_path / "d.csv")
    text = path.read_text()
    first, rest = text.split("\n", 1)
    path.write_text(first.replace(old, new, 1) + "\n" + rest)
    with pytest.raises(DataFormatError, match=r"SHA-256|truncated or altered") as info:
        Demonstrations.load(path)
    assert info.value.row == 1 and info.value.path == str(path)


@pytest.mark.parametrize("origin", ["not-a-date", "2020-13-45T00:00:00"])
def test_a_time_origin_that_is_no_date_is_refused(tmp_path: Path, origin: str) -> None:
    (tmp_path / "o.csv").write_text(
        _v1_csv(_demos()).replace(" ids=int", f" ids=int time_origin={origin}", 1)
    )
    with pytest.raises(DataFormatError, match="time_origin") as info:
        Demonstrations.load(tmp_path / "o.csv")
    assert info.value.row == 1


def _rewrite_npz(path: Path, change, *, manifest: bool) -> None:
    """Change the arrays of an NPZ file; with ``manifest`` the manifest is recomputed."""
    from dbnoil.data.files import npz_arrays_and_manifest

    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    old_manifest = arrays.pop("manifest_utf8")
    change(arrays)
    path.unlink()
    if manifest:
        members = npz_arrays_and_manifest(arrays)
    else:
        np.savez(path, **arrays, manifest_utf8=old_manifest)
        return
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members:
            zf.writestr(name, data)


def _swap(a: dict) -> None:
    a["positions"], a["true_positions"] = a["true_positions"], a["positions"]


@pytest.mark.parametrize(
    "change",
    [
        lambda a: a.pop("true_positions"),
        _swap,
        lambda a: a.update(t=a["t"] * 2),
        lambda a: a.update(positions=a["positions"].astype(np.float32)),
    ],
    ids=["true_positions removed", "swapped", "times doubled", "float32"],
)
def test_the_npz_manifest_refuses_arrays_removed_swapped_or_changed(tmp_path: Path, change):
    d = _demos(true=True)
    path = d.save(tmp_path / "d.npz")
    _rewrite_npz(path, change, manifest=False)
    with pytest.raises(DataFormatError, match="manifest") as info:
        Demonstrations.load(path)
    assert info.value.path == str(path)
    _rewrite_npz(d.save(tmp_path / "e.npz"), change, manifest=True)  # an edit on purpose
    assert isinstance(Demonstrations.load(tmp_path / "e.npz"), Demonstrations)


def test_a_small_npz_of_millions_of_rows_is_refused_at_once(tmp_path: Path) -> None:
    """16 KiB of 4 million identical int8 rows took 49 s and 646 MiB: refused from the
    .npy headers, before anything is allocated."""
    import time
    import tracemalloc

    n = 4_000_000
    path = tmp_path / "bomb.npz"
    np.savez_compressed(
        path,
        format_version=np.array(1),
        trajectory_id=np.zeros(n, dtype=np.int8),
        t=np.zeros(n, dtype=np.int8),
        positions=np.zeros((n, 2), dtype=np.int8),
    )
    assert path.stat().st_size < 64 * 2**10
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(DataFormatError, match="holds at most") as info:
            Demonstrations.load(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 5 and peak < 64 * 2**20
    assert info.value.field == "trajectory_id"


def test_npz_rows_are_grouped_without_a_python_loop(tmp_path: Path) -> None:
    """100,000 rows of 2,000 trajectories, interleaved: the same demonstrations as the
    trajectories given one by one."""
    rng = np.random.default_rng(3)
    n_traj, per = 2_000, 50
    ids = np.repeat(rng.choice(10**9, size=n_traj, replace=False), per)
    order = rng.permutation(len(ids))
    t = np.tile(np.arange(per, dtype=np.float64), n_traj)
    pos = rng.normal(size=(len(ids), 2))
    np.savez(tmp_path / "big.npz", format_version=np.array(1), trajectory_id=ids[order],
             t=t[order], positions=pos[order])  # fmt: skip
    d = Demonstrations.load(tmp_path / "big.npz")
    firsts = list(dict.fromkeys(ids[order].tolist()))
    assert d.ids == tuple(firsts) and d.lengths.tolist() == [per] * n_traj
    k = firsts.index(int(ids[0]))
    np.testing.assert_array_equal(d.positions[k], pos[:per])


def test_a_csv_header_of_many_columns_is_checked_in_linear_time(tmp_path: Path) -> None:
    import time

    cols = ["trajectory_id", "t", "x", "y"] + [f"c{i}" for i in range(60_000)]
    row = ["1", "0.0", "1.0", "2.0"] + ["0"] * 60_000
    lines = [",".join(cols)] + [",".join([*row[:1], str(k), *row[2:]]) for k in range(3)]
    (tmp_path / "wide.csv").write_text("\n".join(lines) + "\n")
    t0 = time.perf_counter()
    d = Demonstrations.load(tmp_path / "wide.csv", ignore_columns=cols[4:])
    assert time.perf_counter() - t0 < 10 and d.n_samples == 3


@pytest.mark.parametrize("cell", ["\u0661", "\uff11", "1.5\u00a0", "\u0661.5"])
def test_numbers_beyond_ascii_are_refused(tmp_path: Path, cell: str) -> None:
    """float() reads Arabic-Indic and full-width digits and strips a no-break space."""
    (tmp_path / "u.csv").write_text(
        f"trajectory_id,t,x\n1,0,0\n1,1,{cell}\n1,2,3\n", encoding="utf-8"
    )
    with pytest.raises(DataFormatError, match="beyond ASCII") as info:
        Demonstrations.load(tmp_path / "u.csv")
    assert info.value.row == 3 and info.value.field == "x"


def test_resampling_is_bounded_by_the_input_before_anything_is_made(tmp_path: Path) -> None:
    """resample=2.25e-5 on 20 tracks of 30 rows: refused at once (it took 240 s and 5 GiB)."""
    import time

    rows = ["trajectory_id,t,x,y"]
    for k in range(20):
        rows += [f"{k},{j * 1.0},{j * 0.5},{k}" for j in range(30)]
    (tmp_path / "r.csv").write_text("\n".join(rows) + "\n")
    t0 = time.perf_counter()
    with pytest.raises(DataFormatError, match="would make more than 100,000 samples from 600"):
        Demonstrations.load(tmp_path / "r.csv", resample=2.25e-5)
    assert time.perf_counter() - t0 < 5
    assert Demonstrations.load(tmp_path / "r.csv", resample=0.5).n_samples == 20 * 59
    with pytest.raises(DataFormatError, match="would make more than"):
        Demonstrations.load(tmp_path / "r.csv", resample=5e-324)


@pytest.mark.parametrize("scale", [1e-15, 1.0, 1e16])
def test_the_does_not_move_check_is_relative_to_the_positions(scale: float) -> None:
    from dbnoil.data.demonstrations import check_moves

    base = np.full((5, 2), 3.0 * scale)
    moving = base + np.arange(5.0)[:, None] * 10.0 * max(np.spacing(3.0 * scale), scale * 1e-3)
    check_moves(Demonstrations.from_arrays([moving], dt=1.0))
    with pytest.raises(DataFormatError, match="do not move"):
        check_moves(Demonstrations.from_arrays([base], dt=1.0))
    far = np.array([[1e16, 0.0], [1e16 + 20, 0.0], [1e16 + 10, 0.0]])  # a spread of 20 moves
    check_moves(Demonstrations.from_arrays([far], dt=1.0))
    jitter = base + np.array([[0.0, 0.0], [1, 0], [0, 1], [1, 1], [0, 0]]) * np.spacing(base)
    with pytest.raises(DataFormatError, match="do not move"):
        check_moves(Demonstrations.from_arrays([jitter], dt=1.0))
