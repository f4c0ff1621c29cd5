"""Writing a :class:`~gcs_planner.plan.bundle.PlanBundle` to a plan directory and reading it back.

:func:`write_bundle` and :func:`read_bundle` are the only code that opens the files of a plan
directory (:mod:`gcs_planner.plan.layout` names them, :mod:`gcs_planner.plan.schema` holds
``plan.json``'s keys).

``trajectory.csv`` has one row per sample, columns :data:`TRAJECTORY_COLUMNS` (SI, ENU; heading
wrapped to (-π, π], counter-clockwise from east).  Its interpolation rule: states
(``x_m``, ``y_m``, ``heading_rad``, ``heading_rate_rad_s``, ``speed_m_s``) are continuous and
interpolate linearly between rows; the controls (``u_heading_accel_rad_s2``, ``u_accel_m_s2``)
are continuous within a row pair of distinct times and interpolate linearly there, and where a
control jumps (every phase boundary, every bang-bang switch) the CSV holds two rows with the
same ``t_s``: the value just before, then the value just after.  Integrating the control columns
this way from the first row's state reproduces the states (``tests/test_plan_reintegrate.py``
does so with its own integrator).
"""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.errors import PlanFileError
from gcs_planner.frames import LocalFrame, wrap_angle_rad
from gcs_planner.mission.items import Firmware, MissionPlan, MissionType, VehicleKind
from gcs_planner.plan import layout as L
from gcs_planner.plan.bundle import PlanBundle, PlanGeometry, PlanSummary, TrajectorySamples
from gcs_planner.plan.schema import bundle_from_json, bundle_to_json

log = logging.getLogger(__name__)

TRAJECTORY_COLUMNS = (
    "t_s", "x_m", "y_m", "lat_deg", "lon_deg", "heading_rad", "heading_rate_rad_s",
    "speed_m_s", "u_heading_accel_rad_s2", "u_accel_m_s2", "phase",
)
#: columns every reader needs; the others are optional when reading
REQUIRED_COLUMNS = ("t_s", "x_m", "y_m")

#: FigureWriter(layout, bundle) -> names of the figure files it wrote
FigureWriter = Any


# ---------------------------------------------------------------------- writing
def write_trajectory_csv(path: Path, frame: LocalFrame, traj: TrajectorySamples) -> None:
    """``trajectory.csv`` (module docstring)."""
    lat, lon, _ = frame.enu_to_geodetic(traj.x_m, traj.y_m, 0.0)
    heading = wrap_angle_rad(traj.heading_rad)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRAJECTORY_COLUMNS)
        cols = (traj.t_s, traj.x_m, traj.y_m)
        rest = (heading, traj.heading_rate_rad_s, traj.speed_m_s, traj.u_heading_accel_rad_s2,
                traj.u_accel_m_s2)
        for i in range(len(traj.t_s)):
            row = [f"{float(c[i]):.12g}" for c in cols]
            row += [f"{float(lat[i]):.9f}", f"{float(lon[i]):.9f}"]
            row += [f"{float(c[i]):.12g}" for c in rest]
            row.append(str(int(traj.phase[i])))
            w.writerow(row)


def _geojson(b: PlanBundle) -> dict:
    from gcs_planner.mission import path_geojson

    g = b.geometry or PlanGeometry()
    opt_props = None
    margin = {"safety_margin": b.query.margin_note}
    if g.optimal_xy_m is not None and b.optimal is not None:
        opt_props = {"objective_s": b.optimal.objective_s,
                     "verified": bool(b.verification and b.verification.verified), **margin}
    seed_props = None
    if b.seed is not None:
        seed_props = {"radius_m": b.seed.radius_m, "length_m": b.seed.length_m, **margin}
    return path_geojson(
        b.frame, seed_xy_m=g.seed_xy_m, optimal_xy_m=g.optimal_xy_m, corridor=g.corridor,
        obstacles=g.obstacles, obstacle_heights_m=list(g.obstacle_heights_m) or None,
        mission=b.mission, seed_properties=seed_props, optimal_properties=opt_props)


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def _finite(obj):
    """JSON has no NaN/inf: write them as null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def plan_json_text(bundle: PlanBundle) -> str:
    """``plan.json``'s text for ``bundle``."""
    return json.dumps(_finite(bundle_to_json(bundle)), indent=2, default=_json_default)


