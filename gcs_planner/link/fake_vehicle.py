"""A small scripted vehicle (mission server and command acceptor) for the in-memory transport.

It answers synchronously as messages are delivered (``transport.handler``) and uses the fake
clock for its own re-request timer, so protocol tests are deterministic.  It is deliberately
simple and configurable to misbehave: reject with a given MAV_MISSION_RESULT, use legacy
MISSION_REQUEST, answer downloads with legacy MISSION_ITEM, rewrite the ArduPilot home item, alter
an item on read-back, never answer at all.

Not a flight simulator: the SITL in ``sim/`` is the real-process peer for integration tests.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from gcs_planner.link.dialect import mavlink
from gcs_planner.link.memory import FakeClock, MemoryTransport
from gcs_planner.link.mission_client import item_from_msg
from gcs_planner.mission.items import GLOBAL_FRAMES, MissionItem, MissionType

log = logging.getLogger(__name__)


@dataclass
class _Upload:
    mission_type: MissionType
    count: int
    partner: tuple[int, int]
    expected: int = 0
    items: list[MissionItem] = field(default_factory=list)
    tries: int = 0
    generation: int = 0


class ScriptedVehicle:
    """Mission-protocol vehicle on the vehicle side of a :class:`MemoryTransport` pair.

    Parameters
    ----------
    transport : MemoryTransport
        The vehicle end; its ``handler`` is taken over.
    silent : bool
        Never answer anything (the "vehicle that never answers").
    legacy_requests : bool
        Request items with legacy MISSION_REQUEST instead of MISSION_REQUEST_INT.
    legacy_items : bool
        Answer download requests with legacy MISSION_ITEM (float lat/lon).
    reject : dict
        ``{mission_type: (result_code, seq or None)}``: NACK with ``result_code`` when item
        ``seq`` arrives (``None``: right after MISSION_COUNT).
    home_rewrite : tuple, optional
        ``(x_dege7, y_dege7, z_m)`` stored into seq 0 of an accepted mission (ArduPilot style).
    readback_edit : callable, optional
        ``f(item) -> item`` applied to items as they are sent back on download.
    request_timeout_s, request_retries : float, int
        The vehicle's own re-request timer for missing items.
    nack_out_of_sequence : bool
        Answer an unexpected item with MAV_MISSION_INVALID_SEQUENCE (ArduPilot does).
    fly_item_interval_s : float, optional
        On MAV_CMD_MISSION_START (fake clock only), "fly" the mission: MISSION_CURRENT and
        MISSION_ITEM_REACHED for each item from the current one, this many seconds apart.
    home : tuple
        ``(lat_dege7, lon_dege7, alt_amsl_m)`` answered to a HOME_POSITION request.
    """

    def __init__(
        self,
        transport: MemoryTransport,
        *,
        silent: bool = False,
        legacy_requests: bool = False,
        legacy_items: bool = False,
        reject: dict[int, tuple[int, int | None]] | None = None,
        home_rewrite: tuple[int, int, float] | None = None,
        readback_edit: Callable[[MissionItem], MissionItem] | None = None,
        request_timeout_s: float = 1.5,
        request_retries: int = 5,
        nack_out_of_sequence: bool = False,
        fly_item_interval_s: float | None = None,
        home: tuple[int, int, float] = (418_790_000, -876_330_000, 180.0),
        storage: Any = None,
    ) -> None:
        self.transport = transport
        self.silent = silent
        self.legacy_requests = legacy_requests
        self.legacy_items = legacy_items
        self.reject = dict(reject or {})
        self.home_rewrite = home_rewrite
        self.readback_edit = readback_edit
        self.request_timeout_s = float(request_timeout_s)
        self.request_retries = int(request_retries)
        self.nack_out_of_sequence = nack_out_of_sequence
        self.fly_item_interval_s = fly_item_interval_s
        self.home = home
        #: firmware storage rules (:func:`gcs_planner.link.firmware_rules.rules_for`): mission
        #: items are kept as that firmware keeps them; None: exactly as sent
        self.storage = storage
        self.params: dict[str, float] = {}
        self.stores: dict[MissionType, tuple[MissionItem, ...]] = {t: () for t in MissionType}
        self.current_seq = 0
        self.received: list[Any] = []
        self.commands: list[tuple[int, tuple[float, ...]]] = []
        self.armed = False
        self.custom_mode = 0
        self._upload: _Upload | None = None
        self._generation = 0
        transport.handler = self._on_message

    @property
    def mission(self) -> tuple[MissionItem, ...]:
        return self.stores[MissionType.MISSION]

    # -- helpers -------------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        self.transport.send(msg)

    def _ack(self, partner: tuple[int, int], code: int, mission_type: int) -> None:
        self._send(self.transport.mav.mission_ack_encode(partner[0], partner[1], code, mission_type))

    def _request(self, up: _Upload) -> None:
        mav = self.transport.mav
        if self.legacy_requests:
            msg = mav.mission_request_encode(up.partner[0], up.partner[1], up.expected,
                                             int(up.mission_type))
        else:
            msg = mav.mission_request_int_encode(up.partner[0], up.partner[1], up.expected,
                                                 int(up.mission_type))
        self._send(msg)
        self._arm_timer(up)

    def _arm_timer(self, up: _Upload) -> None:
        clock = self.transport.clock
        if not isinstance(clock, FakeClock):
            return
        self._generation += 1
        up.generation = gen = self._generation

        def fire() -> None:
            if self._upload is not up or up.generation != gen:
                return
            up.tries += 1
            if up.tries > self.request_retries:
                log.info("vehicle: upload abandoned at item %d", up.expected)
                self._upload = None
                return
            self._request(up)

        clock.call_later(self.request_timeout_s, fire)

    # -- message handling ---------------------------------------------------------------------
    def _on_message(self, msg: Any) -> None:
        self.received.append(msg)
        if self.silent:
            return
        own = (self.transport.source_system, self.transport.source_component)
        if getattr(msg, "target_system", own[0]) not in (0, own[0]):
            return
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        name = msg.get_type()
        handler = getattr(self, "_on_" + name.lower(), None)
        if handler is not None:
            handler(msg, partner)

    def _on_mission_count(self, msg: Any, partner: tuple[int, int]) -> None:
        mtype = MissionType(int(msg.mission_type))
        if mtype in self.reject and self.reject[mtype][1] is None:
            self._ack(partner, self.reject[mtype][0], int(mtype))
            return
        up = _Upload(mtype, int(msg.count), partner)
        self._upload = up
        if up.count == 0:
            self.stores[mtype] = ()
            self._upload = None
            self._ack(partner, mavlink.MAV_MISSION_ACCEPTED, int(mtype))
            return
        self._request(up)

    def _on_mission_item_int(self, msg: Any, partner: tuple[int, int]) -> None:
        up = self._upload
        mtype = MissionType(int(msg.mission_type))
        if up is None or up.mission_type != mtype:
            # a re-sent last item after completion: ACK again (the first ACK may have been lost)
            last = self.stores[mtype]
            if last and int(msg.seq) == len(last) - 1:
                self._ack(partner, mavlink.MAV_MISSION_ACCEPTED, int(mtype))
            return
        if int(msg.seq) != up.expected:
            if self.nack_out_of_sequence:
                self._ack(partner, mavlink.MAV_MISSION_INVALID_SEQUENCE, int(mtype))
            return
        rej = self.reject.get(mtype)
        if rej is not None and rej[1] == up.expected:
            self._upload = None
            self._ack(partner, rej[0], int(mtype))
            return
        up.items.append(item_from_msg(msg, mtype))
        up.expected += 1
        up.tries = 0
        if up.expected < up.count:
            self._request(up)
            return
        items = up.items
        if mtype == MissionType.MISSION and self.storage is not None:
            from gcs_planner.link.firmware_rules import expected_readback

            items = [expected_readback(self.storage, i).item for i in items]
        if mtype == MissionType.MISSION and self.home_rewrite is not None:
            x, y, z = self.home_rewrite
            items[0] = replace(items[0], x=x, y=y, z=z)
        self.stores[mtype] = tuple(items)
        self._upload = None
        self._ack(partner, mavlink.MAV_MISSION_ACCEPTED, int(mtype))

    def _on_mission_request_list(self, msg: Any, partner: tuple[int, int]) -> None:
        mtype = MissionType(int(msg.mission_type))
        self._send(self.transport.mav.mission_count_encode(
            partner[0], partner[1], len(self.stores[mtype]), int(mtype)))

    def _on_mission_request_int(self, msg: Any, partner: tuple[int, int]) -> None:
        mtype = MissionType(int(msg.mission_type))
        store = self.stores[mtype]
        seq = int(msg.seq)
        if not 0 <= seq < len(store):
            self._ack(partner, mavlink.MAV_MISSION_INVALID_SEQUENCE, int(mtype))
            return
        item = store[seq]
        if self.readback_edit is not None:
            item = self.readback_edit(item)
        mav = self.transport.mav
        if self.legacy_items:
            x = item.x / 1e7 if item.frame in GLOBAL_FRAMES else float(item.x)
            y = item.y / 1e7 if item.frame in GLOBAL_FRAMES else float(item.y)
            out = mav.mission_item_encode(
                partner[0], partner[1], item.seq, item.frame, item.command,
                1 if item.seq == self.current_seq else 0, item.autocontinue, item.param1,
                item.param2, item.param3, item.param4, x, y, item.z, int(mtype))
        else:
            out = mav.mission_item_int_encode(
                partner[0], partner[1], item.seq, item.frame, item.command,
                1 if item.seq == self.current_seq else 0, item.autocontinue, item.param1,
                item.param2, item.param3, item.param4, item.x, item.y, item.z, int(mtype))
        self._send(out)

    _on_mission_request = _on_mission_request_int

    def _on_mission_ack(self, msg: Any, partner: tuple[int, int]) -> None:
        return

    def _on_mission_clear_all(self, msg: Any, partner: tuple[int, int]) -> None:
        mtype = int(msg.mission_type)
        for t in MissionType:
            if mtype in (int(t), mavlink.MAV_MISSION_TYPE_ALL):
                self.stores[t] = ()
        self._ack(partner, mavlink.MAV_MISSION_ACCEPTED, mtype)

    def _on_mission_set_current(self, msg: Any, partner: tuple[int, int]) -> None:
        if 0 <= int(msg.seq) < len(self.mission):
            self.current_seq = int(msg.seq)
        self.send_mission_current()

    def send_mission_current(self) -> None:
        self._send(self.transport.mav.mission_current_encode(self.current_seq))

    def _on_param_set(self, msg: Any, partner: tuple[int, int]) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if name.startswith("RO_"):  # read-only parameters keep their value
            value = self.params.setdefault(name, 0.0)
        else:
            value = self.params[name] = float(msg.param_value)
        self._send(self.transport.mav.param_value_encode(
            name.encode(), value, msg.param_type, len(self.params), 0))

    def _on_command_long(self, msg: Any, partner: tuple[int, int]) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        self.commands.append((int(msg.command), params))
        result = mavlink.MAV_RESULT_ACCEPTED
        if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = bool(round(msg.param1))
        elif msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            self.custom_mode = int(msg.param2)
        elif msg.command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            self.current_seq = int(msg.param1)
        elif msg.command == mavlink.MAV_CMD_MISSION_START:
            self._schedule_flight()
        self._send(self.transport.mav.command_ack_encode(
            msg.command, result, 0, 0, partner[0], partner[1]))
        if (msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                and int(msg.param1) == mavlink.MAVLINK_MSG_ID_HOME_POSITION):
            lat, lon, alt = self.home
            self._send(self.transport.mav.home_position_encode(
                lat, lon, int(alt * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0))

    def _schedule_flight(self) -> None:
        clock = self.transport.clock
        if self.fly_item_interval_s is None or not isinstance(clock, FakeClock):
            return
        mav = self.transport.mav
        for k, seq in enumerate(range(self.current_seq, len(self.mission))):
            t = (k + 1) * self.fly_item_interval_s
            clock.call_later(t - 0.5 * self.fly_item_interval_s,
                             lambda s=seq: self._send(mav.mission_current_encode(s)))
            clock.call_later(t, lambda s=seq: self._send(mav.mission_item_reached_encode(s)))
