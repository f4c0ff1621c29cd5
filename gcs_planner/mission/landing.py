"""The landing rule: a NAV_LAND end descends below the roofs, so it is checked against every
building footprint of the map (any height), not only the obstacles of the cruise altitude.

* Copter (ArduCopter and PX4 multicopter): NAV_LAND descends vertically at the land point; the
  point must keep ``clearance_m`` from every footprint.
* Plane (ArduPlane and PX4 fixed wing): NAV_LAND is a straight-in approach from the previous
  waypoint, then the flare, touchdown and a rollout on the same heading.  ArduPlane
  (``libraries/AP_Landing/AP_Landing_Slope.cpp``) glides on the slope from the previous
  waypoint's altitude to the land point, aims through the land point at a point 500 m past it,
  and keeps its navigation target 200 m ahead on the previous-waypoint → land-point bearing
  ("prevents sudden turns if we overshoot the landing point"; the flare starts at
  ``LAND_FLARE_ALT`` / ``LAND_FLARE_SEC``, at the latest once past the land point); PX4 takes the
  approach direction from the previous waypoint too (glide slope ``FW_LND_ANG``, flare at
  ``FW_LND_FLALT``).  The approach line and a rollout of ``rollout_m`` beyond the land point
  must keep ``clearance_m`` from every footprint (the whole approach is checked: where on it the
  descent passes below a roof depends on the slope and the wind, so none of it is assumed high).

The rollout default :data:`LANDING_ROLLOUT_M` (100 m) is a choice, not a firmware value: neither
firmware stops at the land point; a small fixed wing floats past it in the flare (10-20 m/s for
a few seconds) and rolls without brakes.  About twice the small fixed-wing profile's 49 m turn
radius, it is the distance the plane keeps going straight after touchdown; a longer one can be
given (:func:`check_landing`'s ``rollout_m``).

One rule, one function (:func:`check_landing`): :func:`gcs_planner.mission.build_mission` applies
it to every NAV_LAND it writes, and the plan pipeline calls it for the land point before planning
(a copter learns at once that its goal is on a roof).  A blocked landing raises
:class:`~gcs_planner.errors.LandingBlocked` (exit 3): no mission and no plan files are
written.  The plan pipeline's clearance is the plan's: the seed's clearance radius plus the
safety margin, as for the endpoints (:func:`gcs_planner.service.outputs.landing_clearance_m`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from gcs_planner.errors import LandingBlocked
from gcs_planner.mission.items import VehicleKind

#: Rollout checked beyond a plane's land point, metres (module docstring).
LANDING_ROLLOUT_M = 100.0

#: What to do instead, in every refusal.
ALTERNATIVE = "use --end-action rtl or loiter (the API's options.end_action), or another goal"


@dataclass(frozen=True)
class GroundFootprints:
    """Every building footprint a landing must clear (ENU metres), and how to name each.

    ``label(i)`` names footprint ``i`` in messages (building name, feature index, height)."""

    polygons: np.ndarray
    label: Callable[[int], str] = field(default=lambda i: f"obstacle {i}")
    _tree: list = field(default_factory=list, init=False, compare=False, repr=False)

    @property
    def tree(self) -> shapely.STRtree:
        if not self._tree:
            self._tree.append(shapely.STRtree(self.polygons))
        return self._tree[0]

    @classmethod
    def of(cls, polygons: Sequence, heights_m: Sequence[float] | None = None
           ) -> GroundFootprints:
        """Plain polygons (e.g. the obstacles), named by index (and height when known)."""
        arr = np.asarray(list(polygons), dtype=object).reshape(-1)

        def label(i: int) -> str:
            h = None if heights_m is None else float(heights_m[i])
            return f"obstacle {i}" + ("" if h is None or math.isnan(h) else f" (height {h:.0f} m)")
        return cls(arr, label)

    @classmethod
    def from_city(cls, city, frame, level_height_m: float) -> GroundFootprints:
        """Every building of the loaded map (the obstacle map keeps only the tall ones)."""
        from gcs_planner.maps.area import footprints_enu
        from gcs_planner.maps.endpoints import _building_label

        buildings = city.buildings

        def label(i: int) -> str:
            b = buildings[i]
            return _building_label(b, b.height.resolve_m(level_height_m))
        return cls(np.asarray(footprints_enu(city, frame), dtype=object).reshape(-1), label)


def check_landing(vehicle: VehicleKind, land_xy, footprints: GroundFootprints, *,
                  clearance_m: float, approach_from_xy=None, rollout_m: float = LANDING_ROLLOUT_M,
                  frame=None) -> str:
    """Refuse a landing that comes within ``clearance_m`` of a footprint; return a note.

    ``approach_from_xy`` (planes): the previous waypoint; without it only the land point is
    checked (the pipeline's early check; the mission's check gives it).  Raises
    :class:`LandingBlocked` naming the part (descent, approach, rollout), the footprint, the
    distance and the alternative end actions."""
    vehicle = VehicleKind(vehicle)
    land = np.asarray(land_xy, float)
    parts: list[tuple[str, object]] = [("descent at the land point" if vehicle is
                                        VehicleKind.COPTER else "touchdown point", Point(land))]
    if vehicle is VehicleKind.PLANE and approach_from_xy is not None:
        a = np.asarray(approach_from_xy, float)
        d = land - a
        n = float(np.hypot(*d))
        if n > 1e-9:
            end = land + d / n * float(rollout_m)
            parts = [("straight-in approach from the last waypoint", LineString([a, land])),
                     *parts, (f"rollout ({rollout_m:.0f} m beyond the land point)",
                              LineString([land, end]))]
        else:  # no approach direction: the rollout may go any way
            parts.append((f"rollout (within {rollout_m:.0f} m of the land point)",
                          Point(land).buffer(float(rollout_m), quad_segs=16)))
    where = _where(frame, land)
    worst = None
    if len(footprints.polygons):
        for what, geom in parts:
            near = footprints.tree.query(geom, predicate="dwithin", distance=float(clearance_m))
            if not len(near):
                continue
            dist = shapely.distance(geom, footprints.polygons[near])
            k = int(np.argmin(dist))
            if worst is None or float(dist[k]) < worst[2]:
                worst = (what, int(near[k]), float(dist[k]))
    if worst is not None and worst[2] < clearance_m:
        what, i, d = worst
        kind = "copter" if vehicle is VehicleKind.COPTER else "plane"
        point = what.startswith(("descent", "touchdown"))
        how = (f"{'is inside' if point else 'crosses'} {footprints.label(i)}" if d <= 0 else
               f"{'is' if point else 'passes'} {d:.2f} m from {footprints.label(i)}")
        raise LandingBlocked(
            f"--end-action land: the {kind}'s {what} {how}; NAV_LAND at the goal {where} "
            f"descends below the roofs, so a landing keeps {clearance_m:.2f} m from every "
            f"building of the map, whatever its height; {ALTERNATIVE}",
            building=footprints.label(i), distance_m=d)
    checked = ", ".join(w for w, _ in parts)
    return (f"land: {checked} keep {clearance_m:.2f} m from every building footprint of the "
            f"map (any height)")


def _where(frame, xy) -> str:
    if frame is None:
        return f"(local {xy[0]:.1f} m, {xy[1]:.1f} m)"
    lat, lon, _ = frame.enu_to_geodetic(float(xy[0]), float(xy[1]), 0.0)
    return f"{float(lat):.6f},{float(lon):.6f}"
