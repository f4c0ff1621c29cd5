"""Reading the real recorded logs in ../shared/mavlink_logs: facts checked by hand.

The facts asserted here were checked against the logs with an independent packet dump
(pymavlink decode of each record) and PROVENANCE.md.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs_planner.replay.logread import LogFormat, read_log
from gcs_planner.replay.transfers import TransferDirection, TransferEnd
from gcs_planner.service import cli

LOGS = "mavlink_logs"
ALL_LOGS = (
    "brunoolivieri_mavlink-logs/2021-12-08-14-59-44.tlog",
    "brunoolivieri_mavlink-logs/20211208-151342.tlog",
    "brunoolivieri_mavlink-logs/2021-12-08_15-42-00.bin",
    "ArduPilot_UAVLogViewer/vtol.tlog",
    "ArduPilot_UAVLogViewer/pr437_flight_logs.tlog",
    "ArduPilot_pymavlink/test.BIN",
    "PX4_pyulog/sample_log_small.ulg",
    "PX4_pyulog/sample_px4_events.ulg",
    "local_peer_sessions/mavproxy_gcs_vs_mavsdk_autopilot.tlog",
)


@pytest.fixture(scope="module")
def logs(shared_dir: Path) -> Path:
    return shared_dir / LOGS


@pytest.fixture(scope="module")
def copter_download(logs: Path):
    return read_log(logs / "brunoolivieri_mavlink-logs/2021-12-08-14-59-44.tlog")


def test_every_log_file_in_shared_is_listed(logs: Path) -> None:
    found = {str(p.relative_to(logs)) for p in logs.rglob("*")
             if p.suffix.lower() in (".tlog", ".bin", ".ulg")}
    assert found == set(ALL_LOGS)


@pytest.mark.parametrize("name", ALL_LOGS)
def test_every_shared_log_replays_with_exit_0(logs: Path, name: str, tmp_path: Path,
                                               capsys) -> None:
    out = tmp_path / "out"
    code = cli.main(["replay", str(logs / name), "--json", "--out", str(out)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["packets"] > 0
    saved = json.loads((out / "replay.json").read_text())
    assert saved["transfers"] == doc["transfers"]
    assert (out / "track.csv").exists()
    assert (out / "replay.png").stat().st_size > 10_000  # every shared log has a track


def test_copter_log_holds_one_37_item_download_with_home_and_rtl(copter_download) -> None:
    r = copter_download
    assert r.format is LogFormat.TLOG
    assert len(r.transfers) == 1
    t = r.transfers[0]
    assert t.direction is TransferDirection.DOWNLOAD
    assert (t.vehicle_system, t.vehicle_component) == (10, 1)
    assert (t.gcs_system, t.gcs_component) == (255, 190)
    assert t.count == 37 and len(t.items) == 37 and t.complete and t.accepted
    assert t.result_name == "ACCEPTED" and t.ended_by is TransferEnd.ACK
    assert t.item_encoding == "MISSION_ITEM_INT"
    assert dict(t.request_messages) == {"MISSION_REQUEST_INT": 37}
    assert t.retries == 0 and t.duplicate_items == 0
    assert t.home_at_seq0
    home = t.items[0]
    assert (home.seq, home.frame, home.command) == (0, 0, 16)
    assert home.z == pytest.approx(1050.38, abs=0.01)
    assert t.home is not None and t.home.lat_deg == pytest.approx(home.x / 1e7)
    assert (t.items[1].command, t.items[1].frame) == (22, 3)  # takeoff, relative alt
    assert t.items[-1].command == 20  # RTL
    assert 0.5 < t.duration_s < 2.0  # 308.64 .. 309.80 s in the log
    assert t.start_s == pytest.approx(308.645, abs=0.01)


def test_copter_log_systems_and_versions(copter_download) -> None:
    r = copter_download
    by_id = {(s.system, s.component): s for s in r.systems}
    veh, gcs = by_id[(10, 1)], by_id[(255, 190)]
    assert veh.is_vehicle and veh.autopilot == 3 and veh.vehicle_type == 2
    assert veh.autopilot_name == "ARDUPILOTMEGA" and veh.vehicle_type_name == "QUADROTOR"
    assert gcs.is_gcs and gcs.heartbeats == 327 and veh.heartbeats == 327
    assert (r.packets_v1, r.packets_v2) == (1079, 17872)  # PROVENANCE.md's magic-byte counts
    assert r.mavlink_versions == (1, 2)
    assert veh.firmware == "4.1.1"  # AUTOPILOT_VERSION
    assert any(b.startswith("ArduCopter V4.1.1") for b in r.banners)
    assert r.duration_s == pytest.approx(326.1, abs=0.1)
    assert len(r.main_track()) == 648
    assert not r.warnings


def test_copter_flight_reaches_36_items(logs: Path) -> None:
    r = read_log(logs / "brunoolivieri_mavlink-logs/20211208-151342.tlog")
    assert len(r.items_reached) == 36
    assert [e.seq for e in r.items_reached] == list(range(1, 37))
    times = [e.t_s for e in r.items_reached]
    assert times == sorted(times)
    assert [m.mode for m in r.mode_changes][-1] == "AUTO"
    assert r.arming[0].armed and not r.arming[-1].armed
    assert r.transfers == ()  # no handshake in this log
    # the file ends in 4 KiB of zero padding after the last record: reported, with its offset
    assert len(r.warnings) == 1
    assert r.warnings[0].offset_byte == 495816 and "zero padding" in r.warnings[0].message


def test_vtol_log_is_mavlink1_with_legacy_mission_item_downloads(logs: Path) -> None:
    r = read_log(logs / "ArduPilot_UAVLogViewer/vtol.tlog")
    assert r.packets_v2 == 0 and r.packets_v1 == r.packets > 20000
    assert r.mavlink_versions == (1,)
    (veh,) = r.systems
    assert veh.mavlink_versions == (1,) and veh.vehicle_type == 1  # fixed wing
    assert veh.firmware.startswith("ArduPlane V3.10.0-dev")
    downloads = r.downloads()
    assert downloads and not r.uploads()
    legacy = [t for t in downloads if dict(t.item_messages).get("MISSION_ITEM", 0) > 0]
    assert len(legacy) >= 40
    assert sum(dict(t.item_messages).get("MISSION_ITEM", 0) for t in downloads) == 260
    assert sum(dict(t.item_messages).get("MISSION_ITEM_INT", 0) for t in downloads) == 10
    first = downloads[0]
    assert first.count == 14  # the one MISSION_COUNT in the log
    assert first.items[0].z == pytest.approx(582.55, abs=0.01)
    assert legacy[1].items[0].x == pytest.approx(-353634068, abs=40)  # float32 ulp ~38 degE7
    for t in legacy:
        home = t.items[0]
        assert t.home_at_seq0 and (home.frame, home.command) == (0, 16)
        assert 580.0 < home.z < 590.0  # home is reset to 586.6 m late in the flight
        assert home.lat_deg == pytest.approx(-35.363, abs=0.01)  # CMAC; float32 lat -> degE7
    assert [m.mode for m in r.mode_changes] == ["QLOITER", "CIRCLE", "GUIDED", "QLAND"]
    assert len(r.items_reached) == 2


def test_rover_autotest_uploads_use_legacy_requests(logs: Path) -> None:
    r = read_log(logs / "ArduPilot_UAVLogViewer/pr437_flight_logs.tlog")
    uploads = [t for t in r.uploads() if t.count]
    assert [t.count for t in uploads] == [4, 19]
    for t in uploads:
        assert dict(t.request_messages) == {"MISSION_REQUEST": t.count}
        assert dict(t.item_messages) == {"MISSION_ITEM_INT": t.count}
        assert t.accepted and t.home_at_seq0 and (t.gcs_system, t.vehicle_system) == (250, 1)
    clears = [t for t in r.uploads() if t.count == 0]
    assert {t.mission_type_name for t in clears} == {"MISSION", "FENCE", "RALLY"}
    assert all(t.result_name == "ACCEPTED" for t in clears)
    downloads = r.downloads()
    assert [len(t.items) for t in downloads] == [4, 19]
    assert all(t.ended_by is TransferEnd.COMPLETE_NO_ACK for t in downloads)
    # what was uploaded is what was read back
    assert [i.command for i in downloads[1].items] == [i.command for i in uploads[1].items]
    assert len(r.items_reached) == 18
    assert r.warnings and all(w.offset_byte is not None for w in r.warnings)


def test_mavproxy_mavsdk_session_upload_and_download(logs: Path) -> None:
    r = read_log(logs / "local_peer_sessions/mavproxy_gcs_vs_mavsdk_autopilot.tlog")
    (up,) = r.uploads()
    (down,) = r.downloads()
    assert up.count == 6 and up.accepted and (up.gcs_system, up.gcs_component) == (255, 230)
    assert down.count == 6 and len(down.items) == 6
    assert [i.command for i in up.items] == [16, 22, 16, 16, 16, 20]
    assert not up.home_at_seq0  # MAV_AUTOPILOT_GENERIC: no ArduPilot home convention
    assert [e.seq for e in r.items_reached] == [0, 1, 2, 3, 4, 5]
    assert [a.armed for a in r.arming] == [True]


def test_dataflash_cmd_records_give_the_stored_mission(logs: Path) -> None:
    r = read_log(logs / "brunoolivieri_mavlink-logs/2021-12-08_15-42-00.bin")
    assert r.format is LogFormat.DATAFLASH
    (t,) = r.transfers
    assert t.direction is TransferDirection.ONBOARD
    assert t.count == 37 and len(t.items) == 37 and t.items[-1].command == 20
    assert dict(r.message_counts)["CMD"] == 39  # 37 listed + 2 executed
    assert len(r.items_started) == 2
    small = read_log(logs / "ArduPilot_pymavlink/test.BIN")
    assert dict(small.message_counts)["CMD"] == 12
    assert small.transfers[0].count == len(small.transfers[0].items)


def test_ulog_modes_and_arming(logs: Path) -> None:
    r = read_log(logs / "PX4_pyulog/sample_px4_events.ulg")
    assert r.format is LogFormat.ULOG
    assert "AUTO_TAKEOFF" in [m.mode for m in r.mode_changes]
    assert [a.armed for a in r.arming] == [True, False]
    assert len(r.main_track()) == 109
    assert r.homes and r.homes[0][1].lat_deg == pytest.approx(47.3977, abs=1e-3)


def test_missing_file_is_an_input_error(tmp_path: Path, capsys) -> None:
    assert cli.main(["replay", str(tmp_path / "nope.tlog")]) == 3
    assert "cannot read" in capsys.readouterr().err


def test_not_a_log_is_an_input_error(logs: Path, capsys) -> None:
    assert cli.main(["replay", str(logs / "local_peer_sessions/square.waypoints")]) == 3
    assert "no readable records" in capsys.readouterr().err


def test_human_summary_names_the_transfer(logs: Path, capsys) -> None:
    assert cli.main(["replay", str(logs / "brunoolivieri_mavlink-logs/2021-12-08-14-59-44.tlog")]) == 0
    out = capsys.readouterr().out
    assert "download MISSION" in out and "37/37 items" in out and "home@0" in out
