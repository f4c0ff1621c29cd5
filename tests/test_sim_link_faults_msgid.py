"""The sim link's deterministic message-type filter (``--drop-in-msg``)."""

from __future__ import annotations

import argparse

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.cli import _msgids
from sim.link import LinkFaults, _Direction, packet_msgid


def _packet(msg) -> bytes:
    return msg.pack(mav.MAVLink(None, srcSystem=255, srcComponent=190))


def test_packet_msgid_reads_both_wire_versions():
    hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    sp = mav.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, 0b110111111000, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert packet_msgid(_packet(sp)) == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED == 84
    assert packet_msgid(_packet(hb)) == 0
    v1 = bytes([0xFE, 9, 0, 255, 190, 0]) + bytes(11)  # a MAVLink 1 HEARTBEAT's layout
    assert packet_msgid(v1) == 0 and packet_msgid(v1[:5] + bytes([84]) + v1[6:]) == 84
    assert packet_msgid(b"\x00garbage") is None and packet_msgid(b"") is None


def test_drop_msgids_loses_only_those_messages():
    ids = _msgids("set_position_target_local_ned, SET_POSITION_TARGET_GLOBAL_INT")
    assert ids == {84, 86}
    d = _Direction(LinkFaults(drop_msgids=ids), seed=0)
    sp = _packet(mav.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, 0b110111111000, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0))
    hb = _packet(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    for p in (sp, hb, sp, hb):
        d.push(0.0, p)
    assert d.due(0.0) == [hb, hb] and d.dropped == 2


def test_unknown_message_name_is_an_argument_error():
    with pytest.raises(argparse.ArgumentTypeError, match="NOT_A_MESSAGE"):
        _msgids("HEARTBEAT,NOT_A_MESSAGE")
