"""Issue 8's last acceptance: a SITL flight of the Chicago plan, recorded to a tlog and replayed
with ``gcs-planner replay --plan``, keeps the planned clearance less 1 m."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from gcs_planner.plan import read_bundle
from gcs_planner.service.cli import main
from gcs_planner.service.demo_flight import fly_in_sitl

pytestmark = [pytest.mark.sim, pytest.mark.slow]


def test_chicago_flight_replayed_with_plan_keeps_clearance(tmp_path):
    plan_dir = tmp_path / "plan"
    assert main(["plan", "--preset", "chicago-paper", "--method", "seed", "--vehicle", "copter",
                 "--out", str(plan_dir), "--quiet"]) == 0
    flight = fly_in_sitl(plan_dir, tmp_path / "flight", vehicle="copter", speedup=50.0)
    assert flight["last_item_reached"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["replay", flight["tlog"], "--plan", str(plan_dir), "--json"])
    assert code == 0
    report = json.loads(buf.getvalue())
    conf = report["conformance"]
    planned = read_bundle(plan_dir, summary_only=True)
    assert conf["planned_clearance_m"] == pytest.approx(planned.seed.radius_m, abs=1e-3)
    assert conf["reached_goal"] is True
    assert conf["samples_inside_obstacles"] == 0
    assert conf["min_obstacle_distance_m"] >= conf["planned_clearance_m"] - 1.0
    assert conf["cross_track_m"]["max"] < 10.0
    # the replay saw our verified upload: mission and fence, both read back
    kinds = [(t["direction"], t["mission_type"]) for t in report["transfers"]]
    assert ("upload", "MISSION") in kinds and ("download", "FENCE") in kinds
