"""The plan pipeline end to end on the embedded Chicago map: files, plan.json, errors."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from gcs_planner.errors import InputError, NoPathError
from gcs_planner.mission import read_qgc_plan, read_waypoints
from gcs_planner.plan import TRAJECTORY_COLUMNS, PlanStatus, read_bundle
from gcs_planner.service.cli import main
from gcs_planner.service.pipeline import PlanContext, run_plan
from gcs_planner.service.request import Method, Position, chicago_paper_request

EXPECTED_FILES = {"plan.json", "trajectory.csv", "path.geojson", "mission.plan",
                  "mission.waypoints", "mission.kml", "plan.png", "states.png"}


@pytest.fixture(scope="module")
def context():
    return PlanContext.load(chicago_paper_request())


@pytest.fixture(scope="module")
def seed_plan(tmp_path_factory, context):
    out = tmp_path_factory.mktemp("seed")
    return run_plan(chicago_paper_request(method=Method.SEED), out, context=context), out


def test_seed_plan_writes_every_file(seed_plan):
    outcome, out = seed_plan
    assert outcome.status is PlanStatus.OK and outcome.exit_code == 0
    assert set(outcome.summary.files) == EXPECTED_FILES
    assert EXPECTED_FILES <= {p.name for p in out.iterdir()}
    for name in ("plan.png", "states.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_json_has_the_documented_keys(seed_plan):
    outcome, out = seed_plan
    pj = json.loads((out / "plan.json").read_text())
    for key in ("schema_version", "status", "method", "scenario", "firmware", "vehicle",
                "origin", "start", "goal", "alt_cap_m", "obstacle_cutoff_m", "obstacles_count",
                "seed", "optimal", "lower_bound_s", "corridor_bound_s",
                "seed_clearance_shortest_length_m", "mission"):
        assert key in pj, key
    assert pj["method"] == "seed" and pj["optimal"] is None
    assert pj["obstacle_cutoff_m"] == pytest.approx(167.64, abs=0.01)
    seed = pj["seed"]
    assert seed["radius_m"] == pytest.approx(20.96, abs=0.01)
    assert seed["corridor_triangles"] == len(outcome.run.seed.corridor) > 0
    # the seed keeps clearance r, so it can be no shorter than the exact clearance-r path
    assert seed["length_m"] >= pj["seed_clearance_shortest_length_m"] - 1e-6
    # lower bound (obstacle-free) <= corridor bound <= the clearance-r path over max speed
    assert pj["lower_bound_s"] <= pj["corridor_bound_s"] + 1e-9
    assert pj["corridor_bound_s"] <= pj["seed_clearance_shortest_s"] + 1e-9
    assert pj["start"]["x_m"] == pytest.approx(60.96, abs=1e-3)
    # a re-timed seed with line-arc junctions breaks the heading-acceleration limit
    assert seed["dynamically_feasible"] is False
    assert seed["worst_violation"]["quantity"] == "heading_accel_rad_s2"
    # the bundle read back is the bundle written (but for the in-memory run)
    back = read_bundle(out)
    assert back.status is outcome.status and back.query == outcome.query
    assert back.seed == outcome.seed and back.bounds == outcome.bounds
    assert back.summary == outcome.summary and back.uploadable()


def test_trajectory_csv_is_the_seed_retimed_and_clear_of_obstacles(seed_plan, context):
    outcome, out = seed_plan
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    t, x, y = data[:, 0], data[:, 1], data[:, 2]
    assert np.all(np.diff(t) >= 0)
    assert (x[0], y[0]) == pytest.approx((60.96, 60.96), abs=1e-6)
    assert (x[-1], y[-1]) == pytest.approx((801.624, 807.72), abs=1e-3)
    line = LineString(np.column_stack([x, y]))
    dmin = min(shapely.distance(line, np.asarray(context.obstacle_map.obstacles, dtype=object)))
    # samples are chords of the arcs: allow the sagitta of the sampling (< 2 cm)
    assert dmin >= outcome.seed.radius_m - 0.02
    # lat/lon columns agree with the frame
    lat, lon, _ = context.obstacle_map.frame.enu_to_geodetic(x, y, 0.0)
    assert np.max(np.abs(lat - data[:, 3])) < 1e-7 and np.max(np.abs(lon - data[:, 4])) < 1e-7


def test_mission_files_read_back_to_the_same_items(seed_plan):
    outcome, out = seed_plan
    mission, fence = read_qgc_plan(out / "mission.plan")
    assert [i.command for i in mission.items] == [i.command for i in outcome.mission.items]
    assert [(i.x, i.y) for i in mission.items] == [(i.x, i.y) for i in outcome.mission.items]
    assert fence is not None and len(fence.items) == len(outcome.fence.items)
    wp = read_waypoints(out / "mission.waypoints")
    assert [(i.command, i.x, i.y) for i in wp.items] == \
        [(i.command, i.x, i.y) for i in outcome.mission.items]
    assert sum(1 for i in mission.items if i.current == 1) == 1


def test_path_geojson_has_all_kinds(seed_plan):
    _, out = seed_plan
    gj = json.loads((out / "path.geojson").read_text())
    kinds = {f["properties"]["kind"] for f in gj["features"]}
    assert {"seed", "corridor", "obstacle", "waypoint"} <= kinds
    lon, lat = gj["features"][0]["geometry"]["coordinates"][0][0]
    assert -87.7 < lon < -87.6 and 41.8 < lat < 41.95


def test_start_inside_an_obstacle_is_rejected_with_the_distance(tmp_path, context):
    ob = context.obstacle_map.obstacles[0]
    c = ob.representative_point()
    req = chicago_paper_request(method=Method.SEED, start=Position(xy_m=(c.x, c.y)))
    with pytest.raises(InputError) as exc:
        run_plan(req, tmp_path, context=context)
    assert "start" in str(exc.value).lower()


def test_radius_too_large_gives_no_path(tmp_path, context):
    req = chicago_paper_request(method=Method.SEED, radius_m=45.0)
    with pytest.raises((NoPathError, InputError)) as exc:
        run_plan(req, tmp_path, context=context)
    assert "45" in str(exc.value)


def test_cli_exit_codes_for_bad_map_and_no_path(tmp_path, capsys):
    bad = tmp_path / "bad.geojson"
    bad.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature"}]}')
    code = main(["plan", "--map", str(bad), "--start", "1m,1m", "--goal", "5m,5m",
                 "--out", str(tmp_path / "o"), "--method", "seed"])
    assert code == 3
    assert "feature 0" in capsys.readouterr().err
    code = main(["plan", "--preset", "chicago-paper", "--method", "seed", "--radius", "150ft",
                 "--out", str(tmp_path / "o2"), "--quiet"])
    assert code in (3, 4)
    err = capsys.readouterr().err
    assert "Traceback" not in err and "error" in err


def test_safety_margin_is_kept_from_the_original_footprints(tmp_path):
    """With --safety-margin 5m the seed keeps r + 5 m and the optimum keeps 5 m from the
    original footprints (planning avoids grown footprints; verification uses the originals)."""
    from gcs_planner.enums import Scenario

    req = chicago_paper_request(scenario=Scenario.SPEED, safety_margin_m=5.0)
    ctx = PlanContext.load(req)
    assert len(ctx.planning_obstacles) > 0
    outcome = run_plan(req, tmp_path, context=ctx, write_figures=False)
    assert outcome.status is PlanStatus.OK, outcome.error
    obstacles = np.asarray(ctx.obstacle_map.obstacles, dtype=object)
    s = outcome.run.seed.sample(0.25)
    seed_d = min(shapely.distance(LineString(np.column_stack([s.x_m, s.y_m])), obstacles))
    assert seed_d >= outcome.seed.radius_m + 5.0 - 0.01
    traj = outcome.trajectory
    assert traj is not None and outcome.run.trajectory.verified
    opt_d = min(shapely.distance(LineString(np.column_stack([traj.x_m, traj.y_m])), obstacles))
    assert opt_d >= 5.0
    assert outcome.query.safety_margin_m == 5.0
    assert outcome.verification.min_obstacle_distance_m >= 5.0
    assert outcome.objective_s >= outcome.bounds.corridor_bound_s >= outcome.bounds.lower_bound_s
    # compute time in full: both blended candidates are listed with their own times, and the
    # plan's compute time covers them all (pruned candidates cost 0 s; a candidate solved in a
    # parallel worker overlaps the other, and the plan says so)
    opt = outcome.optimal
    assert len(opt.blend_candidates) == 2 and opt.blend_chosen in {c.label for c in opt.blend_candidates}
    times = [c.solve_time_s or 0.0 for c in opt.blend_candidates]
    covered = max(times) if opt.blend_parallel else sum(times)
    assert opt.compute_time_s >= covered - 1e-9 and opt.compute_time_s >= opt.solve_time_s
