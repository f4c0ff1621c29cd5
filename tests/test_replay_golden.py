"""Golden replays: the mission client against recorded SITL vehicles (ArduPilot and PX4
flavours, and a lossy ArduPilot link). The vehicle side of each recording is played back to the
client in the recorded order and timing; the test fails when the client's behaviour drifts from
the recording. Regenerate the goldens with ``.venv/bin/python tests/replay_fixtures/record.py``.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from replay_fixtures.record import CLIENT_RETRIES, CLIENT_TIMEOUT_S, SESSIONS, fixture_mission

from gcs_planner.errors import LinkError
from gcs_planner.link.mission_client import MissionClient
from gcs_planner.link.replay import ReplayTransport, load_session
from gcs_planner.replay.transfers import TransferDirection

FIXTURES = Path(__file__).resolve().parent / "replay_fixtures"


def _summary(name: str) -> dict:
    return json.loads((FIXTURES / f"{name}.json").read_text())


def _client(transport: ReplayTransport, summary: dict | None = None) -> MissionClient:
    """The recording's client (with the recorded vehicle's firmware rules, as it had)."""
    from gcs_planner.mission.items import Firmware, VehicleKind

    s = transport.session
    fw = Firmware(summary["autopilot"]) if summary else None
    kind = VehicleKind(summary["vehicle"]) if summary else None
    return MissionClient(transport, s.vehicle_system, s.vehicle_component,
                         timeout_s=CLIENT_TIMEOUT_S, retries=CLIENT_RETRIES, firmware=fw,
                         vehicle=kind)


@pytest.mark.parametrize("name", sorted(SESSIONS))
def test_upload_follows_the_recording(name: str) -> None:
    summary = _summary(name)
    session = load_session(FIXTURES / f"{name}.tlog", direction=TransferDirection.UPLOAD)
    transport = ReplayTransport(session)
    result = _client(transport, summary).upload(fixture_mission(summary["autopilot"]))
    transport.assert_replayed()
    assert transport.finished and not transport.divergences
    assert result.count == summary["upload"]["count"]
    assert result.retries == summary["upload"]["retries"]
    assert result.duplicate_requests == summary["upload"]["duplicate_requests"]
    assert result.legacy_requests == summary["upload"]["legacy_requests"]


@pytest.mark.parametrize("name", sorted(SESSIONS))
def test_download_follows_the_recording(name: str) -> None:
    summary = _summary(name)
    session = load_session(FIXTURES / f"{name}.tlog", direction=TransferDirection.DOWNLOAD)
    transport = ReplayTransport(session)
    items = _client(transport).download()
    transport.assert_replayed()
    assert [i.command for i in items] == summary["download"]["commands"]
    assert items == session.items


def test_lossy_recording_holds_retries() -> None:
    summary = _summary("sitl_ardupilot_lossy")
    assert summary["upload"]["retries"] > 0  # the golden really exercises the retry path
    session = load_session(FIXTURES / "sitl_ardupilot_lossy.tlog")
    assert session.transfer.retries > 0 or session.transfer.duplicate_items > 0


def test_a_changed_mission_is_a_divergence() -> None:
    session = load_session(FIXTURES / "sitl_px4_copter.tlog")
    transport = ReplayTransport(session)
    items = list(fixture_mission("px4"))
    items[2] = replace(items[2], z=items[2].z + 1.0)
    with pytest.raises(LinkError):
        _client(transport).upload(items)
    (d,) = transport.divergences
    assert d.expected.startswith("MISSION_ITEM_INT") and "z: recorded 60.0, sent 61.0" in d.differences
    with pytest.raises(LinkError, match="drifted"):
        transport.assert_replayed()


def test_a_slower_client_timeout_still_matches_a_clean_recording() -> None:
    # recorded answers come within milliseconds: a longer timeout changes nothing observable
    session = load_session(FIXTURES / "sitl_ardupilot_copter.tlog")
    transport = ReplayTransport(session)
    MissionClient(transport, 1, 1, timeout_s=5.0).upload(fixture_mission("ardupilot"))
    transport.assert_replayed()


def test_replay_timing_follows_the_recording() -> None:
    session = load_session(FIXTURES / "sitl_ardupilot_copter.tlog")
    transport = ReplayTransport(session, time_scale=10.0)
    t0 = transport.clock.monotonic()
    _client(transport).upload(fixture_mission("ardupilot"))
    transport.assert_replayed()
    # the client answers instantly (fake clock); the vehicle's recorded delays, x10, remain
    gcs_idx = [i for i, m in enumerate(session.messages) if not m.from_vehicle]
    vehicle_delay = sum(session.messages[j].t_s - session.messages[j - 1].t_s
                        for j in range(1, len(session.messages)) if j not in gcs_idx)
    assert transport.clock.monotonic() - t0 == pytest.approx(10.0 * vehicle_delay, rel=1e-6)


def test_recordings_read_back_as_reports() -> None:
    from gcs_planner.replay.logread import read_log

    px4 = read_log(FIXTURES / "sitl_px4_copter.tlog")
    ap = read_log(FIXTURES / "sitl_ardupilot_copter.tlog")
    lossy = read_log(FIXTURES / "sitl_ardupilot_lossy.tlog")
    veh = {s.system: s for s in px4.systems}[1]
    assert veh.autopilot_name == "PX4" and px4.mode_changes[0].mode == "LOITER"  # PX4 custom mode
    for r, home0 in ((px4, False), (ap, True), (lossy, True)):
        up, down = r.uploads()[0], r.downloads()[0]
        assert up.accepted and down.accepted and up.home_at_seq0 is home0
        assert [i.command for i in down.items] == [i.command for i in up.items]
    assert ap.mode_changes[0].mode == "STABILIZE"  # ArduCopter table
    assert lossy.uploads()[0].retries + lossy.downloads()[0].retries > 0
    assert lossy.uploads()[0].duplicate_items > 0  # the client re-sent items after losses
