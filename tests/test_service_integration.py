"""Acceptance of the daemon with real processes: ``python -m sim`` (ArduPilot flavour) and
``gcs-planner serve`` with the real plan pipeline on the embedded Chicago map.

* a Chicago plan is POSTed, planned, uploaded with its fence, started, and flown to the last
  item, watched through ``GET /v1/vehicles``;
* ``kill -9`` while a plan runs and while an upload runs; after each restart every request is
  there with a truthful state (interrupted, never done; queued ones resume);
* two sims with different system ids get different plans, and each holds exactly its own.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from gcs_planner.maps import default_geodata_dir
from gcs_planner.service.daemon.testing import DaemonProcess, wait_state
from sim.testing import SimProcess, wait_until

pytestmark = [pytest.mark.sim, pytest.mark.slow]

FINAL = ("done", "failed", "interrupted")
UP_FINAL = ("done", "failed", "interrupted")


class Sim(SimProcess):
    """``python -m sim`` (ArduPilot plane) on a free UDP port of 127.0.0.1, or on ``port``, with
    a tlog; sim-time waits from :class:`sim.testing.SimProcess`."""

    def __init__(self, tmp: Path, *, sysid: int, speedup: float, home: tuple[float, float],
                 extra: tuple[str, ...] = (), port: int = 0, vehicle: str = "plane") -> None:
        tlog = tmp / f"sim-{sysid}-{time.monotonic_ns()}.tlog"
        super().__init__("ardupilot", vehicle, home=(home[0], home[1], 180.0), speedup=speedup,
                         sysid=sysid, tlog=tlog,
                         extra_args=(*extra, "--connect", f"udpin:127.0.0.1:{port}"))
        self.start()
        self.info = self.ready

    def close(self) -> None:
        self.stop()


@pytest.fixture()
def sims(tmp_path: Path):
    started: list[Sim] = []

    def start(sysid: int, speedup: float = 40.0, extra: tuple[str, ...] = (),
              port: int = 0, vehicle: str = "plane") -> Sim:
        sim = Sim(tmp_path, sysid=sysid, speedup=speedup, home=plan_home(), extra=extra,
                  port=port, vehicle=vehicle)
        started.append(sim)
        return sim

    yield start
    for sim in started:
        sim.close()


def plan_home() -> tuple[float, float]:
    """The preset's start, where the plan's home is (lat, lon)."""
    from gcs_planner.frames import LocalFrame
    from gcs_planner.presets import CHICAGO_PAPER as P

    lat, lon, _ = LocalFrame(P.origin_lat_deg, P.origin_lon_deg).enu_to_geodetic(*P.start_xy_m, 0.0)
    return float(lat), float(lon)


@pytest.fixture()
def chicago(repo_dir: Path) -> Path:
    return default_geodata_dir() / "chicago_loop.geojson"


def vehicle(c, sysid: int) -> dict | None:
    return next((v for v in c.get("/v1/vehicles").json()["vehicles"]
                 if v["system_id"] == sysid), None)


def wait_vehicle(c, sysid: int, timeout_s: float = 60.0) -> dict:
    def seen():
        v = vehicle(c, sysid)
        return v if v and v["connected"] and v["position"] else None

    return wait_until(seen, wall_s=timeout_s, poll_s=0.1,
                      what=f"vehicle {sysid} connected with a position in GET /v1/vehicles")


#: flown: a copter plan with the flight default's 5 m margin (the preset's own 0 m is the paper's
#: setting, not for flight: the watch aborts it on the first fence breach, as it should; a
#: fixed-wing mission's straight climb-out past buildings is a known limitation, README)
PLAN = {"preset": "chicago-paper", "method": "optimal", "scenario": "heading",
        "options": {"vehicle": "copter", "safety_margin": "5m"}}
#: a seed-only plan (fast): for the tests that need finished plans, not their optimality
FLOWN = {"preset": "chicago-paper", "method": "seed"}
#: the preset's plane plan (the other tests upload it to ArduPlane sims without flying it)
PLANE = {"preset": "chicago-paper", "method": "optimal", "scenario": "heading"}


# (Was intermittent: "connection refused" at the first request. serve wrote daemon.json from
# the app's lifespan start, before uvicorn listened on its bound socket; the socket now listens
# from the start: tests/test_service_daemon.py::test_the_api_socket_queues_connections_...)
def test_chicago_plan_flown_through_the_api(tmp_path: Path, chicago: Path, sims) -> None:
    sim = sims(1, speedup=50.0, vehicle="copter", extra=("--ekf-delay", "15"))
    d = DaemonProcess(chicago, tmp_path / "data", connections=[sim.gcs_connection],
                      extra_args=["--preset", "chicago-paper"])
    with d:
        c = d.client()
        wait_vehicle(c, 1)
        r = c.post("/v1/plans", json=PLAN)
        assert r.status_code == 202
        plan_id = r.json()["id"]
        body = wait_state(c, f"/v1/plans/{plan_id}", FINAL, 120)
        assert body["state"] == "done" and body["verified"], body
        assert body["plan"]["method"] == "optimal" and body["plan"]["optimal"]["verified"]
        n_items = body["plan"]["mission"]["items"]
        r = c.post(f"/v1/plans/{plan_id}/upload",
                   json={"system_id": 1, "mode": "mission", "fence": True, "start": True})
        assert r.status_code == 202, r.text
        up_url = f"/v1/uploads/{r.json()['id']}"
        # pre-flight checks, verified upload, the start flow: then the job follows the flight
        up = wait_state(c, up_url, ("flying", *UP_FINAL), 120)
        assert up["state"] in ("flying", "done"), up  # (a fast sim may finish in seconds)
        assert up["result"]["preflight"]["ok"] and up["result"]["verified"], up["result"]
        assert up["result"]["mission"]["verified"] and up["result"]["fence"]["verified"]
        assert up["result"]["mission"]["count"] == n_items
        assert up["result"]["start"][-1] == "started" and "arm" in up["result"]["start"]
        # the flight takes ~130 s of sim time: the deadline is on the sim's clock
        try:
            v = wait_until(lambda: (lambda v: v if v["mission"]["complete"] else None)(
                vehicle(c, 1)), sim=sim, sim_s=900, poll_s=0.25,
                what="GET /v1/vehicles reporting the Chicago mission complete")
        except TimeoutError as exc:  # say what the job saw (a watch action, an error)
            raise AssertionError(f"{exc}; the job: {c.get(up_url).json()}") from exc
        # an RTL end (the default): complete at the item before the RTL item
        assert v["mission"]["last_reached_seq"] >= n_items - 2
        assert v["mission"]["plan_id"] == plan_id and v["vehicle_type"] == "copter"
        assert v["last_heartbeat_age_s"] < 3
        # the job ends with the mission, under the flight watch the whole way (no breach)
        up = wait_state(c, up_url, UP_FINAL, 60)
        assert up["state"] == "done", up
        watch = up["result"]["watch"]
        assert watch["action_taken"] is None and watch["fence_breaches"] == 0, watch
        assert watch["min_obstacle_distance_m"] is not None and watch["max_cross_track_m"] > 0
        # the plan ends in RTL (the default): the job's flight is complete at the item before
        # the RTL item; the vehicle then returns on its own (and reports the RTL item reached)
        assert body["plan"]["mission"]["end_action"] == "rtl"
        # as `fly` does, the job set the vehicle's own link-loss action to the watch's (hold)
        assert any(n.startswith("link-loss failsafe: the vehicle itself takes hold")
                   for n in up["result"]["notes"]), up["result"].get("notes")
        assert up["result"]["reached"][-1] == n_items - 2
        kinds = [e["kind"] for e in c.get("/v1/events",
                                          params={"upload_id": up["id"]}).json()["events"]]
        assert "flight.preflight" in kinds and "upload.flying" in kinds and "flight.step" in kinds
        # a tlog of the vehicle session and structured log lines with the ids
        tlogs = list((d.data_dir / "tlogs").glob("*.tlog"))
        assert tlogs and tlogs[0].stat().st_size > 10_000
        events = d.log_events()
        assert any(e.get("event") == "upload.done" and e.get("plan_id") == plan_id
                   and e.get("system_id") == 1 for e in events)
        assert d.stop() in (0, -15)


def test_crash_during_plan_and_during_upload(tmp_path: Path, chicago: Path, sims) -> None:
    # a slow radio (latency both ways) so that the upload with its fence takes seconds
    sim = sims(2, speedup=20.0, extra=("--latency-ms", "60"))
    d = DaemonProcess(chicago, tmp_path / "data", connections=[sim.gcs_connection],
                      extra_args=["--preset", "chicago-paper", "--workers", "1"])
    try:
        d.start()
        c = d.client()
        done_id = c.post("/v1/plans", json={**PLANE, "method": "seed"}).json()["id"]
        assert wait_state(c, f"/v1/plans/{done_id}", FINAL, 120)["state"] == "done"
        # one worker: the first optimal plan runs, the next two wait in the queue
        running = c.post("/v1/plans", json=PLANE).json()["id"]
        queued = [c.post("/v1/plans", json={**FLOWN, "scenario": s}).json()["id"]
                  for s in ("heading", "speed")]
        wait_state(c, f"/v1/plans/{running}", ("planning",), 60)
        d.kill9()
        assert d.wait_group_gone(10), f"workers outlived the daemon: {d.children()}"

        d.start()
        c = d.client()
        assert c.get(f"/v1/plans/{done_id}").json()["state"] == "done"
        assert c.get(f"/v1/plans/{done_id}/files/mission.plan").status_code == 200
        body = c.get(f"/v1/plans/{running}").json()
        assert body["state"] == "interrupted" and body["plan"] is None, body
        for pid in queued:  # resumed after the restart
            assert wait_state(c, f"/v1/plans/{pid}", FINAL, 180)["state"] == "done"

        wait_vehicle(c, 2)
        up_id = c.post(f"/v1/plans/{done_id}/upload",
                       json={"system_id": 2, "fence": True}).json()["id"]
        wait_state(c, f"/v1/uploads/{up_id}", ("uploading",), 30)
        time.sleep(0.3)
        mid = c.get(f"/v1/uploads/{up_id}").json()
        assert mid["state"] == "uploading", mid  # still running when the daemon dies
        d.kill9()
        assert d.wait_group_gone(10)

        d.start()
        c = d.client()
        up = c.get(f"/v1/uploads/{up_id}").json()
        assert up["state"] == "interrupted" and not up["verified"], up
        states = {p["id"]: p["state"] for p in c.get("/v1/plans").json()["plans"]}
        assert states == {done_id: "done", running: "interrupted", queued[0]: "done",
                          queued[1]: "done"}
        kinds = [e["kind"] for e in c.get("/v1/events", params={"limit": 5000}).json()["events"]]
        assert kinds.count("daemon.start") == 3 and "upload.interrupted" in kinds
        assert "upload.done" not in kinds
        # the vehicle is still usable: the same upload again completes, verified
        wait_vehicle(c, 2)
        assert vehicle(c, 2)["mission"]["plan_id"] is None  # the interrupted upload never counts
        again = c.post(f"/v1/plans/{done_id}/upload", json={"system_id": 2}).json()["id"]
        assert wait_state(c, f"/v1/uploads/{again}", UP_FINAL, 60)["state"] == "done"
        # after one more restart the vehicle's mission is still attributed to its plan
        d.stop()
        d.start()
        c = d.client()
        v = wait_vehicle(c, 2)
        assert v["mission"]["plan_id"] == done_id and v["mission"]["total_items"] > 2
    finally:
        d.close()


def test_two_vehicles_get_different_plans(tmp_path: Path, chicago: Path, sims) -> None:
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport
    from gcs_planner.mission import read_qgc_plan

    s1, s2 = sims(11, speedup=20.0), sims(12, speedup=20.0)
    d = DaemonProcess(chicago, tmp_path / "data", connections=[s1.gcs_connection,
                                                               s2.gcs_connection],
                      extra_args=["--preset", "chicago-paper"])
    with d:
        c = d.client()
        wait_vehicle(c, 11)
        wait_vehicle(c, 12)
        a = c.post("/v1/plans", json={**PLANE, "method": "seed"}).json()["id"]
        b = c.post("/v1/plans", json={**PLANE, "method": "seed", "goal": "2000ft,2200ft"}
                   ).json()["id"]
        for pid in (a, b):
            assert wait_state(c, f"/v1/plans/{pid}", FINAL, 120)["state"] == "done"
        ups = {11: c.post(f"/v1/plans/{a}/upload", json={"system_id": 11}).json()["id"],
               12: c.post(f"/v1/plans/{b}/upload", json={"system_id": 12}).json()["id"]}
        for uid in ups.values():
            assert wait_state(c, f"/v1/uploads/{uid}", UP_FINAL, 60)["state"] == "done"
        vs = {v["system_id"]: v for v in c.get("/v1/vehicles").json()["vehicles"]}
        assert vs[11]["mission"]["plan_id"] == a and vs[12]["mission"]["plan_id"] == b
        assert vs[11]["link"] != vs[12]["link"]
        # what each autopilot holds, read back independently over a second GCS link
        for sim, pid in ((s1, a), (s2, b)):
            expected, _ = read_qgc_plan(d.data_dir / "plans" / pid / "mission.plan")
            with open_transport(sim.gcs_connection, source_system=254) as t:
                with HeartbeatSender(t):
                    got = MissionClient(t, sim.info["sysid"]).download()
            assert len(got) == len(expected.items)
            assert [(i.command, i.x, i.y) for i in got[1:]] == [
                (i.command, i.x, i.y) for i in expected.items[1:]]
        ma = read_qgc_plan(d.data_dir / "plans" / a / "mission.plan")[0].items
        mb = read_qgc_plan(d.data_dir / "plans" / b / "mission.plan")[0].items
        assert [(i.x, i.y) for i in ma] != [(i.x, i.y) for i in mb]


def test_link_comes_back_after_the_vehicle_restarts(tmp_path: Path, chicago: Path, sims) -> None:
    first = sims(21, speedup=5.0)
    port = int(first.gcs_connection.rsplit(":", 1)[1])
    d = DaemonProcess(chicago, tmp_path / "data", connections=[first.gcs_connection],
                      extra_args=["--preset", "chicago-paper", "--link-timeout", "1.5",
                                  "--workers", "1"])
    with d:
        c = d.client()
        wait_vehicle(c, 21)
        first.close()  # the vehicle (its radio) goes away
        wait_until(lambda: not vehicle(c, 21)["connected"], wall_s=60, poll_s=0.2,
                   what="vehicle 21 reported disconnected after its sim stopped")
        assert vehicle(c, 21)["last_heartbeat_age_s"] > 1.5
        sims(21, speedup=5.0, port=port)  # and comes back on the same address
        v = wait_vehicle(c, 21, timeout_s=20)
        assert v["connected"] and v["last_heartbeat_age_s"] < 2
        links = c.get("/v1/vehicles").json()["links"]
        assert links[0]["sessions"] >= 2 and len(links[0]["tlogs"]) >= 2
        kinds = [e.get("event") for e in d.log_events()]
        assert "link.lost" in kinds and kinds.count("link.open") >= 2
