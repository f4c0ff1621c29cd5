"""Record the golden replay fixtures from the SITL: mission upload + download sessions.

Regenerate every golden file with one command (from the repository root)::

    .venv/bin/python tests/replay_fixtures/record.py

It starts ``python -m sim`` (through ``sim.testing.SimProcess``) once per session below,
connects :class:`~gcs_planner.link.mission_client.MissionClient` over UDP loopback, uploads
:func:`fixture_mission` and downloads it again, and stops the sim. The clean sessions keep the
tlog the sim writes with ``--tlog`` (both directions, as the vehicle saw them); the lossy
session keeps the ground station's tlog (``open_transport(..., tlog_path=...)``), because only
the ground station's side shows what a lossy link delivered to the client. Each tlog is then
cut down to HEARTBEAT and mission-protocol messages so the goldens stay small, and written
here as ``<name>.tlog`` with ``<name>.json`` (what the client reported while recording).

``tests/test_replay_golden.py`` replays the vehicle side of each file to the client and fails
when the client's behaviour drifts from the recording (a different message, field or order).
"""

from __future__ import annotations

import json
import struct
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]

#: name -> (autopilot, vehicle, link loss probability both ways, seed, which tlog to keep)
SESSIONS = {
    "sitl_ardupilot_copter": ("ardupilot", "copter", 0.0, 1, "sim"),
    "sitl_px4_copter": ("px4", "copter", 0.0, 1, "sim"),
    "sitl_ardupilot_lossy": ("ardupilot", "plane", 0.25, 7, "gcs"),
}
HOME = (41.8781, -87.6298, 180.0)
KEEP = {"HEARTBEAT", "MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_REQUEST",
        "MISSION_REQUEST_INT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK",
        "MISSION_CLEAR_ALL"}
#: The client's settings while recording (the replay test must use the same).
CLIENT_TIMEOUT_S = 1.5
CLIENT_RETRIES = 8


def fixture_mission(autopilot: str):
    """The mission every session uploads: takeoff, three waypoints, RTL (ArduPilot: home at
    seq 0 first), near the Chicago Loop."""
    from gcs_planner.mission.items import MissionItem

    lat0, lon0 = 418781000, -876298000
    body = [(22, 3, 0, 0, 30.0), (16, 3, 9000, 0, 60.0), (16, 3, 9000, 12000, 60.0),
            (16, 3, 0, 12000, 60.0), (20, 2, None, None, 0.0)]  # RTL: MAV_FRAME_MISSION (PX4)
    items = []
    if autopilot == "ardupilot":
        items.append(MissionItem(seq=0, frame=0, command=16, x=lat0, y=lon0, z=HOME[2]))
    for cmd, frame, dx, dy, z in body:
        x = 0 if dx is None else lat0 + dx
        y = 0 if dy is None else lon0 + dy
        items.append(MissionItem(seq=len(items), frame=frame, command=cmd, x=x, y=y, z=z,
                                 current=1 if not items else 0))
    return tuple(items)


def _filter_tlog(src: Path, dst: Path) -> int:
    from gcs_planner.replay.logread import iter_tlog_records

    data = src.read_bytes()
    out = bytearray()
    kept = 0
    for r in iter_tlog_records(data):
        if r.name in KEEP:
            raw = bytes(r.message.get_msgbuf())
            out += struct.pack(">Q", r.timestamp_us) + raw
            kept += 1
    dst.write_bytes(bytes(out))
    return kept


def record(name: str, out_dir: Path = HERE) -> dict:
    """Record one session into ``out_dir``; returns its summary."""
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport
    from gcs_planner.link.vehicle import wait_vehicle
    from sim.testing import SimProcess

    autopilot, vehicle, loss, seed, keep = SESSIONS[name]
    items = fixture_mission(autopilot)
    with tempfile.TemporaryDirectory() as tmp:
        sim_tlog, gcs_tlog = Path(tmp) / "sim.tlog", Path(tmp) / "gcs.tlog"
        with SimProcess(autopilot=autopilot, vehicle=vehicle, home=HOME, speedup=5.0,
                        seed=seed, loss=loss, tlog=sim_tlog) as sim:
            transport = open_transport(sim.gcs_connection, tlog_path=gcs_tlog)
            try:
                with HeartbeatSender(transport):
                    info = wait_vehicle(transport, timeout_s=20.0)
                    client = MissionClient(transport, info.system_id, info.component_id,
                                           timeout_s=CLIENT_TIMEOUT_S, retries=CLIENT_RETRIES,
                                           firmware=info.firmware, vehicle=info.vehicle)
                    up = client.upload(items)
                    down = client.download()
            finally:
                transport.close()
        kept = _filter_tlog(sim_tlog if keep == "sim" else gcs_tlog, out_dir / f"{name}.tlog")
    summary = {
        "name": name, "autopilot": autopilot, "vehicle": vehicle, "loss": loss, "seed": seed,
        "tlog_side": keep, "messages_kept": kept, "vehicle_system": info.system_id,
        "vehicle_component": info.component_id, "upload": {
            "count": up.count, "retries": up.retries, "duplicate_requests": up.duplicate_requests,
            "legacy_requests": up.legacy_requests},
        "download": {"count": len(down), "legacy_items": client.last_download_legacy,
                     "commands": [i.command for i in down]},
    }
    (out_dir / f"{name}.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def main(argv: list[str] | None = None) -> int:
    names = (argv or sys.argv[1:]) or list(SESSIONS)
    sys.path.insert(0, str(REPO))
    for name in names:
        print(json.dumps(record(name)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
