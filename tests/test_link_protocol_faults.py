"""Property: under any mix of loss, duplication and delay in both directions, an upload either
ends verified with exactly the items sent, or fails with LinkError — never a wrong or partial
result reported as success.  Fake clock: hundreds of transfers in a second."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.errors import LinkError
from gcs_planner.link.fake_vehicle import ScriptedVehicle
from gcs_planner.link.memory import FakeClock, MemoryTransport
from gcs_planner.link.mission_client import MissionClient, compare_items
from gcs_planner.mission.items import MavCmd, MavFrame, MissionItem


def _items(n: int) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(i, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_WAYPOINT,
                             current=1 if i == 0 else 0, param2=3.5,
                             x=418_000_000 + 777 * i, y=-876_000_000 - 333 * i, z=50.0 + i)
                 for i in range(n))


def _faulty(rng: random.Random, loss: float, dup: float, delay: float, delay_s: float):
    def drop(m):
        return rng.random() < loss

    def duplicate(m):
        return rng.random() < dup

    def late(m):
        return rng.random() < delay

    return drop, duplicate, late, delay_s


failures: list[int] = []
successes: list[int] = []


@settings(max_examples=150, deadline=None)
@given(n=st.integers(0, 25), seed=st.integers(0, 2**31), loss=st.floats(0, 0.3),
       dup=st.floats(0, 0.3), delay=st.floats(0, 0.3), delay_s=st.floats(0.01, 2.0),
       ardupilot_nacks=st.booleans(), legacy=st.booleans())
def test_upload_under_faults_is_verified_or_link_error(n, seed, loss, dup, delay, delay_s,
                                                       ardupilot_nacks, legacy):
    rng = random.Random(seed)
    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    vehicle = ScriptedVehicle(veh, nack_out_of_sequence=ardupilot_nacks, legacy_requests=legacy)
    for side in (gcs, veh):
        drop, duplicate, late, d_s = _faulty(rng, loss, dup, delay, delay_s)
        side.faults.drop(drop, times=None)
        side.faults.duplicate(duplicate, times=None)
        side.faults.delay(late, delay_s=d_s, times=None)
    items = _items(n)
    client = MissionClient(gcs, 1, retries=8)
    try:
        result = client.upload_verified(items)
    except LinkError:
        # a clean failure is allowed (the link can be bad enough); a wrong success is not
        failures.append(1)
        return
    successes.append(1)
    assert result.verified and result.count == n
    assert compare_items(items, vehicle.mission) == []
    assert compare_items(items, result.readback) == []


def test_faults_property_mostly_succeeds():
    """The property above must not pass by failing: most faulty transfers still complete."""
    test_upload_under_faults_is_verified_or_link_error()
    assert len(successes) > 4 * len(failures)
