"""A long route verifies to within 1 m (issue 14, item 6): on a synthetic city, a ~2 km route in
both scenarios.  Each corridor phase is re-integrated from its own collocated start state, so the
re-integration error is the phase's own and does not grow with the route; and the control
polynomials are checked between the collocation points too."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.errors import PlannerError
from gcs_planner.maps.synthetic import synthetic_city
from gcs_planner.planning import NavMesh, plan_seed
from gcs_planner.trajectory import Scenario, VehicleLimits, solve_optimal

pytestmark = pytest.mark.slow

#: the city of bench/ocp.py --scaling (4.2 × 3.4 km, 930 obstacles)
CITY = {"seed": 17, "n_segments": 4000, "width_m": 4200.0, "height_m": 3400.0}


@pytest.fixture(scope="module")
def city():
    om = synthetic_city(CITY["seed"], n_segments=CITY["n_segments"], width_m=CITY["width_m"],
                        height_m=CITY["height_m"])
    return om, NavMesh.build(om.area, om.obstacles)


def _seed(om, mesh, radius_m: float):
    """A seed from near the south-west corner, 40 % of the way to the north-east one (the goal
    nudged to the nearest place with a path at this clearance)."""
    x0, y0, x1, y1 = om.area.bounds
    start = np.array([x0 + 150.0, y0 + 150.0])
    goal = start + 0.4 * np.array([x1 - x0 - 300.0, y1 - y0 - 300.0])
    for d in range(0, 260, 20):
        for sx, sy in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1)):
            try:
                return plan_seed(mesh, tuple(start), (goal[0] + sx * d, goal[1] + sy * d), radius_m)
            except PlannerError:
                continue
    raise AssertionError("no seed on the synthetic city")


@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_two_km_route_verifies_within_one_metre(city, scenario):
    om, mesh = city
    lim = VehicleLimits.paper()
    speed = lim.speed_min_m_s if scenario is Scenario.SPEED else lim.speed_max_m_s
    seed = _seed(om, mesh, lim.turn_radius_m(speed))
    assert seed.length_m > 1900.0, seed.length_m
    res = solve_optimal(seed, limits=lim, scenario=scenario, obstacles=om.obstacles)
    ver = res.verification
    d = dict(ver.details)
    print(f"{scenario.value}: route {seed.length_m:.0f} m, {len(seed.corridor)} phases, "
          f"objective {res.objective_s:.2f} s, error {ver.max_reintegration_error_m:.4f} m, "
          f"control peak excess {d['control_peak_excess_rel']:.4f} (changes ω/v by "
          f"{d['control_violation_rel']:.1e} of its limit), {res.mesh_refinements} passes")
    assert ver.verified, ver
    assert ver.max_reintegration_error_m < 1.0
    assert d["reintegrated_segments"] == len(seed.corridor)
    # the control check's tolerance is 1e-3; refinement splits intervals past a quarter of it
    assert d["control_violation_rel"] <= 0.5e-3
    assert ver.min_obstacle_distance_m >= 0.0
    # no faster than the straight line at max speed
    assert res.objective_s >= np.hypot(*np.subtract(seed.goal_xy_m, seed.start_xy_m)) / lim.speed_max_m_s
