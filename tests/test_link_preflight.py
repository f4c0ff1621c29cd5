"""Pre-flight checks: the pure evaluation, and ``fly`` / ``upload --start`` against the SITL over
real UDP (home far from the plan's start, no GPS fix, ``--force``, ``--yes``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.errors import PreflightFailed
from gcs_planner.frames import GeoPoint
from gcs_planner.link.preflight import (
    CheckStatus,
    PlanFacts,
    PreflightLimits,
    VehicleSnapshot,
    evaluate,
)
from gcs_planner.mission.items import Firmware, VehicleKind
from gcs_planner.service.cli import main

START = GeoPoint(41.8804, -87.6372, 0.0)
HEALTHY = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_GPS
           | mav.MAV_SYS_STATUS_AHRS)


def _snapshot(*, lat=START.lat_deg, fix=3, health=HEALTHY, battery=90, armed=False,
              custom_mode=0, firmware=Firmware.ARDUPILOT, vehicle=VehicleKind.PLANE):
    lat_e7, lon_e7 = round(lat * 1e7), round(START.lon_deg * 1e7)
    msgs = {
        "GLOBAL_POSITION_INT": mav.MAVLink_global_position_int_message(0, lat_e7, lon_e7, 0, 0,
                                                                       0, 0, 0, 0),
        "HOME_POSITION": mav.MAVLink_home_position_message(lat_e7, lon_e7, 0, 0, 0, 0,
                                                           [1, 0, 0, 0], 0, 0, 0, 0),
        "GPS_RAW_INT": mav.MAVLink_gps_raw_int_message(0, fix, lat_e7, lon_e7, 0, 80, 120, 0, 0,
                                                       12 if fix >= 3 else 0),
        "SYS_STATUS": mav.MAVLink_sys_status_message(HEALTHY, HEALTHY, health, 100, 12600, 500,
                                                     battery, 0, 0, 0, 0, 0, 0),
    }
    return VehicleSnapshot(firmware, vehicle, armed, "manual", custom_mode, msgs)


PLAN = PlanFacts(START, Firmware.ARDUPILOT, VehicleKind.PLANE, 20, 234)


def _failed(report) -> set[str]:
    return {c.name for c in report.failures}


def test_healthy_vehicle_at_the_start_passes_every_check():
    report = evaluate(_snapshot(), PLAN, PreflightLimits())
    assert report.ok, report.lines()
    assert {c.name for c in report.checks} == {"position", "home", "gps", "ekf", "armed",
                                               "battery", "firmware", "capacity"}
    assert report.enforce() is report


@pytest.mark.parametrize(("snap_kw", "limits_kw", "failed"), [
    ({"lat": START.lat_deg + 800 / 111_000}, {}, {"position", "home"}),
    ({"lat": START.lat_deg + 80 / 111_000}, {"home_distance_limit_m": 50.0}, {"position", "home"}),
    ({"fix": 1, "health": HEALTHY & ~mav.MAV_SYS_STATUS_SENSOR_GPS}, {}, {"gps", "ekf"}),
    ({"battery": 12}, {}, {"battery"}),
    ({"vehicle": VehicleKind.COPTER}, {}, {"firmware"}),
    ({"armed": True, "custom_mode": 0}, {}, {"armed"}),  # ArduPlane MANUAL: a pilot flies it
    ({}, {"fence_capacity_items": 100}, {"capacity"}),
])
def test_each_failure_is_named_on_its_own_line(snap_kw, limits_kw, failed):
    report = evaluate(_snapshot(**snap_kw), PLAN, PreflightLimits(**limits_kw))
    assert _failed(report) == failed, report.lines()
    with pytest.raises(PreflightFailed) as exc:
        report.enforce()
    assert exc.value.exit_code == 7
    assert len(exc.value.failures) == len(failed)
    forced = report.enforce(force=True)
    assert forced.forced and not forced.ok


def test_armed_in_a_commanded_mode_and_other_firmware_are_not_refusals():
    # ArduPlane AUTO (10), armed: the GCS's own mode; a px4 vehicle reads the plan its own way
    report = evaluate(_snapshot(armed=True, custom_mode=10), PLAN, PreflightLimits())
    assert report.ok, report.lines()
    px4 = evaluate(_snapshot(firmware=Firmware.PX4), PLAN, PreflightLimits())
    assert px4.ok
    assert next(c for c in px4.checks if c.name == "firmware").status is CheckStatus.WARNING


def test_unreported_data_is_skipped_not_passed():
    snap = _snapshot()
    del snap.messages["GPS_RAW_INT"]
    snap.messages.pop("SYS_STATUS")
    report = evaluate(snap, PLAN, PreflightLimits())
    status = {c.name: c.status for c in report.checks}
    assert status["gps"] is CheckStatus.SKIPPED and status["battery"] is CheckStatus.SKIPPED
    assert status["ekf"] is CheckStatus.SKIPPED


# --- over UDP against the SITL ---------------------------------------------------------------

SPEEDUP = 40.0


@pytest.fixture(scope="module")
def seed_plan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("preflight") / "plan"
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--quiet",
                 "--out", str(out)]) == 0
    return out


def _start(plan: Path, north_m: float = 0.0) -> tuple[float, float, float]:
    pj = json.loads((plan / "plan.json").read_text())
    return (pj["start"]["lat_deg"] + north_m / 111_111.0, pj["start"]["lon_deg"], 180.0)


@pytest.mark.sim
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_home_800m_from_the_start_is_refused(sim_factory, seed_plan, capsys, autopilot):
    sim = sim_factory(autopilot, "plane", home=_start(seed_plan, 800.0), speedup=SPEEDUP)
    code = main(["fly", "--connect", sim.gcs_connection, "--yes", "--fence", str(seed_plan)])
    out = capsys.readouterr()
    assert code == PreflightFailed.exit_code == 7, out.err
    assert "position: the vehicle is 800 m from the plan's start (limit 100 m)" in out.err
    assert "home: its home is 800 m from the plan's start" in out.err
    st = sim.state()
    assert not st["armed"] and st["uploads_completed"] == 0  # refused before anything changed


@pytest.mark.sim
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_no_gps_fix_is_refused(sim_factory, seed_plan, capsys, autopilot):
    sim = sim_factory(autopilot, "plane", home=_start(seed_plan), speedup=SPEEDUP,
                      extra_args=["--gps-fix-type", "1"])
    code = main(["upload", "--start", "--connect", sim.gcs_connection, "--yes", str(seed_plan)])
    out = capsys.readouterr()
    assert code == 7, out.err
    assert "gps: fix type 1 (no fix)" in out.err
    assert "ekf: GPS unhealthy" in out.err
    assert not sim.state()["armed"]


@pytest.mark.sim
def test_force_overrides_and_is_logged_and_yes_is_required_without_a_terminal(
        sim_factory, seed_plan, capsys, caplog):
    sim = sim_factory("ardupilot", "plane", home=_start(seed_plan, 300.0), speedup=SPEEDUP)
    # stdin is not a terminal under pytest: without --yes nothing is armed (usage error)
    code = main(["upload", "--start", "--force", "--connect", sim.gcs_connection,
                 str(seed_plan)])
    assert code == 2, capsys.readouterr().err
    assert not sim.state()["armed"]
    code = main(["upload", "--start", "--force", "--yes", "--connect", sim.gcs_connection,
                 str(seed_plan)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "overridden with --force" in out.err and "300 m" in out.err
    assert any("overridden with --force" in r.getMessage() for r in caplog.records)
    st = sim.wait_for(lambda s: s["armed"], timeout_s=30.0)
    assert st["mode"] == "mission"