def plan_document(bundle: PlanBundle) -> dict[str, Any]:
    """``plan.json``'s content as a JSON-ready dict (the daemon's API shows it as it is)."""
    return json.loads(plan_json_text(bundle))


def write_bundle(bundle: PlanBundle, out_dir: str | Path, *,
                 figures: FigureWriter | None = None) -> PlanBundle:
    """Write every file of ``bundle`` into ``out_dir`` (created if needed).

    ``figures(layout, bundle)``, when given, draws the figures into the layout's paths and
    returns their names.  Returns the bundle with ``summary.files`` listing what was written.
    """
    from dataclasses import replace

    from gcs_planner.mission import write_kml, write_qgc_plan, write_waypoints

    layout = L.PlanLayout(Path(out_dir))
    layout.root.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    if bundle.trajectory is not None and bundle.frame is not None:
        write_trajectory_csv(layout.trajectory_csv, bundle.frame, bundle.trajectory)
        files.append(L.TRAJECTORY_CSV)
    if bundle.frame is not None:
        layout.path_geojson.write_text(json.dumps(_geojson(bundle)))
        files.append(L.PATH_GEOJSON)
    if bundle.mission is not None:
        write_qgc_plan(layout.mission_plan, bundle.mission, bundle.fence)
        files.append(L.MISSION_PLAN)
        write_waypoints(layout.mission_waypoints, bundle.mission)
        files.append(L.MISSION_WAYPOINTS)
        if bundle.frame is not None:
            g = bundle.geometry or PlanGeometry()
            q = bundle.query
            write_kml(layout.mission_kml, bundle.mission, frame=bundle.frame,
                      path_xy_m=None if bundle.trajectory is None else bundle.trajectory.xy_m,
                      seed_xy_m=g.seed_xy_m, alt_rel_home_m=q.cruise_alt_rel_home_m,
                      name=f"gcs-planner {q.method.value if q.method else ''} "
                      f"{q.scenario.value if q.scenario else ''}".rstrip()
                      + f", {q.margin_note}")
            files.append(L.MISSION_KML)
    if figures is not None:
        files += list(figures(layout, bundle))
    files.append(L.PLAN_JSON)
    out = replace(bundle, summary=replace(bundle.summary, files=tuple(files)))
    layout.plan_json.write_text(plan_json_text(out))
    log.info("wrote plan bundle to %s (%d files)", layout.root, len(files))
    return out


# ---------------------------------------------------------------------- reading
def read_trajectory_csv(path: str | Path) -> TrajectorySamples:
    """The samples of a ``trajectory.csv``; columns beyond ``t_s, x_m, y_m`` default to zero
    (heading from the track when absent).

    Raises
    ------
    PlanFileError
        Unreadable, a missing required column, a non-numeric value (names row and column).
    """
    p = Path(path)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            names = reader.fieldnames or []
            for need in REQUIRED_COLUMNS:
                if need not in names:
                    raise PlanFileError(f"missing column {need!r} (has {names})", path=str(p))
            rows = list(reader)
    except OSError as exc:
        raise PlanFileError(f"cannot read: {exc}", path=str(p)) from None
    cols: dict[str, np.ndarray] = {}
    wanted = ("t_s", "x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s",
              "u_heading_accel_rad_s2", "u_accel_m_s2", "phase")
    for key in wanted:
        if key not in names:
            continue
        vals = []
        for row_no, row in enumerate(rows, start=2):
            try:
                vals.append(float(row[key]))
            except (TypeError, ValueError):
                raise PlanFileError(f"line {row_no}: bad or missing {key!r}",
                                    path=str(p)) from None
        cols[key] = np.asarray(vals, float)
    n = len(rows)
    if n < 2:
        raise PlanFileError("needs at least two samples", path=str(p))
    if "heading_rad" not in cols:
        dx, dy = np.gradient(cols["x_m"]), np.gradient(cols["y_m"])
        cols["heading_rad"] = np.arctan2(dy, dx)
    else:
        cols["heading_rad"] = np.unwrap(cols["heading_rad"])
    for key in wanted:
        cols.setdefault(key, np.zeros(n))
    cols["phase"] = cols["phase"].astype(int)
    try:
        return TrajectorySamples(**cols)
    except PlanFileError:
        raise
    except Exception as exc:  # InputError from validation: name the file
        raise PlanFileError(str(exc), path=str(p)) from None


