"""Issue 18 acceptance: a 2 s reboot of the SITL in the middle of an upload, over real UDP; the
client restarts the transfer with MISSION_COUNT and the upload completes, verified."""

from __future__ import annotations

import pytest

from gcs_planner.frames import LocalFrame
from gcs_planner.mission.items import MavCmd, MavFrame, MissionItem

pytestmark = [pytest.mark.sim]

HOME = (41.8781, -87.6298, 180.0)


def _items(n: int, ardupilot: bool) -> tuple[MissionItem, ...]:
    frame = LocalFrame(HOME[0], HOME[1])
    out = []
    if ardupilot:
        out.append(MissionItem(0, MavFrame.GLOBAL, MavCmd.NAV_WAYPOINT, current=1,
                               x=round(HOME[0] * 1e7), y=round(HOME[1] * 1e7), z=HOME[2]))
    while len(out) < n:
        k = len(out)
        lat, lon, _ = frame.enu_to_geodetic(40.0 * k, 25.0 * (k % 3), 0.0)
        out.append(MissionItem(k, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_WAYPOINT,
                               current=1 if k == 0 else 0, x=round(float(lat) * 1e7),
                               y=round(float(lon) * 1e7), z=60.0 + k))
    return tuple(out)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_completes_after_a_2s_reboot_mid_upload(sim_factory, autopilot):
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport
    from gcs_planner.link.vehicle import wait_vehicle

    # 40 ms each way makes the 20-item transfer last ~1.6 s, so the reboot lands inside it
    sim = sim_factory(autopilot, "plane", speedup=5.0, latency_ms=40.0, seed=18)
    items = _items(20, autopilot == "ardupilot")
    rebooted = []

    def on_progress(k: int, n: int) -> None:
        if k == 5 and not rebooted:
            rebooted.append(sim.fault("reboot", duration_s=2.0))

    with open_transport(sim.gcs_connection) as transport, HeartbeatSender(transport):
        info = wait_vehicle(transport, timeout_s=30.0)
        client = MissionClient(transport, info.system_id, info.component_id)
        result = client.upload_verified(items, progress=on_progress)
    assert rebooted and sim.state()["reboots"] == 1
    assert result.verified and result.count == 20
    assert any("restarted with MISSION_COUNT" in n for n in result.notes), result.notes
    assert [(i.x, i.y, i.z) for i in result.readback[1:]] == [(i.x, i.y, i.z) for i in items[1:]]
