"""Issue 13 item 6 through the daemon, over real UDP to the sim, both firmware flavours: a plan
uploaded and started on a vehicle that is already flying a mission the daemon started.

The first job follows its flight; the second job's request supersedes it (the first ends
``interrupted`` and says why, never ``done``), the second job's pre-flight checks pass (the
vehicle is airborne near the new start), and the start flow takes the airborne path: the new
mission's first item made current and the mission mode entered, with no arming and no takeoff.
The second flight is followed to its last item.  A vehicle returning home (RTL) is refused with
the reason, and the job fails (nothing half-started: the vehicle stays in RTL)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.mission.items import Firmware, MissionItem, MissionPlan, VehicleKind
from gcs_planner.service.daemon.app import create_app
from gcs_planner.service.daemon.auth import load_or_create_token
from gcs_planner.service.daemon.core import Daemon
from gcs_planner.service.daemon.settings import DaemonSettings
from sim.testing import wait_until

pytestmark = [pytest.mark.sim, pytest.mark.slow]

HOME = (41.8781, -87.6298, 180.0)
FINAL = ("done", "failed", "interrupted")


def _mission(firmware: Firmware, corners, alt_m: float) -> MissionPlan:
    """A copter mission: takeoff at the first corner, a speed change, the other corners, and a
    loiter at the last (all within 60 m of home, so the vehicle stays near the start)."""
    frame = LocalFrame(HOME[0], HOME[1])

    def geo(x, y):
        lat, lon, _ = frame.enu_to_geodetic(x, y, 0.0)
        return round(float(lat) * 1e7), round(float(lon) * 1e7)

    rows = []
    if firmware is Firmware.ARDUPILOT:
        rows.append(dict(frame=0, command=16, x=round(HOME[0] * 1e7), y=round(HOME[1] * 1e7),
                         z=HOME[2]))
    x0, y0 = geo(*corners[0])
    rows.append(dict(frame=6, command=22, x=x0, y=y0, z=alt_m))
    rows.append(dict(frame=2, command=178, param1=1.0, param2=5.0, param3=-1.0))
    for c in corners[1:]:
        x, y = geo(*c)
        rows.append(dict(frame=6, command=16, x=x, y=y, z=alt_m))
    x, y = geo(*corners[-1])
    rows.append(dict(frame=6, command=17, x=x, y=y, z=alt_m))
    items = tuple(MissionItem(seq=i, current=int(i == 0), **r) for i, r in enumerate(rows))
    return MissionPlan(items, firmware=firmware, vehicle=VehicleKind.COPTER)


def standin_init(map_path: str, preset: str | None) -> dict:
    return {}


def standin_run(context: dict, request: dict, out_dir: Path, progress) -> dict:
    """A verified plan directory: the first plan (start x 1) flies a long square near home,
    the second (start x 2) a short one at another altitude."""
    from gcs_planner.mission import write_qgc_plan

    fw = Firmware(request["options"]["firmware"])
    if request["start"]["x_m"] == 1.0:
        mission = _mission(fw, ((0, 0), (0, 50), (50, 50), (50, 0), (0, 0), (0, 50), (50, 50)),
                           30.0)
    else:
        mission = _mission(fw, ((0, 0), (-40, 20), (-40, 50)), 35.0)
    write_qgc_plan(out_dir / "mission.plan", mission, None, GeoPoint(*HOME))
    plan_json = {"status": "ok", "method": "seed"}
    (out_dir / "plan.json").write_text(json.dumps(plan_json))
    return {"status": "ok", "verified": True, "plan_json": plan_json,
            "files": ["plan.json", "mission.plan"]}


def _wait_job(client, uid: str, states, what: str, sim) -> dict:
    return wait_until(lambda: (lambda b: b if b["state"] in states else None)(
        client.get(f"/v1/uploads/{uid}").json()), sim=sim, sim_s=600.0, what=what)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_daemon_starts_a_new_mission_on_a_vehicle_already_flying(tmp_path: Path, sim_factory,
                                                                 autopilot: str) -> None:
    sim = sim_factory(autopilot, "copter", home=HOME, speedup=5.0)
    (tmp_path / "map.geojson").write_text("{}")
    settings = DaemonSettings(map_path=tmp_path / "map.geojson", data_dir=tmp_path / "data",
                              connections=(sim.gcs_connection,), workers=1,
                              vehicle_wait_s=30.0)
    daemon = Daemon(settings, init_fn=standin_init, run_fn=standin_run, check_endpoints=False)
    token, _ = load_or_create_token(settings.data_dir)
    with TestClient(create_app(daemon, token)) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        wait_until(lambda: [v for v in client.get("/v1/vehicles").json()["vehicles"]
                            if v["position"]], wall_s=60.0, what="the vehicle in /v1/vehicles")
        pids = []
        for x in (1, 2):
            pid = client.post("/v1/plans", json={"start": f"{x}m,0m", "goal": "9m,9m",
                                                 "method": "seed",
                                                 "options": {"firmware": autopilot,
                                                             "vehicle": "copter"}}).json()["id"]
            wait_until(lambda pid=pid: client.get(f"/v1/plans/{pid}").json()["state"] == "done",
                       wall_s=180.0, what="plan done")
            pids.append(pid)
        first = client.post(f"/v1/plans/{pids[0]}/upload",
                            json={"system_id": 1, "start": True}).json()["id"]
        body = _wait_job(client, first, ("flying", *FINAL), "the first flight", sim)
        assert body["state"] == "flying", body
        assert "arm" in body["result"]["start"]
        sim.wait_until(lambda s: s["alt_rel_m"] > 20.0, sim_s=120.0, what="airborne")
        # the vehicle is flying the first mission: upload and start the second one
        second = client.post(f"/v1/plans/{pids[1]}/upload",
                             json={"system_id": 1, "start": True}).json()["id"]
        old = _wait_job(client, first, FINAL, "the first job to end", sim)
        assert old["state"] == "interrupted" and second in old["error"], old
        new = _wait_job(client, second, FINAL, "the second flight", sim)
        assert new["state"] == "done", new
        res = new["result"]
        assert res["preflight"]["ok"], res["preflight"]
        assert "arm" not in res["start"] and "takeoff" not in res["start"], res["start"]
        assert res["start"][-1] == "started" and "set_current" in res["start"]
        # ArduPilot: home, takeoff, speed, 2 waypoints, loiter; PX4 the same without home
        assert res["reached"][-1] == (5 if autopilot == "ardupilot" else 4)
        assert res["watch"]["action_taken"] is None
        steps = [e["data"]["detail"] for e in client.get(
            "/v1/events", params={"upload_id": second}).json()["events"]
                 if e["kind"] == "flight.step"]
        assert any("was airborne" in s for s in steps), steps
        assert sim.state()["armed"]

        # returning home: the start flow refuses with the reason, the vehicle stays in RTL
        from gcs_planner.link.vehicle import FlightMode

        session = daemon.vehicles.session_for(1)
        try:
            session.commander().set_mode(FlightMode.RTL)
        finally:
            session.close()
        refused = client.post(f"/v1/plans/{pids[0]}/upload",
                              json={"system_id": 1, "start": True}).json()["id"]
        body = _wait_job(client, refused, FINAL, "the refused start", sim)
        assert body["state"] == "failed" and "RTL" in body["error"], body
        assert "refusing" in body["error"] and "mission" not in body["result"]
        st = sim.state()
        assert st["mode"] == "rtl" and st["armed"]
        # refused before the upload: the vehicle still holds the second mission
        assert st["mission_count"] == (6 if autopilot == "ardupilot" else 5)
