"""Seed planning: clearance triangulation, channel search, funnel with arcs, exact reference.

Public API::

    NavMesh.build(area, obstacles) -> NavMesh          # CDT + local clearance refinement
    plan_seed(mesh, start_xy_m, goal_xy_m, radius_m, *, mode=SearchMode.FIRST) -> SeedPath
    SearchMode.FIRST / SearchMode.BEST
    SeedPath, LineElement, ArcElement, CorridorTriangle, PathSamples
    exact_shortest_length_m(obstacles, area, start_xy_m, goal_xy_m, radius_m) -> float
"""

from gcs_planner.planning.navmesh import NavMesh
from gcs_planner.planning.path import (
    ArcElement,
    CorridorTriangle,
    LineElement,
    PathSamples,
    SearchMode,
    SeedPath,
)
from gcs_planner.planning.reference import ExactReference, exact_shortest_length_m
from gcs_planner.planning.seed import plan_seed

__all__ = [
    "ArcElement",
    "CorridorTriangle",
    "ExactReference",
    "LineElement",
    "NavMesh",
    "PathSamples",
    "SearchMode",
    "SeedPath",
    "exact_shortest_length_m",
    "plan_seed",
]
