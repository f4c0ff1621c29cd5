"""Mission conversion: item layout per firmware/vehicle, speed changes, ends, and the leg check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.ndimage import distance_transform_edt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from shapely import contains_xy
from shapely.geometry import LineString, box

from gcs_planner.errors import ConfigError, InputError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission import (
    EndAction,
    Firmware,
    MavCmd,
    MavFrame,
    VehicleKind,
    build_mission,
    check_legs,
    corner_allowance_m,
    select_waypoints,
)

FRAME = LocalFrame(41.8799, -87.63795)
HOME = GeoPoint(41.8799, -87.63795, 180.0)
OBSTACLES = [box(40, -30, 80, 30), box(120, 90, 160, 120)]


def sine_path(n: int = 300) -> np.ndarray:
    x = np.linspace(0.0, 200.0, n)
    return np.column_stack([x, 70.0 * np.sin(np.pi * x / 200.0)])


def build(fw=Firmware.ARDUPILOT, veh=VehicleKind.PLANE, **kw):
    xy = kw.pop("xy", sine_path())
    v = kw.pop("speed", np.full(len(xy), 12.0))
    args = dict(frame=FRAME, obstacles=OBSTACLES, clearance_m=5.0, turn_radius_m=10.0,
                cruise_alt_rel_home_m=100.0, firmware=fw, vehicle=veh, home=HOME)
    args.update(kw)
    return build_mission(xy, v, **args)


def waypoint_xy(plan) -> np.ndarray:
    """ENU positions of the positioned items after home/takeoff (what the legs join)."""
    pts = [FRAME.point_to_enu(GeoPoint(it.lat_deg, it.lon_deg))[:2] for it in plan.items
           if it.command in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM, MavCmd.NAV_LAND,
                             MavCmd.NAV_TAKEOFF) and it.frame == MavFrame.GLOBAL_RELATIVE_ALT_INT]
    return np.array(pts)


def independent_leg_check(pts, obstacles, clearance_m, turn_radius_m, margin_m=0.0) -> float:
    """Smallest (distance of leg widened by its allowance) − clearance, by plain shapely buffer."""
    worst = math.inf
    d = np.diff(pts, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    turn = np.zeros(len(pts))
    turn[1:-1] = np.abs((h[1:] - h[:-1] + np.pi) % (2 * np.pi) - np.pi)
    for i in range(len(pts) - 1):
        allow = turn_radius_m * (1 - np.cos(max(turn[i], turn[i + 1]) / 2)) + margin_m
        widened = LineString(pts[i : i + 2]).buffer(allow, quad_segs=64) if allow > 0 \
            else LineString(pts[i : i + 2])
        for o in obstacles:
            worst = min(worst, widened.distance(o) - clearance_m)
    return worst


# --------------------------------------------------------------------- layout per profile


def test_ardupilot_plane_layout():
    plan = build(Firmware.ARDUPILOT, VehicleKind.PLANE)
    items = plan.items
    home = items[0]
    assert (home.seq, home.frame, home.command, home.current) == (0, MavFrame.GLOBAL, 16, 1)
    assert (home.x, home.y, home.z) == (418799000, -876379500, 180.0)
    takeoff = items[1]
    assert takeoff.command == MavCmd.NAV_TAKEOFF and takeoff.param1 == 15.0
    assert takeoff.frame == MavFrame.GLOBAL_RELATIVE_ALT_INT and takeoff.z == 100.0
    speed = items[2]
    assert speed.command == MavCmd.DO_CHANGE_SPEED and speed.frame == MavFrame.MISSION
    assert (speed.param1, speed.param2, speed.param3) == (0.0, 12.0, -1.0)  # airspeed for Plane
    wps = [it for it in items if it.command == MavCmd.NAV_WAYPOINT][1:]
    assert wps and all(w.frame == 6 and w.z == 100.0 and w.param1 == 0 for w in wps)
    assert items[-1].command == MavCmd.NAV_LOITER_UNLIM and items[-1].param3 == 10.0
    assert plan.home == HOME and plan.firmware is Firmware.ARDUPILOT


def test_px4_copter_layout():
    plan = build(Firmware.PX4, VehicleKind.COPTER)
    items = plan.items
    assert items[0].command == MavCmd.NAV_TAKEOFF and items[0].current == 1
    assert items[0].param1 == 0.0 and math.isnan(items[0].param4)
    assert not any(it.frame == MavFrame.GLOBAL for it in items)  # no home item
    speed = [it for it in items if it.command == MavCmd.DO_CHANGE_SPEED]
    assert speed[0].param1 == 1.0  # ground speed
    wps = [it for it in items if it.command == MavCmd.NAV_WAYPOINT]
    assert all(w.param2 == 2.0 and math.isnan(w.param4) for w in wps)  # acceptance radius
    assert items[-1].command == MavCmd.NAV_LOITER_UNLIM and items[-1].param3 == 0.0
    assert plan.home == HOME


def test_ardupilot_copter_speed_type_and_acceptance():
    plan = build(Firmware.ARDUPILOT, VehicleKind.COPTER, acceptance_radius_m=3.0)
    assert [it.param1 for it in plan.items if it.command == MavCmd.DO_CHANGE_SPEED] == [1.0]
    assert all(it.param2 == 3.0 for it in plan.items[1:] if it.command == MavCmd.NAV_WAYPOINT)
    assert plan.items[1].param1 == 0.0  # copter takeoff: no pitch
    with pytest.raises(ConfigError, match="255"):
        build(Firmware.ARDUPILOT, VehicleKind.PLANE, acceptance_radius_m=300.0)


@pytest.mark.parametrize("fw", list(Firmware))
@pytest.mark.parametrize("veh", list(VehicleKind))
@pytest.mark.parametrize("end", list(EndAction))
@pytest.mark.parametrize("takeoff", [True, False])
def test_exactly_one_current_item_at_seq0(fw, veh, end, takeoff):
    plan = build(fw, veh, end=end, takeoff=takeoff)
    assert [it.seq for it in plan.items if it.current == 1] == [0]
    assert [it.seq for it in plan.items] == list(range(len(plan.items)))


def test_end_actions():
    land = build(end=EndAction.LAND).items[-1]
    assert land.command == MavCmd.NAV_LAND and land.z == 0.0
    rtl = build(end=EndAction.RTL)
    assert rtl.items[-1].command == MavCmd.NAV_RETURN_TO_LAUNCH
    assert rtl.items[-2].command == MavCmd.NAV_WAYPOINT
    assert any("RTL" in n for n in rtl.notes)
    assert EndAction.parse("Land") is EndAction.LAND
    with pytest.raises(ConfigError, match="loiter, land, rtl"):
        EndAction.parse("hover")


def test_goal_is_last_position_and_start_is_takeoff():
    xy = sine_path()
    plan = build()
    pts = waypoint_xy(plan)
    assert np.allclose(pts[0], xy[0], atol=0.02)  # takeoff at the start
    assert np.allclose(pts[-1], xy[-1], atol=0.02)  # loiter at the goal


def test_without_takeoff_first_waypoint_is_start():
    plan = build(Firmware.PX4, VehicleKind.PLANE, takeoff=False)
    assert plan.items[0].command == MavCmd.DO_CHANGE_SPEED
    first = plan.items[1]
    assert first.command == MavCmd.NAV_WAYPOINT
    e, n, _ = FRAME.point_to_enu(GeoPoint(first.lat_deg, first.lon_deg))
    assert math.hypot(e, n) < 0.02


def test_speed_changes_follow_the_profile():
    xy = np.column_stack([np.linspace(0, 400, 401), np.full(401, 200.0)])
    # a straight line has no waypoint between start and goal: make corners to hang speeds on
    xy[200:, 1] += np.linspace(0, 100, 201)
    speed = np.where(np.arange(401) < 200, 8.0, 16.0)
    plan = build(xy=xy, speed=speed, speed_change_threshold_m_s=1.0)
    changes = [(it.seq, it.param2) for it in plan.items if it.command == MavCmd.DO_CHANGE_SPEED]
    assert [v for _, v in changes] == [8.0, 16.0]
    # the change follows the waypoint where the fast leg begins
    seq = changes[1][0]
    assert plan.items[seq - 1].command == MavCmd.NAV_WAYPOINT
    quiet = build(xy=xy, speed=speed, speed_change_threshold_m_s=20.0)
    assert sum(it.command == MavCmd.DO_CHANGE_SPEED for it in quiet.items) == 1


def test_input_validation():
    xy = sine_path()
    with pytest.raises(ConfigError, match="speed_m_s"):
        build(xy=xy, speed=np.ones(3))
    with pytest.raises(ConfigError, match="speed_m_s"):
        build(xy=xy, speed=np.zeros(len(xy)))
    with pytest.raises(ConfigError, match="cruise_alt_rel_home_m"):
        build(cruise_alt_rel_home_m=-5.0)
    with pytest.raises(ConfigError, match="xy_m"):
        build(xy=np.zeros((1, 2)), speed=np.ones(1))
    with pytest.raises(ConfigError, match="turn_radius_m"):
        build(turn_radius_m=0.0)


# --------------------------------------------------------------------- the geometric check


def test_allowance_formula():
    assert corner_allowance_m(0.0, 10.0) == 0.0
    assert corner_allowance_m(math.pi / 2, 10.0) == pytest.approx(10 * (1 - math.cos(math.pi / 4)))
    assert corner_allowance_m(math.pi, 10.0) == pytest.approx(10.0)


def test_synthetic_legs_keep_clearance_and_count_is_small():
    xy = sine_path(600)
    plan = build(xy=xy, speed=np.full(600, 12.0))
    pts = waypoint_xy(plan)
    assert len(pts) <= 12
    assert independent_leg_check(pts, OBSTACLES, 5.0, 10.0) >= -1e-6
    assert check_legs(pts, OBSTACLES, clearance_m=5.0, turn_radius_m=10.0).ok


def test_unreachable_clearance_is_an_input_error_naming_the_place():
    xy = sine_path()
    clearance = min(LineString(xy).distance(o) for o in OBSTACLES)
    with pytest.raises(InputError, match=r"samples \d+ and \d+ near .* from an obstacle"):
        build(xy=xy, clearance_m=clearance + 0.5)


def test_area_containment():
    xy = sine_path()
    with pytest.raises(InputError, match="leaves the area"):
        build(xy=xy, area=box(-1, -1, 150, 100))
    plan = build(xy=xy, area=box(-1, -1, 201, 100))
    assert len(plan.items) > 3


def grid_path(obstacles, area, start, goal, clearance_m, cell_m=4.0) -> np.ndarray:
    """Shortest 8-connected grid path whose cells are ≥ clearance_m + 2 cells from obstacles."""
    minx, miny, maxx, maxy = area.bounds
    xs = np.arange(minx + cell_m / 2, maxx, cell_m)
    ys = np.arange(miny + cell_m / 2, maxy, cell_m)
    gx, gy = np.meshgrid(xs, ys)
    blocked = np.zeros(gx.shape, bool)
    for o in obstacles:
        blocked |= contains_xy(o, gx, gy)
    free = distance_transform_edt(~blocked) * cell_m >= clearance_m + 2 * cell_m
    ny, nx = free.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = free[max(0, -dy): ny - max(0, dy), max(0, -dx): nx - max(0, dx)]
        b = free[max(0, dy):, max(0, dx): nx + min(0, dx)][: a.shape[0], : a.shape[1]]
        ia = idx[max(0, -dy): ny - max(0, dy), max(0, -dx): nx - max(0, dx)]
        ib = idx[max(0, dy):, max(0, dx): nx + min(0, dx)][: a.shape[0], : a.shape[1]]
        ok = a & b
        rows += [ia[ok], ib[ok]]
        cols += [ib[ok], ia[ok]]
        w += [np.full(ok.sum() * 2, math.hypot(dx, dy) * cell_m)]
    g = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(nx * ny, nx * ny)).tocsr()

    def node(p):
        i = int(np.clip(round((p[1] - ys[0]) / cell_m), 0, ny - 1))
        j = int(np.clip(round((p[0] - xs[0]) / cell_m), 0, nx - 1))
        return idx[i, j]

    s, t = node(start), node(goal)
    dist, pred = dijkstra(g, indices=s, return_predecessors=True)
    if not np.isfinite(dist[t]):
        return None
    path = [t]
    while path[-1] != s:
        path.append(pred[path[-1]])
    path = path[::-1]
    return np.column_stack([gx.ravel()[path], gy.ravel()[path]])


def test_chicago_grid_path_legs_keep_clearance():
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.presets import CHICAGO_PAPER

    om = chicago_paper_obstacles()
    r = 68 * 0.3048  # the paper's scenario-1 radius at 30 ft/s
    xy = grid_path(om.obstacles, om.area, CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m, r)
    assert xy is not None
    path_clearance = min(LineString(xy).distance(o) for o in om.obstacles)
    assert path_clearance >= r
    for fw in Firmware:
        plan = build_mission(xy, np.full(len(xy), 9.144), frame=om.frame, obstacles=om.obstacles,
                             clearance_m=r / 2, turn_radius_m=r, cruise_alt_rel_home_m=180.0,
                             firmware=fw, vehicle=VehicleKind.PLANE, home=HOME)
        pts = waypoint_xy(plan)
        assert len(pts) < len(xy) / 3
        assert independent_leg_check(pts, om.obstacles, r / 2, r) >= -1e-6
    # the literal acceptance: legs widened by the whole turn radius keep a clearance
    plan = build_mission(xy, np.full(len(xy), 9.144), frame=om.frame, obstacles=om.obstacles,
                         clearance_m=2.0, turn_radius_m=r, tracking_margin_m=r,
                         cruise_alt_rel_home_m=180.0, firmware=Firmware.PX4,
                         vehicle=VehicleKind.PLANE, home=HOME)
    pts = waypoint_xy(plan)
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        widened = LineString([a, b]).buffer(r, quad_segs=64)
        assert min(widened.distance(o) for o in om.obstacles) >= 2.0 - 1e-6


def test_chicago_seed_path_legs_keep_clearance():
    from gcs_planner import planning
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.presets import CHICAGO_PAPER

    om = chicago_paper_obstacles()
    r = 68 * 0.3048
    mesh = planning.NavMesh.build(om.area, om.obstacles)
    seed = planning.plan_seed(mesh, CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m, r)
    s = seed.sample(1.0)
    xy = np.column_stack([s.x_m, s.y_m])
    clearance = 0.5 * r
    plan = build_mission(xy, np.full(len(xy), 9.144), frame=om.frame, obstacles=om.obstacles,
                         clearance_m=clearance, turn_radius_m=r, cruise_alt_rel_home_m=180.0,
                         firmware=Firmware.ARDUPILOT, vehicle=VehicleKind.PLANE, home=HOME)
    pts = waypoint_xy(plan)
    assert independent_leg_check(pts, om.obstacles, clearance, r) >= -1e-6
    assert len(pts) < 40


@st.composite
def random_city(draw):
    n = draw(st.integers(1, 6))
    boxes = []
    for _ in range(n):
        x = draw(st.floats(30, 250))
        y = draw(st.floats(-80, 80))
        w = draw(st.floats(5, 40))
        h = draw(st.floats(5, 40))
        boxes.append(box(x, y, x + w, y + h))
    r = draw(st.floats(3.0, 12.0))
    frac = draw(st.floats(0.1, 0.9))
    return boxes, r, frac


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_city())
def test_property_selected_legs_always_pass(city):
    boxes, r, frac = city
    area = box(-20, -120, 320, 120)
    xy = grid_path(boxes, area, (0.0, 0.0), (300.0, 0.0), r, cell_m=3.0)
    if xy is None:
        return  # no corridor wide enough in this city
    path_clearance = min(LineString(xy).distance(o) for o in boxes)
    clearance = frac * path_clearance
    try:
        sel = select_waypoints(xy, boxes, clearance_m=clearance, turn_radius_m=r)
    except InputError:
        # allowed only when the grid path itself (adjacent samples) cannot carry the allowance
        assert clearance + corner_allowance_m(math.pi / 4, r) > path_clearance - 1e-6
        return
    assert sel.report.ok
    assert np.allclose(sel.xy_m[0], xy[0]) and np.allclose(sel.xy_m[-1], xy[-1])
    assert independent_leg_check(sel.xy_m, boxes, clearance, r) >= -1e-6


def test_plane_takeoff_climb_out_follows_the_first_leg():
    px4 = build(Firmware.PX4, VehicleKind.PLANE)
    takeoff, first_wp = px4.items[0], next(it for it in px4.items if it.command == 16)
    assert (takeoff.x, takeoff.y) == (first_wp.x, first_wp.y)
    assert any("first leg" in n for n in px4.notes)
    ap = build(Firmware.ARDUPILOT, VehicleKind.PLANE)
    assert any("launch facing" in n for n in ap.notes)
    copter = build(Firmware.PX4, VehicleKind.COPTER)
    e, n, _ = FRAME.point_to_enu(GeoPoint(copter.items[0].lat_deg, copter.items[0].lon_deg))
    assert math.hypot(e, n) < 0.02  # copters climb at the start


def test_zero_clearance_leg_through_an_obstacle_fails_the_check():
    """A leg crossing a building fails even when the clearance asked for is zero."""
    from shapely.geometry import box

    from gcs_planner.mission.waypoint_select import check_legs

    wall = [box(40.0, -5.0, 60.0, 5.0)]
    crossing = check_legs([(0.0, 0.0), (100.0, 0.0)], wall, clearance_m=0.0, turn_radius_m=10.0)
    assert not crossing.ok and crossing.failing_legs == (0,)
    around = check_legs([(0.0, 0.0), (50.0, 20.0), (100.0, 0.0)], wall, clearance_m=0.0,
                        turn_radius_m=0.0)
    assert around.ok
