"""Benchmark of the optimal-control step (prints JSON): Chicago both scenarios, against a baseline.

Cases on the embedded Chicago map, each including ph refinement and the solve_ivp verification:
``heading`` (max-speed-radius seed), ``speed`` (min-speed-radius seed, one corridor) and
``speed-blend`` (the speed scenario as ``plan`` solves it by default: blended over both
corridors).  Per case, ``--runs`` rounds of

* **cold**: every in-process cache dropped (CasADi functions, compiled solvers): the first query of
  a fresh process;
* **warm**: a *new* start or goal on the same map right after another query (per-degree functions
  kept, as in a running daemon or a fresh query from the web page; its solvers are new);
* **repeat**: the same query again (every compiled solver reused).

With ``--baseline REV`` (default ``3ade494``, the implementation before issue 17) the
``gcs_planner.trajectory`` package of that git revision is imported beside the current one and
timed in the same rounds, interleaved, so that ``ratio`` (baseline / current, per round, then
median) is what the machine's load disturbs least; wall and CPU times (``*_cpu``: this process
and its workers) both.  The speed-blend case reports the total
compute time of its candidates and each candidate's time (and which were pruned).

``--scaling``: solve time against route length on a synthetic city (routes of about 1–5 km and
up to ~250 corridor triangles), cold and warm, heading scenario: the ``scaling`` table.

``--trapezoid``: the uniform-trapezoid transcription baseline (slow; off by default).

``targets_met``: the issue's targets against the medians (absolute ones by wall time; the ratios
by wall and by CPU time — on a busy machine only the CPU ratios carry over).

    .venv/bin/python bench/ocp.py [--runs 5] [--baseline REV | --no-baseline] [--scaling] [--out FILE]
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BASELINE_REV = "3ade494"


def _cpu() -> float:
    """CPU seconds of this process and its waited-for children (a blend worker): what a busy
    machine disturbs far less than wall time."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _stats(xs):
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def load_baseline_trajectory(rev: str):
    """``gcs_planner.trajectory`` at git revision ``rev``, importable beside the current one (as
    ``_ocp_baseline_trajectory``; it uses the current planning/errors/presets modules)."""
    tmp = Path(tempfile.mkdtemp(prefix="ocp-baseline-"))
    tar = subprocess.run(["git", "-C", str(REPO), "archive", rev, "gcs_planner/trajectory"],
                         check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=tar, check=True)
    name = "_ocp_baseline_trajectory"
    dst = tmp / name
    dst.mkdir()
    for f in (tmp / "gcs_planner" / "trajectory").glob("*.py"):
        (dst / f.name).write_text(f.read_text().replace("gcs_planner.trajectory", name))
    sys.path.insert(0, str(tmp))
    return importlib.import_module(name)


class Impl:
    """One implementation of the trajectory package and its in-process caches."""

    def __init__(self, name: str, pkg) -> None:
        self.name = name
        self.pkg = pkg
        self.coll = importlib.import_module(pkg.__name__ + ".collocation")
        self.deriv = importlib.import_module(pkg.__name__ + ".derivatives")
        self.opts = pkg.SolveOptions()

    def clear(self, all_: bool = True) -> None:
        self.coll._SOLVER_CACHE.clear()
        if all_:
            self.coll._INTERVAL_CACHE.clear()
            self.deriv._DERIV_CACHE.clear()
        for extra in ("clear_caches",):  # a package may keep more (optional hook)
            fn = getattr(self.coll, extra, None)
            if fn is not None and all_:
                fn()

    def solve(self, kind: str, seeds: dict, lim, obstacles):
        """(kept result, blend details or None) for ``kind`` heading / speed / blend."""
        p = self.pkg
        if kind == "blend":
            b = p.solve_blended(seeds["max"], seeds["min"], limits=lim, obstacles=obstacles,
                                options=self.opts)
            cands = {}
            for c in b.candidates:
                t = getattr(c, "solve_time_s", None)
                if t is None:  # the baseline has no per-candidate time: its result's own
                    t = c.result.solve_time_s if c.result is not None else None
                cands[c.label] = {"solve_time_s": t,
                                  "objective_s": None if c.result is None else c.result.objective_s,
                                  "verified": c.verified, "skipped": getattr(c, "skipped", None),
                                  "corridor_lower_bound_s": getattr(c, "lower_bound_s", None)}
            total = sum(v["solve_time_s"] or 0.0 for v in cands.values())
            return b.best, {"kept": b.best_label, "candidates": cands, "compute_time_s": total,
                            "parallel": bool(getattr(b, "parallel", False))}
        key = "max" if kind == "heading" else "min"
        return p.solve_optimal(seeds[key], limits=lim, scenario=kind, obstacles=obstacles,
                               options=self.opts), None


