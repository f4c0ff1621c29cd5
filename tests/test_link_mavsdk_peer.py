"""Independent peer: upload a mission and a fence over real UDP loopback to an autopilot
implemented by the ``mavsdk`` package (its mission_raw_server plugin, run in a subprocess), and
check that what that autopilot received equals the plan.

Run as a script (``python tests/test_link_mavsdk_peer.py PORT``) this file *is* the autopilot: it
connects ``udpout://127.0.0.1:PORT`` and prints one JSON line per incoming transfer.
"""

from __future__ import annotations

import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.sim


def serve(port: int, lifetime_s: float) -> None:  # pragma: no cover - runs in the subprocess
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw_server import MissionRawServer

    cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    sdk = Mavsdk(cfg)
    sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
    server = MissionRawServer(sdk.server_component())

    def on_incoming(result, plan, _ud) -> None:
        items = [vars(i) for i in plan.mission_items]
        print(json.dumps({"event": "incoming", "result": result.name, "items": items}),
              flush=True)

    server.subscribe_incoming_mission(on_incoming)
    print(json.dumps({"event": "ready", "system_id": cfg.system_id}), flush=True)
    end = time.monotonic() + lifetime_s
    try:
        while time.monotonic() < end:
            line = sys.stdin.readline()
            if not line:  # parent closed stdin: stop
                break
    finally:
        sdk.destroy()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MavsdkAutopilot:
    """The subprocess autopilot; ``events`` yields its JSON lines."""

    def __init__(self, port: int) -> None:
        env = dict(os.environ)
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), str(port)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            text=True, env=env,
        )
        self.events: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.strip()
            if line.startswith("{"):
                self.events.put(json.loads(line))

    def next_event(self, kind: str, timeout_s: float = 90.0) -> dict:
        """The next ``kind`` event; a generous wall deadline (starting mavsdk_server and its
        mission server takes seconds of CPU, longer on a loaded machine) that names it."""
        end = time.monotonic() + timeout_s
        while True:
            remaining = end - time.monotonic()
            try:
                if remaining <= 0:
                    raise queue.Empty
                ev = self.events.get(timeout=remaining)
            except queue.Empty:
                raise AssertionError(f"no {kind!r} event from the MAVSDK autopilot in "
                                     f"{timeout_s:g} s") from None
            if ev["event"] == kind:
                return ev

    def stop(self) -> None:
        try:
            if self.proc.stdin:
                self.proc.stdin.close()
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)


@pytest.fixture()
def mavsdk_peer():
    pytest.importorskip("mavsdk")
    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport

    port = _free_udp_port()
    transport = open_transport(f"udpin:127.0.0.1:{port}")
    hb = HeartbeatSender(transport).start()
    peer = MavsdkAutopilot(port)
    try:
        peer.next_event("ready")
        yield transport, peer
    finally:
        hb.stop()
        peer.stop()
        transport.close()
    assert peer.proc.poll() is not None


@pytest.fixture()
def lossy_mavsdk_peer():
    """The MAVSDK autopilot behind a relay losing 20 % of the datagrams in each direction."""
    pytest.importorskip("mavsdk")
    from tests_loss_relay import LossyRelay

    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport

    port = _free_udp_port()
    transport = open_transport(f"udpin:127.0.0.1:{port}")
    hb = HeartbeatSender(transport).start()
    relay = LossyRelay(port, loss=0.2, seed=18).start()
    peer = MavsdkAutopilot(relay.peer_port)
    try:
        peer.next_event("ready")
        yield transport, peer, relay
    finally:
        hb.stop()
        peer.stop()
        relay.stop()
        transport.close()


def _plan_items():
    from gcs_planner.mission.items import MavCmd, MavFrame, MissionItem, MissionType

    mission = [MissionItem(0, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_TAKEOFF, current=1,
                           param1=15.0, x=418_790_000, y=-876_330_000, z=183.0)]
    for seq in range(1, 6):
        mission.append(MissionItem(seq, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_WAYPOINT,
                                   param2=20.0, x=418_790_000 + 4321 * seq,
                                   y=-876_330_000 + 2345 * seq, z=183.0 + 0.25 * seq))
    mission.append(MissionItem(6, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_LOITER_UNLIM,
                               param3=68.0, x=418_830_000, y=-876_310_000, z=183.0))
    poly = [(418_800_000, -876_320_000), (418_805_000, -876_320_000),
            (418_805_000, -876_314_000), (418_800_000, -876_314_000)]
    fence = [MissionItem(i, MavFrame.GLOBAL_INT, MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                         param1=4.0, x=x, y=y, mission_type=MissionType.FENCE)
             for i, (x, y) in enumerate(poly)]
    return tuple(mission), tuple(fence)


FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3",
          "param4", "x", "y", "z", "mission_type")


def _as_tuple(item) -> tuple:
    return tuple(float(getattr(item, f)) if f.startswith("param") or f == "z"
                 else int(getattr(item, f)) for f in FIELDS)


def _received_tuple(d: dict) -> tuple:
    return tuple(float(d[f]) if f.startswith("param") or f == "z" else int(d[f]) for f in FIELDS)


def test_mission_and_fence_upload_to_mavsdk_autopilot(mavsdk_peer):
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.vehicle import wait_vehicle

    transport, peer = mavsdk_peer
    info = wait_vehicle(transport, timeout_s=10.0)
    client = MissionClient(transport, info.system_id, info.component_id)
    mission, fence = _plan_items()

    res = client.upload_verified(mission)
    assert res.verified and res.count == len(mission)
    got = peer.next_event("incoming")
    assert got["result"] == "SUCCESS"
    assert [_received_tuple(d) for d in got["items"]] == [_as_tuple(i) for i in mission]

    res = client.upload_verified(fence)
    assert res.verified and res.count == len(fence)
    got = peer.next_event("incoming")
    assert got["result"] == "SUCCESS"
    assert [_received_tuple(d) for d in got["items"]] == [_as_tuple(i) for i in fence]


def test_mission_without_one_current_item_is_normalised(mavsdk_peer):
    """MAVSDK's mission_raw *client* refuses uploads where not exactly one item has
    current=1 (its CurrentInvalid check); its server stores whatever comes.  Our client sends
    exactly one current item (seq 0) by default, and the flags as given on request."""
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.vehicle import wait_vehicle

    transport, peer = mavsdk_peer
    info = wait_vehicle(transport, timeout_s=10.0)
    mission, _ = _plan_items()
    two_current = tuple(i.with_seq(i.seq, current=1 if i.seq < 2 else 0) for i in mission)
    client = MissionClient(transport, info.system_id, info.component_id)

    res = client.upload_verified(two_current)
    assert res.verified and res.notes
    got = peer.next_event("incoming")
    assert [d["current"] for d in got["items"]] == [1] + [0] * (len(mission) - 1)

    client.upload(two_current, normalize_current=False)
    got = peer.next_event("incoming")
    assert [d["current"] for d in got["items"]] == [1, 1] + [0] * (len(mission) - 2)


@pytest.mark.slow
def test_uploads_to_mavsdk_at_20_percent_loss_both_ways_verify(lossy_mavsdk_peer):
    """Issue 18: at 20 % loss each way, at least 9 of 10 verified uploads to MAVSDK's
    mission_raw_server, each equal to what that autopilot reports it received."""
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.vehicle import wait_vehicle

    transport, peer, relay = lossy_mavsdk_peer
    info = wait_vehicle(transport, timeout_s=20.0)
    mission, _ = _plan_items()
    verified = 0
    outcomes = []
    for run in range(10):
        run_items = tuple(i.__class__(**{**vars(i), "z": i.z + run}) for i in mission)
        client = MissionClient(transport, info.system_id, info.component_id)
        try:
            res = client.upload_verified(run_items)
        except Exception as exc:  # a clean, stated failure counts as not verified
            outcomes.append(type(exc).__name__)
            continue
        assert res.verified
        outcomes.append("verified")
        # what MAVSDK itself says it stored: the last SUCCESS event with this run's items
        want = [_as_tuple(i) for i in run_items]
        got = None
        while got != want:
            ev = peer.next_event("incoming", timeout_s=30.0)
            if ev["result"] == "SUCCESS":
                got = [_received_tuple(d) for d in ev["items"]]
        verified += 1
    assert relay.dropped[0] > 0 and relay.dropped[1] > 0
    assert verified >= 9, outcomes


if __name__ == "__main__":  # pragma: no cover
    serve(int(sys.argv[1]), float(sys.argv[2]) if len(sys.argv) > 2 else 900.0)
