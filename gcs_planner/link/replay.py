"""A replay transport: plays back the vehicle side of a recorded mission session.

A :class:`RecordedSession` is the mission-protocol traffic between one ground station and one
vehicle during one recorded transfer (cut from a ``.tlog`` by :func:`load_session`).
:class:`ReplayTransport` implements :class:`~gcs_planner.link.transport.Transport` for the
ground-station side: the client under test sends, and the transport answers with the recorded
vehicle messages in the recorded order and with the recorded delays, measured from the moment
the client sent the ground-station message that preceded them in the recording. Every
mission-protocol message the client sends is checked against the next recorded ground-station
message (type and fields); the first difference is a :class:`Divergence`, after which the
recorded vehicle falls silent (as a real one would not know what to answer).

Non-mission messages the client sends (heartbeats, commands) are ignored. Messages go through
MAVLink encoding and decoding, so what is compared is what a wire would carry.

    session = load_session("upload.tlog", direction=TransferDirection.UPLOAD)
    transport = ReplayTransport(session)          # a FakeClock by default: nothing waits
    MissionClient(transport, session.vehicle_system).upload(session.items)
    transport.assert_replayed()                   # LinkError naming the first divergence
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs_planner.errors import ConfigError, InputError, LinkError
from gcs_planner.link.transport import Clock
from gcs_planner.mission.items import MissionItem
from gcs_planner.replay.logread import analyse_tlog_bytes, iter_tlog_records
from gcs_planner.replay.transfers import MissionTransfer, TransferDirection

#: The messages a session is made of (and the only ones compared when the client sends).
MISSION_PROTOCOL = frozenset({
    "MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT",
    "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_CLEAR_ALL",
})

#: Fields compared per message type (target ids are compared for every type that has them).
_COMPARED = {
    "MISSION_REQUEST_LIST": ("mission_type",),
    "MISSION_COUNT": ("count", "mission_type"),
    "MISSION_REQUEST": ("seq", "mission_type"),
    "MISSION_REQUEST_INT": ("seq", "mission_type"),
    "MISSION_ITEM": ("seq", "frame", "command", "current", "autocontinue", "param1", "param2",
                     "param3", "param4", "x", "y", "z", "mission_type"),
    "MISSION_ITEM_INT": ("seq", "frame", "command", "current", "autocontinue", "param1",
                         "param2", "param3", "param4", "x", "y", "z", "mission_type"),
    "MISSION_ACK": ("type", "mission_type"),
    "MISSION_CLEAR_ALL": ("mission_type",),
}


@dataclass(frozen=True)
class RecordedMessage:
    """One recorded message: time (s from the session start), side, decoded message."""

    t_s: float
    from_vehicle: bool
    message: Any
    offset_byte: int

    @property
    def name(self) -> str:
        return self.message.get_type()


@dataclass(frozen=True)
class RecordedSession:
    """The traffic of one recorded transfer between a ground station and a vehicle."""

    source: str
    vehicle_system: int
    vehicle_component: int
    gcs_system: int
    gcs_component: int
    messages: tuple[RecordedMessage, ...]
    transfer: MissionTransfer | None = None

    def __post_init__(self) -> None:
        if not self.messages:
            raise ConfigError(f"RecordedSession.messages: empty (from {self.source})")

    @property
    def items(self) -> tuple[MissionItem, ...]:
        """The items of the recorded transfer (what the recorded uploader sent)."""
        return () if self.transfer is None else self.transfer.items

    @property
    def gcs_messages(self) -> tuple[RecordedMessage, ...]:
        return tuple(m for m in self.messages if not m.from_vehicle)

    @property
    def vehicle_messages(self) -> tuple[RecordedMessage, ...]:
        return tuple(m for m in self.messages if m.from_vehicle)


@functools.lru_cache(maxsize=4)
def _read_tlog_cached(path: str, mtime_ns: int, size: int):
    data = Path(path).read_bytes()
    records = tuple(r for r in iter_tlog_records(data) if r.name in MISSION_PROTOCOL)
    return analyse_tlog_bytes(data, path=path), records


def _read_tlog(path: str):
    st = Path(path).stat()
    return _read_tlog_cached(path, st.st_mtime_ns, st.st_size)


def load_session(
    path: str | Path,
    *,
    direction: TransferDirection = TransferDirection.UPLOAD,
    occurrence: int = 0,
    min_items: int = 1,
    vehicle_system: int | None = None,
    margin_s: float = 1e-6,
) -> RecordedSession:
    """Cut one transfer's mission traffic out of a ``.tlog``.

    Parameters
    ----------
    path : path
        A tlog holding both sides of the conversation.
    direction : TransferDirection
        Which kind of transfer to take.
    occurrence : int
        Which one (0 = first) of the transfers of that kind with at least ``min_items`` items
        and, if given, with ``vehicle_system``.
    margin_s : float
        Messages this long before/after the transfer are kept too (s).

    Raises
    ------
    InputError
        When no such transfer is in the log.
    """
    report, records = _read_tlog(str(path))
    candidates = [t for t in report.transfers if t.direction is direction
                  and len(t.items) >= min_items
                  and (vehicle_system is None or t.vehicle_system == vehicle_system)]
    if len(candidates) <= occurrence:
        raise InputError(f"{path}: {len(candidates)} {direction.value} transfers with >= "
                         f"{min_items} items; wanted number {occurrence + 1}")
    tr = candidates[occurrence]
    t0 = (report.start_unix_s or 0.0) * 1e6
    vehicle, gcs = tr.vehicle_system, tr.gcs_system
    msgs: list[RecordedMessage] = []
    for r in records:
        m = r.message
        if m is None or r.name not in MISSION_PROTOCOL:
            continue
        t_s = (r.timestamp_us - t0) / 1e6
        if tr.first_offset_byte is not None and tr.last_offset_byte is not None:
            if not tr.first_offset_byte <= r.offset_byte <= tr.last_offset_byte:
                continue
        elif not tr.start_s - margin_s <= t_s <= tr.end_s + margin_s:
            continue
        if int(getattr(m, "mission_type", 0) or 0) != tr.mission_type:
            continue
        src, dst = m.get_srcSystem(), getattr(m, "target_system", None)
        if src == vehicle and dst in (gcs, 0, None):
            msgs.append(RecordedMessage(t_s, True, m, r.offset_byte))
        elif src == gcs and dst == vehicle:
            msgs.append(RecordedMessage(t_s, False, m, r.offset_byte))
    start = msgs[0].t_s if msgs else 0.0
    msgs = [RecordedMessage(m.t_s - start, m.from_vehicle, m.message, m.offset_byte)
            for m in msgs]
    return RecordedSession(str(path), tr.vehicle_system, tr.vehicle_component, tr.gcs_system,
                           tr.gcs_component, tuple(msgs), tr)


@dataclass(frozen=True)
class Divergence:
    """The client did not do what the recorded ground station did."""

    index: int
    t_s: float
    expected: str
    got: str
    differences: tuple[str, ...]

    def __str__(self) -> str:
        diff = "; ".join(self.differences)
        return (f"at recorded message {self.index} (t={self.t_s:.3f} s): expected {self.expected},"
                f" got {self.got}" + (f" ({diff})" if diff else ""))


def _describe(msg: Any) -> str:
    name = msg.get_type()
    fields = [f"{k}={getattr(msg, k)}" for k in _COMPARED.get(name, ())[:3]
              if hasattr(msg, k)]
    return f"{name}({', '.join(fields)})"


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        fa, fb = float(a), float(b)
        if math.isnan(fa) and math.isnan(fb):
            return True
        return abs(fa - fb) <= 1e-6 * max(1.0, abs(fa))
    return a == b


def compare_messages(expected: Any, got: Any, ignore_fields: Sequence[str] = ()) -> tuple[str, ...]:
    """Differences between a recorded and a sent message (empty when they match)."""
    if expected.get_type() != got.get_type():
        return (f"type {got.get_type()} instead of {expected.get_type()}",)
    out = []
    names = list(_COMPARED.get(expected.get_type(), ())) + ["target_system", "target_component"]
    for k in names:
        if k in ignore_fields or not hasattr(expected, k):
            continue
        a, b = getattr(expected, k), getattr(got, k, None)
        if b is None or not _same(a, b):
            out.append(f"{k}: recorded {a!r}, sent {b!r}")
    return tuple(out)


class ReplayTransport:
    """The ground-station end of a link whose far end replays a :class:`RecordedSession`.

    Parameters
    ----------
    session : RecordedSession
    clock : Clock, optional
        Default: a :class:`~gcs_planner.link.memory.FakeClock` (recorded delays pass instantly
        and deterministically).
    time_scale : float
        Multiplies every recorded delay (2.0: a vehicle twice as slow).
    ignore_fields : sequence of str
        Message fields not compared (e.g. ``("current",)`` when the client normalises the
        current flag differently from the recorded ground station).
    """

    def __init__(self, session: RecordedSession, clock: Clock | None = None, *,
                 time_scale: float = 1.0, ignore_fields: Sequence[str] = ()) -> None:
        from gcs_planner.link.dialect import new_mav
        from gcs_planner.link.memory import FakeClock

        if not time_scale >= 0:
            raise ConfigError(f"time_scale: expected >= 0, got {time_scale!r}")
        self.session = session
        self._clock: Clock = clock if clock is not None else FakeClock()
        self.time_scale = float(time_scale)
        self.ignore_fields = tuple(ignore_fields)
        self.mav = new_mav(session.gcs_system, session.gcs_component)
        self._decoder = new_mav(session.gcs_system, session.gcs_component)
        self._msgs = session.messages
        n = len(self._msgs)
        self._next_gcs = self._next_index(0, vehicle=False)
        self._next_vehicle = self._next_index(0, vehicle=True)
        self._match_clock_s: dict[int, float] = {-1: self._clock.monotonic()}
        self._last_delivery_s = self._clock.monotonic()
        self._divergences: list[Divergence] = []
        self.sent: list[Any] = []
        self.delivered: list[Any] = []
        self.ignored = 0
        self._closed = False
        self._n = n

    # -- Transport ------------------------------------------------------------------------------
    @property
    def endpoint(self) -> str:
        return f"replay:{Path(self.session.source).name}"

    @property
    def clock(self) -> Clock:
        return self._clock

    def send(self, msg: Any) -> None:
        if self._closed:
            raise LinkError("send on a closed replay transport", endpoint=self.endpoint)
        wire = self._decoder.decode(bytearray(msg.pack(self.mav)))
        self.sent.append(wire)
        name = wire.get_type()
        if name not in MISSION_PROTOCOL:
            self.ignored += 1
            return
        if self._divergences:
            return
        now = self._clock.monotonic()
        if self._next_gcs >= self._n:
            self._divergences.append(Divergence(self._n, now, "nothing (the recording ended)",
                                                _describe(wire), ()))
            return
        rec = self._msgs[self._next_gcs]
        diffs = compare_messages(rec.message, wire, self.ignore_fields)
        if diffs:
            self._divergences.append(Divergence(self._next_gcs, rec.t_s, _describe(rec.message),
                                                _describe(wire), diffs))
            return
        self._match_clock_s[self._next_gcs] = now
        self._next_gcs = self._next_index(self._next_gcs + 1, vehicle=False)

    def recv(self, timeout_s: float) -> Any | None:
        now = self._clock.monotonic()
        deadline = now + max(0.0, float(timeout_s))
        due = self._due_s()
        if due is not None and due <= deadline:
            if due > now:
                self._clock.sleep(due - now)
            rec = self._msgs[self._next_vehicle]
            self._next_vehicle = self._next_index(self._next_vehicle + 1, vehicle=True)
            self._last_delivery_s = max(self._last_delivery_s, self._clock.monotonic())
            self.delivered.append(rec.message)
            return rec.message
        if deadline > now:
            self._clock.sleep(deadline - now)
        return None

    def close(self) -> None:
        self._closed = True

    # -- replay state ---------------------------------------------------------------------------
    @property
    def divergences(self) -> tuple[Divergence, ...]:
        return tuple(self._divergences)

    @property
    def finished(self) -> bool:
        """Every recorded message was matched (ground station) or delivered (vehicle)."""
        return self._next_gcs >= self._n and self._next_vehicle >= self._n

    def remaining(self) -> tuple[RecordedMessage, ...]:
        """Recorded messages not yet matched or delivered."""
        first = min(self._next_gcs, self._next_vehicle)
        return tuple(m for i, m in enumerate(self._msgs) if i >= first and (
            (m.from_vehicle and i >= self._next_vehicle)
            or (not m.from_vehicle and i >= self._next_gcs)))

    def assert_replayed(self) -> None:
        """Raise :class:`LinkError` unless the client followed the recording to its end."""
        if self._divergences:
            raise LinkError(f"behaviour drifted from the recording: {self._divergences[0]}",
                            endpoint=self.endpoint)
        rest = self.remaining()
        if rest:
            raise LinkError(
                f"{len(rest)} recorded messages not replayed; next: "
                f"{'vehicle' if rest[0].from_vehicle else 'ground station'} "
                f"{_describe(rest[0].message)} at t={rest[0].t_s:.3f} s", endpoint=self.endpoint)

    def _next_index(self, start: int, *, vehicle: bool) -> int:
        i = start
        while i < len(self._msgs) and self._msgs[i].from_vehicle is not vehicle:
            i += 1
        return i

    def _due_s(self) -> float | None:
        """Clock time at which the next vehicle message is due (None: waiting for the client)."""
        j = self._next_vehicle
        if self._divergences or j >= self._n or j > self._next_gcs:
            return None
        g = j - 1
        while g >= 0 and self._msgs[g].from_vehicle:
            g -= 1
        anchor_s = self._match_clock_s[g]
        t_ref = self._msgs[g].t_s if g >= 0 else 0.0
        due = anchor_s + (self._msgs[j].t_s - t_ref) * self.time_scale
        return max(due, self._last_delivery_s)
