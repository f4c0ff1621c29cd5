"""The sim's clocks for tests: lockstep (``--lockstep-lead``), the sim-time deadlines of
``sim.testing`` and the control channel's resend safety (a resent fault is applied once)."""

from __future__ import annotations

import time

import pytest

from sim.gcs import MiniGcs
from sim.testing import wait_until

pytestmark = [pytest.mark.sim]


def test_lockstep_holds_the_vehicle_until_the_gcs_speaks(sim_factory):
    lead_s = 0.4
    sim = sim_factory("px4", "copter", speedup=20.0, lockstep_lead_s=lead_s)
    # nobody has spoken yet: the vehicle runs lead_s of sim time and holds there
    held = sim.wait_until(lambda s: s["lockstep_holds"] >= 1, sim_s=5.0, what="first hold")
    assert held["sim_time_s"] == pytest.approx(lead_s, abs=0.03)
    with MiniGcs(sim.gcs_connection) as gcs:
        t_before = sim.sim_time_s()
        gcs.heartbeat()
        # the packet buys at most lead_s more (plus the step in flight)
        wait_until(lambda: sim.state()["lockstep_holds"] >= 2, what="second hold")
        t_after = sim.sim_time_s()
        assert t_before < t_after <= t_before + lead_s + 0.05
        # a held vehicle still beats once per wall second, so the GCS does not lose the link
        hb = gcs.wait("HEARTBEAT", timeout_s=5.0)
        assert hb is not None
        assert sim.sim_time_s() == pytest.approx(t_after, abs=1e-9)
        # a GCS that keeps talking keeps the vehicle going: 3 s of sim time
        t0 = sim.sim_time_s()
        deadline = time.monotonic() + 120.0
        while sim.sim_time_s() < t0 + 3.0:
            assert time.monotonic() < deadline, "lockstep vehicle never advanced 3 sim-s"
            gcs.heartbeat()
            time.sleep(0.005)
    # free-running (no lockstep) sim: time passes without a GCS
    free = sim_factory("px4", "copter", speedup=20.0)
    t = free.wait_sim_time(2.0)
    assert t >= 2.0 and free.state()["lockstep_holds"] == 0


def test_sim_time_deadline_names_what_it_waited_for(sim_factory):
    sim = sim_factory("ardupilot", "plane", speedup=20.0)
    with pytest.raises(TimeoutError, match=r"sim never reached armed.*1\.0 s of sim time|"
                                           r"sim never reached armed.*of sim time \(limit 1 s\)"):
        sim.wait_until(lambda s: s["armed"], sim_s=1.0, what="armed")
    with pytest.raises(TimeoutError, match="timed out waiting for the impossible"):
        wait_until(lambda: False, what="the impossible", wall_s=0.3)


def test_resent_control_request_is_applied_once(sim_factory):
    import json
    import socket

    sim = sim_factory("ardupilot", "plane", speedup=5.0)
    ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctl.settimeout(10.0)
    try:
        req = json.dumps({"op": "fault", "kind": "reboot", "duration_s": 0.2,
                          "id": "same"}).encode()
        for _ in range(3):  # the same request three times, as a resend would
            ctl.sendto(req, sim.control_address)
            assert json.loads(ctl.recvfrom(65535)[0])["id"] == "same"
    finally:
        ctl.close()
    st = sim.wait_until(lambda s: s["reboots"] >= 1 and not s["rebooting"], sim_s=50.0,
                        what="back from the reboot")
    sim.wait_sim_time(2.0)
    assert sim.state()["reboots"] == 1 == st["reboots"]