def _read_geometry(path: Path, frame: LocalFrame) -> PlanGeometry:
    import shapely
    from shapely.geometry import Polygon, shape

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PlanFileError(f"cannot read: {exc}", path=str(path)) from None

    def to_xy(coords) -> np.ndarray:
        arr = np.asarray(coords, float).reshape(-1, len(coords[0]))[:, :2]
        x, y, _ = frame.geodetic_to_enu(arr[:, 1], arr[:, 0], 0.0)
        return np.column_stack([x, y])

    seed = optimal = None
    corridor: list[np.ndarray] = []
    obstacles: list[Any] = []
    heights: list[float | None] = []
    for i, feat in enumerate(doc.get("features", []) if isinstance(doc, dict) else []):
        props = (feat or {}).get("properties") or {}
        kind = props.get("kind")
        try:
            if kind in ("seed", "optimal"):
                xy = to_xy(feat["geometry"]["coordinates"])
                if kind == "seed":
                    seed = xy
                else:
                    optimal = xy
            elif kind in ("obstacle", "corridor"):
                geom = shape(feat["geometry"])
                for poly in getattr(geom, "geoms", [geom]):
                    if not isinstance(poly, Polygon) or poly.is_empty:
                        continue
                    ring = to_xy(list(poly.exterior.coords))
                    if kind == "corridor":
                        corridor.append(ring[:-1] if len(ring) > 3 else ring)
                    else:
                        holes = [to_xy(list(r.coords)) for r in poly.interiors]
                        obstacles.append(shapely.make_valid(Polygon(ring, holes)))
                        h = props.get("height_m")
                        heights.append(None if h is None else float(h))
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            raise PlanFileError(f"feature {i}: bad geometry ({exc})", path=str(path)) from None
    return PlanGeometry(seed_xy_m=seed, optimal_xy_m=optimal, corridor=tuple(corridor),
                        obstacles=tuple(obstacles), obstacle_heights_m=tuple(heights))


def _read_mission(layout: L.PlanLayout, bundle: PlanBundle, firmware, vehicle):
    from gcs_planner.mission.qgc_plan import read_qgc_plan
    from gcs_planner.mission.waypoints_file import read_waypoints

    source = layout.mission_file()
    if source is None:
        return None, None
    if source.suffix == ".plan":
        mission, fence = read_qgc_plan(source, firmware=firmware, vehicle=vehicle)
        if fence is not None and fence.mission_type != MissionType.FENCE:
            raise PlanFileError("the fence is not a FENCE list", path=str(source))
        return mission, fence
    kw: dict[str, Any] = {}
    fw = firmware or bundle.query.firmware
    kind = vehicle or bundle.query.vehicle
    if fw is not None:
        kw["firmware"] = fw
    if kind is not None:
        kw["vehicle"] = kind
    return read_waypoints(source, **kw), None


