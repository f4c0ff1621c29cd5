"""The daemon's HTTP API in-process (FastAPI TestClient) with a stand-in planning runner.

The planning pool is real (spawned worker processes with an initializer); only the work they do
is a stand-in, so these tests exercise auth, validation, path safety, persistence, recovery and
the inbox quickly.  The real pipeline and real vehicles are in test_service_integration.py.
"""

from __future__ import annotations

import json
import os
import stat
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from gcs_planner.errors import NoPathError
from gcs_planner.service.daemon.app import create_app
from gcs_planner.service.daemon.auth import TOKEN_FILE_NAME, load_or_create_token
from gcs_planner.service.daemon.core import Daemon
from gcs_planner.service.daemon.settings import DaemonSettings
from gcs_planner.service.daemon.store import PlanState, Store, UploadState
from sim.testing import wait_until

pytestmark = pytest.mark.integration


# --------------------------------------------------------------------------- stand-in worker
def standin_init(map_path: str, preset: str | None) -> dict:
    """Worker initializer stand-in: 'loads' the map once per worker and remembers it."""
    return {"map_path": map_path, "pid": os.getpid(), "loaded_at": time.time()}


def standin_run(context: dict, request: dict, out_dir: Path, progress) -> dict:
    """Plan stand-in: x_m == 666 → no path; x_m == 777 → unverified; else a verified plan
    (x_m == 555: a second, final progress report at once, which the worker's 0.2 s throttle
    keeps off the progress queue)."""
    start = request.get("start") or {}
    progress({"stage": "seed", "fraction": 0.5, "message": "stand-in"})
    if start.get("x_m") == 555.0:
        progress({"stage": "outputs", "fraction": 1.0, "message": "stand-in"})
    if start.get("x_m") == 666.0:
        raise NoPathError("no channel wide enough at 20.7 m", radius_m=20.7)
    verified = start.get("x_m") != 777.0
    plan_json = {
        "status": "ok" if verified else "seed-only",
        "method": request["method"],
        "optimal": {"verified": verified} if request["method"] == "optimal" else None,
        "worker_pid": context["pid"],
        "request": request,
    }
    (out_dir / "plan.json").write_text(json.dumps(plan_json))
    (out_dir / "trajectory.csv").write_text("t_s,x_m,y_m\n0,0,0\n")
    return {"status": plan_json["status"], "verified": verified, "plan_json": plan_json,
            "files": ["plan.json", "trajectory.csv"]}


def make_daemon(data_dir: Path, map_path: Path, **kw) -> Daemon:
    settings = DaemonSettings(map_path=map_path, data_dir=data_dir, workers=1, **kw)
    return Daemon(settings, init_fn=standin_init, run_fn=standin_run)


@pytest.fixture()
def map_file(tmp_path: Path) -> Path:
    p = tmp_path / "map.geojson"
    p.write_text('{"type": "FeatureCollection", "features": []}')
    return p


@pytest.fixture()
def api(tmp_path: Path, map_file: Path):
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    token, created = load_or_create_token(data_dir)
    assert created
    daemon = make_daemon(data_dir, map_file, inbox_dir=tmp_path / "inbox", inbox_poll_s=0.1)
    with TestClient(create_app(daemon, token)) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        yield client, daemon, token, data_dir


def wait_plan(client: TestClient, plan_id: str, timeout_s: float = 180.0) -> dict:
    """The plan's body once it has ended (a generous wall deadline: workers are processes)."""
    def ended():
        body = client.get(f"/v1/plans/{plan_id}").json()
        return body if body["state"] in ("done", "failed", "interrupted") else None

    return wait_until(ended, wall_s=timeout_s, what=f"plan {plan_id} ended")


def token_text(data_dir: Path) -> str:
    return (data_dir / TOKEN_FILE_NAME).read_text().strip()


GOOD = {"start": "10m,20m", "goal": {"x_m": 300, "y_m": "400ft"}, "method": "seed"}


