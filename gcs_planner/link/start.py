"""Starting an uploaded mission, per firmware and vehicle, as the firmware wants it started.

One flow for ``fly``, the daemon and the web page (:meth:`VehicleSession.start_mission`):

- **ArduCopter** on the ground: make the mission's first item current, GUIDED, arm (retried while
  the EKF has no position yet: "PreArm: Need Position Estimate" for the first 10-20 s after boot,
  ``AP_Arming_Copter::mandatory_gps_checks``; bounded in *vehicle* time), take off to the
  mission's takeoff altitude, wait for the climb, AUTO, MAV_CMD_MISSION_START.  ArduCopter does
  not arm in AUTO unless ``AUTO_OPTIONS`` bit 0 allows it (``ModeAuto::allows_arming``,
  ArduCopter/mode_auto.cpp), and AUTO entered on the ground needs the mission to start with a
  takeoff (``ModeAuto::init``: "Auto: Missing Takeoff Cmd").
- **ArduPlane**: first item current, AUTO, arm (retried likewise), MISSION_START: the mission's
  NAV_TAKEOFF launches it (ArduPlane arms in any mode).
- **PX4**: seq 0 current, AUTO.MISSION (refused while the navigator's feasibility check rejects
  the mission — ``MissionFeasibility/FeasibilityChecker.cpp``; the STATUSTEXT says why), arm,
  MISSION_START.
- **A busy vehicle** (issue 13 item 6): already airborne in AUTO, loitering or guided: the new
  mission's first item is made current and the mission mode entered (no arming, no takeoff);
  airborne in RTL or LAND (a failsafe or another operator bringing it home): refused with the
  reason.  Armed on the ground: the ground flow (arming again is a no-op).

Nothing is left half-started: if a step fails after this flow armed the vehicle on the ground,
it disarms it again; if it fails after changing an airborne vehicle's mode, it commands HOLD.
Every step is reported as a :class:`StartStep` (and logged).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any

from gcs_planner.errors import LinkError
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.receive import TargetReceiver
from gcs_planner.link.vehicle import CommandRejected, FlightMode, mode_matches, mode_parameters
from gcs_planner.mission.items import Firmware, MavCmd, MissionPlan, VehicleKind

if TYPE_CHECKING:
    from gcs_planner.link.session import VehicleSession

log = logging.getLogger(__name__)

#: STATUSTEXT fragments of arming refusals that clear by themselves (the estimator settling).
TRANSIENT_ARM_REASONS = ("Need Position Estimate", "waiting for home", "AHRS", "EKF", "GPS",
                         "Gyros", "initialising", "not ready", "Waiting for Nav Checks")


class StartStepKind(Enum):
    """What one step of the start flow did."""

    STATE = "state"              # what the vehicle was doing when asked
    SET_CURRENT = "set_current"
    MODE = "mode"
    ARM = "arm"
    ARM_WAIT = "arm_wait"        # arming refused for a transient reason: waiting, retrying
    TAKEOFF = "takeoff"
    CLIMB = "climb"
    MISSION_START = "mission_start"
    STARTED = "started"
    REFUSED = "refused"
    ROLLBACK = "rollback"


@dataclass(frozen=True)
class StartStep:
    """One reported step: ``kind``, a human-readable ``detail``, transport-clock ``time_s``."""

    kind: StartStepKind
    detail: str
    time_s: float

    def __str__(self) -> str:
        return f"{self.kind.value}: {self.detail}"


@dataclass(frozen=True)
class StartReport:
    """How a mission was started: ``path`` "ground" (armed and launched) or "airborne"."""

    firmware: Firmware
    vehicle: VehicleKind
    path: str
    first_seq: int
    last_seq: int
    steps: tuple[StartStep, ...]


class StartRefused(LinkError):
    """The vehicle's state does not allow starting the mission (the reason says why)."""


@dataclass(frozen=True)
class VehicleState:
    """What the start flow needs to know about the vehicle before it starts."""

    armed: bool
    custom_mode: int
    airborne: bool
    relative_alt_m: float | None


def _mode_of(fw: Firmware, vehicle: VehicleKind, custom_mode: int) -> FlightMode | None:
    for mode in FlightMode:
        if mode_matches(fw, vehicle, mode, custom_mode):
            return mode
    return None


