"""The UDP link's receive buffer: big enough that a process held off the CPU keeps its telemetry."""

from __future__ import annotations

import socket
from pathlib import Path

from gcs_planner.link.pymavlink_transport import (
    UDP_RECEIVE_BUFFER_BYTES,
    PymavlinkTransport,
    enlarge_receive_buffer,
)


def _kernel_cap() -> int:
    """What the kernel grants at most (Linux reports twice the size set, for its bookkeeping)."""
    p = Path("/proc/sys/net/core/rmem_max")
    return int(p.read_text()) if p.exists() else UDP_RECEIVE_BUFFER_BYTES


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_udp_transport_asks_for_a_large_receive_buffer():
    want = min(UDP_RECEIVE_BUFFER_BYTES, _kernel_cap())
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        default = probe.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    t = PymavlinkTransport(f"udpin:127.0.0.1:{_free_port()}")
    try:
        got = t._conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        t.close()
    assert got >= want, (got, want)
    assert want <= default or got > default


def test_a_starved_reader_keeps_a_seconds_telemetry():
    """1,000 small datagrams (about a second of telemetry at a high sim speed-up) sent while
    nothing reads: with the enlarged buffer every one is still there."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        rx.bind(("127.0.0.1", 0))
        size = enlarge_receive_buffer(rx)
        if size < 2 * 1024 * 1024:  # the kernel's cap (net.core.rmem_max) is below what we ask
            assert size == min(2 * UDP_RECEIVE_BUFFER_BYTES, 2 * _kernel_cap())
            return
        for i in range(1000):
            tx.sendto(i.to_bytes(4, "big") + bytes(40), rx.getsockname())
        rx.setblocking(False)
        got = []
        while True:
            try:
                got.append(int.from_bytes(rx.recv(64)[:4], "big"))
            except BlockingIOError:
                break
    assert got == list(range(1000))


def test_not_a_datagram_socket_is_left_alone():
    assert enlarge_receive_buffer(None) == 0
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        assert enlarge_receive_buffer(s) == 0


def test_the_sims_link_asks_for_a_large_receive_buffer_too():
    from sim.link import RECEIVE_BUFFER_BYTES, Endpoint, LinkFaults, UdpLink

    link = UdpLink(Endpoint.parse("udpin:127.0.0.1:0"), faults_in=LinkFaults(),
                   faults_out=LinkFaults(), seed=0)
    try:
        got = link.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        link.close()
    assert got >= min(RECEIVE_BUFFER_BYTES, _kernel_cap())