def test_token_file_is_private_and_reused(tmp_path: Path) -> None:
    token, created = load_or_create_token(tmp_path)
    assert created and len(token) >= 40
    mode = stat.S_IMODE((tmp_path / TOKEN_FILE_NAME).stat().st_mode)
    assert mode == 0o600
    again, created_again = load_or_create_token(tmp_path)
    assert again == token and not created_again
    os.chmod(tmp_path / TOKEN_FILE_NAME, 0o644)
    with pytest.raises(Exception, match="mode 644"):
        load_or_create_token(tmp_path)


def test_every_route_needs_the_token(api) -> None:
    client, _daemon, token, _ = api
    for method, url in [("get", "/v1/plans"), ("get", "/v1/vehicles"), ("get", "/openapi.json"),
                        ("post", "/v1/plans"), ("get", "/v1/plans/p-x/files/plan.json"),
                        ("get", "/v1/uploads/u-x")]:
        r = getattr(client, method)(url, headers={"Authorization": ""})
        assert r.status_code == 401, (method, url, r.status_code)
        r = getattr(client, method)(url, headers={"Authorization": "Bearer wrong" + token[:5]})
        assert r.status_code == 401, (method, url)
    r = client.get("/openapi.json")
    assert r.status_code == 200
    paths = r.json()["paths"]
    for p in ("/v1/plans", "/v1/plans/{plan_id}", "/v1/plans/{plan_id}/files/{name}",
              "/v1/plans/{plan_id}/upload", "/v1/uploads/{upload_id}", "/v1/vehicles"):
        assert p in paths


@pytest.mark.parametrize(
    "body, field",
    [
        ({"start": "91.5,10", "goal": "41.88,-87.63"}, "start"),
        ({"start": "41.88,-87.63", "goal": "41.88,-187.63"}, "goal"),
        ({"start": "10m,twenty", "goal": "1m,1m"}, "start"),
        ({"start": {"lat": 1, "lon": 2}, "goal": "1m,1m"}, "start"),
        ({"start": "1m,1m", "goal": "2m,2m", "method": "fast"}, "method"),
        ({"start": "1m,1m", "goal": "2m,2m", "methd": "seed"}, "methd"),
        ({"start": "1m,1m", "goal": "2m,2m", "options": {"radius": "-3ft"}}, "radius"),
        ({"start": "1m,1m", "goal": "2m,2m", "options": {"radius": "3 parsecs"}}, "radius"),
        ({"goal": "2m,2m"}, "start"),
    ],
)
def test_bad_bodies_give_422_naming_the_field(api, body, field) -> None:
    client = api[0]
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    named = [str(x) for d in detail for x in d["loc"]] + [d["msg"] for d in detail]
    assert any(field in n for n in named), detail


def test_malformed_json_is_rejected(api) -> None:
    client = api[0]
    r = client.post("/v1/plans", content=b'{"start": "1m,1m", ', headers={
        "Content-Type": "application/json"})
    assert r.status_code in (400, 422)
    assert "json" in r.text.lower()
    r = client.post("/v1/plans/p-nope/upload", json={"system_id": 0})
    assert r.status_code == 422 and "system_id" in r.text


def test_a_finished_plan_shows_its_final_progress(api) -> None:
    """The queue's progress reports are throttled and can trail the result: the result carries
    the last report, and a done plan shows it (never an earlier stage, never none)."""
    client, _daemon, _token, _ = api
    plan_id = client.post("/v1/plans", json={**GOOD, "start": "555m,20m"}).json()["id"]
    body = wait_plan(client, plan_id)
    assert body["state"] == "done"
    assert body["progress"] == {"stage": "outputs", "fraction": 1.0, "message": "stand-in"}