def chicago_queries(mesh, lim):
    """The paper's query and other start/goal pairs on Chicago (the 'warm' new queries)."""
    from gcs_planner.planning import plan_seed
    from gcs_planner.presets import CHICAGO_PAPER

    pairs = [(CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m),
             ((70.0, 120.0), (790.0, 780.0)), ((61.0, 61.0), (760.0, 820.0)),
             ((90.0, 50.0), (820.0, 790.0))]
    r_max = lim.turn_radius_m(lim.speed_max_m_s)
    r_min = lim.turn_radius_m(lim.speed_min_m_s)
    out = []
    for s, g in pairs:
        out.append({"start_xy_m": s, "goal_xy_m": g,
                    "max": plan_seed(mesh, s, g, r_max), "min": plan_seed(mesh, s, g, r_min)})
    return out


def bench_chicago(impls: list[Impl], runs: int) -> dict:
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.planning import NavMesh

    om = chicago_paper_obstacles()
    cur = impls[0]
    lim = cur.pkg.VehicleLimits.paper()
    mesh = NavMesh.build(om.area, om.obstacles)
    queries = chicago_queries(mesh, lim)
    out: dict = {}
    for kind, name in (("heading", "heading"), ("speed", "speed"), ("blend", "speed-blend")):
        t = {im.name: {k: [] for k in ("cold", "warm", "repeat", "cold_cpu", "warm_cpu", "repeat_cpu")}
             for im in impls}
        last: dict = {}

        def timed(im, q, slot, keep=False, kind=kind, t=t, last=last):
            c0, t0 = _cpu(), time.perf_counter()
            res = im.solve(kind, q, lim, om.obstacles)
            t[im.name][slot].append(time.perf_counter() - t0)
            t[im.name][slot + "_cpu"].append(_cpu() - c0)
            if keep:
                last[im.name] = res

        for rnd in range(runs):
            for im in (impls if rnd % 2 == 0 else impls[::-1]):  # alternate who goes first
                im.clear()
                timed(im, queries[0], "cold", keep=True)
                timed(im, queries[1 + rnd % (len(queries) - 1)], "warm")
                im.solve(kind, queries[0], lim, om.obstacles)
                timed(im, queries[0], "repeat")
        entry: dict = {}
        for im in impls:
            res, blend = last[im.name]
            v = res.verification
            e = {(f"solve_time_{k}_s" if not k.endswith("_cpu") else f"solve_cpu_{k[:-4]}_s"): _stats(xs)
                 for k, xs in t[im.name].items()}
            e.update(objective_s=res.objective_s, seed_objective_s=res.seed_objective_s,
                     verified=bool(v.verified), max_reintegration_error_m=v.max_reintegration_error_m,
                     min_obstacle_distance_m=v.min_obstacle_distance_m, iterations=res.iterations,
                     mesh_refinements=res.mesh_refinements, collocation_points=res.collocation_points)
            if blend is not None:
                e["blend"] = blend
            entry[im.name] = e
        if len(impls) > 1:
            base, curr = impls[1].name, impls[0].name
            entry["ratio_baseline_over_current"] = {
                k: _stats([b / c for b, c in zip(t[base][k], t[curr][k], strict=True)])
                for k in ("cold", "warm", "repeat", "cold_cpu", "warm_cpu", "repeat_cpu")}
            entry["objective_rel_change"] = (entry[curr]["objective_s"] / entry[base]["objective_s"] - 1.0)
        out[name] = entry
    return out


SCALING_CITY = {"seed": 17, "n_segments": 4000, "width_m": 4200.0, "height_m": 3400.0}


