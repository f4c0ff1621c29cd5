"""Integration: the Chicago plan (``plan --preset chicago-paper``) flown in the SITL with
``gcs-planner fly``, both firmware flavours, mission and offboard modes, to completion; the
flown track (the sim's own tlog) keeps clear of the buildings above the cap."""

from __future__ import annotations

from pathlib import Path

import pytest
from fixtures_sim import flown_track, min_clearance_m

from gcs_planner.plan import read_bundle
from gcs_planner.service.cli import main

pytestmark = [pytest.mark.sim, pytest.mark.slow]

MISSION_SPEEDUP = 40.0
OFFBOARD_SPEEDUP = 10.0
#: Offboard flights run the sim in lockstep: it never gets more than this many simulated seconds
#: ahead of the last packet from ``fly`` (setpoints every 0.1 s of schedule time), below PX4's
#: 0.5 s setpoint-loss timeout, so a GCS process starved of CPU pauses the vehicle instead of
#: losing it: the outcome does not depend on the machine's speed or load.
OFFBOARD_LOCKSTEP_S = 0.3


@pytest.fixture(scope="module")
def chicago_plan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("chicago") / "plan"
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("mode", ["mission", "offboard"])
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_fly_chicago_plan(sim_factory, chicago_plan, tmp_path, capsys, autopilot, mode):
    plan = read_bundle(chicago_plan, summary_only=True)
    start = plan.query.start
    home = (start.lat_deg, start.lon_deg, 180.0)
    speedup = MISSION_SPEEDUP if mode == "mission" else OFFBOARD_SPEEDUP
    tlog = tmp_path / "sim.tlog"
    sim = sim_factory(autopilot, "plane", home=home, speedup=speedup, tlog=tlog,
                      lockstep_lead_s=OFFBOARD_LOCKSTEP_S if mode == "offboard" else None)
    # the paper's plan has no safety margin: the flight watch acts where this test's own bound
    # (below) would fail: half the seed radius offboard, touching a building in mission mode
    radius_m = plan.seed.radius_m
    tolerance_m = radius_m / 2 if mode == "offboard" else radius_m
    argv = ["fly", "--connect", sim.gcs_connection, "--yes", "--mode", mode, "--fence",
            "--tracking-tolerance", f"{tolerance_m:.3f}m", str(chicago_plan)]
    if mode == "offboard":
        argv += ["--time-scale", str(speedup)]
    code = main(argv)
    out = capsys.readouterr()
    assert code == 0, out.err
    assert ("mission complete" if mode == "mission" else "offboard trajectory complete") in out.out
    state = sim.state()
    sim.stop()
    assert state["fence_count"] == plan.summary.fence_items
    assert state["offboard_failsafes"] == 0
    # once at cruise altitude, the flown track stays clear of every building above the cap
    pts = flown_track(tlog, after_alt_m=0.95 * plan.query.cruise_alt_rel_home_m)
    assert len(pts) > 50
    d_min = min_clearance_m(pts)
    print(f"{autopilot} {mode}: min distance to obstacles {d_min:.1f} m, "
          f"fence breaches {state['fence_breaches']}")
    # offboard follows the trajectory itself (planned clearance: the seed radius, 68 ft); the
    # mission's legs are flown by the autopilot's own guidance, which cuts corners
    assert d_min > (radius_m / 2 if mode == "offboard" else 0.0)
