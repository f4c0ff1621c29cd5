"""Vehicle command helpers (COMMAND_LONG with COMMAND_ACK), flight modes per firmware, vehicle
discovery by heartbeat, and a mission follower (MISSION_CURRENT / MISSION_ITEM_REACHED).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

from gcs_planner.errors import ConfigError, LinkError
from gcs_planner.link.dialect import COMMAND_RESULTS, mavlink
from gcs_planner.link.receive import TargetReceiver, own_ids
from gcs_planner.link.transport import Transport
from gcs_planner.mission.items import Firmware, VehicleKind

log = logging.getLogger(__name__)


class CommandRejected(LinkError):
    """A COMMAND_LONG answered with a MAV_RESULT other than ACCEPTED."""

    def __init__(self, message: str, *, command: int, result_code: int,
                 endpoint: str | None = None) -> None:
        self.command = command
        self.result_code = result_code
        self.result_name = COMMAND_RESULTS.get(result_code, f"MAV_RESULT_{result_code}")
        super().__init__(f"{message} [{self.result_name}]", endpoint=endpoint)


class FlightMode(Enum):
    """Flight modes the GCS asks for, mapped per firmware by :func:`mode_parameters`."""

    MISSION = "mission"  # PX4 AUTO.MISSION, ArduPilot AUTO
    OFFBOARD = "offboard"  # PX4 OFFBOARD, ArduPilot GUIDED
    HOLD = "hold"  # PX4 AUTO.LOITER, ArduPilot LOITER
    RTL = "rtl"
    LAND = "land"  # PX4 AUTO.LAND, ArduCopter LAND (ArduPlane has none: it lands by mission)


#: PX4 custom main / sub modes (px4_custom_mode.h).
PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 4, 6
PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL, PX4_SUB_LAND = 3, 4, 5, 6
#: ArduPilot mode numbers.
ARDUPLANE_MODES = {FlightMode.MISSION: 10, FlightMode.OFFBOARD: 15, FlightMode.HOLD: 12,
                   FlightMode.RTL: 11}
ARDUCOPTER_MODES = {FlightMode.MISSION: 3, FlightMode.OFFBOARD: 4, FlightMode.HOLD: 5,
                    FlightMode.RTL: 6, FlightMode.LAND: 9}


def mode_parameters(firmware: Firmware, vehicle: VehicleKind, mode: FlightMode
                    ) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE params 1-3: base mode (CUSTOM_MODE_ENABLED), custom (main) mode, sub."""
    base = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if firmware is Firmware.PX4:
        main, sub = {
            FlightMode.MISSION: (PX4_MAIN_AUTO, PX4_SUB_MISSION),
            FlightMode.OFFBOARD: (PX4_MAIN_OFFBOARD, 0),
            FlightMode.HOLD: (PX4_MAIN_AUTO, PX4_SUB_LOITER),
            FlightMode.RTL: (PX4_MAIN_AUTO, PX4_SUB_RTL),
            FlightMode.LAND: (PX4_MAIN_AUTO, PX4_SUB_LAND),
        }[mode]
        return base, float(main), float(sub)
    table = ARDUPLANE_MODES if vehicle is VehicleKind.PLANE else ARDUCOPTER_MODES
    if mode not in table:
        raise ConfigError(f"ArduPilot {vehicle.value} has no {mode.value} mode")
    return base, float(table[mode]), 0.0


def mode_matches(firmware: Firmware, vehicle: VehicleKind, mode: FlightMode,
                 custom_mode: int) -> bool:
    """True when a HEARTBEAT ``custom_mode`` is ``mode`` for this firmware."""
    if firmware is not Firmware.PX4 and mode not in (
            ARDUPLANE_MODES if vehicle is VehicleKind.PLANE else ARDUCOPTER_MODES):
        return False
    _, main, sub = mode_parameters(firmware, vehicle, mode)
    if firmware is Firmware.PX4:
        got_main = (int(custom_mode) >> 16) & 0xFF
        got_sub = (int(custom_mode) >> 24) & 0xFF
        return got_main == int(main) and (int(sub) == 0 or got_sub == int(sub))
    return int(custom_mode) == int(main)


