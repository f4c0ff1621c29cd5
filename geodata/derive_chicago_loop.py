"""Derive ``gcs_planner/geodata/chicago_loop.geojson`` (package data) from public facts (run by hand, not by the package).

Usage::

    .venv/bin/python geodata/derive_chicago_loop.py ../shared/geodata gcs_planner/geodata/chicago_loop.geojson

What it does (see geodata/README.md):

* every City of Chicago footprint (2018 extract) with >= 30 storeys (~120 m at 4 m/storey) or
  matched to a Wikipedia top-50 tower becomes one *approximate* polygon: per part, its minimum
  rotated rectangle when that lies within 4 m of the footprint, otherwise the footprint
  simplified with a 1.5 m tolerance; holes and parts under 20 m2 dropped; corners rounded to
  1e-6 deg (~0.1 m) -- a derived shape, not the city's ring;
* ``height_m`` is the Wikipedia architectural height when the tower is in the top-50 list,
  otherwise storeys x 4.0 m capped at 190 m (a building absent from the top-50 list is below
  the list's last entry, NBC Tower, 191 m);
* top-50 towers with no usable city record (built after the snapshot, or no storey count) get a
  hand-estimated rectangle centred on the Wikipedia coordinate (dimensions in TOWERS_BY_HAND).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import shapely
from shapely.geometry import Point, Polygon, mapping, shape

from gcs_planner.frames import LocalFrame

FRAME = LocalFrame(41.8835, -87.6300)
MIN_LEVELS = 30
LEVEL_HEIGHT_M = 4.0
CAP_NOT_LISTED_M = 190.0
#: area of the Wikipedia-listed region kept ("in and near" the paper's area), ENU of FRAME, m
KEEP_BOX = shapely.box(-1300.0, -1000.0, 1600.0, 1100.0)

CITY = "City of Chicago Building Footprints (2018 extract, Alek-S/chicago-traffic-visualizer)"
WIKI = "Wikipedia, List of tallest buildings in Chicago (via AllStreets/Chicago-Open-World)"

#: name -> (east-west size m, north-south size m, rotation deg CCW, note); the rectangle is
#: centred on the Wikipedia point shifted by SHIFT_M where the block is known better
TOWERS_BY_HAND = {
    "St. Regis Chicago": (40.0, 90.0, 0.0, "three linked towers in a north-south row"),
    "Salesforce Tower Chicago": (55.0, 45.0, 0.0, "Wolf Point South"),
    "The Legacy at Millennium Park": (30.0, 40.0, 0.0, "slender tower behind a retained facade"),
    "110 North Wacker": (55.0, 120.0, 0.0, "long slab along the river filling the block "
                         "between Washington and Randolph Streets"),
    "300 North LaSalle": (60.0, 55.0, 0.0, ""),
    "Aqua": (40.0, 55.0, 0.0, ""),
    "BMO Tower": (35.0, 65.0, 0.0, "over the Union Station tracks"),
    "150 North Riverside": (36.0, 64.0, 0.0, "upper floor plate (narrow base below)"),
    "Wolf Point East Tower": (30.0, 50.0, 0.0, ""),
    "OneEleven": (45.0, 30.0, 0.0, ""),
    "River East Center": (40.0, 55.0, 0.0, ""),
    "One Bennett Park": (30.0, 45.0, 0.0, ""),
    "400 Lake Shore Drive North Tower": (30.0, 40.0, 0.0, "under construction (2027)"),
    "One Chicago East Tower": (35.0, 50.0, 0.0, ""),
    "Lake Point Tower": (55.0, 55.0, 0.0, "three-wing Y plan, bounding square"),
}
#: name -> (east, north) metres from the Wikipedia point to the rectangle's centre
SHIFT_M = {"110 North Wacker": (0.0, 33.0)}  # Wikipedia point lies in the block's south half
#: top-50 towers whose Wikipedia point falls inside a city footprint with a stale storey count
USE_CONTAINING_FOOTPRINT = {
    "Franklin Center", "Blue Cross Blue Shield Tower", "155 North Wacker", "55 East Erie Street",
}


def to_enu(geom):
    return shapely.transform(geom, lambda xy: _enu(xy))


def _enu(xy):
    import numpy as np
    e, n, _ = FRAME.geodetic_to_enu(xy[:, 1], xy[:, 0])
    return np.column_stack([e, n])


def to_lonlat(geom):
    import numpy as np

    def f(xy):
        lat, lon, _ = FRAME.enu_to_geodetic(xy[:, 0], xy[:, 1])
        return np.column_stack([np.round(lon, 6), np.round(lat, 6)])
    return shapely.transform(geom, f)


def approximate(footprint_enu):
    """Each part: its minimum rotated rectangle when that is within 4 m of the footprint
    (Hausdorff), else the footprint simplified with a 1.5 m tolerance; holes dropped, parts
    under 20 m2 dropped.  Returns a Polygon or a MultiPolygon (records holding several towers)."""
    geom = shapely.unary_union(footprint_enu)
    parts = []
    for part in getattr(geom, "geoms", [geom]):
        part = Polygon(part.exterior)
        if part.area < 20.0:
            continue
        mrr = part.minimum_rotated_rectangle
        if part.hausdorff_distance(mrr) <= 4.0:
            parts.append(mrr)
            continue
        simple = part.simplify(1.5, preserve_topology=True)
        parts.append(simple if simple.is_valid else mrr)
    return parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)


def rectangle(cx, cy, w, h, rot_deg) -> Polygon:
    c, s = math.cos(math.radians(rot_deg)), math.sin(math.radians(rot_deg))
    pts = [(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)]
    return Polygon([(cx + c * x - s * y, cy + s * x + c * y) for x, y in pts])


def feature(geom_enu, props):
    geom = to_lonlat(geom_enu)
    if isinstance(geom, Polygon):
        geom = shapely.geometry.polygon.orient(geom, 1.0)
    else:
        geom = shapely.MultiPolygon([shapely.geometry.polygon.orient(g, 1.0) for g in geom.geoms])
    return {"type": "Feature", "properties": props, "geometry": mapping(geom)}


def main(shared: Path, out: Path) -> None:
    city = json.loads((shared / "chicago_loop_city_footprints_2018.geojson").read_text())
    ref = json.loads((shared / "chicago_tallest_reference_wikipedia.json").read_text())["buildings"]
    feats = []
    used_ref = set()
    polys = [(to_enu(shape(f["geometry"])), f["properties"]) for f in city["features"]]
    for ref_b in ref:
        x, y, _ = FRAME.geodetic_to_enu(ref_b["lat"], ref_b["lon"])
        ref_b["_pt"] = Point(float(x), float(y))
    for geom, p in polys:
        name = p.get("ref_name")
        if name is None and p["levels"] < MIN_LEVELS:
            continue
        if name is not None:
            rb = next(b for b in ref if b["name"] == name)
            used_ref.add(name)
            props = {"name": name, "height_m": float(rb["height_m"]),
                     "source": f"footprint: {CITY} record {p['source_id']} ({p['name'] or 'unnamed'}), "
                               f"approximated; height: {WIKI} (rank {rb['rank']})"}
        else:
            props = {"name": (p["name"] or "").title() or f"unnamed ({p['source_id']})",
                     "height_m": min(p["levels"] * LEVEL_HEIGHT_M, CAP_NOT_LISTED_M),
                     "building:levels": int(p["levels"]),
                     "source": f"footprint and storeys: {CITY} record {p['source_id']}, approximated; "
                               f"height estimated {LEVEL_HEIGHT_M} m/storey, capped {CAP_NOT_LISTED_M} m "
                               "(not in the Wikipedia top-50)"}
        feats.append(feature(approximate(geom), props))
    for rb in ref:
        name = rb["name"]
        if name in used_ref or not KEEP_BOX.contains(rb["_pt"]):
            continue
        src_pos = f"position and height: {WIKI} (rank {rb['rank']})"
        if name in USE_CONTAINING_FOOTPRINT:
            geom, p = next((g, p) for g, p in polys if g.contains(rb["_pt"]))
            props = {"name": name, "height_m": float(rb["height_m"]),
                     "source": f"{src_pos}; footprint: {CITY} record {p['source_id']} "
                               f"({p['name']}, storeys {p['levels']} stale), approximated"}
            feats.append(feature(approximate(geom), props))
        elif name in TOWERS_BY_HAND:
            w, h, rot, note = TOWERS_BY_HAND[name]
            props = {"name": name, "height_m": float(rb["height_m"]),
                     "source": f"{src_pos}; footprint: hand-estimated {w:.0f} x {h:.0f} m rectangle "
                               f"centred on the Wikipedia point{', ' + note if note else ''}"}
            dx, dy = SHIFT_M.get(name, (0.0, 0.0))
            if dx or dy:
                props["source"] += f"; shifted {dx:.0f} m east, {dy:.0f} m north"
            feats.append(feature(rectangle(rb["_pt"].x + dx, rb["_pt"].y + dy, w, h, rot),
                                 props))
        else:
            raise SystemExit(f"no footprint rule for {name}")
        used_ref.add(name)
    doc = {"type": "FeatureCollection", "name": "chicago_loop",
           "description": "Towers of downtown Chicago above ~120 m, approximate footprints "
                          "(see geodata/README.md)",
           "features": feats}
    text = json.dumps(doc, indent=None, separators=(",", ":"))
    out.write_text(text.replace('{"type":"Feature"', '\n{"type":"Feature"') + "\n")
    print(f"wrote {out}: {len(feats)} features")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
