"""Seeded synthetic cities for tests and benchmarks: blocks, streets, towers of random height.

The city is a grid of blocks separated by streets of random width (12–36 m by default, a dense
downtown's; ``street_width_m`` sets the range); each block is cut
into 1–4 lots and each lot holds one building: mostly axis-aligned rectangles, some rotated
rectangles and some L-shapes, inset in their lot so that buildings never touch (each obstacle is
a valid, hole-free polygon by construction, no union needed).  Heights are random; buildings
above the cut-off are the obstacles, and exactly enough of them are kept tall to reach the
requested number of obstacle boundary segments (rectangles have 4, L-shapes 6).

``synthetic_city`` returns the :class:`~gcs_planner.maps.obstacles.ObstacleMap` directly in ENU;
``synthetic_city_geojson`` returns the same city (tall and low buildings) as a GeoJSON dict in
WGS84 lon/lat for ingestion tests.  Deterministic for a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.maps.citymap import CityMap
from gcs_planner.maps.heights import HeightSource
from gcs_planner.maps.obstacles import ObstacleMap, ObstacleSummary
from gcs_planner.presets import CHICAGO_PAPER

MAX_SEGMENTS = 60_000
_ROTATED_P = 0.15
_L_SHAPE_P = 0.15
_TALL_P = 0.35           #: fraction of lots that are candidate towers
_LOT_PITCH_M = 80.0      #: mean lot pitch used to size the city when no size is given
_SEG_PER_OBSTACLE = 4.0 + 2.0 * _L_SHAPE_P


@dataclass(frozen=True)
class SyntheticCity:
    """Every building of a synthetic city (ENU m), its height and whether it is an obstacle."""

    frame: LocalFrame
    area: Polygon
    rings_m: tuple[np.ndarray, ...]   #: closed exterior rings, (k, 2) ENU m, CCW
    heights_m: np.ndarray
    is_obstacle: np.ndarray
    cutoff_m: float
    alt_cap_m: float


#: Street widths (m), uniform in this range: the default is a dense downtown's.
STREET_WIDTH_M = (12.0, 36.0)


def _axis(rng: np.random.Generator, length_m: float,
          street_width_m: tuple[float, float] = STREET_WIDTH_M) -> list[tuple[float, float]]:
    """Block intervals (start, end) along one axis, separated by random-width streets."""
    out = []
    pos = rng.uniform(*street_width_m) / 2.0
    while True:
        block = rng.uniform(60.0, 130.0)
        if pos + block > length_m - 6.0:
            break
        out.append((pos, pos + block))
        pos += block + rng.uniform(*street_width_m)
    return out


def _lot_shapes(rng: np.random.Generator, lots: np.ndarray) -> list[np.ndarray]:
    """One closed building ring per lot (x0, y0, x1, y1), inset 2–8 m; some rotated or L-shaped.

    Vectorised: rectangles and rotated rectangles have 5 coordinates, L-shapes 7.
    """
    n = len(lots)
    inset = rng.uniform(2.0, 8.0, size=(n, 4))
    x0 = lots[:, 0] + inset[:, 0]
    y0 = lots[:, 1] + inset[:, 1]
    x1 = lots[:, 2] - inset[:, 2]
    y1 = lots[:, 3] - inset[:, 3]
    kind = rng.random(n)
    angle = rng.uniform(-0.6, 0.6, size=n)
    fx = rng.uniform(0.35, 0.65, size=n)
    fy = rng.uniform(0.35, 0.65, size=n)
    corner = rng.integers(0, 4, size=n)
    w, h = x1 - x0, y1 - y0
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    rect = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x1, y1], 1),
                     np.stack([x0, y1], 1), np.stack([x0, y0], 1)], axis=1)
    rings = list(rect)
    rot = np.flatnonzero(kind < _ROTATED_P)
    if rot.size:
        # the largest rectangle of the lot's aspect, rotated by `a`, that fits in the lot
        a = angle[rot]
        c, s = np.abs(np.cos(a)), np.abs(np.sin(a))
        wr, hr = w[rot], h[rot]
        scale = np.minimum(wr / (wr * c + hr * s), hr / (wr * s + hr * c))
        hw, hh = wr * scale / 2, hr * scale / 2
        local = np.stack([np.stack([-hw, -hh], 1), np.stack([hw, -hh], 1),
                          np.stack([hw, hh], 1), np.stack([-hw, hh], 1),
                          np.stack([-hw, -hh], 1)], axis=1)
        ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
        xs = cx[rot][:, None] + ca * local[..., 0] - sa * local[..., 1]
        ys = cy[rot][:, None] + sa * local[..., 0] + ca * local[..., 1]
        rotated = np.stack([xs, ys], axis=2)
        for j, i in enumerate(rot):
            rings[i] = rotated[j]
    ell = np.flatnonzero((kind >= _ROTATED_P) & (kind < _ROTATED_P + _L_SHAPE_P))
    if ell.size:
        # an L: the lot rectangle minus one corner rectangle, mirrored to any corner
        X0, Y0, X1, Y1 = x0[ell], y0[ell], x1[ell], y1[ell]
        mx, my = X0 + fx[ell] * w[ell], Y0 + fy[ell] * h[ell]
        L = np.stack([np.stack(p, 1) for p in ((X0, Y0), (X1, Y0), (X1, my), (mx, my),
                                                (mx, Y1), (X0, Y1), (X0, Y0))], axis=1)
        k = corner[ell]
        flip_x, flip_y = (k & 1).astype(bool), (k & 2).astype(bool)
        L[flip_x, :, 0] = 2 * cx[ell][flip_x, None] - L[flip_x, :, 0]
        L[flip_y, :, 1] = 2 * cy[ell][flip_y, None] - L[flip_y, :, 1]
        reverse = flip_x ^ flip_y  # one mirror flips the orientation: restore CCW
        L[reverse] = L[reverse, ::-1]
        for j, i in enumerate(ell):
            rings[i] = L[j]
    return rings


def generate_city(
    seed: int,
    *,
    n_segments: int,
    width_m: float | None = None,
    height_m: float | None = None,
    alt_cap_m: float = CHICAGO_PAPER.alt_cap_m,
    vertical_margin_m: float = CHICAGO_PAPER.vertical_margin_m,
    origin_lat_deg: float = CHICAGO_PAPER.origin_lat_deg,
    origin_lon_deg: float = CHICAGO_PAPER.origin_lon_deg,
    street_width_m: tuple[float, float] = STREET_WIDTH_M,
) -> SyntheticCity:
    """Generate every building of a seeded city (see the module docstring).

    Parameters
    ----------
    seed : int
        Random seed (deterministic output).
    n_segments : int
        Obstacle boundary segments wanted (1 … 60,000); the result has between ``n_segments``
        and ``n_segments + 5``.
    width_m, height_m : float, optional
        Extent of the city (east, north), m; by default a square sized for ``n_segments``.
    alt_cap_m, vertical_margin_m : float
        Obstacles are buildings taller than ``alt_cap_m - vertical_margin_m``.
    origin_lat_deg, origin_lon_deg : float
        Geodetic position of the ENU origin (the city's south-west corner).
    street_width_m : (float, float)
        Range of the streets' widths, m (default 12-36 m, a dense downtown's; wide avenues and
        arterials are 30-60 m).
    """
    if not isinstance(n_segments, (int, np.integer)) or not 1 <= n_segments <= MAX_SEGMENTS:
        raise ConfigError(f"synthetic_city: n_segments must be an integer in 1..{MAX_SEGMENTS},"
                          f" got {n_segments!r}")
    cutoff_m = alt_cap_m - vertical_margin_m
    if not cutoff_m > 0:
        raise ConfigError("synthetic_city: alt_cap_m - vertical_margin_m must be > 0")
    if width_m is None or height_m is None:
        side = _LOT_PITCH_M * math.sqrt(n_segments / _SEG_PER_OBSTACLE / _TALL_P) * 1.1 + 200.0
        width_m = side if width_m is None else width_m
        height_m = side if height_m is None else height_m
    if not (width_m > 50 and height_m > 50 and math.isfinite(width_m * height_m)):
        raise ConfigError(f"synthetic_city: width_m and height_m must be > 50 m, got "
                          f"{width_m!r}, {height_m!r}")
    lo, hi = street_width_m
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ConfigError(f"synthetic_city: street_width_m must be (min, max) with "
                          f"0 < min <= max, got {street_width_m!r}")
    rng = np.random.default_rng(seed)
    lots = []
    columns = _axis(rng, width_m, street_width_m)
    rows = _axis(rng, height_m, street_width_m)
    for bx0, bx1 in columns:
        splits = rng.integers(1, 3, size=(len(rows), 2))
        for (by0, by1), (nx_, ny_) in zip(rows, splits.tolist(), strict=True):
            dx, dy = (bx1 - bx0) / nx_, (by1 - by0) / ny_
            for i in range(nx_):
                for j in range(ny_):
                    lots.append((bx0 + i * dx, by0 + j * dy, bx0 + (i + 1) * dx,
                                 by0 + (j + 1) * dy))
    if not lots:
        raise ConfigError("synthetic_city: the area is too small for a single block")
    rings = _lot_shapes(rng, np.asarray(lots))
    n = len(rings)
    segs = np.array([len(r) - 1 for r in rings])
    tall_candidate = rng.random(n) < _TALL_P
    order = np.concatenate([rng.permutation(np.flatnonzero(tall_candidate)),
                            rng.permutation(np.flatnonzero(~tall_candidate))])
    cum = np.cumsum(segs[order])
    k = int(np.searchsorted(cum, n_segments)) + 1
    if k > n or cum[-1] < n_segments:
        raise ConfigError(f"synthetic_city: a {width_m:.0f} x {height_m:.0f} m city holds at most "
                          f"{int(cum[-1])} obstacle segments; asked for {n_segments}")
    is_obstacle = np.zeros(n, bool)
    is_obstacle[order[:k]] = True
    heights = np.where(is_obstacle, rng.uniform(cutoff_m + 5.0, cutoff_m + 260.0, n),
                       rng.uniform(8.0, cutoff_m - 5.0, n))
    return SyntheticCity(frame=LocalFrame(origin_lat_deg, origin_lon_deg),
                         area=shapely.box(0.0, 0.0, width_m, height_m), rings_m=tuple(rings),
                         heights_m=np.round(heights, 1), is_obstacle=is_obstacle,
                         cutoff_m=cutoff_m, alt_cap_m=alt_cap_m)


def synthetic_city(
    seed: int, *, n_segments: int, width_m: float | None = None, height_m: float | None = None,
    **kwargs: Any,
) -> ObstacleMap:
    """A seeded synthetic city's obstacles, ENU metres (see :func:`generate_city`)."""
    city = generate_city(seed, n_segments=n_segments, width_m=width_m, height_m=height_m,
                         **kwargs)
    idx = np.flatnonzero(city.is_obstacle)
    polys: list[Polygon] = [None] * len(idx)  # type: ignore[list-item]
    sizes = np.array([len(city.rings_m[i]) for i in idx])
    for size in np.unique(sizes):
        sel = np.flatnonzero(sizes == size)
        made = shapely.polygons(np.stack([city.rings_m[idx[j]] for j in sel]))
        for j, poly in zip(sel, made, strict=True):
            polys[j] = poly
    heights = tuple(float(h) for h in city.heights_m[idx])
    n_all = len(city.rings_m)
    segments = int(sum(len(city.rings_m[i]) - 1 for i in idx))
    summary = ObstacleSummary(
        features_read=n_all, repaired=0,
        heights_by_source={s.value: (n_all if s is HeightSource.HEIGHT_M else 0)
                           for s in HeightSource},
        unknown_height_as_obstacle=0, unknown_height_ignored=0,
        below_cutoff=int(n_all - len(idx)), slivers_dropped=0, outside_area=0,
        obstacles_before_merge=len(idx), obstacles=len(idx), merged=0, segments=segments)
    return ObstacleMap(frame=city.frame, area=city.area, obstacles=tuple(polys),
                       heights_m=heights, cutoff_m=city.cutoff_m, alt_cap_m=city.alt_cap_m,
                       summary=summary)


