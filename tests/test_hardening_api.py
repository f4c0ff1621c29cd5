"""Issue 18: the daemon's API limits — token before the body, size before parsing, strict JSON
and strict types, bounded 422 replies, 404 (not 500) for absurd file names — and the data
directory's file modes."""

from __future__ import annotations

import asyncio
import json
import os
import stat
from pathlib import Path
from types import SimpleNamespace

import pytest
from fastapi.testclient import TestClient

from gcs_planner.service.daemon.app import create_app
from gcs_planner.service.daemon.guard import MAX_BODY_BYTES, RequestGuard

TOKEN = "t0ken"


class StubDaemon:
    """Only what the POST handlers use: records the normalised requests."""

    def __init__(self) -> None:
        self.plans: list[dict] = []
        self.uploads: list[dict] = []

    def submit_plan(self, request, *, source):
        self.plans.append(request)
        return SimpleNamespace(id="p1", state=SimpleNamespace(value="queued"))

    def request_upload(self, plan_id, body, *, source):
        self.uploads.append(body)
        return SimpleNamespace(id="u1", state=SimpleNamespace(value="queued"))


@pytest.fixture()
def client():
    daemon = StubDaemon()
    with TestClient(create_app(daemon, TOKEN, manage_lifecycle=False)) as c:
        c.headers["Authorization"] = f"Bearer {TOKEN}"
        c.daemon = daemon
        yield c


GOOD = {"start": "61m,61m", "goal": "800m,800m", "method": "seed"}


def _post_raw(client, text: str, url: str = "/v1/plans"):
    return client.post(url, content=text.encode(), headers={"content-type": "application/json"})


def test_a_good_request_passes(client) -> None:
    r = client.post("/v1/plans", json={**GOOD, "options": {"radius": "68ft", "figures": False}})
    assert r.status_code == 202, r.text
    assert client.daemon.plans[0]["options"]["radius_m"] == pytest.approx(20.7264)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999", "1" * 400])
@pytest.mark.parametrize("where", ["radius", "time_scale", "lat"])
def test_non_finite_and_huge_numbers_give_422_not_500(client, literal: str, where: str) -> None:
    if where == "radius":
        text = json.dumps({**GOOD, "options": {"radius": 12.5}}).replace("12.5", literal)
        url = "/v1/plans"
    elif where == "time_scale":
        text = json.dumps({"system_id": 1, "time_scale": 12.5}).replace("12.5", literal)
        url = "/v1/plans/p1/upload"
    else:
        text = json.dumps({**GOOD, "start": {"lat_deg": 12.5, "lon_deg": -87.6}}).replace(
            "12.5", literal)
        url = "/v1/plans"
    r = _post_raw(client, text, url)
    assert r.status_code == 422, r.text
    assert len(r.content) < 1000 and "1111111111111111111111111" not in r.text
    assert client.daemon.plans == [] and client.daemon.uploads == []


@pytest.mark.parametrize("body, field", [
    ({"system_id": True}, "system_id"),
    ({"system_id": "1"}, "system_id"),
    ({"system_id": 1.0}, "system_id"),
    ({"system_id": 1, "fence": "no"}, "fence"),
    ({"system_id": 1, "start": 1}, "start"),
    ({"system_id": 1, "time_scale": "2"}, "time_scale"),
    ({"system_id": 1, "time_scale": True}, "time_scale"),
])
def test_upload_bodies_are_strictly_typed(client, body, field) -> None:
    r = client.post("/v1/plans/p1/upload", json=body)
    assert r.status_code == 422, r.text
    assert field in json.dumps(r.json()["detail"])
    assert client.daemon.uploads == []


@pytest.mark.parametrize("options, field", [
    ({"radius": True}, "radius"), ({"figures": "no"}, "figures"), ({"figures": 0}, "figures"),
    ({"radius": "1e10m"}, "radius"), ({"alt_cap": 1e308}, "alt_cap"),
    ({"safety_margin": "1e9m"}, "safety_margin"), ({"radius": "x" * 5000}, "radius"),
])
def test_plan_options_are_strict_and_bounded(client, options, field) -> None:
    r = client.post("/v1/plans", json={**GOOD, "options": options})
    assert r.status_code == 422, r.text
    assert field in json.dumps(r.json()["detail"]) and len(r.content) < 2000


def test_422_never_echoes_the_input(client) -> None:
    huge = {**GOOD, "start": "y" * 60_000}
    r = client.post("/v1/plans", json=huge)
    assert r.status_code == 422 and len(r.content) < 2000
    r = client.post("/v1/plans", json={**GOOD, "options": {f"k{i}": i for i in range(3000)}})
    assert r.status_code == 422 and len(r.content) < 10_000
    assert "input" not in r.json()["detail"][0]


