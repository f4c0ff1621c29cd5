"""The real transport: pymavlink's ``mavutil`` over UDP/TCP/serial, MAVLink 2, GCS ids 255/190,
a 1 Hz GCS heartbeat, and optional tlog recording of both directions.

The wire protocol and dialect are pinned here in code (``MAVLINK20=1``, dialect
``ardupilotmega``) before ``mavutil`` is imported or asked for a connection, so no variable the
user set can change what we speak.
"""

from __future__ import annotations

import errno
import logging
import os
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

from gcs_planner.errors import LinkError
from gcs_planner.link.connection import ConnectionSpec, LinkKind, parse_connection
from gcs_planner.link.dialect import DIALECT, mavlink
from gcs_planner.link.transport import (
    GCS_COMPONENT_ID,
    GCS_SYSTEM_ID,
    Clock,
    SystemClock,
    Transport,
)
from gcs_planner.units import signing_timestamp

os.environ["MAVLINK20"] = "1"  # pymavlink reads this when (re)selecting its dialect module
os.environ["MAVLINK_DIALECT"] = DIALECT
from pymavlink import mavutil  # noqa: E402  (must follow the pinning above)

log = logging.getLogger(__name__)


def _pin_dialect() -> None:
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(DIALECT)
    if mavutil.mavlink is not mavlink:  # pragma: no cover - defensive
        raise LinkError(f"pymavlink selected {mavutil.mavlink.__name__}, expected {mavlink.__name__}")


