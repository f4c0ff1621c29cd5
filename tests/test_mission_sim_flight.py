"""The Chicago mission built here, flown in the built-in SITL: legs keep the planned clearance."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point

from gcs_planner.mission import Firmware, VehicleKind, build_fence, build_mission, write_qgc_plan


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize("fw", [Firmware.ARDUPILOT, Firmware.PX4])
def test_chicago_mission_flies_with_clearance(sim_factory, tmp_path, fw):
    pymavlink = pytest.importorskip("pymavlink.mavutil")
    from test_mission_convert import grid_path

    from gcs_planner.maps import chicago_paper_obstacles
    from gcs_planner.presets import CHICAGO_PAPER
    from gcs_planner.service.cli import main

    om = chicago_paper_obstacles()
    r = 68 * 0.3048
    clearance = r / 2
    xy = grid_path(om.obstacles, om.area, CHICAGO_PAPER.start_xy_m, CHICAGO_PAPER.goal_xy_m, r)
    home = om.frame.enu_to_point(float(xy[0, 0]), float(xy[0, 1]), 0.0)
    plan = build_mission(xy, np.full(len(xy), 9.144), frame=om.frame, obstacles=om.obstacles,
                         clearance_m=clearance, turn_radius_m=r, cruise_alt_rel_home_m=150.0,
                         firmware=fw, vehicle=VehicleKind.PLANE, home=home,
                         climb_gradient=2.5 / 9.144)
    path = write_qgc_plan(tmp_path / "mission.plan", plan, build_fence(om, firmware=fw))
    tlog = tmp_path / "flight.tlog"
    sim = sim_factory(fw.value, "plane", home=(home.lat_deg, home.lon_deg, 0.0), speedup=40.0,
                      tlog=tlog)
    # watched: the plane climbs to cruise altitude on a circle near the start that keeps the
    # clearance (NAV_LOITER_TO_ALT), not straight ahead across buildings
    assert 31 in [it.command for it in plan.items]
    assert main(["fly", "--connect", sim.gcs_connection, "--yes", str(path),
                 "--mode", "mission"]) == 0
    sim.stop()
    log = pymavlink.mavlink_connection(str(tlog))
    reached, track = set(), []
    while (msg := log.recv_match(type=["GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED"])) is not None:
        if msg.get_type() == "MISSION_ITEM_REACHED":
            reached.add(msg.seq)
        else:
            track.append((msg.lat / 1e7, msg.lon / 1e7, max(reached, default=-1)))
    nav = [it.seq for it in plan.items if it.command in (16, 17, 22) and it.frame == 6]
    assert set(nav[:-1]) <= reached  # every waypoint up to the loiter reached
    takeoff = nav[0]
    pts = np.array([(a, b) for a, b, last in track if last >= takeoff])
    assert len(pts) > 50
    x, y, _ = om.frame.geodetic_to_enu(pts[:, 0], pts[:, 1], 0.0)
    flown_min = min(min(Point(a, b).distance(o) for o in om.obstacles) for a, b in zip(x, y, strict=True))
    # from the takeoff's end on (the climb circle, then the legs) the flown track keeps the
    # planned clearance
    assert flown_min >= clearance - 1.0
