"""Benchmark of the optimal-control step on the embedded Chicago map (prints JSON).

For each scenario (heading from the max-speed-radius seed, speed from the min-speed-radius seed,
and the speed scenario blended over both corridors): ``--runs`` cold solves (every CasADi
function and solver built afresh: the first query of a process), ``--runs`` new-structure solves
(compiled solvers dropped, the per-degree interval functions kept: a new query in a running
daemon) and ``--runs`` warm solves of the same query (compiled solvers reused from the structure
cache), each including ph refinement and verification; median/min/max of each, with the NLP build
time inside the cold median.  Also
the flat-SX variant (``expand=True``).  Baseline: the same problem by the uniform trapezoidal
transcription, refined (segments doubled) until its re-integration error is no worse than the
LGR result's (and, a second time, until its objective also agrees with LGR's to 1e-5) — the
ratio of its time to the LGR (cold and warm) medians is reported.

    .venv/bin/python bench/ocp.py [--runs 5] [--no-trapezoid] [--no-expand]
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _seeds(om, start, goal, radii):
    """Seeds from gcs_planner.planning when it exists, else the tests' stand-in."""
    try:
        from gcs_planner.planning import NavMesh, plan_seed
        t0 = time.perf_counter()
        mesh = NavMesh.build(om.area, om.obstacles)
        build = time.perf_counter() - t0
        return {r: plan_seed(mesh, start, goal, r) for r in radii}, "gcs_planner.planning", build
    except ImportError:
        sys.path.insert(0, str(REPO / "tests"))
        from trajectory_standin_seed import build_standin_seed
        return ({r: build_standin_seed(om.obstacles, om.area, start, goal, r) for r in radii},
                "tests/trajectory_standin_seed.py (planning not available)", None)


def _lower_bounds(om, start, goal, limits, radius):
    try:
        from gcs_planner.trajectory import lower_bound_s
        return (lower_bound_s(om.obstacles, om.area, start, goal, limits, 0.0),
                lower_bound_s(om.obstacles, om.area, start, goal, limits, radius))
    except ImportError:
        return None, None


