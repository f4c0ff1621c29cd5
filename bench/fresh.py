"""What a user waits for: fresh ``gcs-planner`` processes against a baseline revision (prints JSON).

Each figure is the wall time of a new ``python -m gcs_planner ...`` process, from start to exit
(median and min–max of ``--runs``), for the current tree and for a git worktree of ``--baseline``
(default ``3ade494``, before issue 17), run alternately in the same sitting:

* ``help``: ``gcs-planner --help``;
* ``plan_seed``: ``plan --preset chicago-paper --method seed`` (current: figures in the
  background, the default; also ``--no-figures`` and ``--figures wait``);
* ``plan_optimal_heading`` / ``plan_optimal_speed``: ``plan ... --method optimal`` (the speed
  scenario blended, the default), same figure modes;
* ``in_process_cold_solve_s``: the same optimal problem solved cold in this process (fresh
  CasADi functions), so that ``fresh_over_in_process`` is the issue's "fresh process ≤ 1.3× its
  solve" figure; ``figures_done_s``: when the background figures had both landed.

``breakdown_s`` (one more process per variant): the interpreter's start (``startup_s``: spawn
to the first line), the plan path's imports, then the pipeline's steps timed in that process
(map + mesh, seed queries, lower bounds, optimal solve — of which ``verification_scipy_import_s``
is the first ``import scipy.integrate`` of the verification —, mission, writing the files — with
``wait`` figures included —, starting the figure renderer) and the exit (``exit_s``: end of the
command to the process's end; the current tree's ``plan`` ends with ``cli.fast_exit``).
``imports_s`` times the plan path's imports alone in fresh interpreters.

Both trees are byte-compiled first (``compileall``): an installed package is, and this machine
sets ``PYTHONDONTWRITEBYTECODE``, which would otherwise make every fresh process compile the
project's modules from source (~0.25 s each time).

``in_process_cold_solve_s``: solvers built in the process (the CasADi caches dropped, no disk
cache: there is none), after an unmeasured first solve that imported what the solve imports.
``casadi_disk_cache_probe``: what a disk cache of the CasADi functions would save — building the
heading problem's functions against deserializing them (``Function.serialize``); measured, not
kept (deserializing is not faster than building).

    .venv/bin/python bench/fresh.py [--runs 5] [--baseline REV] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BASELINE_REV = "3ade494"
PLAN_IMPORTS = ("import gcs_planner.service.cli, gcs_planner.service.cmd_plan, "
                "gcs_planner.service.pipeline, gcs_planner.planning, gcs_planner.trajectory, "
                "gcs_planner.mission, gcs_planner.service.outputs")


def _stats(xs):
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


CPU: dict[str, list[float]] = {}


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(root: Path, args: list[str], env_extra: dict | None = None, cpu_key: str | None = None) -> float:
    """Wall time of one fresh process; its CPU time (user + system) goes to ``CPU[cpu_key]``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    env.update(env_extra or {})
    c0 = _children_cpu()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "gcs_planner", *args], cwd=root, env=env, check=False,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    if cpu_key is not None:
        CPU.setdefault(cpu_key, []).append(_children_cpu() - c0)
    return wall


def _imports(root: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(root)}
    code = f"import time; t = time.perf_counter(); {PLAN_IMPORTS}; print(time.perf_counter() - t)"
    out = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, check=True,
                         capture_output=True, text=True).stdout
    return float(out.strip().splitlines()[-1])


BREAKDOWN = r"""
import sys, time, json
marks = {"startup_s": time.time() - float(sys.argv[1])}
t0 = time.perf_counter()
import gcs_planner.service.cli as cli
import gcs_planner.service.pipeline as P
import gcs_planner.service.outputs as O
import gcs_planner.planning as PL
import gcs_planner.trajectory
import os
# the baseline tree has no plan package: do not let the editable install's finder bring in the
# current tree's (it imports names the baseline's trajectory package lacks)
if os.path.isdir(os.path.join(os.getcwd(), "gcs_planner", "plan")):
    import gcs_planner.plan as PB
else:
    PB = None
marks["imports_s"] = time.perf_counter() - t0
def wrap(mod, name, key):
    f = getattr(mod, name, None)
    if f is None:
        return
    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            marks[key] = marks.get(key, 0.0) + time.perf_counter() - t
    setattr(mod, name, g)
wrap(P.PlanContext, "load", "map_and_mesh_s")
wrap(PL, "plan_seed", "seed_queries_s")
wrap(P, "_bounds", "lower_bounds_s")
wrap(P, "_lower_bounds", "lower_bounds_s")
wrap(O, "write_all", "write_files_s")
wrap(P, "_solve", "optimal_solve_s")
wrap(O, "build_mission_and_fence", "mission_s")
wrap(PB, "write_bundle", "write_files_s")
wrap(O, "write_figures_detached", "start_figures_s")
try:  # the verification's first solve_ivp imports scipy.integrate: time that import alone
    import gcs_planner.trajectory.reintegration as R
    _ivp = R.solve_ivp
    def first_ivp(*a, **k):
        if "scipy.integrate" not in sys.modules:
            t = time.perf_counter()
            import scipy.integrate  # noqa: F401
            marks["verification_scipy_import_s"] = time.perf_counter() - t
        return _ivp(*a, **k)
    R.solve_ivp = first_ivp
except (ImportError, AttributeError):
    pass
t = time.perf_counter()
code = cli.main(sys.argv[2:])
marks["command_s"] = time.perf_counter() - t
marks["t_end"] = time.time()
print(json.dumps(marks), flush=True)
if getattr(cli, "FAST_EXIT_COMMANDS", ()) and sys.argv[2] in cli.FAST_EXIT_COMMANDS:
    cli.fast_exit(code)  # as cli.run does
"""


