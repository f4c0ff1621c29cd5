"""The daemon as a real process with the real plan pipeline on the embedded Chicago map.

One daemon (``--preset chicago-paper``, 2 planning workers) serves the auth, validation, path
traversal, load and shutdown checks; the crash test runs its own daemons.  Vehicles are in
test_service_integration.py.
"""

from __future__ import annotations

import concurrent.futures as cf
import http.client
import json
from pathlib import Path

import pytest

from gcs_planner.maps import default_geodata_dir
from gcs_planner.service.daemon.testing import CLIENT_TIMEOUT_S, DaemonProcess, wait_state
from sim.testing import wait_until

pytestmark = [pytest.mark.slow, pytest.mark.integration]

FINAL = ("done", "failed", "interrupted")


@pytest.fixture(scope="module")
def daemon(repo_dir: Path, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("daemon")
    d = DaemonProcess(default_geodata_dir() / "chicago_loop.geojson", tmp / "data",
                      extra_args=["--preset", "chicago-paper", "--workers", "2"])
    with d:
        yield d
    assert d.wait_group_gone(10), f"daemon left processes behind: {d.children()}"


def raw_get(d: DaemonProcess, path: str, token: str | None) -> tuple[int, bytes]:
    """A GET with the path sent byte for byte (no client-side normalisation of ``..``)."""
    host, port = d.url.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=CLIENT_TIMEOUT_S)
    try:
        conn.putrequest("GET", path, skip_accept_encoding=True)
        if token is not None:
            conn.putheader("Authorization", f"Bearer {token}")
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


def tower_point(d: DaemonProcess) -> str:
    """A point inside one of the preset's obstacles, as 'X,Y' with units."""
    from gcs_planner.service.daemon.checks import EndpointChecker

    om = EndpointChecker(str(d.map_path), "chicago-paper").obstacle_map
    p = om.obstacles[0].representative_point()
    return f"{p.x:.2f}m,{p.y:.2f}m"


def test_token_file_and_bind(daemon: DaemonProcess) -> None:
    token_file = daemon.data_dir / "api-token"
    assert token_file.stat().st_mode & 0o777 == 0o600
    assert daemon.url.startswith("http://127.0.0.1:")
    assert "API token" in daemon.log_text() and daemon.token in daemon.log_text()


def _nice(pid: int) -> int:
    # /proc/PID/stat: field 19 is the nice value (fields counted after the command's ")")
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def test_planning_workers_run_below_the_daemons_priority(daemon: DaemonProcess) -> None:
    """The API and the vehicle links live in the daemon's process; planning yields to them."""
    from gcs_planner.service.daemon.jobs import WORKER_NICE

    main_pid = daemon.proc.pid

    def spawned() -> list[int]:  # the pool's spawned processes (not its resource tracker)
        return [p for p in daemon.children() if p != main_pid
                and b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()]

    want = min(19, _nice(main_pid) + WORKER_NICE)
    # each worker lowers its priority in the pool's initializer, once it has started up
    workers = wait_until(lambda: (w if len(w := spawned()) >= 2
                                  and all(_nice(p) == want for p in w) else None),
                         wall_s=120, what=f"two planning workers at nice {want}")
    assert main_pid not in workers


