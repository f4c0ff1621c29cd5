"""A UDP relay with seeded loss in each direction, for interop tests against peers that have
no fault injection of their own (MAVSDK's mission_raw_server).

Topology: the peer sends to ``relay.peer_port``; the relay forwards to the ground station at
``gcs_port`` (``udpin:127.0.0.1:gcs_port``) from its own socket, and what the ground station
answers to that socket goes back to the peer.  One MAVLink packet per datagram both ways, so a
dropped datagram is a dropped message.
"""

from __future__ import annotations

import random
import select
import socket
import threading


class LossyRelay:
    def __init__(self, gcs_port: int, *, loss: float, seed: int) -> None:
        self.gcs_addr = ("127.0.0.1", gcs_port)
        self.loss = float(loss)
        self._rng_up = random.Random(seed * 2 + 1)     # peer -> gcs
        self._rng_down = random.Random(seed * 2 + 2)   # gcs -> peer
        self.peer_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer_side.bind(("127.0.0.1", 0))
        self.gcs_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_side.bind(("127.0.0.1", 0))
        self.peer_port = self.peer_side.getsockname()[1]
        self._peer_addr: tuple[str, int] | None = None
        self._stop = threading.Event()
        self.dropped = [0, 0]
        self.passed = [0, 0]
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)

    def start(self) -> LossyRelay:
        self._thread.start()
        return self

    def _run(self) -> None:
        socks = [self.peer_side, self.gcs_side]
        while not self._stop.is_set():
            readable, _, _ = select.select(socks, [], [], 0.05)
            for s in readable:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.peer_side:
                    self._peer_addr = addr
                    k, rng, out, dest = 0, self._rng_up, self.gcs_side, self.gcs_addr
                else:
                    k, rng, out, dest = 1, self._rng_down, self.peer_side, self._peer_addr
                if dest is None:
                    continue
                if rng.random() < self.loss:
                    self.dropped[k] += 1
                    continue
                self.passed[k] += 1
                try:
                    out.sendto(data, dest)
                except OSError:
                    pass

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.peer_side.close()
        self.gcs_side.close()