def bench_scaling(cur: Impl, runs: int) -> dict:
    """Solve time against route length on a synthetic city (heading scenario, cold and warm):
    routes from near the south-west corner towards the north-east one, 20 %–100 % of the way
    (about 1.4–5.5 km, 40–175 corridor triangles)."""
    import numpy as np

    from gcs_planner.errors import PlannerError
    from gcs_planner.maps.synthetic import synthetic_city
    from gcs_planner.planning import NavMesh, plan_seed

    lim = cur.pkg.VehicleLimits.paper()
    om = synthetic_city(SCALING_CITY["seed"], n_segments=SCALING_CITY["n_segments"],
                        width_m=SCALING_CITY["width_m"], height_m=SCALING_CITY["height_m"])
    mesh = NavMesh.build(om.area, om.obstacles)
    r = lim.turn_radius_m(lim.speed_max_m_s)
    x0, y0, x1, y1 = om.area.bounds
    nudges = [(0.0, 0.0)] + [(sx * d, sy * d) for d in range(20, 260, 20)
                             for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))]
    start = np.array([x0 + 150.0, y0 + 150.0])
    span = np.array([x1 - x0 - 300.0, y1 - y0 - 300.0])
    rows = []
    for frac in (0.2, 0.4, 0.6, 0.8, 1.0):
        goal = start + frac * span
        seed = None
        for dx, dy in nudges:  # the nearest goal (in this order) with a path at clearance r
            try:
                seed = plan_seed(mesh, tuple(start), (goal[0] + dx, goal[1] + dy), r)
                break
            except PlannerError:
                continue
        if seed is None:
            continue
        cold, warm = [], []
        res = None
        for _ in range(runs):
            cur.clear()
            t0 = time.perf_counter()
            res = cur.pkg.solve_optimal(seed, limits=lim, scenario="heading", obstacles=om.obstacles,
                                        options=cur.opts)
            cold.append(time.perf_counter() - t0)
            cur.clear(all_=False)
            t0 = time.perf_counter()
            cur.pkg.solve_optimal(seed, limits=lim, scenario="heading", obstacles=om.obstacles,
                                  options=cur.opts)
            warm.append(time.perf_counter() - t0)
        rows.append({"route_length_m": float(seed.length_m), "phases": len(seed.corridor),
                     "solve_time_cold_s": _stats(cold), "solve_time_warm_s": _stats(warm),
                     "cold_s_per_phase": statistics.median(cold) / len(seed.corridor),
                     "objective_s": res.objective_s, "verified": bool(res.verified),
                     "mesh_refinements": res.mesh_refinements, "iterations": res.iterations,
                     "collocation_points": res.collocation_points})
    growth = None
    if len(rows) >= 2:
        a, b = rows[0], rows[-1]
        growth = ((b["solve_time_cold_s"]["median"] / a["solve_time_cold_s"]["median"])
                  / (b["phases"] / a["phases"]))
    return {"map": f"synthetic_city({SCALING_CITY})", "obstacles": len(om.obstacles),
            "scenario": "heading", "seed_radius_m": r, "rows": rows,
            "time_ratio_over_phase_ratio_longest_vs_shortest": growth}


def bench_trapezoid(cur: Impl, chicago: dict) -> dict:
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.planning import NavMesh

    om = chicago_paper_obstacles()
    lim = cur.pkg.VehicleLimits.paper()
    q = chicago_queries(NavMesh.build(om.area, om.obstacles), lim)[0]
    out = {}
    for kind in ("heading", "speed"):
        e = chicago[kind][cur.name]
        topts = replace(cur.opts, transcription="trapezoid",
                        trapezoid_target_error_m=max(e["max_reintegration_error_m"], 1e-3))
        t0 = time.perf_counter()
        tr = cur.pkg.solve_optimal(q["max" if kind == "heading" else "min"], limits=lim, scenario=kind,
                                   obstacles=om.obstacles, options=topts)
        tt = time.perf_counter() - t0
        out[kind] = {"criterion": "re-integration error <= LGR's", "solve_time_s": tt,
                     "ratio_to_lgr_cold_median": tt / e["solve_time_cold_s"]["median"],
                     "objective_s": tr.objective_s, "nodes": tr.collocation_points, "verified": tr.verified}
    return out