#: Property conventions :func:`synthetic_city_geojson` can write heights in.
PROPERTY_STYLES = ("height_m", "osm", "doitt", "none")


def _height_properties(style: str, i: int, h: float) -> dict[str, Any]:
    """One building's height in the property convention ``style`` (same height, m)."""
    if style == "height_m":
        return {"height_m": h}
    if style == "none":
        return {"building": "yes"}
    if style == "doitt":  # NYC DoITT: feet, as a string, with a ground elevation
        return {"height_roof": f"{h / 0.3048:.2f}", "ground_elevation": "35",
                "bin": str(1000000 + i)}
    kind = i % 4  # OSM conventions (wiki Key:height, Key:building:levels)
    if kind == 0:
        return {"building": "yes", "height": f"{h:.1f}"}
    if kind == 1:
        return {"building": "yes", "height": f"{h:.1f} m"}
    if kind == 2:
        return {"building": "yes", "height": f"{h / 0.3048:.1f} ft"}
    levels = math.floor(h / 4.0)
    return {"building": "yes", "building:levels": str(levels),
            "roof:height": f"{h - 4.0 * levels:.2f}"}


def synthetic_city_geojson(
    seed: int, *, n_segments: int, width_m: float | None = None, height_m: float | None = None,
    properties: str = "height_m", **kwargs: Any,
) -> dict[str, Any]:
    """The same city as :func:`synthetic_city` (all buildings) as GeoJSON, WGS84 lon/lat.

    ``properties`` is the height convention: ``height_m`` (default, a number), ``osm``
    (``height`` strings "245", "245 m", "800 ft" and ``building:levels`` + ``roof:height`` at
    a 4 m level height), ``doitt`` (NYC DoITT ``height_roof`` in feet as strings) or ``none``
    (no height at all: every building an obstacle under the default policy).
    Each feature has ``name``; the collection carries ``origin_lat_deg``,
    ``origin_lon_deg``, ``width_m``, ``height_m`` members so a test can rebuild the frame/area.
    """
    if properties not in PROPERTY_STYLES:
        raise ConfigError(f"synthetic_city_geojson: properties must be one of {PROPERTY_STYLES}")
    city = generate_city(seed, n_segments=n_segments, width_m=width_m, height_m=height_m,
                         **kwargs)
    sizes = [len(r) for r in city.rings_m]
    xy = np.vstack(city.rings_m)
    lat, lon, _ = city.frame.enu_to_geodetic(xy[:, 0], xy[:, 1])
    lonlat = np.round(np.column_stack([lon, lat]), 9).tolist()
    features = []
    start = 0
    for i, size in enumerate(sizes):
        features.append({
            "type": "Feature",
            "properties": {"name": f"synthetic {i}",
                           **_height_properties(properties, i, float(city.heights_m[i]))},
            "geometry": {"type": "Polygon", "coordinates": [lonlat[start:start + size]]},
        })
        start += size
    minx, miny, maxx, maxy = city.area.bounds
    return {"type": "FeatureCollection", "name": f"synthetic-city-{seed}",
            "origin_lat_deg": city.frame.origin_lat_deg,
            "origin_lon_deg": city.frame.origin_lon_deg,
            "width_m": maxx - minx, "height_m": maxy - miny, "features": features}


