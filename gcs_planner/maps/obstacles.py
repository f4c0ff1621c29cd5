"""From a :class:`CityMap` to 2-D obstacles in local ENU metres: :class:`ObstacleMap`.

A building is an obstacle when its height exceeds ``alt_cap_m - vertical_margin_m`` (the paper:
600 ft cap, 50 ft margin → buildings above 550 ft = 167.64 m).  Obstacles are projected into the
``LocalFrame`` (x east, y north, metres), their holes are filled (a courtyard is no way through
for an aircraft that must stay below the cap), overlapping footprints are merged, the result is
clipped to the area of interest and exploded into valid, hole-free, counter-clockwise Polygons.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from gcs_planner.checkpoints import checkpoint
from gcs_planner.enums import ParseableEnum
from gcs_planner.errors import ConfigError, GeodataError
from gcs_planner.frames import LocalFrame
from gcs_planner.maps.area import footprints_enu
from gcs_planner.maps.citymap import CityMap, load_map
from gcs_planner.maps.heights import DEFAULT_LEVEL_HEIGHT_M, HeightSource

log = logging.getLogger(__name__)


class UnknownHeight(ParseableEnum):
    """What to do with a building whose height is unknown (``UnknownHeight.parse("ignore")``)."""

    __label__ = "unknown-height"

    OBSTACLE = "obstacle"  #: treat it as taller than the cap (the safe side; default)
    IGNORE = "ignore"      #: leave it out
    ERROR = "error"        #: raise GeodataError naming the feature


@dataclass(frozen=True)
class ObstacleSummary:
    """Counts from building an :class:`ObstacleMap` (what ``map info`` reports).

    Attributes
    ----------
    features_read : int
        Features in the file.
    repaired : int
        Footprints repaired by ``make_valid``.
    heights_by_source : dict
        ``HeightSource.value`` → number of buildings.
    unknown_height_as_obstacle, unknown_height_ignored : int
        Buildings of unknown height made obstacles / left out.
    below_cutoff : int
        Buildings not taller than the cut-off.
    slivers_dropped : int
        Obstacle footprints (or clipped fragments) smaller than ``min_area_m2``.
    outside_area : int
        Obstacle footprints entirely outside the area.
    obstacles_before_merge : int
        Buildings above the cut-off that touch the area (before merging).
    obstacles : int
        Final obstacle polygons.
    merged : int
        Footprints absorbed by merging overlapping/touching ones.
    segments : int
        Boundary segments of all final obstacles.
    """

    features_read: int
    repaired: int
    heights_by_source: dict[str, int]
    unknown_height_as_obstacle: int
    unknown_height_ignored: int
    below_cutoff: int
    slivers_dropped: int
    outside_area: int
    obstacles_before_merge: int
    obstacles: int
    merged: int
    segments: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


@dataclass(frozen=True)
class ObstacleMap:
    """Obstacles above the cut-off, in local ENU metres, inside an area of interest.

    Attributes
    ----------
    frame : LocalFrame
        ENU frame of every coordinate here.
    area : Polygon
        Area of interest, ENU m.
    obstacles : tuple of Polygon
        Valid, hole-free, counter-clockwise, merged, clipped to ``area``; ENU m.
    heights_m : tuple of float
        Height of each obstacle (max of its buildings), m; ``nan`` when unknown.
    cutoff_m : float
        Buildings taller than this are obstacles, m.
    alt_cap_m : float
        Altitude cap, m.
    summary : ObstacleSummary
        Counts.
    """

    frame: LocalFrame
    area: Polygon
    obstacles: tuple[Polygon, ...]
    heights_m: tuple[float, ...]
    cutoff_m: float
    alt_cap_m: float
    summary: ObstacleSummary

    def __post_init__(self) -> None:
        if not isinstance(self.area, Polygon) or self.area.is_empty or not self.area.is_valid:
            raise ConfigError(f"ObstacleMap.area: expected a valid non-empty Polygon, "
                              f"got {type(self.area).__name__}")
        if len(self.obstacles) != len(self.heights_m):
            raise ConfigError(f"ObstacleMap.heights_m: {len(self.heights_m)} heights for "
                              f"{len(self.obstacles)} obstacles")
        if self.obstacles:
            arr = np.empty(len(self.obstacles), dtype=object)
            for k, p in enumerate(self.obstacles):
                arr[k] = p
            if not (shapely.is_geometry(arr).all() and (shapely.get_type_id(arr) == 3).all()):
                raise ConfigError("ObstacleMap.obstacles: every obstacle must be a Polygon")
            if not shapely.is_valid(arr).all():
                raise ConfigError("ObstacleMap.obstacles: every obstacle must be valid")
            if shapely.get_num_interior_rings(arr).any():
                raise ConfigError("ObstacleMap.obstacles: obstacles must have no holes")
        if not (math.isfinite(self.cutoff_m) and math.isfinite(self.alt_cap_m)):
            raise ConfigError("ObstacleMap.cutoff_m / alt_cap_m must be finite")

    @property
    def segment_count(self) -> int:
        """Number of obstacle boundary segments."""
        return _segments(self.obstacles)

    def to_geojson(self) -> dict[str, Any]:
        """Obstacles as a GeoJSON FeatureCollection in WGS84 lon/lat (property ``height_m``)."""
        features = []
        for poly, h in zip(self.obstacles, self.heights_m, strict=True):
            xy = np.asarray(poly.exterior.coords)
            lat, lon, _ = self.frame.enu_to_geodetic(xy[:, 0], xy[:, 1])
            ring = [[round(float(a), 7), round(float(b), 7)] for a, b in zip(lon, lat, strict=True)]
            features.append({
                "type": "Feature",
                "properties": {"kind": "obstacle",
                               "height_m": None if math.isnan(h) else round(h, 2)},
                "geometry": {"type": "Polygon", "coordinates": [ring]},
            })
        return {"type": "FeatureCollection", "features": features}


def _segments(polys: tuple[Polygon, ...] | list[Polygon]) -> int:
    if not polys:
        return 0
    return int(shapely.get_num_coordinates(np.asarray(polys, dtype=object)).sum()) - len(polys)


def to_enu(geom: Any, frame: LocalFrame) -> Any:
    """Project a lon/lat shapely geometry (or an array of them: one projection call for all)
    into ``frame`` ENU metres."""
    def project(lonlat: np.ndarray) -> np.ndarray:
        x, y, _ = frame.geodetic_to_enu(lonlat[:, 1], lonlat[:, 0])
        return np.column_stack([x, y])
    return shapely.transform(geom, project)


def to_enu_many(geoms: list, frame: LocalFrame) -> list:
    """:func:`to_enu` of many geometries in one vectorised projection."""
    if not geoms:
        return []
    return list(to_enu(np.asarray(geoms, dtype=object), frame))


def _valid_in_frame_many(geoms: np.ndarray) -> np.ndarray:
    """Every (already projected) geometry made valid where it is used: a copy of the array,
    one validity call.

    A footprint that is valid in lon/lat can fold once projected: the projection is not
    linear, so a far-flung vertex (a typo of a longitude) turns straight lon/lat edges into a
    self-intersecting ring in metres, and GEOS overlays of it fail ("side location conflict")."""
    out = np.array(geoms, dtype=object).reshape(-1)
    bad = np.flatnonzero(~shapely.is_valid(out)) if len(out) else []
    for k in bad:
        out[k] = shapely.make_valid(out[k])
    return out


def _fill_parts(geom: Any) -> list[Polygon]:
    """Explode into Polygons with their holes filled."""
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [Polygon(geom.exterior)]
    out: list[Polygon] = []
    for part in getattr(geom, "geoms", []):
        out.extend(_fill_parts(part))
    return out


def build_obstacles(
    city: CityMap,
    *,
    frame: LocalFrame,
    area_m: Polygon | None,
    alt_cap_m: float,
    vertical_margin_m: float,
    level_height_m: float = DEFAULT_LEVEL_HEIGHT_M,
    unknown_height: UnknownHeight | float = UnknownHeight.OBSTACLE,
    min_area_m2: float = 1.0,
) -> ObstacleMap:
    """Obstacles of ``city`` for an altitude cap and vertical margin, in ``frame`` ENU metres.

    Parameters
    ----------
    city : CityMap
        From :func:`load_map`.
    frame : LocalFrame
        ENU frame of the result.
    area_m : Polygon or None
        Area of interest in ENU m; None = the bounding box of every footprint.
    alt_cap_m, vertical_margin_m : float
        Altitude cap and margin, m; buildings taller than ``alt_cap_m - vertical_margin_m``
        are obstacles.
    level_height_m : float
        Metres per storey for heights given as storeys.
    unknown_height : UnknownHeight
        Buildings without height: obstacle (default), ignore, or error.
    min_area_m2 : float
        Obstacle footprints and clipped fragments smaller than this are dropped (counted).

    Raises
    ------
    ConfigError
        Bad parameters.
    GeodataError
        ``unknown_height=ERROR`` and a building has no height (names the feature).
    """
    assumed_m: float | None = None
    if isinstance(unknown_height, (int, float)) and not isinstance(unknown_height, bool):
        assumed_m = float(unknown_height)  # --unknown-height VALUE: assume this height
        if not (math.isfinite(assumed_m) and assumed_m >= 0):
            raise ConfigError(f"unknown-height: expected a height >= 0, got {unknown_height!r}")
        unknown_height = UnknownHeight.OBSTACLE
    unknown_height = UnknownHeight.parse(unknown_height)
    for name, value in (("alt_cap_m", alt_cap_m), ("vertical_margin_m", vertical_margin_m),
                        ("level_height_m", level_height_m), ("min_area_m2", min_area_m2)):
        if not math.isfinite(value) or value < 0:
            raise ConfigError(f"build_obstacles: {name} must be finite and >= 0, got {value!r}")
    if level_height_m <= 0:
        raise ConfigError(f"build_obstacles: level_height_m must be > 0, got {level_height_m!r}")
    cutoff_m = alt_cap_m - vertical_margin_m
    if cutoff_m <= 0:
        raise ConfigError(f"build_obstacles: alt_cap_m - vertical_margin_m must be > 0, got "
                          f"{alt_cap_m!r} - {vertical_margin_m!r}")
    by_source = {s.value: 0 for s in HeightSource}
    unknown_obstacle = unknown_ignored = below = 0
    candidates: list[tuple[int, float]] = []  # (building position, height)
    for k, b in enumerate(city.buildings):
        if not k & 1023:
            checkpoint("heights")
        by_source[b.height.source.value] += 1
        h = b.height.resolve_m(level_height_m)
        if h is None and assumed_m is not None:
            h = assumed_m
            if h <= cutoff_m:
                unknown_ignored += 1
                continue
            unknown_obstacle += 1
        elif h is None:
            if unknown_height is UnknownHeight.ERROR:
                raise GeodataError("building has no height (height, height_m, height_ft, "
                                   "height_roof_ft, render_height or storeys)",
                                   path=city.path, feature_index=b.index, field="properties")
            if unknown_height is UnknownHeight.IGNORE:
                unknown_ignored += 1
                continue
            unknown_obstacle += 1
            h = math.nan
        elif h <= cutoff_m:
            below += 1
            continue
        candidates.append((k, h))
    every = footprints_enu(city, frame) if city.buildings else np.zeros(0, dtype=object)
    enu = _valid_in_frame_many(every[np.fromiter((k for k, _ in candidates), int,
                                                 len(candidates))])
    if area_m is None:
        if not city.buildings:
            raise GeodataError("the map has no buildings; an area is needed", path=city.path,
                               field="features")
        area_m = shapely.box(*shapely.total_bounds(every))
    if not isinstance(area_m, Polygon) or not area_m.is_valid or area_m.area <= 0:
        raise ConfigError("build_obstacles: area_m must be a valid Polygon with area")
    slivers = outside = 0
    kept: list[Polygon] = []
    kept_h: list[float] = []
    # a MultiPolygon of one part (as some city exports write every footprint) is that part
    types = shapely.get_type_id(enu)
    one_part = (types == 6) & (shapely.get_num_geometries(enu) == 1)
    enu[one_part] = shapely.get_geometry(enu[one_part], 0)
    types[one_part] = 3
    simple = ((types == 3) & (shapely.get_num_interior_rings(enu) == 0)).tolist()
    filled_all = [g if ok else shapely.unary_union(_fill_parts(g))
                  for g, ok in zip(enu.tolist(), simple, strict=True)]
    arr = np.asarray(filled_all, dtype=object).reshape(-1)
    areas = shapely.area(arr) if len(arr) else np.zeros(0)
    prepared = shapely.Polygon(area_m)  # a copy, prepared for the many "intersects"
    shapely.prepare(prepared)
    inside = shapely.intersects(arr, prepared) if len(arr) else np.zeros(0, bool)
    for filled, ok, a, hit, (_, h) in zip(filled_all, simple, areas.tolist(), inside.tolist(),
                                          candidates, strict=True):
        if a < min_area_m2:
            slivers += 1
            continue
        if not hit:
            outside += 1
            continue
        parts = [filled] if ok else _fill_parts(filled)
        kept.extend(parts)
        kept_h.extend([h] * len(parts))
    before_merge = len(candidates) - slivers - outside
    obstacles, heights, fragments = _merge_and_clip(kept, kept_h, area_m, min_area_m2)
    slivers += fragments
    summary = ObstacleSummary(
        features_read=city.features_read, repaired=city.repaired_count,
        heights_by_source=by_source, unknown_height_as_obstacle=unknown_obstacle,
        unknown_height_ignored=unknown_ignored, below_cutoff=below, slivers_dropped=slivers,
        outside_area=outside, obstacles_before_merge=before_merge, obstacles=len(obstacles),
        merged=max(0, before_merge - len(obstacles)), segments=_segments(obstacles))
    log.info("obstacles: %d buildings above %.1f m -> %d polygons", before_merge, cutoff_m,
             len(obstacles))
    return ObstacleMap(frame=frame, area=orient(area_m, 1.0), obstacles=tuple(obstacles),
                       heights_m=tuple(heights), cutoff_m=cutoff_m, alt_cap_m=alt_cap_m,
                       summary=summary)


def _component_labels(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Connected-component labels (the smallest member index) of the undirected graph with
    edges ``i[k]–j[k]`` on ``n`` nodes: min-label propagation with pointer jumping, in numpy
    (keeps scipy out of ``map info``'s imports)."""
    labels = np.arange(n)
    while True:
        checkpoint("merging footprints")
        before = labels.copy()
        np.minimum.at(labels, i, labels[j])
        np.minimum.at(labels, j, labels[i])
        labels = labels[labels]
        if np.array_equal(labels, before):
            return labels


