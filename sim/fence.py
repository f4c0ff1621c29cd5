"""Geofence geometry from stored fence items, and the breach test.

Items (MAV_CMD_NAV_FENCE_*): polygon vertices (5001 inclusion, 5002 exclusion; param1 = vertex
count, consecutive items form one polygon), circles (5003 inclusion, 5004 exclusion; param1 =
radius m), return point (5000, ignored).  Geometry is held in the sim's ENU frame (metres).

Breach rule (ArduPilot's): the vehicle must be inside *every* inclusion zone and outside every
exclusion zone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from gcs_planner.frames import LocalFrame
from gcs_planner.units import dege7_to_deg


def point_in_polygon(x: float, y: float, ring: Sequence[tuple[float, float]]) -> bool:
    """Even-odd ray casting test (boundary counts as inside for practical purposes)."""
    inside = False
    n = len(ring)
    j = n - 1
    for i in range(n):
        xi, yi = ring[i]
        xj, yj = ring[j]
        if (yi > y) != (yj > y):
            x_cross = xi + (y - yi) * (xj - xi) / (yj - yi)
            if x < x_cross:
                inside = not inside
        j = i
    return inside


@dataclass(frozen=True)
class Zone:
    """One fence zone in ENU metres: a polygon ring or a circle."""

    inclusion: bool
    ring: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] | None = None
    radius_m: float = 0.0
    index: int = 0  # seq of the zone's first item

    def contains(self, x: float, y: float) -> bool:
        if self.center is not None:
            return math.hypot(x - self.center[0], y - self.center[1]) <= self.radius_m
        return point_in_polygon(x, y, self.ring)

    def describe(self) -> str:
        kind = "inclusion" if self.inclusion else "exclusion"
        shape = "circle" if self.center is not None else "polygon"
        return f"{kind} {shape} at item {self.index}"


class FenceGeometry:
    """All zones of an uploaded fence."""

    def __init__(self, zones: Sequence[Zone]) -> None:
        self.zones = tuple(zones)

    @classmethod
    def from_items(cls, items, frame: LocalFrame) -> FenceGeometry:
        zones: list[Zone] = []
        i = 0
        while i < len(items):
            it = items[i]
            lat, lon = dege7_to_deg(it.x), dege7_to_deg(it.y)
            if it.command in (5001, 5002):
                n = max(int(round(it.param1)), 1)
                run = items[i:i + n]
                lats = [dege7_to_deg(r.x) for r in run]
                lons = [dege7_to_deg(r.y) for r in run]
                xs, ys, _ = frame.geodetic_to_enu(lats, lons, 0.0)
                ring = tuple((float(a), float(b)) for a, b in zip(xs, ys, strict=True))
                zones.append(Zone(inclusion=it.command == 5001, ring=ring, index=it.seq))
                i += n
                continue
            if it.command in (5003, 5004):
                x, y, _ = frame.geodetic_to_enu(lat, lon, 0.0)
                zones.append(Zone(inclusion=it.command == 5003, center=(float(x), float(y)),
                                  radius_m=float(it.param1), index=it.seq))
            i += 1
        return cls(zones)

    def __bool__(self) -> bool:
        return bool(self.zones)

    def breaches(self, x_m: float, y_m: float) -> list[Zone]:
        """Zones the ENU point violates (empty list = inside the fence)."""
        bad = []
        for z in self.zones:
            inside = z.contains(x_m, y_m)
            if inside != z.inclusion:
                bad.append(z)
        return bad