@dataclass(frozen=True)
class VehicleInfo:
    """What a vehicle's HEARTBEAT says about it."""

    system_id: int
    component_id: int
    autopilot: int  # MAV_AUTOPILOT
    mav_type: int  # MAV_TYPE
    base_mode: int
    custom_mode: int
    #: Whether its HEARTBEAT carried a MAVLink 2 signature.
    signed: bool = False

    @property
    def firmware(self) -> Firmware | None:
        if self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return Firmware.ARDUPILOT
        if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return Firmware.PX4
        return None

    @property
    def vehicle(self) -> VehicleKind:
        rotary = {mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_TYPE_HEXAROTOR,
                  mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_TYPE_TRICOPTER,
                  mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_TYPE_COAXIAL}
        return VehicleKind.COPTER if self.mav_type in rotary else VehicleKind.PLANE

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @classmethod
    def from_heartbeat(cls, msg: Any) -> VehicleInfo:
        """The vehicle a HEARTBEAT describes (the one home of firmware and airframe detection:
        :attr:`firmware` from MAV_AUTOPILOT, :attr:`vehicle` from MAV_TYPE)."""
        return cls(msg.get_srcSystem(), msg.get_srcComponent(), int(msg.autopilot),
                   int(msg.type), int(msg.base_mode), int(msg.custom_mode),
                   signed=carries_signature(msg))


_NON_VEHICLE_TYPES = {mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                      mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_CAMERA}


def is_vehicle_heartbeat(msg: Any, own_system: int | None = None) -> bool:
    """A HEARTBEAT from an autopilot (not a ground station, companion, gimbal or camera, and
    not one of ours)."""
    return (msg.get_type() == "HEARTBEAT" and msg.type not in _NON_VEHICLE_TYPES
            and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
            and (own_system is None or msg.get_srcSystem() != own_system))


def mode_name(msg: Any) -> str:
    """A HEARTBEAT's flight mode as the firmware names it (pymavlink's mode tables), or
    ``custom-N`` when the tables do not know it."""
    try:
        from pymavlink import mavutil

        return str(mavutil.mode_string_v10(msg))
    except (KeyError, AttributeError, ValueError):
        return f"custom-{msg.custom_mode}"


def carries_signature(msg: Any) -> bool:
    """Whether a received MAVLink 2 message carried a signature (incompat flag SIGNED), also
    when we have no key to check it."""
    try:
        buf = msg.get_msgbuf()
    except (AttributeError, TypeError):
        return False
    return bool(buf) and len(buf) > 2 and buf[0] == 0xFD and bool(buf[2] & 0x01)


def wait_vehicle(transport: Transport, *, timeout_s: float = 10.0, system_id: int | None = None,
                 heartbeat: Callable[[], None] | None = None) -> VehicleInfo:
    """Wait for a vehicle HEARTBEAT (an autopilot, not another GCS) and describe it.

    ``heartbeat`` is called about once a second while waiting (to send our own heartbeat when
    no background sender runs).

    Raises
    ------
    LinkError
        No vehicle heartbeat within ``timeout_s``.
    """
    clock = transport.clock
    deadline_s = clock.monotonic() + timeout_s
    own_sys, _ = own_ids(transport)
    next_hb_s = clock.monotonic()
    while clock.monotonic() < deadline_s:
        if heartbeat is not None and clock.monotonic() >= next_hb_s:
            heartbeat()
            next_hb_s = clock.monotonic() + 1.0
        msg = transport.recv(min(0.5, max(0.0, deadline_s - clock.monotonic())))
        if msg is None or not is_vehicle_heartbeat(msg, own_sys):
            continue
        if system_id is not None and msg.get_srcSystem() != system_id:
            continue
        return VehicleInfo.from_heartbeat(msg)
    hint = ""
    if getattr(transport, "signing_key", None) is not None:
        hint = (" (with a signing key only messages signed with that key are accepted: is it "
                "the vehicle's key?)")
    raise LinkError(f"no vehicle heartbeat within {timeout_s:g} s{hint}",
                    endpoint=transport.endpoint)


