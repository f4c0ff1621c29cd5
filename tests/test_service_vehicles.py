"""Vehicle sessions and uploads of the daemon over in-memory MAVLink links (scripted vehicles).

Fast and deterministic in outcome: the link layer's MemoryTransport and ScriptedVehicle stand in
for the radio and the autopilot (the real-process version is test_service_integration.py).
Covers: vehicles told apart by system id, telemetry cache, uploads that never cross between two
vehicles, mission start, reconnect after loss, tlogs, MAVLink 2 signing.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from gcs_planner.link.dialect import mavlink
from gcs_planner.link.fake_vehicle import ScriptedVehicle
from gcs_planner.link.fleet import VehicleManager
from gcs_planner.link.memory import MemoryTransport
from gcs_planner.link.transport import SystemClock
from gcs_planner.mission.items import MissionItem, MissionPlan, MissionType
from gcs_planner.service.daemon.app import create_app
from gcs_planner.service.daemon.auth import load_or_create_token
from gcs_planner.service.daemon.core import Daemon
from gcs_planner.service.daemon.settings import DaemonSettings
from sim.testing import wait_until as sim_wait_until

pytestmark = pytest.mark.integration

KEY = bytes(range(32))


def standin_init(map_path: str, preset: str | None) -> dict:
    return {}


def standin_run(context: dict, request: dict, out_dir: Path, progress) -> dict:
    """A verified plan (real plan files) whose mission is a few waypoints offset by the
    request's start x, and a square inclusion fence."""
    from gcs_planner.frames import GeoPoint
    from gcs_planner.mission import write_qgc_plan

    x0 = int(request["start"]["x_m"])
    xs = [418_800_000 + 1000 * i + x0 for i in range(4)]
    home = GeoPoint(xs[0] / 1e7, -87.63, 180.0)
    items = [MissionItem(seq=0, frame=0, command=16, x=xs[0], y=-876_300_000, z=180.0)] + [
        MissionItem(seq=i, frame=6, command=16, x=xs[i], y=-876_300_000 - 1000 * i,
                    z=100.0 + x0) for i in range(1, 4)]
    square = ((-1, -1), (-1, 1), (1, 1), (1, -1))
    fence = MissionPlan(tuple(
        MissionItem(seq=k, frame=0, command=5001, param1=4.0, x=418_800_000 + 30_000 * a,
                    y=-876_300_000 + 30_000 * b, mission_type=MissionType.FENCE)
        for k, (a, b) in enumerate(square)), mission_type=MissionType.FENCE)
    write_qgc_plan(out_dir / "mission.plan", MissionPlan(tuple(items)), fence, home)
    plan_json = {"status": "ok", "method": "seed", "x0": x0}
    (out_dir / "plan.json").write_text(json.dumps(plan_json))
    return {"status": "ok", "verified": True, "plan_json": plan_json,
            "files": ["plan.json", "mission.plan"]}


class MemoryVehicle:
    """A scripted vehicle with a heartbeat thread on the vehicle end of a memory pair."""

    def __init__(self, system_id: int, *, signing_key: bytes | None = None) -> None:
        self.system_id = system_id
        self.signing_key = signing_key
        self.beating = threading.Event()
        self.beating.set()
        self.vehicles: list[ScriptedVehicle] = []
        self.received_raw: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)
        self.end: MemoryTransport | None = None
        self.opens = 0
        self._t0 = time.monotonic()

    def open(self) -> MemoryTransport:
        gcs, vehicle = MemoryTransport.pair(SystemClock(), vehicle_system=self.system_id)
        if self.signing_key is not None:
            vehicle.mav.signing.secret_key = self.signing_key
            vehicle.mav.signing.sign_outgoing = True
            vehicle.mav.signing.link_id = 1
            vehicle.mav.signing.timestamp = int(time.time() * 1e5)
        sv = ScriptedVehicle(vehicle, home=(418_800_000, -876_300_000, 180.0))
        inner = vehicle.handler

        def handler(msg, inner=inner):
            self.received_raw.append(bytes(msg.get_msgbuf()))
            inner(msg)

        vehicle.handler = handler
        self.vehicles.append(sv)
        self.end = vehicle
        self.opens += 1
        if not self._thread.is_alive():
            self._thread.start()
        return gcs

    @property
    def current(self) -> ScriptedVehicle:
        return self.vehicles[-1]

    def _beat(self) -> None:
        while not self._stop.wait(0.1):
            if self.beating.is_set() and self.end is not None:
                sv = self.current
                mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED if sv.armed else 0)
                self.end.send(self.end.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mode,
                    sv.custom_mode, mavlink.MAV_STATE_ACTIVE))
                # time_boot_ms advances as a real autopilot's does (the offboard streamer
                # runs the trajectory on the vehicle's clock)
                boot_ms = int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF
                self.end.send(self.end.mav.global_position_int_encode(
                    boot_ms, 418_800_000, -876_300_000, 200_000, 100_000, 0, 0, 0, 9000))
                # what the pre-flight checks read: a 3D fix, healthy sensors, a full battery
                self.end.send(self.end.mav.gps_raw_int_encode(
                    boot_ms * 1000, 3, 418_800_000, -876_300_000, 200_000, 100, 100, 0, 0,
                    12))
                sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS)
                self.end.send(self.end.mav.sys_status_encode(
                    sensors, sensors, sensors, 100, 12_600, 0, 90, 0, 0, 0, 0, 0, 0))

    def stop(self) -> None:
        self._stop.set()


