"""Mission-protocol transfers reconstructed from a recorded message sequence (pure core).

The shell (``gcs_planner.replay.logread``) turns recorded MAVLink packets into small
:class:`MissionMessage` records; :func:`reconstruct_transfers` walks them in log order and
rebuilds every upload, download and clear it can see, from either direction and from logs that
hold only one side of the conversation (vehicle-side-only logs are common).

How a message is attributed
---------------------------
Conversations are keyed by the unordered pair of system ids and the mission type. A
``MISSION_REQUEST_LIST`` opens a download; a ``MISSION_COUNT`` opens an upload when the sender
is a ground station (or at least not a known vehicle) and a download otherwise; a
``MISSION_CLEAR_ALL`` opens a clear. Items or requests with no open transfer open an *inferred*
one (the opening messages were not recorded). A ``MISSION_ACK`` closes the transfer. A transfer
silent for longer than ``idle_timeout_s`` is closed as timed out.

Retries seen are duplicate requests: a repeated ``MISSION_REQUEST_LIST`` before any item, a
repeated ``MISSION_COUNT`` in an upload before any request, or a repeated request for a
sequence number already requested.

No pymavlink here: items are :class:`~gcs_planner.mission.items.MissionItem` values built by the
shell.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum

from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint
from gcs_planner.mission.items import MavCmd, MavFrame, MissionItem, MissionType

#: MAV_MISSION_RESULT names (common dialect numbers).
MISSION_RESULT_NAMES: dict[int, str] = {
    0: "ACCEPTED", 1: "ERROR", 2: "UNSUPPORTED_FRAME", 3: "UNSUPPORTED", 4: "NO_SPACE",
    5: "INVALID", 6: "INVALID_PARAM1", 7: "INVALID_PARAM2", 8: "INVALID_PARAM3",
    9: "INVALID_PARAM4", 10: "INVALID_PARAM5_X", 11: "INVALID_PARAM6_Y",
    12: "INVALID_PARAM7", 13: "INVALID_SEQUENCE", 14: "DENIED", 15: "OPERATION_CANCELLED",
}


def mission_result_name(code: int | None) -> str | None:
    """Name of a MAV_MISSION_RESULT code (``"ACCEPTED"``), ``None`` for ``None``."""
    if code is None:
        return None
    return MISSION_RESULT_NAMES.get(int(code), f"UNKNOWN_{int(code)}")


def mission_type_name(mission_type: int) -> str:
    """``"MISSION"``, ``"FENCE"``, ``"RALLY"``, or ``"TYPE_<n>"`` for other values."""
    try:
        return MissionType(int(mission_type)).name
    except ValueError:
        return "ALL" if int(mission_type) == 255 else f"TYPE_{int(mission_type)}"


class MissionMsgKind(Enum):
    """The mission-protocol messages a transfer is made of (value: MAVLink message name)."""

    REQUEST_LIST = "MISSION_REQUEST_LIST"
    COUNT = "MISSION_COUNT"
    REQUEST = "MISSION_REQUEST"
    REQUEST_INT = "MISSION_REQUEST_INT"
    ITEM = "MISSION_ITEM"
    ITEM_INT = "MISSION_ITEM_INT"
    ACK = "MISSION_ACK"
    CLEAR_ALL = "MISSION_CLEAR_ALL"


_REQUESTS = (MissionMsgKind.REQUEST, MissionMsgKind.REQUEST_INT)
_ITEMS = (MissionMsgKind.ITEM, MissionMsgKind.ITEM_INT)


@dataclass(frozen=True)
class MissionMessage:
    """One recorded mission-protocol message, reduced to what transfer reconstruction needs.

    Parameters
    ----------
    t_s : float
        Time in the log, seconds from the log's first record.
    kind : MissionMsgKind
    src_system, src_component, target_system, target_component : int
        MAVLink ids of sender and addressee.
    mission_type : int
        MAV_MISSION_TYPE (0 when the message has no such field, as in MAVLink 1).
    seq : int, optional
        For requests and items.
    count : int, optional
        For ``MISSION_COUNT``.
    result : int, optional
        MAV_MISSION_RESULT for ``MISSION_ACK``.
    item : MissionItem, optional
        For items: the item as MISSION_ITEM_INT fields (``None`` if its fields were invalid).
    offset_byte : int, optional
        Byte offset of the record in the log file.
    """

    t_s: float
    kind: MissionMsgKind
    src_system: int
    src_component: int
    target_system: int
    target_component: int
    mission_type: int = 0
    seq: int | None = None
    count: int | None = None
    result: int | None = None
    item: MissionItem | None = None
    offset_byte: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.kind, MissionMsgKind):
            raise ConfigError(f"MissionMessage.kind: expected MissionMsgKind, got {self.kind!r}")
        if self.kind in _REQUESTS + _ITEMS and self.seq is None:
            raise ConfigError(f"MissionMessage.seq: required for {self.kind.value}")
        if self.kind is MissionMsgKind.COUNT and self.count is None:
            raise ConfigError("MissionMessage.count: required for MISSION_COUNT")


class TransferDirection(Enum):
    """Which way the items went."""

    UPLOAD = "upload"  # ground station -> vehicle
    DOWNLOAD = "download"  # vehicle -> ground station
    CLEAR = "clear"  # MISSION_CLEAR_ALL
    ONBOARD = "onboard"  # the vehicle's own log of its stored mission (DataFlash CMD)


class TransferEnd(Enum):
    """How a transfer ended in the log."""

    ACK = "ack"
    COMPLETE_NO_ACK = "complete-no-ack"  # all items seen, no MISSION_ACK recorded
    TIMEOUT = "idle"  # no message for idle_timeout_s (a stall, or the other side unrecorded)
    SUPERSEDED = "superseded"  # a new transfer on the same link started
    END_OF_LOG = "end-of-log"


@dataclass(frozen=True)
class MissionTransfer:
    """One reconstructed mission transfer.

    Times are seconds from the log start. ``count`` is what ``MISSION_COUNT`` announced
    (``None`` when that message was not recorded). ``items`` holds the first copy of each
    sequence number seen, ordered by ``seq``. ``retries`` counts duplicate requests (see module
    docstring); ``duplicate_items`` counts items sent again.
    """

    direction: TransferDirection
    mission_type: int
    vehicle_system: int
    vehicle_component: int
    gcs_system: int
    gcs_component: int
    start_s: float
    end_s: float
    count: int | None
    items: tuple[MissionItem, ...]
    item_messages: tuple[tuple[str, int], ...] = ()
    request_messages: tuple[tuple[str, int], ...] = ()
    retries: int = 0
    duplicate_items: int = 0
    result: int | None = None
    ended_by: TransferEnd = TransferEnd.END_OF_LOG
    inferred: bool = False
    home_at_seq0: bool = False
    invalid_items: int = 0
    notes: tuple[str, ...] = field(default=())
    #: Byte offsets in the log of the transfer's first and last message (None if unknown).
    first_offset_byte: int | None = None
    last_offset_byte: int | None = None

    def __post_init__(self) -> None:
        if self.end_s < self.start_s:
            raise ConfigError(
                f"MissionTransfer.end_s: {self.end_s} is before start_s {self.start_s}"
            )
        if self.count is not None and self.count < 0:
            raise ConfigError(f"MissionTransfer.count: must be >= 0, got {self.count}")

    @property
    def duration_s(self) -> float:
        """From the first to the last message of the transfer, seconds."""
        return self.end_s - self.start_s

    @property
    def result_name(self) -> str | None:
        return mission_result_name(self.result)

    @property
    def mission_type_name(self) -> str:
        return mission_type_name(self.mission_type)

    @property
    def missing_seqs(self) -> tuple[int, ...]:
        """Sequence numbers below ``count`` that were never seen."""
        if self.count is None:
            return ()
        have = {it.seq for it in self.items}
        return tuple(s for s in range(self.count) if s not in have)

    @property
    def complete(self) -> bool:
        """Every item of the announced count was seen (a clear or 0-item transfer: the ACK)."""
        if self.direction is TransferDirection.CLEAR or self.count == 0:
            return self.result is not None
        return self.count is not None and not self.missing_seqs

    @property
    def accepted(self) -> bool:
        """Complete and acknowledged with MAV_MISSION_ACCEPTED (or complete with no ACK seen
        in a download, where the ACK goes from the ground station and may be unrecorded)."""
        if not self.complete:
            return False
        if self.result is None:
            return self.direction in (TransferDirection.DOWNLOAD, TransferDirection.ONBOARD)
        return self.result == 0

    @property
    def home(self) -> GeoPoint | None:
        """The ArduPilot home position stored as item 0 (``None`` if not such a mission)."""
        if not self.home_at_seq0 or not self.items or self.items[0].seq != 0:
            return None
        item = self.items[0]
        try:
            return GeoPoint(item.lat_deg, item.lon_deg, item.z)
        except ConfigError:
            return None

    @property
    def item_encoding(self) -> str | None:
        """``"MISSION_ITEM_INT"``, ``"MISSION_ITEM"`` (legacy float), ``"mixed"`` or ``None``."""
        names = [n for n, c in self.item_messages if c > 0]
        if not names:
            return None
        return names[0] if len(names) == 1 else "mixed"


def is_home_item(item: MissionItem) -> bool:
    """ArduPilot's home at seq 0: a NAV_WAYPOINT in an absolute global frame."""
    return (
        item.seq == 0
        and item.command == MavCmd.NAV_WAYPOINT
        and item.frame in (MavFrame.GLOBAL, MavFrame.GLOBAL_INT)
    )