def targets_met(chicago: dict, targets: dict) -> dict:
    """Each target against the medians, by wall time and by CPU time (what load disturbs less;
    the absolute targets are the quiet machine's, so only the ratios carry over to a busy one)."""
    met: dict = {}
    for name in ("heading", "speed-blend"):
        e = chicago[name]
        cur = e["current"]
        row = {"cold_s": cur["solve_time_cold_s"]["median"] <= targets["cold_s"],
               "warm_s": cur["solve_time_warm_s"]["median"] <= targets["warm_s"]}
        ratio = e.get("ratio_baseline_over_current")
        if ratio is not None:
            need = targets["ratio_cold_heading" if name == "heading" else "ratio_cold_speed_blend"]
            row["ratio_cold"] = {"need": need, "wall": ratio["cold"]["median"], "cpu": ratio["cold_cpu"]["median"],
                                 "met_wall": ratio["cold"]["median"] >= need,
                                 "met_cpu": ratio["cold_cpu"]["median"] >= need}
        met[name] = row
    return met


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--baseline", default=BASELINE_REV, metavar="REV")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--scaling", action="store_true", help="also the route-length scaling table")
    ap.add_argument("--scaling-runs", type=int, default=1, help="runs per route length (default 1)")
    ap.add_argument("--trapezoid", action="store_true", help="also the uniform-trapezoid baseline")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    t_all = time.perf_counter()
    import gcs_planner.trajectory as cur_pkg

    impls = [Impl("current", cur_pkg)]
    if not args.no_baseline:
        impls.append(Impl("baseline", load_baseline_trajectory(args.baseline)))
    out: dict = {
        "benchmark": "ocp",
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                    "cpus": os.cpu_count(), "load_avg_1min_start": os.getloadavg()[0]},
        "runs": args.runs, "baseline_revision": None if args.no_baseline else args.baseline,
        "targets": {"cold_s": 0.25, "warm_s": 0.15, "ratio_cold_heading": 1.6, "ratio_cold_speed_blend": 3.5},
    }
    out["chicago"] = bench_chicago(impls, args.runs)
    if args.trapezoid:
        out["trapezoid"] = bench_trapezoid(impls[0], out["chicago"])
    if args.scaling:
        out["scaling"] = bench_scaling(impls[0], max(1, args.scaling_runs))
    # the paper's Table 2 for this map: seed query times and the optimal cold medians
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.planning import NavMesh, plan_seed
    from gcs_planner.presets import (
        CHICAGO_PAPER,
        PAPER_RADIUS_MAX_SPEED_M,
        PAPER_RADIUS_MIN_SPEED_M,
    )

    om = chicago_paper_obstacles()
    mesh = NavMesh.build(om.area, om.obstacles)
    table = []
    for name, r, label in (("heading", PAPER_RADIUS_MAX_SPEED_M, "psi"),
                           ("speed-blend", PAPER_RADIUS_MIN_SPEED_M, "a, psi")):
        q = [plan_seed(mesh, CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m, r).query_time_s
             for _ in range(20)]
        e = out["chicago"][name]["current"]
        table.append({"control": label, "method": f"seed (R = {r:.2f} m)", "objective_s": e["seed_objective_s"],
                      "compute_time_s": statistics.median(q)})
        row = {"control": label, "method": "LGR + ph (CasADi/IPOPT)", "objective_s": e["objective_s"],
               "compute_time_cold_s": e["solve_time_cold_s"]["median"],
               "compute_time_warm_s": e["solve_time_warm_s"]["median"]}
        if "baseline" in out["chicago"][name]:
            row["baseline_compute_time_cold_s"] = out["chicago"][name]["baseline"]["solve_time_cold_s"]["median"]
        table.append(row)
    out["paper_table"] = table
    out["targets_met"] = targets_met(out["chicago"], out["targets"])
    out["machine"]["load_avg_1min_end"] = os.getloadavg()[0]
    out["total_s"] = time.perf_counter() - t_all
    text = json.dumps(out, indent=2, default=float)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
