"""Issue 18: every upload has a stated outcome (in-memory vehicle, fake clock).

A lost final MISSION_ACK is resolved by reading back; a vehicle that rebooted mid-upload gets
the transfer restarted with MISSION_COUNT; items are never sent unasked mid-transfer."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs_planner.errors import LinkError
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.fake_vehicle import ScriptedVehicle
from gcs_planner.link.memory import FakeClock, MemoryTransport
from gcs_planner.link.mission_client import MissionClient, UploadUncertain
from gcs_planner.mission.items import MavCmd, MavFrame, MissionItem


def items(n: int = 8) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(s, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_WAYPOINT,
                             current=1 if s == 0 else 0, x=418_800_000 + 1000 * s,
                             y=-876_300_000, z=60.0) for s in range(n))


@pytest.fixture()
def link():
    clock = FakeClock()
    gcs, veh = MemoryTransport.pair(clock)
    return clock, gcs, veh


def test_lost_final_ack_is_resolved_by_reading_back(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_ACK", times=None)  # every ACK lost
    result = MissionClient(gcs, 1).upload(items())
    assert result.verified and result.readback is not None
    assert any("final MISSION_ACK was lost" in n for n in result.notes)
    assert len(vehicle.mission) == 8
    verified = MissionClient(gcs, 1).upload_verified(items())
    assert verified.verified


def test_lost_final_ack_and_a_different_mission_on_board_is_reported(link):
    _, gcs, veh = link
    ScriptedVehicle(veh, readback_edit=lambda i: replace(i, z=99.0) if i.seq == 5 else i)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_ACK", times=None)
    with pytest.raises(UploadUncertain) as info:
        MissionClient(gcs, 1).upload(items())
    text = str(info.value)
    assert "no MISSION_ACK" in text and "holds 8 items that differ" in text
    assert "nothing was uploaded" not in text
    assert info.value.readback is not None and len(info.value.readback) == 8


def test_vehicle_gone_after_the_last_item_says_the_outcome_is_unknown(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    last = len(items()) - 1
    gone = []

    def handler(msg, inner=veh.handler):
        if gone:
            return
        inner(msg)
        if msg.get_type() == "MISSION_ITEM_INT" and msg.seq == last:
            gone.append(True)  # stored, then fell silent before its ACK went out

    veh.faults.drop(lambda m: m.get_type() == "MISSION_ACK", times=1)
    veh.handler = handler
    with pytest.raises(UploadUncertain, match="read-back failed too.*unknown"):
        MissionClient(gcs, 1).upload(items())
    assert len(vehicle.mission) == 8


def _reboot_after(vehicle: ScriptedVehicle, veh, gcs, clock, seq: int, duration_s: float):
    """When item ``seq`` arrives, the vehicle reboots: it forgets the transfer and is deaf and
    mute for ``duration_s``."""
    until = []
    inner = veh.handler

    def down() -> bool:
        return bool(until) and clock.monotonic() < until[0]

    def handler(msg):
        if down():
            return
        inner(msg)
        if not until and msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq:
            until.append(clock.monotonic() + duration_s)
            vehicle._upload = None  # its transfer state is gone with the reboot

    veh.handler = handler
    veh.faults.drop(lambda m: down(), times=None)
    return until


@pytest.mark.parametrize("reboot_s", [0.5, 2.0, 4.0])
def test_upload_survives_a_reboot_mid_transfer(link, reboot_s):
    clock, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    _reboot_after(vehicle, veh, gcs, clock, 3, reboot_s)
    result = MissionClient(gcs, 1).upload_verified(items())
    assert result.verified
    assert [i.x for i in vehicle.mission] == [i.x for i in items()]
    assert sum("restarted with MISSION_COUNT" in n for n in result.notes) == 1
    counts = [m for m in gcs.sent if m.get_type() == "MISSION_COUNT"]
    assert len(counts) >= 2  # the first, the restart (re-sent while the vehicle is still down)
    # within the spec's retry window (5 x 1.5 s) after the reboot ended
    assert clock.monotonic() < reboot_s + 7.5


def test_items_are_never_sent_unasked_mid_transfer(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq in (2, 5), times=2)
    asked = []
    veh.faults.delay(lambda m: asked.append(m.seq) if m.get_type() == "MISSION_REQUEST_INT"
                     else False, delay_s=0.0, times=None)
    result = MissionClient(gcs, 1).upload_verified(items())
    assert result.verified and len(vehicle.mission) == 8
    sent = [m.seq for m in gcs.sent if m.get_type() == "MISSION_ITEM_INT"]
    delivered_requests = [s for s in asked]
    # every item sent answers a request the vehicle made (the lost ones were re-requested)
    assert sorted(set(sent)) == list(range(8))
    assert len(sent) <= len(delivered_requests)


def test_a_cancelled_transfer_is_restarted(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    cancelled = []
    inner = veh.handler

    def handler(msg):
        if not cancelled and msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 4:
            cancelled.append(True)
            vehicle._upload = None
            veh.send(veh.mav.mission_ack_encode(255, 190, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                                                0))
            return
        inner(msg)

    veh.handler = handler
    result = MissionClient(gcs, 1).upload_verified(items())
    assert result.verified and any("cancelled" in n for n in result.notes)


def test_a_vehicle_that_keeps_going_silent_gives_up_without_claiming_nothing(link):
    _, gcs, veh = link
    ScriptedVehicle(veh)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq >= 3, times=None)
    with pytest.raises(LinkError) as info:
        MissionClient(gcs, 1, retries=3).upload(items())
    text = str(info.value)
    assert "3/8 items sent" in text and "did not receive the whole mission" in text
    assert "nothing was uploaded" not in text


def test_a_vehicle_that_keeps_re_requesting_is_followed_past_our_retry_count(link):
    """Our item 3 is lost four times in a row; the vehicle re-requests it every 1.5 s.  Its
    re-requests keep the transfer alive although they outlast our 4 x 0.5 s of retries (a
    duplicate request is not progress, but it is a live vehicle asking)."""
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh, request_timeout_s=1.5, request_retries=5)
    gcs.faults.drop(lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == 3, times=4)
    result = MissionClient(gcs, 1, timeout_s=0.5, retries=3).upload(items())
    assert result.duplicate_requests >= 4
    assert not any("restarted" in n for n in result.notes)
    assert len(vehicle.mission) == 8 and tuple(vehicle.mission) == items()


def test_a_vehicle_waiting_for_its_re_request_is_not_restarted_by_a_short_timeout(link):
    """With a 0.5 s timeout, one lost request of the vehicle's (it re-requests after 1.5 s) is
    no reason to restart the transfer: silence is measured in seconds (``silence_s``)."""
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh, request_timeout_s=1.5, request_retries=5)
    veh.faults.drop(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq == 2, times=1)
    client = MissionClient(gcs, 1, timeout_s=0.5, retries=10)
    assert client.silence_s >= 3.0
    result = client.upload(items())
    assert not any("restarted" in n for n in result.notes), result.notes
    assert len(vehicle.mission) == 8


def _ends_download_at(veh, seq: int, times: int | None):
    """The vehicle stops answering requests for item ``seq`` of a download (as MAVSDK's server
    does once its own transfer timed out) until it gets a new MISSION_REQUEST_LIST; ``times``
    such transfers (None: every one)."""
    state = {"dead": False, "left": times}

    def handler(msg, inner=veh.handler):
        kind = msg.get_type()
        if kind == "MISSION_REQUEST_LIST":
            state["dead"] = False
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and int(msg.seq) == seq \
                and not state["dead"] and state["left"] != 0:
            state["dead"] = True
            state["left"] = None if state["left"] is None else state["left"] - 1
        if state["dead"] and kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return
        inner(msg)

    veh.handler = handler


def test_a_download_the_vehicle_ended_silently_is_restarted_from_the_missing_item(link):
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    MissionClient(gcs, 1).upload(items())
    requested: list[int] = []
    _ends_download_at(veh, 5, times=2)

    def count(msg, inner=veh.handler):
        if msg.get_type() == "MISSION_REQUEST_INT":
            requested.append(int(msg.seq))
        inner(msg)

    veh.handler = count
    got = MissionClient(gcs, 1, timeout_s=0.5, retries=2).download()
    assert got == vehicle.mission
    # items 0-4 were asked for once: each restart asked from item 5 on
    assert [requested.count(s) for s in range(5)] == [1] * 5
    assert requested.count(5) > 2


def test_a_download_ended_silently_every_time_fails_after_the_restarts(link):
    _, gcs, veh = link
    ScriptedVehicle(veh)
    MissionClient(gcs, 1).upload(items())
    _ends_download_at(veh, 3, times=None)
    with pytest.raises(LinkError, match="no MISSION_ITEM_INT 3/8"):
        MissionClient(gcs, 1, timeout_s=0.5, retries=2).download()


def test_an_upload_the_vehicle_abandoned_is_uploaded_again(link):
    """The vehicle drops the whole first transfer at its last item (no ACK, nothing stored, as
    PX4 does when its re-requests run out): the read-back shows nothing was stored, so a new
    upload is safe and is made; the second one takes effect."""
    _, gcs, veh = link
    vehicle = ScriptedVehicle(veh)
    last = len(items()) - 1
    state = {"transfers": 0}

    def handler(msg, inner=veh.handler):
        if msg.get_type() == "MISSION_COUNT":
            state["transfers"] += 1
        if state["transfers"] == 1 and msg.get_type() == "MISSION_ITEM_INT" \
                and msg.seq == last:
            return  # the first transfer's last item never arrives, and the vehicle gives up
        inner(msg)

    veh.handler = handler
    result = MissionClient(gcs, 1, timeout_s=0.5, retries=2).upload(items())
    assert state["transfers"] >= 2
    assert vehicle.mission == items()
    assert result.count == 8