def test_auth_validation_and_traversal(daemon: DaemonProcess) -> None:
    anon = daemon.client(token=None)
    assert anon.get("/v1/plans").status_code == 401
    assert anon.get("/openapi.json").status_code == 401
    assert anon.post("/v1/plans", json={"preset": "chicago-paper"}).status_code == 401
    assert daemon.client(token="not-the-token").get("/v1/vehicles").status_code == 401
    c = daemon.client()
    spec = c.get("/openapi.json").json()
    assert "/v1/plans/{plan_id}/upload" in spec["paths"]
    r = c.post("/v1/plans", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code in (400, 422) and "json" in r.text.lower()
    r = c.post("/v1/plans", json={"start": "41.9,-87.6", "goal": "95,-87.6"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "goal"]
    r = c.post("/v1/plans", json={"preset": "chicago-paper", "start": "200ft,two hundred"})
    assert r.status_code == 422 and "start" in json.dumps(r.json()["detail"])
    # positions the planner would reject (outside the area, inside a tower) are refused at
    # once, naming the field and the distance
    r = c.post("/v1/plans", json={"preset": "chicago-paper", "goal": "-500m,-500m"})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "goal"]
    assert "outside the area of interest by 707.11 m" in r.json()["detail"][0]["msg"]
    tower = tower_point(daemon)
    r = c.post("/v1/plans", json={"preset": "chicago-paper", "start": tower})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "start"]
    assert "inside obstacle" in r.json()["detail"][0]["msg"]
    # a finished plan's files, and traversal attempts sent raw
    r = c.post("/v1/plans", json={"preset": "chicago-paper", "method": "seed"})
    plan_id = r.json()["id"]
    body = wait_state(c, f"/v1/plans/{plan_id}", FINAL, 60)
    assert body["state"] == "done", body
    assert set(body["files"]) >= {"plan.json", "trajectory.csv", "path.geojson", "mission.plan",
                                  "mission.waypoints", "mission.kml", "plan.png"}
    assert body["plan"]["status"] == "ok" and body["plan"]["mission"]["items"] > 2
    for name in body["files"]:
        r = c.get(f"/v1/plans/{plan_id}/files/{name}")
        assert r.status_code == 200 and len(r.content) > 0, name
    assert c.get(f"/v1/plans/{plan_id}/files/plan.json").json() == body["plan"]
    for path in [f"/v1/plans/{plan_id}/files/../../api-token",
                 f"/v1/plans/{plan_id}/files/..%2F..%2Fapi-token",
                 f"/v1/plans/{plan_id}/files/%2e%2e%2f%2e%2e%2fapi-token",
                 f"/v1/plans/{plan_id}/files/..%5c..%5capi-token",
                 f"/v1/plans/{plan_id}/files/%2Fetc%2Fpasswd",
                 f"/v1/plans/{plan_id}/files/..",
                 f"/v1/plans/{plan_id}/files/nope.txt"]:
        status, content = raw_get(daemon, path, daemon.token)
        assert status == 404, (path, status)
        assert daemon.token.encode() not in content
    # an upload body with a bad field names it
    r = c.post(f"/v1/plans/{plan_id}/upload", json={"system_id": 1, "mode": "teleport"})
    assert r.status_code == 422 and "mode" in r.text


def test_fifty_requests_at_once_all_complete(daemon: DaemonProcess) -> None:
    c = daemon.client()
    req = {"preset": "chicago-paper", "method": "seed", "options": {"figures": False}}
    with cf.ThreadPoolExecutor(max_workers=10) as pool:
        responses = list(pool.map(lambda i: c.post("/v1/plans", json={
            **req, "start": f"{61 + i % 5}m,61m"}), range(50)))
    assert all(r.status_code == 202 for r in responses)
    ids = {r.json()["id"] for r in responses}
    assert len(ids) == 50
    states: dict[str, str] = {}

    def all_final() -> bool:
        states.clear()
        states.update({p["id"]: p["state"] for p in c.get("/v1/plans").json()["plans"]
                       if p["id"] in ids})
        return all(s in FINAL for s in states.values())

    wait_until(all_final, wall_s=300, poll_s=0.2, what="all 50 plans in a final state")
    assert sorted(set(states.values())) == ["done"], states
    statuses = {json.loads((daemon.data_dir / "plans" / i / "plan.json").read_text())["status"]
                for i in ids}
    assert statuses == {"ok"}
    # structured logs: one JSON line per event, carrying the plan id
    done_events = [e for e in daemon.log_events() if e.get("event") == "plan.done"]
    assert ids <= {e.get("plan_id") for e in done_events}


def test_sigterm_is_graceful_and_leaves_nothing(repo_dir: Path, tmp_path: Path) -> None:
    d = DaemonProcess(default_geodata_dir() / "chicago_loop.geojson", tmp_path / "data",
                      extra_args=["--preset", "chicago-paper", "--workers", "1"])
    with d:
        c = d.client()
        pid = c.post("/v1/plans", json={"preset": "chicago-paper", "method": "seed"}).json()["id"]
        wait_state(c, f"/v1/plans/{pid}", ("planning", *FINAL), 60)
        rc = d.stop()
        assert rc in (0, -15)
        assert d.wait_group_gone(10), d.children()
        kinds = [e.get("event") for e in d.log_events()]
        assert "daemon.stopping" in kinds and "daemon.stopped" in kinds
        # the plan that was running when SIGTERM came finished before the daemon exited
        d.start()
        assert d.client().get(f"/v1/plans/{pid}").json()["state"] == "done"


def test_the_api_socket_queues_connections_before_the_server_serves() -> None:
    """``serve`` announces its address (daemon.json) before uvicorn serves the socket: the
    socket listens from the start, so a client that connects in that window waits instead of
    being refused (the cause of the API flight test's intermittent "connection refused")."""
    import socket

    from gcs_planner.service.cmd_serve import listening_socket

    sock = listening_socket("127.0.0.1", 0)
    try:
        with socket.create_connection(sock.getsockname(), timeout=5.0):
            pass  # accepted into the backlog, nobody serving yet
    finally:
        sock.close()
    bound_only = socket.socket(socket.AF_INET, socket.SOCK_STREAM)  # what serve used to hold
    try:
        bound_only.bind(("127.0.0.1", 0))
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(bound_only.getsockname(), timeout=5.0).close()
    finally:
        bound_only.close()
