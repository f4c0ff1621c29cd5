"""Property tests of the seed planner on synthetic cities (Hypothesis).

Every returned path: clearance >= r - 1e-6 m from the ORIGINAL obstacle polygons and from the
area boundary (checked with shapely, independently of the planner's own verification), inside
the area and inside its corridor, starts and ends exactly at start/goal, arcs of radius exactly
r, tangent-continuous; the corridor is a chain of triangles sharing edges.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from gcs_planner.errors import InputError, NoPathError
from gcs_planner.maps.synthetic import synthetic_city
from gcs_planner.planning import ArcElement, LineElement, NavMesh, SearchMode, plan_seed

CLEARANCE_TOL_M = 1e-6


@functools.lru_cache(maxsize=8)
def city(seed: int, n_segments: int = 300):
    """Synthetic city ``seed`` (the embedded Chicago map for seed -1) and its mesh."""
    if seed < 0:
        from gcs_planner.maps import chicago_paper_obstacles

        om = chicago_paper_obstacles()
    else:
        om = synthetic_city(seed, n_segments=n_segments)
    return om, NavMesh.build(om.area, om.obstacles)


def element_polyline(el, step_m: float = 0.05) -> np.ndarray:
    """Points along an element (arcs densely, lines by their end points)."""
    if isinstance(el, LineElement):
        return np.array([el.start_m, el.end_m])
    n = max(2, int(math.ceil(el.length_m / step_m)) + 1)
    x, y, _, _ = el.point_at(np.linspace(0.0, el.length_m, n))
    return np.column_stack([x, y])


def path_clearance_m(path, obstacles, area) -> float:
    """Least distance (m) from the path to the original polygons and the area boundary."""
    union = shapely.union_all(list(obstacles))
    boundary = area.exterior
    d = math.inf
    for el in path.elements:
        pts = element_polyline(el)
        if isinstance(el, LineElement):
            geom = shapely.LineString(pts)
            d = min(d, geom.distance(union), geom.distance(boundary))
        else:
            mp = shapely.points(pts)
            d = min(d, float(shapely.distance(mp, union).min()),
                    float(shapely.distance(mp, boundary).min()))
    return d


def check_path(path, obstacles, area, start, goal, r) -> None:
    """Assert every geometric property a seed path must have."""
    assert path.elements, "empty path"
    first, last = path.elements[0], path.elements[-1]
    assert first.start_m == pytest.approx(start, abs=1e-9)
    assert last.end_m == pytest.approx(goal, abs=1e-9)
    if isinstance(first, LineElement):
        assert first.start_m == tuple(start)
    if isinstance(last, LineElement):
        assert last.end_m == tuple(goal)
    total = 0.0
    for el in path.elements:
        total += el.length_m
        if isinstance(el, ArcElement):
            assert el.radius_m == r
            # the arc is centred on an obstacle vertex and keeps exactly r from it
            assert shapely.Point(el.center_m).distance(shapely.union_all(list(obstacles)).boundary
                                                       .union(area.exterior)) < 1e-6
    assert path.length_m == pytest.approx(total, rel=1e-12, abs=1e-9)
    # G1: positions and headings continuous at every join
    for a, b in zip(path.elements[:-1], path.elements[1:], strict=True):
        assert a.end_m == pytest.approx(b.start_m, abs=1e-7)
        ha = a.point_at(np.array([a.length_m]))[2][0]
        hb = b.point_at(np.array([0.0]))[2][0]
        assert math.remainder(ha - hb, 2 * math.pi) == pytest.approx(0.0, abs=1e-7)
    # clearance against the original polygons and the area boundary
    assert path_clearance_m(path, obstacles, area) >= r - CLEARANCE_TOL_M
    # inside the area and inside the corridor
    samples = path.sample(0.5)
    pts = shapely.points(np.column_stack([samples.x_m, samples.y_m]))
    assert bool(np.all(shapely.covers(area, pts)))
    corridor = shapely.union_all([shapely.Polygon(t.vertices_m) for t in path.corridor])
    assert bool(np.all(shapely.dwithin(corridor, pts, 1e-6)))
    # the corridor is a chain: consecutive triangles share their exit / entry edge
    for k, (t0, t1) in enumerate(zip(path.corridor[:-1], path.corridor[1:], strict=True)):
        assert t0.exit_edge is not None and t1.entry_edge is not None, k
        e0 = {tuple(t0.vertices_m[i]) for i in t0.exit_edge}
        e1 = {tuple(t1.vertices_m[i]) for i in t1.entry_edge}
        assert e0 == e1, f"corridor triangles {k} and {k + 1} do not share their edge"
    assert path.corridor[0].entry_edge is None and path.corridor[-1].exit_edge is None
    assert path.corridor[0].contains(*start) and path.corridor[-1].contains(*goal)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    seed=st.integers(-1, 3),
    fs=st.tuples(st.floats(0.02, 0.98), st.floats(0.02, 0.98)),
    fg=st.tuples(st.floats(0.02, 0.98), st.floats(0.02, 0.98)),
    r=st.floats(1.0, 25.0),
    best=st.booleans(),
)
def test_paths_keep_clearance_and_corridor(seed, fs, fg, r, best):
    om, mesh = city(seed)
    x0, y0, x1, y1 = om.area.bounds
    start = (x0 + fs[0] * (x1 - x0), y0 + fs[1] * (y1 - y0))
    goal = (x0 + fg[0] * (x1 - x0), y0 + fg[1] * (y1 - y0))
    try:
        path = plan_seed(mesh, start, goal, r, mode=SearchMode.BEST if best else SearchMode.FIRST)
    except InputError:
        assume(False)
        return
    except NoPathError as exc:
        assert exc.radius_m == r
        assume(False)
        return
    check_path(path, om.obstacles, om.area, start, goal, r)


def test_chicago_paper_query_both_radii():
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.presets import (
        CHICAGO_PAPER,
        PAPER_RADIUS_MAX_SPEED_M,
        PAPER_RADIUS_MIN_SPEED_M,
    )

    om = chicago_paper_obstacles()
    mesh = NavMesh.build(om.area, om.obstacles)
    s, g = CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m
    lengths = {}
    for r in (PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M):
        for mode in SearchMode:
            p = plan_seed(mesh, s, g, r, mode=mode)
            check_path(p, om.obstacles, om.area, s, g, r)
            assert p.mode is mode and p.query_time_s > 0
            lengths[r, mode] = p.length_m
        assert lengths[r, SearchMode.BEST] <= lengths[r, SearchMode.FIRST] + 1e-9
    straight = math.dist(s, g)
    # the direct line is blocked: both paths are longer than it, the small radius less so
    assert lengths[PAPER_RADIUS_MIN_SPEED_M, SearchMode.BEST] > straight
    assert (lengths[PAPER_RADIUS_MIN_SPEED_M, SearchMode.BEST]
            <= lengths[PAPER_RADIUS_MAX_SPEED_M, SearchMode.BEST] + 1e-9)


def test_sample_spacing_and_continuity():
    om, mesh = city(1)
    x0, y0, x1, y1 = om.area.bounds
    path = None
    for fx, fy in [(0.05, 0.05), (0.1, 0.08), (0.03, 0.12)]:
        try:
            path = plan_seed(mesh, (x0 + fx * (x1 - x0), y0 + fy * (y1 - y0)),
                             (x0 + 0.95 * (x1 - x0), y0 + 0.9 * (y1 - y0)), 5.0)
            break
        except InputError:
            continue
    assert path is not None
    s = path.sample(2.0)
    assert s.s_m[0] == 0.0 and s.s_m[-1] == pytest.approx(path.length_m)
    assert np.all(np.diff(s.s_m) <= 2.0 + 1e-9) and np.all(np.diff(s.s_m) > 0)
    step = np.hypot(np.diff(s.x_m), np.diff(s.y_m))
    assert np.all(step <= np.diff(s.s_m) + 1e-9)
    assert np.all(np.abs(np.diff(s.heading_rad)) < 2.0 / 5.0 + 1e-9)  # |dθ| <= ds / r
    k = s.curvature_1_m
    assert set(np.round(np.abs(k[k != 0]), 12)) <= {round(1 / 5.0, 12)}