def send_command(
    transport: Transport,
    target_system: int,
    target_component: int,
    command: int,
    params: Sequence[float] = (0, 0, 0, 0, 0, 0, 0),
    *,
    timeout_s: float = 1.5,
    retries: int = 5,
    observer: Callable[[Any], None] | None = None,
) -> None:
    """COMMAND_LONG ``command`` with ``params`` (7 floats); wait for its COMMAND_ACK.

    Re-sent with an incremented ``confirmation`` after each timeout (MAVLink command protocol);
    MAV_RESULT_IN_PROGRESS extends the wait.

    Raises
    ------
    CommandRejected
        The ACK carried a MAV_RESULT other than ACCEPTED.
    LinkError
        No ACK after the retries.
    """
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    if len(p) != 7:
        raise ConfigError(f"params: expected up to 7 values, got {len(params)}")
    rx = TargetReceiver(transport, target_system, target_component, observer=observer)
    clock = transport.clock
    for confirmation in range(retries + 1):
        transport.send(transport.mav.command_long_encode(
            target_system, target_component, int(command), confirmation % 256, *p))
        deadline_s = clock.monotonic() + timeout_s
        while True:
            ack = rx.wait_for(("COMMAND_ACK",), deadline_s,
                              accept=lambda m: int(m.command) == int(command))
            if ack is None:
                break
            if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                deadline_s = clock.monotonic() + timeout_s
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandRejected(f"vehicle refused command {int(command)}",
                                      command=int(command), result_code=int(ack.result),
                                      endpoint=transport.endpoint)
            return
        log.info("no COMMAND_ACK for %d (attempt %d)", command, confirmation + 1)
    raise LinkError(f"no COMMAND_ACK for command {int(command)} after {retries} retries of "
                    f"{timeout_s:g} s", endpoint=transport.endpoint)


def set_param(transport: Transport, target_system: int, target_component: int, name: str,
              value: float, *, timeout_s: float = 1.5, retries: int = 5,
              integer: bool = False, bytewise: bool = False) -> float:
    """PARAM_SET ``name`` = ``value`` and wait for the PARAM_VALUE echo; returns the value the
    vehicle reports.  REAL32, or with ``integer`` INT32: C-cast into the float (ArduPilot), or
    with ``bytewise`` the integer's bytes in the float (PX4, MAV_PROTOCOL_CAPABILITY_PARAM_
    ENCODE_BYTEWISE; PX4 copies the four bytes into an INT32 parameter).

    Raises
    ------
    ConfigError
        A name longer than 16 characters.
    LinkError
        No PARAM_VALUE for ``name`` after the retries, or the vehicle kept another value.
    """
    if not name or len(name) > 16:
        raise ConfigError(f"parameter name: 1..16 characters, got {name!r}")
    rx = TargetReceiver(transport, target_system, target_component)
    clock = transport.clock
    got = None
    wire, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
    if integer:
        ptype = mavlink.MAV_PARAM_TYPE_INT32
        if bytewise:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    for _ in range(retries + 1):
        transport.send(transport.mav.param_set_encode(
            target_system, target_component, name.encode(), wire, ptype))
        msg = rx.wait_for(("PARAM_VALUE",), clock.monotonic() + timeout_s,
                          accept=lambda m: _param_name(m.param_id) == name)
        if msg is None:
            continue
        got = float(msg.param_value)
        if integer and bytewise:
            got = float(struct.unpack("<i", struct.pack("<f", got))[0])
        if abs(got - float(value)) <= 1e-6 * max(1.0, abs(float(value))):
            return got
    if got is not None:
        raise LinkError(f"parameter {name}: set to {value:g}, the vehicle keeps {got:g}",
                        endpoint=transport.endpoint)
    raise LinkError(f"no PARAM_VALUE for {name} after {retries} retries of {timeout_s:g} s",
                    endpoint=transport.endpoint)


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\x00")


