"""The vehicle's own link-loss failsafe (issue 13): what ``fly`` sets per firmware and vehicle,
what the SITL does with it, and the warning of an RTL that would fly straight into towers."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from gcs_planner.frames import LocalFrame
from gcs_planner.link.watch import (
    WatchAction,
    WatchGeometry,
    link_loss_failsafe,
    rtl_altitude_param,
    straight_home_crossings,
)
from sim.params import ParamStore


@pytest.mark.parametrize(("firmware", "vehicle", "action", "expected"), [
    ("ardupilot", "copter", WatchAction.HOLD, {"FS_GCS_ENABLE": 7, "FS_GCS_TIMEOUT": 10}),
    ("ardupilot", "copter", WatchAction.RTL, {"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 10}),
    ("ardupilot", "copter", WatchAction.LAND, {"FS_GCS_ENABLE": 5, "FS_GCS_TIMEOUT": 10}),
    ("ardupilot", "plane", WatchAction.HOLD,
     {"FS_GCS_ENABL": 1, "FS_LONG_ACTN": 1, "FS_LONG_TIMEOUT": 10}),
    ("px4", "copter", WatchAction.HOLD, {"NAV_DLL_ACT": 1, "COM_DL_LOSS_T": 10}),
    ("px4", "plane", WatchAction.RTL, {"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 10}),
    ("px4", "copter", WatchAction.LAND, {"NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 10}),
])
def test_failsafe_parameters_per_firmware_and_the_sim_reads_them_back(firmware, vehicle,
                                                                     action, expected):
    params, line = link_loss_failsafe(firmware, vehicle, action, link_timeout_s=3.0)
    assert {n: v for n, v, _ in params} == expected
    assert all(integer == ("TIMEOUT" not in n and "LOSS_T" not in n) for n, _, integer in params)
    store = ParamStore(firmware, vehicle, 1, 9.0)
    for name, value, _ in params:
        assert store.set(name, value) is not None, name  # the SITL has the parameter
    got, timeout = store.gcs_failsafe()
    want = "rtl" if (firmware, vehicle) == ("ardupilot", "plane") else action.value
    assert got == want and timeout == 10.0
    assert line.startswith(f"link-loss failsafe: the vehicle itself takes {want}")


def test_failsafe_timeout_is_twice_the_watch_timeout_at_least_10s():
    params, _ = link_loss_failsafe("px4", "copter", WatchAction.HOLD, link_timeout_s=8.0)
    assert dict((n, v) for n, v, _ in params)["COM_DL_LOSS_T"] == 16.0


def test_sim_failsafe_is_off_by_default():
    for fw in ("ardupilot", "px4"):
        for kind in ("plane", "copter"):
            assert ParamStore(fw, kind, 1, 9.0).gcs_failsafe()[0] is None


def test_straight_home_crossings_counts_towers_between_the_route_and_home():
    frame = LocalFrame(41.88, -87.63)
    path = np.array([[0.0, 0.0], [0.0, 200.0], [200.0, 200.0]])  # an L around a tower
    tower = box(50.0, 50.0, 150.0, 150.0)
    far = box(500.0, 500.0, 520.0, 520.0)
    geom = WatchGeometry.build(frame, path, [tower, far])
    assert straight_home_crossings(geom) == 1
    assert straight_home_crossings(WatchGeometry.build(frame, path, [far])) == 0


@pytest.mark.parametrize(("firmware", "vehicle", "name", "value"), [
    ("ardupilot", "copter", "RTL_ALT", 18288.0), ("ardupilot", "plane", "RTL_ALTITUDE", 182.88),
    ("px4", "copter", "RTL_RETURN_ALT", 182.88), ("px4", "plane", "RTL_RETURN_ALT", 182.88)])
def test_rtl_altitude_parameter_per_firmware_and_the_sim_flies_rtl_at_it(firmware, vehicle,
                                                                        name, value):
    got_name, got_value, integer = rtl_altitude_param(firmware, vehicle, 182.88)
    assert (got_name, got_value, integer) == (name, pytest.approx(value), False)
    store = ParamStore(firmware, vehicle, 1, 9.0)
    assert store.set(name, got_value) is not None
    assert store.rtl_alt_m() == pytest.approx(182.88)