class TlogWriter:
    """Writes a ``.tlog``: each message as an 8-byte big-endian µs UNIX timestamp + raw bytes."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # mode 600: a tlog holds the whole session (positions, missions, parameters)
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        self._fh = os.fdopen(fd, "ab")
        self._lock = threading.Lock()

    def write(self, raw: bytes) -> None:
        usec = int(time.time() * 1e6)
        with self._lock:
            if self._fh.closed:
                return
            self._fh.write(struct.pack(">Q", usec) + bytes(raw))

    def close(self) -> None:
        with self._lock:
            if not self._fh.closed:
                self._fh.flush()
                self._fh.close()


#: UDP receive buffer asked for (bytes): telemetry at a few hundred datagrams a second fills the
#: usual 208 KiB default (about 300 small datagrams, each charged ~700 B) when the process is held
#: off the CPU for a second, and what overflows is lost, a MISSION_ITEM_REACHED or MISSION_ACK
#: among it.  The kernel caps the request at ``net.core.rmem_max``.
UDP_RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024


def enlarge_receive_buffer(sock: object, size: int = UDP_RECEIVE_BUFFER_BYTES) -> int:
    """Ask for a ``size``-byte receive buffer on a UDP socket (capped by the kernel); returns
    the buffer the socket has afterwards (0 for anything that is not a datagram socket)."""
    if not isinstance(sock, socket.socket) or sock.type != socket.SOCK_DGRAM:
        return 0
    try:
        if sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) < size:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    except OSError as exc:  # a platform without the option: keep its default
        log.debug("SO_RCVBUF: %s", exc)
        return 0


class PymavlinkTransport:
    """A :class:`~gcs_planner.link.transport.Transport` over ``mavutil.mavlink_connection``.

    Parameters
    ----------
    conn : str or ConnectionSpec
        Connection string (see :mod:`gcs_planner.link.connection`).
    source_system, source_component : int
        Our ids (GCS 255 / 190 by default).
    clock : Clock, optional
        Only reported through ``.clock``; socket waits are in real time.
    tlog_path : path, optional
        Record every message sent and received to this tlog.
    signing_key : bytes, optional
        MAVLink 2 signing key (32 bytes): everything sent is signed (timestamps per the signing
        spec), and only messages signed with this key are received.
    system_ids : sequence of int, optional
        Only messages from these vehicle system ids are received.  On UDP the peer address is
        pinned to the first address a HEARTBEAT of one of them came from: datagrams from other
        addresses are dropped before parsing and never answered (a spoofed HEARTBEAT from
        elsewhere neither appears as a vehicle nor redirects the link).

    A ``udpout`` link binds its socket to the local interface that routes to the named host
    (loopback for ``127.0.0.1``) instead of every interface.
    """

    def __init__(
        self,
        conn: str | ConnectionSpec,
        *,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = GCS_COMPONENT_ID,
        clock: Clock | None = None,
        tlog_path: str | Path | None = None,
        signing_key: bytes | None = None,
        system_ids: tuple[int, ...] | None = None,
    ) -> None:
        self.spec = conn if isinstance(conn, ConnectionSpec) else parse_connection(conn)
        self._clock = clock or SystemClock()
        self._lock = threading.Lock()
        _pin_dialect()
        kwargs: dict[str, Any] = dict(
            source_system=int(source_system), source_component=int(source_component),
            dialect=DIALECT, autoreconnect=True,
        )
        if self.spec.kind is LinkKind.SERIAL:
            kwargs["baud"] = self.spec.baud
        try:
            self._conn = mavutil.mavlink_connection(self.spec.to_pymavlink(), **kwargs)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open: {exc}", endpoint=str(self.spec)) from exc
        if self.spec.kind is LinkKind.UDPOUT:
            self._bind_named_interface()
        enlarge_receive_buffer(getattr(self._conn, "port", None))
        self.mav = self._conn.mav
        self.mav.robust_parsing = True
        self.signing_key: bytes | None = None
        if signing_key is not None:
            enable_signing(self, signing_key)
        self.system_ids = None if system_ids is None else frozenset(int(s) for s in system_ids)
        self.peer_address: tuple[str, int] | None = None
        self.dropped_foreign = 0
        self._src_address: tuple[str, int] | None = None
        if self.system_ids is not None and isinstance(self._conn, mavutil.mavudp):
            self._filter_datagrams()
        self._tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        self._closed = False
        log.info("opened %s as %d/%d", self.spec, source_system, source_component)

    def _bind_named_interface(self) -> None:
        """Bind the udpout socket to the interface that routes to the named host."""
        sock = getattr(self._conn, "port", None)
        if not isinstance(sock, socket.socket):
            return
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                probe.connect((self.spec.host, self.spec.port))  # no packet: picks the route
                local = probe.getsockname()[0]
            sock.bind((local, 0))
        except OSError as exc:
            self._conn.close()
            raise LinkError(f"cannot bind to the interface for {self.spec.host}: {exc}",
                            endpoint=str(self.spec)) from exc

    def _filter_datagrams(self) -> None:
        """Read the UDP socket ourselves: remember each datagram's source, and once the peer
        is pinned drop datagrams from any other address before they are parsed (so they are
        never answered either: pymavlink's udpin answers every address it has heard)."""
        conn = self._conn

        def recv(n: int | None = None) -> bytes:
            try:
                data, addr = conn.port.recvfrom(65535)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return b""
                raise
            addr = (addr[0], addr[1])
            if self.peer_address is not None and addr != self.peer_address:
                self.dropped_foreign += 1
                return b""
            self._src_address = addr
            if conn.udp_server:
                conn.clients.add(addr)
                conn.clients_last_alive[addr] = time.time()
            return data

        conn.recv = recv

    def _admit(self, msg: Any) -> bool:
        """With ``system_ids``: only those vehicles; the first HEARTBEAT pins the UDP peer."""
        if msg.get_type() == "BAD_DATA":
            return True
        if msg.get_srcSystem() not in self.system_ids:
            return False
        addr = self._src_address
        if self.peer_address is None and addr is not None:
            if msg.get_type() != "HEARTBEAT":
                return False
            self.peer_address = addr
            conn = self._conn
            if getattr(conn, "udp_server", False):  # answer the vehicle only
                conn.clients = {addr}
                conn.clients_last_alive = {addr: time.time()}
            log.info("%s: vehicle %d at %s:%d; other addresses are ignored", self.endpoint,
                     msg.get_srcSystem(), addr[0], addr[1])
        return True

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The local (address, port) of a UDP link's socket."""
        sock = getattr(self._conn, "port", None)
        return sock.getsockname() if isinstance(sock, socket.socket) else None

    @property
    def endpoint(self) -> str:
        return str(self.spec)

    @property
    def clock(self) -> Clock:
        return self._clock

    @property
    def tlog_path(self) -> Path | None:
        return self._tlog.path if self._tlog is not None else None

    def send(self, msg: Any) -> None:
        if self._closed:
            raise LinkError("send on a closed link", endpoint=self.endpoint)
        with self._lock:
            if self.signing_key is not None:
                bump_signing_timestamp(self.mav)
            try:
                self.mav.send(msg)
            except OSError as exc:
                raise LinkError(f"send failed: {exc}", endpoint=self.endpoint) from exc
            if self._tlog is not None:
                self._tlog.write(msg.get_msgbuf())

    def recv(self, timeout_s: float) -> Any | None:
        if self._closed:
            return None
        try:
            msg = self._conn.recv_match(blocking=True, timeout=max(0.0, float(timeout_s)))
        except OSError as exc:
            raise LinkError(f"receive failed: {exc}", endpoint=self.endpoint) from exc
        if msg is not None and self.system_ids is not None and not self._admit(msg):
            self.dropped_foreign += 1
            return None
        if msg is not None and self._tlog is not None and msg.get_type() != "BAD_DATA":
            self._tlog.write(msg.get_msgbuf())
        return msg

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.close()
        finally:
            if self._tlog is not None:
                self._tlog.close()

    def __enter__(self) -> PymavlinkTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bump_signing_timestamp(mav: Any) -> None:
    """Signing spec: the timestamp is at least the current time's and never goes back."""
    mav.signing.timestamp = max(int(mav.signing.timestamp), signing_timestamp(time.time()))


def enable_signing(transport: Any, key: bytes) -> None:
    """MAVLink 2 signing on a pymavlink-based transport: sign everything sent, accept only
    messages signed with ``key`` (pymavlink turns the others into BAD_DATA)."""
    if not isinstance(key, bytes | bytearray) or len(key) != 32:
        raise LinkError("signing key: expected 32 bytes")
    signing = transport.mav.signing
    signing.secret_key = bytes(key)
    signing.sign_outgoing = True
    signing.link_id = 0
    signing.timestamp = signing_timestamp(time.time())
    signing.allow_unsigned_callback = None
    if hasattr(transport, "signing_key"):
        transport.signing_key = bytes(key)


def send_gcs_heartbeat(transport: Transport) -> None:
    """One HEARTBEAT as a ground station (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, active)."""
    transport.send(transport.mav.heartbeat_encode(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))


class HeartbeatSender:
    """Sends the GCS heartbeat at ``rate_hz`` (1 Hz) from a daemon thread, or on :meth:`tick`.

    Use it as a context manager (thread) or call :meth:`tick` from your own loop (no thread,
    deterministic with a fake clock).
    """

    def __init__(self, transport: Transport, *, rate_hz: float = 1.0) -> None:
        self.transport = transport
        self.period_s = 1.0 / float(rate_hz)
        self._last_s: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = 0

    def tick(self) -> bool:
        """Send a heartbeat if one is due on the transport's clock; True when sent."""
        now_s = self.transport.clock.monotonic()
        if self._last_s is not None and now_s - self._last_s < self.period_s:
            return False
        self._last_s = now_s
        try:
            send_gcs_heartbeat(self.transport)
        except LinkError as exc:
            log.warning("heartbeat not sent: %s", exc)
            return False
        self.sent += 1
        return True

    def start(self) -> HeartbeatSender:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="gcs-heartbeat", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            send_gcs_heartbeat_safe(self.transport)
            self.sent += 1
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> HeartbeatSender:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def send_gcs_heartbeat_safe(transport: Transport) -> None:
    try:
        send_gcs_heartbeat(transport)
    except LinkError as exc:  # a closed link ends the thread's usefulness, not the program
        log.debug("heartbeat not sent: %s", exc)


def open_transport(
    conn: str | ConnectionSpec,
    *,
    source_system: int = GCS_SYSTEM_ID,
    source_component: int = GCS_COMPONENT_ID,
    clock: Clock | None = None,
    tlog_path: str | Path | None = None,
    signing_key: bytes | None = None,
    system_ids: tuple[int, ...] | None = None,
) -> PymavlinkTransport:
    """Open a pymavlink transport for ``conn`` (validated first; :class:`ConfigError` if bad);
    ``signing_key`` and ``system_ids`` as :class:`PymavlinkTransport`."""
    return PymavlinkTransport(conn, source_system=source_system,
                              source_component=source_component, clock=clock,
                              tlog_path=tlog_path, signing_key=signing_key,
                              system_ids=system_ids)
