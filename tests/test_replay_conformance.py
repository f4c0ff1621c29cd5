"""Planned versus flown on a hand-made plan directory (the ``plan --out`` files) and a synthetic
tlog whose geometry gives known answers."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures.plan_fixture import FRAME, write_plan_dir

from gcs_planner.errors import PlanFileError
from gcs_planner.link.dialect import new_mav
from gcs_planner.replay.conformance import (
    FlownTrack,
    compare_flight,
    compare_track,
    load_planned_route,
)
from gcs_planner.replay.logread import read_log
from gcs_planner.service import cli


def flown_xy():
    """10 s on the ground at the start, the route 5 m north / 3 m west of plan at 10 m/s with
    one 25 m excursion at x = 300 m, then 10 s loitering at the goal."""
    pts = [(0.0, 0.0)] * 10
    pts += [(float(x), 25.0 if x == 300 else 5.0) for x in range(0, 401, 10)]
    pts += [(397.0, float(y)) for y in range(10, 201, 10)]
    pts += [(397.0, 200.0)] * 10
    return np.array(pts)


def write_tlog(path: Path, xy: np.ndarray, *, t0_us: int = 1_700_000_000_000_000) -> None:
    mav = new_mav(1, 1)
    lat, lon, _ = FRAME.enu_to_geodetic(xy[:, 0], xy[:, 1], 0.0)
    out = bytearray()
    for i in range(len(xy)):
        ts = t0_us + i * 1_000_000
        hb = mav.heartbeat_encode(2, 3, 128 | 1, 3, 4)  # quad, ArduPilot, armed, AUTO
        out += struct.pack(">Q", ts) + hb.pack(mav)
        gpi = mav.global_position_int_encode(i * 1000, int(round(lat[i] * 1e7)),
                                             int(round(lon[i] * 1e7)), 200_000, 100_000,
                                             0, 1000, 0, 0)
        out += struct.pack(">Q", ts + 1000) + gpi.pack(mav)
    path.write_bytes(bytes(out))


@pytest.fixture()
def plan_dir(tmp_path: Path) -> Path:
    return write_plan_dir(tmp_path / "plan")


@pytest.fixture()
def flight_tlog(tmp_path: Path) -> Path:
    p = tmp_path / "flight.tlog"
    write_tlog(p, flown_xy())
    return p


def test_known_answers(plan_dir: Path, flight_tlog: Path) -> None:
    report = read_log(flight_tlog)
    c = compare_flight(plan_dir, report)
    assert c.reached_goal
    assert c.window_start_s == pytest.approx(9.0, abs=0.01)  # last ground sample at the start
    assert c.cross_track_max_m == pytest.approx(25.0, abs=0.05)  # the excursion
    assert c.cross_track_max_at_s == pytest.approx(10 + 30, abs=0.01)
    assert 3.0 <= c.cross_track_mean_m <= 5.5
    assert c.cross_track_p95_m == pytest.approx(5.0, abs=0.1)
    assert c.min_obstacle_distance_m == pytest.approx(25.0, abs=0.05)  # y=5 vs building at y=30
    assert c.samples_inside_obstacles == 0
    assert c.planned_clearance_m == 20.0 and c.clearance_violation_m == 0.0
    assert len(c.corridor_exits) == 1
    (e,) = c.corridor_exits
    assert e.start_s == e.end_s == pytest.approx(40.0, abs=0.01) and e.max_distance_m == pytest.approx(5.0, abs=0.05)
    assert c.planned_duration_s == pytest.approx(60.0)
    assert c.planned_mean_speed_m_s == pytest.approx(10.0, rel=1e-3)
    assert c.flown_mean_speed_m_s == pytest.approx(10.0, rel=0.1)
    assert c.flown_duration_s == pytest.approx(60.0, abs=1.5)


def test_a_flight_through_a_building_violates_clearance(plan_dir: Path) -> None:
    xy = flown_xy().copy()
    xy[25:28, 1] = 50.0  # three samples inside the building (x = 150..170)
    lat, lon, _ = FRAME.enu_to_geodetic(xy[:, 0], xy[:, 1], 0.0)
    nan = np.full(len(xy), np.nan)
    track = FlownTrack(1, 1, np.arange(len(xy), dtype=float), lat, lon, nan, nan, nan, nan, nan)
    c = compare_track(load_planned_route(plan_dir), track)
    assert c.samples_inside_obstacles == 3 and c.min_obstacle_distance_m == 0.0
    assert c.clearance_violation_m == pytest.approx(20.0)


def test_unfinished_flight_does_not_reach_goal(plan_dir: Path) -> None:
    xy = flown_xy()[:40]
    lat, lon, _ = FRAME.enu_to_geodetic(xy[:, 0], xy[:, 1], 0.0)
    nan = np.full(len(xy), np.nan)
    track = FlownTrack(1, 1, np.arange(len(xy), dtype=float), lat, lon, nan, nan, nan, nan, nan)
    c = compare_track(load_planned_route(plan_dir), track)
    assert not c.reached_goal and c.goal_distance_m > 100


def test_cli_replay_with_plan_writes_json_and_png(plan_dir: Path, flight_tlog: Path,
                                                   tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert cli.main(["replay", str(flight_tlog), "--plan", str(plan_dir), "--json",
                     "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    conf = doc["conformance"]
    assert conf["cross_track_m"]["max"] == pytest.approx(25.0, abs=0.05)
    assert conf["min_obstacle_distance_m"] == pytest.approx(25.0, abs=0.05)
    assert len(conf["corridor_exits"]) == 1
    assert (out / "replay.png").stat().st_size > 20_000
    saved = json.loads((out / "replay.json").read_text())
    assert saved["conformance"] == conf
    assert len(saved["tracks"][0]["lat_deg"]) == len(flown_xy())
    assert cli.main(["replay", str(flight_tlog), "--plan", str(plan_dir)]) == 0
    text = capsys.readouterr().out
    assert "cross-track error: max 25.00 m" in text and "min obstacle distance: 25.00 m" in text


def test_bad_plan_dir_is_exit_3(tmp_path: Path, flight_tlog: Path, capsys) -> None:
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "plan.json").write_text("{}")
    (tmp_path / "bad" / "trajectory.csv").write_text("t_s,x_m,y_m\n0,0,0\n1,1,1\n")
    with pytest.raises(PlanFileError, match="origin"):
        load_planned_route(tmp_path / "bad")
    assert cli.main(["replay", str(flight_tlog), "--plan", str(tmp_path / "bad")]) == 3
    assert "origin" in capsys.readouterr().err
