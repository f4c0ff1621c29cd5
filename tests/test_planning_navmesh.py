"""NavMesh: CDT topology, constrained edges, and the exactness of the local clearance widths."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from gcs_planner.maps.synthetic import synthetic_city
from gcs_planner.planning import NavMesh, SearchMode, plan_seed


@pytest.fixture(scope="module")
def small_city():
    om = synthetic_city(7, n_segments=300)
    return om, NavMesh.build(om.area, om.obstacles)


def test_topology(small_city):
    om, mesh = small_city
    V, T, N = mesh.vertices_m, mesh.triangles, mesh.neighbors
    P = V[T]
    area2 = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
             - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    assert np.all(area2 > 0), "triangles must be counter-clockwise"
    # the triangles tile the free space
    free = om.area.difference(shapely.union_all(list(om.obstacles)))
    assert float(np.sum(area2) / 2) == pytest.approx(free.area, rel=1e-9)
    # adjacency is symmetric and constrained edges are exactly the boundary edges
    for t in range(T.shape[0]):
        for j in range(3):
            n = N[t, j]
            a, b = T[t, j], T[t, (j + 1) % 3]
            if n < 0:
                assert mesh.constrained[t, j]
                continue
            assert not mesh.constrained[t, j]
            assert t in N[n]
            assert {a, b} <= set(T[n].tolist())
    boundary = free.boundary
    mid = (V[T] + V[np.roll(T, -1, axis=1)]) / 2
    on_boundary = shapely.dwithin(shapely.points(mid.reshape(-1, 2)), boundary, 1e-7)
    assert np.array_equal(on_boundary.reshape(T.shape), mesh.constrained)


def brute_force_width(mesh, boundary, t, k):
    """Least distance from corner k of triangle t to boundary points in its wedge (shapely)."""
    P = mesh.vertices_m[mesh.triangles[t]]
    c, b, a = P[k], P[(k + 1) % 3], P[(k + 2) % 3]
    ca, cb = np.linalg.norm(a - c), np.linalg.norm(b - c)
    L = 4.0 * max(ca, cb)
    ua, ub = (a - c) / ca, (b - c) / cb
    beyond = Polygon([b, a, c + L * ua, c + L * ub])  # the wedge beyond the opposite edge
    hit = boundary.intersection(beyond)
    d = shapely.Point(c).distance(hit) if not hit.is_empty else np.inf
    return min(ca, cb, d)


def test_widths_are_exact(small_city):
    """width[t, k] equals the true nearest obstacle point in the corner's wedge (any radius)."""
    om, mesh = small_city
    boundary = om.area.difference(shapely.union_all(list(om.obstacles))).boundary
    bad = []
    for t in range(mesh.n_triangles):
        for k in range(3):
            w = brute_force_width(mesh, boundary, t, k)
            if abs(mesh.width_m[t, k] - w) > 1e-7 * max(1.0, w):
                bad.append((t, k, mesh.width_m[t, k], w))
    assert not bad, f"{len(bad)} corners with a wrong width, e.g. {bad[:3]}"


def test_refinement_splits_constraints_only_on_the_boundary(small_city):
    om, mesh = small_city
    assert mesh.refinement_rounds >= 1 and mesh.steiner_points > 0
    boundary = om.area.difference(shapely.union_all(list(om.obstacles))).boundary
    d = shapely.distance(shapely.points(mesh.vertices_m), boundary)
    assert float(d.max()) < 1e-9, "every vertex (incl. Steiner points) lies on a constraint"


def test_one_mesh_serves_every_radius(small_city):
    om, mesh = small_city
    x0, y0, x1, y1 = om.area.bounds
    s, g = (x0 + 9.0, y0 + 9.0), (x1 - 9.0, y1 - 9.0)
    lengths = [plan_seed(mesh, s, g, r, mode=SearchMode.BEST).length_m for r in (2.0, 5.0, 8.0)]
    assert lengths == sorted(lengths)


def test_overlapping_and_boundary_crossing_obstacles():
    area = box(0, 0, 200, 100)
    obstacles = [box(50, -10, 70, 60), box(60, 40, 90, 70), box(120, 30, 150, 110)]
    mesh = NavMesh.build(area, obstacles)
    free = area.difference(shapely.union_all(obstacles))
    P = mesh.vertices_m[mesh.triangles]
    u, v = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    tri_area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    assert float(tri_area.sum()) == pytest.approx(free.area, rel=1e-9)
    p = plan_seed(mesh, (20.0, 20.0), (180.0, 20.0), 4.0)
    assert p.length_m > 160.0


def _triangle_set(mesh):
    P = mesh.vertices_m[mesh.triangles]
    return {tuple(sorted(map(tuple, p.round(9)))) for p in P}


def test_local_insertion_matches_full_retriangulation(monkeypatch):
    """The LCT split points inserted into the cavities give the mesh a whole new CDT gives."""
    from gcs_planner.planning import navmesh

    om = synthetic_city(4, n_segments=2000)
    local = NavMesh.build(om.area, om.obstacles)
    assert local.refinement_rounds == 1 and local.steiner_points > 0
    monkeypatch.setattr(navmesh, "insert_split_points", lambda *a, **k: None)
    full = NavMesh.build(om.area, om.obstacles)
    assert _triangle_set(local) == _triangle_set(full)
    assert local.residual_disturbances == full.residual_disturbances
    order = lambda m: np.lexsort(np.sort(m.vertices_m[m.triangles].reshape(-1, 6), axis=1).T)  # noqa: E731
    wl = np.sort(local.width_m[order(local)], axis=1)
    wf = np.sort(full.width_m[order(full)], axis=1)
    assert np.allclose(wl, wf, rtol=0, atol=1e-9)


def test_numpy_erase_matches_pythoncdt():
    from gcs_planner.planning import navmesh
    from gcs_planner.planning.cdt import triangulate

    om = synthetic_city(9, n_segments=1500)
    V, lens, simple = navmesh._free_space_rings(om.area, om.obstacles)
    assert simple
    V, E = navmesh._rings_to_constraints(V, lens, None)
    a = triangulate(V, E, rings_simple=True)
    b = triangulate(V, E, rings_simple=False)
    assert np.array_equal(a[0], b[0])
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


def test_numpy_erase_concave_obstacles():
    """Pockets of U- and L-shaped obstacles are free space, their insides are not."""
    from gcs_planner.planning import navmesh
    from gcs_planner.planning.cdt import triangulate

    area = box(0, 0, 400, 300)
    u = Polygon([(50, 50), (150, 50), (150, 150), (130, 150), (130, 70), (70, 70), (70, 150),
                 (50, 150)])
    ell = Polygon([(200, 200), (300, 200), (300, 220), (220, 220), (220, 280), (200, 280)])
    tri_ccw = Polygon([(250, 50), (350, 60), (300, 150)])
    V, lens, simple = navmesh._free_space_rings(area, [u, ell.reverse(), tri_ccw])
    assert simple
    V, E = navmesh._rings_to_constraints(V, lens, None)
    a = triangulate(V, E, rings_simple=True)
    b = triangulate(V, E, rings_simple=False)
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    mesh = NavMesh.build(area, [u, ell, tri_ccw])
    P = mesh.vertices_m[mesh.triangles]
    area2 = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
             - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    free = area.difference(shapely.union_all([u, ell, tri_ccw]))
    assert float(np.sum(area2) / 2) == pytest.approx(free.area, rel=1e-12)
