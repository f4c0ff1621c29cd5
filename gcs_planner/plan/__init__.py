"""gcs_planner.plan — the plan artifact, above ``trajectory`` and ``mission``.

:class:`PlanBundle` is one frozen record of a plan (status, query, vehicle profile, frame, seed,
optimum, verification, bounds, trajectory samples, mission, fence, geometry, summary).
:func:`write_bundle` / :func:`read_bundle` are the only code that knows a plan directory's
layout (:mod:`~gcs_planner.plan.layout`) and ``plan.json``'s schema
(:mod:`~gcs_planner.plan.schema`, with its ``schema_version``).  :meth:`PlanBundle.uploadable`
is the one rule that a trajectory which failed verification is never uploaded.
"""

from gcs_planner.plan.bundle import (
    SCHEMA_VERSION,
    BlendCandidate,
    DynamicViolation,
    Method,
    MissionSource,
    OptimalSummary,
    PlanBounds,
    PlanBundle,
    PlanGeometry,
    PlanPoint,
    PlanQuery,
    PlanRun,
    PlanStatus,
    PlanSummary,
    PlanVerification,
    SeedSummary,
    TrajectorySamples,
)
from gcs_planner.plan.files import (
    TRAJECTORY_COLUMNS,
    is_plan_dir,
    mission_file_of,
    plan_document,
    read_bundle,
    read_plan_document,
    read_trajectory_csv,
    write_bundle,
)
from gcs_planner.plan.layout import PlanLayout

__all__ = [
    "SCHEMA_VERSION", "TRAJECTORY_COLUMNS", "BlendCandidate", "DynamicViolation", "Method",
    "MissionSource", "OptimalSummary", "PlanBounds", "PlanBundle", "PlanGeometry", "PlanLayout",
    "PlanPoint", "PlanQuery", "PlanRun", "PlanStatus", "PlanSummary", "PlanVerification", "SeedSummary",
    "TrajectorySamples", "is_plan_dir", "mission_file_of", "plan_document", "read_bundle", "read_plan_document",
    "read_trajectory_csv", "write_bundle",
]
