"""Seed planner against the exact tangent-graph reference on >= 500 random queries.

FIRST (the paper's first channel) is reported; BEST must be within 1 % of exact on >= 95 % of
the queries, and no path may ever be shorter than exact (a shorter one would be a bug in one of
the two).  The same statistics, with timings, are printed by ``bench/seed.py``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from gcs_planner.errors import InputError, NoPathError
from gcs_planner.maps import chicago_paper_obstacles
from gcs_planner.maps.synthetic import synthetic_city
from gcs_planner.planning import (
    ExactReference,
    NavMesh,
    SearchMode,
    exact_shortest_length_m,
    plan_seed,
)
from gcs_planner.presets import PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M


def random_queries(om, mesh, radius_m, n, rng):
    """``n`` (start, goal, first, best, exact) rows of valid random queries."""
    ref = ExactReference(om.obstacles, om.area, radius_m)
    x0, y0, x1, y1 = om.area.bounds
    rows = []
    tries = 0
    while len(rows) < n and tries < 50 * n:
        tries += 1
        s = (x0 + rng.uniform(0.02, 0.98) * (x1 - x0), y0 + rng.uniform(0.02, 0.98) * (y1 - y0))
        g = (x0 + rng.uniform(0.02, 0.98) * (x1 - x0), y0 + rng.uniform(0.02, 0.98) * (y1 - y0))
        try:
            first = plan_seed(mesh, s, g, radius_m).length_m
        except (InputError, NoPathError):
            continue
        best = plan_seed(mesh, s, g, radius_m, mode=SearchMode.BEST).length_m
        rows.append((s, g, first, best, ref.shortest_length_m(s, g)))
    return rows


@functools.lru_cache(maxsize=1)
def all_rows():
    rng = np.random.default_rng(20240603)
    rows = []
    for seed in range(4):
        om = synthetic_city(seed, n_segments=300)
        mesh = NavMesh.build(om.area, om.obstacles)
        for r in (3.0, 9.0, 16.0):
            rows += [("synthetic", seed, r, *q) for q in random_queries(om, mesh, r, 35, rng)]
    om = chicago_paper_obstacles()
    mesh = NavMesh.build(om.area, om.obstacles)
    for r in (PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M):
        rows += [("chicago", 0, r, *q) for q in random_queries(om, mesh, r, 45, rng)]
    return rows


@pytest.mark.slow
def test_best_within_one_percent_of_exact(record_property):
    rows = all_rows()
    assert len(rows) >= 500
    first = np.array([q[5] / q[7] for q in rows])
    best = np.array([q[6] / q[7] for q in rows])
    record_property("first_ratio_median", float(np.median(first)))
    record_property("first_ratio_max", float(first.max()))
    record_property("first_within_1pct", float(np.mean(first <= 1.01)))
    record_property("best_ratio_max", float(best.max()))
    assert np.mean(best <= 1.01) >= 0.95
    assert np.all(best <= first + 1e-9)
    for kind, seed, r, s, g, f, b, ex in rows:
        assert b >= ex - 1e-6, f"BEST shorter than exact: {kind} {seed} r={r} {s}->{g}: {b} < {ex}"
        assert f >= ex - 1e-6, f"FIRST shorter than exact: {kind} {seed} r={r} {s}->{g}: {f} < {ex}"
    assert any(q[0] == "chicago" for q in rows)


def test_reference_simple_square():
    """Around one square: the exact length is two tangents plus an arc (closed form)."""
    from shapely.geometry import box

    area = box(0, 0, 100, 100)
    obstacle = box(40, 40, 60, 60)
    r = 5.0
    s, g = (20.0, 50.0), (80.0, 50.0)
    # by symmetry: tangent from s to the circle at (40, 60) (over the top), flat run along the
    # top edge at height 65, tangent down to g
    c = np.array([40.0, 60.0])
    d = np.hypot(*(c - s))
    t = math.sqrt(d * d - r * r)
    ang_sc = math.atan2(c[1] - s[1], c[0] - s[0])
    turn = ang_sc + math.asin(r / d)  # heading of the tangent (left of the centre line)
    expected = 2 * t + 2 * r * (turn - 0.0) + 20.0
    # the heading goes from `turn` down to 0 over the first corner and back up on the second
    got = exact_shortest_length_m([obstacle], area, s, g, r)
    assert got == pytest.approx(expected, rel=1e-9)
    mesh = NavMesh.build(area, [obstacle])
    for mode in SearchMode:
        p = plan_seed(mesh, s, g, r, mode=mode)
        assert p.length_m == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("seed", [3, 8])
def test_reference_past_its_corner_budget_is_a_lower_bound(seed):
    """Past the corner budget the reference is built over the obstacles nearest the route only:
    never longer than the exact length (a relaxation), and labelled as not proven exact; with
    ``relax=False`` it is skipped with BudgetExceeded, as a seed plan does."""
    from gcs_planner.errors import BudgetExceeded
    from gcs_planner.planning.reference import bounded_shortest_length_m

    om = synthetic_city(seed, n_segments=600)
    import shapely

    x0, y0, x1, y1 = om.area.bounds
    r = 3.0
    free = om.area.buffer(-3 * r).difference(shapely.union_all(om.obstacles).buffer(3 * r))
    xs = np.linspace(x0, x1, 400)
    row = [(x, y0 + 0.5 * (y1 - y0)) for x in xs]
    inside = [p for p in row if free.contains(shapely.Point(p))]
    s, g = inside[0], inside[-1]  # the free points nearest the west and east edges
    try:
        exact, info = bounded_shortest_length_m(om.obstacles, om.area, s, g, r,
                                                corner_budget=10**6)
    except (InputError, NoPathError) as exc:  # the seeded city must give a query
        pytest.fail(f"seeded query has no exact reference: {exc}")
    assert info["proven_exact"] is True and info["corners"] > 60
    budget = info["corners"] // 3
    relaxed, rinfo = bounded_shortest_length_m(om.obstacles, om.area, s, g, r,
                                               corner_budget=budget)
    assert rinfo["proven_exact"] is False and rinfo["relaxed"] is True
    assert 0 < rinfo["corners"] <= budget < rinfo["corners_in_ellipse"]
    assert math.hypot(g[0] - s[0], g[1] - s[1]) <= relaxed <= exact + 1e-6
    with pytest.raises(BudgetExceeded, match="exceed the budget"):
        bounded_shortest_length_m(om.obstacles, om.area, s, g, r, corner_budget=budget,
                                  relax=False)
