"""An in-memory MAVLink transport pair with a fake clock and fault injection, for protocol tests.

Messages really go through MAVLink 2 encoding (``msg.pack`` then ``parse_buffer``), so what the
peer sees is what a wire would carry (float32 parameters, int32 coordinates, header ids).

Determinism: with a :class:`FakeClock`, nothing waits.  ``recv(timeout_s)`` on an empty queue
advances the fake clock to the next scheduled event (a delayed message, a timer of the scripted
vehicle) or to the deadline, whichever comes first.  A peer may install a ``handler`` that is
called synchronously for every message delivered to it: a scripted vehicle answers inside the
sender's ``send`` call, so a whole mission transfer runs in one thread, in a fixed order.

Fault injection is per direction (the faults of a transport apply to what it *sends*)::

    gcs, vehicle = MemoryTransport.pair(FakeClock())
    gcs.faults.drop(lambda m: m.get_type() == "MISSION_COUNT", times=1)
    vehicle.faults.duplicate(lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq == 2)
    vehicle.faults.delay(lambda m: m.get_type() == "MISSION_REQUEST_INT", delay_s=0.2)
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gcs_planner.link.dialect import new_mav
from gcs_planner.link.transport import GCS_COMPONENT_ID, GCS_SYSTEM_ID, Clock, SystemClock

log = logging.getLogger(__name__)

Predicate = Callable[[Any], bool]


class FakeClock:
    """A deterministic clock with a timer queue.

    ``sleep`` and :meth:`advance_to` move time forward and run, in time order, every callback
    scheduled with :meth:`call_at` / :meth:`call_later` that falls due.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = float(start_s)
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self._counter = itertools.count()

    def monotonic(self) -> float:
        return self._now_s

    def sleep(self, duration_s: float) -> None:
        self.advance_to(self._now_s + max(0.0, float(duration_s)))

    def call_at(self, when_s: float, callback: Callable[[], None]) -> None:
        """Run ``callback`` when fake time reaches ``when_s`` (s)."""
        heapq.heappush(self._events, (float(when_s), next(self._counter), callback))

    def call_later(self, delay_s: float, callback: Callable[[], None]) -> None:
        self.call_at(self._now_s + max(0.0, float(delay_s)), callback)

    def next_event_s(self) -> float | None:
        """Time of the next scheduled callback, or ``None``."""
        return self._events[0][0] if self._events else None

    def advance_to(self, when_s: float) -> None:
        """Move time to ``when_s`` (never backwards), running due callbacks in order."""
        while self._events and self._events[0][0] <= when_s:
            t_s, _, callback = heapq.heappop(self._events)
            self._now_s = max(self._now_s, t_s)
            callback()
        self._now_s = max(self._now_s, float(when_s))


@dataclass
class _Fault:
    kind: str  # "drop" | "duplicate" | "delay"
    predicate: Predicate
    times: int | None  # None = every matching message
    delay_s: float = 0.0
    hits: int = 0


class FaultPlan:
    """Faults applied to the messages one side sends (see the module docstring)."""

    def __init__(self) -> None:
        self._faults: list[_Fault] = []

    def drop(self, predicate: Predicate, *, times: int | None = 1) -> None:
        """Lose matching messages (the first ``times`` of them; ``None`` = all)."""
        self._faults.append(_Fault("drop", predicate, times))

    def duplicate(self, predicate: Predicate, *, times: int | None = 1) -> None:
        """Deliver matching messages twice."""
        self._faults.append(_Fault("duplicate", predicate, times))

    def delay(self, predicate: Predicate, *, delay_s: float, times: int | None = 1) -> None:
        """Deliver matching messages ``delay_s`` later (later messages overtake: reordering)."""
        self._faults.append(_Fault("delay", predicate, times, delay_s=float(delay_s)))

    def clear(self) -> None:
        self._faults.clear()

    def apply(self, msg: Any) -> list[float]:
        """Delivery delays (s) for one message: ``[]`` dropped, ``[0]`` normal, two = duplicated."""
        deliveries = [0.0]
        for fault in self._faults:
            if fault.times is not None and fault.hits >= fault.times:
                continue
            if not fault.predicate(msg):
                continue
            fault.hits += 1
            if fault.kind == "drop":
                return []
            if fault.kind == "duplicate":
                deliveries.append(deliveries[-1])
            elif fault.kind == "delay":
                deliveries = [d + fault.delay_s for d in deliveries]
        return deliveries


