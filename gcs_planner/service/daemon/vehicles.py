"""Vehicle sessions: MAVLink links kept up, vehicles told apart by system id, telemetry cache.

One :class:`VehicleLink` per ``--connect`` string runs a thread that opens the link (through the
link layer's transport), sends the GCS heartbeat at 1 Hz, records every message both ways to a
tlog in the data dir, reopens the link after a silence of ``link_timeout_s`` (or an error), and
dispatches what it receives by source system id: into the per-vehicle telemetry cache and to the
:class:`VehicleTransport` of any job talking to that vehicle (the mission client runs on such a
transport, so several vehicles on one link never see each other's traffic).

Optional MAVLink 2 signing: with a key, everything sent is signed and unsigned messages from the
vehicle are dropped.
"""

from __future__ import annotations

import logging
import queue
import re
import struct
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gcs_planner.errors import LinkError
from gcs_planner.link.transport import GCS_COMPONENT_ID, GCS_SYSTEM_ID, SystemClock, Transport
from gcs_planner.link.vehicle import mode_name
from gcs_planner.service.daemon.datadir import private_dir
from gcs_planner.units import dege7_to_deg, mm_to_m

log = logging.getLogger(__name__)

# MAVLink enum values used here (common dialect).
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_SAFETY_ARMED = 128
_MAV_TYPE_NAMES = {1: "plane", 2: "copter", 3: "copter", 4: "copter", 10: "rover", 13: "copter",
                   14: "copter", 15: "copter", 19: "plane", 20: "plane", 21: "plane", 22: "plane"}
