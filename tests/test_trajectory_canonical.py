"""Canonical minimum-time problems with known answers (LGR + ph refinement + verification)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from gcs_planner.errors import InputError, TrajectoryInfeasible
from gcs_planner.trajectory.canonical import (
    l_corridor,
    straight_corridor,
    turn_then_straight_time_s,
)
from gcs_planner.trajectory.collocation import lgr_diff_matrix, lgr_points, lgr_quadrature_weights
from gcs_planner.trajectory.guess import samples_line_arc
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.problem import Corridor, OptimalControlProblem
from gcs_planner.trajectory.solve import SolveOptions, solve_corridor

PAPER = VehicleLimits.paper()


def test_lgr_matrices_are_exact_for_polynomials() -> None:
    for n in (3, 4, 7, 10):
        tau = lgr_points(n)
        nodes = np.append(tau, 1.0)
        d = lgr_diff_matrix(n)
        assert np.allclose(d @ nodes ** n, n * tau ** (n - 1), atol=1e-10)
        assert math.isclose(lgr_quadrature_weights(n).sum(), 2.0, rel_tol=1e-12)
        assert math.isclose(lgr_quadrature_weights(n) @ tau ** 2, 2.0 / 3.0, rel_tol=1e-10)


@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_straight_wide_corridor_is_distance_over_max_speed(scenario: Scenario) -> None:
    cor = straight_corridor(200.0, 40.0, 6)
    guess = samples_line_arc([cor.start_xy_m, cor.goal_xy_m], 10.0)
    res = solve_corridor(cor, guess, limits=PAPER, scenario=scenario)
    exact = 190.0 / PAPER.speed_max_m_s
    assert abs(res.objective_s - exact) / exact < 1e-4
    assert res.verified
    assert res.verification.max_reintegration_error_m < 0.01
    assert np.allclose(res.y_m, 0.0, atol=0.05)
    assert res.phase.max() == len(cor.triangles_m) - 1


def test_one_forced_turn_matches_bang_bang_answer() -> None:
    # test-specific ψ limit (2 rad/s²): the paper's 1 deg/s² needs 25 s to build the turn rate
    lim = VehicleLimits(PAPER.speed_max_m_s, PAPER.speed_min_m_s, PAPER.turn_rate_max_rad_s, 2.0,
                        PAPER.accel_max_m_s2)
    cor = l_corridor()
    exact = turn_then_straight_time_s(cor.start_xy_m, 0.0, cor.goal_xy_m, lim.speed_max_m_s,
                                      lim.turn_rate_max_rad_s, lim.heading_accel_max_rad_s2)
    guess = samples_line_arc([cor.start_xy_m, (40.0, 0.0), cor.goal_xy_m], 25.0)
    res = solve_corridor(cor, guess, limits=lim, scenario="heading",
                         options=SolveOptions(start_heading_rad=0.0))
    assert abs(res.objective_s - exact) / exact < 1e-4
    assert res.verified
    # the turn is flown at the heading-rate limit
    assert res.heading_rate_rad_s.max() == pytest.approx(lim.turn_rate_max_rad_s, rel=1e-3)
    # the L's inner corner really constrains nothing: the analytic path is inside the corridor
    assert res.mesh_refinements >= 1


def test_slow_start_is_acceleration_limited() -> None:
    cor = straight_corridor(200.0, 40.0, 6)
    guess = samples_line_arc([cor.start_xy_m, cor.goal_xy_m], 10.0)
    va, vb, a = PAPER.speed_min_m_s, PAPER.speed_max_m_s, PAPER.accel_max_m_s2
    t_acc = (vb - va) / a
    exact = t_acc + (190.0 - 0.5 * (va + vb) * t_acc) / vb
    res = solve_corridor(cor, guess, limits=PAPER, scenario="speed",
                         options=SolveOptions(start_speed_m_s=va, start_heading_rad=0.0))
    # 1e-3, not 1e-4: the kink where a drops from a_max to 0 sits inside an interval and the
    # relative-ODE-error criterion cannot see it (v̇ = a is linear: the polynomials agree)
    assert exact <= res.objective_s * (1 + 1e-6)
    assert abs(res.objective_s - exact) / exact < 1e-3
    assert res.verified
    assert res.speed_m_s[0] == pytest.approx(va, abs=1e-6)
    early = res.t_s < 0.8 * t_acc
    assert np.all(res.u_accel_m_s2[early] > 0.99 * a)
    # the samples show the state interpolant unclipped: between collocation points it may
    # overshoot the bound by the collocation error (here about 0.1 %)
    assert res.speed_m_s.max() <= vb * (1 + 2e-3)


def test_trapezoid_baseline_agrees_on_the_straight_corridor() -> None:
    cor = straight_corridor(200.0, 40.0, 6)
    guess = samples_line_arc([cor.start_xy_m, cor.goal_xy_m], 10.0)
    res = solve_corridor(cor, guess, limits=PAPER, scenario="heading",
                         options=SolveOptions(transcription="trapezoid"))
    assert res.method == "trapezoid"
    assert abs(res.objective_s - 190.0 / PAPER.speed_max_m_s) < 1e-3
    assert res.verified


def test_verification_catches_a_path_through_an_obstacle() -> None:
    cor = straight_corridor(200.0, 40.0, 6)
    guess = samples_line_arc([cor.start_xy_m, cor.goal_xy_m], 10.0)
    block = Polygon([(90, -5), (110, -5), (110, 5), (90, 5)])  # on the axis (not in the corridor model)
    res = solve_corridor(cor, guess, limits=PAPER, scenario="heading", obstacles=[block])
    assert res.verification.min_obstacle_distance_m < 0
    assert not res.verified


def test_infeasible_problem_raises_with_solver_status() -> None:
    # fixed start heading pointing backwards and a tiny corridor: cannot turn at ψ = 1 deg/s²
    cor = straight_corridor(40.0, 6.0, 3, margin_m=2.0)
    guess = samples_line_arc([cor.start_xy_m, cor.goal_xy_m], 5.0)
    with pytest.raises(TrajectoryInfeasible) as info:
        solve_corridor(cor, guess, limits=PAPER, scenario="heading",
                       options=SolveOptions(start_heading_rad=math.pi, start_turn_rate_rad_s=0.0,
                                            max_refinements=0, max_iterations=200))
    assert info.value.solver_status


def test_corridor_validation_names_the_field() -> None:
    tri = np.array([[0, 0], [10, 0], [0, 10]], float)
    far = np.array([[50, 50], [60, 50], [50, 60]], float)
    with pytest.raises(InputError, match="share exactly one edge"):
        Corridor((tri, far), (1, 1), (51, 51))
    with pytest.raises(InputError, match="start_xy_m"):
        Corridor((tri,), (20, 20), (1, 1))
    with pytest.raises(InputError, match="degenerate"):
        Corridor((np.array([[0, 0], [1, 1], [2, 2]], float),), (0, 0), (1, 1))


def test_phase_links_map_through_the_shared_edge() -> None:
    cor = l_corridor()
    pr = OptimalControlProblem(cor, PAPER, Scenario.SPEED)
    for p, lk in enumerate(pr.links):
        a, b = cor.triangles_m[p], cor.triangles_m[p + 1]
        for i, j in zip(lk.shared_prev, lk.shared_next, strict=True):
            assert np.allclose(a[i], b[j])
        assert lk.opp_prev not in lk.shared_prev and lk.opp_next not in lk.shared_next
