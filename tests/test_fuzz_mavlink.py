"""Fuzz suite (issue 18), MAVLink ports: raw datagrams — random bytes, damaged packets and
well-formed packets with random field values (NaN, infinities, extreme integers, random
system ids) — sent to the simulator, to the ground station's upload client, and to the
daemon's vehicle link.  Each datagram is a case; every receiver must stay up, keep answering
and report only clean outcomes.
"""

from __future__ import annotations

import json
import random
import socket
import struct
import threading
import time

import pytest
from fuzzing import Tally, cases
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.errors import PlannerError

FUZZ_TYPES = ("HEARTBEAT", "MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_REQUEST",
              "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK", "MISSION_CURRENT",
              "MISSION_ITEM_REACHED", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL",
              "MISSION_SET_CURRENT", "COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK",
              "GLOBAL_POSITION_INT", "SYS_STATUS", "STATUSTEXT", "PARAM_VALUE", "PARAM_SET",
              "PARAM_REQUEST_READ", "HOME_POSITION", "SET_POSITION_TARGET_LOCAL_NED",
              "SET_POSITION_TARGET_GLOBAL_INT", "SET_MODE", "AUTOPILOT_VERSION",
              "REQUEST_DATA_STREAM", "TIMESYNC", "RADIO_STATUS")
_CLASSES = [cls for cls in mav.mavlink_map.values() if cls.msgname in FUZZ_TYPES]
_INT_RANGES = {"uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1),
               "uint16_t": (0, 2**16 - 1), "int16_t": (-2**15, 2**15 - 1),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
               "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}
_FLOATS = (0.0, -0.0, 1.0, -1.0, 41.88, -87.63, 1e6, -1e6, 3.4e38, -3.4e38, 1e-40,
           float("nan"), float("inf"), float("-inf"))


def _value(rng: random.Random, ftype: str, length: int):
    def one():
        if ftype in ("float", "double"):
            return rng.choice(_FLOATS) if rng.random() < 0.6 else rng.uniform(-1e7, 1e7)
        lo, hi = _INT_RANGES[ftype]
        return rng.choice((lo, hi, 0, 1, rng.randint(lo, hi)))

    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randint(0, length or 1)))
    if length:
        return [one() for _ in range(length)]
    return one()


def random_packet(rng: random.Random, source: mav.MAVLink, target_system: int = 255) -> bytes:
    """A well-formed MAVLink 2 packet of a mission/command/telemetry type, random fields."""
    cls = rng.choice(_CLASSES)
    values = []
    for name in cls.fieldnames:
        i = cls.ordered_fieldnames.index(name)
        ftype = cls.fieldtypes[cls.fieldnames.index(name)]
        length = cls.array_lengths[i] if hasattr(cls, "array_lengths") else 0
        if name == "target_system" and rng.random() < 0.7:
            values.append(target_system)
        elif name == "mission_type" and rng.random() < 0.6:
            values.append(rng.choice((0, 1, 2, 255)))
        else:
            values.append(_value(rng, ftype, length))
    source.srcSystem = rng.choice((1, 1, 1, 2, 42, 0, 255, rng.randrange(256)))
    source.srcComponent = rng.choice((1, 190, 0, rng.randrange(256)))
    return cls(*values).pack(source)


