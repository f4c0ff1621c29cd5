"""The sim's side of the radio: a UDP socket on loopback, seeded link faults, and a tlog.

Connection strings (pymavlink spelling):

- ``udpin:HOST:PORT`` — the sim binds HOST:PORT (PORT 0 = pick a free one) and answers every peer
  that has sent it a datagram in the last :data:`PEER_TIMEOUT_S` seconds (several GCSs at once).
  The GCS uses ``udpout:HOST:PORT``.
- ``udpout:HOST:PORT`` — the sim binds an ephemeral port and sends to HOST:PORT, where the GCS
  listens with ``udpin:HOST:PORT``; peers that write to the sim's port are answered too.

Faults are applied per direction (``in`` = GCS → sim, ``out`` = sim → GCS), each with its own
seeded ``random.Random``: loss, duplication, reordering (a packet is held back and released after
the next one, or after :data:`REORDER_HOLD_S`) and latency; and, deterministically, the loss of
every packet of chosen message types (``--drop-in-msg``, e.g. a router that filters setpoints).  Link timing (latency, the reorder
hold) runs on the wall clock, like a radio; flight runs on the sim clock (see ``sim.autopilot``).

The tlog holds both directions in the standard format: for each MAVLink packet an 8-byte
big-endian timestamp in microseconds since the Unix epoch, then the raw packet.  The timestamp is
``epoch at start + simulated time``, so a replay sees simulated time.
"""

from __future__ import annotations

import heapq
import logging
import random
import socket
import struct
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import BinaryIO

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 30.0
REORDER_HOLD_S = 0.05
MAX_DATAGRAM = 65535


@dataclass(frozen=True)
class LinkFaults:
    """Fault settings for one direction: probabilities in [0, 1], latency in milliseconds."""

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    latency_ms: float = 0.0
    drop_msgids: frozenset[int] = frozenset()  # every packet of these MAVLink message ids is lost

    def __post_init__(self) -> None:
        for name in ("loss", "dup", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"LinkFaults.{name} must be within [0, 1], got {value!r}")
        if not self.latency_ms >= 0.0:
            raise ValueError(f"LinkFaults.latency_ms must be >= 0, got {self.latency_ms!r}")

    def updated(self, **changes: object) -> LinkFaults:
        """A copy with the given fields changed (unknown names raise ``TypeError``)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``udpin:``/``udpout:`` connection string."""

    mode: str  # "udpin" or "udpout"
    host: str
    port: int

    @classmethod
    def parse(cls, conn: str) -> Endpoint:
        """Parse ``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` (also ``udp:`` = ``udpin:``)."""
        parts = conn.split(":")
        if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "udp"):
            raise ValueError(
                f"--connect: expected udpin:HOST:PORT or udpout:HOST:PORT, got {conn!r}")
        try:
            port = int(parts[2])
        except ValueError:
            raise ValueError(f"--connect: port must be an integer, got {parts[2]!r}") from None
        if not 0 <= port <= 65535 or (parts[0] == "udpout" and port == 0):
            raise ValueError(f"--connect: port out of range in {conn!r}")
        mode = "udpin" if parts[0] == "udp" else parts[0]
        return cls(mode, parts[1] or "127.0.0.1", port)


#: receive buffer asked for (capped by the kernel's net.core.rmem_max): the usual 208 KiB holds
#: only ~256 small datagrams, a fraction of a second of telemetry at a high speed-up
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024


def big_receive_buffer(sock: socket.socket) -> None:
    """Ask for :data:`RECEIVE_BUFFER_BYTES` of receive buffer on ``sock`` (best effort)."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
    except OSError as exc:
        log.debug("SO_RCVBUF: %s", exc)


class TlogWriter:
    """Append MAVLink packets to a ``.tlog`` (timestamp µs big-endian + raw bytes)."""

    def __init__(self, path: Path | str, epoch_s: float) -> None:
        self.path = Path(path)
        self._fh: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._epoch_us = int(epoch_s * 1e6)
        self.packets = 0

    def write(self, sim_time_s: float, packet: bytes) -> None:
        if self._fh is None:
            return
        self._fh.write(struct.pack(">Q", self._epoch_us + int(round(sim_time_s * 1e6))))
        self._fh.write(packet)
        self.packets += 1

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def packet_msgid(packet: object) -> int | None:
    """The message id in a MAVLink 1 or 2 packet's header (None if it is neither)."""
    if isinstance(packet, bytes):
        if len(packet) >= 10 and packet[0] == 0xFD:
            return packet[7] | packet[8] << 8 | packet[9] << 16
        if len(packet) >= 6 and packet[0] == 0xFE:
            return packet[5]
    return None