def test_plan_lifecycle_files_and_traversal(api) -> None:
    client, daemon, _token, data_dir = api
    r = client.post("/v1/plans", json=GOOD)
    assert r.status_code == 202
    plan_id = r.json()["id"]
    body = wait_plan(client, plan_id)
    assert body["state"] == "done" and body["verified"] is True
    assert body["plan"]["status"] == "ok"
    assert body["request"]["start"] == {"x_m": 10.0, "y_m": 20.0}
    assert body["request"]["goal"]["y_m"] == pytest.approx(121.92)
    assert body["progress"]["stage"] == "seed"
    r = client.get(f"/v1/plans/{plan_id}/files/trajectory.csv")
    assert r.status_code == 200 and r.text.startswith("t_s,")
    assert client.get(f"/v1/plans/{plan_id}/files/plan.json").json()["status"] == "ok"
    (data_dir / "secret.txt").write_text("TOP-SECRET-CONTENT")
    for name in ["../../secret.txt", "..%2F..%2Fsecret.txt", "%2e%2e%2f%2e%2e%2fsecret.txt",
                 "nonexistent.csv", "..%5C..%5Csecret.txt", "%00plan.json",
                 f"..%2F..%2F{TOKEN_FILE_NAME}"]:
        r = client.get(f"/v1/plans/{plan_id}/files/{name}")
        assert r.status_code == 404, (name, r.status_code)
        assert "TOP-SECRET-CONTENT" not in r.text and token_text(data_dir) not in r.text
    # the same names straight to the resolver (no client-side URL normalisation), and a
    # symlink planted in the plan folder that points outside it
    from gcs_planner.service.daemon.core import NotFound

    (daemon.plan_dir(plan_id) / "link.txt").symlink_to(data_dir / "secret.txt")
    for name in ["..", ".", "../../secret.txt", "..\\..\\secret.txt", "/etc/passwd", "",
                 "a\x00b", "link.txt", f"../../{TOKEN_FILE_NAME}"]:
        with pytest.raises(NotFound):
            daemon.plan_file(plan_id, name)
    assert client.get(f"/v1/plans/{plan_id}/files/link.txt").status_code == 404
    assert client.get("/v1/plans/p-unknown").status_code == 404
    assert client.get("/v1/plans/p-unknown/files/plan.json").status_code == 404
    events = client.get("/v1/events", params={"plan_id": plan_id}).json()["events"]
    kinds = [e["kind"] for e in events]
    assert kinds[0] == "plan.queued" and "plan.planning" in kinds and kinds[-1] == "plan.done"


def test_failed_and_unverified_plans_are_never_uploaded(api) -> None:
    client = api[0]
    bad = client.post("/v1/plans", json={**GOOD, "start": "666m,1m"}).json()["id"]
    unverified = client.post("/v1/plans", json={**GOOD, "start": "777m,1m",
                                                "method": "optimal"}).json()["id"]
    b = wait_plan(client, bad)
    assert b["state"] == "failed" and "NoPathError" in b["error"] and "20.7" in b["error"]
    u = wait_plan(client, unverified)
    assert u["state"] == "done" and u["verified"] is False
    for pid in (bad, unverified):
        r = client.post(f"/v1/plans/{pid}/upload", json={"system_id": 1})
        assert r.status_code == 409, r.text
    assert client.post("/v1/plans/p-none/upload", json={"system_id": 1}).status_code == 404


def test_store_recovery_is_truthful(tmp_path: Path) -> None:
    store = Store(tmp_path / "db.sqlite")
    assert store.journal_mode == "wal"
    store.insert_plan("p-a", {"method": "seed"}, source="api")
    store.insert_plan("p-b", {"method": "seed"}, source="api")
    store.insert_plan("p-c", {"method": "seed"}, source="api")
    store.set_plan_state("p-a", PlanState.PLANNING)
    store.set_plan_state("p-c", PlanState.DONE, status="ok", verified=True, plan_json={"a": 1})
    store.insert_upload("u-1", "p-c", {"system_id": 1}, source="api")
    store.set_upload_state("u-1", UploadState.UPLOADING)
    store.close()  # as if killed: nothing else is written
    store = Store(tmp_path / "db.sqlite")
    queued, uploads = store.recover()
    assert [p.id for p in queued] == ["p-b"] and uploads == []
    assert store.get_plan("p-a").state is PlanState.INTERRUPTED
    assert store.get_plan("p-c").state is PlanState.DONE
    assert store.get_plan("p-c").plan_json == {"a": 1}
    assert store.get_upload("u-1").state is UploadState.INTERRUPTED


