"""Links kept up for a long-running ground station (the daemon): vehicles told apart by system
id, a telemetry cache, and a :class:`~gcs_planner.link.session.VehicleSession` per job.

One :class:`VehicleLink` per connection string runs a thread that opens the link (a
:class:`~gcs_planner.link.transport.Transport` from a factory: pymavlink's by default), sends the
GCS heartbeat at 1 Hz (:func:`~gcs_planner.link.pymavlink_transport.send_gcs_heartbeat`),
records every message both ways to a tlog (:class:`~gcs_planner.link.pymavlink_transport.
TlogWriter`), reopens the link after a silence of ``link_timeout_s`` (or an error), and dispatches
what it receives by source system id: into the per-vehicle :class:`VehicleTelemetry` and to the
:class:`VehicleTransport` of any job talking to that vehicle.  A job gets a whole
``VehicleSession`` on such a transport (:meth:`VehicleManager.session_for`): uploads, the start
flow, pre-flight checks, the flight watch and offboard streaming are the same code as
``gcs-planner fly``, and several vehicles on one link never see each other's traffic.

Firmware and airframe come from :meth:`VehicleInfo.from_heartbeat` (the one detection).

Optional MAVLink 2 signing: with a key, everything sent is signed and unsigned messages from the
vehicle are dropped.
"""

from __future__ import annotations

import logging
import queue
import re
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gcs_planner.errors import LinkError
from gcs_planner.link.transport import GCS_COMPONENT_ID, GCS_SYSTEM_ID, SystemClock, Transport
from gcs_planner.link.vehicle import VehicleInfo, is_vehicle_heartbeat, mode_name
from gcs_planner.units import dege7_to_deg, mm_to_m

log = logging.getLogger(__name__)

TransportFactory = Callable[[str], Transport]


def default_transport_factory(conn: str, *, system_ids: tuple[int, ...] | None = None
                              ) -> Transport:
    """The link layer's :func:`~gcs_planner.link.pymavlink_transport.open_transport` (GCS ids
    255/190); with ``system_ids`` only those vehicles are heard, from the address their first
    HEARTBEAT came from."""
    from gcs_planner.link.pymavlink_transport import open_transport

    return open_transport(conn, source_system=GCS_SYSTEM_ID, source_component=GCS_COMPONENT_ID,
                          system_ids=system_ids)


