"""``gcs-planner plan``: one plan, seed or optimal, with every output file."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from gcs_planner.enums import Scenario, SearchMode
from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint
from gcs_planner.limits import check_range
from gcs_planner.mission.convert import EndAction
from gcs_planner.mission.items import Firmware, VehicleKind
from gcs_planner.service.request import (
    PRESETS,
    FenceMode,
    Method,
    PlanRequest,
    parse_position,
)
from gcs_planner.units import parse_length_m


def add_plan_options(p: argparse.ArgumentParser) -> None:
    """Options shared by ``plan`` and ``serve`` requests."""
    p.add_argument("--map", help="GeoJSON city map (default: the preset's)")
    p.add_argument("--preset", choices=sorted(PRESETS), help="fill in the paper's query")
    p.add_argument("--start", help="'LAT,LON' or local 'X,Y' with units ('200ft,200ft')")
    p.add_argument("--goal", help="'LAT,LON' or local 'X,Y' with units ('2630ft,2650ft')")
    p.add_argument("--method", default="optimal", help="seed | optimal (default optimal)")
    p.add_argument("--scenario", default="heading", help="heading | speed (default heading)")
    p.add_argument("--search", default="best",
                   help="channel search: first (the paper's Triplanner) | best (default)")
    p.add_argument("--radius", help="seed clearance radius, e.g. 68ft (default: turn radius)")
    p.add_argument("--alt-cap", default=None, help="altitude cap (default 600ft)")
    p.add_argument("--vertical-margin", default=None, help="margin below the cap (default 50ft)")
    p.add_argument("--cruise-alt", default=None,
                   help="cruise altitude, above home ('120m', '120m:home') or above mean sea "
                   "level ('350m:amsl', needs --home-elevation) (default: the profile's, else "
                   "the cap)")
    p.add_argument("--home-elevation", default=None,
                   help="ground elevation of home AMSL, to convert an AMSL cruise altitude")
    p.add_argument("--level-height", default=None, help="storey height for levels (default 4m)")
    p.add_argument("--origin", help="ENU origin 'LAT,LON' (default: preset's or map SW corner)")
    p.add_argument("--area", help="area size 'WIDTH,HEIGHT' east/north of the origin ('5600ft,2800ft')")
    p.add_argument("--firmware", default="ardupilot", help="px4 | ardupilot (default ardupilot)")
    p.add_argument("--vehicle", default=None,
                   help="plane | copter: mission conventions (default: the profile's kind)")
    add_profile_options(p)
    p.add_argument("--height-field", action="append", default=None, metavar="NAME[:UNIT]",
                   help="building height property, repeatable, in order of precedence "
                   "(e.g. ref_height_m, height_roof:ft); before the known schemas")
    p.add_argument("--unknown-height", default=None, metavar="obstacle|ignore|VALUE",
                   help="buildings without a readable height: obstacle (default), ignore, or "
                   "assume a height (e.g. 30m)")
    p.add_argument("--safety-margin", default=None,
                   help="distance kept from every building on top of the clearance radius, "
                   "e.g. 8m (default: the profile's tracking error + --map-error, at least "
                   "5 m; the chicago-paper preset keeps the paper's 0 m, not for flight)")
    p.add_argument("--map-error", default=None,
                   help="horizontal position error of the map's footprints, part of the "
                   "default safety margin (default 2m)")
    p.add_argument("--end-action", default=None, metavar="rtl|land|loiter",
                   help="what the mission does at the goal: rtl (default; the vehicle's RTL "
                   "altitude must clear the buildings between goal and home), land "
                   "(NAV_LAND, refused with exit 3 naming the building when the landing comes "
                   "within the plan's clearance of any building of the map, whatever its "
                   "height: a copter's goal; a plane's straight-in approach from the last "
                   "waypoint and a 100 m rollout beyond the goal), or loiter "
                   "(NAV_LOITER_UNLIM)")
    p.add_argument("--fence", default=None, metavar="route|all|none",
                   help="geofence: the obstacles within the corridor plus twice the turn "
                   "radius of the route, and the area as an inclusion polygon (route, "
                   "default); every obstacle (all); no fence (none)")
    p.add_argument("--stage-budget", action="append", default=None, metavar="STAGE=SECONDS",
                   help="time budget of one stage of the plan, repeatable (stages: load, mesh, "
                   "seed, optimal, bounds, outputs; defaults 120, 120, 30, 300, 60, 120 s); a "
                   "stage past its budget stops with a clear error")
    p.add_argument("--no-blend", action="store_true",
                   help="speed scenario: do not also solve from the max-speed-radius corridor")


def _length(text: str, flag: str, range_name: str, profile=None) -> float:
    """A length flag in SI, within its sane range (:mod:`gcs_planner.limits`, narrowed by the
    vehicle profile)."""
    return check_range(range_name, parse_length_m(text, flag), flag, profile=profile)


def check_out_dir(path: Path, flag: str = "--out") -> Path:
    """``path`` as an output directory: absent (created when there is something to write) or
    an existing directory; checked before any work.

    Raises
    ------
    ConfigError
        ``path`` (or the nearest existing parent) exists and is not a directory
        (``/dev/null``, a regular file).
    """
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{flag}: {path} exists and is not a directory; give a directory "
                          "(it is created if absent)")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{flag}: {parent} is not a directory, so {path} cannot be created")
    return path


#: CLI flag → (profile field, help).  Values take units ("12m/s", "25deg/s").
PROFILE_FLAGS = {
    "max_speed": ("speed_max_m_s", "max speed, e.g. 12m/s or 30ft/s"),
    "min_speed": ("speed_min_m_s", "min speed, e.g. 3m/s"),
    "turn_rate": ("turn_rate_max_rad_s", "max heading rate, e.g. 25deg/s"),
    "heading_accel": ("heading_accel_max_rad_s2", "max heading acceleration, e.g. 1deg/s2"),
    "accel": ("accel_max_m_s2", "max speed rate, e.g. 2ft/s2"),
    "climb_rate": ("climb_rate_max_m_s", "max climb rate, e.g. 2.5m/s"),
    "descent_rate": ("descent_rate_max_m_s", "max descent rate, e.g. 1.5m/s"),
    "tracking_error": ("tracking_error_m", "path-tracking error to assume, e.g. 3m"),
    "fence_capacity": ("fence_capacity_items", "fence items the autopilot stores, e.g. 256"),
}


def add_profile_options(p: argparse.ArgumentParser) -> None:
    """The vehicle profile and per-field overrides (gcs_planner.vehicle)."""
    from gcs_planner.vehicle import BUILTIN_PROFILES

    p.add_argument("--vehicle-profile", default=None,
                   help=f"aircraft limits: {' | '.join(BUILTIN_PROFILES)} or FILE.toml:NAME "
                   "(default paper-group1, the paper's aircraft)")
    for flag, (_, text) in PROFILE_FLAGS.items():
        p.add_argument("--" + flag.replace("_", "-"), default=None, help=text)


def profile_from_args(args: argparse.Namespace):
    """The vehicle profile: ``--vehicle-profile`` (or the default) with the flags' overrides."""
    from gcs_planner.vehicle import load_vehicle_profile, parse_altitude, parse_profile_field

    profile = load_vehicle_profile(getattr(args, "vehicle_profile", None))
    changes: dict = {}
    for flag, (name, _) in PROFILE_FLAGS.items():
        text = getattr(args, flag, None)
        if text is None:
            continue
        what = "--" + flag.replace("_", "-")
        if name == "fence_capacity_items":
            try:
                changes[name] = int(str(text).strip())
            except ValueError:
                raise ConfigError(f"{what}: expected a whole number of items, "
                                  f"got {text!r}") from None
        else:
            changes[name] = parse_profile_field(name, text, what)
    if getattr(args, "cruise_alt", None):
        alt, datum = parse_altitude(args.cruise_alt, "--cruise-alt")
        changes["cruise_alt_m"] = alt
        changes["cruise_alt_datum"] = datum
    if changes:
        changes.setdefault("name", profile.name + "+flags")
        profile = profile.with_(**changes)
    return profile


