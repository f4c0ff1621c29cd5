"""The main job, small: ``gcs-planner demo --quick`` writes its files, table and flight summary."""

from __future__ import annotations

import json
import re

import pytest

from gcs_planner.plan import PlanStatus, read_bundle
from gcs_planner.service.cli import main

pytestmark = [pytest.mark.slow, pytest.mark.sim]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["demo", "--quick", "--out", str(out)])
    return code, buf.getvalue(), out


def test_demo_exits_0_and_writes_figures_report_and_plans(demo_run):
    code, stdout, out = demo_run
    assert code == 0, stdout
    for name in ("report.md", "demo.json", "fig06_seed_R68ft.png", "fig07_optimal_heading.png",
                 "fig08_states_heading.png", "fig09_seed_R22.9ft.png", "fig10_optimal_speed.png",
                 "fig11_states_speed.png", "profile_altitude_speed.png"):
        assert (out / name).is_file(), name
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:4] == b"\x89PNG"
    report = (out / "report.md").read_text()
    assert "![fig07_optimal_heading.png](fig07_optimal_heading.png)" in report
    assert "casadi" in report and "Python" in report
    for scen in ("scenario1", "scenario2"):
        assert (out / scen / "plan.json").is_file()
        assert (out / scen / "mission.plan").is_file()


def test_table_rows_match_plan_json(demo_run):
    code, stdout, out = demo_run
    rows = [line for line in stdout.splitlines() if line.startswith("| ") and "control" not in line]
    assert len(rows) == 4, stdout
    objectives = [float(re.split(r"\s*\|\s*", r)[4]) for r in rows]
    p1 = read_bundle(out / "scenario1")
    p2 = read_bundle(out / "scenario2")
    assert objectives[0] == pytest.approx(p1.seed.objective_s, abs=0.05)
    assert objectives[1] == pytest.approx(p1.objective_s, abs=0.05)
    assert objectives[2] == pytest.approx(p2.seed.objective_s, abs=0.05)
    assert objectives[3] == pytest.approx(p2.objective_s, abs=0.05)
    # the optimal trajectories improve on their seeds and respect both bounds
    lower = [float(re.split(r"\s*\|\s*", r)[8]) for r in rows[1::2]]
    corridor = [float(re.split(r"\s*\|\s*", r)[9]) for r in rows[1::2]]
    for b, lb, cb in zip((p1, p2), lower, corridor, strict=True):
        assert b.status is PlanStatus.OK and b.verification.verified and b.uploadable()
        assert b.objective_s < b.seed.objective_s
        assert b.objective_s >= b.bounds.corridor_bound_s >= b.bounds.lower_bound_s
        assert lb == pytest.approx(b.bounds.lower_bound_s, abs=0.05)
        assert cb == pytest.approx(b.bounds.corridor_bound_s, abs=0.05)
    # paper's numbers are printed beside ours
    assert "129.9" in stdout and "120.4" in stdout and "364.0" in stdout


def test_demo_flies_scenario_2_to_the_last_item_clear_of_obstacles(demo_run):
    code, stdout, out = demo_run
    flight = json.loads((out / "flight" / "flight.json").read_text())
    assert flight["ok"] and flight["last_item_reached"]
    assert flight["max_cross_track_m"] is not None
    # the flown track keeps the planned path's clearance less 1 m (never inside a building)
    assert flight["min_obstacle_distance_m"] >= flight["planned_path_clearance_m"] - 1.0
    assert "max cross-track error" in stdout


def test_demo_flies_with_the_checks_on_and_says_the_paper_margin_is_not_for_flight(demo_run):
    code, stdout, out = demo_run
    flight = json.loads((out / "flight" / "flight.json").read_text())
    # pre-flight checks ran and passed, the watch followed the flight and never acted
    assert flight["preflight"]["ok"] and not flight["preflight"]["forced"]
    assert {c["name"] for c in flight["preflight"]["checks"]} >= {"position", "home", "gps",
                                                                  "armed", "capacity"}
    assert flight["watch"]["action_taken"] is None and flight["watch"]["fence_breaches"] == 0
    assert flight["end_action"] == "rtl"
    assert "pre-flight checks: all passed" in stdout and "flight watch:" in stdout
    # the paper's scenarios keep the paper's 0 m margin, and every output says so
    note = "margin 0 m (paper setting; not for flight)"
    assert note in stdout and note in (out / "report.md").read_text()
    for scen in ("scenario1", "scenario2"):
        doc = json.loads((out / scen / "plan.json").read_text())
        assert doc["safety_margin_m"] == 0.0 and doc["safety_margin"] == note
    fp = json.loads((out / "flight_plan" / "plan.json").read_text())
    assert fp["safety_margin_m"] >= 5.0 and fp["safety_margin"] == f"margin {fp['safety_margin_m']:g} m"
