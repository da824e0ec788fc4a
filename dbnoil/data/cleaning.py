"""Recorded tracks as tracking tools clean them: geographic coordinates, jumps, motionless tracks.

* :class:`LocalProjection` turns longitude/latitude (degrees) into a local metric frame
  (metres): the azimuthal equidistant projection of a sphere of radius
  :data:`EARTH_RADIUS_M` about the data's centre. Distances and bearings from the
  centre are exact on that sphere; elsewhere a distance is off by at most
  ``1 - sin(c) / c`` of itself for points ``c`` radians from the centre (0.1 % at
  870 km, 1 % at 1,570 km): well below a harbour's or a flight's measurement noise, and
  about 1 % across a hurricane basin. The projection is recorded
  (:meth:`LocalProjection.to_dict`) so that results map back
  (:meth:`LocalProjection.inverse`).
* :func:`degrees_hint` says when position columns look like degrees that were not
  declared as such (by their names, or by values that all lie within longitude and
  latitude ranges while spanning only a few units).
* :func:`find_jumps` finds the steps of a track whose speed is far above both the
  track's and the data's median speed (:data:`JUMP_FACTOR` times; a latitude sign flip
  in one row of a flight is a jump of thousands of km in a minute).
* :func:`barely_moving` finds the tracks whose extent is a tiny fraction of the data's
  (moored vessels): :data:`MOTIONLESS_FRACTION`.

The loaders (:meth:`Demonstrations.load <dbnoil.data.demonstrations.Demonstrations.load>`
and :meth:`~dbnoil.data.demonstrations.Demonstrations.from_dataframe`) call these with
their ``coordinates``, ``jumps`` and ``min_speed`` options and report what they did.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dbnoil.errors import ConfigError

__all__ = [
    "EARTH_RADIUS_M",
    "JUMP_FACTOR",
    "MOTIONLESS_FRACTION",
    "Coordinates",
    "JumpAction",
    "LocalProjection",
    "TrackCleaning",
    "barely_moving",
    "degrees_hint",
    "find_jumps",
]

#: The mean Earth radius (IUGG), metres: the sphere of :class:`LocalProjection`.
EARTH_RADIUS_M = 6_371_008.8

#: A step is a jump when its speed exceeds this many times both the track's median step
#: speed and the data's (over the steps that move at all).
JUMP_FACTOR = 20.0

#: A track "barely moves" when its bounding box's diagonal is under this fraction of the
#: data's.
MOTIONLESS_FRACTION = 0.01

#: ``"xy"``: positions in a metric frame already; ``"lonlat"``: the first two position
#: columns are longitude and latitude in degrees (a third, if any, is kept as it is).
Coordinates = Literal["xy", "lonlat"]

#: What the loaders do with a jump: warn only, split the track there, or drop the track.
JumpAction = Literal["warn", "split", "drop"]

_LON_NAMES = {"lon", "long", "lng", "longitude", "x_lon", "lon_deg", "longitude_deg"}
_LAT_NAMES = {"lat", "latitude", "y_lat", "lat_deg", "latitude_deg"}


@dataclass(frozen=True)
class LocalProjection:
    """The azimuthal equidistant projection of a sphere about ``(lon0, lat0)``, in metres.

    ``x`` points east and ``y`` north at the centre; a point ``c`` radians of arc from the
    centre at bearing ``theta`` lands at ``radius * c * (sin theta, cos theta)``.

    Attributes
    ----------
    lon0, lat0 : float
        The centre, degrees (longitude in ``[-180, 180)``, latitude in ``[-90, 90]``).
    radius : float
        The sphere's radius, metres.

    Examples
    --------
    >>> p = LocalProjection(lon0=-74.0, lat0=40.6)
    >>> x, y = p.forward([-74.0, -73.0], [41.6, 40.6])
    >>> [round(float(v) / 1000, 2) for v in (x[0], y[0], x[1], y[1])]  # km
    [0.0, 111.2, 84.43, 0.48]
    >>> lon, lat = p.inverse(x, y)
    >>> bool(np.allclose(lon, [-74.0, -73.0]) and np.allclose(lat, [41.6, 40.6]))
    True
    """

    lon0: float
    lat0: float
    radius: float = EARTH_RADIUS_M

    def __post_init__(self) -> None:
        for name, lo, hi in (("lon0", -180.0, 180.0), ("lat0", -90.0, 90.0)):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not lo <= float(v) <= hi:
                raise ConfigError(f"{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if not isinstance(self.radius, (int, float)) or not 0 < self.radius < math.inf:
            raise ConfigError(f"radius must be a positive number, got {self.radius!r}")

    @classmethod
    def about(cls, lon: Any, lat: Any) -> LocalProjection:
        """The projection about the middle of the points' longitude and latitude ranges
        (a range across the antimeridian is taken the short way round)."""
        lon = np.asarray(lon, dtype=np.float64).ravel()
        lat = np.asarray(lat, dtype=np.float64).ravel()
        wrapped = (lon + 180.0) % 360.0 - 180.0
        lo, hi = float(wrapped.min()), float(wrapped.max())
        if hi - lo > 180.0:  # across the antimeridian: shift the western half by 360
            shifted = np.where(wrapped < 0, wrapped + 360.0, wrapped)
            mid = 0.5 * (float(shifted.min()) + float(shifted.max()))
            mid = (mid + 180.0) % 360.0 - 180.0
        else:
            mid = 0.5 * (lo + hi)
        return cls(lon0=float(mid), lat0=0.5 * (float(lat.min()) + float(lat.max())))

    def forward(self, lon: Any, lat: Any) -> tuple[np.ndarray, np.ndarray]:
        """Degrees -> metres ``(x, y)`` (arrays of the inputs' broadcast shape)."""
        lam = np.radians(np.asarray(lon, dtype=np.float64) - self.lon0)
        phi = np.radians(np.asarray(lat, dtype=np.float64))
        phi0 = math.radians(self.lat0)
        cos_c = math.sin(phi0) * np.sin(phi) + math.cos(phi0) * np.cos(phi) * np.cos(lam)
        c = np.arccos(np.clip(cos_c, -1.0, 1.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.where(c > 1e-12, c / np.sin(c), 1.0)
        x = self.radius * k * np.cos(phi) * np.sin(lam)
        y = self.radius * k * (
            math.cos(phi0) * np.sin(phi) - math.sin(phi0) * np.cos(phi) * np.cos(lam)
        )
        return x, y

    def inverse(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Metres -> degrees ``(lon, lat)``, longitudes in ``[-180, 180)``."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        rho = np.hypot(x, y)
        c = rho / self.radius
        phi0 = math.radians(self.lat0)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(rho > 0, y * np.sin(c) / rho, 0.0)
        phi = np.arcsin(np.clip(np.cos(c) * math.sin(phi0) + ratio * math.cos(phi0), -1.0, 1.0))
        lam = np.arctan2(
            x * np.sin(c), rho * math.cos(phi0) * np.cos(c) - y * math.sin(phi0) * np.sin(c)
        )
        lon = (np.degrees(lam) + self.lon0 + 180.0) % 360.0 - 180.0
        return lon, np.degrees(phi)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"kind": "azimuthal_equidistant", "lon0", "lat0", "radius_m",
        "units": "m"}`` (what an expert records in ``metadata["projection"]``)."""
        return {
            "kind": "azimuthal_equidistant",
            "lon0": self.lon0,
            "lat0": self.lat0,
            "radius_m": self.radius,
            "units": "m",
        }

    @classmethod
    def from_dict(cls, data: Any) -> LocalProjection:
        """The projection :meth:`to_dict` wrote (a ConfigError for anything else)."""
        if not isinstance(data, dict) or data.get("kind") != "azimuthal_equidistant":
            raise ConfigError(f"not a recorded azimuthal equidistant projection: {data!r}")
        try:
            return cls(float(data["lon0"]), float(data["lat0"]), float(data["radius_m"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"invalid recorded projection {data!r}: {exc}") from None


def degrees_hint(columns: Sequence[str], z: np.ndarray, median_speed: float) -> str | None:
    """Why positions given as planar coordinates look like longitude/latitude, or None.

    By the columns' names (``lon``, ``longitude``, ``lat``, ...), or, with two or more
    coordinates, by values that all lie in ``[-180, 180] x [-90, 90]``, span under 10
    units on both axes, and move at a median speed (``median_speed``, units per second,
    :func:`data_median_speed`) under 0.01 units/s: a ship at 5 m/s moves 5e-5 degrees a
    second, an airliner 2e-3; metres of anything that moves are far faster.

    >>> degrees_hint(["lon", "lat"], np.zeros((3, 2)), 1.0)
    "column(s) ['lon', 'lat'] are named like longitude/latitude"
    >>> z = np.array([[-74.02, 40.61], [-74.01, 40.62], [-73.99, 40.60]])
    >>> degrees_hint(["x", "y"], z, 5e-5) is not None, degrees_hint(["x", "y"], z, 5.0)
    (True, None)
    """
    names = [c.strip().lower() for c in columns]
    named = [c for c, n in zip(columns, names, strict=True) if n in _LON_NAMES | _LAT_NAMES]
    if named:
        return f"column(s) {named} are named like longitude/latitude"
    if z.ndim != 2 or z.shape[1] < 2 or z.shape[0] == 0 or not 0 < median_speed < 0.01:
        return None
    x, y = z[:, 0], z[:, 1]
    in_range = np.all(np.abs(x) <= 180.0) and np.all(np.abs(y) <= 90.0)
    spans = np.ptp(z[:, :2], axis=0)
    if in_range and np.all(spans < 10.0):
        return (
            f"the values of {list(columns[:2])} all lie within longitude/latitude ranges, "
            f"span only {spans[0]:.3g} x {spans[1]:.3g} units and move at a median "
            f"{median_speed:.2g} units/s"
        )
    return None


def _step_speeds(t: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(z, axis=0), axis=1) / np.diff(t)


def data_median_speed(tracks: Sequence[tuple[np.ndarray, np.ndarray]]) -> float:
    """The median speed over every step of ``(times, positions)`` tracks that moves at all
    (0 when none does)."""
    speeds = [_step_speeds(t, z) for t, z in tracks if len(t) >= 2]
    allv = np.concatenate(speeds) if speeds else np.zeros(0)
    moving = allv[allv > 0]
    return float(np.median(moving)) if moving.size else 0.0


def find_jumps(
    t: np.ndarray, z: np.ndarray, data_median: float, factor: float = JUMP_FACTOR
) -> np.ndarray:
    """Indices ``i`` of the steps ``i -> i + 1`` of one track that are jumps.

    A step is a jump when its speed exceeds ``factor`` times both the track's median step
    speed (over its moving steps) and ``data_median`` (:func:`data_median_speed`), so that
    neither a fast track among slow ones nor a slow track's jitter is flagged.

    Examples
    --------
    >>> t = np.arange(6.0) * 60
    >>> z = np.array([[0, 0], [200, 0], [400, 0], [400, 7.3e6], [600, 0], [800, 0]])
    >>> find_jumps(t, z, data_median=250 / 60).tolist()
    [2, 3]
    """
    if len(t) < 2:
        return np.zeros(0, dtype=np.int64)
    v = _step_speeds(t, z)
    moving = v[v > 0]
    own = float(np.median(moving)) if moving.size else 0.0
    limit = factor * max(own, data_median)
    if limit <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(v > limit).astype(np.int64)


def barely_moving(
    extents: Sequence[float], data_extent: float, fraction: float = MOTIONLESS_FRACTION
) -> np.ndarray:
    """Which tracks' extents (bounding-box diagonals) are under ``fraction`` of the data's.

    >>> barely_moving([5.0, 8000.0, 20.0], data_extent=10_000.0).tolist()
    [True, False, True]
    """
    e = np.asarray(extents, dtype=np.float64)
    return e < fraction * float(data_extent)


def check_jump_action(value: Any) -> JumpAction:
    """``value`` as a :data:`JumpAction`, else a ConfigError naming the choices."""
    if value not in ("warn", "split", "drop"):
        raise ConfigError(f"jumps must be 'warn', 'split' or 'drop', got {value!r}")
    return value


def check_coordinates(value: Any) -> Coordinates:
    """``value`` as :data:`Coordinates`, else a ConfigError naming the choices."""
    if value not in ("xy", "lonlat"):
        raise ConfigError(f"coordinates must be 'xy' or 'lonlat', got {value!r}")
    return value


@dataclass(frozen=True)
class TrackCleaning:
    """The loaders' cleaning options, in one value (:func:`dbnoil.data.tracks` applies them).

    Attributes
    ----------
    coordinates : str
        ``"xy"`` or ``"lonlat"`` (:data:`Coordinates`).
    jumps : str
        ``"warn"``, ``"split"`` or ``"drop"`` (:data:`JumpAction`).
    jump_factor : float
        :func:`find_jumps`'s ``factor``.
    min_speed : float or None
        Drop tracks whose median step speed (over the fixes as recorded, in the
        positions' units per second, metres with ``"lonlat"``) is below it.
    ids : str
        ``"as_spelled"``: ids are compared as the file spells them (``007`` and ``7``
        differ); ``"numeric"``: integer spellings are read as numbers (they merge).
    projection : LocalProjection or None
        With ``"lonlat"``: the projection to use (an expert's recorded one, so that new
        tracks land in its frame); None: one about the data's own centre.
    """

    coordinates: Coordinates = "xy"
    jumps: JumpAction = "warn"
    jump_factor: float = JUMP_FACTOR
    min_speed: float | None = None
    ids: Literal["as_spelled", "numeric"] = "as_spelled"
    projection: LocalProjection | None = None

    def __post_init__(self) -> None:
        check_coordinates(self.coordinates)
        if self.projection is not None:
            if not isinstance(self.projection, LocalProjection):
                object.__setattr__(self, "projection", LocalProjection.from_dict(self.projection))
            if self.coordinates != "lonlat":
                raise ConfigError("a projection goes with coordinates='lonlat'")
        check_jump_action(self.jumps)
        for name, value in (("jump_factor", self.jump_factor), ("min_speed", self.min_speed)):
            if value is None and name == "min_speed":
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not 0 <= float(value) < math.inf
                or (name == "jump_factor" and float(value) <= 1)
            ):
                bound = "> 1" if name == "jump_factor" else ">= 0"
                raise ConfigError(f"{name} must be a finite number {bound}, got {value!r}")
        if self.ids not in ("as_spelled", "numeric"):
            raise ConfigError(f"ids must be 'as_spelled' or 'numeric', got {self.ids!r}")
