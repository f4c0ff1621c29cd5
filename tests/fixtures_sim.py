"""Pytest fixtures that start the SITL autopilot (``python -m sim``) on a free UDP port.

Topology: the sim listens (``udpin:127.0.0.1:PORT``, port chosen by the OS); a ground station
connects with ``sim.gcs_connection`` (= ``udpout:127.0.0.1:PORT`` for pymavlink) or
``sim.mavsdk_connection`` (= ``udpout://127.0.0.1:PORT``) and must send first (a HEARTBEAT) so
the sim learns where to answer.  See ``sim/__init__.py``.

Fixtures
--------
sim_factory
    ``sim_factory(autopilot="ardupilot", vehicle="plane", **kwargs) -> SimProcess`` (started);
    kwargs as :class:`sim.testing.SimProcess` (speedup, seed, loss, dup, reorder, latency_ms,
    tlog, sysid, home, lockstep_lead_s, extra_args).  Every sim started is stopped at teardown.

Deadlines in tests are simulated time: ``sim.wait_until(pred, sim_s=..., what=...)``,
``sim.wait_sim_time(s)``, or for conditions seen elsewhere (HTTP, the GCS side)
``sim.testing.wait_until(fn, sim=sim, sim_s=..., what=...)``; without a sim, a generous wall
deadline that names what it waited for (``wait_until(fn, wall_s=..., what=...)``).  A GCS that
streams (offboard) runs against ``lockstep_lead_s=0.3`` so a starved GCS pauses the vehicle.
sim_ardupilot, sim_px4
    A started ArduPilot Plane / PX4 Plane at speedup 10.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from sim.testing import SimProcess


@pytest.fixture
def sim_factory() -> Iterator[Callable[..., SimProcess]]:
    started: list[SimProcess] = []

    def start(autopilot: str = "ardupilot", vehicle: str = "plane", **kwargs) -> SimProcess:
        kwargs.setdefault("speedup", 10.0)
        sim = SimProcess(autopilot, vehicle, **kwargs)
        started.append(sim)
        return sim.start()

    yield start
    for sim in started:
        sim.stop()
    leftovers = [s.pid for s in started if s.running()]
    assert not leftovers, f"sim processes left running: {leftovers}"


@pytest.fixture
def sim_ardupilot(sim_factory) -> SimProcess:
    return sim_factory("ardupilot", "plane")


@pytest.fixture
def sim_px4(sim_factory) -> SimProcess:
    return sim_factory("px4", "plane")


def flown_track(tlog, after_alt_m: float = 5.0):
    """The flown track of the sim's tlog: (lat, lon) degrees of every GLOBAL_POSITION_INT at or
    above ``after_alt_m`` relative to home, as an (N, 2) array."""
    import numpy as np
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    pts = []
    while (m := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        if m.relative_alt / 1000.0 >= after_alt_m:
            pts.append((m.lat / 1e7, m.lon / 1e7))
    log.close()
    return np.asarray(pts).reshape(-1, 2)


def min_clearance_m(pts) -> float:
    """Smallest horizontal distance from (lat, lon) points to any obstacle of the paper's
    Chicago map (m)."""
    import numpy as np
    import shapely

    from gcs_planner.maps import chicago_paper_obstacles

    om = chicago_paper_obstacles()
    x, y, _ = om.frame.geodetic_to_enu(pts[:, 0], pts[:, 1], np.zeros(len(pts)))
    union = shapely.union_all(list(om.obstacles))
    return float(np.min(shapely.distance(union, shapely.points(np.column_stack([x, y])))))


def track_min_clearance_m(tlog, after_alt_m: float = 5.0) -> float:
    """:func:`min_clearance_m` of the :func:`flown_track` (at least 20 positions)."""
    pts = flown_track(tlog, after_alt_m)
    assert len(pts) > 20, f"only {len(pts)} positions above {after_alt_m:g} m in {tlog}"
    return min_clearance_m(pts)
