"""Proof (issue 19): the 5 m-margin Chicago plan the demo flies
(``plan --preset chicago-paper --scenario speed --safety-margin 5m``) is uploaded, read back and
flown to its end with ``gcs-planner fly --fence`` against each sim flavour, copter and plane, with
the stricter firmware rules on (ArduPilot storage and arming rules with the EKF's 15 s
"Need Position Estimate" delay; PX4 storage and mission feasibility checks)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs_planner.service.cli import main

pytestmark = [pytest.mark.sim, pytest.mark.slow]

SPEEDUP = 40.0


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict[tuple[str, str], Path]:
    root = tmp_path_factory.mktemp("chicago5m")
    return {}, root


def _plan(plans, firmware: str, vehicle: str) -> Path:
    cache, root = plans
    key = (firmware, vehicle)
    if key not in cache:
        out = root / f"{firmware}-{vehicle}"
        assert main(["plan", "--preset", "chicago-paper", "--scenario", "speed",
                     "--safety-margin", "5m", "--firmware", firmware, "--vehicle", vehicle,
                     "--out", str(out)]) == 0
        cache[key] = out
    return cache[key]


@pytest.mark.parametrize("vehicle", ["copter", "plane"])
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_fly_chicago_5m_plan_with_strict_firmware_rules(sim_factory, plans, capsys, autopilot,
                                                       vehicle):
    plan_dir = _plan(plans, autopilot, vehicle)
    pj = json.loads((plan_dir / "plan.json").read_text())
    assert pj["status"] == "ok" and pj["safety_margin_m"] == pytest.approx(5.0)
    home = (pj["start"]["lat_deg"], pj["start"]["lon_deg"], 180.0)
    extra = ["--ekf-delay", "15"] if autopilot == "ardupilot" else []
    sim = sim_factory(autopilot, vehicle, home=home, speedup=SPEEDUP, extra_args=extra)
    argv = ["fly", "--connect", sim.gcs_connection, "--yes", "--fence", str(plan_dir)]
    code = main(argv)
    out = capsys.readouterr()
    assert code == 0, out.err + out.out
    assert "mission: " in out.out and "uploaded and verified" in out.out
    assert "fence: " in out.out
    assert "mission complete" in out.out
    # watched the whole way (planes too: they climb on a circle clear of the buildings)
    watched = [ln for ln in out.out.splitlines() if ln.startswith("flight watch: max")]
    assert watched, out.out
    print(f"{autopilot} {vehicle} 5 m plan: {watched[-1]}")
    if autopilot == "ardupilot" and vehicle == "copter":
        # GUIDED, arm (after the EKF delay; whether it still had to wait depends on how long
        # the upload took), takeoff, then AUTO: never armed in AUTO
        assert "start: mode: offboard mode" in out.out
        assert "start: takeoff: NAV_TAKEOFF" in out.out
        assert "Arm: Auto mode not armable" not in sim.log_text()
    state = sim.state()
    assert state["mission_count"] == pj["mission"]["items"]
    assert state["fence_count"] == pj["mission"]["fence_items"]