class _Builder:
    """Mutable accumulator for one transfer while the log is walked."""

    def __init__(
        self, direction: TransferDirection, msg: MissionMessage, *, vehicle: tuple[int, int],
        gcs: tuple[int, int], inferred: bool,
    ) -> None:
        self.direction = direction
        self.mission_type = msg.mission_type
        self.vehicle = vehicle
        self.gcs = gcs
        self.start_s = msg.t_s
        self.last_s = msg.t_s
        self.count: int | None = None
        self.items: dict[int, MissionItem] = {}
        self.seen_seqs: set[int] = set()
        self.item_kinds: dict[str, int] = {}
        self.request_kinds: dict[str, int] = {}
        self.requested: set[int] = set()
        self.retries = 0
        self.duplicate_items = 0
        self.invalid_items = 0
        self.result: int | None = None
        self.inferred = inferred
        self.notes: list[str] = []
        self.first_offset = msg.offset_byte
        self.last_offset = msg.offset_byte

    def touch(self, msg: MissionMessage) -> None:
        self.last_s = max(self.last_s, msg.t_s)
        if msg.offset_byte is not None:
            self.last_offset = msg.offset_byte

    def build(self, ended_by: TransferEnd, ardupilot_systems: frozenset[int]) -> MissionTransfer:
        items = tuple(self.items[s] for s in sorted(self.items))
        if ended_by is not TransferEnd.ACK and self.count is not None and self.count > 0:
            if all(s in self.seen_seqs for s in range(self.count)):
                if ended_by in (TransferEnd.TIMEOUT, TransferEnd.END_OF_LOG,
                                TransferEnd.SUPERSEDED):
                    ended_by = TransferEnd.COMPLETE_NO_ACK
        home0 = (
            self.vehicle[0] in ardupilot_systems
            and self.mission_type == MissionType.MISSION
            and bool(items)
            and is_home_item(items[0])
        )
        return MissionTransfer(
            direction=self.direction,
            mission_type=self.mission_type,
            vehicle_system=self.vehicle[0],
            vehicle_component=self.vehicle[1],
            gcs_system=self.gcs[0],
            gcs_component=self.gcs[1],
            start_s=self.start_s,
            end_s=self.last_s,
            count=self.count,
            items=items,
            item_messages=tuple(sorted(self.item_kinds.items())),
            request_messages=tuple(sorted(self.request_kinds.items())),
            retries=self.retries,
            duplicate_items=self.duplicate_items,
            result=self.result,
            ended_by=ended_by,
            inferred=self.inferred,
            home_at_seq0=home0,
            invalid_items=self.invalid_items,
            notes=tuple(self.notes),
            first_offset_byte=self.first_offset,
            last_offset_byte=self.last_offset,
        )


