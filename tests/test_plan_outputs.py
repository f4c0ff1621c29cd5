"""Outputs true to the plan: arcs in path.geojson within 1 mm, the legend outside the map,
seeds labelled for what the vehicle can fly, the bundle round trip."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from gcs_planner.enums import Scenario
from gcs_planner.plan import PlanStatus, read_bundle
from gcs_planner.plan.feasibility import dynamic_violation
from gcs_planner.service.pipeline import PlanContext, run_plan
from gcs_planner.service.request import Method, chicago_paper_request
from gcs_planner.trajectory import VehicleLimits


@pytest.fixture(scope="module")
def context():
    return PlanContext.load(chicago_paper_request())


@pytest.fixture(scope="module", params=[Scenario.HEADING, Scenario.SPEED])
def seed_plan(request, tmp_path_factory, context):
    out = tmp_path_factory.mktemp(f"seed-{request.param.value}")
    bundle = run_plan(chicago_paper_request(method=Method.SEED, scenario=request.param), out,
                      context=context, write_figures=False)
    return bundle, out


def test_geojson_seed_keeps_its_own_clearance_within_a_millimetre(seed_plan, context):
    """An independent check of path.geojson at the seed's radius: the drawn polyline (arcs as
    chords, lon/lat rounded) stays R - 1 mm from every planning obstacle."""
    bundle, out = seed_plan
    drawn = read_bundle(out).geometry.seed_xy_m  # lon/lat read back into the frame
    obstacles = np.asarray(context.planning_obstacles or context.obstacle_map.obstacles,
                           dtype=object)
    d = float(min(shapely.distance(LineString(drawn), obstacles)))
    r = bundle.seed.radius_m
    assert d >= r - 1e-3, f"drawn seed comes {r - d:.4f} m inside its clearance {r:.2f} m"
    # and it is the seed: its length matches the seed's to a millimetre per kilometre
    assert LineString(drawn).length == pytest.approx(bundle.seed.length_m, rel=1e-6)


def test_seed_is_labelled_not_dynamically_feasible_with_its_worst_violation(seed_plan):
    bundle, _ = seed_plan
    seed = bundle.seed
    assert seed.dynamically_feasible is False
    v = seed.worst_violation
    assert v is not None and v.ratio > 1.0 and v.limit > 0
    # a mission exists: its fly-by waypoints at the profile's radius are flyable, so status ok
    assert bundle.status is PlanStatus.OK and bundle.mission is not None
    assert bundle.uploadable()


def test_dynamic_violation_finds_a_speed_step_and_passes_a_feasible_ramp():
    lim = VehicleLimits.paper()
    t = np.linspace(0.0, 10.0, 101)

    class T:
        pass

    ramp = T()
    ramp.t_s = t
    ramp.speed_m_s = 3.05 + 0.5 * lim.accel_max_m_s2 * t  # half the accel limit
    ramp.heading_rate_rad_s = np.zeros_like(t)
    assert dynamic_violation(ramp, lim) is None
    step = T()
    step.t_s = np.array([0.0, 5.0, 5.0, 10.0])
    step.speed_m_s = np.array([3.05, 3.05, 9.14, 9.14])
    step.heading_rate_rad_s = np.zeros(4)
    v = dynamic_violation(step, lim)
    assert v is not None and v.quantity == "accel_m_s2" and v.t_s == 5.0
    assert v.ratio == float("inf")


def test_plan_png_legend_is_outside_the_map(tmp_path, context, monkeypatch):
    from gcs_planner.figures import plan as figplan

    figs = []
    monkeypatch.setattr(figplan.plt, "close", lambda fig: figs.append(fig))
    bundle = run_plan(chicago_paper_request(method=Method.SEED), tmp_path, context=context)
    assert (tmp_path / "plan.png").is_file() and bundle.status is PlanStatus.OK
    fig = figs[0]
    ax = fig.axes[0]
    legend = ax.get_legend()
    renderer = fig.canvas.get_renderer()
    lb = legend.get_window_extent(renderer)
    axb = ax.get_window_extent(renderer)
    assert lb.y1 <= axb.y0 + 1.0 or lb.x0 >= axb.x1 - 1.0, (lb, axb)
