"""Seed planner errors: bad end points, no channel for the radius, bad arguments; funnel basics."""

from __future__ import annotations

import math

import pytest
from shapely.geometry import box

from gcs_planner.errors import ConfigError, InputError, NoPathError
from gcs_planner.planning import ArcElement, LineElement, NavMesh, SearchMode, plan_seed

AREA = box(0, 0, 200, 100)
#: a wall across the area with a 10 m gap at y in [45, 55]
WALL = [box(95, 0, 105, 45), box(95, 55, 105, 100)]


@pytest.fixture(scope="module")
def mesh():
    return NavMesh.build(AREA, WALL)


def test_start_inside_obstacle(mesh):
    with pytest.raises(InputError, match=r"inside obstacle 0 \(5\.00 m from its edge\)"):
        plan_seed(mesh, (100.0, 20.0), (150.0, 50.0), 2.0)


def test_goal_too_close(mesh):
    with pytest.raises(InputError, match=r"goal .* is 3\.00 m from the nearest obstacle .* 4\.00 m"):
        plan_seed(mesh, (20.0, 50.0), (108.0, 20.0), 4.0)


def test_start_outside_area(mesh):
    with pytest.raises(InputError, match=r"outside the area of interest by 10\.00 m"):
        plan_seed(mesh, (-10.0, 50.0), (150.0, 50.0), 2.0)


def test_close_to_area_boundary_is_rejected(mesh):
    with pytest.raises(InputError, match=r"1\.00 m from the nearest obstacle or area boundary"):
        plan_seed(mesh, (20.0, 1.0), (150.0, 50.0), 2.0)


def test_no_channel_names_the_radius(mesh):
    with pytest.raises(NoPathError, match=r"radius 5\.10 m") as exc:
        plan_seed(mesh, (20.0, 50.0), (180.0, 50.0), 5.1)
    assert exc.value.radius_m == 5.1
    assert exc.value.exit_code == 4
    with pytest.raises(NoPathError):
        plan_seed(mesh, (20.0, 50.0), (180.0, 50.0), 5.1, mode=SearchMode.BEST)


def test_gap_just_wide_enough(mesh):
    p = plan_seed(mesh, (20.0, 50.0), (180.0, 50.0), 4.99)
    assert p.length_m == pytest.approx(160.0, abs=1e-9)  # straight through the gap
    assert len(p.elements) == 1 and isinstance(p.elements[0], LineElement)


def test_detour_through_gap_has_arcs(mesh):
    p = plan_seed(mesh, (20.0, 10.0), (180.0, 10.0), 3.0)
    arcs = [e for e in p.elements if isinstance(e, ArcElement)]
    assert arcs and all(a.radius_m == 3.0 for a in arcs)
    # the path wraps the two gap corners at (95, 45) and (105, 45)
    assert {a.center_m for a in arcs} == {(95.0, 45.0), (105.0, 45.0)}
    assert p.length_m > math.dist((20, 10), (180, 10))
    assert p.min_clearance_m >= 3.0 - 1e-9


@pytest.mark.parametrize("radius", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_radius(mesh, radius):
    with pytest.raises(ConfigError, match="radius_m"):
        plan_seed(mesh, (20.0, 50.0), (180.0, 50.0), radius)


def test_bad_mode(mesh):
    with pytest.raises(ConfigError, match="FIRST"):
        plan_seed(mesh, (20.0, 50.0), (180.0, 50.0), 2.0, mode="best")


def test_sample_rejects_bad_spacing(mesh):
    p = plan_seed(mesh, (20.0, 50.0), (180.0, 50.0), 2.0)
    with pytest.raises(ConfigError, match="spacing_m"):
        p.sample(0.0)


def test_same_triangle(mesh):
    p = plan_seed(mesh, (20.0, 50.0), (21.0, 50.5), 2.0)
    assert len(p.corridor) >= 1
    assert p.length_m == pytest.approx(math.dist((20, 50), (21, 50.5)))


def test_start_equals_goal(mesh):
    p = plan_seed(mesh, (20.0, 50.0), (20.0, 50.0), 2.0)
    assert p.length_m == 0.0 and len(p.elements) == 1
    assert p.sample(1.0).x_m.tolist() == [20.0, 20.0]


def test_goal_short_of_a_corner_circle_is_reached_directly():
    """Regression (Chicago, R = 20.96 m): the goal lies 34 m from a building corner, inside the
    angular shadow of that corner's circle as seen from the start but short of it; the straight
    line keeps 34 m of clearance, so the path is the straight line."""
    from gcs_planner.maps import chicago_paper_obstacles

    om = chicago_paper_obstacles()
    mesh = NavMesh.build(om.area, om.obstacles)
    s, g = (188.9211432956477, 623.0694313592082), (499.94979478494264, 694.8726770262779)
    for mode in SearchMode:
        p = plan_seed(mesh, s, g, 20.95650431470499, mode=mode)
        assert p.length_m == pytest.approx(math.dist(s, g), rel=1e-12)
