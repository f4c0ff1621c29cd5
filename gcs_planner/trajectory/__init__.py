"""gcs_planner.trajectory — the optimal-control step (paper eqs. 15–40).

What (``problem``) vs how (``collocation`` = LGR with ph ``mesh`` refinement, ``trapezoid`` =
uniform baseline); ``guess`` from the seed; ``verify`` re-integrates independently; ``blend``
solves the speed scenario from both seed corridors.
"""

from gcs_planner.trajectory.blend import BlendCandidate, BlendResult, solve_blended
from gcs_planner.trajectory.guess import GuessPath, SeedTiming, retime_seed
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.problem import Corridor, OptimalControlProblem
from gcs_planner.trajectory.result import SolveProgress, TrajectoryResult
from gcs_planner.trajectory.solve import (
    SolveOptions,
    corridor_from_seed,
    guess_path_from_seed,
    lower_bound_s,
    seed_objective_of,
    seed_trajectory,
    solve_corridor,
    solve_optimal,
)
from gcs_planner.trajectory.verify import Verification

__all__ = [
    "BlendCandidate", "BlendResult", "Corridor", "GuessPath", "OptimalControlProblem", "Scenario",
    "SeedTiming", "SolveOptions", "SolveProgress", "TrajectoryResult", "Verification", "VehicleLimits",
    "corridor_from_seed", "guess_path_from_seed", "lower_bound_s", "retime_seed", "seed_objective_of",
    "seed_trajectory", "solve_blended", "solve_corridor", "solve_optimal",
]
