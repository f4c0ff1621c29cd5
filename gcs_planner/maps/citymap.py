"""Reading a city map: GeoJSON (RFC 7946, WGS84 lon/lat) of building footprints → :class:`CityMap`.

``load_map(path)`` is the only place the core reads a file.  Everything wrong with the file is a
:class:`~gcs_planner.errors.GeodataError` naming the file, the feature index and the field:

* missing/unreadable file, bad UTF-8, bad JSON (with line and column);
* a top level that is not a ``FeatureCollection``, ``features`` that is not a list;
* a ``crs`` member naming anything but WGS84 lon/lat (``CRS84`` / ``EPSG:4326``);
* a feature that is not a ``Feature``, geometry that is missing, empty, not a ``Polygon`` /
  ``MultiPolygon``, has malformed positions, non-finite or out-of-range coordinates
  (lon ∉ [-180, 180], lat ∉ [-90, 90]) or rings with fewer than 3 distinct positions;
* an unreadable height property (see :mod:`gcs_planner.maps.heights`).

Invalid but repairable rings (self-intersections, unclosed rings, wrong orientation, duplicate
points) are repaired and counted, never shrinking the building: a self-intersecting shell
becomes its convex hull, crossing holes are dropped, parts are united; a ring that repairs to
no area is rejected with its feature index.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from gcs_planner.checkpoints import checkpoint
from gcs_planner.errors import GeodataError
from gcs_planner.inputfiles import read_input_bytes
from gcs_planner.maps import fastjson
from gcs_planner.maps.bulkrings import plain_rings, property_key_counts
from gcs_planner.maps.crs import (  # noqa: F401 - re-exported: the names the loader had
    CONVERT_HINT,
    PROJECTED_MIN_ABS,
    WGS84_CRS_NAMES,
    _check_crs,
    _out_of_range_hint,
    describe_crs,
)
from gcs_planner.maps.heights import HeightField, HeightInfo, HeightSource, read_height

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Building:
    """One building footprint read from the map.

    Attributes
    ----------
    index : int
        Position of the feature in the file's ``features`` (for messages).
    footprint_lonlat : Polygon or MultiPolygon
        Valid footprint, WGS84 degrees (x = lon, y = lat).
    height : HeightInfo
        Height facts from the properties.
    name : str or None
        ``name`` property if any.
    repaired : bool
        True when the geometry needed ``make_valid`` (or ring closing).
    """

    index: int
    footprint_lonlat: Polygon | MultiPolygon
    height: HeightInfo
    name: str | None = None
    repaired: bool = False


@dataclass(frozen=True)
class CityMap:
    """A validated city map: building footprints in WGS84 lon/lat with their height facts."""

    path: str | None
    buildings: tuple[Building, ...]
    features_read: int
    repaired_count: int
    name: str | None = None
    properties: Mapping[str, Any] = field(default_factory=dict, compare=False)
    #: property key → number of features that have it (for "which keys does the file have")
    property_keys: Mapping[str, int] = field(default_factory=dict, compare=False)
    #: gcs_planner.maps.area.footprints_enu's projection of the last frame asked for
    _enu: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    @property
    def unknown_height_count(self) -> int:
        """Buildings with no readable height (none of the known or given height properties)."""
        return sum(b.height.source is HeightSource.UNKNOWN for b in self.buildings)

    def height_report(self) -> str | None:
        """A warning line when buildings have no readable height (None when all have one);
        names the property keys the file has when most have none."""
        unknown = self.unknown_height_count
        if not unknown:
            return None
        total = len(self.buildings)
        line = f"{unknown} of {total} buildings have no readable height"
        if unknown * 2 > total:
            keys = ", ".join(f"{k} ({n})" for k, n in sorted(
                self.property_keys.items(), key=lambda kv: (-kv[1], kv[0]))[:15])
            line = (f"WARNING: {line}: none of the known height properties was found "
                    f"(height, height_m, height_ft, height_roof, heightroof, render_height, "
                    f"building:levels, num_floors, levels, ...); the file's property keys are: "
                    f"{keys or 'none'}; name the right one with --height-field NAME[:UNIT], or "
                    f"choose --unknown-height obstacle|ignore|VALUE")
        return line

    @property
    def bbox_lonlat(self) -> tuple[float, float, float, float]:
        """(min_lon, min_lat, max_lon, max_lat) of all footprints, degrees."""
        if not self.buildings:
            raise GeodataError("the map has no buildings", path=self.path, field="features")
        bounds = shapely.bounds([b.footprint_lonlat for b in self.buildings])
        return (float(bounds[:, 0].min()), float(bounds[:, 1].min()),
                float(bounds[:, 2].max()), float(bounds[:, 3].max()))


def load_map(path: str | Path, *, height_fields: tuple[HeightField, ...] = ()) -> CityMap:
    """Read a GeoJSON FeatureCollection of building footprints.

    Parameters
    ----------
    path : str or Path
        GeoJSON file (RFC 7946, WGS84 lon/lat).

    Raises
    ------
    GeodataError
        Anything wrong with the file (see the module docstring).
    """
    name = str(path)
    try:
        raw = read_input_bytes(path)
    except FileNotFoundError:
        raise GeodataError("file not found", path=name) from None
    except OSError as exc:
        raise GeodataError(f"cannot read: {exc.strerror or exc}", path=name) from None
    doc = fastjson.decode(raw)
    if doc is not fastjson.FALLBACK:
        return parse_feature_collection(doc, path=name, height_fields=height_fields)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise GeodataError(f"not UTF-8 text (byte {exc.start})", path=name) from None
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise GeodataError(f"bad JSON at line {exc.lineno} column {exc.colno}: {exc.msg}",
                           path=name) from None
    except (ValueError, RecursionError) as exc:
        raise GeodataError(f"bad JSON: {exc}", path=name) from None
    return parse_feature_collection(doc, path=name, height_fields=height_fields)


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not valid JSON")


def parse_feature_collection(doc: Any, *, path: str | None = None,
                             height_fields: tuple[HeightField, ...] = ()) -> CityMap:
    """Validate a decoded GeoJSON document and return the :class:`CityMap` (see ``load_map``)."""
    if not isinstance(doc, dict):
        raise GeodataError(f"top level must be a JSON object, got {type(doc).__name__}",
                           path=path, field="type")
    if doc.get("type") != "FeatureCollection":
        raise GeodataError(f"expected type 'FeatureCollection', got {doc.get('type')!r}",
                           path=path, field="type")
    _check_crs(doc.get("crs"), path=path, index=None)
    features = doc.get("features")
    if not isinstance(features, list):
        raise GeodataError("'features' must be a list", path=path, field="features")
    buildings = []
    repaired = 0
    pending: list[_Pending] = []
    plain = plain_rings(features)  # one-ring polygons, validated together
    for index, feature in enumerate(features):
        if not index & 255:
            checkpoint("reading features")
        hit = plain.get(index)
        if hit is not None:
            building = _Pending(index=index, shell=hit[0], fixed=hit[2],
                                properties=feature.get("properties"),
                                multi=feature["geometry"]["type"] == "MultiPolygon", xy=hit[1])
        else:
            building = _parse_feature(feature, index=index, path=path,
                                      height_fields=height_fields, defer=True)
        if isinstance(building, _Pending):
            building.slot = len(buildings)
            pending.append(building)
            buildings.append(None)
        else:
            repaired += building.repaired
            buildings.append(building)
    keys = property_key_counts(features)
    for slot, building in _build_pending(pending, path=path, height_fields=height_fields):
        repaired += building.repaired
        buildings[slot] = building
    if repaired:
        log.info("%s: repaired %d invalid footprint(s)", path, repaired)
    name = doc.get("name") if isinstance(doc.get("name"), str) else None
    return CityMap(path=path, buildings=tuple(buildings), features_read=len(features),
                   repaired_count=repaired, name=name, property_keys=keys)


def _parse_feature(feature: Any, *, index: int, path: str | None,
                   height_fields: tuple[HeightField, ...] = (),
                   defer: bool = False) -> Building | _Pending:
    if not isinstance(feature, dict) or feature.get("type") != "Feature":
        got = feature.get("type") if isinstance(feature, dict) else type(feature).__name__
        raise GeodataError(f"expected a 'Feature', got {got!r}", path=path,
                           feature_index=index, field="type")
    _check_crs(feature.get("crs"), path=path, index=index)
    properties = feature.get("properties")
    if properties is not None and not isinstance(properties, dict):
        raise GeodataError("'properties' must be an object or null", path=path,
                           feature_index=index, field="properties")
    geometry = feature.get("geometry")
    if geometry is None:
        raise GeodataError("missing geometry", path=path, feature_index=index, field="geometry")
    if not isinstance(geometry, dict):
        raise GeodataError("geometry must be an object", path=path, feature_index=index,
                           field="geometry")
    gtype = geometry.get("type")
    coords = geometry.get("coordinates")
    where = {"path": path, "feature_index": index}
    if gtype not in ("Polygon", "MultiPolygon"):
        raise GeodataError(f"a building must be a Polygon or MultiPolygon, got {gtype!r}",
                           field="geometry.type", **where)
    if not isinstance(coords, list) or not coords:
        raise GeodataError("empty geometry", field="geometry.coordinates", **where)
    polygons = [coords] if gtype == "Polygon" else coords
    if defer and len(polygons) == 1 and isinstance(polygons[0], list) and len(polygons[0]) == 1:
        shell, fixed = _ring(polygons[0][0], where=where, what="polygon 0 exterior ring")
        return _Pending(index=index, shell=shell, fixed=fixed, properties=properties,
                        multi=gtype == "MultiPolygon")
    parts = []
    repaired = False
    for p_index, rings in enumerate(polygons):
        if not isinstance(rings, list) or not rings:
            raise GeodataError(f"polygon {p_index} has no rings", field="geometry.coordinates",
                               **where)
        shell, fixed = _ring(rings[0], where=where, what=f"polygon {p_index} exterior ring")
        holes = []
        for r_index, ring in enumerate(rings[1:], start=1):
            hole, hole_fixed = _ring(ring, where=where, what=f"polygon {p_index} ring {r_index}")
            holes.append(hole)
            fixed |= hole_fixed
        repaired |= fixed
        try:
            parts.append(Polygon(shell, holes))
        except (shapely.errors.GEOSException, ValueError) as exc:
            raise GeodataError(f"polygon {p_index}: {exc}", field="geometry.coordinates",
                               **where) from None
    return _finish_building(parts, None, repaired, index=index, path=path,
                            properties=properties, height_fields=height_fields)


def _finish_building(parts: list[Polygon], valid: bool | None, repaired: bool, *, index: int,
                     path: str | None, properties: Mapping[str, Any] | None,
                     height_fields: tuple[HeightField, ...], span_ok: bool = False,
                     area_ok: bool = False) -> Building:
    """The :class:`Building` of a feature's polygons: repaired (never shrunk) when invalid,
    checked for area and span, with its height.  ``valid`` / ``span_ok`` / ``area_ok``:
    already known from a vectorised check (None / False: check here)."""
    where = {"path": path, "feature_index": index}
    if valid and span_ok and area_ok and len(parts) == 1:  # all known from vectorised checks
        return _building(parts[0], repaired, index, path, properties, height_fields)
    try:
        geom: Polygon | MultiPolygon | None = (
            parts[0] if len(parts) == 1 else MultiPolygon(parts))
        if not (geom.is_valid if valid is None else valid):
            geom = _repair_never_shrinking(parts)
            repaired = True
            span_ok = False
    except shapely.errors.GEOSException as exc:
        raise GeodataError(f"geometry cannot be repaired: {exc}", field="geometry.coordinates",
                           **where) from None
    if geom is None or geom.is_empty or geom.area <= 0.0:
        raise GeodataError("invalid footprint that cannot be repaired to a polygon with area",
                           field="geometry.coordinates", **where)
    if not span_ok:
        _check_span(geom, where)
    return _building(geom, repaired, index, path, properties, height_fields)


def _building(geom, repaired, index, path, properties, height_fields) -> Building:
    height = read_height(properties, index=index, path=path, fields=height_fields)
    name = properties.get("name") if properties else None
    return Building(index=index, footprint_lonlat=geom, height=height,
                    name=name if isinstance(name, str) else None, repaired=repaired)


@dataclass
class _Pending:
    """A one-ring Polygon feature whose ring is validated; its shapely geometry is built with
    every other one in one vectorised call (:func:`_build_pending`)."""

    index: int
    shell: list[tuple[float, float]]
    fixed: bool
    properties: Mapping[str, Any] | None
    multi: bool = False  # a MultiPolygon of one polygon (kept one, as the file has it)
    slot: int = -1
    #: the closed ring as floats, already checked (gcs_planner.maps.bulkrings); ``shell`` is
    #: then the ring as the file has it
    xy: np.ndarray | None = None


def _build_pending(pending: list[_Pending], *, path: str | None,
                   height_fields: tuple[HeightField, ...]):
    """(slot, Building) of every pending feature: rings, polygons, validity and spans in one
    vectorised shapely call each instead of one Python object per feature (a 14,000-building
    map: ~0.4 s instead of ~1.5 s)."""
    if not pending:
        return
    counts = np.fromiter((len(p.shell if p.xy is None else p.xy) for p in pending), int,
                         len(pending))
    owner = np.repeat(np.arange(len(pending)), counts)
    try:
        if all(p.xy is not None for p in pending):
            coords = np.concatenate([p.xy for p in pending])
        else:
            coords = np.array([pt for p in pending for pt in
                               (p.shell if p.xy is None else p.xy.tolist())],
                              float).reshape(-1, 2)
    except OverflowError:  # an integer of hundreds of digits: found and named one by one
        coords = None
    bad = (np.ones(len(pending), bool) if coords is None else np.bincount(
        owner[~(np.isfinite(coords).all(axis=1) & (np.abs(coords[:, 0]) <= 180.0)
                & (np.abs(coords[:, 1]) <= 90.0))], minlength=len(pending)) > 0)
    for k in np.flatnonzero(bad):  # raises, naming the feature and the position
        p = pending[int(k)]
        _checked_positions([list(pt) for pt in p.shell], what="polygon 0 exterior ring",
                           where={"path": path, "feature_index": p.index})
    try:
        if coords is None:
            raise ValueError("coordinates out of range")
        rings = shapely.linearrings(coords, indices=owner)
        polys = shapely.polygons(rings)
    except (shapely.errors.GEOSException, ValueError):
        polys = None  # built one by one below, where the error names the feature
    if polys is not None:
        valid = shapely.is_valid(polys)
        b = shapely.bounds(polys)
        lat = np.radians((b[:, 1] + b[:, 3]) / 2)
        span = np.hypot(np.radians(b[:, 2] - b[:, 0]) * np.cos(lat) * 6_371_008.8,
                        np.radians(b[:, 3] - b[:, 1]) * 6_371_008.8)
        span_ok = span <= FOOTPRINT_SPAN_LIMIT_M
        has_area = shapely.area(polys) > 0.0
        # every check passed: the Building at once (the common case, one Python call)
        done = (valid & span_ok & has_area).tolist()
        poly_list = polys.tolist()
    for k, p in enumerate(pending):
        if polys is not None and done[k] and not p.multi:
            yield p.slot, _building(poly_list[k], p.fixed, p.index, path, p.properties,
                                    height_fields)
            continue
        if polys is None:
            try:
                parts = [Polygon(p.shell if p.xy is None else p.xy)]
            except (shapely.errors.GEOSException, ValueError) as exc:
                raise GeodataError(f"polygon 0: {exc}", field="geometry.coordinates", path=path,
                                   feature_index=p.index) from None
            ok, sp, big = None, False, False
        else:
            parts, ok, sp, big = [polys[k]], bool(valid[k]), bool(span_ok[k]), bool(has_area[k])
        if p.multi and ok:
            parts = [MultiPolygon(parts)]
        yield p.slot, _finish_building(parts, ok, p.fixed, index=p.index, path=path,
                                       properties=p.properties, height_fields=height_fields,
                                       span_ok=sp, area_ok=big)


#: Largest footprint accepted, across its bounding box (m).  The largest buildings are about
#: 2 km long; a footprint spanning more is a stray vertex (lon 0, (0, 0)), not a building.
FOOTPRINT_SPAN_LIMIT_M = 20_000.0


def _check_span(geom: Any, where: dict) -> None:
    w, s, e, n = geom.bounds
    lat = math.radians((s + n) / 2)
    dx = math.radians(e - w) * math.cos(lat) * 6_371_008.8
    dy = math.radians(n - s) * 6_371_008.8
    span = math.hypot(dx, dy)
    if span > FOOTPRINT_SPAN_LIMIT_M:
        xy = shapely.get_coordinates(geom)
        mlon, mlat = np.median(xy[:, 0]), np.median(xy[:, 1])
        far = int(np.argmax(np.hypot((xy[:, 0] - mlon) * math.cos(lat), xy[:, 1] - mlat)))
        raise GeodataError(
            f"footprint spans {span / 1000:.0f} km, more than {FOOTPRINT_SPAN_LIMIT_M / 1000:.0f} "
            f"km: position [{xy[far, 0]:.7g}, {xy[far, 1]:.7g}] (lon, lat) is far from the others "
            f"(a stray vertex at lon 0 or (0, 0)?)", field="geometry.coordinates", **where)


def _ring(ring: Any, *, where: dict, what: str) -> tuple[list[tuple[float, float]], bool]:
    """Validate one linear ring; returns its (lon, lat) positions and whether it was closed."""
    field_name = "geometry.coordinates"
    if not isinstance(ring, list):
        raise GeodataError(f"{what} must be a list of positions", field=field_name, **where)
    points = _plain_ring(ring)
    if points is None:
        points = _checked_positions(ring, where=where, what=what)
    if len(set(points)) < 3:
        raise GeodataError(f"{what} has fewer than 3 distinct positions", field=field_name,
                           **where)
    closed = points[0] == points[-1]
    if not closed:
        points.append(points[0])
    return points, not closed


_NUMBER_TYPES = frozenset({float, int})


def _plain_ring(ring: list) -> list[tuple[float, float]] | None:
    """The positions of a ring of plain [lon, lat] number pairs (their ranges are checked for
    all rings at once in :func:`_build_pending`); None for anything else (then
    :func:`_checked_positions` names the fault)."""
    # set-of-types tests run in C (a 14,000-building map: 88,000 positions)
    if not ring or set(map(type, ring)) != _LIST_TYPE or set(map(len, ring)) != _PAIR_LEN:
        return None
    points = list(map(tuple, ring))
    lons, lats = zip(*points, strict=True)
    if not (set(map(type, lons)) | set(map(type, lats))) <= _NUMBER_TYPES:
        return None
    return points


_LIST_TYPE = {list}
_PAIR_LEN = {2}


def _checked_positions(ring: list, *, where: dict, what: str) -> list[tuple[float, float]]:
    """Each position of ``ring`` checked in turn: the first bad one raises, named."""
    field_name = "geometry.coordinates"
    points = []
    for pos in ring:
        if (not isinstance(pos, list) or not 2 <= len(pos) <= 3
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in pos)):
            raise GeodataError(f"{what}: bad position {pos!r} (expected [lon, lat])",
                               field=field_name, **where)
        try:
            lon, lat = float(pos[0]), float(pos[1])
        except OverflowError:  # an integer of hundreds of digits
            raise GeodataError(f"{what}: coordinate out of range (an integer of "
                               f"{max(len(str(v)) for v in pos)} digits)", field=field_name,
                               **where) from None
        if not (math.isfinite(lon) and math.isfinite(lat)):
            raise GeodataError(f"{what}: non-finite coordinate {pos!r}", field=field_name, **where)
        if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            raise GeodataError(f"{what}: {_out_of_range_hint(lon, lat)}",
                               field=field_name, **where)
        points.append((lon, lat))
    return points


def _repair_never_shrinking(parts: list[Polygon]) -> Polygon | MultiPolygon | None:
    """A valid footprint that covers at least what the invalid one meant: each part's shell as
    a polygon (its holes dropped: obstacles fill holes anyway, and a crossing hole must not
    cut the building), a self-intersecting shell (a bow-tie, two swapped vertices) replaced by
    its convex hull (``make_valid`` would keep only the lobes and lose area), and the parts
    united.  Never smaller than any reading of the ring."""
    out = []
    for part in parts:
        shell = Polygon(part.exterior)
        if not shell.is_valid:
            hull = shell.convex_hull
            lobes = _polygonal(shapely.make_valid(shell))
            shell = hull if lobes is None else _polygonal(shapely.union_all([hull, lobes]))
        if shell is not None and not shell.is_empty:
            out.append(shell)
    if not out:
        return None
    return _polygonal(shapely.union_all(out))


def _polygonal(geom: Any) -> Polygon | MultiPolygon | None:
    """The polygonal part of a (repaired) geometry, or None."""
    if isinstance(geom, (Polygon, MultiPolygon)):
        return geom
    polys = [g for g in getattr(geom, "geoms", []) if isinstance(g, (Polygon, MultiPolygon))]
    if not polys:
        return None
    merged = shapely.unary_union(polys)
    return merged if isinstance(merged, (Polygon, MultiPolygon)) else None
