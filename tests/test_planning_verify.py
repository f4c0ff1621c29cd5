"""Exact clearance verification (``verify.path_clearance_m``) against shapely and the grid path."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from gcs_planner.maps.synthetic import synthetic_city
from gcs_planner.planning import ArcElement, LineElement, NavMesh
from gcs_planner.planning.verify import SegmentTable, elements_clearance_m, path_clearance_m

STEP_M = 0.05


@pytest.fixture(scope="module")
def city():
    om = synthetic_city(5, n_segments=400)
    mesh = NavMesh.build(om.area, om.obstacles)
    S = mesh.segments_m
    lines = shapely.multilinestrings([shapely.linestrings(s) for s in S])
    return om, mesh, lines


def random_elements(rng, mesh, bounds):
    x0, y0, x1, y1 = bounds
    els = []
    for _ in range(int(rng.integers(1, 5))):
        if rng.random() < 0.5:
            p = (rng.uniform(x0, x1), rng.uniform(y0, y1))
            els.append(LineElement(p, (p[0] + rng.normal(0, 40), p[1] + rng.normal(0, 40))))
        else:
            if rng.random() < 0.6:  # centred on a mesh vertex, as the planner's arcs are
                c = tuple(mesh.vertices_m[rng.integers(mesh.vertices_m.shape[0])])
            else:
                c = (rng.uniform(x0, x1), rng.uniform(y0, y1))
            els.append(ArcElement(c, rng.uniform(1, 25), rng.uniform(-4, 4), rng.uniform(-6, 6)))
    return els


def sampled_distance(els, lines) -> float:
    d = math.inf
    for el in els:
        if isinstance(el, LineElement):
            d = min(d, shapely.LineString([el.start_m, el.end_m]).distance(lines))
        else:
            n = max(2, int(math.ceil(el.length_m / STEP_M)) + 1)
            x, y, _, _ = el.point_at(np.linspace(0.0, el.length_m, n))
            d = min(d, float(shapely.distance(shapely.points(np.column_stack([x, y])), lines).min()))
    return d


@pytest.mark.parametrize("scan_limit", [10**9, 0])  # whole scan, grid candidates
def test_clearance_matches_shapely(city, scan_limit, monkeypatch):
    om, mesh, lines = city
    S = mesh.segments_m
    table = SegmentTable(S[:, 0], S[:, 1], mesh.segment_grid)
    monkeypatch.setattr(SegmentTable, "SCAN_LIMIT", scan_limit)
    rng = np.random.default_rng(42)
    for _ in range(150):
        els = random_elements(rng, mesh, om.area.bounds)
        reach = float(rng.uniform(1.0, 25.0))
        got = path_clearance_m(els, table, reach)
        ref = sampled_distance(els, lines)
        if ref < reach:
            # the sampled distance over-estimates by at most half a step
            assert ref - STEP_M / 2 - 1e-9 <= got <= ref + 1e-9, (els, reach)
        else:
            assert got >= reach - STEP_M / 2 - 1e-9, (els, reach)
        old = elements_clearance_m(els, S[:, 0], S[:, 1], mesh.segment_grid, reach)
        if old < reach - 1e-9 and got < reach - 1e-9:
            assert got == pytest.approx(old, abs=1e-9)


def test_crossing_gives_zero(city):
    om, mesh, _ = city
    S = mesh.segments_m
    table = SegmentTable(S[:, 0], S[:, 1], mesh.segment_grid)
    a, b = S[0]
    mid = (a + b) / 2
    nrm = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    el = LineElement(tuple(mid - 0.5 * nrm), tuple(mid + 0.5 * nrm))
    assert path_clearance_m([el], table, 5.0) == 0.0
    arc = ArcElement(tuple(mid - 0.5 * nrm), 0.5, math.atan2(nrm[1], nrm[0]) - 0.3, 0.6)
    assert path_clearance_m([arc], table, 5.0) == 0.0
