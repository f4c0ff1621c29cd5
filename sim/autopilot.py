"""The SITL autopilot process: fixed-step sim clock, MAVLink dispatch, faults, control channel.

Clock: the vehicle advances in fixed steps of ``dt_s`` (default 0.02 s) of simulated time; step
*k* is due at wall time ``start + k·dt_s / speedup``.  Incoming packets are handled between
steps, so flight is deterministic for a given seed and speedup up to when commands arrive.
If the machine falls behind by more than a second the schedule slips instead of bursting.

Lockstep (``lockstep_lead_s`` > 0, ``--lockstep-lead SIM_S``): the vehicle advances at most that
many simulated seconds past the sim time at which the last datagram from a ground station
arrived; then it holds (sending only its once-per-wall-second HEARTBEAT) until the GCS speaks
again, and the schedule restarts from there without a burst.  A GCS that streams (offboard
setpoints) thus cannot fall behind the vehicle however loaded the machine is: a starved GCS
process pauses the vehicle instead of letting it fly on stale setpoints or fail safe.
"""

from __future__ import annotations

import logging
import math
import os
import select
import socket
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs_planner.frames import LocalFrame
from gcs_planner.units import deg_to_dege7, signing_timestamp
from sim.commands import CommandArgs, handle_command, on_global_setpoint, on_local_setpoint
from sim.control import serve_control
from sim.dynamics import VehicleProfile
from sim.fence import FenceGeometry
from sim.firmware_storage import px4_mission_check
from sim.flight import FlightController
from sim.link import Endpoint, LinkFaults, TlogWriter, UdpLink
from sim.mission_server import FENCE, MISSION, MissionServer, StoredItem
from sim.modes import Mode, ModeCodec
from sim.params import ParamStore
from sim.telemetry import MSG_IDS, Telemetry, autopilot_version_message

log = logging.getLogger(__name__)
FIRMWARE_VERSION = {"ardupilot": (4, 5, 7), "px4": (1, 15, 4)}


@dataclass(frozen=True)
class SimConfig:
    """Everything ``python -m sim`` is told (see ``sim.cli`` for the flags)."""

    connect: str = "udpin:127.0.0.1:0"
    autopilot: str = "ardupilot"
    vehicle: str = "plane"
    home_lat_deg: float = 41.8781
    home_lon_deg: float = -87.6298
    home_alt_m: float = 180.0
    speedup: float = 1.0
    seed: int = 0
    faults_in: LinkFaults = field(default_factory=LinkFaults)
    faults_out: LinkFaults = field(default_factory=LinkFaults)
    tlog: str | None = None
    sysid: int = 1
    dt_s: float = 0.02
    fence_action: str = "report"
    reboot_keeps_mission: bool | None = None   # None: flavour default (ArduPilot keeps)
    reboot_at_s: float | None = None
    reboot_duration_s: float = 2.0
    control_port: int = 0                      # 0: pick a free one; -1: none
    max_wall_s: float = 0.0                    # 0: run until stopped
    exit_with_parent: bool = False
    max_items: int = 1000
    max_fence_items: int = 256
    gps_fix_type: int = 3                      # GPS_FIX_TYPE at boot (the "gps" fault changes it)
    profile: VehicleProfile | None = None
    signing_key: bytes | None = None           # MAVLink 2 signing: sign all, drop unsigned
    ekf_delay_s: float = 0.0                   # ArduCopter: no position estimate before (sim s)
    auto_options: int = 0                      # ArduCopter AUTO_OPTIONS (bit 0: arm in AUTO)
    lockstep_lead_s: float = 0.0               # > 0: hold this far past the last GCS packet

    def __post_init__(self) -> None:
        if not self.speedup > 0:
            raise ValueError(f"speedup must be > 0, got {self.speedup!r}")
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid must be 1..255, got {self.sysid!r}")
        if not self.ekf_delay_s >= 0:
            raise ValueError(f"ekf_delay_s must be >= 0, got {self.ekf_delay_s!r}")
        if not (self.lockstep_lead_s >= 0.0 and math.isfinite(self.lockstep_lead_s)):
            raise ValueError(f"lockstep_lead_s must be >= 0, got {self.lockstep_lead_s!r}")
        if self.fence_action not in ("report", "hold", "rtl", "land"):
            raise ValueError(f"fence_action must be report, hold, rtl or land, got "
                             f"{self.fence_action!r}")


