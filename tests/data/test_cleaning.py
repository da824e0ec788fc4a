"""Recorded tracks cleaned as tracking tools do: projection, short, jumping, moored, ids."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbnoil.data.cleaning import EARTH_RADIUS_M, LocalProjection, TrackCleaning, find_jumps
from dbnoil.data.demonstrations import Demonstrations, DemonstrationsWarning
from dbnoil.errors import ConfigError, DataFormatError
from tests.data.synthetic_tracks import flights_csv, harbour_csv


def haversine(lon1, lat1, lon2, lat2, r=EARTH_RADIUS_M) -> float:
    p1, p2, dl = math.radians(lat1), math.radians(lat2), math.radians(lon2 - lon1)
    a = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(math.sqrt(a))


@settings(max_examples=60, deadline=None)
@given(
    lon0=st.floats(-179.0, 179.0),
    lat0=st.floats(-80.0, 80.0),
    dlon=st.floats(-20.0, 20.0),
    dlat=st.floats(-9.0, 9.0),
)
def test_distances_from_the_centre_are_great_circle_distances(lon0, lat0, dlon, dlat) -> None:
    p = LocalProjection(lon0, lat0)
    lon, lat = lon0 + dlon, max(-89.0, min(89.0, lat0 + dlat))
    x, y = p.forward(lon, lat)
    assert math.isclose(math.hypot(x, y), haversine(lon0, lat0, lon, lat), rel_tol=1e-9, abs_tol=1e-6)
    back_lon, back_lat = p.inverse(x, y)
    assert math.isclose(float(back_lat), lat, abs_tol=1e-9)
    assert math.isclose((float(back_lon) - lon + 180) % 360 - 180, 0.0, abs_tol=1e-9)


def test_the_projection_is_east_north_and_centred_across_the_antimeridian() -> None:
    p = LocalProjection(10.0, 0.0)
    x, y = p.forward(11.0, 0.0)
    assert x > 0 and abs(y) < 1e-6  # east
    x, y = p.forward(10.0, 1.0)
    assert abs(x) < 1e-6 and y > 0  # north
    q = LocalProjection.about([179.0, -179.0, 178.5], [0.0, 1.0, 2.0])
    assert q.lon0 in (-179.75, 179.75) or math.isclose(abs(q.lon0), 179.75)
    assert LocalProjection.from_dict(p.to_dict()) == p
    with pytest.raises(ConfigError):
        LocalProjection(200.0, 0.0)


def test_the_harbour_export_loads_with_lonlat_and_says_what_it_dropped(tmp_path) -> None:
    path = harbour_csv(tmp_path / "harbour.csv")
    options = dict(id_column="mmsi", time_column="time", position_columns="lon,lat",
                   ignore_columns="sog,cog", resample=60.0)  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DemonstrationsWarning)
        d = Demonstrations.load(path, coordinates="lonlat", **options)
    said = " | ".join(str(w.message) for w in caught)
    assert "dropped 2 track(s) with fewer than 3 distinct rows: '366000001', '366000002'" in said
    assert "30 of 42 tracks barely move" in said and "min_speed" in said
    assert d.report.projection["kind"] == "azimuthal_equidistant"
    assert abs(d.report.projection["lat0"] - 40.65) < 0.1
    # metres: the data span kilometres, and the moving vessels' speeds are 3 to 7 m/s
    lo, hi = d.bounds
    assert 3000 < float(np.max(hi - lo)) < 30000
    # ids as the file spells them: the moored vessels keep their leading zeros
    assert "000000007" in d.ids and all(isinstance(i, str) for i in d.ids)
    with pytest.warns(DemonstrationsWarning, match=r"dropped 30 of 42 track\(s\) whose median"):
        moving = Demonstrations.load(path, coordinates="lonlat", min_speed=1.0, **options)
    assert len(moving) == 12 and moving.report.motionless[0] == "000000000"
    speeds = np.concatenate([np.linalg.norm(np.diff(z, axis=0), axis=1) / 60 for z in moving.positions])
    assert 2.5 < float(np.median(speeds)) < 7.5
    # without the option, degrees are named as such
    with pytest.warns(DemonstrationsWarning, match="look like degrees"):
        Demonstrations.load(path, **options)


def test_a_flipped_latitude_is_reported_and_can_be_split_or_dropped(tmp_path) -> None:
    clean = flights_csv(tmp_path / "clean.csv")
    opts = dict(id_column="flight", position_columns="lon,lat,alt_m", coordinates="lonlat")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DemonstrationsWarning)
        d = Demonstrations.load(clean, **opts)  # no jump in clean flights
    assert d.dim == 3 and d.report.jumps == ()
    dirty = flights_csv(tmp_path / "dirty.csv", flip=(2, 17))
    with pytest.warns(DemonstrationsWarning, match=r"1 track\(s\) jump .* 'F002' at row 99 "):
        kept = Demonstrations.load(dirty, **opts)
    assert kept.report.jumps == ("F002",) and len(kept) == 6
    with pytest.warns(DemonstrationsWarning, match="split there"):
        split = Demonstrations.load(dirty, jumps="split", **opts)
    assert "F002#1" in split.ids and "F002#3" in split.ids and "F002" not in split.ids
    assert max(float(np.ptp(z[:, 1])) for z in split.positions) < 1e6  # the flip is gone
    with pytest.warns(DemonstrationsWarning, match="dropped"):
        dropped = Demonstrations.load(dirty, jumps="drop", **opts)
    assert "F002" not in dropped.ids and len(dropped) == 5


def test_find_jumps_needs_both_the_track_and_the_data_to_be_slower() -> None:
    t = np.arange(6.0)
    x = np.array([0.0, 1, 2, 3, 1003, 1004])  # steps 1, 1, 1, 1000, 1
    z = np.column_stack([x, np.zeros(6)])
    assert find_jumps(t, z, data_median=1.0).tolist() == [3]
    assert find_jumps(t, z, data_median=100.0).size == 0  # the data move that fast
    fast = np.column_stack([np.arange(6.0) * 100, np.zeros(6)])
    assert find_jumps(t, fast, data_median=1.0).size == 0  # a fast track among slow ones
    # brute force: exactly the steps above factor times max(own median, data median)
    rng = np.random.default_rng(5)
    for _ in range(50):
        z = np.cumsum(rng.exponential(1.0, (12, 2)) * rng.choice([1, 1, 1, 60], (12, 1)), axis=0)
        v = np.linalg.norm(np.diff(z, axis=0), axis=1)
        want = np.flatnonzero(v > 20 * max(np.median(v), 0.5))
        assert find_jumps(np.arange(12.0), z, data_median=0.5).tolist() == want.tolist()


def test_ids_are_compared_as_spelled_unless_asked(tmp_path) -> None:
    path = tmp_path / "ids.csv"
    path.write_text("id,t,x,y\n007,0,0,0\n007,1,1,0\n007,2,2,0\n7,10,5,5\n7,11,6,5\n7,12,7,5\n")
    d = Demonstrations.load(path, id_column="id")
    assert d.ids == ("007", "7")
    merged = Demonstrations.load(path, id_column="id", ids="numeric")
    assert merged.ids == (7,) and len(merged.positions[0]) == 6
    plain = tmp_path / "plain.csv"
    plain.write_text("id,t,x,y\n1,0,0,0\n1,1,1,0\n1,2,2,0\n")
    assert Demonstrations.load(plain, id_column="id").ids == (1,)  # integers stay integers


def test_bad_cleaning_options_are_config_errors(tmp_path) -> None:
    for bad in ({"jumps": "fix"}, {"coordinates": "utm"}, {"min_speed": -1.0},
                {"jump_factor": 1.0}, {"ids": "int"}):  # fmt: skip
        with pytest.raises(ConfigError):
            TrackCleaning(**bad)
    path = tmp_path / "deg.csv"
    path.write_text("id,t,lon,lat\n1,0,0,95\n1,1,0,0\n1,2,0,1\n")
    with pytest.raises(DataFormatError, match="latitude") as info:
        Demonstrations.load(path, id_column="id", position_columns="lon,lat", coordinates="lonlat")
    assert info.value.row == 2 and info.value.field == "lat"


def test_a_given_projection_puts_new_tracks_in_that_frame(tmp_path) -> None:
    path = tmp_path / "two.csv"
    path.write_text("id,t,lon,lat\na,0,-74.0,40.6\na,60,-73.99,40.61\na,120,-73.98,40.62\n")
    frame = LocalProjection(-73.5, 41.0)
    d = Demonstrations.load(path, id_column="id", position_columns="lon,lat",
                            coordinates="lonlat", projection=frame.to_dict())  # fmt: skip
    x, y = frame.forward([-74.0, -73.99, -73.98], [40.6, 40.61, 40.62])
    np.testing.assert_allclose(d.positions[0], np.column_stack([x, y]), rtol=0, atol=1e-6)
    assert d.report.projection == frame.to_dict()
    own = Demonstrations.load(path, id_column="id", position_columns="lon,lat", coordinates="lonlat")
    assert not np.allclose(own.positions[0], d.positions[0])  # another centre, another frame
    with pytest.raises(ConfigError, match="lonlat"):
        TrackCleaning(projection=frame)