def _breakdown(root: Path, args: list[str]) -> dict:
    """Where a fresh plan process spends its time (same process, wrapped pipeline steps)."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", BREAKDOWN, repr(time.time()), *args], cwd=root,
                         env=env, check=False, capture_output=True, text=True)
    t_exit = time.time()
    wall = time.perf_counter() - t0
    try:
        marks = json.loads(out.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"error": out.stderr[-500:]}
    marks["exit_s"] = t_exit - marks.pop("t_end")
    marks["wall_s"] = wall
    marks["interpreter_and_exit_s"] = wall - marks.get("imports_s", 0.0) - marks.get("command_s", 0.0)
    return marks


def _wait_figures(out: Path, t0: float, timeout_s: float = 120.0) -> float | None:
    while time.perf_counter() - t0 < timeout_s:
        if (out / "plan.png").exists() and (out / "states.png").exists():
            return time.perf_counter() - t0
        time.sleep(0.01)
    return None


def in_process_cold(scenario: str) -> float:
    """The plan's optimal step, cold, in this process (CasADi caches dropped)."""
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.planning import NavMesh, plan_seed
    from gcs_planner.presets import CHICAGO_PAPER
    from gcs_planner.trajectory import VehicleLimits, solve_blended, solve_optimal
    from gcs_planner.trajectory.collocation import _INTERVAL_CACHE, _SOLVER_CACHE
    from gcs_planner.trajectory.derivatives import _DERIV_CACHE

    om = chicago_paper_obstacles()
    lim = VehicleLimits.paper()
    mesh = NavMesh.build(om.area, om.obstacles)
    s, g = CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m
    r_max, r_min = lim.turn_radius_m(lim.speed_max_m_s), lim.turn_radius_m(lim.speed_min_m_s)
    _SOLVER_CACHE.clear()
    _INTERVAL_CACHE.clear()
    _DERIV_CACHE.clear()
    c0 = time.process_time()
    t0 = time.perf_counter()
    if scenario == "heading":
        solve_optimal(plan_seed(mesh, s, g, r_max), limits=lim, scenario="heading", obstacles=om.obstacles)
    else:
        solve_blended(plan_seed(mesh, s, g, r_max), plan_seed(mesh, s, g, r_min), limits=lim,
                      obstacles=om.obstacles)
    return time.perf_counter() - t0, time.process_time() - c0


