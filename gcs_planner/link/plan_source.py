"""What ``upload`` / ``fly`` send: a plan directory, a ``.plan`` or a ``.waypoints`` file, read with
the mission readers, with the rule that an unverified optimal trajectory is never uploaded.

A plan directory (``plan --out DIR``) holds ``plan.json``, ``mission.plan`` (or
``mission.waypoints``) and ``trajectory.csv``.  If its ``plan.json`` says the method was
``optimal`` and the status is not ``ok`` (the optimum failed verification and only the seed is
there), or the status is ``failed``, it is refused with :class:`VerificationFailed` (exit 5).
The same check applies to a ``.plan`` / ``.waypoints`` file that sits in such a directory.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.errors import PlanFileError, VerificationFailed
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission.items import Firmware, MissionPlan, MissionType, VehicleKind

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoadedPlan:
    """A mission (and fence, possibly empty) ready to upload, with where it came from."""

    mission: MissionPlan
    fence: MissionPlan | None
    source: Path
    plan_dir: Path | None = None
    plan_json: dict[str, Any] | None = None

    @property
    def has_fence(self) -> bool:
        return self.fence is not None and len(self.fence.items) > 0


def check_plan_json(plan_json: dict[str, Any], where: Path) -> None:
    """Refuse a plan whose trajectory is not verified (see the module docstring)."""
    status = plan_json.get("status")
    method = plan_json.get("method")
    if status == "failed":
        raise VerificationFailed(f"{where}: plan.json status is 'failed'; nothing to upload")
    if method == "optimal" and status != "ok":
        reason = (plan_json.get("optimal") or {}).get("error") or plan_json.get("error") or ""
        raise VerificationFailed(
            f"{where}: the optimal trajectory is not verified (status {status!r}); refusing to "
            "upload an unverified trajectory" + (f": {reason}" if reason else ""),
            solver_status=(plan_json.get("optimal") or {}).get("solver_status"),
        )


def _read_plan_json(plan_dir: Path) -> dict[str, Any] | None:
    p = plan_dir / "plan.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise PlanFileError(f"cannot read plan.json: {exc}", path=str(p)) from None


def resolve_plan(path: str | Path) -> tuple[Path, Path | None, dict[str, Any] | None]:
    """``(file, plan_dir, plan_json)`` for a plan path, after the verification check."""
    p = Path(path)
    if p.is_dir():
        plan_dir = p
        for name in ("mission.plan", "mission.waypoints"):
            if (p / name).is_file():
                source = p / name
                break
        else:
            raise PlanFileError("no mission.plan or mission.waypoints in the plan directory",
                                path=str(p))
    elif p.is_file():
        source, plan_dir = p, p.parent if (p.parent / "plan.json").is_file() else None
    else:
        raise PlanFileError("no such plan file or directory", path=str(p))
    if source.suffix.lower() not in (".plan", ".waypoints", ".txt"):
        raise PlanFileError("expected a .plan or .waypoints file", path=str(source))
    plan_json = _read_plan_json(plan_dir) if plan_dir is not None else None
    if plan_json is not None:
        check_plan_json(plan_json, plan_dir)
    return source, plan_dir, plan_json


def load_plan(path: str | Path, *, firmware: Firmware | None = None,
              vehicle: VehicleKind | None = None) -> LoadedPlan:
    """Read a plan directory / ``.plan`` / ``.waypoints`` for ``firmware`` (default: the file's;
    ``.waypoints`` default ArduPilot).

    Raises
    ------
    VerificationFailed
        The plan directory says the trajectory is not verified.
    PlanFileError
        Missing or unreadable files.
    """
    from gcs_planner.mission.qgc_plan import read_qgc_plan
    from gcs_planner.mission.waypoints_file import read_waypoints

    source, plan_dir, plan_json = resolve_plan(path)
    if source.suffix.lower() == ".plan":
        mission, fence = read_qgc_plan(source, firmware=firmware, vehicle=vehicle)
    else:
        kw: dict[str, Any] = {}
        if firmware is not None:
            kw["firmware"] = firmware
        elif plan_json and plan_json.get("firmware"):
            kw["firmware"] = Firmware(plan_json["firmware"])
        if vehicle is not None:
            kw["vehicle"] = vehicle
        elif plan_json and plan_json.get("vehicle"):
            kw["vehicle"] = VehicleKind(plan_json["vehicle"])
        mission, fence = read_waypoints(source, **kw), None
    if fence is not None and fence.mission_type != MissionType.FENCE:
        raise PlanFileError("the fence read from the plan is not a FENCE list", path=str(source))
    return LoadedPlan(mission, fence, source, plan_dir, plan_json)


@dataclass(frozen=True)
class TrajectorySamples:
    """ENU samples read from ``trajectory.csv`` (s, m, rad, m/s)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    speed_m_s: np.ndarray


def read_trajectory_csv(path: str | Path) -> TrajectorySamples:
    """The columns ``t_s, x_m, y_m, heading_rad, speed_m_s`` of a ``trajectory.csv``."""
    p = Path(path)
    cols: dict[str, list[float]] = {k: [] for k in ("t_s", "x_m", "y_m", "heading_rad",
                                                     "speed_m_s")}
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            for row_no, row in enumerate(csv.DictReader(fh), start=2):
                for key, values in cols.items():
                    try:
                        values.append(float(row[key]))
                    except (KeyError, TypeError, ValueError):
                        raise PlanFileError(f"line {row_no}: bad or missing {key!r}",
                                            path=str(p)) from None
    except OSError as exc:
        raise PlanFileError(f"cannot read: {exc}", path=str(p)) from None
    if len(cols["t_s"]) < 2:
        raise PlanFileError("needs at least two samples", path=str(p))
    return TrajectorySamples(**{k: np.asarray(v, float) for k, v in cols.items()})


def offboard_schedule(plan: LoadedPlan, home: GeoPoint, *, rate_hz: float = 10.0,
                      alt_rel_home_m: float | None = None):
    """The plan directory's trajectory as a setpoint schedule relative to the vehicle ``home``.

    Raises
    ------
    PlanFileError
        Not a plan directory (offboard needs ``trajectory.csv`` and ``plan.json``).
    """
    from gcs_planner.mission.setpoints import setpoints_from_arrays

    if plan.plan_dir is None or plan.plan_json is None:
        raise PlanFileError("offboard mode needs a plan directory (plan.json + trajectory.csv)",
                            path=str(plan.source))
    pj = plan.plan_json
    try:
        frame = LocalFrame(float(pj["origin"]["lat_deg"]), float(pj["origin"]["lon_deg"]))
    except (KeyError, TypeError, ValueError):
        raise PlanFileError("plan.json: missing origin.lat_deg/lon_deg",
                            path=str(plan.plan_dir / "plan.json")) from None
    alt = alt_rel_home_m if alt_rel_home_m is not None else pj.get("cruise_alt_rel_home_m")
    if alt is None:
        raise PlanFileError("plan.json: missing cruise_alt_rel_home_m",
                            path=str(plan.plan_dir / "plan.json"))
    traj = read_trajectory_csv(plan.plan_dir / "trajectory.csv")
    hx, hy, _ = frame.point_to_enu(GeoPoint(home.lat_deg, home.lon_deg, 0.0))
    return setpoints_from_arrays(traj.t_s, traj.x_m, traj.y_m, traj.heading_rad, traj.speed_m_s,
                                 alt_rel_home_m=float(alt), rate_hz=rate_hz,
                                 home_xy_m=(hx, hy), origin=home)
