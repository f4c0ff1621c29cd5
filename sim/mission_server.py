"""Vehicle side of the MAVLink mission protocol (mavlink.io "Mission Protocol").

Storage for the three plan types (mission, fence, rally) and the transfers:

- **upload**: MISSION_COUNT → MISSION_REQUEST_INT (legacy MISSION_REQUEST once the peer has sent a
  legacy MISSION_ITEM) per item → MISSION_ACK.  A repeated MISSION_COUNT restarts the transfer; a
  duplicate of an already received item is ignored and the expected one re-requested; an item
  ahead of the expected one is NACKed MAV_MISSION_INVALID_SEQUENCE.  The server re-requests after
  :attr:`MissionServer.item_timeout_s` (1.5 s wall) up to :attr:`retries` (5) times, then cancels
  with MAV_MISSION_OPERATION_CANCELLED.  The new list replaces the old one only when complete and
  valid (atomic).  A duplicate of the last item after completion is answered with the same ACK.
- **download**: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT/MISSION_REQUEST →
  MISSION_ITEM_INT/MISSION_ITEM; the peer's MISSION_ACK ends it.
- MISSION_CLEAR_ALL (type or MAV_MISSION_TYPE_ALL) → MISSION_ACK.

NACKs: unsupported command MAV_MISSION_UNSUPPORTED; frame MAV_MISSION_UNSUPPORTED_FRAME; latitude /
longitude out of range MAV_MISSION_INVALID_PARAM5/6; too many items MAV_MISSION_NO_SPACE; fence
polygon whose vertex count (param1) disagrees with its run of vertices, or circle radius ≤ 0,
MAV_MISSION_INVALID_PARAM1; MISSION_COUNT from a second GCS while another uploads
MAV_MISSION_DENIED.

ArduPilot flavour: the mission list keeps home at seq 0.  Downloads return the current home there
(frame MAV_FRAME_GLOBAL, altitude AMSL), whatever was uploaded; a cleared mission has one item.
Uploads are always requested with the legacy MISSION_REQUEST (ArduPilot's
``MissionItemProtocol::queued_request_send``); a download asked for while an upload is in
progress is refused with MAV_MISSION_DENIED.
Protocol timers run on the wall clock because the peer's timers do.

Mission items are stored as each firmware stores them (:mod:`sim.firmware_storage`: frames,
precisions, the parameters kept) and read back that way.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mav

from sim import firmware_storage

log = logging.getLogger(__name__)

MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}
GLOBAL_FRAMES = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
LOCAL_FRAMES = {mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_ENU, mav.MAV_FRAME_LOCAL_OFFSET_NED,
                mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED}
NAV_WITH_POSITION = {16, 17, 18, 19, 21, 22, 31}
MISSION_COMMANDS = NAV_WITH_POSITION | {20, 93, 112, 177, 178, 179, 183, 201, 206, 3000}
FENCE_COMMANDS = {5000, 5001, 5002, 5003, 5004}
RALLY_COMMANDS = {5100}
COMMANDS_BY_TYPE = {MISSION: MISSION_COMMANDS, FENCE: FENCE_COMMANDS, RALLY: RALLY_COMMANDS}
DO_FRAMES = GLOBAL_FRAMES | {mav.MAV_FRAME_MISSION}


@dataclass(frozen=True)
class StoredItem:
    """One stored item: MISSION_ITEM_INT's fields (x, y integer degE7 for global frames)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int


