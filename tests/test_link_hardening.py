"""Issue 18: links bind to the interface they name, configured system ids keep spoofed
vehicles out, and MAVLink 2 signing works for upload/fly (key, hint, spec timestamps)."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.errors import LinkError
from gcs_planner.link.pymavlink_transport import open_transport
from gcs_planner.units import signing_timestamp

KEY = bytes(range(32))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Peer:
    """A raw UDP 'vehicle' that sends HEARTBEATs as system ``sysid`` from its own socket."""

    def __init__(self, sysid: int, key: bytes | None = None, stamp: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp(time.time()) if stamp is None else stamp

    def heartbeat(self, port: int) -> None:
        msg = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                            0, 0, mav.MAV_STATE_ACTIVE, 3)
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))

    def received(self) -> int:
        n = 0
        while True:
            try:
                self.sock.recvfrom(65535)
                n += 1
            except (TimeoutError, BlockingIOError):
                return n

    def close(self) -> None:
        self.sock.close()


def _heartbeats(transport, seconds: float = 0.6) -> list[int]:
    end = time.monotonic() + seconds
    seen = []
    while time.monotonic() < end:
        msg = transport.recv(0.05)
        if msg is not None and msg.get_type() == "HEARTBEAT":
            seen.append(msg.get_srcSystem())
    return seen


def test_udpout_binds_the_loopback_interface() -> None:
    port = _free_port()
    with open_transport(f"udpout:127.0.0.1:{port}") as t:
        assert t.local_address[0] == "127.0.0.1"  # not 0.0.0.0: unreachable from other hosts


def test_configured_system_ids_keep_spoofed_vehicles_out() -> None:
    port = _free_port()
    vehicle, spoof_other_id, spoof_same_id = _Peer(1), _Peer(42), _Peer(1)
    with open_transport(f"udpin:127.0.0.1:{port}", system_ids=(1,)) as t:
        vehicle.heartbeat(port)
        assert _heartbeats(t, 0.3) == [1]
        for _ in range(3):
            spoof_other_id.heartbeat(port)
            spoof_same_id.heartbeat(port)
            vehicle.heartbeat(port)
        assert _heartbeats(t) == [1, 1, 1]  # only the pinned vehicle's
        assert t.dropped_foreign >= 6
        t.send(t.mav.heartbeat_encode(6, 8, 0, 0, 4))
        time.sleep(0.1)
        assert vehicle.received() == 1
        assert spoof_same_id.received() == 0 and spoof_other_id.received() == 0
    for p in (vehicle, spoof_other_id, spoof_same_id):
        p.close()


def test_without_system_ids_any_vehicle_is_heard() -> None:
    port = _free_port()
    a, b = _Peer(1), _Peer(42)
    with open_transport(f"udpin:127.0.0.1:{port}") as t:
        a.heartbeat(port)
        b.heartbeat(port)
        assert sorted(_heartbeats(t, 0.4)) == [1, 42]
    a.close()
    b.close()


def test_daemon_vehicle_manager_ignores_unconfigured_system_ids() -> None:
    from gcs_planner.link.fleet import VehicleManager

    port = _free_port()
    manager = VehicleManager([f"udpin:127.0.0.1:{port}"], tlog_dir=None, system_ids=(1,))
    vehicle, spoof = _Peer(1), _Peer(42)
    manager.start()
    try:
        assert manager.links[0].wait_open(5.0)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not manager.vehicles():
            vehicle.heartbeat(port)
            spoof.heartbeat(port)
            time.sleep(0.1)
        for _ in range(5):
            spoof.heartbeat(port)
            time.sleep(0.05)
        assert [v["system_id"] for v in manager.vehicles()] == [1]
    finally:
        manager.stop()
        vehicle.close()
        spoof.close()


def test_signed_transport_hears_only_its_key_and_signs_with_current_time() -> None:
    port = _free_port()
    signed, unsigned, other_key = _Peer(1, KEY), _Peer(2), _Peer(3, bytes(32))
    with open_transport(f"udpin:127.0.0.1:{port}", signing_key=KEY) as t:
        for p in (signed, unsigned, other_key):
            p.heartbeat(port)
        assert _heartbeats(t, 0.4) == [1]
        before = signing_timestamp(time.time())
        t.send(t.mav.heartbeat_encode(6, 8, 0, 0, 4))
        assert t.mav.signing.timestamp >= before  # at least now (10 µs units since 2015)
    for p in (signed, unsigned, other_key):
        p.close()


def test_a_signing_vehicle_without_a_key_fails_fast_with_a_hint() -> None:
    from gcs_planner.link.session import VehicleSession

    port = _free_port()
    vehicle = _Peer(1, KEY)
    import threading

    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            vehicle.heartbeat(port)
            stop.wait(0.1)

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        with pytest.raises(LinkError, match="signs its messages.*--signing-key"):
            VehicleSession.connect(f"udpin:127.0.0.1:{port}", wait_s=10.0)
        assert time.monotonic() - t0 < 9.0  # not the protocol's timeouts: at the heartbeat
        session = VehicleSession.connect(f"udpin:127.0.0.1:{port}", wait_s=10.0, signing_key=KEY)
        assert session.info.system_id == 1 and session.info.signed
        session.close()
    finally:
        stop.set()
        th.join()
        vehicle.close()


def test_cli_upload_and_fly_take_a_signing_key(capsys) -> None:
    import argparse

    from gcs_planner.service import cmd_link

    parser = argparse.ArgumentParser()
    cmd_link.register(parser.add_subparsers())
    for cmd in ("upload", "fly"):
        args = parser.parse_args([cmd, "--connect", "udpout:127.0.0.1:9", "--signing-key",
                                  KEY.hex(), "x.plan"])
        assert args.signing_key == KEY.hex()


def _signature_timestamp(msg) -> int:
    buf = msg.get_msgbuf()
    return int.from_bytes(buf[-12:-6], "little")  # link id (1), timestamp (6), signature (6)


@pytest.mark.sim
def test_sim_signing_timestamp_follows_the_clock(sim_factory) -> None:
    """MAVLink signing spec: the timestamp is the current time (10 µs since 2015), not the
    start time + 1 per packet, so a ground station connecting > 60 s after the sim started is
    not refused as a replay.  Checked 3 s after the start: the old +1-per-packet stamp lagged
    by those 3 s."""
    from gcs_planner.link.pymavlink_transport import HeartbeatSender
    from gcs_planner.link.vehicle import wait_vehicle

    started = time.time()
    sim = sim_factory("ardupilot", "plane", signing_key=KEY)
    with open_transport(sim.gcs_connection, signing_key=KEY) as t, HeartbeatSender(t):
        info = wait_vehicle(t, timeout_s=20.0)
        assert info.signed
        while time.time() < started + 3.0:
            t.recv(0.1)  # drain what was sent early
        stamps = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            msg = t.recv(0.1)
            if msg is not None and msg.get_type() != "BAD_DATA" and msg.get_srcSystem() == 1:
                stamps.append(_signature_timestamp(msg))
    assert stamps
    assert max(stamps) >= signing_timestamp(started + 2.5)
    assert stamps == sorted(stamps)  # monotonic