def _stats(xs):
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-trapezoid", action="store_true")
    ap.add_argument("--no-expand", action="store_true", help="skip the flat-SX (expand=True) variant")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.presets import (
        CHICAGO_PAPER,
        PAPER_RADIUS_MAX_SPEED_M,
        PAPER_RADIUS_MIN_SPEED_M,
    )
    from gcs_planner.trajectory import SolveOptions, VehicleLimits, solve_blended, solve_optimal
    from gcs_planner.trajectory.collocation import _INTERVAL_CACHE, _SOLVER_CACHE
    from gcs_planner.trajectory.derivatives import _DERIV_CACHE

    def clear_caches(all_: bool = True) -> None:
        """Compiled solvers always; with ``all_`` also the per-degree interval functions and
        their derivatives (which a long-running process keeps across queries)."""
        _SOLVER_CACHE.clear()
        if all_:
            _INTERVAL_CACHE.clear()
            _DERIV_CACHE.clear()

    om = chicago_paper_obstacles()
    lim = VehicleLimits.paper()
    start, goal = CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m
    seeds, source, mesh_build_s = _seeds(om, start, goal, (PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M))
    opts = SolveOptions()
    out = {"seed_source": source, "mesh_build_s": mesh_build_s, "runs": args.runs,
           "options": {"mesh_tolerance": opts.mesh_tolerance, "nlp_tolerance": opts.nlp_tolerance,
                       "verify_tolerance_m": opts.verify_tolerance_m}, "scenarios": {}}
    cases = [("heading", "heading", PAPER_RADIUS_MAX_SPEED_M), ("speed", "speed", PAPER_RADIUS_MIN_SPEED_M),
             ("speed-blend", "blend", None)]
    for name, kind, radius in cases:
        def run(o=opts, kind=kind, radius=radius):
            if kind == "blend":
                b = solve_blended(seeds[PAPER_RADIUS_MAX_SPEED_M], seeds[PAPER_RADIUS_MIN_SPEED_M],
                                  limits=lim, obstacles=om.obstacles, options=o)
                return b.best, b
            return solve_optimal(seeds[radius], limits=lim, scenario=kind, obstacles=om.obstacles,
                                 options=o), None

        cold, builds = [], []
        for _ in range(args.runs):
            clear_caches()
            t0 = time.perf_counter()
            res, blend = run()
            cold.append(time.perf_counter() - t0)
            builds.append(res.build_time_s)
        new_query = []
        for _ in range(args.runs):  # a new query in a running process: per-degree functions cached
            clear_caches(all_=False)
            t0 = time.perf_counter()
            run()
            new_query.append(time.perf_counter() - t0)
        run()
        warm = []
        for _ in range(args.runs):  # the cache now holds every pass's compiled solver
            t0 = time.perf_counter()
            res, blend = run()
            warm.append(time.perf_counter() - t0)
        lb0, lbr = _lower_bounds(om, start, goal, lim, radius or PAPER_RADIUS_MIN_SPEED_M)
        v = res.verification
        entry = {
            "control": "psi" if kind == "heading" else "a, psi",
            "seed_radius_m": radius, "seed_length_m": None if radius is None else seeds[radius].length_m,
            "solve_time_cold_s": _stats(cold), "solve_time_new_structure_s": _stats(new_query),
            "solve_time_warm_s": _stats(warm),
            "nlp_build_time_cold_s": _stats(builds),
            "iterations": res.iterations, "mesh_refinements": res.mesh_refinements,
            "collocation_points": res.collocation_points, "nlp_variables": res.nlp_variables,
            "objective_s": res.objective_s, "seed_objective_s": res.seed_objective_s,
            "guess_objective_s": res.guess_objective_s,
            "lower_bound_s": lb0, "lower_bound_at_seed_radius_s": lbr,
            "objective_over_lower_bound": None if lb0 is None else res.objective_s / lb0,
            "verified": v.verified, "max_reintegration_error_m": v.max_reintegration_error_m,
            "min_obstacle_distance_m": v.min_obstacle_distance_m,
        }
        if kind == "blend":
            entry["blend"] = {c.label: (None if c.result is None else
                                        {"objective_s": c.result.objective_s, "verified": c.verified})
                              for c in blend.candidates}
            entry["kept"] = blend.best_label
        if kind != "blend" and not args.no_expand:  # flat SX graph: build slower, iterate faster
            ecold, ewarm = [], []
            for _ in range(args.runs):
                clear_caches()
                t0 = time.perf_counter()
                run(replace(opts, expand=True))
                ecold.append(time.perf_counter() - t0)
            for _ in range(args.runs):
                t0 = time.perf_counter()
                run(replace(opts, expand=True))
                ewarm.append(time.perf_counter() - t0)
            entry["expand_sx"] = {"solve_time_cold_s": _stats(ecold), "solve_time_warm_s": _stats(ewarm)}
        if kind != "blend" and not args.no_trapezoid:
            topts = replace(opts, transcription="trapezoid",
                            trapezoid_target_error_m=max(v.max_reintegration_error_m, 1e-3))
            t0 = time.perf_counter()
            tr = solve_optimal(seeds[radius], limits=lim, scenario=kind, obstacles=om.obstacles, options=topts)
            tt = time.perf_counter() - t0
            t0 = time.perf_counter()
            tr2 = solve_optimal(seeds[radius], limits=lim, scenario=kind, obstacles=om.obstacles,
                                options=replace(topts, trapezoid_target_objective_s=res.objective_s))
            tt2 = time.perf_counter() - t0
            entry["trapezoid_objective_matched"] = {
                "criterion": "re-integration error <= LGR's and |J - J_lgr| <= 1e-5 J_lgr",
                "solve_time_s": tt2, "ratio_to_lgr_cold_median": tt2 / statistics.median(cold),
                "ratio_to_lgr_warm_median": tt2 / statistics.median(warm),
                "objective_s": tr2.objective_s, "nodes": tr2.collocation_points,
                "segments_doublings": tr2.mesh_refinements,
                "max_reintegration_error_m": tr2.verification.max_reintegration_error_m}
            entry["trapezoid"] = {
                "criterion": "re-integration error <= LGR's",
                "solve_time_s": tt, "ratio_to_lgr_cold_median": tt / statistics.median(cold),
                "ratio_to_lgr_warm_median": tt / statistics.median(warm), "objective_s": tr.objective_s,
                "segments_doublings": tr.mesh_refinements, "nodes": tr.collocation_points,
                "nlp_variables": tr.nlp_variables, "iterations": tr.iterations,
                "max_reintegration_error_m": tr.verification.max_reintegration_error_m,
                "target_error_m": topts.trapezoid_target_error_m, "verified": tr.verified}
        out["scenarios"][name] = entry
    # the paper's Table 2, for this map (compute times: seed query; LGR cold median incl. refinement
    # and verification)
    table = []
    for name, seed_r, label in (("heading", PAPER_RADIUS_MAX_SPEED_M, "psi"),
                                ("speed", PAPER_RADIUS_MIN_SPEED_M, "a, psi")):
        e = out["scenarios"][name]
        sd = seeds[seed_r]
        table.append({"control": label, "method": f"seed (R = {seed_r:.2f} m)", "seed": "-",
                      "objective_s": e["seed_objective_s"],
                      "compute_time_s": getattr(sd, "query_time_s", None)})
        table.append({"control": label, "method": "LGR + ph (CasADi/IPOPT)", "seed": f"R = {seed_r:.2f} m",
                      "objective_s": e["objective_s"], "compute_time_s": e["solve_time_cold_s"]["median"]})
    out["paper_table"] = table
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