_AUTOPILOT_NAMES = {MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", MAV_AUTOPILOT_PX4: "px4"}


TransportFactory = Callable[[str], Transport]


def default_transport_factory(conn: str, *, system_ids: tuple[int, ...] | None = None
                              ) -> Transport:
    """The link layer's :func:`gcs_planner.link.open_transport` (GCS ids 255/190); with
    ``system_ids`` only those vehicles are heard, from the address their first HEARTBEAT
    came from."""
    from gcs_planner.link.pymavlink_transport import open_transport

    return open_transport(conn, source_system=GCS_SYSTEM_ID, source_component=GCS_COMPONENT_ID,
                          system_ids=system_ids)


class VehicleTelemetry:
    """What the daemon knows of one vehicle (updated by its link thread)."""

    def __init__(self, system_id: int, component_id: int, link_name: str) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.link_name = link_name
        self.autopilot: str | None = None
        self.vehicle_type: str | None = None
        self.autopilot_id = 0  # MAV_AUTOPILOT
        self.mav_type = 0  # MAV_TYPE
        self.base_mode = 0
        self.custom_mode = 0
        self.mode: str | None = None
        self.armed = False
        self.system_status: int | None = None
        self.position: dict[str, float] | None = None
        self.mission_current_seq: int | None = None
        self.mission_total: int | None = None
        self.mission_uploaded_total: int | None = None
        self.mission_last_reached_seq: int | None = None
        self.mission_plan_id: str | None = None
        self.last_heartbeat_mono: float | None = None
        self.last_message_mono: float | None = None
        self.messages_received = 0
        self.statustext: list[str] = []

    def snapshot(self, now_mono: float, stale_after_s: float) -> dict[str, Any]:
        age = None if self.last_heartbeat_mono is None else max(0.0, now_mono - self.last_heartbeat_mono)
        total = self.mission_uploaded_total or self.mission_total
        reached = self.mission_last_reached_seq
        return {
            "system_id": self.system_id,
            "component_id": self.component_id,
            "link": self.link_name,
            "autopilot": self.autopilot,
            "vehicle_type": self.vehicle_type,
            "mode": self.mode,
            "armed": self.armed,
            "system_status": self.system_status,
            "position": self.position,
            "mission": {
                "plan_id": self.mission_plan_id,
                "current_seq": self.mission_current_seq,
                "last_reached_seq": reached,
                "total_items": total,
                "complete": bool(total and reached is not None and reached >= total - 1),
            },
            "last_heartbeat_age_s": None if age is None else round(age, 3),
            "connected": age is not None and age < stale_after_s,
            "messages_received": self.messages_received,
            "statustext": self.statustext[-5:],
        }


class _Tlog:
    """A telemetry log: each message as an 8-byte big-endian µs timestamp then its bytes."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh = open(path, "ab")  # noqa: SIM115 - closed in close()
        self._lock = threading.Lock()

    def write(self, msg: Any) -> None:
        try:
            buf = msg.get_msgbuf()
        except (AttributeError, TypeError):
            return
        if not buf:
            return
        with self._lock:
            if not self._fh.closed:
                self._fh.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(buf))

    def close(self) -> None:
        with self._lock:
            if not self._fh.closed:
                self._fh.close()


class VehicleTransport:
    """A :class:`~gcs_planner.link.transport.Transport` to one vehicle over a shared link.

    Receives only the messages whose source system is ``system_id``; sends through the link
    (so it shares the link's signing, tlog and reconnects).
    """

    def __init__(self, link: VehicleLink, system_id: int) -> None:
        self._link = link
        self.system_id = system_id
        self._queue: queue.Queue = queue.Queue()
        self._clock = SystemClock()
        link._subscribe(system_id, self._queue)

    @property
    def mav(self) -> Any:
        return self._link.mav

    @property
    def endpoint(self) -> str:
        return f"{self._link.conn}#sys{self.system_id}"

    @property
    def clock(self) -> SystemClock:
        return self._clock

    def send(self, msg: Any) -> None:
        self._link.send(msg)

    def recv(self, timeout_s: float) -> Any | None:
        try:
            return self._queue.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return None

    def close(self) -> None:
        self._link._unsubscribe(self.system_id, self._queue)

    def __enter__(self) -> VehicleTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class VehicleLink:
    """One MAVLink connection kept up by a thread (see module docstring)."""

    def __init__(
        self,
        conn: str,
        *,
        index: int,
        registry: dict[int, VehicleTelemetry],
        registry_lock: threading.Lock,
        tlog_dir: Path | None,
        signing_key: bytes | None = None,
        heartbeat_period_s: float = 1.0,
        link_timeout_s: float = 5.0,
        transport_factory: TransportFactory = default_transport_factory,
        on_event: Callable[..., None] | None = None,
        system_ids: tuple[int, ...] | None = None,
    ) -> None:
        self.conn = conn
        #: Only these vehicle system ids join (None: any vehicle heard).
        self.system_ids = None if not system_ids else frozenset(system_ids)
        self.name = f"link{index}"
        self._registry = registry
        self._registry_lock = registry_lock
        self._tlog_dir = tlog_dir
        self._signing_key = signing_key
        self._heartbeat_period_s = heartbeat_period_s
        self._link_timeout_s = link_timeout_s
        self._factory = transport_factory
        self._on_event = on_event or (lambda *a, **k: None)
        self._transport: Transport | None = None
        self._send_lock = threading.Lock()
        self._subs: dict[int, list[queue.Queue]] = {}
        self._subs_lock = threading.Lock()
        self._stop = threading.Event()
        self._opened = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"vehicle-{self.name}", daemon=True)
        self._tlog: _Tlog | None = None
        self.sessions = 0
        #: system id → (item count, plan id) of the last verified upload (shared, see manager)
        self.known_missions: dict[int, tuple[int, str]] = {}
        self.tlog_paths: list[Path] = []
        self.heartbeats_sent = 0

    # ----------------------------------------------------------------- control
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 3.0) -> None:
        self._stop.set()
        self._thread.join(timeout=timeout_s)
        self._close_transport()

    def wait_open(self, timeout_s: float) -> bool:
        return self._opened.wait(timeout_s)

    @property
    def mav(self) -> Any:
        transport = self._transport
        if transport is None:
            raise LinkError("link is not open", endpoint=self.conn)
        return transport.mav

    def send(self, msg: Any) -> None:
        with self._send_lock:
            transport = self._transport
            if transport is None:
                raise LinkError("link is not open", endpoint=self.conn)
            try:
                transport.send(msg)
            except OSError as exc:
                raise LinkError(f"send failed: {exc}", endpoint=self.conn) from exc
            if self._tlog is not None:
                self._tlog.write(msg)

    # ------------------------------------------------------------ subscribers
    def _subscribe(self, system_id: int, q: queue.Queue) -> None:
        with self._subs_lock:
            self._subs.setdefault(system_id, []).append(q)

    def _unsubscribe(self, system_id: int, q: queue.Queue) -> None:
        with self._subs_lock:
            subs = self._subs.get(system_id, [])
            if q in subs:
                subs.remove(q)

    # ------------------------------------------------------------------ thread
    def _open(self) -> None:
        if self.system_ids is not None and self._factory is default_transport_factory:
            transport = self._factory(self.conn, system_ids=tuple(sorted(self.system_ids)))
        else:
            transport = self._factory(self.conn)
        if self._signing_key is not None:
            from gcs_planner.link.pymavlink_transport import enable_signing

            enable_signing(transport, self._signing_key)
        self.sessions += 1
        if self._tlog_dir is not None:
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.conn)
            path = self._tlog_dir / f"{stamp}-{self.name}-{safe}-s{self.sessions}.tlog"
            self._tlog = _Tlog(path)
            self.tlog_paths.append(path)
        with self._send_lock:
            self._transport = transport
        self._opened.set()
        self._on_event("link.open", link=self.name, conn=self.conn, session=self.sessions,
                       tlog=str(self._tlog.path) if self._tlog else None)

    def _close_transport(self) -> None:
        with self._send_lock:
            transport, self._transport = self._transport, None
            tlog, self._tlog = self._tlog, None
        if transport is not None:
            try:
                transport.close()
            except OSError:
                pass
        if tlog is not None:
            tlog.close()

    def _send_heartbeat(self) -> None:
        mav = self.mav
        msg = mav.heartbeat_encode(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
        try:
            self.send(msg)
            self.heartbeats_sent += 1
        except LinkError as exc:  # udpin before the first peer packet has nowhere to send
            log.debug("heartbeat not sent: %s", exc)

    def _run(self) -> None:
        backoff_s = 0.5
        while not self._stop.is_set():
            try:
                self._open()
            except (OSError, LinkError) as exc:
                self._on_event("link.open_failed", link=self.name, conn=self.conn, error=str(exc))
                self._stop.wait(backoff_s)
                backoff_s = min(5.0, backoff_s * 2)
                continue
            backoff_s = 0.5
            reason = self._serve()
            self._close_transport()
            if reason:
                self._on_event("link.lost", link=self.name, conn=self.conn, reason=reason)
                self._stop.wait(0.2)

    def _serve(self) -> str | None:
        """Heartbeat and receive until stopped (None) or the link is lost (the reason)."""
        opened = time.monotonic()
        last_rx = None
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self._send_heartbeat()
                next_hb = now + self._heartbeat_period_s
            transport = self._transport
            if transport is None:
                return "closed"
            try:
                msg = transport.recv(min(0.1, max(0.0, next_hb - time.monotonic())))
            except (OSError, LinkError) as exc:
                return f"receive failed: {exc}"
            now = time.monotonic()
            if msg is None:
                silent_since = last_rx if last_rx is not None else opened
                if last_rx is not None and now - silent_since > self._link_timeout_s:
                    return f"no message for {now - silent_since:.1f} s"
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            if self._signing_key is not None and not getattr(msg, "_signed", False):
                continue  # signed link: drop unsigned traffic
            last_rx = now
            if self._tlog is not None:
                self._tlog.write(msg)
            self._dispatch(msg, now)
        return None

    def _dispatch(self, msg: Any, now: float) -> None:
        sysid = msg.get_srcSystem()
        compid = msg.get_srcComponent()
        mtype = msg.get_type()
        if sysid == GCS_SYSTEM_ID or sysid == 0:
            return
        if self.system_ids is not None and sysid not in self.system_ids:
            return  # not a configured vehicle: it does not join a session
        if mtype == "HEARTBEAT" and msg.type == MAV_TYPE_GCS:
            return  # another ground station
        with self._registry_lock:
            tel = self._registry.get(sysid)
            if tel is None:
                if mtype != "HEARTBEAT":
                    tel = None
                else:
                    tel = VehicleTelemetry(sysid, compid, self.name)
                    known = self.known_missions.get(sysid)
                    if known is not None:  # what the store says it holds (from before a restart)
                        tel.mission_uploaded_total, tel.mission_plan_id = known
                    self._registry[sysid] = tel
                    self._on_event("vehicle.seen", system_id=sysid, link=self.name,
                                   conn=self.conn)
        if tel is not None:
            _update_telemetry(tel, msg, mtype, now, self.name)
        with self._subs_lock:
            subs = list(self._subs.get(sysid, ()))
        for q in subs:
            q.put(msg)


def _update_telemetry(tel: VehicleTelemetry, msg: Any, mtype: str, now: float, link: str) -> None:
    tel.messages_received += 1
    tel.last_message_mono = now
    if mtype == "HEARTBEAT":
        tel.link_name = link
        tel.last_heartbeat_mono = now
        tel.component_id = msg.get_srcComponent()
        tel.autopilot_id, tel.mav_type = int(msg.autopilot), int(msg.type)
        tel.base_mode, tel.custom_mode = int(msg.base_mode), int(msg.custom_mode)
        tel.autopilot = _AUTOPILOT_NAMES.get(msg.autopilot, f"autopilot-{msg.autopilot}")
        tel.vehicle_type = _MAV_TYPE_NAMES.get(msg.type, f"type-{msg.type}")
        tel.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        tel.system_status = int(msg.system_status)
        tel.mode = mode_name(msg)
    elif mtype == "GLOBAL_POSITION_INT":
        tel.position = {
            "lat_deg": dege7_to_deg(msg.lat),
            "lon_deg": dege7_to_deg(msg.lon),
            "alt_amsl_m": mm_to_m(msg.alt),
            "alt_rel_home_m": mm_to_m(msg.relative_alt),
            "heading_deg": None if msg.hdg == 65535 else msg.hdg / 100.0,
        }
    elif mtype == "MISSION_CURRENT":
        tel.mission_current_seq = int(msg.seq)
        total = getattr(msg, "total", 0)
        if total and total != 65535:
            tel.mission_total = int(total)
    elif mtype == "MISSION_ITEM_REACHED":
        seq = int(msg.seq)
        if tel.mission_last_reached_seq is None or seq > tel.mission_last_reached_seq:
            tel.mission_last_reached_seq = seq
    elif mtype == "STATUSTEXT":
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
        tel.statustext = (tel.statustext + [text.rstrip("\x00")])[-20:]


class VehicleManager:
    """All links and the vehicles seen on them.

    Parameters
    ----------
    connections : sequence of str
        Connection strings, one link each.
    tlog_dir : Path or None
        Where every link session's tlog is written.
    """

    def __init__(
        self,
        connections: Sequence[str],
        *,
        tlog_dir: Path | None,
        signing_key: bytes | None = None,
        heartbeat_period_s: float = 1.0,
        link_timeout_s: float = 5.0,
        transport_factory: TransportFactory = default_transport_factory,
        on_event: Callable[..., None] | None = None,
        system_ids: tuple[int, ...] | None = None,
    ) -> None:
        self._registry: dict[int, VehicleTelemetry] = {}
        self._lock = threading.Lock()
        self._link_timeout_s = link_timeout_s
        self._job_locks: dict[int, threading.Lock] = {}
        if tlog_dir is not None:
            private_dir(tlog_dir)
        self.links = [
            VehicleLink(
                conn, index=i, registry=self._registry, registry_lock=self._lock,
                tlog_dir=tlog_dir, signing_key=signing_key,
                heartbeat_period_s=heartbeat_period_s, link_timeout_s=link_timeout_s,
                transport_factory=transport_factory, on_event=on_event,
                system_ids=system_ids,
            )
            for i, conn in enumerate(connections)
        ]

    def start(self, known_missions: dict[int, tuple[int, str]] | None = None) -> None:
        """Start every link; ``known_missions`` (system id → (items, plan id)) seeds the mission
        progress of vehicles that were given a plan before a restart."""
        for link in self.links:
            link.known_missions = dict(known_missions or {})
            link.start()

    def stop(self) -> None:
        for link in self.links:
            link.stop()

    def vehicles(self) -> list[dict[str, Any]]:
        now = time.monotonic()
        with self._lock:
            tels = sorted(self._registry.values(), key=lambda t: t.system_id)
            return [t.snapshot(now, self._link_timeout_s) for t in tels]

    def telemetry(self, system_id: int) -> VehicleTelemetry | None:
        with self._lock:
            return self._registry.get(system_id)

    def job_lock(self, system_id: int) -> threading.Lock:
        """One job at a time per vehicle (uploads to one vehicle never interleave)."""
        with self._lock:
            return self._job_locks.setdefault(system_id, threading.Lock())

    def wait_for_vehicle(self, system_id: int, timeout_s: float) -> VehicleTelemetry:
        """The vehicle's telemetry once a fresh heartbeat from it is known; ``LinkError`` if not."""
        deadline = time.monotonic() + timeout_s
        while True:
            tel = self.telemetry(system_id)
            now = time.monotonic()
            if (tel is not None and tel.last_heartbeat_mono is not None
                    and now - tel.last_heartbeat_mono < self._link_timeout_s):
                return tel
            if now >= deadline:
                seen = ", ".join(str(v["system_id"]) for v in self.vehicles()) or "none"
                raise LinkError(
                    f"vehicle {system_id} not heard within {timeout_s:.0f} s (vehicles seen: {seen})"
                )
            time.sleep(0.1)

    def transport_for(self, system_id: int) -> VehicleTransport:
        """A transport to ``system_id`` on the link that last heard its heartbeat."""
        tel = self.wait_for_vehicle(system_id, 0.0)
        for link in self.links:
            if link.name == tel.link_name:
                return VehicleTransport(link, system_id)
        raise LinkError(f"vehicle {system_id}: its link {tel.link_name} is gone")

    def note_mission(self, system_id: int, total_items: int, plan_id: str) -> None:
        """Record a verified upload, so mission progress is reported against its item count."""
        with self._lock:
            tel = self._registry.get(system_id)
            if tel is not None:
                tel.mission_uploaded_total = total_items
                tel.mission_last_reached_seq = None
                tel.mission_plan_id = plan_id


# --------------------------------------------------------------------------- commands
def firmware_of(tel: VehicleTelemetry):
    """The vehicle's firmware and airframe kind as the link layer's enums."""
    from gcs_planner.mission.items import Firmware, VehicleKind

    firmware = Firmware.PX4 if tel.autopilot == "px4" else Firmware.ARDUPILOT
    kind = VehicleKind.COPTER if tel.vehicle_type == "copter" else VehicleKind.PLANE
    return firmware, kind


def vehicle_info(tel: VehicleTelemetry):
    """The link layer's :class:`~gcs_planner.link.vehicle.VehicleInfo` from the cache."""
    from gcs_planner.link.vehicle import VehicleInfo

    return VehicleInfo(tel.system_id, tel.component_id, tel.autopilot_id, tel.mav_type,
                       tel.base_mode, tel.custom_mode)


def start_mission(transport: VehicleTransport, tel: VehicleTelemetry, client: Any,
                  n_items: int, mission: Any = None) -> list[str]:
    """Start the uploaded mission the way ``gcs-planner fly`` does.

    With the ``mission`` (a :class:`~gcs_planner.mission.items.MissionPlan`) this is the link
    layer's start flow per firmware (:meth:`gcs_planner.link.session.VehicleSession.
    start_mission`: ArduCopter GUIDED → arm → takeoff → AUTO, ArduPlane AUTO, PX4 mission mode,
    a vehicle already flying switched to the new mission or refused with a reason).  Without
    it (older callers): set the current item to the first (ArduPilot: 1, after home), mission
    mode, arm, MISSION_START.

    Returns the steps done; raises ``LinkError`` (``CommandRejected``) when one is refused.
    A refused MISSION_START is tolerated (in AUTO some firmwares run the mission anyway).
    """
    from gcs_planner.link.vehicle import CommandRejected, FlightMode, VehicleCommander
    from gcs_planner.mission.items import Firmware

    firmware, kind = firmware_of(tel)
    if mission is not None:
        from gcs_planner.link.session import VehicleSession
        from gcs_planner.link.start import StartStepKind

        session = VehicleSession.attach(transport, vehicle_info(tel), firmware=firmware,
                                        vehicle=kind)
        report = session.start_mission(mission)
        shown = (StartStepKind.SET_CURRENT, StartStepKind.MODE, StartStepKind.ARM,
                 StartStepKind.TAKEOFF, StartStepKind.MISSION_START)
        return [st.kind.value for st in report.steps if st.kind in shown]
    cmd = VehicleCommander(transport, transport.system_id, tel.component_id,
                           firmware=firmware, vehicle=kind)
    first = 1 if firmware is Firmware.ARDUPILOT and n_items > 1 else 0
    steps = []
    client.set_current(first)
    steps.append("set_current")
    cmd.set_mode(FlightMode.MISSION)
    steps.append("mode")
    if not tel.armed:
        cmd.arm()
        steps.append("arm")
    try:
        cmd.start_mission(first, max(0, n_items - 1))
        steps.append("mission_start")
    except CommandRejected as exc:
        log.info("MISSION_START refused (%s); the mission mode runs it", exc)
        steps.append("mission_start_refused")
    return steps