class VehicleCommander:
    """Command helpers bound to one vehicle (firmware/vehicle kind decide mode numbers)."""

    def __init__(self, transport: Transport, target_system: int, target_component: int = 1, *,
                 firmware: Firmware = Firmware.ARDUPILOT,
                 vehicle: VehicleKind = VehicleKind.PLANE, timeout_s: float = 1.5,
                 retries: int = 5) -> None:
        self.transport = transport
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.firmware = firmware
        self.vehicle = vehicle
        self.timeout_s = timeout_s
        self.retries = retries

    def command(self, command: int, *params: float,
                observer: Callable[[Any], None] | None = None) -> None:
        send_command(self.transport, self.target_system, self.target_component, command, params,
                     timeout_s=self.timeout_s, retries=self.retries, observer=observer)

    def arm(self, *, force: bool = False, observer: Callable[[Any], None] | None = None) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM (400), param1 = 1 (param2 21196 forces).  ``observer``
        sees the messages read while waiting for the ACK (the STATUSTEXT saying why not)."""
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0 if force else 0.0,
                     observer=observer)

    def disarm(self, *, force: bool = False) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else 0.0)

    def set_param(self, name: str, value: float, *, integer: bool = False) -> float:
        """Set a vehicle parameter (PARAM_SET / PARAM_VALUE); ``integer``: an INT32 parameter,
        encoded as this firmware does (PX4 bytewise, ArduPilot C-cast)."""
        return set_param(self.transport, self.target_system, self.target_component, name, value,
                         timeout_s=self.timeout_s, retries=self.retries, integer=integer,
                         bytewise=integer and self.firmware is Firmware.PX4)

    def set_mode(self, mode: FlightMode) -> None:
        """MAV_CMD_DO_SET_MODE with this firmware's numbers for ``mode``."""
        self.command(mavlink.MAV_CMD_DO_SET_MODE,
                     *mode_parameters(self.firmware, self.vehicle, mode))

    def takeoff(self, alt_m: float, *, pitch_deg: float = 15.0) -> None:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` (param7; relative to home on ArduPilot)."""
        nan = float("nan")
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, pitch_deg, 0.0, 0.0, nan, nan, nan,
                     float(alt_m))

    def start_mission(self, first_seq: int = 0, last_seq: int = 0) -> None:
        """MAV_CMD_MISSION_START (300)."""
        self.command(mavlink.MAV_CMD_MISSION_START, float(first_seq), float(last_seq))


@dataclass(frozen=True)
class MissionProgressEvent:
    """A mission progress report: ``current`` item, items ``reached`` so far, ``last`` seq."""

    current: int
    reached: int | None
    last: int
    time_s: float


class MissionFollower:
    """Follows MISSION_CURRENT / MISSION_ITEM_REACHED until the last item is reached.

    Parameters
    ----------
    last_seq : int
        The seq of the mission's last item.
    stall_timeout_s : float
        Give up when no progress message arrives for this long (s, transport clock).
    """

    def __init__(self, transport: Transport, target_system: int, target_component: int = 1, *,
                 last_seq: int, stall_timeout_s: float = 30.0,
                 observer: Callable[[Any], None] | None = None,
                 rtl_end: Callable[[int], bool] | None = None,
                 ends_rtl: bool = False, last_item_grace_s: float = 0.0) -> None:
        self.rx = TargetReceiver(transport, target_system, target_component, observer=observer)
        #: the mission ends with NAV_RETURN_TO_LAUNCH on a firmware whose RTL item switches the
        #: mode (ArduPlane): ``rtl_end(custom_mode)`` says a HEARTBEAT is in RTL; the mission is
        #: then done once the item before it is reached and RTL is seen, in either order
        self.rtl_end = rtl_end
        self.rtl_seen = False
        #: the last item is NAV_RETURN_TO_LAUNCH: the flight is complete once the item before
        #: it (the goal, or the start after the return along the route) is reached; the
        #: return home is the firmware's own (ArduPlane never reports its RTL item reached)
        self.ends_rtl = bool(ends_rtl or rtl_end is not None)
        #: extra time without progress allowed on the last item (a landing's descent)
        self.last_item_grace_s = float(last_item_grace_s)
        self.transport = transport
        self.last_seq = int(last_seq)
        self.stall_timeout_s = float(stall_timeout_s)
        self.reached: list[int] = []
        self.current = -1

    def follow(self, progress: Callable[[MissionProgressEvent], None] | None = None,
               *, total_timeout_s: float = 3600.0, tick: Callable[[], None] | None = None
               ) -> list[int]:
        """Block until the last item is reached; returns the seqs reached in order.

        ``tick`` is called between reads (e.g. to keep a heartbeat going).

        Raises
        ------
        LinkError
            No progress for ``stall_timeout_s``, or ``total_timeout_s`` passed.
        """
        clock = self.transport.clock
        end_s = clock.monotonic() + total_timeout_s
        last_progress_s = clock.monotonic()
        while True:
            now_s = clock.monotonic()
            if now_s > end_s:
                raise LinkError(f"mission not finished within {total_timeout_s:g} s",
                                endpoint=self.transport.endpoint)
            stall_s = self.stall_timeout_s + (self.last_item_grace_s
                                              if self.current >= self.last_seq else 0.0)
            if now_s - last_progress_s > stall_s:
                raise LinkError(
                    f"no mission progress for {stall_s:g} s (current item "
                    f"{self.current}, reached {self.reached[-1:] or 'none'})",
                    endpoint=self.transport.endpoint)
            if tick is not None:
                tick()
            types = ("MISSION_CURRENT", "MISSION_ITEM_REACHED") + (
                ("HEARTBEAT",) if self.rtl_end is not None else ())
            msg = self.rx.wait_for(types, min(end_s, now_s + 0.5))
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT":
                if self.rtl_end is not None and self.rtl_end(int(msg.custom_mode)):
                    self.rtl_seen = True
                    if self.last_seq - 1 in self.reached:
                        return list(self.reached)
                continue
            if msg.get_type() == "MISSION_ITEM_REACHED":
                seq = int(msg.seq)
                if not self.reached or self.reached[-1] != seq:
                    self.reached.append(seq)
                    last_progress_s = clock.monotonic()
                    if progress is not None:
                        progress(MissionProgressEvent(self.current, seq, self.last_seq,
                                                      clock.monotonic()))
                if seq >= self.last_seq or (self.ends_rtl and seq == self.last_seq - 1):
                    return list(self.reached)
            else:
                seq = int(msg.seq)
                if seq != self.current:
                    self.current = seq
                    last_progress_s = clock.monotonic()
                    if progress is not None:
                        progress(MissionProgressEvent(seq, None, self.last_seq,
                                                      clock.monotonic()))
                state = int(getattr(msg, "mission_state", 0))
                if state == 5 and self.reached:  # MISSION_STATE_COMPLETE
                    return list(self.reached)


#: Slowest descent assumed of a landing (m/s): ArduCopter LAND_SPEED 50 cm/s below LAND_ALT_LOW.
LANDING_DESCENT_MIN_M_S = 0.5


def landing_grace_s(mission) -> float:
    """Extra time without progress allowed on a mission's final NAV_LAND (its descent from the
    highest altitude of the mission at :data:`LANDING_DESCENT_MIN_M_S`); 0 for other ends."""
    from gcs_planner.mission.items import MavCmd

    items = getattr(mission, "items", ())
    if not items or items[-1].command != int(MavCmd.NAV_LAND):
        return 0.0
    return max(float(it.z) for it in items[1:] or items) / LANDING_DESCENT_MIN_M_S


def mission_ends_rtl(mission) -> bool:
    """The mission's last item is NAV_RETURN_TO_LAUNCH: its flight is complete once the item
    before it is reached (the return home is the firmware's; ArduPlane never reports its RTL
    item reached)."""
    from gcs_planner.mission.items import MavCmd

    items = getattr(mission, "items", ())
    return bool(items) and items[-1].command == int(MavCmd.NAV_RETURN_TO_LAUNCH)


def mission_complete_seq(mission) -> int:
    """The seq whose MISSION_ITEM_REACHED completes ``mission`` (:func:`mission_ends_rtl`)."""
    last = len(getattr(mission, "items", ())) - 1
    return last - 1 if mission_ends_rtl(mission) else last