@dataclass(frozen=True)
class EndpointPair:
    """A start/goal pair in free space (:func:`free_space_pairs`)."""

    start: GeoPoint
    goal: GeoPoint
    distance_m: float


def free_space_pairs(city: CityMap, n: int, seed: int, *, clearance_m: float = 25.0,
                     min_m: float = 300.0, max_m: float = 2000.0,
                     max_draws: int = 1_000_000) -> list[EndpointPair]:
    """``n`` seeded start/goal pairs in the free space of ``city``: each endpoint at least
    ``clearance_m`` from every footprint (tall or not) and inside the footprints' extent, the
    two ``min_m``..``max_m`` apart (straight line, in the frame at the extent's centre).
    The acceptance tests and ``bench/realmap.py`` draw their pairs here.

    Raises
    ------
    ConfigError
        Fewer than ``n`` pairs found in ``max_draws`` draws (the map has too little free space).
    """
    from gcs_planner.maps.obstacles import to_enu_many

    w, s, e, nn = city.bbox_lonlat
    frame = LocalFrame((s + nn) / 2, (w + e) / 2)
    polys = to_enu_many([b.footprint_lonlat for b in city.buildings], frame)
    tree = shapely.STRtree(polys)
    x0, y0, x1, y1 = shapely.total_bounds(np.asarray(polys, dtype=object))
    rng = np.random.default_rng(seed)
    draws = 0

    def free_point() -> np.ndarray:
        nonlocal draws
        while draws < max_draws:
            draws += 1
            p = rng.uniform((x0, y0), (x1, y1))
            if not tree.query(shapely.Point(p), predicate="dwithin", distance=clearance_m).size:
                return p
        raise ConfigError(f"free_space_pairs: fewer than {n} pairs {min_m:g}-{max_m:g} m apart "
                          f"at {clearance_m:g} m from every footprint in {max_draws} draws")

    out: list[EndpointPair] = []
    while len(out) < n:
        a, b = free_point(), free_point()
        d = float(np.hypot(*(b - a)))
        if min_m <= d <= max_m:
            (la, lo, _), (lb, lob, _) = frame.enu_to_geodetic(*a), frame.enu_to_geodetic(*b)
            out.append(EndpointPair(GeoPoint(float(la), float(lo)),
                                    GeoPoint(float(lb), float(lob)), d))
    return out
