"""Fences that fit (issue 13), over real UDP against the SITL, both firmware flavours: the fence
of every obstacle is too large for a vehicle that stores 150 fence items, so the vehicle refuses
it (MAV_MISSION_NO_SPACE: exit 6, nothing armed); ``plan`` with that capacity warns and says what
it dropped; the default route fence fits, and the flight with it completes, watched, keeping
margin - 1 m from every building."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fixtures_sim import track_min_clearance_m

from gcs_planner.service.cli import main

pytestmark = [pytest.mark.sim, pytest.mark.slow]

SPEEDUP = 40.0
CAPACITY = 150  # fence items the test vehicle stores (the all-obstacle fence needs 234)
MARGIN_M = 5.0


def _plan(root: Path, name: str, *args: str) -> Path:
    out = root / name
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--vehicle", "copter",
                 "--safety-margin", f"{MARGIN_M:g}m", "--quiet", "--figures", "none",
                 "--out", str(out), *args]) == 0
    return out


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fencefit")
    return {
        # the old behaviour: every obstacle, a profile that claims room for them
        "all": _plan(root, "all", "--fence", "all", "--fence-capacity", "1000"),
        "route": _plan(root, "route", "--fence-capacity", str(CAPACITY)),
    }


def _doc(plan: Path) -> dict:
    return json.loads((plan / "plan.json").read_text())


def test_plan_warns_when_the_fence_exceeds_the_capacity_and_names_what_it_dropped(
        tmp_path, capsys):
    code = main(["plan", "--preset", "chicago-paper", "--method", "seed", "--vehicle", "copter",
                 "--safety-margin", "5m", "--fence", "all", "--fence-capacity", "120",
                 "--figures", "none", "--quiet", "--out", str(tmp_path / "p")])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "exceed the vehicle's fence capacity (120 items): dropped" in out.out
    assert "the farthest from the route" in out.out
    doc = _doc(tmp_path / "p")
    assert doc["mission"]["fence_items"] <= 120
    assert any(n.startswith("WARNING fence:") for n in doc["mission"]["notes"])


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_fence_too_large_is_refused_and_the_route_fence_fits_and_flies(
        sim_factory, plans, tmp_path, capsys, autopilot):
    all_doc, route_doc = _doc(plans["all"]), _doc(plans["route"])
    assert all_doc["mission"]["fence_items"] > CAPACITY >= route_doc["mission"]["fence_items"]
    assert route_doc["mission"]["fence"] == "route"
    start = route_doc["start"]
    home = (start["lat_deg"], start["lon_deg"], 180.0)
    extra = ["--max-fence-items", str(CAPACITY)]

    sim = sim_factory(autopilot, "copter", home=home, speedup=SPEEDUP, extra_args=extra)
    code = main(["fly", "--connect", sim.gcs_connection, "--yes", "--fence", str(plans["all"])])
    out = capsys.readouterr()
    assert code == 6, out.err  # the link error: the vehicle refused the fence
    assert "vehicle rejected the fence upload" in out.err and "MAV_MISSION_NO_SPACE" in out.err
    assert not sim.state()["armed"]
    sim.stop()

    tlog = tmp_path / "sim.tlog"
    sim = sim_factory(autopilot, "copter", home=home, speedup=SPEEDUP, extra_args=extra,
                      tlog=tlog)
    code = main(["fly", "--connect", sim.gcs_connection, "--yes", "--fence",
                 str(plans["route"])])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "mission complete" in out.out and "RTL under way" in out.out
    # the vehicle's RTL altitude was set to the plan's cruise altitude before the flight
    rtl = "RTL_RETURN_ALT = 182.88" if autopilot == "px4" else "RTL_ALT = 18288"
    assert f"parameter {rtl} (RTL at the cruise altitude 183 m)" in out.out, out.out
    state = sim.state()
    sim.stop()
    assert state["fence_count"] == route_doc["mission"]["fence_items"]
    assert state["fence_breaches"] == 0
    d_min = track_min_clearance_m(tlog, after_alt_m=5.0)
    print(f"{autopilot} copter, route fence ({route_doc['mission']['fence_items']} items, "
          f"vehicle capacity {CAPACITY}): min clearance {d_min:.2f} m")
    assert d_min >= MARGIN_M - 1.0