def test_bodies_over_the_limit_get_413_before_parsing(client) -> None:
    big = json.dumps([0] * (MAX_BODY_BYTES // 2 + 10))
    r = _post_raw(client, big)
    assert r.status_code == 413 and len(r.content) < 500


def _asgi(guard: RequestGuard, headers: list[tuple[bytes, bytes]], chunks: list[bytes]):
    """Run one request through the middleware; returns (status, chunks the guard received)."""
    received = []
    sent = []
    it = iter(chunks)

    async def receive():
        chunk = next(it, None)
        received.append(chunk)
        if chunk is None:
            return {"type": "http.disconnect"}
        return {"type": "http.request", "body": chunk, "more_body": True}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": "/v1/plans", "headers": headers}
    asyncio.run(guard(scope, receive, send))
    return sent[0]["status"], received


def test_token_is_checked_before_one_byte_of_body_is_read() -> None:
    reached = []

    async def app(scope, receive, send):  # pragma: no cover - must not run
        reached.append(scope)

    guard = RequestGuard(app, token=TOKEN)
    hundred_mb = [(b"content-length", str(100 * 2**20).encode())]
    status, received = _asgi(guard, hundred_mb, [b"x" * 2**20] * 100)
    assert status == 401 and received == [] and reached == []
    status, received = _asgi(guard, hundred_mb + [(b"authorization", f"Bearer {TOKEN}".encode())],
                             [b"x" * 2**20] * 100)
    assert status == 413 and received == [] and reached == []
    # streamed without a length: counted as it comes, refused just past the limit
    status, received = _asgi(guard, [(b"authorization", f"Bearer {TOKEN}".encode()),
                                     (b"transfer-encoding", b"chunked")], [b"x" * 4096] * 1000)
    assert status == 413 and len(received) == MAX_BODY_BYTES // 4096 + 1 and reached == []


@pytest.fixture()
def real_daemon(tmp_path: Path):
    """A Daemon that is constructed (store, data dir) but never started: no workers, no links."""
    from gcs_planner.service.daemon.core import Daemon
    from gcs_planner.service.daemon.settings import DaemonSettings

    map_path = tmp_path / "map.geojson"
    map_path.write_text('{"type": "FeatureCollection", "features": []}')
    daemon = Daemon(DaemonSettings(map_path=map_path, data_dir=tmp_path / "data", workers=1))
    yield daemon
    daemon.store.close()


def test_absurd_file_names_give_404(real_daemon) -> None:
    real_daemon.store.insert_plan("p1", {"method": "seed"}, source="test")
    (real_daemon.plan_dir("p1")).mkdir(parents=True)
    (real_daemon.plan_dir("p1") / "plan.json").write_text("{}")
    with TestClient(create_app(real_daemon, TOKEN, manage_lifecycle=False)) as c:
        c.headers["Authorization"] = f"Bearer {TOKEN}"
        assert c.get("/v1/plans/p1/files/plan.json").status_code == 200
        for name in ("a" * 5000, "b" * 256, "%C3%A9" * 200):
            r = c.get(f"/v1/plans/p1/files/{name}")
            assert r.status_code == 404, (len(name), r.status_code)
            assert len(r.content) < 400


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_data_dir_is_700_and_its_files_600(real_daemon, tmp_path: Path) -> None:
    from gcs_planner.link.pymavlink_transport import TlogWriter
    from gcs_planner.service.daemon.datadir import write_private_text

    data = real_daemon.settings.data_dir
    real_daemon.store.insert_plan("p1", {"method": "seed"}, source="test")  # WAL + SHM exist
    assert _mode(data) == 0o700 and _mode(real_daemon.settings.plans_dir) == 0o700
    db = data / "gcs-planner.db"
    for p in (db, db.with_name(db.name + "-wal"), db.with_name(db.name + "-shm")):
        assert p.exists() and _mode(p) == 0o600, (p, oct(_mode(p)))
    write_private_text(data / "daemon.json", "{}")
    assert _mode(data / "daemon.json") == 0o600
    writer = TlogWriter(real_daemon.settings.tlog_dir / "x.tlog")
    writer.write(b"\xfd")
    writer.close()
    assert _mode(real_daemon.settings.tlog_dir / "x.tlog") == 0o600
    # an existing, too-open data dir is tightened
    loose = tmp_path / "loose"
    loose.mkdir(mode=0o755)
    os.chmod(loose, 0o755)
    from gcs_planner.service.daemon.datadir import private_dir

    private_dir(loose)
    assert _mode(loose) == 0o700