def _is_landing(fw: Firmware, vehicle: VehicleKind, custom_mode: int) -> bool:
    """A LAND mode (not in :class:`FlightMode`): ArduCopter 9, PX4 AUTO.LAND (4/6)."""
    if fw is Firmware.PX4:
        return (custom_mode >> 16) & 0xFF == 4 and (custom_mode >> 24) & 0xFF == 6
    return vehicle is VehicleKind.COPTER and custom_mode == 9


class MissionStarter:
    """The start flow for one session and one uploaded mission (see the module docstring)."""

    def __init__(self, session: VehicleSession, mission: MissionPlan, *,
                 on_step: Callable[[StartStep], None] | None = None,
                 arm_wait_s: float = 60.0, climb_timeout_s: float = 600.0) -> None:
        self.session = session
        self.mission = mission
        self.on_step = on_step
        self.arm_wait_s = float(arm_wait_s)
        self.climb_timeout_s = float(climb_timeout_s)
        self.firmware = session.firmware or mission.firmware
        self.vehicle = session.vehicle
        self.steps: list[StartStep] = []
        self.texts: list[str] = []
        self._boot_ms: int | None = None
        self.cmd = session.commander()
        self.transport = session.transport
        self.clock = session.transport.clock

    # -- reporting ----------------------------------------------------------------------------
    def step(self, kind: StartStepKind, detail: str) -> None:
        st = StartStep(kind, detail, self.clock.monotonic())
        self.steps.append(st)
        log.info("start: %s", st)
        if self.on_step is not None:
            self.on_step(st)

    def _observe(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            self.texts.append(str(msg.text))
        boot = getattr(msg, "time_boot_ms", None)
        if boot is not None:
            self._boot_ms = int(boot)

    def _rx(self) -> TargetReceiver:
        info = self.session.info
        return TargetReceiver(self.transport, info.system_id, info.component_id,
                              observer=self._observe)

    def _wait(self, rx: TargetReceiver, types: tuple[str, ...], timeout_s: float) -> Any:
        msg = rx.wait_for(types, self.clock.monotonic() + timeout_s)
        if msg is not None:
            self._observe(msg)
        return msg

    # -- state --------------------------------------------------------------------------------
    def read_state(self, timeout_s: float = 3.0) -> VehicleState:
        rx = self._rx()
        hb = self._wait(rx, ("HEARTBEAT",), timeout_s)
        info = self.session.info
        base, custom = (hb.base_mode, hb.custom_mode) if hb is not None else (info.base_mode,
                                                                             info.custom_mode)
        armed = bool(int(base) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        pos = self._wait(rx, ("GLOBAL_POSITION_INT",), timeout_s)
        rel = pos.relative_alt / 1000.0 if pos is not None else None
        airborne = armed and rel is not None and rel > 2.0
        return VehicleState(armed, int(custom), airborne, rel)

    def vehicle_time_s(self) -> float | None:
        return None if self._boot_ms is None else self._boot_ms / 1000.0

    # -- steps --------------------------------------------------------------------------------
    def _first_seq(self) -> int:
        return 1 if self.firmware is Firmware.ARDUPILOT else 0

    def set_current(self, seq: int, *, flying: bool = False) -> None:
        """Make ``seq`` current.  In flight the mission may move past ``seq`` at once (a takeoff
        item already at altitude), so MAV_CMD_DO_SET_MISSION_CURRENT's COMMAND_ACK confirms it
        there (MISSION_SET_CURRENT when the vehicle does not know the command)."""
        client = self.session.mission_client()
        how = "MISSION_SET_CURRENT"
        if flying:
            try:
                client.set_current(seq, use_command=True)
                how = "DO_SET_MISSION_CURRENT"
            except CommandRejected as exc:
                if exc.result_code != mavlink.MAV_RESULT_UNSUPPORTED:
                    raise
                client.set_current(seq)
        else:
            client.set_current(seq)
        self.step(StartStepKind.SET_CURRENT, f"item {seq} is current ({how})")

    def set_mode(self, mode: FlightMode) -> None:
        n_texts = len(self.texts)
        try:
            self.cmd.command(mavlink.MAV_CMD_DO_SET_MODE,
                             *mode_parameters(self.firmware, self.vehicle, mode),
                             observer=self._observe)
        except CommandRejected as exc:
            self._wait(self._rx(), ("STATUSTEXT",), 0.5)
            news = self.texts[n_texts:]
            why = f" ({news[-1]})" if news else ""
            raise CommandRejected(f"vehicle refused {mode.value} mode{why}",
                                  command=exc.command, result_code=exc.result_code,
                                  endpoint=self.transport.endpoint) from exc
        self.step(StartStepKind.MODE, f"{mode.value} mode")

    def arm_when_ready(self) -> None:
        """Arm, retrying while the refusal is transient (the EKF settling), for at most
        ``arm_wait_s`` of vehicle time (its ``time_boot_ms``; the transport clock when it sends
        none) and a generous wall-clock cap."""
        rx = self._rx()
        start_wall = self.clock.monotonic()
        self._wait(rx, ("GLOBAL_POSITION_INT", "ATTITUDE"), 2.0)
        start_vehicle = self.vehicle_time_s()
        wall_cap_s = 5.0 * self.arm_wait_s + 30.0
        attempts = 0
        while True:
            attempts += 1
            n_texts = len(self.texts)
            try:
                self.cmd.arm(observer=self._observe)
                self.step(StartStepKind.ARM, f"armed (attempt {attempts})")
                return
            except CommandRejected as exc:
                self._wait(rx, ("STATUSTEXT",), 0.5)
                reasons = self.texts[n_texts:]
                reason = next((t for t in reversed(reasons) if "Arm" in t or "arm" in t),
                              reasons[-1] if reasons else exc.result_name)
                transient = (exc.result_code in (mavlink.MAV_RESULT_FAILED,
                                                  mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                                  mavlink.MAV_RESULT_DENIED)
                             and any(f in reason for f in TRANSIENT_ARM_REASONS))
                if not transient:
                    raise CommandRejected(f"vehicle refused to arm: {reason}",
                                          command=exc.command, result_code=exc.result_code,
                                          endpoint=self.transport.endpoint) from exc
                now_v = self.vehicle_time_s()
                waited_v = (now_v - start_vehicle) if (now_v is not None and
                                                       start_vehicle is not None) else None
                waited_wall = self.clock.monotonic() - start_wall
                waited = waited_v if waited_v is not None else waited_wall
                if waited > self.arm_wait_s or waited_wall > wall_cap_s:
                    clock = "vehicle" if waited_v is not None else "link"
                    raise LinkError(
                        f"vehicle still refuses to arm after {waited:.0f} s of {clock} time "
                        f"({attempts} attempts; waited for it to be ready to arm: {reason})",
                        endpoint=self.transport.endpoint) from exc
                self.step(StartStepKind.ARM_WAIT,
                          f"arming refused ({reason}); waiting for the vehicle to be ready "
                          f"({waited:.0f}/{self.arm_wait_s:.0f} s)")
                # wait about 2 s of vehicle time before the next attempt
                target = (now_v + 2.0) if now_v is not None else None
                deadline = self.clock.monotonic() + 10.0
                while self.clock.monotonic() < deadline:
                    self._wait(rx, ("GLOBAL_POSITION_INT", "ATTITUDE"), 1.0)
                    cur = self.vehicle_time_s()
                    if target is None or (cur is not None and cur >= target):
                        break

    def takeoff_altitude_m(self) -> float:
        items = self.mission.items
        take = next((i for i in items if i.command == int(MavCmd.NAV_TAKEOFF)), None)
        if take is not None and take.z > 0:
            return float(take.z)
        wp = next((i for i in items[self._first_seq():] if i.is_global and i.z > 0), None)
        if wp is None:
            raise LinkError("the mission has no takeoff or waypoint altitude to climb to",
                            endpoint=self.transport.endpoint)
        return float(wp.z)

    def mission_start(self, first: int, last: int) -> None:
        try:
            self.cmd.start_mission(first, last)
            self.step(StartStepKind.MISSION_START, f"MISSION_START {first}..{last}")
        except CommandRejected as exc:
            # some firmwares refuse the command once the mission mode already runs it
            self.step(StartStepKind.MISSION_START,
                      f"MISSION_START refused ({exc.result_name}); the mission mode runs it")

    # -- the flow -----------------------------------------------------------------------------
    def run(self) -> StartReport:
        fw, veh = self.firmware, self.vehicle
        last = len(self.mission.items) - 1
        first = self._first_seq()
        if last < first:
            raise LinkError("the mission is empty", endpoint=self.transport.endpoint)
        state = self.read_state()
        mode = _mode_of(fw, veh, state.custom_mode)
        where = (f"airborne at {state.relative_alt_m:.0f} m" if state.airborne
                 else "on the ground")
        self.step(StartStepKind.STATE,
                  f"{fw.value} {veh.value} {'armed' if state.armed else 'disarmed'}, "
                  f"{where}, mode {mode.value if mode else state.custom_mode}")
        if state.airborne:
            return self._run_airborne(state, mode, first, last)
        return self._run_ground(state, first, last)

    def refusal(self, state: VehicleState) -> str | None:
        """Why the vehicle's state does not allow starting a mission (None: it does)."""
        mode = _mode_of(self.firmware, self.vehicle, state.custom_mode)
        landing = _is_landing(self.firmware, self.vehicle, state.custom_mode)
        if state.airborne and (mode is FlightMode.RTL or landing):
            return (f"the vehicle is airborne in {'LAND' if landing else 'RTL'} mode (a "
                    "failsafe or another operator is bringing it home); refusing to start a new "
                    "mission — switch it to hold/loiter first")
        return None

    def check(self) -> None:
        """Raise :class:`StartRefused` now when the vehicle's state would refuse the start (so
        a caller refuses before it replaces the vehicle's mission)."""
        why = self.refusal(self.read_state())
        if why is not None:
            self.step(StartStepKind.REFUSED, why)
            raise StartRefused(why, endpoint=self.transport.endpoint)

    def _run_airborne(self, state: VehicleState, mode: FlightMode | None, first: int,
                      last: int) -> StartReport:
        why = self.refusal(state)
        if why is not None:
            self.step(StartStepKind.REFUSED, why)
            raise StartRefused(why, endpoint=self.transport.endpoint)
        changed_mode = False
        try:
            self.set_current(first, flying=True)
            if mode is not FlightMode.MISSION:
                self.set_mode(FlightMode.MISSION)
                changed_mode = True
            self.mission_start(first, last)
        except LinkError as exc:
            if changed_mode:
                self._hold(f"start failed ({exc})")
            raise
        self.step(StartStepKind.STARTED, f"mission running from item {first} (was airborne)")
        return self._report("airborne", first, last)

    def _run_ground(self, state: VehicleState, first: int, last: int) -> StartReport:
        fw, veh = self.firmware, self.vehicle
        armed_here = False
        try:
            self.set_current(first)
            if fw is Firmware.ARDUPILOT and veh is VehicleKind.COPTER:
                self.set_mode(FlightMode.OFFBOARD)       # GUIDED
                armed_here = not state.armed
                self.arm_when_ready()
                alt = self.takeoff_altitude_m()
                self.cmd.takeoff(alt)
                self.step(StartStepKind.TAKEOFF, f"NAV_TAKEOFF to {alt:.1f} m above home")
                got = self.session.wait_altitude(0.9 * alt, timeout_s=self.climb_timeout_s)
                self.step(StartStepKind.CLIMB, f"climbed to {got:.1f} m")
                self.set_mode(FlightMode.MISSION)         # AUTO
            else:
                self.set_mode(FlightMode.MISSION)         # ArduPlane AUTO / PX4 AUTO.MISSION
                armed_here = not state.armed
                self.arm_when_ready()
            self.mission_start(first, last)
        except LinkError as exc:
            if armed_here:
                self._disarm_on_ground(f"start failed ({exc})")
            raise
        self.step(StartStepKind.STARTED, f"mission running from item {first}")
        return self._report("ground", first, last)

    def _disarm_on_ground(self, why: str) -> None:
        try:
            st = self.read_state(timeout_s=2.0)
            if st.armed and not st.airborne:
                self.cmd.disarm()
                self.step(StartStepKind.ROLLBACK, f"disarmed on the ground: {why}")
            elif st.armed:
                self._hold(why)
        except LinkError as exc:  # the original error matters more
            log.warning("rollback after a failed start did not complete: %s", exc)

    def _hold(self, why: str) -> None:
        try:
            self.cmd.set_mode(FlightMode.HOLD)
            self.step(StartStepKind.ROLLBACK, f"hold/loiter commanded: {why}")
        except LinkError as exc:
            log.warning("could not command hold after a failed start: %s", exc)

    def _report(self, path: str, first: int, last: int) -> StartReport:
        return StartReport(self.firmware, self.vehicle, path, first, last, tuple(self.steps))
