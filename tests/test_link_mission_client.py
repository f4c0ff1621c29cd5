"""Mission protocol client against a scripted vehicle on the in-memory transport (deterministic,
fake clock: no test here waits in real time)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs_planner.errors import LinkError, UploadRejected
from gcs_planner.link.dialect import MISSION_RESULTS, mavlink
from gcs_planner.link.fake_vehicle import ScriptedVehicle
from gcs_planner.link.firmware_rules import rules_for
from gcs_planner.link.memory import FakeClock, MemoryTransport
from gcs_planner.link.mission_client import (
    ItemMismatch,
    MissionClient,
    ReadbackMismatch,
    compare_items,
)
from gcs_planner.mission.items import (
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionType,
    VehicleKind,
)


def mission_items(n: int = 6) -> tuple[MissionItem, ...]:
    items = [MissionItem(0, MavFrame.GLOBAL_INT, MavCmd.NAV_WAYPOINT, current=1,
                         x=418_800_000, y=-876_300_000, z=180.0)]
    items.append(MissionItem(1, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_TAKEOFF,
                             param1=15.0, x=418_800_100, y=-876_300_100, z=183.0))
    for seq in range(2, n):
        items.append(MissionItem(seq, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_WAYPOINT,
                                 param2=12.5, x=418_800_000 + 1234 * seq,
                                 y=-876_300_000 - 987 * seq, z=183.0 + 0.1 * seq))
    return tuple(items)


def fence_items() -> tuple[MissionItem, ...]:
    pts = [(418_800_000, -876_300_000), (418_810_000, -876_300_000), (418_810_000, -876_290_000)]
    return tuple(
        MissionItem(i, MavFrame.GLOBAL_INT, MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                    param1=float(len(pts)), x=x, y=y, mission_type=MissionType.FENCE)
        for i, (x, y) in enumerate(pts)
    )


@pytest.fixture()
def link():
    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    return clock, gcs, veh


def test_happy_path_upload_download_verified(link):
    clock, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    client = MissionClient(gcs, target_system=1)
    seen = []
    items = mission_items()
    result = client.upload_verified(items, progress=lambda k, n: seen.append((k, n)))
    assert result.verified
    assert result.count == len(items)
    assert seen == [(k, len(items)) for k in range(1, len(items) + 1)]
    assert [i.x for i in vehicle.mission] == [i.x for i in items]
    assert result.readback is not None and len(result.readback) == len(items)
    assert result.retries == 0 and result.duplicate_requests == 0
    # every item went once as MISSION_ITEM_INT
    sent_items = [m for m in gcs.sent if m.get_type() == "MISSION_ITEM_INT"]
    assert [m.seq for m in sent_items] == list(range(len(items)))
    assert clock.monotonic() < 0.01  # no timeout was needed


@pytest.mark.parametrize("mtype", [MissionType.FENCE, MissionType.RALLY])
def test_fence_and_rally_types_are_stored_separately(link, mtype):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    client = MissionClient(gcs, 1)
    client.upload(mission_items(3))
    first = len(gcs.sent)
    if mtype is MissionType.FENCE:
        items = fence_items()
    else:
        items = tuple(MissionItem(i, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_RALLY_POINT,
                                  x=418_800_000 + i, y=-876_300_000, z=50.0,
                                  mission_type=MissionType.RALLY) for i in range(2))
    result = client.upload_verified(items)
    assert result.verified and result.mission_type is mtype
    assert len(vehicle.stores[mtype]) == len(items)
    assert len(vehicle.mission) == 3
    assert all(int(m.mission_type) == int(mtype) for m in gcs.sent[first:]
               if m.get_type() in ("MISSION_COUNT", "MISSION_ITEM_INT"))


@pytest.mark.parametrize("code", sorted(c for c in MISSION_RESULTS if c != 0))
def test_each_ack_error_code_is_reported(link, code):
    _, gcs, veh = link
    ScriptedVehicle(veh, reject={MissionType.MISSION: (code, 3)})
    client = MissionClient(gcs, 1)
    with pytest.raises(UploadRejected) as info:
        client.upload(mission_items())
    err = info.value
    assert err.result_code == code
    assert err.result_name == MISSION_RESULTS[code][0]
    assert err.item_index == 3
    assert MISSION_RESULTS[code][0] in str(err) and "item 3" in str(err)


def test_rejection_right_after_count_has_no_item_index(link):
    _, gcs, veh = link
    ScriptedVehicle(veh, reject={MissionType.MISSION: (mavlink.MAV_MISSION_NO_SPACE, None)})
    with pytest.raises(UploadRejected) as info:
        MissionClient(gcs, 1).upload(mission_items())
    assert info.value.result_name == "MAV_MISSION_NO_SPACE"
    assert info.value.item_index is None


def test_lost_mission_count_is_resent(link):
    clock, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    gcs.faults.drop(lambda m: m.get_type() == "MISSION_COUNT", times=2)
    result = MissionClient(gcs, 1).upload_verified(mission_items())
    assert result.verified and result.retries == 2
    assert sum(m.get_type() == "MISSION_COUNT" for m in gcs.sent) == 3
    assert len(vehicle.mission) == 6
    assert clock.monotonic() == pytest.approx(3.0)


def test_lost_requests_recover(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq in (0, 4), times=2)
    result = MissionClient(gcs, 1).upload_verified(mission_items())
    assert result.verified
    assert [i.seq for i in vehicle.mission] == list(range(6))


def test_lost_items_recover(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    gcs.faults.drop(lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq in (2, 5), times=2)
    result = MissionClient(gcs, 1).upload_verified(mission_items())
    assert result.verified
    assert vehicle.mission == tuple(replace(i, current=i.current) for i in vehicle.mission)
    assert [i.x for i in vehicle.mission] == [i.x for i in mission_items()]


def test_lost_final_ack_recovers_by_resending_last_item(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_ACK", times=1)
    result = MissionClient(gcs, 1).upload(mission_items())
    assert result.count == 6 and result.retries == 1
    assert len(vehicle.mission) == 6


def test_duplicated_requests_answered_each_but_not_progress(link):
    _, gcs, veh = link
    ScriptedVehicle(veh)
    veh.faults.duplicate(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq in (1, 3),
                         times=None)
    seen = []
    result = MissionClient(gcs, 1).upload_verified(mission_items(),
                                                  progress=lambda k, n: seen.append(k))
    assert result.verified
    assert result.duplicate_requests == 2
    items_sent = [m.seq for m in gcs.sent if m.get_type() == "MISSION_ITEM_INT"]
    assert items_sent.count(1) == 2 and items_sent.count(3) == 2
    assert seen == [1, 2, 3, 4, 5, 6]  # duplicates are not progress


def test_out_of_order_requests(link):
    clock, gcs, veh = link
    vehicle = ScriptedVehicle(veh, request_timeout_s=0.2)
    # 50 ms latency on every vehicle message; its request for 2 is held 0.3 s longer, so its
    # re-request overtakes it and the stale request arrives after the one for 3
    veh.faults.delay(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq == 2,
                     delay_s=0.3, times=1)
    veh.faults.delay(lambda m: True, delay_s=0.05, times=None)
    result = MissionClient(gcs, 1).upload_verified(mission_items())
    assert result.verified
    assert [i.seq for i in vehicle.mission] == list(range(6))
    assert result.duplicate_requests == 1
    answered = [m.seq for m in gcs.sent if m.get_type() == "MISSION_ITEM_INT"]
    assert answered == [0, 1, 2, 3, 2, 4, 5]


def test_scripted_out_of_order_requests_are_each_answered(link):
    """A vehicle asking 0, 2, 1, 3 (out of order) gets exactly the items it asks for."""
    _, gcs, veh = link
    mav = veh.mav
    order = iter([0, 2, 1, 3])
    got = []

    def handler(msg):
        if msg.get_type() == "MISSION_COUNT" or msg.get_type() == "MISSION_ITEM_INT":
            if msg.get_type() == "MISSION_ITEM_INT":
                got.append(msg.seq)
            seq = next(order, None)
            if seq is None:
                veh.send(mav.mission_ack_encode(255, 190, 0, 0))
            else:
                veh.send(mav.mission_request_int_encode(255, 190, seq, 0))

    veh.handler = handler
    result = MissionClient(gcs, 1).upload(mission_items(4))
    assert got == [0, 2, 1, 3] and result.count == 4


def test_vehicle_never_answers_gives_clean_link_error(link):
    clock, gcs, veh = link
    vehicle = ScriptedVehicle(veh, silent=True)
    seen = []
    client = MissionClient(gcs, 1, timeout_s=1.5, retries=5)
    with pytest.raises(LinkError) as info:
        client.upload(mission_items(), progress=lambda k, n: seen.append(k))
    assert not isinstance(info.value, UploadRejected)
    assert "nothing was uploaded" in str(info.value)
    assert seen == [] and vehicle.mission == ()
    assert sum(m.get_type() == "MISSION_COUNT" for m in gcs.sent) == 6  # 1 + 5 retries
    assert clock.monotonic() == pytest.approx(9.0)


def test_vehicle_that_stops_mid_upload_fails_without_reporting_upload(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq >= 3, times=None)
    with pytest.raises(LinkError, match="3/6 items sent"):
        MissionClient(gcs, 1, retries=3).upload(mission_items())
    assert vehicle.mission == ()


def test_configurable_timeout_and_retries(link):
    clock, gcs, veh = link
    ScriptedVehicle(veh, silent=True)
    with pytest.raises(LinkError):
        MissionClient(gcs, 1, timeout_s=0.5, retries=2).download()
    assert clock.monotonic() == pytest.approx(1.5)
    assert sum(m.get_type() == "MISSION_REQUEST_LIST" for m in gcs.sent) == 3


def test_readback_mismatch_detected(link):
    _, gcs, veh = link
    ScriptedVehicle(veh, readback_edit=lambda i: replace(i, x=i.x + 50) if i.seq == 4 else i)
    with pytest.raises(ReadbackMismatch) as info:
        MissionClient(gcs, 1).upload_verified(mission_items())
    mism = info.value.mismatches
    assert [(m.seq, m.field) for m in mism] == [(4, "x")]
    assert "item 4 x" in str(info.value)


def test_readback_within_tolerance_and_ardupilot_home_rewrite(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh, home_rewrite=(418_000_000, -875_000_000, 171.0),
                              storage=rules_for(Firmware.ARDUPILOT, VehicleKind.COPTER),
                              readback_edit=lambda i: replace(i, y=i.y + 1) if i.seq == 2 else i)
    client = MissionClient(gcs, 1, firmware=Firmware.ARDUPILOT, vehicle=VehicleKind.COPTER)
    result = client.upload_verified(mission_items())
    assert result.verified
    assert any("param2" in n and "not kept by Copter" in n for n in result.notes)
    # without the ArduPilot rules the rewritten home (and the dropped params) are mismatches
    vehicle.storage = None
    with pytest.raises(ReadbackMismatch) as info:
        MissionClient(gcs, 1).upload_verified(mission_items())
    assert {m.seq for m in info.value.mismatches} == {0}


def test_compare_items_float_tolerance():
    a = mission_items(3)
    b = tuple(replace(i, z=i.z * (1 + 5e-6)) for i in a)
    assert compare_items(a, b) == []
    c = tuple(replace(i, z=i.z * (1 + 5e-5)) for i in a)
    assert {m.field for m in compare_items(a, c)} == {"z"}
    assert compare_items(a, a[:2]) == [ItemMismatch(-1, "count", 3, 2)]
    d = tuple(replace(i, frame=3) if i.frame == 6 else i for i in a)
    assert compare_items(a, d) == []  # same datum


def test_legacy_mission_request_and_legacy_item_download(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh, legacy_requests=True, legacy_items=True)
    result = MissionClient(gcs, 1).upload_verified(mission_items())
    assert result.verified and result.legacy_requests
    assert len(vehicle.mission) == 6
    assert any(m.get_type() == "MISSION_REQUEST" for m in veh.sent)
    assert any(m.get_type() == "MISSION_ITEM" for m in veh.sent)


def test_replies_from_other_systems_are_ignored(link):
    _, gcs, veh = link
    ScriptedVehicle(veh)
    # an impostor (system 7) injects an ACK and a bogus request towards the GCS
    impostor = MemoryTransport("memory:impostor", gcs.clock, 7, 1)
    impostor.peer = gcs
    orig_handler = veh.handler

    def handler(msg):
        if msg.get_type() == "MISSION_COUNT":
            impostor.send(impostor.mav.mission_ack_encode(255, 190, 1, 0))
            impostor.send(impostor.mav.mission_request_int_encode(255, 190, 5, 0))
        orig_handler(msg)

    veh.handler = handler
    result = MissionClient(gcs, 1).upload_verified(mission_items())
    assert result.verified and result.duplicate_requests == 0


def test_replies_addressed_to_another_gcs_are_ignored(link):
    _, gcs, veh = link
    ScriptedVehicle(veh)
    orig_handler = veh.handler

    def handler(msg):
        if msg.get_type() == "MISSION_COUNT":
            veh.send(veh.mav.mission_ack_encode(254, 190, mavlink.MAV_MISSION_DENIED, 0))
        orig_handler(msg)

    veh.handler = handler
    assert MissionClient(gcs, 1).upload(mission_items()).count == 6


def test_empty_upload_and_clear_all_and_set_current(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    client = MissionClient(gcs, 1)
    client.upload(mission_items())
    client.set_current(3)
    assert vehicle.current_seq == 3
    client.set_current(2, use_command=True)
    assert vehicle.current_seq == 2
    client.clear_all()
    assert vehicle.mission == ()
    assert client.download() == ()
    assert client.upload(()).count == 0


def test_download_survives_lost_items(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    client = MissionClient(gcs, 1)
    client.upload(mission_items())
    veh.faults.drop(lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == 2, times=2)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_COUNT", times=1)
    got = client.download()
    assert [i.x for i in got] == [i.x for i in vehicle.mission]
    assert gcs.sent[-1].get_type() == "MISSION_ACK"


def test_mismatched_items_are_refused_before_sending(link):
    _, gcs, veh = link
    ScriptedVehicle(veh)
    items = mission_items(3)
    bad = (items[0], items[2].with_seq(5))
    with pytest.raises(Exception, match="seq is 5"):
        MissionClient(gcs, 1).upload(bad)
    assert gcs.sent == []


def test_download_ended_by_vehicle_nack_is_a_link_error(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    client = MissionClient(gcs, 1)
    client.upload(mission_items())
    vehicle.stores[MissionType.MISSION] = vehicle.mission[:3]  # shrinks under our feet

    def handler(msg, orig=veh.handler):
        if msg.get_type() == "MISSION_REQUEST_LIST":
            veh.send(veh.mav.mission_count_encode(255, 190, 6, 0))
            return
        orig(msg)

    veh.handler = handler
    with pytest.raises(LinkError, match="item 3/6.*MAV_MISSION_INVALID_SEQUENCE"):
        client.download()