def _fill_parts_many(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_fill_parts` of every geometry of ``geoms``: (hole-free Polygons, index of the
    geometry each came from), in order; Polygons and MultiPolygons in one vectorised call."""
    if not len(geoms):
        return np.zeros(0, dtype=object), np.zeros(0, int)
    types = shapely.get_type_id(geoms)
    if np.isin(types, (3, 6)).all():  # Polygon, MultiPolygon
        parts, owner = shapely.get_parts(geoms, return_index=True)
        keep = ~shapely.is_empty(parts)
        parts, owner = parts[keep], owner[keep]
        return shapely.polygons(shapely.get_exterior_ring(parts)), owner
    out, owner_list = [], []
    for k, g in enumerate(geoms):  # a GeometryCollection (an intersection, make_valid)
        filled = _fill_parts(g)
        out.extend(filled)
        owner_list.extend([k] * len(filled))
    return np.asarray(out, dtype=object).reshape(-1), np.asarray(owner_list, int)


def _union_groups(arr: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
    """``union_all(arr[g])`` of every group, as few vectorised calls as the group sizes allow
    (rows of a None-padded matrix, in buckets of similar size)."""
    out = np.empty(len(groups), dtype=object)
    if not groups:
        return out
    sizes = np.fromiter((g.size for g in groups), int, len(groups))
    bucket = np.ceil(np.log2(np.maximum(sizes, 1))).astype(int)
    for b in np.unique(bucket):
        checkpoint("merging footprints")
        rows = np.flatnonzero(bucket == b)
        width = int(sizes[rows].max())
        mat = np.full((rows.size, width), None, dtype=object)
        members, n = np.concatenate([groups[k] for k in rows.tolist()]), sizes[rows]
        col = np.arange(members.size) - np.repeat(np.cumsum(n) - n, n)
        mat[np.repeat(np.arange(rows.size), n), col] = arr[members]
        out[rows] = shapely.union_all(mat, axis=1)
    return out


def _merge_and_clip(
    polys: list[Polygon], heights: list[float], area: Polygon, min_area_m2: float
) -> tuple[list[Polygon], list[float], int]:
    """Union, fill holes, clip to area, explode; heights = max over the source footprints.

    Only footprints that touch or overlap others are united (connected components of the
    "intersects" graph): a city of separate buildings costs one spatial query, not a union.
    The unions, hole filling, clipping and orientation are vectorised shapely calls (a map of
    14,000 footprints: one Python call per group was ~0.5 s)."""
    if not polys:
        return [], [], 0
    arr = np.asarray(polys, dtype=object)
    tree = shapely.STRtree(arr)
    i, j = tree.query(arr, predicate="intersects")
    comp = _component_labels(len(polys), i, j)
    order = np.argsort(comp, kind="stable")
    starts = np.concatenate([[0], np.flatnonzero(np.diff(comp[order])) + 1])
    sizes = np.diff(np.append(starts, len(order)))
    hs = np.asarray(heights, float)[order]
    known = np.isfinite(hs)
    # a group's height: the max of its buildings when every one is known, else unknown (nan)
    group_h = np.where(np.logical_and.reduceat(known, starts),
                       np.maximum.reduceat(np.where(known, hs, -np.inf), starts), math.nan)
    multi = np.flatnonzero(sizes > 1)
    groups = [order[starts[k]:starts[k] + sizes[k]] for k in multi]
    pieces = [[p] for p in arr[order[starts]].tolist()]  # per group: merged polygons
    if multi.size:
        # union, fill holes, and unite again (filled parts may now contain or touch each other)
        parts, owner = _fill_parts_many(_union_groups(arr, groups))
        firsts = np.concatenate([[0], np.flatnonzero(np.diff(owner)) + 1]) if len(owner) else []
        owners = owner[firsts] if len(owner) else owner
        again = _union_groups(parts, np.split(np.arange(len(parts)), firsts[1:]) if len(owners)
                              else [])
        for k in multi.tolist():
            pieces[k] = []
        parts, owner = _fill_parts_many(again)
        for part, k in zip(parts, owner.tolist(), strict=True):
            pieces[multi[owners[k]]].append(part)
    merged = [p for ps in pieces for p in ps]
    merged_h = np.repeat(group_h, [len(ps) for ps in pieces])
    marr = np.asarray(merged, dtype=object)
    area = shapely.Polygon(area)  # a copy, prepared for the many "contains" below
    shapely.prepare(area)
    within = shapely.contains(area, marr)
    cand, cand_h, carr = merged, merged_h.tolist(), marr.reshape(-1)
    if not within.all():  # clipped to the area (the loop below is the same when all are in)
        cand, cand_h = [], []
        for m, h, ok in zip(merged, merged_h.tolist(), within.tolist(), strict=True):
            clipped = [m] if ok else _fill_parts(m.intersection(area))
            cand.extend(clipped)
            cand_h.extend([h] * len(clipped))
        carr = np.asarray(cand, dtype=object).reshape(-1)
    big = shapely.area(carr) >= min_area_m2
    fragments = int((~big).sum())
    valid = shapely.is_valid(carr)
    out, out_h = cand, cand_h
    if not (big.all() and valid.all()):  # slivers dropped, invalid parts made valid
        out, out_h = [], []
        for part, h, keep, ok in zip(cand, cand_h, big.tolist(), valid.tolist(), strict=True):
            if not keep:
                continue
            fixed = [part] if ok else _fill_parts(shapely.make_valid(part))
            out.extend(fixed)
            out_h.extend([h] * len(fixed))
    oriented = shapely.orient_polygons(np.asarray(out, dtype=object).reshape(-1),
                                       exterior_cw=False)
    return list(oriented), out_h, fragments


def default_geodata_dir() -> Path:
    """The embedded maps' folder: package data ``gcs_planner/geodata/`` found with
    :mod:`importlib.resources` (so an installed wheel has it too)."""
    from gcs_planner.presets import geodata_dir

    return geodata_dir()


def paper_area_m(width_m: float, height_m: float) -> Polygon:
    """A rectangle with its south-west corner at the ENU origin."""
    return shapely.box(0.0, 0.0, width_m, height_m)


def chicago_paper_obstacles(repo_geodata_dir: str | Path | None = None) -> ObstacleMap:
    """The paper's preset on ``geodata/chicago_loop.geojson`` (``presets.CHICAGO_PAPER``).

    Area: the 5600 × 2800 ft rectangle whose south-west corner is the ENU origin; cut-off
    600 ft - 50 ft = 550 ft.
    """
    from gcs_planner.presets import CHICAGO_PAPER as P

    folder = Path(repo_geodata_dir) if repo_geodata_dir is not None else default_geodata_dir()
    city = load_map(folder / P.map_file)
    return build_obstacles(
        city, frame=LocalFrame(P.origin_lat_deg, P.origin_lon_deg),
        area_m=paper_area_m(P.width_m, P.height_m), alt_cap_m=P.alt_cap_m,
        vertical_margin_m=P.vertical_margin_m)

