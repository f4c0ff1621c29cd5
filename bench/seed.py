"""Seed planner benchmark: mesh build and query times, and path lengths against the exact reference.

Prints one JSON document:

* ``chicago``: the embedded Chicago map (``gcs_planner.maps.chicago_paper_obstacles``) with the
  paper's query at both paper radii: mesh build time, FIRST / BEST query times, lengths, the
  exact shortest length and the ratios.
* ``synthetic``: seeded synthetic cities of 1K, 10K and 60K obstacle segments: mesh build time
  and FIRST / BEST query times over random start/goal pairs.
* ``ratios``: >= 500 random queries (synthetic cities and Chicago) against the exact tangent-graph
  reference: FIRST and BEST length / exact.

Times are wall-clock seconds / milliseconds on a shared machine; each figure is reported as
min / median / max over repeated runs (``runs``), query times as median and p95 over queries.

* ``baseline`` (with ``--baseline REV``): the planning package as of git revision ``REV`` is
  loaded beside the current one and both are timed in the same process, interleaved (Chicago
  FIRST queries at both radii, 60K-segment mesh build and FIRST queries): medians and the
  per-round ratios current / baseline, which the machine's load affects far less than the
  absolute times.

Usage: ``python bench/seed.py [--quick] [--runs N] [--out FILE] [--baseline REV]``
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gcs_planner.errors import InputError, NoPathError
from gcs_planner.maps import chicago_paper_obstacles
from gcs_planner.maps.synthetic import synthetic_city
from gcs_planner.planning import ExactReference, NavMesh, SearchMode, plan_seed
from gcs_planner.presets import (
    CHICAGO_PAPER,
    PAPER_RADIUS_MAX_SPEED_M,
    PAPER_RADIUS_MIN_SPEED_M,
)


def spread(values) -> dict:
    v = np.asarray(values, float)
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def query_stats(times_s) -> dict:
    t = np.asarray(times_s) * 1e3
    return {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)), "n": int(t.size)}


def random_pairs(om, mesh, radius_m, n, rng, max_tries=50):
    x0, y0, x1, y1 = om.area.bounds
    pairs = []
    tries = 0
    while len(pairs) < n and tries < max_tries * n:
        tries += 1
        s = (x0 + rng.uniform(0.02, 0.98) * (x1 - x0), y0 + rng.uniform(0.02, 0.98) * (y1 - y0))
        g = (x0 + rng.uniform(0.02, 0.98) * (x1 - x0), y0 + rng.uniform(0.02, 0.98) * (y1 - y0))
        try:
            plan_seed(mesh, s, g, radius_m)
        except (InputError, NoPathError):
            continue
        pairs.append((s, g))
    return pairs


def bench_build(om, runs):
    times, mesh = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        mesh = NavMesh.build(om.area, om.obstacles)
        times.append(time.perf_counter() - t0)
    return mesh, spread(times)


def bench_queries(mesh, pairs, radius_m, mode, runs):
    medians, p95s, all_t = [], [], []
    for _ in range(runs):
        ts = [plan_seed(mesh, s, g, radius_m, mode=mode).query_time_s for s, g in pairs]
        q = query_stats(ts)
        medians.append(q["median"])
        p95s.append(q["p95"])
        all_t += ts
    return {"median_ms": spread(medians), "p95_ms": spread(p95s), "queries": len(pairs)}


def bench_chicago(runs):
    om = chicago_paper_obstacles()
    mesh, build = bench_build(om, runs)
    s, g = CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m
    out = {"mesh_build_s": build, "obstacles": len(om.obstacles),
           "segments": int(mesh.segments_m.shape[0]), "triangles": mesh.n_triangles,
           "steiner_points": mesh.steiner_points, "refinement_rounds": mesh.refinement_rounds,
           "radii": {}}
    for r in (PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M):
        exact = ExactReference(om.obstacles, om.area, r).shortest_length_m(s, g)
        row = {"exact_length_m": exact}
        for mode in SearchMode:
            times = []
            for _ in range(runs):
                rep = [plan_seed(mesh, s, g, r, mode=mode) for _ in range(50)]
                times.append(float(np.median([p.query_time_s for p in rep]) * 1e3))
            p = rep[-1]
            row[mode.value] = {"query_ms": spread(times), "length_m": p.length_m,
                               "ratio_to_exact": p.length_m / exact,
                               "corridor_triangles": len(p.corridor),
                               "elements": len(p.elements)}
        out["radii"][f"{r:.2f}"] = row
    return out


def bench_synthetic(sizes, runs, n_queries, radius_m, best_queries):
    out = {}
    for n in sizes:
        om = synthetic_city(11, n_segments=n)
        mesh, build = bench_build(om, runs)
        rng = np.random.default_rng(n)
        pairs = random_pairs(om, mesh, radius_m, n_queries, rng)
        row = {"mesh_build_s": build, "segments": int(mesh.segments_m.shape[0]),
               "triangles": mesh.n_triangles, "steiner_points": mesh.steiner_points,
               "refinement_rounds": mesh.refinement_rounds,
               "residual_disturbances": mesh.residual_disturbances,
               "area_km2": om.area.area / 1e6, "radius_m": radius_m,
               "first": bench_queries(mesh, pairs, radius_m, SearchMode.FIRST, runs),
               "best": bench_queries(mesh, pairs[:best_queries], radius_m, SearchMode.BEST, 1)}
        out[str(n)] = row
    return out


def bench_ratios(n_per_group, chicago_per_radius):
    rng = np.random.default_rng(20240603)
    first, best, kinds = [], [], []
    t_first, t_best = [], []
    groups = [("synthetic", seed, r) for seed in range(4) for r in (3.0, 9.0, 16.0)]
    groups += [("chicago", 0, r) for r in (PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M)]
    meshes = {}
    for kind, seed, r in groups:
        if (kind, seed) not in meshes:
            om = chicago_paper_obstacles() if kind == "chicago" else synthetic_city(
                seed, n_segments=300)
            meshes[kind, seed] = (om, NavMesh.build(om.area, om.obstacles))
        om, mesh = meshes[kind, seed]
        ref = ExactReference(om.obstacles, om.area, r)
        n = chicago_per_radius if kind == "chicago" else n_per_group
        for s, g in random_pairs(om, mesh, r, n, rng):
            pf = plan_seed(mesh, s, g, r)
            pb = plan_seed(mesh, s, g, r, mode=SearchMode.BEST)
            ex = ref.shortest_length_m(s, g)
            first.append(pf.length_m / ex)
            best.append(pb.length_m / ex)
            t_first.append(pf.query_time_s)
            t_best.append(pb.query_time_s)
            kinds.append(kind)
    first, best = np.array(first), np.array(best)

    def summary(x):
        return {"min": float(x.min()), "median": float(np.median(x)),
                "p95": float(np.percentile(x, 95)), "max": float(x.max()),
                "within_1pct": float(np.mean(x <= 1.01)),
                "shorter_than_exact": int(np.sum(x < 1 - 1e-9))}

    return {"queries": int(first.size), "chicago_queries": int(sum(k == "chicago" for k in kinds)),
            "first": summary(first), "best": summary(best),
            "first_query_ms": query_stats(t_first), "best_query_ms": query_stats(t_best)}


def load_baseline(rev: str):
    """The ``gcs_planner.planning`` package at git revision ``rev``, importable beside the
    current one (as ``_seed_baseline_planning``)."""
    repo = Path(__file__).resolve().parent.parent
    tmp = Path(tempfile.mkdtemp(prefix="seed-baseline-"))
    tar = subprocess.run(["git", "-C", str(repo), "archive", rev, "gcs_planner/planning"],
                         check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=tar, check=True)
    name = "_seed_baseline_planning"
    dst = tmp / name
    dst.mkdir()
    for f in (tmp / "gcs_planner" / "planning").glob("*.py"):
        (dst / f.name).write_text(f.read_text().replace("gcs_planner.planning", name))
    sys.path.insert(0, str(tmp))
    return importlib.import_module(name)


def bench_baseline(rev: str, runs: int, n_queries: int) -> dict:
    """Current vs baseline package, timed interleaved in this process."""
    import gcs_planner.planning as cur

    old = load_baseline(rev)
    out: dict = {"revision": rev}
    om = chicago_paper_obstacles()
    s, g = CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m
    meshes = {k: m.NavMesh.build(om.area, om.obstacles) for k, m in (("cur", cur), ("old", old))}
    for r in (PAPER_RADIUS_MAX_SPEED_M, PAPER_RADIUS_MIN_SPEED_M):
        t = {"cur": [], "old": []}
        for _ in range(5 * runs):
            for k, m in (("old", old), ("cur", cur)):
                t[k].append(np.median([m.plan_seed(meshes[k], s, g, r).query_time_s
                                       for _ in range(30)]) * 1e3)
        ratio = np.array(t["cur"]) / np.array(t["old"])
        out[f"chicago_first_{r:.2f}"] = {"current_ms": spread(t["cur"]),
                                         "baseline_ms": spread(t["old"]),
                                         "ratio": spread(ratio)}
    om = synthetic_city(11, n_segments=60000)
    tb = {"cur": [], "old": []}
    for _ in range(runs):
        for k, m in (("old", old), ("cur", cur)):
            t0 = time.perf_counter()
            meshes[k] = m.NavMesh.build(om.area, om.obstacles)
            tb[k].append(time.perf_counter() - t0)
    ratio = np.array(tb["cur"]) / np.array(tb["old"])
    out["build_60k"] = {"current_s": spread(tb["cur"]), "baseline_s": spread(tb["old"]),
                        "ratio": spread(ratio)}
    pairs = random_pairs(om, meshes["cur"], 5.0, n_queries, np.random.default_rng(60000))
    tq = {"cur": [], "old": []}
    for _ in range(runs):
        for k, m in (("old", old), ("cur", cur)):
            tq[k].append(np.median([m.plan_seed(meshes[k], a, b, 5.0).query_time_s
                                    for a, b in pairs]) * 1e3)
    ratio = np.array(tq["cur"]) / np.array(tq["old"])
    out["first_60k"] = {"current_ms": spread(tq["cur"]), "baseline_ms": spread(tq["old"]),
                        "ratio": spread(ratio), "queries": len(pairs)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes and few queries")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--baseline", metavar="REV",
                    help="also time the planning package of this git revision, interleaved")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    runs = 1 if args.quick else args.runs
    result = {
        "benchmark": "seed",
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                    "cpus": os.cpu_count(), "numpy": np.__version__,
                    "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None},
        "runs": runs,
        "chicago": bench_chicago(runs),
        "synthetic": bench_synthetic([1000, 10000] if args.quick else [1000, 10000, 60000],
                                     runs, 10 if args.quick else 40, 5.0,
                                     3 if args.quick else 10),
        "ratios": bench_ratios(5 if args.quick else 35, 5 if args.quick else 45),
    }
    if args.baseline:
        result["baseline"] = bench_baseline(args.baseline, runs, 10 if args.quick else 40)
    result["total_s"] = time.perf_counter() - t0
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
