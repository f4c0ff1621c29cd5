"""The paper's Chicago query, both scenarios: verified, and faster than the seed.

Seeds come from ``gcs_planner.planning`` (the real planner); the tests' stand-in seed is used only
when the planning package cannot be imported.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from gcs_planner.maps import chicago_paper_obstacles
from gcs_planner.presets import CHICAGO_PAPER, PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M
from gcs_planner.trajectory import SolveOptions, VehicleLimits, seed_trajectory, solve_optimal

pytestmark = pytest.mark.slow
LIMITS = VehicleLimits.paper()


@pytest.fixture(scope="module")
def chicago():
    om = chicago_paper_obstacles()
    start, goal = CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m
    try:
        from gcs_planner.planning import NavMesh, plan_seed
    except ImportError:
        sys.path.insert(0, str(Path(__file__).parent))
        from trajectory_standin_seed import build_standin_seed

        def make(r):
            return build_standin_seed(om.obstacles, om.area, start, goal, r)
    else:
        mesh = NavMesh.build(om.area, om.obstacles)

        def make(r):
            return plan_seed(mesh, start, goal, r)
    return om, {r: make(r) for r in (PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M)}


@pytest.mark.parametrize("scenario,radius", [("heading", PAPER_RADIUS_MAX_SPEED_M),
                                             ("speed", PAPER_RADIUS_MIN_SPEED_M)])
def test_chicago_optimal_is_verified_and_beats_its_seed(chicago, scenario, radius) -> None:
    om, seeds = chicago
    seed = seeds[radius]
    res = solve_optimal(seed, limits=LIMITS, scenario=scenario, obstacles=om.obstacles,
                        options=SolveOptions())
    v = res.verification
    assert v.verified, v
    assert v.max_reintegration_error_m < 1.0
    assert v.min_obstacle_distance_m >= 0.0
    assert res.objective_s < res.seed_objective_s
    # the optimum is also no slower than the re-timed guess, and never faster than the straight line
    assert res.objective_s <= res.guess_objective_s + 1e-6
    straight = ((CHICAGO_PAPER.goal_xy_m[0] - CHICAGO_PAPER.start_xy_m[0]) ** 2
                + (CHICAGO_PAPER.goal_xy_m[1] - CHICAGO_PAPER.start_xy_m[1]) ** 2) ** 0.5
    assert res.objective_s > straight / LIMITS.speed_max_m_s
    assert res.phase.max() == len(seed.corridor) - 1
    assert abs(res.heading_rate_rad_s).max() <= LIMITS.turn_rate_max_rad_s * (1 + 1e-3)
    try:
        from gcs_planner.trajectory import lower_bound_s
        lb = lower_bound_s(om.obstacles, om.area, CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m, LIMITS)
    except ImportError:
        lb = None
    if lb is not None:  # (b): the clearance-0 shortest path at max speed bounds every objective
        assert lb <= res.objective_s < 1.1 * lb
    if scenario == "speed":
        assert res.speed_m_s.min() >= LIMITS.speed_min_m_s * (1 - 1e-3)
        guess = seed_trajectory(seed, LIMITS, scenario)
        assert guess.objective_s == pytest.approx(res.guess_objective_s)
        assert guess.speed_m_s.max() == pytest.approx(LIMITS.speed_max_m_s)
