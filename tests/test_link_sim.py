"""Integration: ``gcs-planner upload`` and ``fly`` against the SITL (``python -m sim``) over real
UDP loopback: uploads for both firmware flavours and over faulty links, copter flights in both
modes on a short synthetic route, offboard refusal.  The planes fly the Chicago plan in
``test_link_sim_chicago.py``."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.link.plan_source import load_plan
from gcs_planner.mission.convert import build_mission
from gcs_planner.mission.fence import FencePolygon, fence_plan
from gcs_planner.mission.items import Firmware, VehicleKind
from gcs_planner.mission.qgc_plan import write_qgc_plan
from gcs_planner.service.cli import main

pytestmark = pytest.mark.sim

HOME = (41.8781, -87.6298, 180.0)
SPEED_M_S = 9.0
ALT_M = 60.0
SPEEDUP = 20.0
#: Offboard streams in wall time scaled by the speedup; PX4's 0.5 s setpoint-loss timeout is then
#: 0.5 / speedup s of wall time, so offboard runs at a modest speedup to stay far from it.
OFFBOARD_SPEEDUP = 8.0


def _route_xy(leg_m: float = 300.0) -> np.ndarray:
    """An L-shaped route from home: ``leg_m`` north, a 60 m-radius turn, ``leg_m`` east (ENU m)."""
    r = 60.0
    leg1 = np.column_stack([np.zeros(40), np.linspace(0.0, leg_m, 40)])
    a = np.linspace(math.pi, math.pi / 2, 20)[1:]
    arc = np.column_stack([r + r * np.cos(a), leg_m + r * np.sin(a)])
    leg2 = np.column_stack([np.linspace(r, r + leg_m, 40)[1:], np.full(39, leg_m + r)])
    return np.vstack([leg1, arc, leg2])


def _write_plan_dir(d: Path, firmware: Firmware, vehicle: VehicleKind,
                    leg_m: float = 300.0) -> Path:
    """A plan directory like ``plan --out`` writes (plan.json, trajectory.csv, mission.plan)."""
    d.mkdir(parents=True, exist_ok=True)
    frame = LocalFrame(HOME[0], HOME[1])
    home = GeoPoint(*HOME)
    xy = _route_xy(leg_m)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = s / SPEED_M_S
    dxy = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(dxy[:, 1], dxy[:, 0]))
    lat, lon, _ = frame.enu_to_geodetic(xy[:, 0], xy[:, 1], np.zeros(len(xy)))
    with open(d / "trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "x_m", "y_m", "lat_deg", "lon_deg", "heading_rad",
                    "heading_rate_rad_s", "speed_m_s", "u_heading_accel_rad_s2", "u_accel_m_s2",
                    "phase"])
        for k in range(len(t)):
            w.writerow([t[k], xy[k, 0], xy[k, 1], lat[k], lon[k], heading[k], 0.0, SPEED_M_S,
                        0.0, 0.0, 0])
    mission = build_mission(xy, np.full(len(xy), SPEED_M_S), frame=frame, obstacles=[],
                            clearance_m=5.0, turn_radius_m=25.0, cruise_alt_rel_home_m=ALT_M,
                            firmware=firmware, vehicle=vehicle, home=home)
    far = [frame.enu_to_point(x, y) for x, y in ((-900, -900), (-800, -900), (-800, -800))]
    fence = fence_plan([FencePolygon(False, tuple((int(round(p.lat_deg * 1e7)),
                                                   int(round(p.lon_deg * 1e7))) for p in far))],
                       firmware=firmware, vehicle=vehicle)
    write_qgc_plan(d / "mission.plan", mission, fence, home)
    (d / "plan.json").write_text(json.dumps({
        "status": "ok", "method": "seed", "firmware": firmware.value, "vehicle": vehicle.value,
        "origin": {"lat_deg": HOME[0], "lon_deg": HOME[1]},
        "cruise_alt_rel_home_m": ALT_M,
        "mission": {"items": len(mission.items), "fence_polygons": 1},
    }))
    return d


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_cli_upload_mission_and_fence_verified(sim_factory, tmp_path, capsys, autopilot):
    fw = Firmware(autopilot)
    d = _write_plan_dir(tmp_path / "plan", fw, VehicleKind.PLANE)
    sim = sim_factory(autopilot, "plane", home=HOME, speedup=SPEEDUP)
    code = main(["upload", "--connect", sim.gcs_connection, "--fence", str(d)])
    out = capsys.readouterr()
    assert code == 0, out.err
    plan = load_plan(d)
    assert f"mission: {len(plan.mission.items)} items uploaded and verified" in out.out
    assert f"fence: {len(plan.fence.items)} items uploaded and verified" in out.out
    state = sim.state()
    assert state["mission_count"] == len(plan.mission.items)
    assert state["fence_count"] == len(plan.fence.items)


@pytest.mark.parametrize(("autopilot", "faults"), [
    ("ardupilot", {"loss": 0.2}),
    ("px4", {"loss": 0.1, "dup": 0.3, "reorder": 0.3}),
])
def test_cli_upload_over_lossy_link_recovers(sim_factory, tmp_path, capsys, autopilot, faults):
    d = _write_plan_dir(tmp_path / "plan", Firmware(autopilot), VehicleKind.PLANE)
    sim = sim_factory(autopilot, "plane", home=HOME, speedup=SPEEDUP, seed=3, **faults)
    code = main(["upload", "--connect", sim.gcs_connection, "--fence", "--timeout-s", "0.5",
                 "--retries", "10", str(d)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "uploaded and verified" in out.out
    state = sim.state()
    assert state["dropped_in"] + state["dropped_out"] > 0  # the loss really happened
    assert state["mission_count"] == len(load_plan(d).mission.items)


@pytest.mark.slow
@pytest.mark.parametrize(("autopilot", "vehicle"), [("px4", "copter")])
def test_cli_fly_mission_to_completion(sim_factory, tmp_path, capsys, autopilot, vehicle):
    d = _write_plan_dir(tmp_path / "plan", Firmware(autopilot), VehicleKind(vehicle))
    tlog = tmp_path / "gcs.tlog"
    sim = sim_factory(autopilot, vehicle, home=HOME, speedup=SPEEDUP)
    code = main(["fly", "--connect", sim.gcs_connection, "--yes", "--mode", "mission", "--fence",
                 "--tlog", str(tlog), str(d)])
    out = capsys.readouterr()
    assert code == 0, out.err
    n = len(load_plan(d).mission.items)
    assert f"last item {n - 1} reached" in out.out
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    reached, gcs_heartbeats = set(), 0
    while (m := log.recv_match()) is not None:
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.add(m.seq)
        elif m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255:
            gcs_heartbeats += 1
    log.close()
    assert n - 1 in reached  # our own tlog holds the vehicle's reports...
    assert gcs_heartbeats >= 1  # ...and what we sent


@pytest.mark.slow
@pytest.mark.parametrize(("autopilot", "vehicle"), [("ardupilot", "copter")])
def test_cli_fly_offboard_follows_trajectory(sim_factory, tmp_path, capsys, autopilot, vehicle):
    d = _write_plan_dir(tmp_path / "plan", Firmware(autopilot), VehicleKind(vehicle), leg_m=150.0)
    sim = sim_factory(autopilot, vehicle, home=HOME, speedup=OFFBOARD_SPEEDUP)
    code = main(["fly", "--connect", sim.gcs_connection, "--yes", "--mode", "offboard",
                 "--time-scale", str(OFFBOARD_SPEEDUP), str(d)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "offboard trajectory complete" in out.out
    state = sim.state()
    # the vehicle ended near the route's end (ENU from home), well away from home
    frame = LocalFrame(HOME[0], HOME[1])
    x, y, _ = frame.geodetic_to_enu(state["lat_deg"], state["lon_deg"], 0.0)
    end = _route_xy(150.0)[-1]
    assert math.hypot(float(x) - end[0], float(y) - end[1]) < 80.0, state
    assert state["offboard_failsafes"] == 0
    assert state["alt_rel_m"] > ALT_M / 2


def test_cli_fly_offboard_refused_when_no_setpoints_arrive(sim_factory, tmp_path, capsys):
    """The stream never reaches the vehicle (the sim loses every setpoint packet, as a router
    filtering them would): PX4 refuses OFFBOARD ("no setpoints received") and ``fly`` exits 6
    naming the refused DO_SET_MODE, without arming.  Deterministic on any machine, unlike a
    slow stream against a sped-up sim, whose freshness depends on how the two are scheduled."""
    d = _write_plan_dir(tmp_path / "plan", Firmware.PX4, VehicleKind.COPTER, leg_m=150.0)
    sim = sim_factory("px4", "copter", home=HOME, speedup=SPEEDUP, extra_args=[
        "--drop-in-msg", "SET_POSITION_TARGET_LOCAL_NED,SET_POSITION_TARGET_GLOBAL_INT"])
    code = main(["fly", "--connect", sim.gcs_connection, "--yes", "--mode", "offboard", str(d)])
    err = capsys.readouterr().err
    assert code == 6, err
    assert "command 176" in err and "MAV_RESULT_TEMPORARILY_REJECTED" in err, err
    state = sim.state()
    assert not state["armed"] and state["last_setpoint_t_s"] is None, state


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_cli_upload_rejected_item_is_named(sim_factory, tmp_path, capsys, autopilot):
    """An item the autopilot does not support: exit 6, the MAV_MISSION_RESULT and the item."""
    from dataclasses import replace

    from gcs_planner.mission.items import MissionPlan

    fw = Firmware(autopilot)
    d = _write_plan_dir(tmp_path / "plan", fw, VehicleKind.PLANE)
    plan = load_plan(d)
    bad_seq = 2
    items = list(plan.mission.items)
    items[bad_seq] = replace(items[bad_seq], command=31999)  # MAV_CMD_USER_5: not a nav command
    bad = MissionPlan(tuple(items), firmware=fw, vehicle=VehicleKind.PLANE, home=plan.mission.home)
    from gcs_planner.mission.waypoints_file import write_waypoints

    path = write_waypoints(tmp_path / "bad.waypoints", bad)
    sim = sim_factory(autopilot, "plane", home=HOME, speedup=SPEEDUP)
    code = main(["upload", "--connect", sim.gcs_connection, "--firmware", autopilot, str(path)])
    err = capsys.readouterr().err
    assert code == 6, err
    assert "MAV_MISSION_UNSUPPORTED" in err and f"at item {bad_seq}" in err, err
    # nothing stored: ArduPilot keeps only its home item, PX4 nothing
    assert sim.state()["mission_count"] == (1 if fw is Firmware.ARDUPILOT else 0)