class VehicleTelemetry:
    """What is known of one vehicle (updated by its link thread)."""

    def __init__(self, info: VehicleInfo, link_name: str) -> None:
        self.info = info
        self.link_name = link_name
        self.mode: str | None = None
        self.system_status: int | None = None
        self.position: dict[str, float] | None = None
        self.mission_current_seq: int | None = None
        self.mission_total: int | None = None
        self.mission_uploaded_total: int | None = None
        self.mission_last_reached_seq: int | None = None
        self.mission_plan_id: str | None = None
        self.mission_ends_rtl = False  # the uploaded mission ends in RTL (note_mission)
        self.last_heartbeat_mono: float | None = None
        self.last_message_mono: float | None = None
        self.messages_received = 0
        self.statustext: list[str] = []

    @property
    def system_id(self) -> int:
        return self.info.system_id

    @property
    def armed(self) -> bool:
        return self.info.armed

    def snapshot(self, now_mono: float, stale_after_s: float) -> dict[str, Any]:
        age = None if self.last_heartbeat_mono is None else max(0.0, now_mono - self.last_heartbeat_mono)
        total = self.mission_uploaded_total or self.mission_total
        reached = self.mission_last_reached_seq
        fw = self.info.firmware
        return {
            "system_id": self.info.system_id,
            "component_id": self.info.component_id,
            "link": self.link_name,
            "autopilot": fw.value if fw is not None else f"autopilot-{self.info.autopilot}",
            "vehicle_type": self.info.vehicle.value,
            "mode": self.mode,
            "armed": self.info.armed,
            "system_status": self.system_status,
            "position": self.position,
            "mission": {
                "plan_id": self.mission_plan_id,
                "current_seq": self.mission_current_seq,
                "last_reached_seq": reached,
                "total_items": total,
                "complete": bool(total and reached is not None and reached >= total - (
                    2 if self.mission_ends_rtl else 1)),
            },
            "last_heartbeat_age_s": None if age is None else round(age, 3),
            "connected": age is not None and age < stale_after_s,
            "messages_received": self.messages_received,
            "statustext": self.statustext[-5:],
        }

    def update(self, msg: Any, mtype: str, now: float, link: str) -> None:
        self.messages_received += 1
        self.last_message_mono = now
        if mtype == "HEARTBEAT":
            self.link_name = link
            self.last_heartbeat_mono = now
            self.info = VehicleInfo.from_heartbeat(msg)
            self.system_status = int(msg.system_status)
            self.mode = mode_name(msg)
        elif mtype == "GLOBAL_POSITION_INT":
            self.position = {
                "lat_deg": dege7_to_deg(msg.lat),
                "lon_deg": dege7_to_deg(msg.lon),
                "alt_amsl_m": mm_to_m(msg.alt),
                "alt_rel_home_m": mm_to_m(msg.relative_alt),
                "heading_deg": None if msg.hdg == 65535 else msg.hdg / 100.0,
            }
        elif mtype == "MISSION_CURRENT":
            self.mission_current_seq = int(msg.seq)
            total = getattr(msg, "total", 0)
            if total and total != 65535:
                self.mission_total = int(total)
        elif mtype == "MISSION_ITEM_REACHED":
            seq = int(msg.seq)
            if self.mission_last_reached_seq is None or seq > self.mission_last_reached_seq:
                self.mission_last_reached_seq = seq
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii",
                                                                                     "replace")
            self.statustext = (self.statustext + [text.rstrip("\x00")])[-20:]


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
        self._tlog: Any = None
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

    @property
    def endpoint(self) -> str:
        return self.conn

    def send(self, msg: Any) -> None:
        with self._send_lock:
            transport = self._transport
            if transport is None:
                raise LinkError("link is not open", endpoint=self.conn)
            try:
                transport.send(msg)
            except OSError as exc:
                raise LinkError(f"send failed: {exc}", endpoint=self.conn) from exc
            self._record(msg)

    def _record(self, msg: Any) -> None:
        tlog = self._tlog
        if tlog is None:
            return
        try:
            buf = msg.get_msgbuf()
        except (AttributeError, TypeError):
            return
        if buf:
            tlog.write(bytes(buf))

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
        from gcs_planner.link.pymavlink_transport import TlogWriter, enable_signing

        if self.system_ids is not None and self._factory is default_transport_factory:
            transport = self._factory(self.conn, system_ids=tuple(sorted(self.system_ids)))
        else:
            transport = self._factory(self.conn)
        if self._signing_key is not None:
            enable_signing(transport, self._signing_key)
        self.sessions += 1
        tlog = None
        if self._tlog_dir is not None:
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
            safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.conn)
            tlog = TlogWriter(self._tlog_dir / f"{stamp}-{self.name}-{safe}-s{self.sessions}.tlog")
            self.tlog_paths.append(tlog.path)
        with self._send_lock:
            self._transport = transport
            self._tlog = tlog
        self._opened.set()
        self._on_event("link.open", link=self.name, conn=self.conn, session=self.sessions,
                       tlog=str(tlog.path) if tlog else None)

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
        from gcs_planner.link.pymavlink_transport import send_gcs_heartbeat

        try:
            send_gcs_heartbeat(self)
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
            self._record(msg)
            self._dispatch(msg, now)
        return None

    def _dispatch(self, msg: Any, now: float) -> None:
        sysid = msg.get_srcSystem()
        mtype = msg.get_type()
        if sysid == GCS_SYSTEM_ID or sysid == 0:
            return
        if self.system_ids is not None and sysid not in self.system_ids:
            return  # not a configured vehicle: it does not join a session
        if mtype == "HEARTBEAT" and not is_vehicle_heartbeat(msg):
            return  # another ground station, a camera, ...
        with self._registry_lock:
            tel = self._registry.get(sysid)
            if tel is None and mtype == "HEARTBEAT":
                tel = VehicleTelemetry(VehicleInfo.from_heartbeat(msg), self.name)
                known = self.known_missions.get(sysid)
                if known is not None:  # what the store says it holds (from before a restart)
                    tel.mission_uploaded_total, tel.mission_plan_id = known
                self._registry[sysid] = tel
                self._on_event("vehicle.seen", system_id=sysid, link=self.name, conn=self.conn)
            if tel is not None:
                tel.update(msg, mtype, now, self.name)
        with self._subs_lock:
            subs = list(self._subs.get(sysid, ()))
        for q in subs:
            q.put(msg)


class VehicleManager:
    """All links and the vehicles seen on them.

    Parameters
    ----------
    connections : sequence of str
        Connection strings, one link each.
    tlog_dir : Path or None
        Where every link session's tlog is written (created private by the caller).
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
            tlog_dir.mkdir(parents=True, exist_ok=True)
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

    def session_for(self, system_id: int, *, wait_s: float = 0.0, **kwargs: Any):
        """A :class:`~gcs_planner.link.session.VehicleSession` with ``system_id`` over its link
        (heard within ``wait_s``); ``kwargs`` go to :meth:`VehicleSession.attach`.  Closing the
        session closes only this job's transport (the link stays up)."""
        from gcs_planner.link.session import VehicleSession

        tel = self.wait_for_vehicle(system_id, wait_s)
        return VehicleSession.attach(self.transport_for(system_id), tel.info, **kwargs)

    def note_mission(self, system_id: int, total_items: int, plan_id: str, *,
                     ends_rtl: bool = False) -> None:
        """Record a verified upload, so mission progress is reported against its item count
        (``ends_rtl``: complete at the item before its final RTL item)."""
        with self._lock:
            tel = self._registry.get(system_id)
            if tel is not None:
                tel.mission_uploaded_total = total_items
                tel.mission_ends_rtl = bool(ends_rtl)
                tel.mission_last_reached_seq = None
                tel.mission_plan_id = plan_id