def test_restart_serves_finished_plans_and_resumes_queued(tmp_path: Path, map_file: Path) -> None:
    data_dir = tmp_path / "data"
    token, _ = load_or_create_token(data_dir.parent)
    daemon = make_daemon(data_dir, map_file)
    with TestClient(create_app(daemon, token)) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        done_id = client.post("/v1/plans", json=GOOD).json()["id"]
        wait_plan(client, done_id)
    # a request queued by a daemon that died before running it
    store = Store(data_dir / "gcs-planner.db")
    store.insert_plan("p-queued", {**GOOD, "start": {"x_m": 1.0, "y_m": 2.0},
                                   "goal": {"x_m": 3.0, "y_m": 4.0}, "preset": None,
                                   "options": {}}, source="api")
    store.insert_plan("p-running", {"method": "seed"}, source="api")
    store.set_plan_state("p-running", PlanState.PLANNING)
    store.close()
    daemon = make_daemon(data_dir, map_file)
    with TestClient(create_app(daemon, token)) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        assert client.get(f"/v1/plans/{done_id}").json()["state"] == "done"
        assert client.get(f"/v1/plans/{done_id}/files/trajectory.csv").status_code == 200
        assert client.get("/v1/plans/p-running").json()["state"] == "interrupted"
        assert wait_plan(client, "p-queued")["state"] == "done"


def test_inbox_moves_processed_files(api) -> None:
    client, daemon, _token, _ = api
    inbox = daemon.settings.inbox_dir
    (inbox / "good.json").write_text(json.dumps(GOOD))
    (inbox / "nopath.json").write_text(json.dumps({**GOOD, "start": "666m,0m"}))
    (inbox / "invalid.json").write_text(json.dumps({"start": "91,0", "goal": "1m,1m"}))
    wait_until(lambda: ((inbox / "done" / "good.json").exists()
                        and (inbox / "failed" / "nopath.json").exists()
                        and (inbox / "failed" / "invalid.json").exists()),
               wall_s=180, poll_s=0.1, what="the three inbox files moved to done/ and failed/")
    result = json.loads((inbox / "done" / "good.result.json").read_text())
    assert client.get(f"/v1/plans/{result['plan_id']}").json()["state"] == "done"
    err = json.loads((inbox / "failed" / "invalid.error.json").read_text())
    assert err["detail"][0]["loc"] == ["start"]
    err = json.loads((inbox / "failed" / "nopath.error.json").read_text())
    assert err["state"] == "failed" and "NoPathError" in err["error"]
    assert not list(inbox.glob("*.json")) and not list((inbox / "processing").iterdir())


def test_workers_load_the_context_once(api) -> None:
    client = api[0]
    ids = [client.post("/v1/plans", json=GOOD).json()["id"] for _ in range(6)]
    pids = {wait_plan(client, i)["plan"]["worker_pid"] for i in ids}
    assert len(pids) == 1  # one worker (workers=1) served all: its context was reused


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--map", "/nonexistent.geojson"], "--map"),
        (["--connect", "carrier-pigeon:1"], "connection"),
        (["--listen", "127.0.0.1"], "--listen"),
        (["--listen", "127.0.0.1:99999"], "--listen"),
        (["--signing-key", "abc"], "--signing-key"),
        (["--auto-upload", "0"], "--auto-upload"),
    ],
)
def test_serve_rejects_bad_flags_with_exit_2(tmp_path: Path, map_file: Path, capsys,
                                             argv, needle) -> None:
    from gcs_planner.service.cli import main

    base = ["serve", "--data-dir", str(tmp_path / "d")]
    if "--map" not in argv:
        base += ["--map", str(map_file)]
    assert main(base + argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_json_log_lines_carry_ids() -> None:
    import logging

    from gcs_planner.service.daemon.jsonlog import JsonLineFormatter

    record = logging.LogRecord("gcs_planner.service.daemon.events", logging.INFO, __file__, 1,
                               "upload.done", None, None)
    record.fields = {"event": "upload.done", "plan_id": "p-1", "upload_id": "u-2",
                     "system_id": 7, "data": {"verified": True}}
    line = JsonLineFormatter().format(record)
    assert "\n" not in line
    obj = json.loads(line)
    assert obj["event"] == "upload.done" and obj["plan_id"] == "p-1" and obj["system_id"] == 7
    assert obj["level"] == "info" and obj["t"].endswith("Z") and "message" not in obj