class _Direction:
    """Fault pipeline for one direction; ``push`` then ``due`` yields what to deliver now."""

    def __init__(self, faults: LinkFaults, seed: int) -> None:
        self.faults = faults
        self.rng = random.Random(seed)
        self._queue: list[tuple[float, int, object]] = []  # (release wall time, order, item)
        self._order = 0
        self._held: tuple[float, object] | None = None
        self.dropped = 0
        self.duplicated = 0
        self.reordered = 0

    def _enqueue(self, now: float, item: object) -> None:
        self._order += 1
        heapq.heappush(self._queue, (now + self.faults.latency_ms / 1000.0, self._order, item))

    def push(self, now: float, item: object) -> None:
        f = self.faults
        copies = 1
        if f.drop_msgids and packet_msgid(item) in f.drop_msgids:
            self.dropped += 1
            return
        if f.loss and self.rng.random() < f.loss:
            self.dropped += 1
            copies = 0
        elif f.dup and self.rng.random() < f.dup:
            self.duplicated += 1
            copies = 2
        for _ in range(copies):
            if self._held is None and f.reorder and self.rng.random() < f.reorder:
                self.reordered += 1
                self._held = (now, item)
                continue
            self._enqueue(now, item)
            if self._held is not None:
                self._enqueue(now, self._held[1])
                self._held = None

    def due(self, now: float) -> list[object]:
        if self._held is not None and now - self._held[0] >= REORDER_HOLD_S:
            self._enqueue(now, self._held[1])
            self._held = None
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        return out

    def clear(self) -> None:
        self._queue.clear()
        self._held = None


class UdpLink:
    """Datagram link with faults; one MAVLink packet per outgoing datagram."""

    def __init__(self, endpoint: Endpoint, *, faults_in: LinkFaults, faults_out: LinkFaults,
                 seed: int) -> None:
        self.endpoint = endpoint
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if endpoint.mode == "udpin":
            self.sock.bind((endpoint.host, endpoint.port))
            self._fixed_peer: tuple[str, int] | None = None
        else:
            self.sock.bind((endpoint.host if endpoint.host != "0.0.0.0" else "127.0.0.1", 0))
            self._fixed_peer = (endpoint.host, endpoint.port)
        self.sock.setblocking(False)
        big_receive_buffer(self.sock)  # a sim held off the CPU keeps what the GCS sent
        self.local_port = self.sock.getsockname()[1]
        self._peers: dict[tuple[str, int], float] = {}
        self.inbound = _Direction(faults_in, seed * 2 + 1)
        self.outbound = _Direction(faults_out, seed * 2 + 2)
        self.bytes_in = 0
        self.bytes_out = 0

    @property
    def gcs_connection(self) -> str:
        """The pymavlink connection string a GCS uses to reach this link."""
        host = self.endpoint.host if self.endpoint.host != "0.0.0.0" else "127.0.0.1"
        if self.endpoint.mode == "udpin":
            return f"udpout:{host}:{self.local_port}"
        return f"udpin:{self.endpoint.host}:{self.endpoint.port}"

    def set_faults(self, direction: str, **changes: float) -> None:
        """Change fault settings; ``direction`` is ``in``, ``out`` or ``both``."""
        if direction not in ("in", "out", "both"):
            raise ValueError(f"direction must be in, out or both, got {direction!r}")
        if direction in ("in", "both"):
            self.inbound.faults = self.inbound.faults.updated(**changes)
        if direction in ("out", "both"):
            self.outbound.faults = self.outbound.faults.updated(**changes)

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self) -> list[bytes]:
        """Drain the socket; returns the datagrams that survive the inbound faults now."""
        now = time.monotonic()
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ICMP port unreachable surfaced on Linux
                log.debug("recvfrom: %s", exc)
                continue
            self._peers[addr] = now
            self.bytes_in += len(data)
            self.inbound.push(now, data)
        return [d for d in self.inbound.due(now) if isinstance(d, bytes)]

    def send(self, packet: bytes) -> None:
        """Queue one packet through the outbound faults."""
        self.outbound.push(time.monotonic(), packet)

    def flush(self) -> list[bytes]:
        """Put due outbound packets on the wire; returns those sent (for the tlog)."""
        now = time.monotonic()
        sent = []
        peers = [a for a, t in self._peers.items() if now - t < PEER_TIMEOUT_S]
        if self._fixed_peer is not None and self._fixed_peer not in peers:
            peers.append(self._fixed_peer)
        for packet in self.outbound.due(now):
            assert isinstance(packet, bytes)
            if not peers:
                continue
            for addr in peers:
                try:
                    self.sock.sendto(packet, addr)
                except OSError as exc:
                    log.debug("sendto %s: %s", addr, exc)
            self.bytes_out += len(packet)
            sent.append(packet)
        return sent

    def drop_pending(self) -> None:
        """Forget queued packets in both directions (used by the reboot fault)."""
        self.inbound.clear()
        self.outbound.clear()

    def close(self) -> None:
        self.sock.close()