def casadi_cache_probe() -> dict:
    """Build time of the heading problem's CasADi functions (per-degree interval derivatives;
    per mesh pass the assembled grad_f / jac_g / hess_lag) against deserializing them: what a
    disk cache keyed by structure and degree could save at best (file reads not counted)."""
    import casadi as ca

    import gcs_planner.trajectory.collocation as C
    import gcs_planner.trajectory.derivatives as D
    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.planning import NavMesh, plan_seed
    from gcs_planner.presets import CHICAGO_PAPER
    from gcs_planner.trajectory import VehicleLimits, solve_optimal

    om = chicago_paper_obstacles()
    lim = VehicleLimits.paper()
    seed = plan_seed(NavMesh.build(om.area, om.obstacles), CHICAGO_PAPER.start_xy_m,
                     CHICAGO_PAPER.goal_xy_m, lim.turn_radius_m(lim.speed_max_m_s))
    passes: list[tuple[dict, float]] = []
    orig = C.assembled_derivatives

    def capture(*a, **k):
        t = time.perf_counter()
        r = orig(*a, **k)
        passes.append((r, time.perf_counter() - t))
        return r

    C._SOLVER_CACHE.clear()
    C._INTERVAL_CACHE.clear()
    D._DERIV_CACHE.clear()
    C.assembled_derivatives = capture
    try:
        solve_optimal(seed, limits=lim, scenario="heading", obstacles=om.obstacles)
    finally:
        C.assembled_derivatives = orig
    per_pass = []
    for opts, build in passes:
        blobs = [f.serialize() for f in opts.values() if isinstance(f, ca.Function)]
        t = time.perf_counter()
        for b in blobs:
            ca.Function.deserialize(b)
        per_pass.append({"build_s": build, "deserialize_s": time.perf_counter() - t,
                         "bytes": sum(len(b) for b in blobs)})
    per_degree = []
    for key, fn in list(C._INTERVAL_CACHE.items()):
        der = D._DERIV_CACHE[key]
        blobs = [f.serialize() for f in (fn, der.jac, der.grad, der.hess)]
        D._DERIV_CACHE.pop(key)
        t = time.perf_counter()
        D.interval_derivatives(key, fn, fn.size1_in(0), fn.size1_in(1), key[2])
        build = time.perf_counter() - t
        t = time.perf_counter()
        for b in blobs:
            ca.Function.deserialize(b)
        per_degree.append({"degree": key[2], "derivatives_build_s": build,
                           "deserialize_all_four_s": time.perf_counter() - t})
    return {"assembled_derivatives_per_pass": per_pass, "per_degree": per_degree,
            "note": "the nlpsol itself cannot be serialized with the plan's Python iteration "
                    "callback; a cache of the rest would save at most the build_s less "
                    "deserialize_s above"}


