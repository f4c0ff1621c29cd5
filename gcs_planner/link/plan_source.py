"""What ``upload`` / ``fly`` send: a plan directory, a ``.plan`` or a ``.waypoints`` file, with
the rule that an unverified trajectory is never uploaded.

A plan directory (``plan --out DIR``) is read with :func:`gcs_planner.plan.read_bundle`; a
mission file inside one is checked against that directory's bundle too.  A bundle that is not
:meth:`~gcs_planner.plan.PlanBundle.uploadable` is refused with :class:`VerificationFailed`
(exit 5) before any link is opened.  A ``.plan`` / ``.waypoints`` file outside a plan directory
carries no verification record and is sent as it is.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs_planner.errors import PlanFileError
from gcs_planner.frames import GeoPoint
from gcs_planner.mission.items import Firmware, MissionPlan, MissionType, VehicleKind

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoadedPlan:
    """A mission (and fence, possibly empty) ready to upload, with where it came from.

    ``bundle`` is the plan directory's :class:`~gcs_planner.plan.PlanBundle` (None for a bare
    mission file)."""

    mission: MissionPlan
    fence: MissionPlan | None
    source: Path
    plan_dir: Path | None = None
    bundle: Any = None

    @property
    def has_fence(self) -> bool:
        return self.fence is not None and len(self.fence.items) > 0


def resolve_plan(path: str | Path) -> tuple[Path, Path | None, Any]:
    """``(mission file, plan_dir, bundle)`` for a plan path, after the never-upload-unverified
    check (the bundle is read without its mission: cheap enough before connecting)."""
    from gcs_planner.plan import mission_file_of, read_bundle

    source, plan_dir = mission_file_of(path)
    bundle = None
    if plan_dir is not None:
        bundle = read_bundle(plan_dir, summary_only=True)
        bundle.require_uploadable(plan_dir)
    return source, plan_dir, bundle


def load_plan(path: str | Path, *, firmware: Firmware | None = None,
              vehicle: VehicleKind | None = None) -> LoadedPlan:
    """Read a plan directory / ``.plan`` / ``.waypoints`` for ``firmware`` (default: the file's;
    ``.waypoints`` default ArduPilot).

    Raises
    ------
    VerificationFailed
        The plan directory's bundle is not uploadable.
    PlanFileError
        Missing or unreadable files.
    """
    from gcs_planner.mission.qgc_plan import read_qgc_plan
    from gcs_planner.mission.waypoints_file import read_waypoints
    from gcs_planner.plan import read_bundle

    source, plan_dir, bundle = resolve_plan(path)
    if plan_dir is not None and Path(path).is_dir():
        bundle = read_bundle(plan_dir, firmware=firmware, vehicle=vehicle)
        mission, fence = bundle.mission, bundle.fence
    elif source.suffix.lower() == ".plan":
        mission, fence = read_qgc_plan(source, firmware=firmware, vehicle=vehicle)
    else:
        kw: dict[str, Any] = {}
        fw = firmware or (bundle.query.firmware if bundle is not None else None)
        kind = vehicle or (bundle.query.vehicle if bundle is not None else None)
        if fw is not None:
            kw["firmware"] = fw
        if kind is not None:
            kw["vehicle"] = kind
        mission, fence = read_waypoints(source, **kw), None
    if mission is None:
        raise PlanFileError("the plan directory holds no mission", path=str(source))
    if fence is not None and fence.mission_type != MissionType.FENCE:
        raise PlanFileError("the fence read from the plan is not a FENCE list", path=str(source))
    return LoadedPlan(mission, fence, source, plan_dir, bundle)


def offboard_schedule(plan: LoadedPlan, home: GeoPoint, *, rate_hz: float = 10.0,
                      alt_rel_home_m: float | None = None):
    """The plan directory's trajectory as a setpoint schedule relative to the vehicle ``home``.

    Raises
    ------
    PlanFileError
        Not a plan directory, or one without a frame, cruise altitude or trajectory (offboard
        needs all three).
    """
    from gcs_planner.mission.setpoints import setpoints_from_arrays

    b = plan.bundle
    where = str(plan.plan_dir or plan.source)
    if plan.plan_dir is None or b is None:
        raise PlanFileError("offboard mode needs a plan directory (a bundle with its "
                            "trajectory)", path=str(plan.source))
    if b.frame is None:
        raise PlanFileError("the plan has no origin (plan.json origin.lat_deg/lon_deg)",
                            path=where)
    alt = alt_rel_home_m if alt_rel_home_m is not None else b.query.cruise_alt_rel_home_m
    if alt is None:
        raise PlanFileError("the plan has no cruise altitude (plan.json "
                            "cruise_alt_rel_home_m)", path=where)
    traj = b.trajectory
    if traj is None:
        from gcs_planner.plan import read_bundle

        traj = read_bundle(plan.plan_dir, mission=False).trajectory
    if traj is None:
        raise PlanFileError("the plan has no trajectory samples", path=where)
    hx, hy, _ = b.frame.point_to_enu(GeoPoint(home.lat_deg, home.lon_deg, 0.0))
    import numpy as np

    keep = np.concatenate([[True], np.diff(traj.t_s) > 0])  # one sample per time
    return setpoints_from_arrays(traj.t_s[keep], traj.x_m[keep], traj.y_m[keep],
                                 traj.heading_rad[keep], traj.speed_m_s[keep],
                                 alt_rel_home_m=float(alt), rate_hz=rate_hz,
                                 home_xy_m=(hx, hy), origin=home)
