"""ReplayTransport on real third-party recordings in ../shared/mavlink_logs: the mission client
uploading to a recorded ArduPilot (autotest Rover, legacy MISSION_REQUEST) and to a recorded
MAVSDK autopilot, and drift detection when the client behaves unlike the recorded GCS."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_planner.errors import ConfigError, LinkError
from gcs_planner.link.memory import FakeClock
from gcs_planner.link.mission_client import MissionClient
from gcs_planner.link.replay import ReplayTransport, compare_messages, load_session
from gcs_planner.link.transport import Transport
from gcs_planner.replay.transfers import TransferDirection

ROVER = "ArduPilot_UAVLogViewer/pr437_flight_logs.tlog"
MAVSDK = "local_peer_sessions/mavproxy_gcs_vs_mavsdk_autopilot.tlog"


@pytest.fixture(scope="module")
def logs(shared_dir: Path) -> Path:
    return shared_dir / "mavlink_logs"


@pytest.fixture(scope="module")
def rover_uploads(logs: Path):
    return [load_session(logs / ROVER, occurrence=k) for k in (0, 1)]


def test_is_a_transport(rover_uploads) -> None:
    t = ReplayTransport(rover_uploads[0])
    assert isinstance(t, Transport)
    assert t.endpoint == "replay:pr437_flight_logs.tlog"
    assert (t.mav.srcSystem, t.mav.srcComponent) == (250, 250)  # the recorded GCS ids


@pytest.mark.parametrize("k,count", [(0, 4), (1, 19)])
def test_upload_to_recorded_ardupilot_with_legacy_requests(rover_uploads, k, count) -> None:
    session = rover_uploads[k]
    assert len(session.items) == count
    assert {m.name for m in session.vehicle_messages} == {"MISSION_REQUEST", "MISSION_ACK"}
    transport = ReplayTransport(session)
    client = MissionClient(transport, session.vehicle_system, session.vehicle_component)
    # the autotest harness sends items exactly as stored (no current-flag normalisation)
    result = client.upload(session.items, normalize_current=False)
    transport.assert_replayed()
    assert result.count == count and result.legacy_requests and result.retries == 0
    sent = [m for m in transport.sent if m.get_type() == "MISSION_ITEM_INT"]
    assert [m.seq for m in sent] == list(range(count))


def test_default_current_normalisation_is_seen_as_drift(rover_uploads) -> None:
    session = rover_uploads[0]
    transport = ReplayTransport(session)
    with pytest.raises(LinkError):
        MissionClient(transport, 1, 1, timeout_s=0.2, retries=1).upload(session.items)
    (d,) = transport.divergences
    assert "current: recorded 0, sent 1" in d.differences
    # the same run is accepted when the field is declared irrelevant
    relaxed = ReplayTransport(session, ignore_fields=("current",))
    MissionClient(relaxed, 1, 1).upload(session.items)
    relaxed.assert_replayed()


def test_download_from_recorded_ardupilot_ends_with_our_ack(logs: Path) -> None:
    session = load_session(logs / ROVER, direction=TransferDirection.DOWNLOAD, occurrence=1)
    transport = ReplayTransport(session)
    items = MissionClient(transport, 1, 1).download()
    assert items == session.items and len(items) == 19
    # the recorded harness never ACKed its download; our client does (as the protocol says):
    (d,) = transport.divergences
    assert d.got.startswith("MISSION_ACK") and "recording ended" in d.expected
    assert transport.finished


def test_upload_to_recorded_mavsdk_autopilot(logs: Path) -> None:
    session = load_session(logs / MAVSDK)
    assert (session.gcs_system, session.gcs_component) == (255, 230)
    transport = ReplayTransport(session, clock=FakeClock(100.0))
    result = MissionClient(transport, 1, 1).upload(session.items)
    transport.assert_replayed()
    assert result.count == 6 and not result.legacy_requests


def test_pipelined_recorded_download_is_a_divergence(logs: Path) -> None:
    # MAVProxy requested items 0..4 back to back; our client asks one at a time
    session = load_session(logs / MAVSDK, direction=TransferDirection.DOWNLOAD)
    transport = ReplayTransport(session)
    with pytest.raises(LinkError):
        MissionClient(transport, 1, 1, timeout_s=0.5, retries=2).download()
    d = transport.divergences[0]
    assert "seq: recorded 1, sent 0" in d.differences
    with pytest.raises(LinkError, match="drifted"):
        transport.assert_replayed()


def test_non_mission_messages_are_ignored_and_silence_times_out(rover_uploads) -> None:
    transport = ReplayTransport(rover_uploads[0])
    transport.send(transport.mav.heartbeat_encode(6, 8, 0, 0, 4))
    assert transport.ignored == 1
    t0 = transport.clock.monotonic()
    assert transport.recv(0.7) is None  # the recorded vehicle waits for MISSION_COUNT
    assert transport.clock.monotonic() - t0 == pytest.approx(0.7)
    with pytest.raises(LinkError, match="not replayed"):
        transport.assert_replayed()


def test_compare_messages_and_bad_arguments(rover_uploads) -> None:
    rec = rover_uploads[0].gcs_messages[0].message
    assert compare_messages(rec, rec) == ()
    other = rover_uploads[1].gcs_messages[0].message  # MISSION_COUNT 19 instead of 4
    assert compare_messages(rec, other) == ("count: recorded 4, sent 19",)
    with pytest.raises(ConfigError):
        ReplayTransport(rover_uploads[0], time_scale=-1)
    t = ReplayTransport(rover_uploads[0])
    t.close()
    with pytest.raises(LinkError):
        t.send(rec)
