"""Transfer reconstruction from message sequences (pure; synthetic conversations)."""

from __future__ import annotations

import pytest

from gcs_planner.errors import ConfigError
from gcs_planner.mission.items import MissionItem, MissionType
from gcs_planner.replay.transfers import (
    MissionMessage,
    TransferEnd,
    reconstruct_transfers,
)
from gcs_planner.replay.transfers import MissionMsgKind as K
from gcs_planner.replay.transfers import TransferDirection as D

GCS, VEH = (255, 190), (1, 1)


def _m(t, kind, src, dst, **kw):
    return MissionMessage(t, kind, src[0], src[1], dst[0], dst[1], **kw)


def _item(seq, mission_type=MissionType.MISSION, command=16):
    return MissionItem(seq=seq, frame=0 if seq == 0 else 3, command=command,
                       x=415000000 + seq, y=-876000000 - seq, z=10.0 + seq,
                       mission_type=mission_type)


def _upload(t0, n, *, mtype=0, req=K.REQUEST_INT, result=0, dup_req=(), lost_count=0):
    out = [_m(t0, K.COUNT, GCS, VEH, count=n, mission_type=mtype)]
    t = t0
    for _ in range(lost_count):
        t += 1.5
        out.append(_m(t, K.COUNT, GCS, VEH, count=n, mission_type=mtype))
    for s in range(n):
        for _ in range(1 + (s in dup_req)):
            t += 0.01
            out.append(_m(t, req, VEH, GCS, seq=s, mission_type=mtype))
            t += 0.01
            out.append(_m(t, K.ITEM_INT, GCS, VEH, seq=s, mission_type=mtype,
                          item=_item(s, MissionType(mtype))))
    out.append(_m(t + 0.01, K.ACK, VEH, GCS, result=result, mission_type=mtype))
    return out


def _download(t0, n, *, legacy=False, ack=True):
    out = [_m(t0, K.REQUEST_LIST, GCS, VEH), _m(t0 + 0.01, K.COUNT, VEH, GCS, count=n)]
    t = t0 + 0.01
    for s in range(n):
        out.append(_m(t + 0.01, K.REQUEST if legacy else K.REQUEST_INT, GCS, VEH, seq=s))
        out.append(_m(t + 0.02, K.ITEM if legacy else K.ITEM_INT, VEH, GCS, seq=s,
                      item=_item(s)))
        t += 0.02
    if ack:
        out.append(_m(t + 0.01, K.ACK, GCS, VEH, result=0))
    return out


def test_upload_then_download_with_roles_from_the_messages() -> None:
    msgs = _upload(10.0, 5) + _download(20.0, 5)
    up, down = reconstruct_transfers(msgs, ardupilot_systems={1})
    assert up.direction is D.UPLOAD and down.direction is D.DOWNLOAD
    for t in (up, down):
        assert (t.vehicle_system, t.gcs_system) == (1, 255)
        assert t.count == 5 and t.complete and t.accepted and t.retries == 0
        assert t.home_at_seq0 and t.home is not None
        assert t.ended_by is TransferEnd.ACK
    assert up.start_s == 10.0 and up.duration_s == pytest.approx(0.11)
    assert dict(up.request_messages) == {"MISSION_REQUEST_INT": 5}


def test_retries_are_duplicate_requests() -> None:
    msgs = _upload(0.0, 4, dup_req={1, 3}, lost_count=2)
    (t,) = reconstruct_transfers(msgs)
    assert t.retries == 2 + 2  # two re-sent MISSION_COUNTs, two repeated requests
    assert t.duplicate_items == 2 and t.complete


def test_rejected_upload_keeps_the_result_code() -> None:
    msgs = _upload(0.0, 3, result=13)[:-1] + [_m(0.2, K.ACK, VEH, GCS, result=4)]
    (t,) = reconstruct_transfers(msgs)
    assert t.result == 4 and t.result_name == "NO_SPACE"
    assert t.complete and not t.accepted


def test_fence_and_rally_are_separate_conversations() -> None:
    msgs = _upload(0.0, 2, mtype=1) + _upload(0.001, 3, mtype=2)
    msgs.sort(key=lambda m: m.t_s)
    ts = reconstruct_transfers(msgs)
    assert sorted((t.mission_type_name, t.count) for t in ts) == [("FENCE", 2), ("RALLY", 3)]
    assert all(t.accepted for t in ts)


def test_vehicle_side_only_download_is_inferred_and_legacy_items_counted() -> None:
    only_vehicle = [m for m in _download(5.0, 4, legacy=True, ack=False) if m.src_system == 1]
    (t,) = reconstruct_transfers(only_vehicle, vehicle_systems={1})
    assert t.direction is D.DOWNLOAD and t.inferred
    assert t.count == 4 and t.complete and t.item_encoding == "MISSION_ITEM"
    assert t.ended_by is TransferEnd.COMPLETE_NO_ACK and t.accepted


def test_items_without_count_start_an_inferred_partial_transfer() -> None:
    msgs = [_m(1.0 + 0.01 * s, K.ITEM, VEH, GCS, seq=s, item=_item(s)) for s in range(3)]
    msgs += [_m(9.0 + 0.01 * s, K.ITEM, VEH, GCS, seq=s, item=_item(s)) for s in range(3)]
    a, b = reconstruct_transfers(msgs, vehicle_systems={1}, idle_timeout_s=3.0)
    assert a.count is None and len(a.items) == 3 and not a.complete
    assert a.ended_by is TransferEnd.TIMEOUT and b.ended_by is TransferEnd.END_OF_LOG
    assert b.start_s == 9.0


def test_stalled_upload_times_out_and_the_next_supersedes() -> None:
    msgs = _upload(0.0, 5)[:4] + _upload(20.0, 2)
    a, b = reconstruct_transfers(msgs)
    assert a.ended_by is TransferEnd.TIMEOUT and not a.complete and a.missing_seqs == (1, 2, 3, 4)
    assert b.accepted and b.count == 2


def test_clear_all_and_zero_count_upload() -> None:
    msgs = [_m(0.0, K.CLEAR_ALL, GCS, VEH), _m(0.01, K.ACK, VEH, GCS, result=0),
            _m(1.0, K.COUNT, GCS, VEH, count=0), _m(1.01, K.ACK, VEH, GCS, result=0)]
    c, z = reconstruct_transfers(msgs)
    assert c.direction is D.CLEAR and c.complete and c.accepted
    assert z.direction is D.UPLOAD and z.count == 0 and z.complete and z.accepted


def test_repeated_request_list_is_a_retry() -> None:
    msgs = [_m(0.0, K.REQUEST_LIST, GCS, VEH), _m(1.5, K.REQUEST_LIST, GCS, VEH)]
    msgs += _download(1.5, 2)[1:]
    (t,) = reconstruct_transfers(msgs)
    assert t.retries == 1 and t.complete and t.start_s == 0.0


def test_invalid_items_are_counted_not_fatal() -> None:
    msgs = _upload(0.0, 2)
    msgs[2] = _m(msgs[2].t_s, K.ITEM_INT, GCS, VEH, seq=0, item=None)
    (t,) = reconstruct_transfers(msgs)
    assert t.invalid_items == 1 and t.missing_seqs == (0,) and not t.complete


def test_message_validation() -> None:
    with pytest.raises(ConfigError, match="seq"):
        MissionMessage(0.0, K.REQUEST_INT, 1, 1, 255, 190)
    with pytest.raises(ConfigError, match="idle_timeout_s"):
        reconstruct_transfers([], idle_timeout_s=0)