def _scale(frame: int) -> float:
    if frame in GLOBAL_FRAMES or frame in (mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                                           mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
        return 1e7
    return 1e4 if frame in LOCAL_FRAMES else 1.0


class BadItem(ValueError):
    """An item whose fields cannot be stored; ``result`` is the MAV_MISSION_RESULT to NACK."""

    def __init__(self, result: int, message: str) -> None:
        super().__init__(message)
        self.result = result


def item_from_msg(msg) -> StoredItem:
    """MISSION_ITEM_INT or legacy MISSION_ITEM → :class:`StoredItem`.

    Raises :class:`BadItem` (MAV_MISSION_INVALID_PARAM5_X / PARAM6_Y) for a legacy item whose
    float x/y is NaN, infinite or beyond int32 once scaled.
    """
    if msg.get_type() == "MISSION_ITEM":
        s = _scale(msg.frame)
        for name, code in (("x", mav.MAV_MISSION_INVALID_PARAM5_X),
                           ("y", mav.MAV_MISSION_INVALID_PARAM6_Y)):
            v = float(getattr(msg, name)) * s
            if not (math.isfinite(v) and abs(v) < 2**31):
                raise BadItem(code, f"MISSION_ITEM {name} = {getattr(msg, name)!r} is invalid")
        x, y = int(round(msg.x * s)), int(round(msg.y * s))
    else:
        x, y = int(msg.x), int(msg.y)
    return StoredItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                      int(msg.autocontinue), float(msg.param1), float(msg.param2),
                      float(msg.param3), float(msg.param4), x, y, float(msg.z),
                      int(getattr(msg, "mission_type", 0)))