def request_from_args(args: argparse.Namespace) -> PlanRequest:
    """Build a validated :class:`PlanRequest` from CLI arguments."""
    changes: dict = {}
    if args.map:
        changes["map_path"] = Path(args.map)
    if args.start:
        changes["start"] = parse_position(args.start, "--start")
    if args.goal:
        changes["goal"] = parse_position(args.goal, "--goal")
    changes["method"] = Method.parse(args.method)
    changes["scenario"] = Scenario.parse(args.scenario)
    changes["search"] = SearchMode.parse(args.search)
    profile = profile_from_args(args)
    changes["profile"] = profile
    if args.radius:
        changes["radius_m"] = _length(args.radius, "--radius", "radius", profile)
    if args.alt_cap:
        changes["alt_cap_m"] = _length(args.alt_cap, "--alt-cap", "alt_cap", profile)
    if args.vertical_margin:
        changes["vertical_margin_m"] = _length(args.vertical_margin, "--vertical-margin",
                                              "vertical_margin", profile)
    if getattr(args, "home_elevation", None):
        changes["home_elevation_m"] = check_range(
            "mission_alt", parse_length_m(args.home_elevation, "--home-elevation"),
            "--home-elevation")
    if args.level_height:
        changes["level_height_m"] = _length(args.level_height, "--level-height", "level_height")
    if args.origin:
        pos = parse_position(args.origin, "--origin")
        if pos.geo is None:
            raise ConfigError("--origin: expected 'LAT,LON' in degrees")
        changes["origin"] = GeoPoint(pos.geo.lat_deg, pos.geo.lon_deg)
    if args.area:
        parts = args.area.split(",")
        if len(parts) != 2:
            raise ConfigError(f"--area: expected 'WIDTH,HEIGHT', got {args.area!r}")
        changes["area_size_m"] = (_length(parts[0], "--area width", "area_side", profile),
                                  _length(parts[1], "--area height", "area_side", profile))
    changes["firmware"] = Firmware.parse(args.firmware)
    changes["vehicle"] = (profile.vehicle_kind if args.vehicle is None
                          else VehicleKind.parse(args.vehicle))
    changes["blend"] = not args.no_blend
    if getattr(args, "height_field", None):
        from gcs_planner.maps.heights import HeightField

        changes["height_fields"] = tuple(HeightField.parse(t) for t in args.height_field)
    if getattr(args, "unknown_height", None):
        text = args.unknown_height.strip().lower()
        changes["unknown_height"] = text if text in ("obstacle", "ignore", "error") else \
            parse_length_m(args.unknown_height, "--unknown-height")
    if getattr(args, "stage_budget", None):
        from gcs_planner.service.stages import parse_stage_budgets

        changes["stage_budgets_s"] = parse_stage_budgets(args.stage_budget)
    if args.safety_margin:
        changes["safety_margin_m"] = _length(args.safety_margin, "--safety-margin",
                                             "safety_margin", profile)
    if getattr(args, "map_error", None):
        changes["map_position_error_m"] = _length(args.map_error, "--map-error",
                                                  "safety_margin", profile)
    if getattr(args, "end_action", None):
        changes["end_action"] = EndAction.parse(args.end_action, "--end-action")
    if getattr(args, "fence", None):
        changes["fence"] = FenceMode.parse(args.fence, "--fence")
    if args.preset:
        return PRESETS[args.preset](**changes)
    missing = [n for n in ("map_path", "start", "goal") if n not in changes]
    if missing:
        flags = ", ".join("--" + n.split("_")[0] for n in missing)
        raise ConfigError(f"missing {flags} (or use --preset chicago-paper)")
    return PlanRequest(**changes)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan", help="plan a path (seed or optimal) and write plan files",
        description="Plan a minimum-time path among tall buildings and write plan.json, "
        "trajectory.csv, path.geojson, mission.plan/.waypoints/.kml, plan.png, states.png.",
    )
    add_plan_options(p)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--json", action="store_true", help="print plan.json to stdout")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--figures", default="background", choices=("wait", "background", "none"),
                   help="plan.png/states.png: drawn by a detached process once every other file "
                   "is written (background, default: the command returns sooner), before "
                   "plan.json (wait), or not at all (none)")
    p.add_argument("--no-figures", dest="figures", action="store_const", const="none",
                   help="same as --figures none (automation)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gcs_planner.plan import plan_document
    from gcs_planner.service.pipeline import run_plan

    request = request_from_args(args)

    def progress(stage: str, fraction: float, message: str) -> None:
        if not args.quiet and not args.json:
            print(f"[{fraction * 100:5.1f}%] {stage}: {message}", file=sys.stderr, flush=True)

    existed = Path(args.out).exists()
    out = check_out_dir(Path(args.out))
    try:
        bundle = run_plan(request, out, progress=progress, figures=args.figures)
    except BaseException:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a failed plan leaves no empty output folder behind
        raise
    if args.json:
        print(json.dumps(plan_document(bundle), indent=2))
    else:
        print(format_summary(bundle))
    if bundle.error:
        print(f"gcs-planner plan: {bundle.error}", file=sys.stderr)
    return bundle.exit_code


def _gap(value: float | None) -> str:
    return "" if value is None else f" (objective {value * 100:+.2f} %)"


def format_summary(bundle) -> str:
    """A short human summary of a plan bundle."""
    seed = bundle.seed
    s = bundle.summary
    lines = [
        f"status     {bundle.status.value}",
        f"obstacles  {s.obstacles_count} above {bundle.query.obstacle_cutoff_m:.1f} m",
        f"seed       R = {seed.radius_m:.2f} m, length {seed.length_m:.1f} m, "
        f"{seed.objective_s:.1f} s, query {seed.query_ms:.2f} ms, "
        f"{seed.corridor_triangles} corridor triangles",
    ]
    vp = bundle.profile
    if vp is not None:
        lines.append(f"vehicle    {vp.name}: {vp.speed_min_m_s:.2f}-{vp.speed_max_m_s:.2f} "
                     f"m/s, turn radius {vp.turn_radius_m:.2f} m at max speed")
    if seed.dynamically_feasible is False and seed.worst_violation is not None:
        lines.append(f"           not dynamically feasible as timed: "
                     f"{seed.worst_violation.describe()}")
    opt, v = bundle.optimal, bundle.verification
    if opt is not None and opt.objective_s is not None:
        compute = ""
        if opt.blend_candidates and opt.compute_time_s is not None:
            compute = f" ({opt.compute_time_s:.2f} s with every blended candidate)"
        lines.append(
            f"optimal    {opt.objective_s:.2f} s in {opt.solve_time_s:.2f} s{compute}, "
            f"verified {v.verified} (re-integration error "
            f"{v.max_reintegration_error_m:.3f} m, min obstacle distance "
            f"{v.min_obstacle_distance_m:.2f} m)"
        )
        if v.control_peak_excess_rel:
            lines.append(f"           controls exceed their limits between collocation points by "
                         f"up to {100 * v.control_peak_excess_rel:.1f} %, changing the heading "
                         f"rate / speed by {100 * (v.control_violation_rel or 0.0):.3f} % of "
                         f"its limit (at most 0.1 %)")
    b = bundle.bounds
    if b.lower_bound_s is not None:
        lines.append(f"lower bound {b.lower_bound_s:.2f} s (shortest obstacle-free path at max "
                     f"speed){_gap(bundle.gap_to_lower_bound)}")
    if b.corridor_bound_s is not None:
        lines.append(f"corridor bound {b.corridor_bound_s:.2f} s (shortest path inside the "
                     f"corridor at max speed){_gap(bundle.gap_to_corridor_bound)}")
    if b.seed_clearance_shortest_length_m is not None:
        lines.append(f"shortest path at the seed's clearance {b.seed_clearance_shortest_length_m:.1f}"
                     f" m ({b.seed_clearance_shortest_s:.2f} s at max speed; not a bound)")
    q = bundle.query
    lines.append(f"safety     {q.margin_note}")
    if bundle.mission is not None:
        end = f", ends in {q.end_action.upper()}" if q.end_action else ""
        lines.append(f"mission    {s.mission_items} items{end}, {s.fence_polygons} fence "
                     f"polygons ({s.fence_items} items, fence {q.fence_mode or 'all'})")
        notes = list(bundle.mission.notes) + list(bundle.fence.notes if bundle.fence else ())
        lines += [f"warning    {n.removeprefix('WARNING ')}" for n in notes
                  if n.startswith("WARNING ")]
    else:
        lines.append("mission    none")
    mi = s.map_input or {}
    if mi:
        unknown = mi.get("unknown_heights") or 0
        lines.append(f"map        {mi.get('buildings', 0)} buildings from "
                     f"{mi.get('features_read', 0)} features, {mi.get('repaired', 0)} "
                     f"footprint(s) repaired (never shrunk), {unknown} without a readable "
                     f"height")
    if s.stages:
        lines.append("stages     " + ", ".join(
            f"{k} {v.get('time_s', 0.0):.2f}/{v.get('budget_s', 0.0):g} s"
            + ("" if v.get("status") == "ok" else f" {v.get('status')}")
            + (" (reused)" if v.get("reused") else "") for k, v in s.stages.items()))
    lines.append(f"files      {', '.join(s.files)}")
    return "\n".join(lines)