class Autopilot:
    """One simulated vehicle behind one UDP link."""

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.codec = ModeCodec(cfg.autopilot, cfg.vehicle)
        self.profile = cfg.profile or (VehicleProfile.plane() if cfg.vehicle == "plane"
                                       else VehicleProfile.copter())
        self.frame = LocalFrame(cfg.home_lat_deg, cfg.home_lon_deg)
        self.params = ParamStore(cfg.autopilot, cfg.vehicle, cfg.sysid, self.profile.cruise_m_s)
        self.params.set_fence_action(cfg.fence_action)
        if self.params.has("AUTO_OPTIONS"):
            self.params.set("AUTO_OPTIONS", cfg.auto_options)
        self.sysid = cfg.sysid
        self.mav = mav.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        if cfg.signing_key is not None:
            stamp = signing_timestamp(time.time())   # 10 µs units since 2015
            for m in (self.mav, self.parser):
                m.signing.secret_key = cfg.signing_key
                m.signing.timestamp = stamp
                m.signing.link_id = 0
            self.mav.signing.sign_outgoing = True
            # like ArduPilot: only RADIO_STATUS may come unsigned
            self.parser.signing.allow_unsigned_callback = lambda _m, msg_id: msg_id == 109
        self.link = UdpLink(Endpoint.parse(cfg.connect), faults_in=cfg.faults_in,
                            faults_out=cfg.faults_out, seed=cfg.seed)
        self.control: socket.socket | None = None
        if cfg.control_port >= 0:
            self.control = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.control.bind(("127.0.0.1", cfg.control_port))
            self.control.setblocking(False)
        self.t_s = 0.0
        self.tlog = TlogWriter(cfg.tlog, time.time()) if cfg.tlog else None
        self.fc = self._new_vehicle()
        self.mission_server = MissionServer(
            cfg.autopilot, self.emit, self._home_item, self._on_stored,
            max_items={MISSION: cfg.max_items, FENCE: cfg.max_fence_items, 2: 32},
            vehicle=cfg.vehicle)
        self.mission_server.current_seq = lambda: self.fc.mission.current
        self.telemetry = Telemetry(self.fc, cfg.speedup)
        self.rebooting_until: float | None = None
        self._reboot_pending: float | None = None
        self._reboot_keep: bool | None = None
        self._reboot_kept = True
        self.reboots = 0
        self.stopping = False
        self.packets_in = 0
        self._parent = os.getppid()
        self.last_rx_t_s = 0.0          # sim time at which the last GCS datagram arrived
        self.lockstep_holds = 0         # times the vehicle waited for the GCS (lockstep)
        self.lockstep_held_wall_s = 0.0
        self._wall0 = time.monotonic()
        self._last_parent_check = self._wall0

    # --- construction helpers -----------------------------------------------------------------
    def _new_vehicle(self) -> FlightController:
        fc = FlightController(self.profile, self.codec, self.params, self.frame,
                              self.cfg.home_alt_m, t0_s=self.t_s)
        fc.fence_action = self.params.fence_action()
        fc.gps_fix_type = self.cfg.gps_fix_type
        fc.gps_satellites = 14 if self.cfg.gps_fix_type >= 3 else 0
        fc.position_ready_t_s = self.t_s + self.cfg.ekf_delay_s
        return fc

    def home_alt_amsl_m(self) -> float:
        return self.cfg.home_alt_m + self.fc.home_alt_rel_m

    def _home_item(self) -> StoredItem:
        lat, lon, alt = self.fc.home_geodetic()
        return StoredItem(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0,
                          0.0, 0.0, deg_to_dege7(lat), deg_to_dege7(lon), float(alt), MISSION)

    def _on_stored(self, mission_type: int) -> None:
        items = self.mission_server.lists[mission_type]
        if mission_type == MISSION:
            self.fc.mission.load(self.mission_server.items(MISSION))
            if self.cfg.autopilot == "px4":
                self._px4_feasibility()
            n = len(items) - (1 if self.cfg.autopilot == "ardupilot" else 0)
            self.statustext(mav.MAV_SEVERITY_INFO, f"Mission stored: {n} items")
        elif mission_type == FENCE:
            self.fc.set_fence(FenceGeometry.from_items(items, self.frame))
            self.statustext(mav.MAV_SEVERITY_INFO, f"Fence stored: {len(items)} items")

    def _px4_feasibility(self) -> None:
        """PX4's navigator checks a new mission (``sim.firmware_storage.px4_feasibility``)."""
        lat, lon, _ = self.telemetry.geodetic()
        self.fc.mission.invalid_reason = why = px4_mission_check(
            self.mission_server.items(MISSION), self.params, (lat, lon),
            self.fc.state.on_ground)
        if why:
            self.statustext(mav.MAV_SEVERITY_CRITICAL, why)

    # --- output --------------------------------------------------------------------------------
    def emit(self, msg) -> None:
        """Encode and queue one message (dropped while rebooting)."""
        if self.rebooting_until is not None:
            return
        if self.mav.signing.sign_outgoing:
            # signing spec: the timestamp follows the wall clock (never behind it, never back)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp,
                                             signing_timestamp(time.time()))
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.link.send(buf)

    def statustext(self, severity: int, text: str) -> None:
        log.info("STATUSTEXT %s", text)
        self.emit(mav.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    def send_autopilot_version(self) -> None:
        self.emit(autopilot_version_message(self.cfg.autopilot, self.sysid,
                                            FIRMWARE_VERSION[self.cfg.autopilot]))

    def send_requested_message(self, msg_id: int, a: CommandArgs) -> bool:
        if msg_id == 148:
            self.send_autopilot_version()
            return True
        names = [n for n, i in MSG_IDS.items() if i == msg_id]
        if names:
            self.emit(self.telemetry.build(names[0]))
            return True
        if msg_id == 22:  # PARAM_VALUE: param2 = index
            p = self.params.by_index(int(a.p2))
            if p is not None:
                self.emit(self.params.value_message(p))
                return True
        return False

    # --- input ---------------------------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.sysid)

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == 1:
            return  # our own echo
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if log.isEnabledFor(logging.DEBUG) and kind != "HEARTBEAT":
            log.debug("in %s from %s: %s", kind, peer, msg)
        if kind == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
            self.gcs_heartbeat_t_s = self.t_s
            self.gcs_failsafe_on = False
        if not self._for_us(msg):
            return
        if kind.startswith("MISSION_") and self.mission_server.handle(msg, peer):
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            a = CommandArgs.from_msg(msg)
            result = handle_command(self, a)
            self.emit(mav.MAVLink_command_ack_message(a.command, result, 0, 0, peer[0], peer[1]))
        elif kind == "MISSION_SET_CURRENT":
            self.fc.mission.set_current(int(msg.seq))
        elif kind == "SET_MODE":
            mode = self.codec.decode(msg.base_mode, msg.custom_mode >> 16 & 0xFF
                                     if self.cfg.autopilot == "px4" else msg.custom_mode,
                                     msg.custom_mode >> 24 & 0xFF)
            ok = mode is not None and self.fc.set_mode(mode)[0]
            self.emit(mav.MAVLink_command_ack_message(
                11, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED, 0, 0, *peer))
        elif kind == "PARAM_REQUEST_LIST":
            for p in self.params.all():
                self.emit(self.params.value_message(p))
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
            p = self.params.by_index(msg.param_index) if msg.param_index >= 0 else (
                self.params.by_index(self.params.index_of(name)))
            if p is not None:
                self.emit(self.params.value_message(p))
        elif kind == "PARAM_SET":
            self._on_param_set(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            on_local_setpoint(self, msg)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            on_global_setpoint(self, msg)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.emit(mav.MAVLink_timesync_message(int(self.t_s * 1e9), msg.ts1))

    def _on_param_set(self, msg) -> None:
        name = msg.param_id.rstrip("\x00")
        if not self.params.has(name):
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Unknown parameter {name}")
            return
        value = self.params.decode_value(name, msg.param_value, msg.param_type)
        p = self.params.set(name, value)
        assert p is not None
        if name in ("GF_ACTION", "FENCE_ACTION"):
            self.fc.fence_action = self.params.fence_action()
        if name in ("FW_AIRSPD_TRIM", "MPC_XY_CRUISE", "AIRSPEED_CRUISE", "WPNAV_SPEED"):
            self.fc.cruise_m_s = self.params.cruise_m_s()
        self.emit(self.params.value_message(p))

    # --- faults --------------------------------------------------------------------------------
    def schedule_reboot(self, duration_s: float, keep_mission: bool | None = None) -> None:
        """Stop answering for ``duration_s`` wall seconds, then come back freshly booted."""
        self._reboot_keep = keep_mission
        self._reboot_pending = max(duration_s, 0.0)

    def _begin_reboot(self) -> None:
        duration = self._reboot_pending
        if duration is None:
            return
        self._reboot_pending = None
        keep = self._reboot_keep
        if keep is None:
            keep = (self.cfg.reboot_keeps_mission if self.cfg.reboot_keeps_mission is not None
                    else self.cfg.autopilot == "ardupilot")
        log.info("reboot: silent for %.1f s, mission %s", duration, "kept" if keep else "cleared")
        self.link.flush()
        self.rebooting_until = time.monotonic() + duration
        self.link.drop_pending()
        self.reboots += 1
        self.sysid = self.params.sysid()          # SYSID_THISMAV / MAV_SYS_ID apply at boot
        self.mav.srcSystem = self.sysid
        self.fc = self._new_vehicle()
        self.telemetry = Telemetry(self.fc, self.cfg.speedup)
        self.mission_server.reset_transfers()
        if not keep:
            for t in (MISSION, FENCE, 2):
                self.mission_server.lists[t] = ([self._home_item()] if t == MISSION and
                                                self.cfg.autopilot == "ardupilot" else [])
        self.fc.mission.load(self.mission_server.items(MISSION))
        self.fc.set_fence(FenceGeometry.from_items(self.mission_server.lists[FENCE], self.frame))
        self._reboot_kept = keep

    # --- the loop ------------------------------------------------------------------------------
    def _poll(self, timeout_s: float) -> None:
        socks = [self.link.sock] + ([self.control] if self.control else [])
        try:
            readable, _, _ = select.select(socks, [], [], max(timeout_s, 0.0))
        except InterruptedError:
            return
        if self.control is not None and self.control in readable:
            serve_control(self)
        datagrams = self.link.receive()
        if self.rebooting_until is not None:
            return
        if datagrams:
            self.last_rx_t_s = self.t_s
        for data in datagrams:
            try:
                msgs = self.parser.parse_buffer(data) or []
            except mav.MAVError as exc:
                log.debug("bad packet: %s", exc)
                continue
            for msg in msgs:
                self.packets_in += 1
                if self.tlog is not None:
                    self.tlog.write(self.t_s, msg.get_msgbuf())
                try:
                    self.handle(msg)
                except Exception:  # a malformed request must not take the vehicle down
                    log.exception("error handling %s", msg.get_type())
                    if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                        self.emit(mav.MAVLink_command_ack_message(
                            int(msg.command), mav.MAV_RESULT_FAILED, 0, 0,
                            msg.get_srcSystem(), msg.get_srcComponent()))

    def _flush(self) -> None:
        for packet in self.link.flush():
            if self.tlog is not None:
                self.tlog.write(self.t_s, packet)

    def _drain_events(self) -> None:
        fc = self.fc
        events, fc.events = fc.events, []
        if self.cfg.autopilot == "ardupilot":
            # MISSION_ITEM_REACHED is a deferred message in ArduPilot: a mode change made in
            # the same loop (Plane's RTL item) reaches the GCS first
            events = [e for e in events if e[0] != "reached"] + \
                [e for e in events if e[0] == "reached"]
        for ev in events:
            kind = ev[0]
            if kind == "text":
                self.statustext(ev[1], ev[2])
            elif kind == "reached":
                self.emit(mav.MAVLink_mission_item_reached_message(ev[1]))
                if self.cfg.autopilot == "ardupilot":
                    self.statustext(mav.MAV_SEVERITY_INFO, f"Reached command #{ev[1]}")
            elif kind in ("current", "mode"):
                self.emit(self.telemetry.mission_current())
                if kind == "mode":
                    self.emit(self.telemetry.heartbeat())
            elif kind == "home":
                self.emit(self.telemetry.home_position())

    def step(self) -> None:
        if self.cfg.reboot_at_s is not None and self.reboots == 0 and \
                self.t_s >= self.cfg.reboot_at_s and self._reboot_pending is None:
            self.schedule_reboot(self.cfg.reboot_duration_s)
        self._begin_reboot()
        self.t_s += self.cfg.dt_s
        if self.rebooting_until is not None:
            if time.monotonic() < self.rebooting_until:
                self.fc.t_s = self.fc.boot_t_s = self.t_s
                return
            self.rebooting_until = None
            kept = "kept" if self._reboot_kept else "cleared"
            self.statustext(mav.MAV_SEVERITY_NOTICE, f"Rebooted; mission {kept}")
            self.emit(self.telemetry.heartbeat())
        self.fc.step(self.cfg.dt_s)
        self._check_gcs_loss()
        self._drain_events()
        self.mission_server.tick()
        for msg in self.telemetry.due(time.monotonic()):
            self.emit(msg)

    def _check_gcs_loss(self) -> None:
        """The ground-station-loss failsafe (ParamStore.gcs_failsafe): once per loss, after
        its timeout without a GCS HEARTBEAT.  A ground station paces its heartbeat by the wall
        clock, so the timeout counts wall seconds: sim seconds over the speedup."""
        last = getattr(self, "gcs_heartbeat_t_s", None)
        fc = self.fc
        if last is None or getattr(self, "gcs_failsafe_on", False) or not fc.armed \
                or not fc.airborne:
            return
        action, timeout_s = self.params.gcs_failsafe()
        if action is None or (self.t_s - last) / max(self.cfg.speedup, 1.0) <= timeout_s:
            return
        self.gcs_failsafe_on = True
        target = {"hold": Mode.HOLD, "rtl": Mode.RTL, "land": Mode.LAND}[action]
        fc.text(mav.MAV_SEVERITY_CRITICAL, f"Failsafe: GCS lost for {timeout_s:g} s, "
                f"switching to {self.codec.name(target)}")
        fc.set_mode(target, reason="gcs failsafe")

    def lockstep_held(self) -> bool:
        """True while lockstep holds the vehicle for the GCS (see the module docstring)."""
        lead = self.cfg.lockstep_lead_s
        return lead > 0.0 and self.t_s - self.last_rx_t_s >= lead - 1e-9 \
            and self.rebooting_until is None

    def _housekeeping(self, now: float) -> bool:
        """Once per wall second: parent, wall limit, tlog flush.  True when the loop must end."""
        if now - self._last_parent_check <= 1.0:
            return False
        self._last_parent_check = now
        cfg = self.cfg
        if cfg.exit_with_parent and os.getppid() != self._parent:
            log.info("parent process gone; exiting")
            return True
        if cfg.max_wall_s and now - self._wall0 > cfg.max_wall_s:
            log.info("max wall time reached; exiting")
            return True
        if self.tlog is not None:
            self.tlog.flush()
        return False

    def run(self) -> int:
        """Run until stopped (control ``stop``, SIGTERM/SIGINT, max_wall_s, parent gone)."""
        cfg = self.cfg
        self._wall0 = start = time.monotonic()
        self._last_parent_check = self._wall0
        k = 0
        try:
            while not self.stopping:
                k += 1
                due = start + k * cfg.dt_s / cfg.speedup
                held_since = None
                while True:
                    now = time.monotonic()
                    wait = due - now
                    if self.lockstep_held():
                        if held_since is None:
                            held_since = now
                            self.lockstep_holds += 1
                        for msg in self.telemetry.due_heartbeat(now):
                            self.emit(msg)
                        self._poll(0.01)
                    else:
                        self._poll(min(wait, 0.01) if wait > 0 else 0.0)
                    self._flush()
                    if self.stopping or self._housekeeping(time.monotonic()):
                        self.stopping = True
                        break
                    if time.monotonic() >= due and not self.lockstep_held():
                        break
                if self.stopping:
                    break
                now = time.monotonic()
                if held_since is not None:  # waited for the GCS: restart the schedule here
                    self.lockstep_held_wall_s += now - held_since
                    start += max(now - due, 0.0)
                elif now - due > 1.0:  # fell behind: slip the schedule instead of bursting
                    start += now - due
                self.step()
                self._flush()
        finally:
            self.close()
        return 0

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
        self.link.close()
        if self.control is not None:
            self.control.close()

    @property
    def control_address(self) -> tuple[str, int] | None:
        return self.control.getsockname() if self.control is not None else None


__all__ = ["Autopilot", "Mode", "SimConfig"]