def reconstruct_transfers(
    messages: Iterable[MissionMessage],
    *,
    gcs_systems: Iterable[int] = (),
    vehicle_systems: Iterable[int] = (),
    ardupilot_systems: Iterable[int] = (),
    idle_timeout_s: float = 3.0,
) -> tuple[MissionTransfer, ...]:
    """Rebuild every mission transfer in ``messages`` (log order).

    Parameters
    ----------
    messages : iterable of MissionMessage
        In the order they were recorded.
    gcs_systems, vehicle_systems : iterable of int
        System ids known (from HEARTBEAT) to be ground stations / vehicles; used to tell an
        upload from a download when the opening message was not recorded.
    ardupilot_systems : iterable of int
        Vehicles running ArduPilot (their mission item 0 is home).
    idle_timeout_s : float
        A transfer with no message for this long is closed as timed out, seconds.

    Returns
    -------
    tuple of MissionTransfer
        In the order they started.
    """
    if not idle_timeout_s > 0:
        raise ConfigError(f"idle_timeout_s: must be > 0, got {idle_timeout_s!r}")
    gcs = frozenset(gcs_systems)
    vehicles = frozenset(vehicle_systems)
    ardupilot = frozenset(ardupilot_systems)
    active: dict[tuple[int, int, int], _Builder] = {}
    done: list[tuple[float, int, MissionTransfer]] = []
    order = 0

    def finish(key: tuple[int, int, int], how: TransferEnd) -> None:
        nonlocal order
        b = active.pop(key)
        done.append((b.start_s, order, b.build(how, ardupilot)))
        order += 1

    def is_vehicle(sysid: int, other: int) -> bool:
        if sysid in vehicles:
            return True
        if sysid in gcs:
            return False
        if other in gcs:
            return True
        if other in vehicles:
            return False
        return sysid < other  # unknown roles: ground stations usually take high ids (255, 250)

    for msg in messages:
        src = (msg.src_system, msg.src_component)
        dst = (msg.target_system, msg.target_component)
        key = (min(src[0], dst[0]), max(src[0], dst[0]), int(msg.mission_type))
        b = active.get(key)
        if b is not None and msg.t_s - b.last_s > idle_timeout_s:
            finish(key, TransferEnd.TIMEOUT)
            b = None
        kind = msg.kind

        if kind is MissionMsgKind.REQUEST_LIST:
            if (b is not None and b.direction is TransferDirection.DOWNLOAD and b.gcs[0] == src[0]
                    and not b.seen_seqs and not b.requested):
                b.retries += 1
                b.touch(msg)
                continue
            if b is not None:
                finish(key, TransferEnd.SUPERSEDED)
            active[key] = _Builder(TransferDirection.DOWNLOAD, msg, vehicle=dst, gcs=src,
                                   inferred=False)
            continue

        if kind is MissionMsgKind.COUNT:
            if b is not None and b.direction is TransferDirection.DOWNLOAD and b.vehicle[0] == src[0]:
                if b.count is None:
                    b.count = msg.count
                    b.vehicle = src
                    b.touch(msg)
                    continue
                if b.count == msg.count and not b.seen_seqs:
                    b.touch(msg)  # the vehicle answering a repeated REQUEST_LIST
                    continue
            if (b is not None and b.direction is TransferDirection.UPLOAD and b.gcs[0] == src[0]
                    and b.count == msg.count and not b.requested and b.result is None):
                b.retries += 1
                b.touch(msg)
                continue
            if b is not None:
                finish(key, TransferEnd.SUPERSEDED)
            if is_vehicle(src[0], dst[0]):
                nb = _Builder(TransferDirection.DOWNLOAD, msg, vehicle=src, gcs=dst, inferred=True)
                nb.notes.append("MISSION_REQUEST_LIST not recorded")
            else:
                nb = _Builder(TransferDirection.UPLOAD, msg, vehicle=dst, gcs=src, inferred=False)
            nb.count = msg.count
            active[key] = nb
            continue

        if kind is MissionMsgKind.CLEAR_ALL:
            if b is not None:
                finish(key, TransferEnd.SUPERSEDED)
            nb = _Builder(TransferDirection.CLEAR, msg, vehicle=dst, gcs=src, inferred=False)
            nb.count = 0
            active[key] = nb
            continue

        if kind in _REQUESTS:
            requester_is_gcs = not is_vehicle(src[0], dst[0])
            wanted = TransferDirection.DOWNLOAD if requester_is_gcs else TransferDirection.UPLOAD
            if b is not None and b.direction is not wanted:
                finish(key, TransferEnd.SUPERSEDED)
                b = None
            if b is None:
                vehicle, ground = (dst, src) if requester_is_gcs else (src, dst)
                b = _Builder(wanted, msg, vehicle=vehicle, gcs=ground, inferred=True)
                b.notes.append("opening message not recorded")
                active[key] = b
            assert msg.seq is not None
            if msg.seq in b.requested:
                b.retries += 1
            b.requested.add(msg.seq)
            b.request_kinds[kind.value] = b.request_kinds.get(kind.value, 0) + 1
            b.touch(msg)
            continue

        if kind in _ITEMS:
            sender_is_vehicle = is_vehicle(src[0], dst[0])
            wanted = TransferDirection.DOWNLOAD if sender_is_vehicle else TransferDirection.UPLOAD
            if b is not None and (b.direction is not wanted or
                                  (b.count is not None and msg.seq is not None
                                   and msg.seq >= b.count > 0)):
                finish(key, TransferEnd.SUPERSEDED)
                b = None
            if b is None:
                vehicle, ground = (src, dst) if sender_is_vehicle else (dst, src)
                b = _Builder(wanted, msg, vehicle=vehicle, gcs=ground, inferred=True)
                b.notes.append("MISSION_COUNT not recorded")
                active[key] = b
            assert msg.seq is not None
            b.item_kinds[kind.value] = b.item_kinds.get(kind.value, 0) + 1
            if msg.seq in b.seen_seqs:
                b.duplicate_items += 1
            else:
                b.seen_seqs.add(msg.seq)
                if msg.item is None:
                    b.invalid_items += 1
                else:
                    b.items[msg.seq] = msg.item
            b.touch(msg)
            continue

        if kind is MissionMsgKind.ACK:
            if b is None:
                continue  # an ACK with nothing open (e.g. for a message not recorded)
            b.result = msg.result
            b.touch(msg)
            finish(key, TransferEnd.ACK)
            continue

    for key in list(active):
        finish(key, TransferEnd.END_OF_LOG)
    done.sort(key=lambda e: (e[0], e[1]))
    return tuple(t for _, _, t in done)