class MissionServer:
    """Mission/fence/rally storage and the transfer state machines.

    Parameters
    ----------
    autopilot : "px4" or "ardupilot"
    emit : callable taking a pymavlink message to send
    home_item : callable returning the ArduPilot seq-0 home item (only used for ArduPilot)
    on_stored : callable(mission_type) after a list changed (upload, clear)
    max_items : per-type capacity (MISSION, FENCE, RALLY)
    """

    def __init__(self, autopilot: str, emit: Callable[[object], None],
                 home_item: Callable[[], StoredItem], on_stored: Callable[[int], None],
                 *, max_items: dict[int, int] | None = None, item_timeout_s: float = 1.5,
                 retries: int = 5, clock: Callable[[], float] = time.monotonic,
                 vehicle: str = "plane") -> None:
        self.autopilot = autopilot
        self.vehicle = vehicle
        self.emit = emit
        self.home_item = home_item
        self.on_stored = on_stored
        self.max_items = max_items or {MISSION: 1000, FENCE: 256, RALLY: 32}
        self.item_timeout_s = item_timeout_s
        self.retries = retries
        self.clock = clock
        self.lists: dict[int, list[StoredItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self.legacy_peers: set[tuple[int, int]] = set()
        self._up: dict | None = None          # upload in progress
        self._last_up: dict | None = None     # last finished upload (re-ACK duplicates)
        self.uploads_completed = 0
        self.nacks_sent = 0
        if autopilot == "ardupilot":
            self.lists[MISSION] = [home_item()]

    # --- storage API used by the autopilot -------------------------------------------------
    def items(self, mission_type: int = MISSION) -> list[StoredItem]:
        """The stored list (ArduPilot mission: seq 0 is the current home)."""
        lst = list(self.lists[mission_type])
        if mission_type == MISSION and self.autopilot == "ardupilot":
            lst[0] = self.home_item()
        return lst

    def clear(self, mission_type: int) -> None:
        types = [MISSION, FENCE, RALLY] if mission_type == ALL else [mission_type]
        for t in types:
            self.lists[t] = [self.home_item()] if (t == MISSION and
                                                   self.autopilot == "ardupilot") else []
            self.on_stored(t)

    def reset_transfers(self) -> None:
        self._up = None
        self._last_up = None

    # --- helpers ---------------------------------------------------------------------------
    def _ack(self, peer: tuple[int, int], mission_type: int, result: int) -> None:
        if result != mav.MAV_MISSION_ACCEPTED:
            self.nacks_sent += 1
        self.emit(mav.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type))

    def _request(self, up: dict) -> None:
        peer = up["peer"]
        if peer in self.legacy_peers or self.autopilot == "ardupilot":
            msg = mav.MAVLink_mission_request_message(peer[0], peer[1], up["next"], up["type"])
        else:
            msg = mav.MAVLink_mission_request_int_message(peer[0], peer[1], up["next"], up["type"])
        up["sent_at"] = self.clock()
        self.emit(msg)

    def _check_item(self, item: StoredItem, mission_type: int) -> tuple[int, StoredItem]:
        """(MAV_MISSION_RESULT, the item as stored) for one item (ACCEPTED if fine)."""
        if item.mission_type != mission_type:
            return mav.MAV_MISSION_INVALID, item
        if self.autopilot == "ardupilot" and mission_type == MISSION and item.seq == 0:
            return mav.MAV_MISSION_ACCEPTED, item  # home: replaced on download anyway
        if mission_type == MISSION:
            return firmware_storage.store(self.autopilot, self.vehicle, item)
        return self._check_geometry_item(item, mission_type), item

    def _check_geometry_item(self, item: StoredItem, mission_type: int) -> int:
        """MAV_MISSION_RESULT for a fence or rally item."""
        if item.command not in COMMANDS_BY_TYPE[mission_type]:
            return mav.MAV_MISSION_UNSUPPORTED
        positional = (item.command in NAV_WITH_POSITION or mission_type != MISSION)
        if positional:
            if item.frame not in GLOBAL_FRAMES:
                return mav.MAV_MISSION_UNSUPPORTED_FRAME
            if abs(item.x) > 900_000_000:
                return mav.MAV_MISSION_INVALID_PARAM5_X
            if abs(item.y) > 1_800_000_000:
                return mav.MAV_MISSION_INVALID_PARAM6_Y
        elif item.frame not in DO_FRAMES:
            return mav.MAV_MISSION_UNSUPPORTED_FRAME
        if item.command in (5003, 5004) and not item.param1 > 0:
            return mav.MAV_MISSION_INVALID_PARAM1
        return mav.MAV_MISSION_ACCEPTED

    @staticmethod
    def _check_fence(items: list[StoredItem]) -> int:
        i = 0
        while i < len(items):
            it = items[i]
            if it.command in (5001, 5002):
                n = int(round(it.param1))
                run = items[i:i + n]
                if n < 3 or len(run) < n or any(r.command != it.command or
                                                int(round(r.param1)) != n for r in run):
                    return mav.MAV_MISSION_INVALID_PARAM1
                i += n
            else:
                i += 1
        return mav.MAV_MISSION_ACCEPTED

    # --- message handling -----------------------------------------------------------------
    def handle(self, msg, peer: tuple[int, int]) -> bool:
        """Handle a mission-protocol message from ``peer`` (sysid, compid); False if not ours."""
        kind = msg.get_type()
        handler = {
            "MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item, "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request, "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack, "MISSION_CLEAR_ALL": self._on_clear,
        }.get(kind)
        if handler is None:
            return False
        handler(msg, peer)
        return True

    def _on_count(self, msg, peer) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in self.lists:
            self._ack(peer, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        count = int(msg.count)
        if count > self.max_items[mtype]:
            log.info("upload of %d %s items refused (capacity %d)", count, TYPE_NAMES[mtype],
                     self.max_items[mtype])
            self._ack(peer, mtype, mav.MAV_MISSION_NO_SPACE)
            return
        busy = self._up
        if busy is not None and busy["peer"] != peer:
            self._ack(peer, mtype, mav.MAV_MISSION_DENIED)   # another GCS is mid-upload
            return
        self._last_up = None
        if count == 0:
            self._up = None
            self.clear(mtype)
            self._ack(peer, mtype, mav.MAV_MISSION_ACCEPTED)
            return
        self._up = {"peer": peer, "type": mtype, "count": count, "next": 0, "items": [],
                    "tries": 0, "sent_at": 0.0, "started": self.clock()}
        self._request(self._up)

    def _on_item(self, msg, peer) -> None:
        if msg.get_type() == "MISSION_ITEM":
            self.legacy_peers.add(peer)
        try:
            item = item_from_msg(msg)
        except BadItem as exc:
            mtype = int(getattr(msg, "mission_type", 0))
            log.info("item %d rejected: %s", msg.seq, exc)
            self._ack(peer, mtype, exc.result)
            if self._up is not None and self._up["peer"] == peer:
                self._up = None
            return
        up = self._up
        if up is None or up["peer"] != peer or item.mission_type != up["type"]:
            last = self._last_up
            if (last is not None and last["peer"] == peer and item.mission_type == last["type"]
                    and item.seq == last["count"] - 1):
                self._ack(peer, last["type"], last["result"])
            return
        if item.seq < up["next"]:
            self._request(up)  # duplicate (or re-sent) item: ask again for the one we need
            return
        if item.seq > up["next"]:
            self._ack(peer, up["type"], mav.MAV_MISSION_INVALID_SEQUENCE)
            self._up = None
            return
        result, item = self._check_item(item, up["type"])
        if result != mav.MAV_MISSION_ACCEPTED:
            log.info("%s item %d rejected: result %d", TYPE_NAMES[up["type"]], item.seq, result)
            self._ack(peer, up["type"], result)
            self._up = None
            return
        up["items"].append(item)
        up["next"] += 1
        up["tries"] = 0
        if up["next"] < up["count"]:
            self._request(up)
            return
        items = up["items"]
        result = self._check_fence(items) if up["type"] == FENCE else mav.MAV_MISSION_ACCEPTED
        if result == mav.MAV_MISSION_ACCEPTED:
            self.lists[up["type"]] = [replace(it, current=0) for it in items]
            self.uploads_completed += 1
            self.on_stored(up["type"])
        self._ack(peer, up["type"], result)
        self._last_up = {"peer": peer, "type": up["type"], "count": up["count"],
                         "result": result}
        self._up = None

    def _denied_while_receiving(self, peer, mtype: int) -> bool:
        """ArduPilot refuses to send items while it receives an upload (MissionItemProtocol::
        handle_mission_request_list / handle_mission_request_int)."""
        if self.autopilot == "ardupilot" and self._up is not None and self._up["type"] == mtype:
            self._ack(peer, mtype, mav.MAV_MISSION_DENIED)
            return True
        return False

    def _on_request_list(self, msg, peer) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in self.lists:
            self._ack(peer, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        if self._denied_while_receiving(peer, mtype):
            return
        self.emit(mav.MAVLink_mission_count_message(peer[0], peer[1], len(self.lists[mtype]),
                                                    mtype))

    def _on_request(self, msg, peer) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in self.lists:
            self._ack(peer, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        if self._denied_while_receiving(peer, mtype):
            return
        items = self.items(mtype)
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            self._ack(peer, mtype, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = items[seq]
        current = int(seq == self.current_seq()) if mtype == MISSION else 0
        if msg.get_type() == "MISSION_REQUEST":
            s = _scale(it.frame)
            frame = firmware_storage.legacy_frame(self.autopilot, it.frame)
            out = mav.MAVLink_mission_item_message(
                peer[0], peer[1], it.seq, frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x / s, it.y / s, it.z, mtype)
        else:
            out = mav.MAVLink_mission_item_int_message(
                peer[0], peer[1], it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype)
        self.emit(out)

    def _on_ack(self, msg, peer) -> None:
        # the end of a download (or a GCS cancelling an upload with an error result)
        up = self._up
        if up is not None and up["peer"] == peer and int(msg.type) != mav.MAV_MISSION_ACCEPTED:
            self._up = None

    def _on_clear(self, msg, peer) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in self.lists and mtype != ALL:
            self._ack(peer, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        self._up = None
        self.clear(mtype)
        self._ack(peer, mtype, mav.MAV_MISSION_ACCEPTED)

    # set by the autopilot so downloads flag the current item
    def current_seq(self) -> int:
        return -1

    def tick(self) -> None:
        """Re-request the expected item after a timeout; cancel after the retries."""
        up = self._up
        if up is None or self.clock() - up["sent_at"] < self.item_timeout_s:
            return
        if up["tries"] >= self.retries:
            log.info("%s upload timed out waiting for item %d", TYPE_NAMES[up["type"]],
                     up["next"])
            self._ack(up["peer"], up["type"], mav.MAV_MISSION_OPERATION_CANCELLED)
            self._up = None
            return
        up["tries"] += 1
        self._request(up)

    @property
    def upload_in_progress(self) -> bool:
        return self._up is not None