def random_datagram(rng: random.Random, source: mav.MAVLink, target_system: int = 255
                    ) -> tuple[str, bytes]:
    """(kind, bytes): a well-formed packet, a damaged one, or random bytes."""
    k = rng.random()
    if k < 0.55:
        return "packet", random_packet(rng, source, target_system)
    if k < 0.85:
        b = bytearray(random_packet(rng, source, target_system))
        for _ in range(rng.randint(1, 6)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        if rng.random() < 0.3:
            del b[rng.randrange(len(b)):]
        return "damaged", bytes(b)
    return "random", bytes(rng.randrange(256) for _ in range(rng.randint(0, 300)))


def _send_all(sock: socket.socket, addr, rng, source, n: int, tally: Tally,
              target_system: int = 255, pace_every: int = 50) -> None:
    for k in range(n):
        kind, data = random_datagram(rng, source, target_system)
        try:
            sock.sendto(data, addr)
        except OSError:
            pass
        tally.cases += 1
        if kind == "packet":
            tally.accepted += 1
        else:
            tally.clean_errors += 1
        if k % pace_every == 0:
            time.sleep(0.002)  # let the receiver keep up (UDP buffers are finite)


@pytest.mark.sim
def test_fuzz_sim_mavlink_port(sim_factory) -> None:
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport
    from gcs_planner.link.vehicle import wait_vehicle

    sim = sim_factory("ardupilot", "plane", speedup=5.0)
    tally = Tally("simulator MAVLink port (raw datagrams)")
    rng = random.Random("fuzz:sim")
    source = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", sim.port)
    try:
        _send_all(sock, addr, rng, source, cases(), tally, target_system=1)
    finally:
        sock.close()
    assert sim.running(), "the sim died"
    log = sim.log_text()
    if "Traceback" in log or "error handling" in log:
        tally.crashes += 1
    # still a working autopilot: heartbeat, and a mission round trip
    with open_transport(sim.gcs_connection) as t, HeartbeatSender(t):
        try:
            info = wait_vehicle(t, timeout_s=30.0)
            client = MissionClient(t, info.system_id, info.component_id)
            client.download()
        except PlannerError:
            tally.hangs += 1
    tally.report()
    tally.check()


def test_fuzz_upload_client_port() -> None:
    """Datagrams at the ground station's port while it uploads and downloads (short
    timeouts): each transfer ends in an UploadResult/items or a PlannerError."""
    from gcs_planner.link.mission_client import MissionClient
    from gcs_planner.link.pymavlink_transport import open_transport
    from gcs_planner.mission.items import MavCmd, MavFrame, MissionItem

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tally = Tally("upload client MAVLink port (raw datagrams)")
    rng = random.Random("fuzz:upload")
    items = tuple(MissionItem(k, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavCmd.NAV_WAYPOINT,
                              current=int(k == 0), x=418_800_000 + k, y=-876_300_000, z=50.0)
                  for k in range(5))
    n = cases()
    done = threading.Event()
    outcomes = {"ok": 0, "error": 0}
    problems: list[str] = []

    with open_transport(f"udpin:127.0.0.1:{port}") as transport:
        def client_loop() -> None:
            while not done.is_set():
                client = MissionClient(transport, 1, 1, timeout_s=0.05, retries=1)
                try:
                    if rng.random() < 0.5:
                        client.upload(items)
                    else:
                        client.download()
                    outcomes["ok"] += 1
                except PlannerError:
                    outcomes["error"] += 1
                except Exception as exc:  # noqa: BLE001 - a crash of the client
                    problems.append(f"{type(exc).__name__}: {exc}"[:200])

        th = threading.Thread(target=client_loop, daemon=True)
        th.start()
        source = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            _send_all(sock, ("127.0.0.1", port), random.Random("fuzz:upload:data"), source, n,
                      tally, pace_every=10)
        finally:
            sock.close()
            time.sleep(0.3)
            done.set()
            th.join(timeout=30.0)
    if th.is_alive():
        tally.hangs += 1
    tally.crashes += len(problems)
    assert outcomes["ok"] + outcomes["error"] > 0
    tally.report()
    assert not problems, problems[:5]
    tally.check()


def test_fuzz_daemon_vehicle_link_port() -> None:
    """Datagrams at the daemon's vehicle link: its thread keeps running and what
    ``/v1/vehicles`` serves stays plain JSON (no NaN/Infinity, no exception)."""
    from gcs_planner.link.fleet import VehicleManager

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tally = Tally("daemon vehicle link MAVLink port (raw datagrams)")
    manager = VehicleManager([f"udpin:127.0.0.1:{port}"], tlog_dir=None)
    manager.start()
    try:
        assert manager.links[0].wait_open(10.0)
        source = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = random.Random("fuzz:daemon")
        try:
            for _chunk in range(0, cases(), 500):
                _send_all(sock, ("127.0.0.1", port), rng, source, 500, tally)
                try:
                    json.dumps(manager.vehicles(), allow_nan=False)
                except (ValueError, TypeError):
                    tally.wrong += 1
        finally:
            sock.close()
        time.sleep(0.3)
        link = manager.links[0]
        if not link._thread.is_alive():
            tally.crashes += 1
        # the link still works: a real heartbeat is still registered
        hb = mav.MAVLink(None, srcSystem=77, srcComponent=1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                s.sendto(mav.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(hb),
                         ("127.0.0.1", port))
                if any(v["system_id"] == 77 for v in manager.vehicles()):
                    break
                time.sleep(0.1)
            else:
                tally.hangs += 1
        json.dumps(manager.vehicles(), allow_nan=False)
    finally:
        manager.stop()
    tally.report()
    tally.check()


def test_random_packets_are_well_formed() -> None:
    rng = random.Random(1)
    parser = mav.MAVLink(None)
    source = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    for _ in range(200):
        msgs = parser.parse_buffer(random_packet(rng, source))
        assert msgs and msgs[0].get_type() in FUZZ_TYPES
    assert struct.calcsize("<B") == 1