@pytest.fixture()
def fleet():
    vehicles = {"memory:1": MemoryVehicle(1), "memory:2": MemoryVehicle(2)}
    yield vehicles
    for v in vehicles.values():
        v.stop()


def wait_until(fn, timeout_s: float = 180.0, what: str = "condition"):
    """A generous wall deadline (the scripted vehicles run on the wall clock) naming ``what``:
    the first plan waits for a spawned worker process to start, over a minute at load ~20."""
    return sim_wait_until(fn, wall_s=max(timeout_s, 180.0), what=what)


@contextlib.contextmanager
def daemon_client(tmp_path: Path, veh: MemoryVehicle, run_fn=None, *, web: bool = False,
                  goal: str = "30m,0m"):
    """A daemon (stand-in planner) with one scripted vehicle, its API client once the vehicle
    is heard, and a finished plan's id: ``(client, plan_id)``."""
    (tmp_path / "map.geojson").write_text("{}")
    settings = DaemonSettings(map_path=tmp_path / "map.geojson", data_dir=tmp_path / "data",
                              connections=(f"memory:{veh.system_id}",), workers=1)
    daemon = Daemon(settings, init_fn=standin_init, run_fn=run_fn or standin_run,
                    transport_factory=lambda conn: veh.open())
    token, _ = load_or_create_token(settings.data_dir)
    app = create_app(daemon, token)
    if web:
        from gcs_planner.service.daemon.web import install_web

        install_web(app, daemon, token)  # the page's routes (its pre-flight endpoint)
    try:
        with TestClient(app) as client:
            client.headers["Authorization"] = f"Bearer {token}"
            wait_until(lambda: client.get("/v1/vehicles").json()["vehicles"], what="vehicle")
            pid = client.post("/v1/plans", json={"start": "10m,0m", "goal": goal,
                                                 "method": "seed"}).json()["id"]
            wait_until(lambda: client.get(f"/v1/plans/{pid}").json()["state"] == "done",
                       what="plan")
            yield client, pid
    finally:
        veh.stop()


