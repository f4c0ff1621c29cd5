"""The flight watch against the SITL over real UDP, both firmware flavours: a wind (offset) fault
pushing the vehicle toward a building mid-flight makes ``fly`` command hold and exit 8, and the
vehicle stops short of the building (clearance >= margin - 1 m); a lost link mid-flight is
reported and the configured action requested (exit 8)."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import pytest
import shapely
from fixtures_sim import track_min_clearance_m
from shapely.ops import nearest_points

from gcs_planner.errors import FlightAborted
from gcs_planner.service.cli import main

pytestmark = [pytest.mark.sim, pytest.mark.slow]

SPEEDUP = 20.0
MARGIN_M = 5.0


@pytest.fixture(scope="module")
def copter_plan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("watch") / "plan"
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--vehicle", "copter",
                 "--safety-margin", f"{MARGIN_M:g}m", "--quiet", "--out", str(out)]) == 0
    return out


def _obstacles():
    from gcs_planner.maps import chicago_paper_obstacles

    om = chicago_paper_obstacles()
    return om, shapely.union_all(list(om.obstacles))


def _fly_in_thread(argv):
    result = {}

    def run():
        result["code"] = main(argv)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, result


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_wind_toward_a_building_is_stopped_short_with_hold(sim_factory, copter_plan, tmp_path,
                                                          capsys, autopilot):
    from gcs_planner.plan import read_bundle

    b = read_bundle(copter_plan, summary_only=True)
    start = b.query.start
    tlog = tmp_path / "sim.tlog"
    sim = sim_factory(autopilot, "copter", home=(start.lat_deg, start.lon_deg, 180.0),
                      speedup=SPEEDUP, tlog=tlog)
    om, union = _obstacles()
    t, result = _fly_in_thread(["fly", "--connect", sim.gcs_connection, "--yes", "--fence",
                                str(copter_plan)])
    # mid-route, at cruise altitude: push toward the nearest building at 3 m/s
    st = sim.wait_for(lambda s: s["mission_current"] >= 5 and s["alt_rel_m"] > 100,
                      timeout_s=300.0)
    here = shapely.Point(st["x_m"] + start.x_m, st["y_m"] + start.y_m)
    q = nearest_points(union, here)[0]
    d = math.hypot(q.x - here.x, q.y - here.y)
    sim.fault("wind", east_m_s=3.0 * (q.x - here.x) / d, north_m_s=3.0 * (q.y - here.y) / d)
    t.join(timeout=300.0)
    assert not t.is_alive(), "fly did not return within 300 s of wall time after the fault"
    out = capsys.readouterr()
    assert result["code"] == FlightAborted.exit_code == 8, out.err
    assert "from an obstacle, below the limit" in out.err and "hold commanded" in out.err
    sim.fault("wind", east_m_s=0.0, north_m_s=0.0)
    st = sim.state()
    assert st["mode"] in ("hold", "offboard"), st["mode"]  # PX4 LOITER / ArduPilot GUIDED hold
    sim.stop()
    d_min = track_min_clearance_m(tlog, after_alt_m=5.0)
    print(f"{autopilot} copter wind fault: started {d:.1f} m from the building, min clearance "
          f"{d_min:.2f} m")
    assert d_min >= MARGIN_M - 1.0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_link_loss_mid_flight_is_reported_and_acted_on(sim_factory, copter_plan, capsys,
                                                       tmp_path, autopilot):
    from gcs_planner.plan import read_bundle

    b = read_bundle(copter_plan, summary_only=True)
    start = b.query.start
    tlog = tmp_path / "sim.tlog"
    sim = sim_factory(autopilot, "copter", home=(start.lat_deg, start.lon_deg, 180.0),
                      speedup=SPEEDUP, tlog=tlog)
    t, result = _fly_in_thread(["fly", "--connect", sim.gcs_connection, "--yes",
                                "--link-timeout-s", "3", "--on-breach", "rtl",
                                str(copter_plan)])
    sim.wait_for(lambda s: s["mission_current"] >= 4, timeout_s=300.0)
    sim.fault("link", direction="both", loss=1.0)
    t.join(timeout=120.0)
    assert not t.is_alive(), "fly did not notice the lost link within 120 s of wall time"
    out = capsys.readouterr()
    assert result["code"] == 8, out.err
    assert "link lost" in out.err and "rtl commanded" in out.err.lower()
    # the command cannot cross a dead link: the vehicle's own failsafe, set by fly before the
    # flight, takes the configured action (RTL) once the ground station has been silent
    assert "link-loss failsafe: the vehicle itself takes rtl" in out.out
    st = sim.wait_for(lambda s: s["mode"] == "rtl", timeout_s=120.0)
    assert st["mode"] == "rtl"
    sim.stop()
    d_min = track_min_clearance_m(tlog, after_alt_m=5.0)
    print(f"{autopilot} copter link loss: RTL taken by the vehicle, min clearance {d_min:.2f} m")
    assert d_min >= MARGIN_M - 1.0


@pytest.fixture
def busy_processes():
    """Four CPU-bound processes, each ending by itself after 240 s (and killed at teardown)."""
    import subprocess
    import sys

    code = "import time\nend = time.monotonic() + 240\nwhile time.monotonic() < end: pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(4)]
    yield procs
    for p in procs:
        p.kill()
        p.wait(timeout=10)


@pytest.fixture(scope="module")
def plane_plan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("watch-plane") / "plan"
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed",
                 "--safety-margin", f"{MARGIN_M:g}m", "--quiet", "--out", str(out)]) == 0
    return out


# PX4 runs in lockstep (the vehicle never gets more than 0.3 s of sim time ahead of the last
# packet from fly): without it, four busy processes starve the sim's 0.5-1 s setpoint-loss rule
# (50-100 ms of wall time at 10x) before the climb.  The stall then pauses the vehicle instead
# of tripping the lag bound, so the PX4 flight may complete: clearance is held either way.
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_offboard_under_load_with_a_slowed_streamer_holds_and_keeps_clearance(
        sim_factory, plane_plan, tmp_path, capsys, monkeypatch, busy_processes, autopilot):
    """Machine loaded (4 busy processes), every send slowed by 2 ms, and one 0.6 s stall of the
    streaming thread 40 s into the trajectory (6 s of vehicle time at 10x): the vehicle is
    told to hold instead of chasing the jumped setpoint (or PX4's own setpoint-loss failsafe
    holds first; PX4 in lockstep may instead pause with the stream and complete); the flown
    track keeps margin - 1 m."""
    import time

    from gcs_planner.link import offboard
    from gcs_planner.plan import read_bundle

    real_send = offboard.OffboardStreamer.send_now

    def slow_send(self):
        time.sleep(0.002)
        if self.started and not getattr(self, "_stalled", False) and self.elapsed_s() > 40.0:
            self._stalled = True
            time.sleep(0.6)
        return real_send(self)

    monkeypatch.setattr(offboard.OffboardStreamer, "send_now", slow_send)
    b = read_bundle(plane_plan, summary_only=True)
    start = b.query.start
    tlog = tmp_path / "sim.tlog"
    sim = sim_factory(autopilot, "plane", home=(start.lat_deg, start.lon_deg, 180.0),
                      speedup=10.0, tlog=tlog,
                      lockstep_lead_s=0.3 if autopilot == "px4" else None)
    argv = ["fly", "--connect", sim.gcs_connection, "--yes", "--mode", "offboard", "--fence",
            "--time-scale", "10", str(plane_plan)]
    if autopilot == "px4":
        # PX4's stock setpoint-loss timeout (the sim's default is a stricter 0.5 s): 100 ms of
        # wall time at 10x, which four busy processes on two cores must not eat up at arming
        argv += ["--param", "COM_OF_LOSS_T=1.0"]
    code = main(argv)
    out = capsys.readouterr()
    if autopilot == "px4" and code == 0:
        assert "offboard trajectory complete" in out.out  # lockstep paused with the stream
    else:
        assert code == 8, out.err
        # the streamer's own lag bound, PX4's stricter setpoint-loss failsafe (0.5 s) first
        # (the watch sees it as leaving offboard), or the watch's clearance limit when the
        # stall lets the vehicle drift toward a building before the lag bound trips: hold
        assert ("offboard stream fell behind" in out.err or "left offboard mode" in out.err
                or "from an obstacle, below the limit" in out.err), out.err
        assert "hold commanded" in out.err
    sim.stop()
    d_min = track_min_clearance_m(tlog, after_alt_m=0.95 * 182.88)
    print(f"{autopilot} plane offboard under load (exit {code}): min clearance {d_min:.2f} m")
    assert d_min >= MARGIN_M - 1.0