def read_plan_document(plan_dir: str | Path) -> dict[str, Any]:
    """``plan.json``'s JSON document as stored (the daemon's API shows it as it is).

    Raises
    ------
    PlanFileError
        No ``plan.json``, not readable, not a JSON object.
    """
    layout = L.PlanLayout(Path(plan_dir))
    if not layout.plan_json.is_file():
        raise PlanFileError(f"no {L.PLAN_JSON} in the plan directory", path=str(layout.root))
    try:
        doc = json.loads(layout.plan_json.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PlanFileError(f"cannot read {L.PLAN_JSON}: {exc}", path=str(layout.root)) from None
    if not isinstance(doc, dict):
        raise PlanFileError(f"{L.PLAN_JSON}: expected a JSON object", path=str(layout.root))
    return doc


def read_path_geojson(plan_dir: str | Path) -> dict[str, Any]:
    """``path.geojson``'s document as stored (lon/lat; the operator page draws it).

    Raises
    ------
    PlanFileError
        Missing or not JSON.
    """
    path = L.PlanLayout(Path(plan_dir)).path_geojson
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PlanFileError(f"cannot read: {exc}", path=str(path)) from None
    if not isinstance(doc, dict):
        raise PlanFileError("expected a GeoJSON object", path=str(path))
    return doc


def read_bundle(plan_dir: str | Path, *, firmware: Firmware | None = None,
                vehicle: VehicleKind | None = None, mission: bool = True,
                summary_only: bool = False) -> PlanBundle:
    """The bundle stored in ``plan_dir``.

    ``plan.json`` is required; ``trajectory.csv``, ``path.geojson`` and the mission file are
    read when present (none of them with ``summary_only``, a cheap read of the status and
    verification).  ``firmware`` / ``vehicle`` convert the mission to that convention (e.g.
    a PX4 plan uploaded to ArduPilot); ``mission=False`` skips reading it.

    Raises
    ------
    PlanFileError
        No ``plan.json``, or any file unreadable or malformed (named, with the field or row).
    """
    from dataclasses import replace

    layout = L.PlanLayout(Path(plan_dir))
    bundle = bundle_from_json(read_plan_document(plan_dir), where=str(layout.plan_json))
    if summary_only:
        return bundle
    changes: dict[str, Any] = {}
    if layout.trajectory_csv.is_file():
        changes["trajectory"] = read_trajectory_csv(layout.trajectory_csv)
    if bundle.frame is not None and layout.path_geojson.is_file():
        changes["geometry"] = _read_geometry(layout.path_geojson, bundle.frame)
    if mission:
        m, f = _read_mission(layout, bundle, firmware, vehicle)
        changes["mission"], changes["fence"] = m, f
    return replace(bundle, **changes) if changes else bundle


def is_plan_dir(path: str | Path) -> bool:
    """True if ``path`` is a directory holding a ``plan.json``."""
    return Path(path).is_dir() and L.PlanLayout(Path(path)).is_plan_dir()


def mission_file_of(path: str | Path) -> tuple[Path, Path | None]:
    """``(mission file, plan directory or None)`` for a plan directory or a mission file
    (``.plan`` / ``.waypoints``, inside a plan directory or not).

    Raises
    ------
    PlanFileError
        No such path, no mission file in the directory, or not a mission file.
    """
    p = Path(path)
    if p.is_dir():
        source = L.PlanLayout(p).mission_file()
        if source is None:
            raise PlanFileError(f"no {L.MISSION_PLAN} or {L.MISSION_WAYPOINTS} in the plan "
                                "directory", path=str(p))
        plan_dir: Path | None = p
    elif p.is_file():
        source, plan_dir = p, L.plan_dir_of(p)
    else:
        raise PlanFileError("no such plan file or directory", path=str(p))
    if source.suffix.lower() not in (".plan", ".waypoints", ".txt"):
        raise PlanFileError("expected a .plan or .waypoints file", path=str(source))
    if plan_dir is not None and not L.PlanLayout(plan_dir).is_plan_dir():
        plan_dir = None
    return source, plan_dir


def summary_with_mission(summary: PlanSummary, mission: MissionPlan | None,
                         fence: MissionPlan | None) -> PlanSummary:
    """``summary`` with the mission and fence counts of ``mission`` / ``fence``."""
    from dataclasses import replace

    from gcs_planner.mission.fence import fence_shapes

    n_poly = 0
    if fence is not None:
        polygons, circles = fence_shapes(fence)
        n_poly = len(polygons) + len(circles)
    return replace(summary, mission_items=0 if mission is None else len(mission.items),
                   fence_polygons=n_poly, fence_items=0 if fence is None else len(fence.items))
