"""Frames: geodetic WGS84 ↔ local ENU, ENU ↔ NED, yaw ↔ compass heading.

The local frame's horizontal plane is the azimuthal equidistant projection centred on the origin
(pyproj ``aeqd`` on the WGS84 ellipsoid, the projection PX4 uses for its local frame): one exact,
invertible lat/lon ↔ (x, y) conversion used everywhere (obstacles, seed, trajectory, mission,
fence, geojson, kml), so a point converted to metres and back lands where it was, however far
from the origin.  (A topocentric frame with the height dropped moves a point 100 km from the
origin by 12 m on the way back.)  Distances from the origin are exact; the scale error elsewhere
is about (d / R)² / 6: 1e-5 at 50 km.  ``z`` is the height above the origin's height.

Conventions inside the package: ENU — x east, y north, z up, metres; heading counter-clockwise
from +x (east), radians.  NED and compass headings (clockwise from north, degrees) exist only at
the MAVLink edge.  Conversions are named ``source_to_target``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import Transformer

from gcs_planner.errors import ConfigError


def _check_lat_lon(lat_deg: float, lon_deg: float, what: str) -> None:
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ConfigError(f"{what}: latitude must be within [-90, 90] degrees, got {lat_deg!r}")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise ConfigError(f"{what}: longitude must be within [-180, 180] degrees, got {lon_deg!r}")


@dataclass(frozen=True)
class GeoPoint:
    """A WGS84 position: latitude/longitude in degrees, altitude in metres above the ellipsoid/MSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        _check_lat_lon(self.lat_deg, self.lon_deg, "GeoPoint")
        if not math.isfinite(self.alt_m):
            raise ConfigError(f"GeoPoint: alt_m must be finite, got {self.alt_m!r}")


@dataclass(frozen=True)
class LocalFrame:
    """East-North-Up frame anchored at an origin (built once, reused): x east, y north by the
    azimuthal equidistant projection centred on the origin, z up (height above the origin's).

    Parameters
    ----------
    origin_lat_deg, origin_lon_deg : float
        Origin of the frame, WGS84 degrees.
    origin_alt_m : float
        Ellipsoidal height of the origin, metres (0 is fine for a flat city map).
    """

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float = 0.0
    _to_enu: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_lat_lon(self.origin_lat_deg, self.origin_lon_deg, "LocalFrame origin")
        if not math.isfinite(self.origin_alt_m):
            raise ConfigError(f"LocalFrame origin: alt must be finite, got {self.origin_alt_m!r}")
        pipeline = (
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=aeqd +ellps=WGS84 +lat_0={self.origin_lat_deg!r} "
            f"+lon_0={self.origin_lon_deg!r} +x_0=0 +y_0=0"
        )
        object.__setattr__(self, "_to_enu", Transformer.from_pipeline(pipeline))

    @property
    def origin(self) -> GeoPoint:
        """The origin as a :class:`GeoPoint`."""
        return GeoPoint(self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)

    def geodetic_to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike = 0.0
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """WGS84 (degrees, metres) → ENU metres; arrays broadcast, scalars give 0-d arrays."""
        lat, lon, alt = np.broadcast_arrays(
            np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(alt_m, float)
        )
        e, n = self._to_enu.transform(lon, lat)
        return (np.asarray(e, float), np.asarray(n, float),
                np.asarray(alt - self.origin_alt_m, float))

    def enu_to_geodetic(
        self, x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike = 0.0
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """ENU metres → WGS84 (lat_deg, lon_deg, alt_m)."""
        x, y, z = np.broadcast_arrays(
            np.asarray(x_m, float), np.asarray(y_m, float), np.asarray(z_m, float)
        )
        lon, lat = self._to_enu.transform(x, y, direction="INVERSE")
        return (np.asarray(lat, float), np.asarray(lon, float),
                np.asarray(z + self.origin_alt_m, float))

    def point_to_enu(self, point: GeoPoint) -> tuple[float, float, float]:
        """One :class:`GeoPoint` → ENU (x_m, y_m, z_m) floats."""
        e, n, u = self.geodetic_to_enu(point.lat_deg, point.lon_deg, point.alt_m)
        return float(e), float(n), float(u)

    def enu_to_point(self, x_m: float, y_m: float, z_m: float = 0.0) -> GeoPoint:
        """ENU metres → :class:`GeoPoint`."""
        lat, lon, alt = self.enu_to_geodetic(x_m, y_m, z_m)
        return GeoPoint(float(lat), float(lon), float(alt))

    @classmethod
    def with_enu_origin_at(
        cls, lat_deg: float, lon_deg: float, x_m: float, y_m: float
    ) -> LocalFrame:
        """A frame whose ENU point (x_m, y_m) lies at (lat_deg, lon_deg).

        Used to put a map area's south-west corner at the origin when only a reference point
        inside it is known.
        """
        probe = cls(lat_deg, lon_deg)
        lat0, lon0, _ = probe.enu_to_geodetic(-x_m, -y_m, 0.0)
        return cls(float(lat0), float(lon0))


def enu_to_ned(x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    """ENU (east, north, up) → NED (north, east, down)."""
    x, y, z = (np.asarray(v, float) for v in (x_m, y_m, z_m))
    return y, x, -z


def ned_to_enu(n_m: ArrayLike, e_m: ArrayLike, d_m: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    """NED (north, east, down) → ENU (east, north, up)."""
    n, e, d = (np.asarray(v, float) for v in (n_m, e_m, d_m))
    return e, n, -d


def enu_yaw_to_ned_yaw(yaw_enu_rad: ArrayLike) -> NDArray:
    """ENU heading (CCW from east, rad) → NED yaw (CW from north, rad), wrapped to (-π, π]."""
    return wrap_angle_rad(np.pi / 2 - np.asarray(yaw_enu_rad, float))


def ned_yaw_to_enu_yaw(yaw_ned_rad: ArrayLike) -> NDArray:
    """NED yaw (CW from north, rad) → ENU heading (CCW from east, rad), wrapped to (-π, π]."""
    return wrap_angle_rad(np.pi / 2 - np.asarray(yaw_ned_rad, float))


def enu_yaw_to_compass_deg(yaw_enu_rad: ArrayLike) -> NDArray:
    """ENU heading (rad) → compass heading in degrees [0, 360), clockwise from north."""
    return np.mod(np.degrees(np.pi / 2 - np.asarray(yaw_enu_rad, float)), 360.0)


def compass_deg_to_enu_yaw(heading_deg: ArrayLike) -> NDArray:
    """Compass heading (deg, CW from north) → ENU heading (rad), wrapped to (-π, π]."""
    return wrap_angle_rad(np.pi / 2 - np.radians(np.asarray(heading_deg, float)))


def wrap_angle_rad(angle_rad: ArrayLike) -> NDArray:
    """Wrap to (-π, π]."""
    a = np.asarray(angle_rad, float)
    wrapped = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(wrapped <= -np.pi, wrapped + 2 * np.pi, wrapped)
