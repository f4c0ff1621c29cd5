"""Corridor blending (beyond the paper): the speed scenario solved from both seed corridors.

The paper's two Triplanner runs give two corridors: the max-speed-radius one (wide channels only,
flown fast) and the min-speed-radius one (through the interior, flown slowly).  Both are solved in
the speed scenario; the best *verified* result is kept and both are reported.

Two things make that cheaper than two solves one after the other, with the same kept result:

* **Pruning by a lower bound.**  No trajectory through a corridor is faster than the shortest
  path through its triangles (the funnel at clearance 0) flown at max speed
  (:func:`corridor_lower_bound_s`).  The candidate with the smaller bound is solved first; when its
  verified objective is below the other's bound, the other cannot win and is not solved.
* **In parallel.**  When the first candidate's first mesh pass does not already beat the other's
  bound, the other is solved in a forked worker process meanwhile (``parallel``; only where
  forking is safe — a single-threaded process, at least two CPUs — and a CPU is idle: on a busy
  machine a worker only competes for the same core).  The worker is stopped as soon as the first
  result prunes it.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from shapely.geometry import Polygon

from gcs_planner.errors import TrajectoryInfeasible
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.problem import Corridor
from gcs_planner.trajectory.result import SolveProgress, TrajectoryResult
from gcs_planner.trajectory.solve import Progress, SolveOptions, corridor_from_seed, solve_optimal

log = logging.getLogger(__name__)

#: A candidate is pruned only when the kept objective is below its lower bound by this fraction
#: (numerical slack: the collocated path may cut a corridor edge by a hair).
PRUNE_MARGIN = 1e-4


@dataclass(frozen=True)
class BlendCandidate:
    """One corridor's outcome: the result, or the solver status it failed with, or why it was not
    solved (``skipped``: its lower bound could not beat the kept objective).

    ``solve_time_s``: wall time of its solve (0 when skipped); ``lower_bound_s``: its corridor's
    lower bound (:func:`corridor_lower_bound_s`), None when not computed."""

    label: str
    seed_radius_m: float
    result: TrajectoryResult | None
    error: str | None = None
    solve_time_s: float = 0.0
    lower_bound_s: float | None = None
    skipped: str | None = None

    @property
    def verified(self) -> bool:
        return self.result is not None and self.result.verified


@dataclass(frozen=True)
class BlendResult:
    """The kept result and every candidate (in label order: max-speed-radius, min-speed-radius).

    ``solve_time_s``: wall time of the whole blend (candidates solved in parallel overlap);
    ``compute_time_s``: the candidates' solve times summed; ``parallel``: a worker process was
    used."""

    best: TrajectoryResult
    best_label: str
    candidates: tuple[BlendCandidate, ...]
    solve_time_s: float = 0.0
    compute_time_s: float = 0.0
    parallel: bool = False


def corridor_shortest_length_m(corridor: Corridor) -> float:
    """Length of the shortest path from start to goal inside the corridor's triangles
    (:func:`gcs_planner.planning.corridor_bound.corridor_shortest_length_m`)."""
    from gcs_planner.planning.corridor_bound import corridor_shortest_length_m as shortest

    return shortest(corridor.triangles_m, corridor.start_xy_m, corridor.goal_xy_m)


def corridor_lower_bound_s(corridor: Corridor, limits: VehicleLimits) -> float:
    """No trajectory through ``corridor`` takes less than this: its shortest path at max speed."""
    return corridor_shortest_length_m(corridor) / limits.speed_max_m_s


def _lower_bound_or_none(seed: Any, limits: VehicleLimits) -> float | None:
    try:
        return corridor_lower_bound_s(corridor_from_seed(seed), limits)
    except Exception as exc:  # a bound is an optimisation only: without it both are solved
        log.info("no corridor lower bound (%s): both candidates are solved", exc)
        return None


def _solve_one(label: str, seed: Any, limits: VehicleLimits, obstacles: Sequence[Polygon],
               options: SolveOptions, progress: Progress | None, lower_bound_s: float | None,
               corridor_bound_s: float | None, pass_hook: Any = None) -> BlendCandidate:
    def relay(p: SolveProgress) -> None:
        if progress is not None:
            progress(SolveProgress(p.refinement, p.iteration, p.objective_s, p.infeasibility, label))

    t0 = time.perf_counter()
    try:
        res = solve_optimal(seed, limits=limits, scenario=Scenario.SPEED, obstacles=obstacles,
                            options=options, progress=relay if progress else None,
                            lower_bound_s=lower_bound_s, label=label, pass_hook=pass_hook)
        return BlendCandidate(label, float(seed.radius_m), res, solve_time_s=time.perf_counter() - t0,
                              lower_bound_s=corridor_bound_s)
    except TrajectoryInfeasible as exc:
        log.warning("blend candidate %s failed: %s", label, exc)
        return BlendCandidate(label, float(seed.radius_m), None, exc.solver_status or str(exc),
                              solve_time_s=time.perf_counter() - t0, lower_bound_s=corridor_bound_s)


def _can_fork() -> bool:
    """Forking is safe here: a fork start method, one thread (no lock held by another), 2+ CPUs."""
    import multiprocessing as mp

    return ("fork" in mp.get_all_start_methods() and threading.active_count() == 1
            and (os.cpu_count() or 1) >= 2)


def _idle_cpu() -> bool:
    """At least one CPU is idle (1-minute load average below the CPU count less one)."""
    try:
        return os.getloadavg()[0] <= (os.cpu_count() or 1) - 1.0
    except OSError:
        return False


class _Worker:
    """One candidate solved in a forked child process; the result comes back through a pipe."""

    def __init__(self, args: tuple) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        self.recv, send = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_worker_main, args=(send, args), daemon=True)
        self.proc.start()
        send.close()

    def result(self) -> BlendCandidate | None:
        try:
            out = self.recv.recv()
        except EOFError:
            out = None
        self.proc.join()
        return out

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.join()
        self.recv.close()


def _worker_main(send: Any, args: tuple) -> None:  # pragma: no cover - runs in the child
    try:
        send.send(_solve_one(*args))
    finally:
        send.close()
        os._exit(0)  # no atexit handlers, no flushing of the parent's buffers


def solve_blended(seed_max_radius: Any, seed_min_radius: Any, *, limits: VehicleLimits,
                  obstacles: Sequence[Polygon], options: SolveOptions | None = None,
                  progress: Progress | None = None, lower_bound_s: float | None = None,
                  prune: bool = True, parallel: bool = True) -> BlendResult:
    """Solve the speed scenario from both seeds; keep the fastest verified trajectory.

    Falls back to the fastest unverified one when none verifies (its ``verified`` is False, so it
    is never turned into a mission).  ``prune`` / ``parallel``: see the module docstring (neither
    changes which result is kept).

    Raises
    ------
    TrajectoryInfeasible
        Both solves failed (the message lists both solver statuses).
    """
    t_start = time.perf_counter()
    options = options if options is not None else SolveOptions()
    order = [("max-speed-radius", seed_max_radius), ("min-speed-radius", seed_min_radius)]
    bounds = {label: (_lower_bound_or_none(seed, limits) if prune else None) for label, seed in order}
    if all(b is not None for b in bounds.values()):
        order.sort(key=lambda ls: bounds[ls[0]])
    (label_a, seed_a), (label_b, seed_b) = order
    bound_b = bounds[label_b]
    worker: list[_Worker] = []
    hook = None
    if parallel and _can_fork():
        def hook(refinement: int, objective_s: float) -> None:
            """After the first candidate's first mesh pass (its objective is then within a
            fraction of a percent of the final one): start the other in a worker unless it
            will be pruned anyway, or no CPU is idle."""
            if refinement != 0 or worker:
                return
            if bound_b is not None and objective_s < bound_b * (1.0 - 10 * PRUNE_MARGIN):
                return
            if not _idle_cpu():
                return
            worker.append(_Worker((label_b, seed_b, limits, obstacles, options, None, lower_bound_s, bound_b)))
    cand_a = _solve_one(label_a, seed_a, limits, obstacles, options, progress, lower_bound_s,
                        bounds[label_a], hook)
    prunes = (cand_a.verified and bound_b is not None
              and cand_a.result.objective_s < bound_b * (1.0 - PRUNE_MARGIN))
    if prunes:
        for w in worker:
            w.stop()
        cand_b = BlendCandidate(label_b, float(seed_b.radius_m), None, lower_bound_s=bound_b,
                                skipped=(f"its corridor's lower bound {bound_b:.3f} s is above the "
                                         f"{label_a} objective {cand_a.result.objective_s:.3f} s"))
        log.info("blend candidate %s skipped: lower bound %.3f s > %.3f s", label_b, bound_b,
                 cand_a.result.objective_s)
    else:
        cand_b = worker[0].result() if worker else None
        if cand_b is None:  # no worker, or it died: solve here
            cand_b = _solve_one(label_b, seed_b, limits, obstacles, options, progress, lower_bound_s, bound_b)
    cands = sorted([cand_a, cand_b], key=lambda c: c.label)
    solved = [c for c in cands if c.result is not None]
    if not solved:
        raise TrajectoryInfeasible("speed scenario failed from both corridors",
                                   solver_status="; ".join(f"{c.label}: {c.error}" for c in cands))
    pool = [c for c in solved if c.verified] or solved
    best = min(pool, key=lambda c: c.result.objective_s)
    return BlendResult(best.result, best.label, tuple(cands), solve_time_s=time.perf_counter() - t_start,
                       compute_time_s=sum(c.solve_time_s for c in cands), parallel=bool(worker))
