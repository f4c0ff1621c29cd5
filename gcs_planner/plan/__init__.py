"""gcs_planner.plan — the plan artifact, above ``trajectory`` and ``mission``.

:class:`PlanBundle` is one frozen record of a plan (status, query, vehicle profile, frame, seed,
optimum, verification, bounds, trajectory samples, mission, fence, geometry, summary).
:func:`write_bundle` / :func:`read_bundle` are the only code that knows a plan directory's
layout (:mod:`~gcs_planner.plan.layout`) and ``plan.json``'s schema
(:mod:`~gcs_planner.plan.schema`, with its ``schema_version``).  :meth:`PlanBundle.uploadable`
is the one rule that a trajectory which failed verification is never uploaded.
"""

from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "gcs_planner.plan.bundle": (
        "SCHEMA_VERSION", "BlendCandidate", "DynamicViolation", "MissionSource", "OptimalSummary",
        "PlanBounds", "PlanBundle", "PlanGeometry", "PlanPoint", "PlanQuery", "PlanRun",
        "PlanSummary", "PlanVerification", "SeedSummary", "TrajectorySamples"),
    "gcs_planner.plan.status": ("Method", "PlanStatus"),
    "gcs_planner.plan.files": (
        "TRAJECTORY_COLUMNS", "is_plan_dir", "mission_file_of", "plan_document", "read_bundle",
        "read_path_geojson", "read_plan_document", "read_trajectory_csv", "write_bundle"),
    "gcs_planner.plan.layout": ("PlanLayout",),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

if TYPE_CHECKING:  # pragma: no cover
    from gcs_planner.plan.bundle import *  # noqa: F403
    from gcs_planner.plan.files import *  # noqa: F403
    from gcs_planner.plan.layout import PlanLayout  # noqa: F401
    from gcs_planner.plan.status import Method, PlanStatus  # noqa: F401


def __getattr__(name: str) -> Any:
    """Exports load their module on first use (``import gcs_planner.plan`` stays light)."""
    import importlib

    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'gcs_planner.plan' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = sorted(_WHERE)
