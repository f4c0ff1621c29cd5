"""``gcs-planner map info|show MAP``: what a city map holds, and a picture of it.

``map info`` reports features read, heights by source, obstacles before and after merging,
merged/dropped counts, the area, the bounding box and the ENU origin (``--json`` for scripts).
``map show`` writes a PNG: buildings coloured by height, obstacles outlined, the area box.

Area and origin: the embedded ``geodata/chicago_loop.geojson`` (or ``--preset chicago-paper``)
uses the paper's 5600 × 2800 ft area with its south-west corner as origin; any other map uses the
bounding box of its features with the origin at the box's south-west corner, unless ``--origin``
is given (then the area is still the features' bounding box, in that frame).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.limits import check_range
from gcs_planner.units import m_to_ft, parse_length_m

PRESET_CHOICES = ("auto", "chicago-paper", "none")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("map", help="inspect a city map (info) or draw it (show)",
                       description="Inspect or draw a GeoJSON city map.")
    msub = p.add_subparsers(dest="map_command", metavar="{info,show}", parser_class=type(p))
    info = msub.add_parser("info", help="features, heights by source, obstacles, area, origin")
    _common(info)
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=run_info)
    show = msub.add_parser("show", help="write a PNG of the map")
    _common(show)
    show.add_argument("--out", required=True, metavar="FILE.png", help="output PNG")
    show.add_argument("--title", default=None, help="figure title")
    show.set_defaults(func=run_show)
    p.set_defaults(func=_missing_sub(p))


def _missing_sub(parser: argparse.ArgumentParser):
    def run(args: argparse.Namespace) -> int:
        parser.print_help(sys.stderr)
        return 2
    return run


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("map", metavar="MAP", help="GeoJSON FeatureCollection of buildings (lon/lat)")
    p.add_argument("--alt-cap", default="600ft", help="altitude cap (default 600ft)")
    p.add_argument("--vertical-margin", default="50ft",
                   help="margin below the cap; taller buildings are obstacles (default 50ft)")
    p.add_argument("--level-height", default="4m", help="height per storey (default 4m)")
    p.add_argument("--unknown-height", default="obstacle",
                   choices=("obstacle", "ignore", "error"),
                   help="buildings without height (default obstacle)")
    p.add_argument("--min-area", default=1.0, type=float, metavar="M2",
                   help="drop obstacle slivers smaller than this, m² (default 1)")
    p.add_argument("--origin", default=None, metavar="LAT,LON",
                   help="ENU origin in degrees (default: preset, or the map's south-west corner)")
    p.add_argument("--preset", default="auto", choices=PRESET_CHOICES,
                   help="area/origin preset; auto = chicago-paper for the embedded map")


@dataclass(frozen=True)
class _Loaded:
    city: Any
    obstacle_map: Any
    area_source: str
    level_height_m: float
    alt_cap_m: float
    vertical_margin_m: float
    unknown_height: str


def parse_origin(text: str) -> GeoPoint:
    """``"41.8799,-87.63795"`` → GeoPoint (ConfigError naming ``--origin`` otherwise)."""
    parts = [s.strip() for s in text.split(",")]
    try:
        if len(parts) != 2:
            raise ValueError
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(f"--origin: expected LAT,LON in degrees, got {text!r}") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90
            and -180 <= lon <= 180):
        raise ConfigError(f"--origin: latitude/longitude out of range in {text!r}")
    return GeoPoint(lat, lon)


def _is_embedded_chicago(path: Path) -> bool:
    from gcs_planner.maps import default_geodata_dir
    from gcs_planner.presets import CHICAGO_PAPER

    try:
        return path.resolve() == (default_geodata_dir() / CHICAGO_PAPER.map_file).resolve()
    except OSError:
        return False


def _load(args: argparse.Namespace) -> _Loaded:
    from gcs_planner.maps import UnknownHeight, build_obstacles, load_map, paper_area_m
    from gcs_planner.presets import CHICAGO_PAPER

    alt_cap_m = check_range("alt_cap", parse_length_m(args.alt_cap, "--alt-cap"), "--alt-cap")
    margin_m = check_range("vertical_margin",
                           parse_length_m(args.vertical_margin, "--vertical-margin"),
                           "--vertical-margin")
    level_m = check_range("level_height", parse_length_m(args.level_height, "--level-height"),
                          "--level-height")
    if level_m <= 0:
        raise ConfigError(f"--level-height must be > 0, got {args.level_height!r}")
    if alt_cap_m - margin_m <= 0:
        raise ConfigError("--alt-cap must be larger than --vertical-margin")
    if not (math.isfinite(args.min_area) and args.min_area >= 0):
        raise ConfigError(f"--min-area must be >= 0, got {args.min_area!r}")
    path = Path(args.map)
    city = load_map(path)
    use_preset = args.preset == "chicago-paper" or (
        args.preset == "auto" and _is_embedded_chicago(path))
    if args.origin is not None:
        origin = parse_origin(args.origin)
    elif use_preset:
        origin = GeoPoint(CHICAGO_PAPER.origin_lat_deg, CHICAGO_PAPER.origin_lon_deg)
    else:
        min_lon, min_lat, _, _ = city.bbox_lonlat
        origin = GeoPoint(min_lat, min_lon)
    area = paper_area_m(CHICAGO_PAPER.width_m, CHICAGO_PAPER.height_m) if use_preset else None
    om = build_obstacles(
        city, frame=LocalFrame(origin.lat_deg, origin.lon_deg), area_m=area,
        alt_cap_m=alt_cap_m, vertical_margin_m=margin_m, level_height_m=level_m,
        unknown_height=UnknownHeight.parse(args.unknown_height), min_area_m2=args.min_area)
    return _Loaded(city, om, "preset chicago-paper" if use_preset else "features bbox",
                   level_m, alt_cap_m, margin_m, args.unknown_height)


def info_dict(loaded: _Loaded) -> dict[str, Any]:
    """The ``map info --json`` document."""
    city, om = loaded.city, loaded.obstacle_map
    s = om.summary
    minx, miny, maxx, maxy = om.area.bounds
    bbox = city.bbox_lonlat if city.buildings else None
    return {
        "map": city.path,
        "features_read": s.features_read,
        "buildings": len(city.buildings),
        "repaired": s.repaired,
        "heights_by_source": s.heights_by_source,
        "level_height_m": loaded.level_height_m,
        "unknown_height": {"policy": loaded.unknown_height,
                           "as_obstacle": s.unknown_height_as_obstacle,
                           "ignored": s.unknown_height_ignored},
        "alt_cap_m": loaded.alt_cap_m,
        "vertical_margin_m": loaded.vertical_margin_m,
        "obstacle_cutoff_m": om.cutoff_m,
        "below_cutoff": s.below_cutoff,
        "obstacles_before_merge": s.obstacles_before_merge,
        "obstacles": s.obstacles,
        "merged": s.merged,
        "slivers_dropped": s.slivers_dropped,
        "outside_area": s.outside_area,
        "segments": s.segments,
        "area": {"source": loaded.area_source, "width_m": maxx - minx, "height_m": maxy - miny,
                 "area_m2": om.area.area, "bounds_m": [minx, miny, maxx, maxy]},
        "bbox_lonlat": None if bbox is None else {
            "min_lon_deg": bbox[0], "min_lat_deg": bbox[1],
            "max_lon_deg": bbox[2], "max_lat_deg": bbox[3]},
        "origin": {"lat_deg": om.frame.origin_lat_deg, "lon_deg": om.frame.origin_lon_deg},
    }


def _text(d: dict[str, Any]) -> str:
    a = d["area"]
    lines = [
        f"map            {d['map']}",
        f"features read  {d['features_read']}  (repaired {d['repaired']})",
        "heights        " + ", ".join(f"{k} {v}" for k, v in d["heights_by_source"].items() if v)
        + f"  (storeys x {d['level_height_m']:.2f} m)",
        f"cut-off        > {d['obstacle_cutoff_m']:.1f} m ({m_to_ft(d['obstacle_cutoff_m']):.0f} ft)"
        f" = cap {d['alt_cap_m']:.1f} m - margin {d['vertical_margin_m']:.1f} m",
        f"obstacles      {d['obstacles_before_merge']} buildings above the cut-off -> "
        f"{d['obstacles']} polygons after merging ({d['merged']} merged, "
        f"{d['slivers_dropped']} slivers dropped, {d['outside_area']} outside the area, "
        f"{d['segments']} segments)",
        f"unknown height {d['unknown_height']['as_obstacle']} as obstacles, "
        f"{d['unknown_height']['ignored']} ignored (policy {d['unknown_height']['policy']})",
        f"area           {a['width_m']:.1f} x {a['height_m']:.1f} m ({a['source']})",
    ]
    if d["bbox_lonlat"]:
        b = d["bbox_lonlat"]
        lines.append(f"bbox           lon {b['min_lon_deg']:.6f} .. {b['max_lon_deg']:.6f}, "
                     f"lat {b['min_lat_deg']:.6f} .. {b['max_lat_deg']:.6f}")
    o = d["origin"]
    lines.append(f"ENU origin     {o['lat_deg']:.6f}, {o['lon_deg']:.6f}")
    return "\n".join(lines)


def run_info(args: argparse.Namespace) -> int:
    d = info_dict(_load(args))
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(_text(d))
    return 0


def run_show(args: argparse.Namespace) -> int:
    from gcs_planner.figures.map import plot_city_map

    loaded = _load(args)
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    markers = ()
    if loaded.area_source.startswith("preset"):
        from gcs_planner.presets import CHICAGO_PAPER as P

        markers = ((P.start_xy_m, "paper start (200, 200) ft"),
                   (P.goal_xy_m, "paper goal (2630, 2650) ft"))
    plot_city_map(out, loaded.city, loaded.obstacle_map, level_height_m=loaded.level_height_m,
                  title=args.title, markers=markers)
    om = loaded.obstacle_map
    print(f"wrote {out}: {len(loaded.city.buildings)} buildings, {len(om.obstacles)} obstacles "
          f"above {om.cutoff_m:.1f} m")
    return 0