def test_two_vehicles_get_their_own_plans(tmp_path: Path, fleet) -> None:
    (tmp_path / "map.geojson").write_text("{}")
    settings = DaemonSettings(map_path=tmp_path / "map.geojson", data_dir=tmp_path / "data",
                              connections=tuple(fleet), workers=1, link_timeout_s=10.0,
                              vehicle_wait_s=1.5)
    daemon = Daemon(settings, init_fn=standin_init, run_fn=standin_run,
                    transport_factory=lambda conn: fleet[conn].open())
    token, _ = load_or_create_token(settings.data_dir)
    with TestClient(create_app(daemon, token)) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        wait_until(lambda: [x for x in client.get("/v1/vehicles").json()["vehicles"]
                            if x["position"]] and len(
            client.get("/v1/vehicles").json()["vehicles"]) == 2, what="2 vehicles")
        v = {x["system_id"]: x for x in client.get("/v1/vehicles").json()["vehicles"]}
        assert v[1]["autopilot"] == "ardupilot" and v[1]["vehicle_type"] == "plane"
        assert v[1]["link"] != v[2]["link"] and v[2]["connected"]
        assert v[1]["position"]["lat_deg"] == pytest.approx(41.88)
        assert v[1]["position"]["alt_rel_home_m"] == pytest.approx(100.0)
        ids = {}
        for sysid, x0 in ((1, 10), (2, 20)):
            pid = client.post("/v1/plans", json={"start": f"{x0}m,0m", "goal": "1m,1m",
                                                 "method": "seed"}).json()["id"]
            ids[sysid] = pid
        for pid in ids.values():
            wait_until(lambda pid=pid: client.get(f"/v1/plans/{pid}").json()["state"] == "done",
                       what="plan done")
        uploads = {}
        for sysid, pid in ids.items():  # both at once
            r = client.post(f"/v1/plans/{pid}/upload",
                            json={"system_id": sysid, "fence": True, "start": sysid == 1})
            assert r.status_code == 202, r.text
            uploads[sysid] = r.json()["id"]
        # vehicle 1's job is followed to the mission's end under the flight watch: "flying"
        wait_until(lambda: client.get(f"/v1/uploads/{uploads[1]}").json()["state"] == "flying",
                   what="vehicle 1 flying")
        end = fleet["memory:1"].end
        for seq in range(4):  # the scripted vehicle reaches every item
            end.send(end.mav.mission_item_reached_encode(seq))
        for uid in uploads.values():
            body = wait_until(lambda uid=uid: (lambda b: b if b["state"] in ("done", "failed")
                                               else None)(client.get(f"/v1/uploads/{uid}").json()),
                              what="upload end")
            assert body["state"] == "done", body
            assert body["verified"] is True and body["result"]["mission"]["count"] == 4
            assert body["result"]["fence"]["count"] == 4
        # no crossing: each vehicle stores its own plan's items (x offset = its start x)
        for sysid, x0 in ((1, 10), (2, 20)):
            sv = fleet[f"memory:{sysid}"].current
            assert [it.x for it in sv.mission] == [418_800_000 + 1000 * i + x0 for i in range(4)]
            assert len(sv.stores[MissionType.FENCE]) == 4
        # vehicle 1 was started the way fly starts an ArduPlane: pre-flight checks (they ask
        # for HOME_POSITION, SYS_STATUS, GPS_RAW_INT), AUTO, arm, MISSION_START
        cmds1 = [c for c, _ in fleet["memory:1"].current.commands
                 if c != mavlink.MAV_CMD_REQUEST_MESSAGE]
        assert cmds1 == [mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                         mavlink.MAV_CMD_MISSION_START]
        assert fleet["memory:2"].current.commands == []
        flown = client.get(f"/v1/uploads/{uploads[1]}").json()["result"]
        assert flown["start"] == ["state", "set_current", "mode", "arm", "mission_start",
                                  "started"]
        assert flown["preflight"]["ok"] and flown["reached"][-1] == 3
        assert flown["watch"]["action_taken"] is None
        names = {c["name"]: c["status"] for c in flown["preflight"]["checks"]}
        assert names["gps"] == names["position"] == names["home"] == "passed", names
        kinds = [e["kind"] for e in client.get(
            "/v1/events", params={"upload_id": uploads[1]}).json()["events"]]
        assert "flight.preflight" in kinds and kinds.count("flight.step") == 6
        assert kinds.index("upload.flying") < kinds.index("upload.done")
        assert fleet["memory:1"].current.current_seq == 1  # ArduPilot: first item after home
        # mission progress is reported against the uploaded count
        veh = wait_until(lambda: next(x for x in client.get("/v1/vehicles").json()["vehicles"]
                                      if x["system_id"] == 1 and x["mission"]["complete"]),
                         what="mission complete")
        assert veh["mission"]["plan_id"] == ids[1] and veh["mission"]["total_items"] == 4
        wait_until(lambda: next(x for x in client.get("/v1/vehicles").json()["vehicles"]
                                if x["system_id"] == 1)["armed"], what="armed in heartbeat")
        # a vehicle that is not there: the upload fails with a clear error, never "done"
        r = client.post(f"/v1/plans/{ids[1]}/upload", json={"system_id": 9})
        uid = r.json()["id"]
        daemon_wait = wait_until(lambda: (lambda b: b if b["state"] in ("done", "failed")
                                          else None)(client.get(f"/v1/uploads/{uid}").json()),
                                 timeout_s=15, what="upload to absent vehicle")
        assert daemon_wait["state"] == "failed" and "vehicle 9" in daemon_wait["error"]
    tlogs = sorted((settings.data_dir / "tlogs").glob("*.tlog"))
    assert len(tlogs) == 2 and all(p.stat().st_size > 100 for p in tlogs)
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(tlogs[0]))
    types = set()
    while (m := mlog.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"} <= types


def test_reconnect_after_loss_and_heartbeat(tmp_path: Path) -> None:
    veh = MemoryVehicle(3)
    events = []
    mgr = VehicleManager(["memory:3"], tlog_dir=tmp_path, heartbeat_period_s=0.2,
                         link_timeout_s=0.6, transport_factory=lambda conn: veh.open(),
                         on_event=lambda kind, **kw: events.append(kind))
    mgr.start()
    try:
        wait_until(lambda: mgr.vehicles() and mgr.vehicles()[0]["connected"], what="vehicle")
        gcs_hb = [r for r in veh.received_raw if len(r) > 7 and r[7] == 0]  # msgid 0 = HEARTBEAT
        wait_until(lambda: len([r for r in veh.received_raw if r[7] == 0]) >= 2, what="GCS hb")
        assert gcs_hb is not None
        veh.beating.clear()  # the vehicle falls silent: the link is declared lost and reopened
        wait_until(lambda: "link.lost" in events, what="link lost")
        assert not mgr.vehicles()[0]["connected"]
        veh.beating.set()
        wait_until(lambda: veh.opens >= 2 and mgr.vehicles()[0]["connected"], what="reconnect")
        assert events.count("link.open") >= 2 and mgr.links[0].sessions >= 2
    finally:
        mgr.stop()
        veh.stop()


def test_signing_signs_outgoing_and_drops_unsigned(tmp_path: Path) -> None:
    unsigned = MemoryVehicle(4)
    signed = MemoryVehicle(5, signing_key=KEY)
    table = {"memory:4": unsigned, "memory:5": signed}
    mgr = VehicleManager(list(table), tlog_dir=None, signing_key=KEY, heartbeat_period_s=0.2,
                         transport_factory=lambda conn: table[conn].open())
    mgr.start()
    try:
        wait_until(lambda: [v["system_id"] for v in mgr.vehicles()] == [5], what="signed vehicle")
        time.sleep(0.5)
        assert [v["system_id"] for v in mgr.vehicles()] == [5]  # unsigned vehicle 4 ignored
        wait_until(lambda: unsigned.received_raw, what="GCS traffic")
        # MAVLink 2 incompat flag 0x01 = signed, on everything the GCS sent
        assert all(raw[0] == 0xFD and raw[2] & 0x01 for raw in unsigned.received_raw)
    finally:
        mgr.stop()
        unsigned.stop()
        signed.stop()


def standin_run_flagged(context: dict, request: dict, out_dir: Path, progress) -> dict:
    """As standin_run, but start x == 99 gives an unverified plan."""
    out = standin_run(context, request, out_dir, progress)
    if request["start"]["x_m"] == 99.0:
        out["verified"] = False
        out["status"] = "seed-only"
    return out


def test_auto_upload_only_verified_plans(tmp_path: Path) -> None:
    veh = MemoryVehicle(1)
    (tmp_path / "map.geojson").write_text("{}")
    settings = DaemonSettings(map_path=tmp_path / "map.geojson", data_dir=tmp_path / "data",
                              connections=("memory:1",), workers=1, auto_upload_system_id=1)
    daemon = Daemon(settings, init_fn=standin_init, run_fn=standin_run_flagged,
                    transport_factory=lambda conn: veh.open())
    token, _ = load_or_create_token(settings.data_dir)
    try:
        with TestClient(create_app(daemon, token)) as client:
            client.headers["Authorization"] = f"Bearer {token}"
            wait_until(lambda: client.get("/v1/vehicles").json()["vehicles"], what="vehicle")
            good = client.post("/v1/plans", json={"start": "30m,0m", "goal": "1m,1m",
                                                  "method": "seed"}).json()["id"]
            bad = client.post("/v1/plans", json={"start": "99m,0m", "goal": "1m,1m",
                                                 "method": "seed"}).json()["id"]
            ups = wait_until(lambda: [u for u in client.get("/v1/uploads").json()["uploads"]
                                      if u["state"] == "done"], what="auto upload")
            wait_until(lambda: client.get(f"/v1/plans/{bad}").json()["state"] == "done",
                       what="unverified plan done")
            time.sleep(0.3)
            all_ups = client.get("/v1/uploads").json()["uploads"]
            assert [u["plan_id"] for u in all_ups] == [good]
            assert ups[0]["source"] == "auto" and ups[0]["verified"]
            assert ups[0]["request"]["fence"] is True
            assert [it.x for it in veh.current.mission][1] == 418_801_030
            kinds = {e["kind"] for e in client.get(
                "/v1/events", params={"plan_id": bad}).json()["events"]}
            assert "upload.auto_skipped" in kinds and "upload.queued" not in kinds
    finally:
        veh.stop()


def standin_run_real_files(context: dict, request: dict, out_dir: Path, progress) -> dict:
    """Real plan files (mission.plan, plan.json, trajectory.csv) for a straight flight of 3 s
    (a goal at 30 m; 60 s for a goal at 540 m)."""
    import numpy as np

    from gcs_planner.frames import GeoPoint, LocalFrame
    from gcs_planner.mission import build_mission, write_qgc_plan
    from gcs_planner.mission.items import Firmware, VehicleKind

    frame = LocalFrame(41.88, -87.63)
    home = GeoPoint(41.88, -87.63, 0.0)
    xy = np.array([[0.0, 0.0], [15.0, 0.0], [30.0, 0.0]])
    mission = build_mission(xy, np.full(3, 9.0), frame=frame, obstacles=[], clearance_m=0.0,
                            turn_radius_m=20.0, cruise_alt_rel_home_m=50.0,
                            firmware=Firmware.ARDUPILOT, vehicle=VehicleKind.PLANE, home=home)
    write_qgc_plan(out_dir / "mission.plan", mission, None, home)
    t = np.linspace(0.0, 3.0 if request["goal"]["x_m"] <= 30.0 else 60.0, 31)
    rows = ["t_s,x_m,y_m,heading_rad,speed_m_s"] + [f"{ti},{9 * ti},0,0,9" for ti in t]
    (out_dir / "trajectory.csv").write_text("\n".join(rows) + "\n")
    plan_json = {"status": "ok", "method": "seed", "origin": {"lat_deg": 41.88, "lon_deg": -87.63},
                 "cruise_alt_rel_home_m": 50.0}
    (out_dir / "plan.json").write_text(json.dumps(plan_json))
    return {"status": "ok", "verified": True, "plan_json": plan_json,
            "files": ["plan.json", "mission.plan", "trajectory.csv"]}


def test_offboard_streams_the_trajectory(tmp_path: Path) -> None:
    veh = MemoryVehicle(6)
    with daemon_client(tmp_path, veh, standin_run_real_files) as (client, pid):
        r = client.post(f"/v1/plans/{pid}/upload", json={"system_id": 6, "mode": "offboard"})
        assert r.status_code == 422 and "start" in r.text  # offboard streams: needs start
        r = client.post(f"/v1/plans/{pid}/upload",
                        json={"system_id": 6, "mode": "offboard", "start": True,
                              "time_scale": 3.0})
        body = job_end(client, r.json()["id"], what="offboard end")
        assert body["state"] == "done", body
        assert body["result"]["offboard"]["setpoints_sent"] > 10
        assert body["progress"]["stage"] == "offboard"
        assert body["progress"]["t_s"] == pytest.approx(3.0)
        assert body["result"]["watch"]["action_taken"] is None  # watched, no breach
    sent = [m for m in veh.current.received if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(sent) > 10 and all(m.target_system == 6 for m in sent)
    modes = [p[1] for c, p in veh.current.commands if c == mavlink.MAV_CMD_DO_SET_MODE]
    assert modes[0] == 15.0  # ArduPlane GUIDED for offboard
    assert veh.current.mission == ()  # offboard uploads no mission


def test_a_newer_job_ends_an_offboard_stream_with_hold(tmp_path: Path) -> None:
    """An offboard flight the daemon streams is superseded by a newer job for the vehicle: the
    stream stops, the vehicle is told to hold (nobody streams any more) and the job ends
    ``interrupted`` naming the new job."""
    veh = MemoryVehicle(9)
    with daemon_client(tmp_path, veh, standin_run_real_files, goal="540m,0m") as (client, pid):
        old = client.post(f"/v1/plans/{pid}/upload", json={
            "system_id": 9, "mode": "offboard", "start": True}).json()["id"]
        wait_until(lambda: (client.get(f"/v1/uploads/{old}").json()["progress"] or {}).get(
            "t_s", 0) > 1.0, what="the offboard trajectory running")
        new = client.post(f"/v1/plans/{pid}/upload", json={
            "system_id": 9, "mode": "offboard", "start": True}).json()["id"]
        body = job_end(client, old, ("done", "failed", "interrupted"))
        assert body["state"] == "interrupted", body
        assert new in body["error"] and "hold commanded" in body["error"]
        assert body["progress"]["t_s"] < 30.0  # well before the trajectory's end
        modes = [p[1] for c, p in veh.current.commands if c == mavlink.MAV_CMD_DO_SET_MODE]
        assert 12.0 in modes  # ArduPlane LOITER


def job_end(client, uid: str, states=("done", "failed"), what: str = "the job to end") -> dict:
    """The upload job's body once its state is one of ``states``."""
    return wait_until(lambda: (lambda b: b if b["state"] in states else None)(
        client.get(f"/v1/uploads/{uid}").json()), what=what)


def events_of(client, uid: str) -> list[str]:
    return [e["kind"] for e in client.get("/v1/events",
                                          params={"upload_id": uid}).json()["events"]]


def test_a_watch_breach_fails_the_flight_and_is_stored_with_it(tmp_path: Path) -> None:
    """The daemon's flight runs under the flight watch: a fence breach reported by the vehicle
    makes the watch command hold, the job fails with the reason (never done), and the events
    are stored with the job (``/v1/events?upload_id=``) and carried in its result."""
    veh = MemoryVehicle(7)
    with daemon_client(tmp_path, veh) as (client, pid):
        uid = client.post(f"/v1/plans/{pid}/upload",
                          json={"system_id": 7, "fence": True, "start": True}).json()["id"]
        job_end(client, uid, ("flying",), "flying")
        end = veh.end
        end.send(end.mav.fence_status_encode(1, 1, mavlink.FENCE_BREACH_BOUNDARY, 0))
        body = job_end(client, uid)
        assert body["state"] == "failed", body
        assert body["error"].startswith("flight aborted by the watch: ")
        assert "fence breach" in body["error"]
        watch = body["result"]["watch"]
        assert watch["action_taken"] == "hold" and watch["fence_breaches"] == 1
        kinds = events_of(client, uid)
        assert kinds.index("watch.fence_breach") < kinds.index("watch.action")
        assert "upload.failed" in kinds and "upload.done" not in kinds
    # one hold commanded after the mission had started: a DO_REPOSITION (changing the mode)
    # to the last position the watch read, or, when the breach came before the watch read any
    # position (the breach is sent as soon as the job says "flying", the position every 0.1 s:
    # which comes first is the machine's timing), ArduPlane LOITER mode (12)
    cmds = veh.current.commands
    started = [c for c, _ in cmds].index(mavlink.MAV_CMD_MISSION_START)
    after = [(c, p[1]) for c, p in cmds[started + 1:]]
    assert after in ([(mavlink.MAV_CMD_DO_SET_MODE, 12.0)],
                     [(mavlink.MAV_CMD_DO_REPOSITION,
                       float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE))]), after


def test_start_refused_by_the_pre_flight_checks_unless_forced(tmp_path: Path) -> None:
    """A vehicle whose home is far from the plan's start: the job fails with one line per
    failed check and nothing is armed; ``force`` overrides it and the override is an event."""
    veh = MemoryVehicle(8)
    with daemon_client(tmp_path, veh, web=True) as (client, pid):
        veh.current.home = (418_900_000, -876_300_000, 180.0)  # 1.1 km north
        pf = client.get(f"/v1/plans/{pid}/preflight", params={"system_id": 8}).json()
        status = {c["name"]: c["status"] for c in pf["checks"]}
        assert not pf["ok"] and status["home"] == "failed" and status["gps"] == "passed"
        refused = job_end(client, client.post(f"/v1/plans/{pid}/upload", json={
            "system_id": 8, "start": True}).json()["id"])
        assert refused["state"] == "failed", refused
        assert refused["error"].startswith("pre-flight checks refused: ")
        assert "home: its home is 1" in refused["error"]
        assert veh.current.mission == () and not veh.current.armed  # nothing sent, armed
        forced = job_end(client, client.post(f"/v1/plans/{pid}/upload", json={
            "system_id": 8, "start": True, "force": True}).json()["id"],
                         ("flying", "done", "failed"))
        assert forced["state"] == "flying", forced
        assert forced["result"]["preflight"]["forced"] is True
        assert forced["result"]["start"][-1] == "started"
        assert "flight.preflight_forced" in events_of(client, forced["id"])
        # while it flies, replacing its mission without starting it is refused (409)
        r = client.post(f"/v1/plans/{pid}/upload", json={"system_id": 8})
        assert r.status_code == 409 and "start: true" in r.json()["detail"], r.text
        end = veh.end
        for seq in range(4):
            end.send(end.mav.mission_item_reached_encode(seq))
        assert job_end(client, forced["id"])["state"] == "done"
