"""One ground-station session with one vehicle: open the link, heartbeat, find the vehicle, then
upload a plan (verified), fly it as a mission or stream it offboard.

Used by ``gcs-planner upload`` / ``fly``; written against :class:`Transport` so the same flows run
on the in-memory pair in tests.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs_planner.errors import LinkError
from gcs_planner.frames import GeoPoint
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.mission_client import MissionClient, UploadResult
from gcs_planner.link.offboard import OffboardReport, OffboardStreamer, fly_offboard
from gcs_planner.link.plan_source import LoadedPlan, offboard_schedule
from gcs_planner.link.receive import TargetReceiver
from gcs_planner.link.start import MissionStarter, StartReport, StartStep
from gcs_planner.link.transport import Transport
from gcs_planner.link.vehicle import (
    FlightMode,
    MissionFollower,
    MissionProgressEvent,
    VehicleCommander,
    VehicleInfo,
    landing_grace_s,
    mission_ends_rtl,
    mode_matches,
    send_command,
    wait_vehicle,
)
from gcs_planner.mission.items import Firmware, MissionPlan, VehicleKind

log = logging.getLogger(__name__)


@dataclass
class VehicleSession:
    """A link to one vehicle (``info`` from its heartbeat) with protocol settings."""

    transport: Transport
    info: VehicleInfo
    firmware: Firmware | None  # None: the heartbeat did not say; the plan's convention is used
    vehicle: VehicleKind
    timeout_s: float = 1.5
    retries: int = 5
    heartbeat: Any = None
    notes: list[str] = field(default_factory=list)

    @classmethod
    def connect(cls, conn: str, *, firmware: Firmware | None = None,
                vehicle: VehicleKind | None = None, system_id: int | None = None,
                timeout_s: float = 1.5, retries: int = 5, wait_s: float = 15.0,
                tlog_path: str | Path | None = None,
                signing_key: bytes | None = None) -> VehicleSession:
        """Open ``conn`` (pymavlink), start the 1 Hz GCS heartbeat, wait for the vehicle.

        With ``system_id`` only that vehicle is heard (and, on UDP, only from the address its
        first HEARTBEAT came from).  With ``signing_key`` everything is signed and only
        messages signed with it are heard; without one, a vehicle whose HEARTBEAT is signed is
        refused at once (it would ignore our unsigned messages), with a hint.
        """
        from gcs_planner.link.pymavlink_transport import HeartbeatSender, open_transport

        transport = open_transport(conn, tlog_path=tlog_path, signing_key=signing_key,
                                   system_ids=None if system_id is None else (int(system_id),))
        hb = HeartbeatSender(transport).start()
        try:
            info = wait_vehicle(transport, timeout_s=wait_s, system_id=system_id)
            if info.signed and signing_key is None:
                raise LinkError(
                    f"vehicle {info.system_id} signs its messages (MAVLink 2 signing) and "
                    "ignores unsigned ones, so nothing we send would be heard: pass its key "
                    "with --signing-key HEX (64 hex digits)", endpoint=transport.endpoint)
        except BaseException:
            hb.stop()
            transport.close()
            raise
        return cls.attach(transport, info, firmware=firmware, vehicle=vehicle,
                          timeout_s=timeout_s, retries=retries, heartbeat=hb)

    @classmethod
    def attach(cls, transport: Transport, info: VehicleInfo, *, firmware: Firmware | None = None,
               vehicle: VehicleKind | None = None, timeout_s: float = 1.5, retries: int = 5,
               heartbeat: Any = None) -> VehicleSession:
        notes = []
        fw = info.firmware
        if firmware is not None and fw is not None and firmware is not fw:
            notes.append(f"--firmware {firmware.value} given, the vehicle reports {fw.value}")
        fw = firmware or fw
        return cls(transport, info, fw, vehicle or info.vehicle, timeout_s, retries,
                   heartbeat, notes)

    def close(self) -> None:
        if self.heartbeat is not None:
            self.heartbeat.stop()
        self.transport.close()

    def __enter__(self) -> VehicleSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def adopt_plan(self, plan: LoadedPlan) -> None:
        """Take the plan's firmware convention when the vehicle did not tell its own."""
        if self.firmware is None:
            self.firmware = plan.mission.firmware
            self.notes.append(f"vehicle firmware unknown (MAV_AUTOPILOT {self.info.autopilot});"
                              f" using the plan's {self.firmware.value} convention")

    # -- pieces -------------------------------------------------------------------------------
    def mission_client(self) -> MissionClient:
        return MissionClient(self.transport, self.info.system_id, self.info.component_id,
                             timeout_s=self.timeout_s, retries=self.retries,
                             firmware=self.firmware, vehicle=self.vehicle)

    def commander(self) -> VehicleCommander:
        return VehicleCommander(self.transport, self.info.system_id, self.info.component_id,
                                firmware=self.firmware or Firmware.ARDUPILOT,
                                vehicle=self.vehicle,
                                timeout_s=self.timeout_s, retries=self.retries)

    def upload(self, plan: LoadedPlan, *, fence: bool = False, verify: bool = True,
               progress: Callable[[str, int, int], None] | None = None) -> list[UploadResult]:
        """Upload the mission (and the fence when asked and present); verified unless told not."""
        self.adopt_plan(plan)
        client = self.mission_client()
        jobs: list[tuple[str, MissionPlan]] = [("mission", plan.mission)]
        if fence:
            if plan.has_fence:
                jobs.append(("fence", plan.fence))
            else:
                self.notes.append("--fence given but the plan has no fence items")
        results = []
        for name, mp in jobs:
            def cb(k: int, n: int, name: str = name) -> None:
                if progress is not None:
                    progress(name, k, n)
            if verify:
                results.append(client.upload_verified(mp.items, mp.mission_type, cb))
            else:
                results.append(client.upload(mp.items, mp.mission_type, cb))
        return results

    def read_home(self, timeout_s: float = 5.0) -> GeoPoint:
        """The vehicle's home (HOME_POSITION, requested if not streamed; else its position)."""
        rx = TargetReceiver(self.transport, self.info.system_id, self.info.component_id)
        clock = self.transport.clock
        try:
            send_command(self.transport, self.info.system_id, self.info.component_id,
                         mavlink.MAV_CMD_REQUEST_MESSAGE,
                         (float(mavlink.MAVLINK_MSG_ID_HOME_POSITION), 0, 0, 0, 0, 0, 0),
                         timeout_s=self.timeout_s, retries=1)
        except LinkError as exc:
            log.info("HOME_POSITION request not acknowledged: %s", exc)
        msg = rx.wait_for(("HOME_POSITION", "GLOBAL_POSITION_INT"),
                          clock.monotonic() + timeout_s)
        if msg is None:
            raise LinkError(f"no HOME_POSITION or GLOBAL_POSITION_INT within {timeout_s:g} s",
                            endpoint=self.transport.endpoint)
        if msg.get_type() == "HOME_POSITION":
            return GeoPoint(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
        return GeoPoint(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0)

    def set_loiter_radius(self, radius_m: float) -> str | None:
        """A plane's loiter radius (ArduPlane WP_LOITER_RAD, PX4 NAV_LOITER_RAD) set to
        ``radius_m`` rounded up, so holds (the offboard climb, a watch's hold) circle within
        the planned turn radius instead of the firmware's default 60-80 m; returns the line to
        report, ``None`` for copters."""
        import math as _math

        if self.vehicle is not VehicleKind.PLANE or not radius_m > 0:
            return None
        name = "NAV_LOITER_RAD" if self.firmware is Firmware.PX4 else "WP_LOITER_RAD"
        got = self.commander().set_param(name, float(_math.ceil(radius_m)))
        return f"parameter {name} = {got:g} (loiter within the planned turn radius)"

    # -- flights ------------------------------------------------------------------------------
    def start_mission(self, mission: MissionPlan, *,
                      on_step: Callable[[StartStep], None] | None = None,
                      arm_wait_s: float = 60.0, climb_timeout_s: float = 600.0) -> StartReport:
        """Start the uploaded ``mission`` the way this firmware and vehicle want it started
        (:mod:`gcs_planner.link.start`: ArduCopter GUIDED → arm → takeoff → AUTO; ArduPlane
        AUTO with its takeoff item; PX4 mission mode; a vehicle already flying switches to the
        new mission or is refused with a reason).  ``on_step`` gets each :class:`StartStep`.

        Raises
        ------
        StartRefused
            The vehicle's state does not allow it (e.g. airborne in RTL).
        CommandRejected, LinkError
            A step failed; the vehicle was disarmed again (on the ground) or put in hold.
        """
        if self.firmware is None:
            self.firmware = mission.firmware
        return MissionStarter(self, mission, on_step=on_step, arm_wait_s=arm_wait_s,
                              climb_timeout_s=climb_timeout_s).run()

    def check_startable(self, mission: MissionPlan) -> None:
        """Refuse (:class:`StartRefused`, with the reason) before anything is uploaded when the
        vehicle's state would refuse starting ``mission`` (airborne in RTL or LAND)."""
        if self.firmware is None:
            self.firmware = mission.firmware
        MissionStarter(self, mission).check()

    def mission_follower(self, mission: MissionPlan, *,
                         stall_timeout_s: float = 60.0) -> MissionFollower:
        """A follower of ``mission`` to its end (ArduPlane: its RTL item switches the mode)."""
        fw = self.firmware or mission.firmware
        last_seq = len(mission.items) - 1
        rtl_end = None
        ends_rtl = mission_ends_rtl(mission)
        if ends_rtl and fw is Firmware.ARDUPILOT and self.vehicle is VehicleKind.PLANE:
            def rtl_end(custom_mode: int) -> bool:
                return mode_matches(fw, self.vehicle, FlightMode.RTL, custom_mode)
        return MissionFollower(self.transport, self.info.system_id, self.info.component_id,
                               last_seq=last_seq, stall_timeout_s=stall_timeout_s,
                               rtl_end=rtl_end, ends_rtl=ends_rtl,
                               last_item_grace_s=landing_grace_s(mission))

    def fly_mission(self, mission: MissionPlan, *,
                    progress: Callable[[MissionProgressEvent], None] | None = None,
                    stall_timeout_s: float = 60.0, total_timeout_s: float = 3600.0,
                    on_step: Callable[[StartStep], None] | None = None,
                    arm_wait_s: float = 60.0, follow: bool = True,
                    watch: Any = None, tick: Callable[[], None] | None = None) -> list[int]:
        """:meth:`start_mission`, then follow until the mission's end (unless ``follow`` is
        false: then return once started); the seqs reached.  ``watch`` (a
        :class:`gcs_planner.link.watch.FlightWatch`) sees every message while following and
        may abort the flight (``FlightAborted``); ``tick`` is called between reads (it may
        raise to stop following: the daemon stopping)."""
        if not mission.items:
            raise LinkError("the mission is empty", endpoint=self.transport.endpoint)
        follower = self.mission_follower(mission, stall_timeout_s=stall_timeout_s)
        self.start_mission(mission, on_step=on_step, arm_wait_s=arm_wait_s)
        if not follow:
            return []
        if watch is not None:
            ends_rtl = mission_ends_rtl(mission)
            watch.expect_mode((FlightMode.MISSION, FlightMode.RTL) if ends_rtl
                              else FlightMode.MISSION)
            follower.rx.observer = watch.observe_and_check
        def each_tick() -> None:
            if watch is not None:
                watch.check()
            if tick is not None:
                tick()

        reached = follower.follow(progress, total_timeout_s=total_timeout_s, tick=each_tick)
        if watch is not None:
            watch.stop()
        return reached

    def fly_offboard(self, plan: LoadedPlan, *, rate_hz: float = 10.0, time_scale: float = 1.0,
                     max_lag_s: float = 1.0,
                     progress: Callable[[float, float], None] | None = None,
                     climb_fraction: float = 0.95, climb_timeout_s: float | None = None,
                     watch: Any = None) -> OffboardReport:
        """Stream the plan's trajectory (relative to the vehicle's home) in OFFBOARD/GUIDED.

        The first setpoint (start position at cruise altitude) is held until the vehicle has
        climbed to ``climb_fraction`` of the cruise altitude, then the trajectory runs.
        """
        self.adopt_plan(plan)
        if climb_timeout_s is None:
            climb_timeout_s = 600.0
        home = self.read_home()
        schedule = offboard_schedule(plan, home, rate_hz=rate_hz)
        streamer = OffboardStreamer(self.transport, self.info.system_id,
                                    self.info.component_id, schedule, rate_hz=rate_hz,
                                    time_scale=time_scale, max_lag_s=max_lag_s)
        alt = -float(schedule.position_ned_m[0, 2])
        radius_m = 0.0
        if self.vehicle is VehicleKind.PLANE:
            from gcs_planner.link.watch import plan_turn_radius_m

            radius_m = plan_turn_radius_m(plan)
            if radius_m > 0:
                self._choose_join_circle(streamer, plan, home, radius_m, watch)

        def observer(msg) -> None:
            streamer.observe(msg)  # the trajectory runs on the vehicle's clock
            if watch is not None:
                watch.observe_and_check(msg)

        on_fell_behind = None
        if watch is not None:
            from gcs_planner.link.watch import WatchAction, WatchEventKind

            watch.before_action = streamer.stop

            def on_fell_behind(why: str) -> None:
                watch.abort(WatchEventKind.STREAM_LAG, f"offboard stream fell behind: {why}",
                            action=WatchAction.HOLD)

        def climb() -> None:
            if watch is not None:
                watch.expect_mode(FlightMode.OFFBOARD)
            self.wait_altitude(climb_fraction * alt, timeout_s=climb_timeout_s,
                               observer=observer)
            if radius_m > 0:
                self.wait_joined(streamer, radius_m, observer=observer)

        report = fly_offboard(streamer, self.commander(), prestream_s=1.0, takeoff_alt_m=alt,
                              progress=progress, before_begin=climb,
                              wait_step=self._watch_mode(FlightMode.OFFBOARD, watch,
                                                         observer=observer),
                              on_fell_behind=on_fell_behind)
        if watch is not None:
            watch.stop()
        return report

    def _watch_mode(self, mode: FlightMode, watch: Any = None,
                    observer: Callable[[Any], None] | None = None) -> Callable[[float], None]:
        """A ``wait_step`` that reads the vehicle's heartbeats and raises :class:`LinkError` if
        it reports another mode (a failsafe), naming the last STATUSTEXT seen; with a flight
        ``watch`` every message goes through it (it may abort the flight)."""
        texts: list[str] = []

        def observe(msg) -> None:
            if msg.get_type() == "STATUSTEXT" and msg.get_srcSystem() == self.info.system_id:
                texts.append(str(msg.text))
            if observer is not None:
                observer(msg)

        rx = TargetReceiver(self.transport, self.info.system_id, self.info.component_id,
                            observer=observe)
        fw = self.firmware or Firmware.ARDUPILOT

        def step(dt_s: float) -> None:
            deadline_s = self.transport.clock.monotonic() + dt_s
            while True:
                hb = rx.wait_for(("HEARTBEAT",), deadline_s)
                if watch is not None:
                    if hb is not None:
                        watch.observe(hb)
                    watch.check()
                if hb is None:
                    return
                if not mode_matches(fw, self.vehicle, mode, hb.custom_mode):
                    why = f" ({texts[-1]})" if texts else ""
                    raise LinkError(f"the vehicle left {mode.value} mode (custom_mode "
                                    f"{hb.custom_mode}){why}", endpoint=self.transport.endpoint)

        return step

    def _choose_join_circle(self, streamer: OffboardStreamer, plan: LoadedPlan, home: GeoPoint,
                            radius_m: float, watch: Any) -> None:
        """Put a plane's climb circle on the side of the start with more room from the
        obstacles, and set the loiter radius with the matching sign (negative: CCW)."""
        import shapely

        from gcs_planner.frames import LocalFrame

        clearance = {}
        geometry = watch.geometry if watch is not None else None
        if geometry is None:
            try:
                from gcs_planner.link.watch import plan_geometry

                geometry = plan_geometry(plan)
            except Exception as exc:  # no obstacles known: clockwise, as the firmwares default
                log.info("join circle: no obstacle geometry (%s)", exc)
        for cw in (True, False):
            streamer.join_circle(radius_m, clockwise=cw)
            n, e = streamer.join_centre_ne_m()
            if geometry is None or not geometry.obstacles:
                clearance[cw] = float("inf")
                continue
            lat, lon, _ = LocalFrame(home.lat_deg, home.lon_deg).enu_to_geodetic(e, n, 0.0)
            x, y, _ = geometry.frame.geodetic_to_enu(lat, lon, 0.0)
            ring = shapely.Point(float(x), float(y)).buffer(1.15 * radius_m).exterior
            clearance[cw] = min(float(ring.distance(o)) for o in geometry.obstacles)
        cw = clearance[True] >= clearance[False]
        streamer.join_circle(radius_m, clockwise=cw)
        import math as _math

        name = "NAV_LOITER_RAD" if self.firmware is Firmware.PX4 else "WP_LOITER_RAD"
        value = float(_math.ceil(radius_m)) * (1.0 if cw else -1.0)
        self.commander().set_param(name, value)
        self.notes.append(f"climb circle {'clockwise' if cw else 'counter-clockwise'} of "
                          f"{radius_m:.0f} m ({name} {value:g}), "
                          f"{clearance[cw]:.1f} m from the nearest obstacle")
        log.info(self.notes[-1])

    def wait_joined(self, streamer: OffboardStreamer, radius_m: float, *,
                    observer: Callable[[Any], None] | None = None,
                    laps: float = 3.0) -> bool:
        """Wait until a plane circling its join circle passes the trajectory's start heading
        along it (LOCAL_POSITION_NED within ``radius_m`` / 2 of the start, course within 45°),
        so the trajectory begins where and as the plane already flies; gives up after
        ``laps`` circles of vehicle time (then the trajectory begins anyway)."""
        import math as _math

        rx = TargetReceiver(self.transport, self.info.system_id, self.info.component_id,
                            observer=observer)
        clock = self.transport.clock
        sp = streamer.setpoint_at(0.0)
        course = _math.atan2(sp.ve_m_s, sp.vn_m_s)
        lap_s = 2 * _math.pi * max(radius_m, 1.0) / max(_math.hypot(sp.vn_m_s, sp.ve_m_s), 1.0)
        t0: float | None = None
        wall_end = clock.monotonic() + 600.0
        while clock.monotonic() < wall_end:
            msg = rx.wait_for(("LOCAL_POSITION_NED",), clock.monotonic() + 1.0)
            if msg is None:
                continue
            if observer is not None:
                observer(msg)
            t = msg.time_boot_ms / 1000.0
            t0 = t if t0 is None else t0
            d = _math.hypot(msg.x - sp.north_m, msg.y - sp.east_m)
            err = abs((_math.atan2(msg.vy, msg.vx) - course + _math.pi) % (2 * _math.pi)
                      - _math.pi)
            if d <= radius_m / 2 and err <= _math.radians(45):
                return True
            if t - t0 > laps * lap_s:
                break
        log.warning("the plane did not join the trajectory's start within %.0f laps", laps)
        return False

    def wait_altitude(self, alt_rel_home_m: float, *, timeout_s: float = 600.0,
                      stall_s: float = 15.0, observer: Callable[[Any], None] | None = None
                      ) -> float:
        """Wait until GLOBAL_POSITION_INT.relative_alt reaches ``alt_rel_home_m`` (m).

        Gives up when the altitude has not risen by 1 m for ``stall_s`` or after ``timeout_s``
        (s, transport clock): progress-based, so a slow (loaded) simulator is not a failure.

        Raises
        ------
        LinkError
            Not reached.
        """
        rx = TargetReceiver(self.transport, self.info.system_id, self.info.component_id,
                            observer=observer)
        clock = self.transport.clock
        start_s = clock.monotonic()
        best, best_s = -float("inf"), start_s
        alt = float("nan")
        while True:
            now_s = clock.monotonic()
            if now_s - best_s > stall_s or now_s - start_s > timeout_s:
                break
            msg = rx.wait_for(("GLOBAL_POSITION_INT",), now_s + 1.0)
            if msg is None:
                continue
            if observer is not None:
                observer(msg)
            alt = msg.relative_alt / 1000.0
            if alt >= alt_rel_home_m:
                return alt
            if alt > best + 1.0:
                best, best_s = alt, clock.monotonic()
        raise LinkError(f"the vehicle did not climb to {alt_rel_home_m:.1f} m above home "
                        f"(last {alt:.1f} m; no progress for {stall_s:g} s or over "
                        f"{timeout_s:g} s)", endpoint=self.transport.endpoint)

