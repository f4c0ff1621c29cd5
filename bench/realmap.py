"""Real-map benchmark: ``plan`` end to end (process already started) on user-style maps.

Cases (each planned with ``--method seed`` and ``--method optimal``, heading scenario, the
paper's aircraft, default area and origin, figures off):

* ``city``: the shared City of Chicago footprint file
  (``../shared/geodata/chicago_loop_city_footprints_2018.geojson``, heights as storeys);
* ``city_no_heights``: the same file with every height property removed (every building an
  obstacle under the default policy);
* ``synthetic_60k_all_tall``: a seeded synthetic city cut to 60,000 footprint segments, every
  building 250 m tall (every footprint an obstacle); its streets are 30-60 m wide (avenues and
  arterials: the paper's aircraft needs 2 x 20.96 m of clearance, and the generator's default
  12-36 m downtown streets left most pairs with no path at all);
* ``synthetic_60k_no_heights``: the same city with no heights at all (every footprint an
  obstacle under the default policy).

A baseline plan stopped at its time limit counts as taking the limit: its time and the
speed-up are then lower bounds (``baseline_s_is_lower_bound``, ``speedup_is_lower_bound``).
Run it under ``ulimit -v`` (the baseline's all-pairs reference can ask for tens of GB on the
60K maps; a MemoryError is recorded as such).

Each run is one ``run_plan`` call from the file on disk (map loading, mesh, seed, bounds, OCP,
mission, files) over a fixed list of seeded start/goal pairs in free space 300-2000 m apart;
figures are not drawn (issue 17 takes them off the critical path).  Reported: min / median /
max seconds per case and method, the outcome counts, and, with ``--baseline REV`` (default
3ade494, the implementation before issue 12), the same plans with that revision's whole
``gcs_planner`` package imported beside the current one and run in the same process, with a
per-plan time limit (the old exact reference is all-pairs over the whole map: minutes).

With the map already loaded (``seed_map_loaded`` per case, skipped by ``--no-map-loaded``):
the same seed pairs through the daemon's planning-worker path, its context (map, obstacles,
mesh) built once (``context_build_s``) and reused; see :data:`MAP_LOADED_CONDITION`.  This is
what an operator waits for when the daemon already holds the map, not the issue's target
condition (from the file), which stays in ``targets``.

Usage: ``python bench/realmap.py [--quick] [--pairs N] [--optimal-pairs N] [--out FILE]
[--baseline REV | --no-baseline] [--baseline-limit-s S] [--cases CASE,...]
[--update FILE] [--no-map-loaded]``
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SHARED_CITY = REPO.parent / "shared" / "geodata" / "chicago_loop_city_footprints_2018.geojson"
HEIGHT_KEYS = ("height", "height_m", "height_ft", "levels", "building:levels", "stories",
               "floors", "height_m_est", "ref_height_m", "ref_floors", "render_height")


#: Endpoints' distance from every footprint (m): the paper aircraft's 20.96 m turn radius plus
#: the default safety margin of flight plans (>= 5 m, tracking + map error) and 4 m to spare;
#: nearer, a plan is refused at its endpoint (InputError), which measures nothing.
PAIR_CLEARANCE_M = 30.0

#: What ``seed_map_loaded`` measures (each case's JSON says it beside its figures).
MAP_LOADED_CONDITION = (
    "map already loaded: a daemon planning-worker context (planwork.WorkerContexts -> "
    "PlanContext.load: map, obstacles, grown obstacles, mesh) built once per map for the "
    "first pair's lat/lon request (context_build_s, not in the per-plan figure), then each seed "
    "plan timed from planwork.run_request (stored request -> PlanRequest -> run_plan with that "
    "context) to its plan files written, request option figures=false (the daemon's default "
    "draws them); context_reused says how many plans did reuse it")
#: What ``seed_daemon_as_is`` measures: the daemon's worker initializer's context.
DAEMON_AS_IS_CONDITION = (
    "the daemon's worker as it is: context built by planwork.load_context (the daemon's "
    "default request, local x/y endpoints, so the map's south-west corner as frame origin), "
    "then the same seed requests through planwork.run_request, figures=false; a lat/lon "
    "request chooses the map centre as origin, does not match that context and reloads the map "
    "inside run_plan (context_reused)")


def free_pairs(city_path: Path, n: int, seed: int):
    """``n`` seeded (start, goal, distance) pairs in free space (the acceptance tests' pairs:
    gcs_planner.maps.synthetic.free_space_pairs, :data:`PAIR_CLEARANCE_M` from every
    footprint) as ((lat, lon), (lat, lon), m)."""
    from gcs_planner.maps import load_map
    from gcs_planner.maps.synthetic import free_space_pairs

    return [((p.start.lat_deg, p.start.lon_deg), (p.goal.lat_deg, p.goal.lon_deg), p.distance_m)
            for p in free_space_pairs(load_map(city_path), n, seed,
                                      clearance_m=PAIR_CLEARANCE_M)]


def strip_heights(src: Path, dst: Path) -> Path:
    doc = json.loads(src.read_text())
    for f in doc["features"]:
        props = f.get("properties") or {}
        for k in HEIGHT_KEYS:
            props.pop(k, None)
    dst.write_text(json.dumps(doc))
    return dst


#: Street widths of the synthetic 60K city (m): avenues and arterials, 30-60 m kerb to kerb with
#: the buildings' 2-8 m set-backs on top.  The paper's aircraft needs 2 x 20.96 m of clearance,
#: so a downtown grid of 12-36 m streets (the generator's default) has no path for most pairs:
#: the benchmark then measured "no path" outcomes, not plans.  Seeded, the same city every run.
SYNTHETIC_STREET_WIDTH_M = (30.0, 60.0)
#: Side of the synthetic city (m): large enough to hold 60,000 segments at these street widths.
SYNTHETIC_SIDE_M = 12_000.0


def synthetic_60k(dst: Path, seed: int = 7, segments: int = 60_000, *,
                  heights: bool = False) -> Path:
    """A synthetic city (streets :data:`SYNTHETIC_STREET_WIDTH_M` wide) cut to ``segments``
    footprint segments, every footprint an obstacle: no heights at all (``heights=False``), or
    every building 250 m tall (``heights=True``)."""
    from gcs_planner.maps.synthetic import synthetic_city_geojson

    doc = synthetic_city_geojson(seed, n_segments=segments // 3, properties="none",
                                 width_m=SYNTHETIC_SIDE_M, height_m=SYNTHETIC_SIDE_M,
                                 street_width_m=SYNTHETIC_STREET_WIDTH_M)
    if heights:
        for f in doc["features"]:
            f["properties"] = {"name": f["properties"].get("name"), "height_m": 250.0}
    feats, total = [], 0
    for f in doc["features"]:
        n = len(f["geometry"]["coordinates"][0]) - 1
        if total + n > segments:
            break
        feats.append(f)
        total += n
    if total < segments - 6:
        raise SystemExit(f"bench/realmap.py: the synthetic city holds only {total} segments")
    doc["features"] = feats
    dst.write_text(json.dumps(doc))
    return dst


def load_baseline_package(rev: str):
    """The whole ``gcs_planner`` package at ``rev``, importable as ``_realmap_baseline``."""
    tmp = Path(tempfile.mkdtemp(prefix="realmap-baseline-"))
    tar = subprocess.run(["git", "-C", str(REPO), "archive", rev, "gcs_planner"], check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=tar, check=True)
    name = "_realmap_baseline"
    src = tmp / "gcs_planner"
    for f in src.rglob("*.py"):
        f.write_text(f.read_text().replace("gcs_planner", name))
    src.rename(tmp / name)
    sys.path.insert(0, str(tmp))
    return name


class _Timeout(Exception):
    pass


def _alarm(_sig, _frm):
    raise _Timeout()


def plan_once(pkg: str, map_path: Path, pair, method: str, out: Path, limit_s: float | None):
    """One plan end to end with package ``pkg``; returns (seconds, outcome label)."""
    req_mod = importlib.import_module(f"{pkg}.service.request")
    pipe = importlib.import_module(f"{pkg}.service.pipeline")
    frames = importlib.import_module(f"{pkg}.frames")
    errors = importlib.import_module(f"{pkg}.errors")
    (la, lo), (lb, lob), _ = pair
    req = req_mod.PlanRequest(map_path=map_path,
                              start=req_mod.Position(geo=frames.GeoPoint(la, lo)),
                              goal=req_mod.Position(geo=frames.GeoPoint(lb, lob)),
                              method=req_mod.Method(method))
    if limit_s:
        signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, limit_s)
    t0 = time.perf_counter()
    try:
        res = pipe.run_plan(req, out, write_figures=False)
        status = getattr(res, "status", None)
        label = getattr(status, "value", status)
    except _Timeout:  # the time limit is a lower bound of this plan's time
        return limit_s, f"timeout>{limit_s:.0f}s"
    except errors.PlannerError as exc:
        label = type(exc).__name__
    except MemoryError:  # the baseline's all-pairs reference on a big map (run under ulimit -v)
        return None, f"MemoryError after {time.perf_counter() - t0:.1f}s"
    finally:
        if limit_s:
            signal.setitimer(signal.ITIMER_REAL, 0)
    return time.perf_counter() - t0, str(label)


def _seed_req(pair) -> dict:
    (la, lo), (lb, lob), _ = pair
    return {"method": "seed", "scenario": "heading", "start": {"lat_deg": la, "lon_deg": lo},
            "goal": {"lat_deg": lb, "lon_deg": lob}, "options": {"figures": False}}


def map_loaded_runs(map_path: Path, pairs, out: Path, *, as_is: bool = False):
    """Seed plans through the daemon's planning-worker code (``planwork``): a
    ``WorkerContexts`` whose context is built once (timed: ``context_build_s``), then each
    pair's stored request through ``planwork.run_request`` (-> ``PlanRequest`` -> ``run_plan``
    with that context, files written), request option ``figures: false``.

    ``as_is=False``: the context is built for the first pair's lat/lon request (the frame every
    lat/lon request on this map chooses: the map centre), so it is reused ("map already
    loaded").  ``as_is=True``: built by the worker initializer ``planwork.load_context`` (the
    daemon's default request, local x/y endpoints: the map's south-west corner as origin).
    Returns (build seconds, plan seconds, outcome labels, how many plans reused the context:
    a plan whose frame or area does not match reloads the map inside ``run_plan``)."""
    from gcs_planner.errors import PlannerError
    from gcs_planner.service.daemon import planwork

    t0 = time.perf_counter()
    if as_is:
        contexts = planwork.load_context(str(map_path), None)
    else:
        contexts = planwork.WorkerContexts(str(map_path), None)
        contexts.get(planwork.to_plan_request(str(map_path), None, _seed_req(pairs[0])))
    build_s = time.perf_counter() - t0
    times, labels, reused = [], [], 0
    for i, pair in enumerate(pairs):
        t0 = time.perf_counter()
        try:
            res = planwork.run_request(contexts, _seed_req(pair), out / f"loaded-{i}",
                                       lambda _msg: None)
            label = str(res["status"])
            stages = (res.get("plan_json") or {}).get("stages") or {}
            reused += bool((stages.get("load") or {}).get("reused"))
        except PlannerError as exc:
            label = type(exc).__name__
        times.append(time.perf_counter() - t0)
        labels.append(label)
    return build_s, times, labels, reused


def spread(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return None
    return {"min": round(min(xs), 4), "median": round(float(np.median(xs)), 4),
            "max": round(max(xs), 4), "n": len(xs)}


def counts(labels):
    out: dict = {}
    for lab in labels:
        out[lab] = out.get(lab, 0) + 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 pairs, 1 optimal pair")
    ap.add_argument("--pairs", type=int, default=10, help="seed plans per case")
    ap.add_argument("--optimal-pairs", type=int, default=5, help="optimal plans per case")
    ap.add_argument("--baseline", default="3ade494", help="git revision to compare against")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--baseline-limit-s", type=float, default=120.0,
                    help="time limit of one baseline plan (s)")
    ap.add_argument("--baseline-pairs", type=int, default=2, help="baseline plans per case")
    ap.add_argument("--no-map-loaded", action="store_true",
                    help="skip the 'map already loaded' (daemon worker context) seed runs")
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    ap.add_argument("--update", type=Path, help="merge the cases run into this earlier "
                    "result file (each case keeps its own 'run': date, load, arguments)")
    ap.add_argument("--cases", help="comma-separated cases to run (default: all): city, "
                    "city_no_heights, synthetic_60k_all_tall, synthetic_60k_no_heights")
    args = ap.parse_args()
    if not SHARED_CITY.is_file():
        raise SystemExit(f"bench/realmap.py: {SHARED_CITY} not found (../shared absent)")
    n_seed = 3 if args.quick else args.pairs
    n_opt = 1 if args.quick else args.optimal_pairs
    tmp = Path(tempfile.mkdtemp(prefix="realmap-"))
    makers = {"city": lambda: SHARED_CITY,
              "city_no_heights": lambda: strip_heights(SHARED_CITY,
                                                       tmp / "city_no_heights.geojson"),
              "synthetic_60k_all_tall": lambda: synthetic_60k(
                  tmp / "synthetic_60k_tall.geojson", heights=True),
              "synthetic_60k_no_heights": lambda: synthetic_60k(tmp / "synthetic_60k.geojson")}
    chosen = list(makers) if not args.cases else [c.strip() for c in args.cases.split(",")]
    unknown = [c for c in chosen if c not in makers]
    if unknown:
        raise SystemExit(f"bench/realmap.py: unknown case(s) {unknown}; cases: {list(makers)}")
    maps = {case: makers[case]() for case in chosen}
    baseline = None if args.no_baseline else load_baseline_package(args.baseline)
    result: dict = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "load_avg_start": os.getloadavg()},
        "notes": "seconds per plan, end to end from the file on disk (process already "
                 "started, figures off); heading scenario, paper-group1 profile, default "
                 "area; baseline = the same plans with the package at the baseline revision, "
                 "same process, interleaved",
        "cases": {}}
    for case, path in maps.items():
        pairs = free_pairs(path if case != "city_no_heights" else SHARED_CITY,
                           max(n_seed, n_opt), seed=12)
        entry: dict = {"map": str(path), "pairs": len(pairs),
                       "pair_distances_m": [round(p[2], 1) for p in pairs]}
        # warm the imports and caches of both packages once (not timed)
        plan_once("gcs_planner", path, pairs[0], "seed", tmp / "warm", None)
        for method, n in (("seed", n_seed), ("optimal", n_opt)):
            cur_t, cur_l, old_t, old_l = [], [], [], []
            for i, pair in enumerate(pairs[:n]):
                t, lab = plan_once("gcs_planner", path, pair, method, tmp / f"{case}-{method}",
                                   None)
                cur_t.append(t)
                cur_l.append(lab)
                if baseline and i < args.baseline_pairs:
                    t, lab = plan_once(baseline, path, pair, method, tmp / f"old-{case}",
                                       args.baseline_limit_s)
                    old_t.append(t)
                    old_l.append(lab)
            e = {"current_s": spread(cur_t), "current_outcomes": counts(cur_l)}
            if baseline:
                timed_out = [lab.startswith("timeout") for lab in old_l]
                e["baseline_s"] = spread(old_t)
                e["baseline_outcomes"] = counts(old_l)
                e["baseline_s_is_lower_bound"] = any(timed_out)
                k = min(len(old_t), len(cur_t))
                speedups = [o / c for c, o in zip(cur_t[:k], old_t[:k], strict=True)
                            if c is not None and o is not None and c > 0]
                # a baseline plan stopped at its time limit: the speed-up is at least this
                e["speedup_baseline_over_current"] = spread(speedups)
                e["speedup_is_lower_bound"] = any(timed_out[:k])
            entry[method] = e
            print(f"{case} {method}: {json.dumps(e)}", file=sys.stderr, flush=True)
        if not args.no_map_loaded:
            for key, as_is in (("seed_map_loaded", False), ("seed_daemon_as_is", True)):
                load_before = os.getloadavg()
                build_s, lt, ll, reused = map_loaded_runs(path, pairs[:n_seed],
                                                          tmp / f"{case}-{key}", as_is=as_is)
                entry[key] = {
                    "condition": DAEMON_AS_IS_CONDITION if as_is else MAP_LOADED_CONDITION,
                    "context_build_s": round(build_s, 4), f"{key}_s": spread(lt),
                    "outcomes": counts(ll), "context_reused": f"{reused}/{len(lt)}",
                    "load_avg_start_end": [load_before, os.getloadavg()]}
                print(f"{case} {key}: {json.dumps(entry[key])}", file=sys.stderr, flush=True)
        entry["run"] = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                        "load_avg_end": os.getloadavg(), "argv": sys.argv[1:]}
        result["cases"][case] = entry
    result["machine"]["load_avg_end"] = os.getloadavg()
    result["baseline"] = None if baseline is None else args.baseline
    if args.update:  # the cases run replace theirs in an earlier run's file; the rest stay
        prev = json.loads(args.update.read_text())
        prev["cases"].update(result["cases"])
        prev.setdefault("updates", []).append({"cases": list(result["cases"]),
                                              "machine": result["machine"],
                                              "baseline": result["baseline"]})
        result = prev
    result["targets"] = {
        "city seed median <= 0.3 s": _ok(result, "city", "seed", 0.3),
        "city optimal median <= 1.5 s": _ok(result, "city", "optimal", 1.5),
        "city without heights seed median <= 0.3 s": _ok(result, "city_no_heights", "seed", 0.3),
        "city without heights optimal median <= 1.5 s":
            _ok(result, "city_no_heights", "optimal", 1.5),
        "60k all-obstacle seed median <= 1 s": _ok(result, "synthetic_60k_all_tall", "seed", 1.0),
        "60k without heights seed median <= 1 s":
            _ok(result, "synthetic_60k_no_heights", "seed", 1.0)}
    # not the target condition (that is from the file, above): reported beside it
    result["targets_map_already_loaded"] = {
        "condition": MAP_LOADED_CONDITION + "; NOT the issue's target condition (from the file)",
        **{f"{case} seed median <= {lim} s with the map already loaded":
           _ok_loaded(result, case, lim)
           for case, lim in (("city", 0.3), ("city_no_heights", 0.3),
                             ("synthetic_60k_all_tall", 1.0),
                             ("synthetic_60k_no_heights", 1.0))
           if "seed_map_loaded" in result["cases"].get(case, {})}}
    result["targets_map_already_loaded"]["daemon as is"] = (
        "seed_daemon_as_is per case: lat/lon requests do not reuse the worker initializer's "
        "context (context_reused), so today the daemon waits about as long as from the file")
    text = json.dumps(result, indent=2)
    print(text)
    if args.out or args.update:
        (args.out or args.update).write_text(text + "\n")


def _ok_loaded(result, case, limit):
    s = result["cases"][case]["seed_map_loaded"]["seed_map_loaded_s"]
    return None if s is None else bool(s["median"] <= limit)


def _ok(result, case, method, limit):
    if case not in result["cases"]:
        return None
    s = result["cases"][case][method]["current_s"]
    return None if s is None else bool(s["median"] <= limit) if math.isfinite(s["median"]) \
        else False


if __name__ == "__main__":
    main()
