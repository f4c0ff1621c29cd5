"""Flight check: a square mission flown by the plane profile at 9 m/s.

The reference is the flyable path the planner assumes: the square's legs joined by arcs of the
minimum turn radius R = v / ω_max (9 m/s at 25 deg/s → 20.6 m).  Every GLOBAL_POSITION_INT
sample between reaching the first corner and reaching the last one must lie within 3 m of it,
and the turn rate / radius limits must hold.  Everything is read back from the recorded tlog.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil
from shapely.geometry import LineString, Point

from gcs_planner.frames import LocalFrame
from sim.gcs import MiniGcs
from sim.guidance import fillet

pytestmark = [pytest.mark.sim, pytest.mark.slow]

HOME = (41.8781, -87.6298, 180.0)
SIDE_M = 400.0
SPEED_M_S = 9.0
TURN_RATE_RAD_S = math.radians(25.0)


def _reference(corners: list[tuple[float, float]], radius_m: float) -> LineString:
    """Polyline through ``corners`` with circular fillets of ``radius_m`` at interior ones."""
    pts = [corners[0]]
    for a, b, c in zip(corners, corners[1:], corners[2:], strict=False):
        d, arc, delta = fillet(a, b, c, radius_m)
        if arc is None:
            pts.append(b)
            continue
        ux, uy = (b[0] - a[0]), (b[1] - a[1])
        norm = math.hypot(ux, uy)
        t1 = (b[0] - ux / norm * d, b[1] - uy / norm * d)
        start = math.atan2(t1[1] - arc.cy_m, t1[0] - arc.cx_m)
        for k in range(0, 91):
            ang = start + arc.direction * abs(delta) * k / 90
            pts.append((arc.cx_m + arc.radius_m * math.cos(ang),
                        arc.cy_m + arc.radius_m * math.sin(ang)))
    pts.append(corners[-1])
    return LineString(pts)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_plane_square_cross_track_within_3m_and_tlog_reads_back(sim_factory, tmp_path, autopilot):
    tlog = tmp_path / "square.tlog"
    sim = sim_factory(autopilot, "plane", speedup=30.0, tlog=tlog,
                      extra_args=["--cruise", str(SPEED_M_S)])
    frame = LocalFrame(HOME[0], HOME[1])
    corners = [(0.0, 150.0), (SIDE_M, 150.0), (SIDE_M, 150.0 + SIDE_M), (0.0, 150.0 + SIDE_M),
               (0.0, 150.0)]

    def wp(x, y, cmd=16, alt=40.0):
        lat, lon, _ = frame.enu_to_geodetic(x, y, 0.0)
        return (3, cmd, 0, 0, 0, 0, round(float(lat) * 1e7), round(float(lon) * 1e7), alt)

    items = [wp(0, 0, 22)] + [wp(x, y) for x, y in corners]
    if autopilot == "ardupilot":                          # seq 0 = home
        items.insert(0, (0, 16, 0, 0, 0, 0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), HOME[2]))
    first = 1 if autopilot == "ardupilot" else 0
    with MiniGcs(sim.gcs_connection) as gcs:
        gcs.connect()
        assert gcs.upload(items).result == 0
        assert gcs.command(400, 1).result == 0
        assert gcs.command(300).result == 0              # MISSION_START → AUTO
        # ~2.2 km of route at 9 m/s: 250 s of flight; twice that in simulated time.  The end
        # is read from the sim's state (its control channel), not from the one
        # MISSION_ITEM_REACHED over UDP: on a loaded machine a starved test process can lose a
        # datagram from its full socket buffer; the tlog below holds every item reached
        def complete(state: dict) -> bool:
            while gcs.poll(0.0) is not None:  # the GCS keeps its 1 Hz heartbeat, reads on
                pass
            return state["mission_status"] == "complete"

        st = sim.wait_until(complete, sim_s=500.0, what="the square flown to its last item")
        assert st["mission_current"] == len(items) - 1, st
    sim.stop()

    # --- read the tlog back with pymavlink ---------------------------------------------------
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    positions, reached, rates, gcs_msgs = [], {}, [], 0
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        if msg.get_srcSystem() != 1:
            gcs_msgs += 1
            continue
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            x, y, _ = frame.geodetic_to_enu(msg.lat / 1e7, msg.lon / 1e7, 0.0)
            speed = math.hypot(msg.vx, msg.vy) / 100.0
            positions.append((msg._timestamp, float(x), float(y), speed))
        elif kind == "MISSION_ITEM_REACHED":
            reached.setdefault(msg.seq, msg._timestamp)
        elif kind == "ATTITUDE":
            rates.append((msg._timestamp, abs(msg.yawspeed)))
    assert gcs_msgs > 10                                 # both directions were recorded
    assert sorted(reached) == list(range(first, len(items)))
    t_first, t_last = reached[first + 1], reached[len(items) - 1]   # first and last corner
    track = [(x, y, v) for t, x, y, v in positions if t_first <= t <= t_last]
    assert len(track) > 500

    radius = SPEED_M_S / TURN_RATE_RAD_S
    ref = _reference([(0.0, 0.0)] + corners, radius)   # the climb-out heads north along x = 0
    xte = np.array([ref.distance(Point(x, y)) for x, y, _ in track])
    legs = LineString([(0.0, 0.0)] + corners)
    straight = np.array([legs.distance(Point(x, y)) for x, y, _ in track])
    print(f"max cross-track to filleted path {xte.max():.2f} m (median {np.median(xte):.3f}), "
          f"max to raw legs {straight.max():.2f} m")
    assert xte.max() <= 3.0
    # speed held at 9 m/s and the turn-rate limit (so the min turn radius) respected
    speeds = np.array([v for _, _, v in track])
    assert np.all(np.abs(speeds - SPEED_M_S) < 0.2)
    max_rate = max(r for t, r in rates if t_first <= t <= t_last)
    assert max_rate <= TURN_RATE_RAD_S * 1.001
    assert SPEED_M_S / max_rate >= radius * 0.999
    # and the corners were really turned, not skipped (the path cuts each corner by < 0.5 R)
    for cx, cy in corners[1:4]:
        closest = min(math.hypot(x - cx, y - cy) for x, y, _ in track)
        assert radius * 0.3 < closest < radius * 0.6