class MemoryTransport:
    """One end of an in-memory MAVLink link (implements :class:`~gcs_planner.link.transport.Transport`).

    Create ends with :meth:`pair`.  Attributes: ``faults`` (:class:`FaultPlan` for what this end
    sends), ``sent`` (every message this end sent, before faults), ``handler`` (optional callable
    run synchronously for each message delivered to this end, instead of queueing it).
    """

    def __init__(
        self, name: str, clock: Clock, source_system: int, source_component: int
    ) -> None:
        self._name = name
        self._clock = clock
        self.mav = new_mav(source_system, source_component)
        self.peer: MemoryTransport | None = None
        self.faults = FaultPlan()
        self.sent: list[Any] = []
        self.sent_times_s: list[float] = []
        self._send_lock = threading.RLock()
        self.handler: Callable[[Any], None] | None = None
        self._inbox: deque[Any] = deque()
        self._cond = threading.Condition()
        self._closed = False

    @classmethod
    def pair(
        cls,
        clock: Clock | None = None,
        *,
        gcs_system: int = GCS_SYSTEM_ID,
        gcs_component: int = GCS_COMPONENT_ID,
        vehicle_system: int = 1,
        vehicle_component: int = 1,
    ) -> tuple[MemoryTransport, MemoryTransport]:
        """A connected ``(gcs_side, vehicle_side)`` pair sharing ``clock`` (default a FakeClock)."""
        clock = FakeClock() if clock is None else clock
        gcs = cls("memory:gcs", clock, gcs_system, gcs_component)
        vehicle = cls("memory:vehicle", clock, vehicle_system, vehicle_component)
        gcs.peer, vehicle.peer = vehicle, gcs
        return gcs, vehicle

    # -- Transport protocol -------------------------------------------------------------------
    @property
    def endpoint(self) -> str:
        return self._name

    @property
    def clock(self) -> Clock:
        return self._clock

    @property
    def source_system(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self.mav.srcComponent)

    def send(self, msg: Any) -> None:
        """Encode ``msg`` with this end's ids and deliver it to the peer (through the faults)."""
        if self._closed:
            return
        with self._send_lock:
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            self.sent.append(msg)
            self.sent_times_s.append(self._clock.monotonic())
        peer = self.peer
        if peer is None or peer._closed:
            return
        for delay_s in self.faults.apply(msg):
            if delay_s > 0 and isinstance(self._clock, FakeClock):
                self._clock.call_later(delay_s, lambda b=buf: peer._deliver(b))
            elif delay_s > 0:
                threading.Timer(delay_s, peer._deliver, args=(buf,)).start()
            else:
                peer._deliver(buf)

    def recv(self, timeout_s: float) -> Any | None:
        """The next message from the peer, or ``None`` after ``timeout_s`` (on the clock)."""
        if isinstance(self._clock, FakeClock):
            return self._recv_fake(float(timeout_s))
        return self._recv_threaded(float(timeout_s))

    def close(self) -> None:
        self._closed = True
        with self._cond:
            self._cond.notify_all()

    # -- internals ----------------------------------------------------------------------------
    def _deliver(self, buf: bytes) -> None:
        if self._closed:
            return
        msgs = self.mav.parse_buffer(buf) or []
        for msg in msgs:
            if self.handler is not None:
                self.handler(msg)
            else:
                with self._cond:
                    self._inbox.append(msg)
                    self._cond.notify_all()

    def _recv_fake(self, timeout_s: float) -> Any | None:
        clock = self._clock
        assert isinstance(clock, FakeClock)
        deadline_s = clock.monotonic() + max(0.0, timeout_s)
        while True:
            if self._inbox:
                return self._inbox.popleft()
            if self._closed:
                return None
            next_s = clock.next_event_s()
            if next_s is not None and next_s <= deadline_s:
                clock.advance_to(next_s)
                continue
            clock.advance_to(deadline_s)
            return self._inbox.popleft() if self._inbox else None

    def _recv_threaded(self, timeout_s: float) -> Any | None:
        deadline_s = self._clock.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while not self._inbox and not self._closed:
                remaining_s = deadline_s - self._clock.monotonic()
                if remaining_s <= 0:
                    return None
                self._cond.wait(remaining_s)
            return self._inbox.popleft() if self._inbox else None


__all__ = ["FakeClock", "FaultPlan", "MemoryTransport", "SystemClock"]
