"""The transport seam: what the MAVLink protocol clients are written against.

A :class:`Transport` moves pymavlink message objects (``MAVLink_*_message``) to and from one
peer.  Backends:

* ``pymavlink_transport.PymavlinkTransport`` — a real link from a connection string
  (``udpin:``, ``udpout:``, ``tcp:``, serial), MAVLink 2;
* ``memory.MemoryTransport`` — an in-memory pair for protocol unit tests, with a fake clock and
  fault injection;
* ``replay.ReplayTransport`` — plays back the vehicle side of a recorded session.

Clients never read the wall clock directly: they take a :class:`Clock`, so tests and replays run
deterministically.
"""

from __future__ import annotations

import time
from typing import Any, Protocol, runtime_checkable

#: MAVLink system id of a ground station (MAVLink convention) and its component id
#: (MAV_COMP_ID_MISSIONPLANNER = 190, what QGroundControl and Mission Planner use).
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190


@runtime_checkable
class Clock(Protocol):
    """A monotonic clock in seconds; ``sleep`` may advance a fake clock instead of waiting."""

    def monotonic(self) -> float: ...

    def sleep(self, duration_s: float) -> None: ...


class SystemClock:
    """The real clock."""

    def monotonic(self) -> float:
        return time.monotonic()

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s)


@runtime_checkable
class Transport(Protocol):
    """One MAVLink peer link.

    ``send`` takes a pymavlink message object (created with ``transport.mav.<name>_encode`` or
    the ``MAVLink_<name>_message`` constructors) and sends it with this transport's source
    system/component ids.  ``recv`` returns the next message from the peer, or ``None`` when
    ``timeout_s`` passes with nothing (on the transport's clock).
    """

    #: A pymavlink ``MAVLink`` object used to build messages (``mav.mission_count_encode(...)``).
    mav: Any

    @property
    def endpoint(self) -> str: ...

    @property
    def clock(self) -> Clock: ...

    def send(self, msg: Any) -> None: ...

    def recv(self, timeout_s: float) -> Any | None: ...

    def close(self) -> None: ...