def _summary(out: dict) -> dict:
    """The headline figures: each target's ratio (wall and CPU), and where a fresh optimal
    process spends its wall time beyond the in-process cold solve."""
    c = out["cases"]
    bg = "current_figures_background"
    res: dict = {"definitions": {
        "fresh": "a new `python -m gcs_planner plan ...` process, figures in the background "
                 "(the default), wall time from spawn to exit; there is no disk cache",
        "in_process_cold_solve": "the same optimal problem solved in an already-imported "
                                 "process with its CasADi functions built anew"}}
    for case in ("plan_optimal_heading", "plan_optimal_speed"):
        e = c[case]
        b = e[bg].get("breakdown_s", {})
        res[case] = {
            "fresh_wall_s": e[bg]["wall_s"]["median"],
            "in_process_cold_solve_s": e["in_process_cold_solve_s"]["median"],
            "fresh_over_in_process_cold": e["fresh_over_in_process"][bg],
            "fresh_over_in_process_cold_cpu": e["fresh_over_in_process_cpu"][bg],
            "target_max": 1.3,
            "one_fresh_process_s": {k: b.get(k) for k in (
                "startup_s", "imports_s", "map_and_mesh_s", "seed_queries_s", "lower_bounds_s",
                "optimal_solve_s", "verification_scipy_import_s", "mission_s", "write_files_s",
                "start_figures_s", "exit_s", "wall_s")},
        }
    for case, name in (("plan_seed", bg), ("help", "current")):
        res[case] = {"current_over_baseline": c[case]["ratio_current_over_baseline"][name],
                     "current_over_baseline_cpu": c[case]["cpu_ratio_current_over_baseline"][name],
                     "target_max": 0.25 if case == "plan_seed" else 0.3}
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--baseline", default=BASELINE_REV, metavar="REV")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="fresh-bench-"))
    base = tmp / "baseline"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(base), args.baseline],
                   check=True, capture_output=True)
    roots = {"current": REPO, "baseline": base}
    plan = ["plan", "--preset", "chicago-paper", "--quiet"]
    cases = {
        "help": {"current": [["--help"]], "baseline": [["--help"]]},
        "plan_seed": {"current": [plan + ["--method", "seed"]], "baseline": [plan + ["--method", "seed"]]},
        "plan_optimal_heading": {"current": [plan + ["--method", "optimal", "--scenario", "heading"]],
                                 "baseline": [plan + ["--method", "optimal", "--scenario", "heading"]]},
        "plan_optimal_speed": {"current": [plan + ["--method", "optimal", "--scenario", "speed"]],
                               "baseline": [plan + ["--method", "optimal", "--scenario", "speed"]]},
    }
    modes = {"background": [], "none": ["--no-figures"], "wait": ["--figures", "wait"]}
    out: dict = {"benchmark": "fresh-process", "baseline_revision": args.baseline, "runs": args.runs,
                 "machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                             "cpus": os.cpu_count(), "load_avg_1min_start": os.getloadavg()[0]},
                 "cases": {}}
    out["bytecode"] = "both trees byte-compiled (compileall) before timing, as an installed package is"
    try:
        for root in roots.values():
            subprocess.run([sys.executable, "-m", "compileall", "-q", str(root / "gcs_planner")],
                           check=False, capture_output=True)
        # warm the file cache of both trees once
        for root in roots.values():
            _run(root, plan + ["--method", "seed", "--out", str(tmp / "warmup"), "--no-figures"])
        for case, spec in cases.items():
            entry: dict = {}
            is_plan = case != "help"
            variants = [("baseline", "baseline", spec["baseline"][0])]
            if is_plan:
                variants += [(f"current_figures_{m}", "current", spec["current"][0] + extra)
                             for m, extra in modes.items()]
            else:
                variants.append(("current", "current", spec["current"][0]))
            times = {name: [] for name, _, _ in variants}
            figs: list[float] = []
            for rnd in range(args.runs):
                for name, who, argv_ in (variants if rnd % 2 == 0 else variants[::-1]):
                    d = tmp / f"{case}-{name}-{rnd}"
                    argv_full = argv_ + (["--out", str(d)] if is_plan else [])
                    t0 = time.perf_counter()
                    dt = _run(roots[who], argv_full, cpu_key=f"{case}/{name}")
                    times[name].append(dt)
                    if name == "current_figures_background":
                        fd = _wait_figures(d, t0)
                        if fd is not None:
                            figs.append(fd)
            for name, xs in times.items():
                entry[name] = {"wall_s": _stats(xs), "cpu_s": _stats(CPU[f"{case}/{name}"])}
            if is_plan:  # one breakdown run per variant (the baseline's steps are named alike)
                for name, who, argv_ in variants:
                    d = tmp / f"{case}-{name}-breakdown"
                    entry[name]["breakdown_s"] = _breakdown(roots[who], argv_ + ["--out", str(d)])
            if figs:
                entry["current_figures_background"]["figures_done_s"] = _stats(figs)
            b = statistics.median(times["baseline"])
            entry["ratio_current_over_baseline"] = {
                name: statistics.median(times[name]) / b for name in times if name != "baseline"}
            bc = statistics.median(CPU[f"{case}/baseline"])
            entry["cpu_ratio_current_over_baseline"] = {
                name: statistics.median(CPU[f"{case}/{name}"]) / bc for name in times if name != "baseline"}
            out["cases"][case] = entry
        out["imports_s"] = {who: _stats([_imports(root) for _ in range(args.runs)]) for who, root in roots.items()}
        for scen, case in (("heading", "plan_optimal_heading"), ("speed", "plan_optimal_speed")):
            in_process_cold(scen)  # unmeasured: the solve's own first-use imports (scipy.integrate)
            runs = [in_process_cold(scen) for _ in range(max(3, args.runs))]
            cold, cold_cpu = [r[0] for r in runs], [r[1] for r in runs]
            e = out["cases"][case]
            e["in_process_cold_solve_s"] = _stats(cold)
            e["in_process_cold_solve_cpu_s"] = _stats(cold_cpu)
            e["fresh_over_in_process"] = {
                name: e[name]["wall_s"]["median"] / statistics.median(cold)
                for name in e if name.startswith("current_figures_")}
            e["fresh_over_in_process_cpu"] = {
                name: e[name]["cpu_s"]["median"] / statistics.median(cold_cpu)
                for name in e if name.startswith("current_figures_")}
        out["casadi_disk_cache_probe"] = casadi_cache_probe()
        c = out["cases"]
        out["targets"] = {
            "plan_optimal_fresh_over_in_process_cold_max": 1.3,
            "plan_seed_over_baseline_max": 0.25,
            "help_over_baseline_max": 0.3,
            "met": {
                "plan_optimal_heading": c["plan_optimal_heading"]["fresh_over_in_process"]["current_figures_background"] <= 1.3,
                "plan_optimal_speed": c["plan_optimal_speed"]["fresh_over_in_process"]["current_figures_background"] <= 1.3,
                "plan_seed": c["plan_seed"]["ratio_current_over_baseline"]["current_figures_background"] <= 0.25,
                "help": c["help"]["ratio_current_over_baseline"]["current"] <= 0.3,
            },
            "met_by_cpu_time": {
                "plan_optimal_heading": c["plan_optimal_heading"]["fresh_over_in_process_cpu"]["current_figures_background"] <= 1.3,
                "plan_optimal_speed": c["plan_optimal_speed"]["fresh_over_in_process_cpu"]["current_figures_background"] <= 1.3,
                "plan_seed": c["plan_seed"]["cpu_ratio_current_over_baseline"]["current_figures_background"] <= 0.25,
                "help": c["help"]["cpu_ratio_current_over_baseline"]["current"] <= 0.3,
            },
        }
        out["summary"] = _summary(out)
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)],
                       check=False, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    out["machine"]["load_avg_1min_end"] = os.getloadavg()[0]
    out["total_s"] = time.perf_counter() - t_all
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
