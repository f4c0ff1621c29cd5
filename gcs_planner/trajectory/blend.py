"""Corridor blending (beyond the paper): the speed scenario solved from both seed corridors.

The paper's two Triplanner runs give two corridors: the max-speed-radius one (wide channels only,
flown fast) and the min-speed-radius one (through the interior, flown slowly).  Both are solved in
the speed scenario; the best *verified* result is kept and both are reported.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from shapely.geometry import Polygon

from gcs_planner.errors import TrajectoryInfeasible
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.result import SolveProgress, TrajectoryResult
from gcs_planner.trajectory.solve import Progress, SolveOptions, solve_optimal

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BlendCandidate:
    """One corridor's outcome: the result, or the solver status it failed with."""

    label: str
    seed_radius_m: float
    result: TrajectoryResult | None
    error: str | None = None

    @property
    def verified(self) -> bool:
        return self.result is not None and self.result.verified


@dataclass(frozen=True)
class BlendResult:
    """The kept result and every candidate (in the order solved)."""

    best: TrajectoryResult
    best_label: str
    candidates: tuple[BlendCandidate, ...]


def solve_blended(seed_max_radius: Any, seed_min_radius: Any, *, limits: VehicleLimits,
                  obstacles: Sequence[Polygon], options: SolveOptions | None = None,
                  progress: Progress | None = None, lower_bound_s: float | None = None) -> BlendResult:
    """Solve the speed scenario from both seeds; keep the fastest verified trajectory.

    Falls back to the fastest unverified one when none verifies (its ``verified`` is False, so it
    is never turned into a mission).

    Raises
    ------
    TrajectoryInfeasible
        Both solves failed (the message lists both solver statuses).
    """
    options = options if options is not None else SolveOptions()
    cands = []
    for label, seed in (("max-speed-radius", seed_max_radius), ("min-speed-radius", seed_min_radius)):
        def relay(p: SolveProgress, label: str = label) -> None:
            if progress is not None:
                progress(SolveProgress(p.refinement, p.iteration, p.objective_s, p.infeasibility, label))

        try:
            res = solve_optimal(seed, limits=limits, scenario=Scenario.SPEED, obstacles=obstacles,
                                options=options, progress=relay if progress else None,
                                lower_bound_s=lower_bound_s, label=label)
            cands.append(BlendCandidate(label, float(seed.radius_m), res))
        except TrajectoryInfeasible as exc:
            log.warning("blend candidate %s failed: %s", label, exc)
            cands.append(BlendCandidate(label, float(seed.radius_m), None, exc.solver_status or str(exc)))
    solved = [c for c in cands if c.result is not None]
    if not solved:
        raise TrajectoryInfeasible("speed scenario failed from both corridors",
                                   solver_status="; ".join(f"{c.label}: {c.error}" for c in cands))
    pool = [c for c in solved if c.verified] or solved
    best = min(pool, key=lambda c: c.result.objective_s)
    return BlendResult(best.result, best.label, tuple(cands))
