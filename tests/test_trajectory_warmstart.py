"""Refinement passes warm-started with transferred multipliers: same answer, fewer iterations."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gcs_planner.trajectory.canonical import l_corridor, turn_then_straight_time_s
from gcs_planner.trajectory.collocation import LGRTranscription, PhaseMesh
from gcs_planner.trajectory.guess import guess_on_mesh, retime_seed, samples_line_arc
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.mesh import transfer, transfer_multipliers
from gcs_planner.trajectory.solve import SolveOptions, build_problem, solve_corridor

PAPER = VehicleLimits.paper()
LIM = VehicleLimits(PAPER.speed_max_m_s, PAPER.speed_min_m_s, PAPER.turn_rate_max_rad_s, 2.0, PAPER.accel_max_m_s2)


def _turn_problem():
    cor = l_corridor()
    guess = samples_line_arc([cor.start_xy_m, (40.0, 0.0), cor.goal_xy_m], 25.0)
    return cor, guess


def test_warm_started_refinement_gives_the_cold_answer_in_fewer_iterations() -> None:
    cor, guess = _turn_problem()
    exact = turn_then_straight_time_s(cor.start_xy_m, 0.0, cor.goal_xy_m, LIM.speed_max_m_s,
                                      LIM.turn_rate_max_rad_s, LIM.heading_accel_max_rad_s2)
    base = SolveOptions(start_heading_rad=0.0)
    warm = solve_corridor(cor, guess, limits=LIM, scenario="heading", options=base)
    cold = solve_corridor(cor, guess, limits=LIM, scenario="heading", options=replace(base, warm_start=False))
    assert warm.verified and cold.verified
    assert warm.mesh_refinements >= 1  # the warm start was exercised
    assert abs(warm.objective_s - exact) / exact < 1e-4
    assert abs(warm.objective_s - cold.objective_s) / cold.objective_s < 1e-5
    assert warm.iterations < cold.iterations


def test_multipliers_of_an_unchanged_mesh_are_copied_and_a_refined_one_is_a_converged_start() -> None:
    cor, guess = _turn_problem()
    timing = retime_seed(guess, LIM, Scenario.HEADING)
    pr = build_problem(cor, timing, LIM, Scenario.HEADING, SolveOptions(start_heading_rad=0.0))
    meshes = [PhaseMesh.uniform(2, 4) for _ in range(pr.n_phases)]
    g0, t_ref = guess_on_mesh(pr, timing, meshes)
    tr = LGRTranscription(pr, meshes)
    out = tr.solve(g0, t_ref_s=t_ref)
    same_lx, same_lg = transfer_multipliers(tr, out.lam_x, out.lam_g, LGRTranscription(pr, meshes))
    assert np.array_equal(same_lx, out.lam_x) and np.array_equal(same_lg, out.lam_g)
    # refine one phase (p-refinement): the transferred point needs only a few iterations
    finer = list(meshes)
    finer[1] = PhaseMesh((0.5, 0.5), (6, 6))
    tr2 = LGRTranscription(pr, finer, ipopt_options={"warm_start_init_point": "yes", "mu_init": 1e-5,
                                                     "warm_start_bound_push": 1e-9,
                                                     "warm_start_mult_bound_push": 1e-9})
    lx, lg = transfer_multipliers(tr, out.lam_x, out.lam_g, tr2)
    assert lx.shape == (tr2.n_w,) and lg.shape == (tr2.compiled.n_g,)
    guess2 = [transfer(ph, m) for ph, m in zip(out.phases, finer, strict=True)]
    out2 = tr2.solve(guess2, t_ref_s=t_ref, lam_x=lx, lam_g=lg)
    cold2 = LGRTranscription(pr, finer).solve(guess2, t_ref_s=t_ref)
    assert out2.success and cold2.success
    assert abs(out2.objective_s - cold2.objective_s) < 1e-5 * cold2.objective_s
    assert out2.iterations < cold2.iterations
