"""The checks the operator page shows before an upload or a flight (and asks to confirm).

Each check is ``{"name", "ok", "detail"}``; ``ok`` of the whole is true only when every check
passed.  The checks use what the daemon knows without talking to the vehicle: the plan's state
and verification, the vehicle's link, position fix and mode, the mission size, and how far the
vehicle is from the plan's start.
"""

from __future__ import annotations

import math
from typing import Any

from gcs_planner.service.daemon.store import PlanRecord, PlanState

#: the vehicle should be this close to the plan's start (m) to fly it from where it is
START_DISTANCE_LIMIT_M = 150.0


def _distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    r = 6371008.8
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(min(1.0, math.sqrt(a)))


def preflight_checks(daemon: Any, rec: PlanRecord, system_id: int) -> dict[str, Any]:
    checks: list[dict[str, Any]] = []

    def check(name: str, ok: bool, detail: str) -> None:
        checks.append({"name": name, "ok": bool(ok), "detail": detail})

    from gcs_planner.errors import PlanFileError
    from gcs_planner.plan import read_bundle

    try:
        bundle = read_bundle(daemon.plan_dir(rec.id), summary_only=True)
    except PlanFileError:
        bundle = None
    check("plan finished", rec.state is PlanState.DONE, f"state {rec.state.value}")
    check("trajectory verified", bool(rec.verified),
          f"status {rec.status}" + ("" if rec.verified else ": unverified plans are never uploaded"))
    vehicle = next((v for v in daemon.vehicles.vehicles() if v["system_id"] == system_id), None)
    if vehicle is None:
        check("vehicle heard", False, f"no heartbeat from system {system_id} on any link")
    else:
        check("vehicle heard", bool(vehicle["connected"]),
              f"link {vehicle['link']}, last heartbeat {vehicle['last_heartbeat_age_s']} s ago")
        pos = vehicle.get("position")
        has_fix = bool(pos) and pos.get("lat_deg") not in (None, 0.0)
        check("position fix", has_fix, "GLOBAL_POSITION_INT received" if has_fix
              else "no position from the vehicle (GPS?)")
        start = bundle.query.start if bundle is not None else None
        if has_fix and start is not None:
            d = _distance_m(pos["lat_deg"], pos["lon_deg"], start.lat_deg, start.lon_deg)
            check("near the start", d <= START_DISTANCE_LIMIT_M,
                  f"{d:.0f} m from the plan's start (limit {START_DISTANCE_LIMIT_M:.0f} m)")
        check("firmware known", bool(vehicle.get("autopilot")),
              f"{vehicle.get('autopilot') or 'unknown'} {vehicle.get('vehicle_type') or ''}".strip())
        mode = vehicle.get("mode") or "unknown"
        check("mode", True, f"{mode}, {'armed' if vehicle.get('armed') else 'disarmed'}")
    items = bundle.summary.mission_items if bundle is not None else 0
    check("mission items", bool(items), f"{items or 0} items")
    ok = all(c["ok"] for c in checks)
    return {"plan_id": rec.id, "system_id": system_id, "ok": ok, "checks": checks}
