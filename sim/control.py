"""The fixture's control channel: JSON datagrams on 127.0.0.1 (``--control-port``).

Each request is one JSON object; the reply (to the sender) is one JSON object with ``ok``:

- ``{"op": "ping"}`` → ``{"ok": true, "sim_time_s": ...}``
- ``{"op": "state"}`` → vehicle snapshot (mode, armed, x_m/y_m/alt_rel_m, lat/lon, mission and
  fence counts, mission_current/status, fence_breaches, offboard_failsafes, reboots, ...)
- ``{"op": "fault", "kind": "reboot", "duration_s": 2.0, "keep_mission": null|true|false}``
- ``{"op": "fault", "kind": "link", "direction": "in"|"out"|"both", "loss": p, "dup": p,
  "reorder": p, "latency_ms": n}`` (fields optional; they replace the current settings)
- ``{"op": "fault", "kind": "gps", "fix_type": 0..6, "satellites": n}`` (GPS_FIX_TYPE; below 3
  the GPS and AHRS health bits of SYS_STATUS clear and the EKF reports no absolute position)
- ``{"op": "fault", "kind": "wind", "east_m_s": u, "north_m_s": v}``: a steady drift of the
  airborne vehicle's position (guidance does not know it: an offset pushing the vehicle off its
  path); ``0, 0`` ends it
- ``{"op": "stop"}`` → the process exits cleanly.

A request may carry an ``"id"``; the reply echoes it, and a repeated id is answered from a small
cache without running the request again (the fixture resends unanswered requests).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

from sim.mission_server import FENCE, MISSION

if TYPE_CHECKING:
    from sim.autopilot import Autopilot


def control_request(self: Autopilot, req: dict) -> dict:
    """The fixture's control channel (JSON over UDP; see ``sim/__init__``)."""
    op = req.get("op")
    if op == "ping":
        return {"ok": True, "sim_time_s": self.t_s}
    if op == "state":
        return {"ok": True, **snapshot(self)}
    if op == "stop":
        self.stopping = True
        return {"ok": True}
    if op == "fault":
        kind = req.get("kind")
        if kind == "reboot":
            self.schedule_reboot(float(req.get("duration_s", self.cfg.reboot_duration_s)),
                                 req.get("keep_mission"))
            return {"ok": True}
        if kind == "link":
            changes = {k: float(req[k]) for k in ("loss", "dup", "reorder", "latency_ms")
                       if k in req}
            self.link.set_faults(req.get("direction", "both"), **changes)
            return {"ok": True}
        if kind == "gps":
            self.fc.gps_fix_type = int(req.get("fix_type", 0))
            self.fc.gps_satellites = int(req.get("satellites", 0 if self.fc.gps_fix_type < 3
                                                 else 14))
            return {"ok": True}
        if kind == "wind":
            self.fc.wind_m_s = (float(req.get("east_m_s", 0.0)), float(req.get("north_m_s", 0.0)))
            return {"ok": True}
        return {"ok": False, "error": f"unknown fault kind {kind!r} (reboot, link, gps, wind)"}
    return {"ok": False, "error": f"unknown op {op!r} (ping, state, fault, stop)"}

def snapshot(self: Autopilot) -> dict:
    fc, s = self.fc, self.fc.state
    lat, lon, alt = self.telemetry.geodetic()
    return {
        "sim_time_s": self.t_s, "mode": fc.mode.value, "mode_name": fc.codec.name(fc.mode),
        "armed": fc.armed, "x_m": s.x_m, "y_m": s.y_m, "alt_rel_m": s.alt_rel_m,
        "lat_deg": lat, "lon_deg": lon, "alt_amsl_m": alt, "speed_m_s": s.speed_m_s,
        "heading_rad": s.heading_rad, "heading_rate_rad_s": s.heading_rate_rad_s,
        "on_ground": s.on_ground, "mission_current": fc.mission.current,
        "mission_status": fc.mission.status,
        "mission_count": len(self.mission_server.lists[MISSION]),
        "fence_count": len(self.mission_server.lists[FENCE]),
        "rally_count": len(self.mission_server.lists[2]),
        "fence_breached": bool(fc.fence_breached), "fence_breaches": fc.fence_breach_count,
        "offboard_failsafes": fc.offboard_failsafes, "reboots": self.reboots,
        "offboard_failsafe_t_s": fc.offboard_failsafe_t_s,
        "last_setpoint_t_s": fc.setpoint["t"] if fc.setpoint else None,
        "rebooting": self.rebooting_until is not None,
        "uploads_completed": self.mission_server.uploads_completed,
        "nacks_sent": self.mission_server.nacks_sent, "packets_in": self.packets_in,
        "dropped_in": self.link.inbound.dropped, "dropped_out": self.link.outbound.dropped,
        "gcs_connection": self.link.gcs_connection, "cruise_m_s": fc.cruise_m_s,
        "signing_rejected": self.parser.signing.reject_count,
        "gps_fix_type": fc.gps_fix_type, "wind_m_s": list(fc.wind_m_s),
        "lockstep_lead_s": self.cfg.lockstep_lead_s, "lockstep_holds": self.lockstep_holds,
        "lockstep_held_wall_s": self.lockstep_held_wall_s,
    }


_ANSWERED: dict[str, bytes] = {}   # request id -> reply, so a resent request runs once
_ANSWERED_MAX = 64


def serve_control(self: Autopilot) -> None:
    assert self.control is not None
    while True:
        try:
            data, addr = self.control.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return
        rid = None
        try:
            req = json.loads(data.decode())
            rid = req.pop("id", None) if isinstance(req, dict) else None
            if rid is not None and str(rid) in _ANSWERED:
                self.control.sendto(_ANSWERED[str(rid)], addr)
                continue
            reply = control_request(self, req)
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            reply = {"ok": False, "error": str(exc)}
        if rid is not None:
            reply["id"] = rid
        out = json.dumps(reply).encode()
        if rid is not None:
            _ANSWERED[str(rid)] = out
            while len(_ANSWERED) > _ANSWERED_MAX:
                _ANSWERED.pop(next(iter(_ANSWERED)))
        self.control.sendto(out, addr)
