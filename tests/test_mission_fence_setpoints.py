"""Fence plans (covering simplification, item layout) and the offboard setpoint schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission import (
    FencePolygon,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    SetpointSchedule,
    build_fence,
    build_setpoints,
    cover_polygon,
    fence_plan,
    fence_shapes,
    setpoints_from_arrays,
)

FRAME = LocalFrame(41.8799, -87.63795)


def star(n: int, r_in: float, r_out: float, cx=0.0, cy=0.0, phase=0.0) -> Polygon:
    a = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False) + phase
    r = np.where(np.arange(2 * n) % 2 == 0, r_out, r_in)
    return Polygon(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))


# --------------------------------------------------------------------- fence


@settings(max_examples=60, deadline=None)
@given(st.integers(5, 60), st.floats(5, 60), st.floats(0.2, 0.95), st.integers(4, 20),
       st.floats(0, 6.28))
def test_property_cover_polygon_covers_within_vertex_limit(n, r_out, ratio, limit, phase):
    poly = star(n, r_out * ratio, r_out, phase=phase)
    cov = cover_polygon(poly, limit)
    assert cov.is_valid and len(cov.exterior.coords) - 1 <= limit
    assert cov.covers(poly)


def test_cover_polygon_keeps_small_polygons_and_fills_holes():
    sq = box(0, 0, 10, 10)
    assert cover_polygon(sq, 8).equals(sq)
    holed = Polygon(sq.exterior, [box(2, 2, 4, 4).exterior])
    out = cover_polygon(holed, 8)
    assert len(out.interiors) == 0 and out.covers(holed)
    with pytest.raises(ConfigError, match="max_vertices_per_polygon"):
        cover_polygon(sq, 3)


def test_build_fence_layout():
    area = box(0, 0, 500, 300)
    obstacles = [box(50, 50, 80, 90), star(30, 20, 30, 300, 150)]
    plan = build_fence(frame=FRAME, area=area, obstacles=obstacles, max_vertices_per_polygon=12)
    assert plan.mission_type is MissionType.FENCE and plan.home is None
    assert [it.seq for it in plan.items if it.current] == [0]
    assert all(it.mission_type is MissionType.FENCE and it.frame == MavFrame.GLOBAL
               for it in plan.items)
    polys, circles = fence_shapes(plan)
    assert circles == [] and len(polys) == 3
    assert polys[0].inclusion and not polys[1].inclusion and not polys[2].inclusion
    inc = [it for it in plan.items if it.command == MavCmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION]
    assert len(inc) == 4 and all(it.param1 == 4 for it in inc)
    assert len(polys[2].vertices_dege7) <= 12
    # the vertices, back in ENU, cover the original obstacle (to the degE7 rounding, ~1 cm)
    lat = np.array([v[0] for v in polys[2].vertices_dege7]) / 1e7
    lon = np.array([v[1] for v in polys[2].vertices_dege7]) / 1e7
    x, y, _ = FRAME.geodetic_to_enu(lat, lon, 0.0)
    back = Polygon(np.column_stack([x, y]))
    assert back.buffer(0.02).covers(obstacles[1])
    assert any("simplified" in n for n in plan.notes)


def test_build_fence_from_obstacle_map_object():
    class Om:
        frame = FRAME
        area = box(0, 0, 100, 100)
        obstacles = (box(10, 10, 20, 20),)

    plan = build_fence(Om())
    assert len(plan.items) == 8
    no_area = build_fence(Om(), include_area=False)
    assert len(no_area.items) == 4
    assert all(it.command == MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION for it in no_area.items)


def test_fence_shapes_rejects_broken_groups():
    good = fence_plan([FencePolygon(False, ((1, 1), (2, 1), (2, 2)))])
    items = list(good.items)
    broken = [items[0], items[1]]  # a 3-vertex polygon cut short
    with pytest.raises(ConfigError, match="vertex count"):
        fence_shapes(MissionPlan(tuple(broken), MissionType.FENCE))
    odd = MissionItem(seq=0, frame=0, command=16, mission_type=MissionType.FENCE)
    with pytest.raises(ConfigError, match="unsupported fence command"):
        fence_shapes(MissionPlan((odd,), MissionType.FENCE))
    with pytest.raises(ConfigError, match=">= 3 vertices"):
        FencePolygon(True, ((1, 1), (2, 2)))


def test_build_fence_on_chicago():
    from gcs_planner.maps import chicago_paper_obstacles

    om = chicago_paper_obstacles()
    plan = build_fence(om, max_vertices_per_polygon=6)
    polys, _ = fence_shapes(plan)
    assert len(polys) == 1 + len(om.obstacles)
    assert all(len(p.vertices_dege7) <= 6 for p in polys)
    for p, obstacle in zip(polys[1:], om.obstacles, strict=True):
        lat = np.array([v[0] for v in p.vertices_dege7]) / 1e7
        lon = np.array([v[1] for v in p.vertices_dege7]) / 1e7
        x, y, _ = om.frame.geodetic_to_enu(lat, lon, 0.0)
        assert Polygon(np.column_stack([x, y])).buffer(0.02).covers(obstacle)


# --------------------------------------------------------------------- setpoints


def test_straight_east_at_10_hz():
    t = np.array([0.0, 10.0])
    sp = setpoints_from_arrays(t + 5.0, [100.0, 200.0], [50.0, 50.0], [0.0, 0.0], [10.0, 10.0],
                               alt_rel_home_m=30.0)
    assert len(sp) == 101 and sp.rate_hz == 10.0
    assert np.allclose(np.diff(sp.t_s), 0.1) and sp.t_s[0] == 0.0 and sp.duration_s == 10.0
    assert np.allclose(sp.position_ned_m[:, 0], 0.0)  # north
    assert np.allclose(sp.position_ned_m[:, 1], 10.0 * sp.t_s)  # east, from the start point
    assert np.allclose(sp.position_ned_m[:, 2], -30.0)  # down = -altitude
    assert np.allclose(sp.velocity_ned_m_s, [0.0, 10.0, 0.0])
    assert np.allclose(sp.yaw_rad, math.pi / 2)  # east is yaw 90° in NED
    with pytest.raises(ValueError):
        sp.t_s[0] = 1.0  # read-only


def test_rate_and_final_sample():
    sp = setpoints_from_arrays([0, 1.05], [0, 1.05], [0, 0], [math.pi / 2] * 2, [1, 1],
                               alt_rel_home_m=10.0, rate_hz=4.0)
    assert np.allclose(sp.t_s, [0, 0.25, 0.5, 0.75, 1.0, 1.05])
    # heading north (ENU pi/2) → NED yaw 0, velocity north
    assert np.allclose(sp.yaw_rad, 0.0) and np.allclose(sp.velocity_ned_m_s[:, 0], 1.0)


def test_heading_interpolates_across_the_wrap():
    sp = setpoints_from_arrays([0, 1], [0, 0], [0, 0], [math.pi - 0.1, -math.pi + 0.1], [1, 1],
                               alt_rel_home_m=10.0, rate_hz=2.0)
    mid_enu = math.pi  # halfway between the two, through ±pi (west)
    expected = (math.pi / 2 - mid_enu + math.pi) % (2 * math.pi) - math.pi
    assert sp.yaw_rad[1] == pytest.approx(expected, abs=1e-9)
    assert sp.velocity_ned_m_s[1, 1] == pytest.approx(-1.0)  # flying west
    assert np.all(np.abs(sp.yaw_rad) <= math.pi)


def test_build_setpoints_from_trajectory_object_and_home():
    class Traj:
        t_s = np.linspace(0, 20, 41)
        x_m = 5.0 * t_s
        y_m = 3.0 * t_s
        heading_rad = np.full(41, math.atan2(3, 5))
        speed_m_s = np.full(41, math.hypot(3, 5))

    home = FRAME.enu_to_point(-10.0, 20.0)
    sp = build_setpoints(Traj(), FRAME, alt_rel_home_m=50.0, home=home)
    assert sp.origin == home and len(sp) == 201
    assert sp.position_ned_m[0, 0] == pytest.approx(-20.0, abs=1e-6)
    assert sp.position_ned_m[0, 1] == pytest.approx(10.0, abs=1e-6)
    assert sp.velocity_ned_m_s[5] == pytest.approx([3.0, 5.0, 0.0])
    default = build_setpoints(Traj(), FRAME, rate_hz=5.0, alt_rel_home_m=50.0)
    assert np.allclose(default.position_ned_m[0], [0, 0, -50]) and len(default) == 101
    assert isinstance(default.origin, GeoPoint)


@pytest.mark.parametrize("kwargs,match", [
    (dict(t_s=[0, 0]), "t_s"),
    (dict(t_s=[0]), "t_s"),
    (dict(x_m=[0, 1, 2]), "x_m"),
    (dict(speed_m_s=[1, float("nan")]), "speed_m_s"),
    (dict(rate_hz=0.0), "rate_hz"),
    (dict(alt_rel_home_m=-1.0), "alt_rel_home_m"),
])
def test_setpoint_input_errors(kwargs, match):
    args = dict(t_s=[0, 1], x_m=[0, 1], y_m=[0, 0], heading_rad=[0, 0], speed_m_s=[1, 1],
                alt_rel_home_m=10.0)
    args.update(kwargs)
    with pytest.raises(ConfigError, match=match):
        setpoints_from_arrays(**args)


def test_schedule_validation_names_the_field():
    ok = dict(t_s=[0.0, 0.1], position_ned_m=np.zeros((2, 3)),
              velocity_ned_m_s=np.zeros((2, 3)), yaw_rad=[0.0, 0.0])
    SetpointSchedule(**ok)
    for field, value, match in [
        ("t_s", [0.1, 0.0], "strictly increasing"),
        ("position_ned_m", np.zeros((2, 2)), "position_ned_m"),
        ("velocity_ned_m_s", np.full((2, 3), np.inf), "velocity_ned_m_s"),
        ("yaw_rad", [0.0, 4.0], "yaw_rad"),
    ]:
        with pytest.raises(ConfigError, match=match):
            SetpointSchedule(**{**ok, field: value})
    with pytest.raises(ConfigError, match="rate_hz"):
        SetpointSchedule(**ok, rate_hz=-1.0)
