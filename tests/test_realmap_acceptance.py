"""Acceptance on real and OSM-style maps: seeded random start/goal pairs in free space 300-2000 m
apart, seed (heading and speed radii) on 30 pairs, optimal on a few (all 30 run in
``bench/realmap.py --acceptance``).  Every result is independently verified (clearance from the
original footprints, by shapely) or fails with a documented reason: no path at that clearance
(NoPathError) or an endpoint closer than the clearance to a building (InputError).  No run
exceeds its stage budget: every stage the product ran reports ``ok`` against its own budget
(gcs_planner.service.stages; a stage past it would stop with StageBudgetExceeded)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from gcs_planner.enums import Scenario
from gcs_planner.errors import BudgetExceeded, InputError, NoPathError
from gcs_planner.maps import load_map
from gcs_planner.maps.synthetic import free_space_pairs
from gcs_planner.plan import PlanStatus
from gcs_planner.service.pipeline import PlanContext, run_plan, seed_radius_m
from gcs_planner.service.request import Method, PlanRequest, Position
from gcs_planner.service.stages import StageClock

SHARED_CITY = (Path(__file__).resolve().parents[2] / "shared" / "geodata"
               / "chicago_loop_city_footprints_2018.geojson")
needs_shared = pytest.mark.skipif(not SHARED_CITY.is_file(),
                                  reason="../shared/geodata (the shared City of Chicago file) absent")
N_PAIRS = 30


def free_pairs(city_path: Path, n: int, seed: int):
    """Seeded lat/lon pairs at least 25 m from every footprint, 300-2000 m apart."""
    return [(p.start, p.goal) for p in free_space_pairs(load_map(city_path), n, seed)]


def assert_within_budgets(record: dict) -> None:
    """Every stage the product ran reports ``ok`` against its own budget (service.stages:
    a stage past its budget stops with StageBudgetExceeded, or is recorded ``exceeded``)."""
    assert record, record
    bad = {k: v for k, v in record.items() if v["status"] != "ok"}
    assert not bad, bad


def run_seeds(path: Path, scenario: Scenario):
    """Plan the seed of every pair; returns outcome counts, checking each success."""
    from gcs_planner.planning import SearchMode, plan_seed
    from gcs_planner.service.pipeline import check_endpoints

    pairs = free_pairs(path, N_PAIRS, seed=12)
    counts = {"verified": 0, "no_path": 0, "endpoint_too_close": 0}
    ctx = None
    for a, b in pairs:
        # the seed's own clearance (its radius) at the paper's 0 m margin: the pairs keep 25 m
        # from every footprint, less than the radius plus the 5 m flight default margin
        req = PlanRequest(map_path=path, start=Position(geo=a), goal=Position(geo=b),
                          method=Method.SEED, scenario=scenario, safety_margin_m=0.0)
        stages = StageClock()
        if ctx is None or not ctx.matches(req):
            ctx = PlanContext.load(req, stages)
            assert_within_budgets(stages.record)
        om = ctx.obstacle_map
        s, g = req.start.to_enu(om.frame), req.goal.to_enu(om.frame)
        r = seed_radius_m(req, req.profile.limits())
        try:
            with stages.stage("seed"):  # the pipeline's seed stage, with its budget
                check_endpoints(ctx, req, s, g, r)
                seed = plan_seed(ctx.mesh, s, g, r, mode=SearchMode.BEST)
            assert_within_budgets(stages.record)
        except BudgetExceeded:  # a stage past its budget is a failure, never "no path"
            raise
        except NoPathError:
            counts["no_path"] += 1
            continue
        except InputError as exc:
            assert "less than the clearance" in str(exc) or "inside" in str(exc), exc
            counts["endpoint_too_close"] += 1
            continue
        smp = seed.sample(1.0)
        xy = np.column_stack([smp.x_m, smp.y_m])
        assert np.allclose(xy[0], s, atol=1e-6) and np.allclose(xy[-1], g, atol=1e-6)
        line = shapely.LineString(xy)
        d = min(shapely.distance(line, np.asarray(om.obstacles, dtype=object))) \
            if om.obstacles else np.inf
        assert d >= r - 0.02, (a, b, d, r)  # the sampled path keeps the clearance (2 cm)
        assert om.area.buffer(-r + 0.02).covers(line)
        counts["verified"] += 1
    assert sum(counts.values()) == N_PAIRS
    return counts


@needs_shared
@pytest.mark.slow
@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_shared_city_seeds_verified_or_documented(scenario):
    counts = run_seeds(SHARED_CITY, scenario)
    # measured: heading 30/30, speed 30/30 verified (pairs keep 25 m from every footprint)
    assert counts["verified"] >= 0.8 * N_PAIRS, counts


def _osm_city(tmp_path: Path) -> Path:
    from gcs_planner.maps.synthetic import synthetic_city_geojson

    doc = synthetic_city_geojson(21, n_segments=1500, width_m=2200.0, height_m=1800.0,
                                 properties="osm")
    p = tmp_path / "osm_city.geojson"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_osm_synthetic_city_seeds_verified_or_documented(tmp_path, scenario):
    counts = run_seeds(_osm_city(tmp_path), scenario)
    assert counts["verified"] >= 0.8 * N_PAIRS, counts


def _optimal_pairs(path: Path, scenario: Scenario, n: int, tmp_path: Path):
    pairs = free_pairs(path, n, seed=12)
    out = []
    for i, (a, b) in enumerate(pairs):
        # the paper's 0 m margin, as the seeds above: the pairs keep 25 m from every footprint
        req = PlanRequest(map_path=path, start=Position(geo=a), goal=Position(geo=b),
                          method=Method.OPTIMAL, scenario=scenario, safety_margin_m=0.0)
        try:
            bundle = run_plan(req, tmp_path / f"p{i}", write_figures=False)
        except (NoPathError, InputError) as exc:
            assert not isinstance(exc, BudgetExceeded), exc
            out.append(type(exc).__name__)
            continue
        assert_within_budgets(bundle.summary.stages)
        if bundle.status is PlanStatus.OK:
            v = bundle.verification
            assert v is not None and v.verified
            assert v.min_obstacle_distance_m >= -1e-9
            assert bundle.objective_s >= bundle.bounds.lower_bound_s - 1e-6
            out.append("verified")
        else:  # seed-only / failed: documented by the bundle's error
            assert bundle.error, bundle
            assert not bundle.uploadable()
            out.append(bundle.status.value)
    return out


@needs_shared
@pytest.mark.slow
@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_shared_city_optimal_subset(tmp_path, scenario):
    outcomes = _optimal_pairs(SHARED_CITY, scenario, 2, tmp_path)
    assert outcomes.count("verified") >= 1, outcomes


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_osm_synthetic_city_optimal_subset(tmp_path, scenario):
    outcomes = _optimal_pairs(_osm_city(tmp_path), scenario, 2, tmp_path)
    assert outcomes.count("verified") >= 1, outcomes
