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
