"""A minimal pymavlink ground station for exercising the sim (its own tests, and quick checks).

Not the project's mission client (that is ``gcs_planner.link``): just enough protocol — with
timeouts and retries — to upload/download plans, send commands and collect messages.

Items are tuples ``(frame, command, param1, param2, param3, param4, x, y, z)`` (x, y integer degE7
for global frames) or any object with MISSION_ITEM_INT's attribute names.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from pymavlink import mavutil

from sim.link import big_receive_buffer

GCS_SYSID = 255
GCS_COMPID = 190


@dataclass(frozen=True)
class UploadOutcome:
    result: int           # MAV_MISSION_RESULT of the final MISSION_ACK
    requests: int         # item requests received (re-requests included)
    resent_counts: int    # MISSION_COUNT re-sends
    duration_s: float


class MiniGcs:
    """pymavlink connection + message log + protocol helpers."""

    def __init__(self, conn: str, *, target_system: int = 1, target_component: int = 1,
                 source_system: int = GCS_SYSID) -> None:
        self.m = mavutil.mavlink_connection(conn, source_system=source_system,
                                            source_component=GCS_COMPID, dialect="ardupilotmega",
                                            autoreconnect=True)
        self.m.mav.WIRE_PROTOCOL_VERSION = "2.0"
        # a test process starved of CPU must not lose telemetry (and the one MISSION_ITEM_REACHED
        # per item among it) to a full socket buffer
        if getattr(self.m, "port", None) is not None:
            big_receive_buffer(self.m.port)
        self.target_system = target_system
        self.target_component = target_component
        self.seen: dict[str, list] = defaultdict(list)
        self._last_hb = 0.0

    def close(self) -> None:
        self.m.close()

    def __enter__(self) -> MiniGcs:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- basic I/O ---------------------------------------------------------------------------
    def heartbeat(self) -> None:
        self.m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                  mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._last_hb = time.monotonic()

    def poll(self, timeout_s: float = 0.05):
        """Receive one message (or None), recording it; sends a 1 Hz heartbeat meanwhile."""
        if time.monotonic() - self._last_hb >= 1.0:
            self.heartbeat()
        msg = self.m.recv_match(blocking=True, timeout=timeout_s)
        if msg is not None and msg.get_type() != "BAD_DATA":
            self.seen[msg.get_type()].append(msg)
        return msg

    def wait(self, types: str | Iterable[str], timeout_s: float, cond=None, *, sim=None):
        """The next message of ``types`` (satisfying ``cond``), or None after ``timeout_s``.

        With ``sim`` (a :class:`sim.testing.SimProcess`), ``timeout_s`` is simulated time: the
        wait ends when that much of the sim's clock has passed (or at a generous wall cap,
        :func:`sim.testing.wall_cap_s`), so a loaded machine that slows the sim down does not
        end it early."""
        wanted = {types} if isinstance(types, str) else set(types)
        if sim is not None:
            from sim.testing import wall_cap_s

            sim_deadline = sim.sim_time_s() + timeout_s
            deadline = time.monotonic() + wall_cap_s(timeout_s, sim.speedup)
            next_check = time.monotonic() + 0.5
        else:
            deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.poll(min(0.1, max(deadline - time.monotonic(), 0.001)))
            if msg is not None and msg.get_type() in wanted and (cond is None or cond(msg)):
                return msg
            if sim is not None and time.monotonic() >= next_check:
                if sim.sim_time_s() >= sim_deadline:
                    return None
                next_check = time.monotonic() + 0.5
        return None

    def connect(self, timeout_s: float = 10.0):
        """Send heartbeats until the vehicle's HEARTBEAT arrives; returns it."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.heartbeat()
            hb = self.wait("HEARTBEAT", 0.5, lambda m: m.get_srcSystem() == self.target_system)
            if hb is not None:
                return hb
        raise TimeoutError("no HEARTBEAT from the vehicle")

    def command(self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 3):
        """COMMAND_LONG with retries; returns the COMMAND_ACK (or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            self.m.mav.command_long_send(self.target_system, self.target_component, command,
                                         attempt, *p)
            ack = self.wait("COMMAND_ACK", timeout_s, lambda m: m.command == command)
            if ack is not None:
                return ack
        return None

    # --- mission protocol --------------------------------------------------------------------
    @staticmethod
    def _fields(item, seq: int, mission_type: int) -> tuple:
        if isinstance(item, tuple):
            frame, command, p1, p2, p3, p4, x, y, z = item
            current, auto = int(seq == 0), 1
        else:
            frame, command, p1, p2, p3, p4 = (item.frame, item.command, item.param1,
                                              item.param2, item.param3, item.param4)
            x, y, z, current, auto = item.x, item.y, item.z, item.current, item.autocontinue
        return (seq, frame, command, current, auto, p1, p2, p3, p4, int(x), int(y), float(z),
                mission_type)

    def upload(self, items: Sequence, mission_type: int = 0, *, timeout_s: float = 1.5,
               retries: int = 5, legacy: bool = False) -> UploadOutcome:
        """Upload with the spec's timeouts and retries; the final MISSION_ACK's result."""
        t0 = time.monotonic()
        ts, tc = self.target_system, self.target_component
        requests = resent = 0
        last_sent = None
        tries = 0
        self.m.mav.mission_count_send(ts, tc, len(items), mission_type)
        while tries <= retries:
            msg = self.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), timeout_s,
                            lambda m: getattr(m, "mission_type", 0) == mission_type)
            if msg is None:
                tries += 1
                if last_sent is None:   # MISSION_COUNT or the first request was lost
                    resent += 1
                    self.m.mav.mission_count_send(ts, tc, len(items), mission_type)
                else:                   # our item or the next request/ACK was lost: resend
                    last_sent()
                continue
            if msg.get_type() == "MISSION_ACK":
                return UploadOutcome(int(msg.type), requests, resent, time.monotonic() - t0)
            tries = 0
            requests += 1
            if not 0 <= msg.seq < len(items):
                continue
            fields = self._fields(items[msg.seq], msg.seq, mission_type)
            # ArduPilot always requests with MISSION_REQUEST; ground stations answer it with
            # MISSION_ITEM_INT (exact degE7) unless told to be a legacy client
            if legacy:
                scale = 1e7 if fields[1] in (0, 3, 5, 6) else 1.0
                f = list(fields)
                f[9], f[10] = f[9] / scale, f[10] / scale
                def last_sent(f=tuple(f)):
                    self.m.mav.mission_item_send(ts, tc, *f)
            else:
                def last_sent(f=fields):
                    self.m.mav.mission_item_int_send(ts, tc, *f)
            last_sent()
        raise TimeoutError(f"upload of {len(items)} items: no answer after {retries} retries")

    def download(self, mission_type: int = 0, *, timeout_s: float = 1.5, retries: int = 5,
                 legacy: bool = False) -> list:
        """Download a plan; returns the MISSION_ITEM_INT (or MISSION_ITEM) messages."""
        ts, tc = self.target_system, self.target_component
        count = None
        for _ in range(retries + 1):
            self.m.mav.mission_request_list_send(ts, tc, mission_type)
            msg = self.wait("MISSION_COUNT", timeout_s,
                            lambda m: getattr(m, "mission_type", 0) == mission_type)
            if msg is not None:
                count = msg.count
                break
        if count is None:
            raise TimeoutError("no MISSION_COUNT")
        items = []
        kind = "MISSION_ITEM" if legacy else "MISSION_ITEM_INT"
        for seq in range(count):
            for _ in range(retries + 1):
                if legacy:
                    self.m.mav.mission_request_send(ts, tc, seq, mission_type)
                else:
                    self.m.mav.mission_request_int_send(ts, tc, seq, mission_type)
                msg = self.wait(kind, timeout_s, lambda m, s=seq: m.seq == s)
                if msg is not None:
                    items.append(msg)
                    break
            else:
                raise TimeoutError(f"item {seq} never came")
        self.m.mav.mission_ack_send(ts, tc, 0, mission_type)
        return items
