"""Fault injection: lossy/duplicating/reordering links, offboard loss failsafe, fence breach,
and the reboot fault (fixture control channel, CLI flag and MAVLink command)."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.frames import LocalFrame
from sim.gcs import MiniGcs

pytestmark = [pytest.mark.sim]

HOME = (41.8781, -87.6298, 180.0)
FRAME = LocalFrame(HOME[0], HOME[1])


def _wp(x: float, y: float, alt: float, cmd: int = 16) -> tuple:
    lat, lon, _ = FRAME.enu_to_geodetic(x, y, 0.0)
    return (3, cmd, 0.0, 0.0, 0.0, 0.0, round(float(lat) * 1e7), round(float(lon) * 1e7), alt)


def _square_items(n: int) -> list[tuple]:
    return [_wp(0, 0, 20, 22)] + [_wp(50.0 * (i % 4), 40.0 * (i // 4), 30) for i in range(n - 1)]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_completes_at_20_percent_loss_both_ways(sim_factory, autopilot):
    sim = sim_factory(autopilot, "plane", speedup=5.0, loss=0.2, seed=7)
    items = _square_items(12)
    if autopilot == "ardupilot":
        items = [(0, 16, 0, 0, 0, 0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), HOME[2])] + items
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect(timeout_s=20)
        out = gcs.upload(items, timeout_s=0.4, retries=10)
        assert out.result == mav.MAV_MISSION_ACCEPTED
        back = gcs.download(timeout_s=0.4, retries=10)
    got = [(m.command, m.x, m.y) for m in back]
    want = [(it[1], it[6], it[7]) for it in items]
    assert got[1:] == want[1:]                           # (ArduPilot seq 0 = home: same here)
    st = sim.state()
    assert st["dropped_in"] > 0 and st["dropped_out"] > 0  # the link really was lossy
    assert st["uploads_completed"] == 1


def test_upload_survives_duplication_and_reordering(sim_factory):
    sim = sim_factory("px4", "copter", speedup=5.0, dup=0.3, reorder=0.3, seed=3)
    items = _square_items(10)
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()
        assert gcs.upload(items, timeout_s=0.5, retries=10).result == 0
        back = gcs.download(timeout_s=0.5, retries=10)
    assert [(m.command, m.x, m.y, m.z) for m in back] == [(i[1], i[6], i[7], i[8]) for i in items]


def test_offboard_stream_stopped_fails_safe_within_1s_sim(sim_factory):
    sim = sim_factory("px4", "copter", speedup=1.0)   # real time: a loaded CI box can't starve it
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()

        def stream(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:      # ~20 Hz
                gcs.m.mav.set_position_target_local_ned_send(
                    0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, 5.0, 3.0, -10.0,
                    0, 0, 0, 0, 0, 0, 0, 0)
                gcs.poll(0.05)

        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        stream(0.6)
        ack = gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        stream(4.0)
        st = sim.state()
        assert st["mode"] == "offboard" and st["alt_rel_m"] > 3.0   # it follows the setpoint
        # stop streaming; PX4's rule: the vehicle must fail safe
        st = sim.wait_for(lambda s: s["offboard_failsafes"] >= 1, 10.0)
        assert st["offboard_failsafe_t_s"] - st["last_setpoint_t_s"] <= 1.0
        assert st["mode"] == "hold"
        text = gcs.wait("STATUSTEXT", 5.0, lambda m: "offboard" in m.text.lower())
        if text is None:
            text = next(m for m in gcs.seen["STATUSTEXT"] if "offboard" in m.text.lower())
        assert text.severity == mav.MAV_SEVERITY_WARNING
        hb = gcs.wait("HEARTBEAT", 3.0, lambda m: m.custom_mode == (4 << 16) | (3 << 24))
        assert hb is not None                                        # AUTO.LOITER


def test_fence_breach_reported_and_action_taken(sim_factory):
    sim = sim_factory("ardupilot", "copter", speedup=20.0)
    fence = [(0, 5002, 4.0, 0.0, 0.0, 0.0, *_wp(x, y, 0)[6:8], 0.0)      # exclusion square
             for x, y in ((-15, 30), (15, 30), (15, 50), (-15, 50))]
    mission = [(0, 16, 0, 0, 0, 0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), HOME[2]),
               _wp(0, 0, 15, 22), _wp(0, 80, 15)]
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()
        assert gcs.upload(fence, mission_type=1).result == 0
        assert gcs.upload(mission).result == 0
        gcs.m.mav.param_set_send(1, 1, b"FENCE_ACTION", 1.0, mav.MAV_PARAM_TYPE_INT32)  # RTL
        assert gcs.wait("PARAM_VALUE", 3.0, lambda m: m.param_id == "FENCE_ACTION") is not None
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 3).result == 0          # AUTO
        text = gcs.wait("STATUSTEXT", 40.0, lambda m: m.text.startswith("Fence breach"))
        assert text is not None and text.severity == mav.MAV_SEVERITY_CRITICAL
        assert "exclusion" in text.text
        status = gcs.wait("FENCE_STATUS", 5.0, lambda m: m.breach_status == 1)
        assert status is not None and status.breach_count == 1
        hb = gcs.wait("HEARTBEAT", 5.0, lambda m: m.custom_mode == 6)          # RTL
        assert hb is not None
        sys_status = gcs.wait("SYS_STATUS", 5.0)
        assert sys_status.onboard_control_sensors_present & mav.MAV_SYS_STATUS_GEOFENCE


@pytest.mark.parametrize("autopilot, kept", [("ardupilot", True), ("px4", False)])
def test_reboot_fault_goes_silent_and_returns_per_flavour(sim_factory, autopilot, kept):
    sim = sim_factory(autopilot, "copter", speedup=5.0)
    items = _square_items(4)
    if autopilot == "ardupilot":
        items = [(0, 16, 0, 0, 0, 0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), HOME[2])] + items
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()
        assert gcs.upload(items).result == 0
        sim.fault("reboot", duration_s=1.5)
        time.sleep(0.3)
        while gcs.m.recv_match(blocking=False) is not None:   # what was sent before the reboot
            pass
        gcs.seen.clear()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.8:
            gcs.poll(0.05)
        assert not gcs.seen.get("HEARTBEAT"), "a rebooting autopilot should be silent"
        text = gcs.wait("STATUSTEXT", 5.0, lambda m: m.text.startswith("Rebooted"))
        assert text is not None and ("kept" in text.text) == kept
        back = gcs.download()
    expected = len(items) if kept else 0
    assert len(back) == (expected if autopilot == "px4" or kept else 1)
    assert sim.state()["reboots"] == 1


def test_reboot_from_cli_flag_and_mavlink_command(sim_factory):
    sim = sim_factory("px4", "plane", speedup=10.0,
                      extra_args=["--reboot-at", "1.0", "--reboot-duration", "0.5"])
    st = sim.wait_for(lambda s: s["reboots"] == 1 and not s["rebooting"], 10.0)
    assert not st["armed"]
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()
        ack = gcs.command(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert sim.wait_for(lambda s: s["reboots"] == 2, 5.0)["reboots"] == 2
