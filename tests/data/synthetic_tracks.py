"""Documented synthetic stand-ins for two recorded data sets no package here ships.

No PyPI package installable here ships an AIS harbour export or recorded flights with
altitude, so the tests build files with their shape and their dirt from these generators
(every number below is a choice, stated):

* :func:`harbour_csv`: one hour of AIS fixes in New York's Upper Bay (about 40.6 N,
  74.0 W) as an export gives them: raw ``lon``/``lat`` in degrees, ISO 8601 times,
  string MMSIs (some with leading zeros), ``sog``/``cog`` columns, ``n_moving`` vessels
  crossing at 3 to 7 m/s with a fix every 20 to 40 s, ``n_moored`` vessels jittering by
  GPS noise (3 m) about a berth, one vessel with a single fix and one with two.
* :func:`flights_csv`: ``n`` climbing flights, a fix every 60 s at 230 m/s along a great
  circle, altitude 0 to 11 km in metres, and optionally one latitude sign flipped in one
  row (a 7,300 km jump in a minute at 33 N).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from dbnoil.data.cleaning import EARTH_RADIUS_M

LON0, LAT0 = -74.03, 40.65


def _offset(lon: float, lat: float, east_m: np.ndarray, north_m: np.ndarray):
    """Small east/north offsets (metres) to degrees, on the sphere's local tangent."""
    dlat = np.degrees(north_m / EARTH_RADIUS_M)
    dlon = np.degrees(east_m / (EARTH_RADIUS_M * np.cos(np.radians(lat))))
    return lon + dlon, lat + dlat


def harbour_csv(path: Path, *, n_moving: int = 12, n_moored: int = 30, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    t0 = dt.datetime(2021, 6, 1, 12, 0, 0, tzinfo=dt.timezone.utc)
    lines = ["mmsi,time,lon,lat,sog,cog"]

    def emit(mmsi: str, secs: np.ndarray, lon: np.ndarray, lat: np.ndarray) -> None:
        for s, x, y in zip(secs, lon, lat, strict=True):
            when = (t0 + dt.timedelta(seconds=float(s))).strftime("%Y-%m-%dT%H:%M:%SZ")
            lines.append(f"{mmsi},{when},{x:.6f},{y:.6f},{rng.uniform(0, 12):.1f},{rng.uniform(0, 360):.0f}")

    for k in range(n_moving):
        secs = np.cumsum(rng.uniform(20, 40, 90))
        secs = secs[secs < 3600]
        speed = rng.uniform(3, 7)
        heading = rng.uniform(0, 2 * np.pi)
        start = rng.uniform(-4000, 4000, 2)
        east = start[0] + speed * np.cos(heading) * secs + rng.normal(0, 3, secs.size)
        north = start[1] + speed * np.sin(heading) * secs + rng.normal(0, 3, secs.size)
        lon, lat = _offset(LON0, LAT0, east, north)
        emit(f"3{k:08d}", secs, lon, lat)
    for k in range(n_moored):
        secs = np.cumsum(rng.uniform(120, 240, 30))
        secs = secs[secs < 3600]
        berth = rng.uniform(-5000, 5000, 2)
        lon, lat = _offset(LON0, LAT0, berth[0] + rng.normal(0, 3, secs.size),
                           berth[1] + rng.normal(0, 3, secs.size))  # fmt: skip
        emit(f"00{k:07d}", secs, lon, lat)  # MMSIs with leading zeros
    lon, lat = _offset(LON0, LAT0, np.array([100.0]), np.array([200.0]))
    emit("366000001", np.array([10.0]), lon, lat)  # one fix
    lon, lat = _offset(LON0, LAT0, np.array([300.0, 350.0]), np.array([0.0, 10.0]))
    emit("366000002", np.array([10.0, 40.0]), lon, lat)  # two fixes
    path.write_text("\n".join(lines) + "\n")
    return path


def flights_csv(path: Path, *, n: int = 6, flip: tuple[int, int] | None = None, seed: int = 1) -> Path:
    """``flip=(flight, row)`` negates the latitude of that flight's row."""
    rng = np.random.default_rng(seed)
    lines = ["flight,t,lon,lat,alt_m"]
    for f in range(n):
        steps = 40
        secs = 60.0 * np.arange(steps)
        heading = rng.uniform(0, 2 * np.pi)
        dist = 230.0 * secs
        lon, lat = _offset(-118.4 + rng.normal(0, 0.05), 33.94 + rng.normal(0, 0.05),
                           dist * np.cos(heading), dist * np.sin(heading))  # fmt: skip
        alt = np.minimum(11000.0, 9.0 * secs)
        for i in range(steps):
            y = -lat[i] if flip == (f, i) else lat[i]
            lines.append(f"F{f:03d},{secs[i]:.0f},{lon[i]:.6f},{y:.6f},{alt[i]:.0f}")
    path.write_text("\n".join(lines) + "\n")
    return path
