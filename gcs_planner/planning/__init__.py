"""Seed planning: clearance triangulation, channel search, funnel with arcs, exact reference.

Public API::

    NavMesh.build(area, obstacles) -> NavMesh          # CDT + local clearance refinement
    plan_seed(mesh, start_xy_m, goal_xy_m, radius_m, *, mode=SearchMode.FIRST) -> SeedPath
    SearchMode.FIRST / SearchMode.BEST
    SeedPath, LineElement, ArcElement, CorridorTriangle, PathSamples
    exact_shortest_length_m(obstacles, area, start_xy_m, goal_xy_m, radius_m) -> float
    ExactReference(obstacles, area, radius_m).shortest_length_m(start, goal)  # many queries

Conventions: ENU metres.  The clearance radius is kept from every ORIGINAL obstacle polygon
and from the area boundary (the boundary is a wall: start/goal closer than r to it are
rejected).  Every returned path is verified exactly (segment-segment and arc-segment distances
to the boundary segments) before it is returned; a failing channel is rejected and the search
goes on.  The mesh does not depend on the radius.

Modules: ``navmesh`` (CDT + LCT refinement), ``cdt`` (free-space CDT, cavity insertion of the
split points), ``clearance`` (corner widths, disturbances),
``grid`` (numpy spatial index), ``search`` (A* / branch and bound over channels), ``funnel``
(funnel with circles), ``path`` (result types), ``verify`` (exact clearance), ``seed``
(``plan_seed``), ``reference`` (tangent visibility graph).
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
from gcs_planner.planning.seed import check_endpoint, plan_seed

__all__ = [
    "ArcElement",
    "CorridorTriangle",
    "ExactReference",
    "LineElement",
    "NavMesh",
    "PathSamples",
    "SearchMode",
    "SeedPath",
    "check_endpoint",
    "exact_shortest_length_m",
    "plan_seed",
]
