"""Choosing mission waypoints along a flyable path so that the flown legs keep the clearance.

Model of what the vehicle flies
-------------------------------
A vehicle given waypoints flies the straight legs between them and cuts each corner with a
turn of radius ``R`` (its turn radius) tangent to both legs (a *fly-by* turn). At a corner whose
heading change is ``Δ`` that arc stays within ``R (1 − cos(Δ/2))`` of the two legs (the arc's
largest distance from the nearer leg, reached at the arc's middle). The *cross-track allowance*
of a leg is the larger of the allowances at its two ends plus an optional tracking margin, and
the leg passes the check when the leg widened by its allowance keeps ``clearance_m`` from every
**original** obstacle polygon::

    distance(leg, obstacles) >= clearance_m + allowance_m(leg)

The check is exact shapely geometry against the polygons given (no buffered copies).

Selection
---------
Douglas–Peucker-like, driven by the check instead of a fixed tolerance: start from the two end
samples; split every failing leg at the sample farthest from its chord; repeat until every leg
passes. Then one greedy pass removes each interior waypoint whose removal keeps every affected
leg passing (DP tends to over-split). A leg between two *adjacent* samples that still fails
means the path itself does not keep the clearance plus the corner allowance there: that is an
:class:`~gcs_planner.errors.InputError` naming the place, never a mission that fails the check.

Everything here is in the local ENU frame, metres.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import LineString, Polygon
from shapely.strtree import STRtree

from gcs_planner.checkpoints import checkpoint
from gcs_planner.errors import ConfigError, InputError

log = logging.getLogger(__name__)

#: Numerical slack of the clearance test, metres (shapely distances are exact to ~1e-9 m).
CHECK_TOLERANCE_M = 1e-6


def turn_angles_rad(points_xy_m: ArrayLike) -> NDArray[np.float64]:
    """Absolute heading change at every vertex of a polyline (0 at the two ends), radians.

    Parameters
    ----------
    points_xy_m : array (K, 2)
        Polyline vertices, ENU metres.
    """
    p = np.asarray(points_xy_m, float)
    out = np.zeros(len(p))
    if len(p) < 3:
        return out
    d = np.diff(p, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    dh = np.abs(np.mod(h[1:] - h[:-1] + np.pi, 2 * np.pi) - np.pi)
    out[1:-1] = dh
    return out


def corner_allowance_m(turn_angle_rad: ArrayLike, turn_radius_m: float) -> NDArray[np.float64]:
    """Largest distance of a fly-by turn of radius ``turn_radius_m`` from its two legs, metres.

    ``R (1 − cos(Δ/2))`` for a heading change ``Δ`` (clipped to [0, π]).
    """
    delta = np.clip(np.asarray(turn_angle_rad, float), 0.0, math.pi)
    return turn_radius_m * (1.0 - np.cos(delta / 2.0))


def leg_allowances_m(
    points_xy_m: ArrayLike, turn_radius_m: float, tracking_margin_m: float = 0.0
) -> NDArray[np.float64]:
    """Cross-track allowance of every leg (K−1 values), metres: max of its end allowances + margin."""
    a = corner_allowance_m(turn_angles_rad(points_xy_m), turn_radius_m)
    return np.maximum(a[:-1], a[1:]) + tracking_margin_m


@dataclass(frozen=True)
class LegReport:
    """Result of the leg clearance check for one waypoint polyline.

    Attributes
    ----------
    allowance_m : ndarray (K−1,)
        Cross-track allowance of each leg, metres.
    distance_m : ndarray (K−1,)
        Distance of each (un-widened) leg to the nearest obstacle, metres (inf: no obstacles).
    margin_m : ndarray (K−1,)
        ``distance_m − allowance_m − clearance_m``; a leg passes when this is ≥ −1e-6.
    clearance_m : float
    """

    allowance_m: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    margin_m: NDArray[np.float64]
    clearance_m: float

    @property
    def ok(self) -> bool:
        """True when every leg passes."""
        return bool(np.all(self.margin_m >= -CHECK_TOLERANCE_M))

    @property
    def failing_legs(self) -> tuple[int, ...]:
        """Indices of the legs that fail (leg i joins waypoint i and i+1)."""
        return tuple(int(i) for i in np.flatnonzero(self.margin_m < -CHECK_TOLERANCE_M))

    @property
    def min_margin_m(self) -> float:
        return float(np.min(self.margin_m)) if len(self.margin_m) else math.inf


class _Obstacles:
    """Obstacle polygons with a spatial index for the "within distance" leg test."""

    def __init__(self, obstacles: Sequence[Polygon], area: Polygon | None = None) -> None:
        arr = np.empty(len(obstacles), dtype=object)
        for i, poly in enumerate(obstacles):
            arr[i] = poly
        bad = np.flatnonzero(~shapely.is_valid_input(arr))
        if bad.size:
            i = int(bad[0])
            raise ConfigError(f"obstacles[{i}]: expected a shapely geometry, got {arr[i]!r}")
        # one vectorised test for a map of 14,000 obstacles, not one property call each
        polys = arr[~shapely.is_missing(arr) & ~shapely.is_empty(arr)].tolist()
        self.polygons = polys
        self.tree = STRtree(polys) if polys else None
        self.area = area

    def too_close(self, leg: LineString, distance_m: float) -> bool:
        if self.area is not None and not self.area.buffer(CHECK_TOLERANCE_M).covers(leg):
            return True
        if self.tree is None:
            return False
        hits = self.tree.query(leg, predicate="dwithin", distance=max(distance_m, 0.0))
        if len(hits) == 0:
            return False
        # dwithin is "<="; a leg exactly at the distance passes (within tolerance), but a leg
        # that touches or crosses an obstacle never does, even at zero clearance.
        d = min(float(leg.distance(self.polygons[int(i)])) for i in hits)
        return d <= 0.0 or d < distance_m - CHECK_TOLERANCE_M

    def distance(self, leg: LineString) -> float:
        if self.tree is None:
            return math.inf
        _, dist = self.tree.query_nearest(leg, return_distance=True, all_matches=False)
        return float(dist[0]) if len(dist) else math.inf


def check_legs(
    points_xy_m: ArrayLike,
    obstacles: Sequence[Polygon],
    *,
    clearance_m: float,
    turn_radius_m: float,
    tracking_margin_m: float = 0.0,
) -> LegReport:
    """Check that every leg, widened by its turn-radius allowance, keeps ``clearance_m``.

    Parameters
    ----------
    points_xy_m : array (K, 2)
        Waypoints in flying order, ENU metres (K ≥ 2).
    obstacles : sequence of shapely polygons
        The original obstacle footprints, ENU metres.
    clearance_m : float
        Distance the flown path must keep from every obstacle, metres.
    turn_radius_m : float
        The vehicle's turn radius, metres.
    tracking_margin_m : float
        Extra cross-track allowance added to every leg, metres.
    """
    p = np.asarray(points_xy_m, float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise ConfigError(f"points_xy_m: expected shape (K>=2, 2), got {p.shape}")
    obs = obstacles if isinstance(obstacles, _Obstacles) else _Obstacles(obstacles)
    allow = leg_allowances_m(p, turn_radius_m, tracking_margin_m)
    dist = np.array([obs.distance(LineString(p[i : i + 2])) for i in range(len(p) - 1)])
    # a leg touching or crossing an obstacle fails whatever the clearance asked for
    margin = np.where(dist <= 0.0, -np.inf, dist - allow - clearance_m)
    return LegReport(allow, dist, margin, float(clearance_m))


@dataclass(frozen=True)
class WaypointSelection:
    """Waypoints chosen along a sampled path.

    Attributes
    ----------
    xy_m : ndarray (K, 2)
        Waypoints, ENU metres, first = path start, last = path end.
    sample_index : ndarray (K,) int
        Index of each waypoint among the input samples.
    report : LegReport
        The leg check of the chosen waypoints (always ``ok``).
    """

    xy_m: NDArray[np.float64]
    sample_index: NDArray[np.int64]
    report: LegReport


def _farthest_from_chord(p: NDArray, i: int, j: int) -> int:
    """Sample strictly between i and j farthest from the chord p[i]–p[j] (middle if all on it)."""
    a, b = p[i], p[j]
    seg = p[i + 1 : j]
    ab = b - a
    n = math.hypot(*ab)
    if n < 1e-12:
        dev = np.hypot(*(seg - a).T)
    else:
        dev = np.abs(ab[0] * (seg[:, 1] - a[1]) - ab[1] * (seg[:, 0] - a[0])) / n
    k = int(np.argmax(dev))
    if dev[k] < 1e-9:
        return (i + j) // 2
    return i + 1 + k


def select_waypoints(
    xy_m: ArrayLike,
    obstacles: Sequence[Polygon],
    *,
    clearance_m: float,
    turn_radius_m: float,
    tracking_margin_m: float = 0.0,
    area: Polygon | None = None,
    keep_indices: Sequence[int] = (),
    max_iterations: int = 10_000,
) -> WaypointSelection:
    """Few waypoints along ``xy_m`` whose widened legs keep ``clearance_m`` (module docstring).

    Parameters
    ----------
    xy_m : array (N, 2)
        The flyable path, densely sampled, ENU metres (consecutive duplicates are ignored).
    obstacles : sequence of shapely polygons
        Original obstacle footprints, ENU metres.
    clearance_m, turn_radius_m, tracking_margin_m : float
        As :func:`check_legs`.
    area : shapely Polygon, optional
        When given, every leg must also lie inside it (the fence inclusion area).
    keep_indices : sequence of int
        Sample indices that must be waypoints (e.g. where the speed changes).

    Raises
    ------
    InputError
        The path itself comes closer than ``clearance_m`` plus the corner allowance somewhere
        (names the sample and the distances), or leaves ``area``.
    """
    p = np.asarray(xy_m, float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise ConfigError(f"xy_m: expected shape (N>=2, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ConfigError("xy_m: contains non-finite values")
    if clearance_m < 0 or not math.isfinite(clearance_m):
        raise ConfigError(f"clearance_m: expected a finite value >= 0, got {clearance_m!r}")
    if not turn_radius_m > 0 or not math.isfinite(turn_radius_m):
        raise ConfigError(f"turn_radius_m: expected a finite value > 0, got {turn_radius_m!r}")
    # Drop consecutive duplicates (they make zero-length legs), keep the original indices.
    keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-9])
    idx_map = np.flatnonzero(keep)
    q = p[keep]
    if len(q) < 2:
        raise ConfigError("xy_m: the path has zero length")
    obs = _Obstacles(obstacles, area)

    def leg_ok(sel: list[int], k: int, allow: NDArray) -> bool:
        leg = LineString(q[[sel[k], sel[k + 1]]])
        return not obs.too_close(leg, clearance_m + allow[k])

    forced = {0, len(q) - 1}
    for i in keep_indices:
        if not 0 <= int(i) < len(p):
            raise ConfigError(f"keep_indices: {i} outside 0..{len(p) - 1}")
        forced.add(int(np.searchsorted(idx_map, int(i), side="right")) - 1)
    sel = sorted(forced)
    for _ in range(max_iterations):
        checkpoint("selecting waypoints")
        allow = leg_allowances_m(q[sel], turn_radius_m, tracking_margin_m)
        bad = [k for k in range(len(sel) - 1) if not leg_ok(sel, k, allow)]
        if not bad:
            break
        for k in reversed(bad):
            i, j = sel[k], sel[k + 1]
            if j - i <= 1:
                _raise_path_too_close(q, i, j, idx_map, obs, clearance_m, allow[k], area)
            sel.insert(k + 1, _farthest_from_chord(q, i, j))
    else:  # pragma: no cover - max_iterations is far above any real path's need
        raise InputError(f"waypoint selection did not converge in {max_iterations} passes")

    sel = _prune(q, sel, obs, clearance_m, turn_radius_m, tracking_margin_m, forced)
    pts = q[sel]
    report = check_legs(
        pts, obs, clearance_m=clearance_m, turn_radius_m=turn_radius_m,
        tracking_margin_m=tracking_margin_m,
    )
    log.debug("selected %d waypoints from %d samples; min margin %.3f m",
              len(sel), len(p), report.min_margin_m)
    return WaypointSelection(pts.copy(), idx_map[sel].astype(np.int64), report)


def _prune(q, sel, obs, clearance_m, turn_radius_m, tracking_margin_m, forced) -> list[int]:
    """Greedy removal of interior waypoints (not ``forced``) while every affected leg passes."""
    sel = list(sel)
    k = 1
    while k < len(sel) - 1:
        checkpoint("pruning waypoints")
        if sel[k] in forced:
            k += 1
            continue
        trial = sel[:k] + sel[k + 1 :]
        # removing waypoint k changes the turn at its two neighbours: legs k-2 .. k of `trial`
        lo, hi = max(0, k - 2), min(len(trial) - 1, k + 1)
        allow = leg_allowances_m(q[trial], turn_radius_m, tracking_margin_m)[lo:hi]
        ok = all(
            not obs.too_close(LineString(q[[trial[m], trial[m + 1]]]), clearance_m + allow[m - lo])
            for m in range(lo, hi)
        )
        if ok:
            sel = trial
        else:
            k += 1
    return sel


def _raise_path_too_close(q, i, j, idx_map, obs, clearance_m, allowance_m, area) -> None:
    leg = LineString(q[[i, j]])
    if area is not None and not area.buffer(CHECK_TOLERANCE_M).covers(leg):
        raise InputError(
            f"path leaves the area between samples {idx_map[i]} and {idx_map[j]} "
            f"near ({q[i][0]:.1f}, {q[i][1]:.1f}) m"
        )
    d = obs.distance(leg)
    raise InputError(
        f"path between samples {idx_map[i]} and {idx_map[j]} near ({q[i][0]:.1f}, {q[i][1]:.1f}) m "
        f"is {d:.2f} m from an obstacle; waypoint legs need clearance_m {clearance_m:.2f} m + "
        f"turn allowance {allowance_m:.2f} m there. Use a smaller clearance_m (below the path's "
        f"own clearance) or sample the path more densely"
    )
