"""Offboard streaming: SET_POSITION_TARGET_LOCAL_NED from a setpoint schedule.

The rules (PX4 offboard; ArduPilot GUIDED accepts the same message):

* setpoints start at least ``prestream_s`` (1 s) before OFFBOARD / GUIDED is requested — PX4
  refuses the mode switch otherwise;
* they keep coming at ``rate_hz`` (≥ 2 Hz; default the schedule's 10 Hz) or PX4 fails safe;
* before the trajectory starts the first setpoint is held, after it ends the last one is held,
  until :meth:`OffboardStreamer.stop`.

Time base (why a loaded ground station once steered a plane into a building): setpoints were
indexed by the *ground station's* clock × ``time_scale``.  When the vehicle's clock ran slower
(a loaded simulator slipping its schedule) or the streaming thread stalled and resumed, the
setpoint ran ahead of the vehicle — tens of metres along the route — and the position loop
flew the chord straight at it, across the corners the trajectory goes round.  Now:

* trajectory time is the **vehicle's** monotonic clock (``time_boot_ms`` of its telemetry,
  fed through :meth:`OffboardStreamer.observe`), extrapolated on the local monotonic clock for
  at most ``max_lag_s`` between reports; without vehicle time, the local monotonic clock ×
  ``time_scale``;
* a gap in the vehicle's reports pauses the trajectory (each step of vehicle time counts at
  most ``max_lag_s``; the clock never runs backwards), so it never jumps ahead when they resume;
* when the streaming loop falls behind by more than ``max_lag_s`` of trajectory time (no
  setpoint sent for that long), the streamer stops sending the trajectory and records why (:attr:`OffboardStreamer.fell_behind`); :func:`fly_offboard`
  then tells the vehicle to hold and raises :class:`FlightAborted`.  The vehicle is never
  asked to chase a stale or jumped setpoint;
* before the trajectory starts, the first setpoint is held as a *position-only* target (a
  plane circles it at its loiter radius instead of chasing a velocity through the start).

The schedule may be the mission engineer's
:class:`gcs_planner.mission.setpoints.SetpointSchedule` (``t_s``, ``position_ned_m`` (M, 3),
``velocity_ned_m_s`` (M, 3), ``yaw_rad``) or any object with ``t_s``, ``north_m``, ``east_m``,
``down_m``, ``vn_m_s``, ``ve_m_s``, ``vd_m_s``, ``yaw_rad`` arrays.  All NED, metres, m/s, rad.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.errors import ConfigError
from gcs_planner.link.dialect import mavlink
from gcs_planner.link.transport import Transport

log = logging.getLogger(__name__)

#: Position + velocity + yaw: ignore acceleration (AX|AY|AZ) and yaw rate.
TYPE_MASK_POS_VEL_YAW = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
TYPE_MASK_POS_YAW = TYPE_MASK_POS_VEL_YAW | (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
MIN_RATE_HZ = 2.0
#: Largest lag of the stream (trajectory seconds) before the vehicle is told to hold.
DEFAULT_MAX_LAG_S = 1.0


@dataclass(frozen=True)
class Setpoint:
    """One NED setpoint: position (m), velocity (m/s), yaw (rad, clockwise from north)."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    yaw_rad: float


def schedule_arrays(schedule: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t_s (M,), position_ned_m (M,3), velocity_ned_m_s (M,3), yaw_rad (M,))`` from either
    schedule shape (see the module docstring)."""
    t = np.asarray(schedule.t_s, float)
    if hasattr(schedule, "position_ned_m"):
        pos = np.asarray(schedule.position_ned_m, float)
        vel = np.asarray(schedule.velocity_ned_m_s, float)
    else:
        pos = np.column_stack([schedule.north_m, schedule.east_m, schedule.down_m]).astype(float)
        vel = np.column_stack([schedule.vn_m_s, schedule.ve_m_s, schedule.vd_m_s]).astype(float)
    yaw = np.asarray(schedule.yaw_rad, float)
    m = len(t)
    if m < 1 or pos.shape != (m, 3) or vel.shape != (m, 3) or yaw.shape != (m,):
        raise ConfigError(
            f"schedule: inconsistent shapes t {t.shape}, position {pos.shape}, "
            f"velocity {vel.shape}, yaw {yaw.shape}")
    if m > 1 and not np.all(np.diff(t) > 0):
        raise ConfigError("schedule.t_s: expected strictly increasing times")
    return t - t[0], pos, vel, yaw


class OffboardStreamer:
    """Streams a schedule as SET_POSITION_TARGET_LOCAL_NED to one vehicle.

    Parameters
    ----------
    transport : Transport
    target_system, target_component : int
    schedule : SetpointSchedule-like
    rate_hz : float, optional
        Send rate in schedule time (default the schedule's ``rate_hz`` or 10 Hz; ≥ 2 Hz).
    time_scale : float
        Schedule seconds per clock second (a SITL running ``--speedup N`` wants N).
    max_lag_s : float
        Stream lag (trajectory seconds) beyond which the trajectory stops (module docstring).
    """

    def __init__(self, transport: Transport, target_system: int, target_component: int,
                 schedule: Any, *, rate_hz: float | None = None,
                 time_scale: float = 1.0, max_lag_s: float = DEFAULT_MAX_LAG_S) -> None:
        self.transport = transport
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.t_s, self.pos, self.vel, self.yaw = schedule_arrays(schedule)
        rate = float(rate_hz if rate_hz is not None else getattr(schedule, "rate_hz", 10.0))
        if not (math.isfinite(rate) and rate >= MIN_RATE_HZ):
            raise ConfigError(f"rate_hz: offboard needs >= {MIN_RATE_HZ:g} Hz, got {rate!r}")
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ConfigError(f"time_scale: expected > 0, got {time_scale!r}")
        if not (math.isfinite(max_lag_s) and max_lag_s > 0):
            raise ConfigError(f"max_lag_s: expected > 0, got {max_lag_s!r}")
        self.rate_hz = rate
        self.time_scale = float(time_scale)
        self.max_lag_s = float(max_lag_s)
        self._lock = threading.Lock()
        self._vehicle_s: float | None = None  # last vehicle time (s since its boot)
        self._vehicle_rx_s = 0.0  # local monotonic time it was received
        self._traj_acc_s = 0.0  # vehicle time accumulated with gaps capped at max_lag_s
        self._traj_out_s = -math.inf  # last trajectory clock handed out (never decreases)
        self._t0_traj_s: float | None = None  # trajectory clock at begin()
        self._last_traj_s: float | None = None  # trajectory clock at the last send
        #: why the stream stopped following the trajectory (``None`` while it keeps up).
        self.fell_behind: str | None = None
        #: largest lag seen (trajectory seconds), for the report.
        self.max_lag_seen_s = 0.0
        self._hold_offset_ne_m = (0.0, 0.0)
        self.period_s = 1.0 / (rate * self.time_scale)  # clock seconds between sends
        self._t0_clock_s: float | None = None
        self._last_send_s: float | None = None
        self._boot_s = transport.clock.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: clock times (s) of every setpoint sent, for rate checks.
        self.send_times_s: list[float] = []

    @property
    def duration_s(self) -> float:
        """Schedule duration (schedule seconds)."""
        return float(self.t_s[-1])

    @property
    def started(self) -> bool:
        return self._t0_clock_s is not None

    def join_circle(self, radius_m: float, *, clockwise: bool = True) -> None:
        """Before :meth:`begin`, hold the centre of the circle of ``radius_m`` that passes
        through the start along the trajectory's first course (a plane circles it and meets
        the trajectory heading its way), not the start itself; ``clockwise`` puts the centre
        to the right of the course (the vehicle's loiter direction must match)."""
        sp = self.setpoint_at(0.0)
        speed = math.hypot(sp.vn_m_s, sp.ve_m_s)
        if speed < 1e-6 or radius_m <= 0:
            return
        tn, te = sp.vn_m_s / speed, sp.ve_m_s / speed
        side = 1.0 if clockwise else -1.0
        self._hold_offset_ne_m = (-te * radius_m * side, tn * radius_m * side)

    def join_centre_ne_m(self) -> tuple[float, float]:
        """The held point before :meth:`begin` (NED north, east about home), metres."""
        sp = self.setpoint_at(0.0)
        return sp.north_m + self._hold_offset_ne_m[0], sp.east_m + self._hold_offset_ne_m[1]

    def observe(self, msg: Any) -> None:
        """Take the vehicle's time from its telemetry (any message with ``time_boot_ms``).

        The trajectory clock advances by the vehicle's time steps, each counted at most
        ``max_lag_s``: a gap in the vehicle's reports pauses the trajectory instead of making
        it jump ahead when the reports resume."""
        if msg is None or msg.get_srcSystem() != self.target_system:
            return
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is None:
            return
        t = boot_ms / 1000.0
        with self._lock:
            if self._vehicle_s is None:
                self._vehicle_s, self._traj_acc_s = t, 0.0
            elif t > self._vehicle_s:
                self._traj_acc_s += min(t - self._vehicle_s, self.max_lag_s)
                self._vehicle_s = t
            else:
                return
            self._vehicle_rx_s = self.transport.clock.monotonic()

    def trajectory_clock_s(self) -> tuple[float, float]:
        """``(now, staleness)`` of the trajectory clock (seconds of vehicle time): the
        vehicle's accumulated time plus the local time since its last report × ``time_scale``
        (at most ``max_lag_s``), never decreasing; ``staleness`` is how long (trajectory
        seconds) no vehicle time came.  Without vehicle time: the local monotonic clock ×
        ``time_scale``, staleness 0."""
        now = self.transport.clock.monotonic()
        with self._lock:
            if self._vehicle_s is None:
                return now * self.time_scale, 0.0
            since = (now - self._vehicle_rx_s) * self.time_scale
            value = max(self._traj_out_s, self._traj_acc_s + min(since, self.max_lag_s))
            self._traj_out_s = value
            return value, since

    def _reported_clock_s(self) -> float:
        """Vehicle time as reported (no extrapolation); the local clock × scale without it."""
        with self._lock:
            if self._vehicle_s is not None:
                return self._traj_acc_s
        return self.transport.clock.monotonic() * self.time_scale

    def elapsed_s(self) -> float:
        """Schedule time since :meth:`begin` (0 before), clamped to the duration."""
        if self._t0_traj_s is None:
            return 0.0
        dt = self.trajectory_clock_s()[0] - self._t0_traj_s
        return min(max(0.0, dt), self.duration_s)

    @property
    def finished(self) -> bool:
        return self.started and (self.fell_behind is not None
                                 or self.elapsed_s() >= self.duration_s)

    def setpoint_at(self, t_s: float) -> Setpoint:
        """The setpoint at schedule time ``t_s`` (linear in position/velocity, nearest yaw)."""
        t = min(max(0.0, float(t_s)), self.duration_s)
        i = int(np.searchsorted(self.t_s, t, side="right") - 1)
        i = min(max(i, 0), len(self.t_s) - 1)
        if i + 1 < len(self.t_s):
            w = (t - self.t_s[i]) / (self.t_s[i + 1] - self.t_s[i])
            p = self.pos[i] + w * (self.pos[i + 1] - self.pos[i])
            v = self.vel[i] + w * (self.vel[i + 1] - self.vel[i])
            yaw = self.yaw[i + 1] if w >= 0.5 else self.yaw[i]
        else:
            p, v, yaw = self.pos[i], self.vel[i], self.yaw[i]
        return Setpoint(t, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
                        float(v[2]), float(yaw))

    def message_for(self, sp: Setpoint, *, position_only: bool = False) -> Any:
        boot_ms = int((self.transport.clock.monotonic() - self._boot_s) * 1000) & 0xFFFFFFFF
        return self.transport.mav.set_position_target_local_ned_encode(
            boot_ms, self.target_system, self.target_component, mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POS_YAW if position_only else TYPE_MASK_POS_VEL_YAW, sp.north_m,
            sp.east_m, sp.down_m, sp.vn_m_s, sp.ve_m_s, sp.vd_m_s, 0.0, 0.0, 0.0, sp.yaw_rad, 0.0)

    def _check_lag(self) -> None:
        """Stop following the trajectory when the stream fell behind (module docstring)."""
        if self._t0_traj_s is None or self.fell_behind is not None:
            return
        gap = 0.0
        if self._last_traj_s is not None:  # in vehicle time: a paused (lockstep) sim is no lag
            gap = self._reported_clock_s() - self._last_traj_s
        self.max_lag_seen_s = max(self.max_lag_seen_s, gap)
        if gap > self.max_lag_s:
            self.fell_behind = (f"the streaming loop sent nothing for {gap:.2f} s of "
                                f"trajectory time (bound {self.max_lag_s:g} s) at t = "
                                f"{self.elapsed_s():.1f} s")
            log.warning("offboard stream fell behind: %s", self.fell_behind)

    def send_now(self) -> Setpoint | None:
        """Send the setpoint for the current schedule time (position-only before
        :meth:`begin`); nothing once the stream fell behind."""
        self._check_lag()
        if self.fell_behind is not None:
            return None
        sp = self.setpoint_at(self.elapsed_s())
        if not self.started and self._hold_offset_ne_m != (0.0, 0.0):
            dn, de = self._hold_offset_ne_m
            sp = Setpoint(sp.t_s, sp.north_m + dn, sp.east_m + de, sp.down_m, sp.vn_m_s,
                          sp.ve_m_s, sp.vd_m_s, sp.yaw_rad)
        self.transport.send(self.message_for(sp, position_only=not self.started))
        now_s = self.transport.clock.monotonic()
        self._last_send_s = now_s
        if self.started:
            self._last_traj_s = self._reported_clock_s()
        self.send_times_s.append(now_s)
        return sp

    def tick(self) -> bool:
        """Send a setpoint if one is due on the transport clock (for single-threaded loops)."""
        now_s = self.transport.clock.monotonic()
        if self._last_send_s is not None and now_s - self._last_send_s < self.period_s - 1e-9:
            return False
        self.send_now()
        return True

    def begin(self) -> None:
        """Start the trajectory (schedule time 0 is now); until then the first setpoint holds."""
        self._t0_clock_s = self.transport.clock.monotonic()
        self._t0_traj_s = self.trajectory_clock_s()[0]

    def start(self) -> OffboardStreamer:
        """Stream from a background thread (real-time links)."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="offboard-setpoints",
                                            daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        from gcs_planner.errors import LinkError

        while not self._stop.is_set():
            try:
                if self.send_now() is None:
                    return  # fell behind: the flight loop commands the hold
            except LinkError as exc:
                log.warning("offboard stream stopped: %s", exc)
                return
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        """Stop streaming (joins the thread)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def max_gap_s(self) -> float:
        """Largest clock interval between consecutive setpoints sent (s)."""
        times = self.send_times_s
        return max((b - a for a, b in zip(times, times[1:], strict=False)), default=0.0)

    def __enter__(self) -> OffboardStreamer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass(frozen=True)
class OffboardReport:
    """What an offboard flight did: setpoints sent, schedule duration, largest send gap."""

    setpoints_sent: int
    duration_s: float
    max_gap_s: float
    prestream_s: float


def fly_offboard(
    streamer: OffboardStreamer,
    commander: Any,
    *,
    prestream_s: float = 1.0,
    takeoff_alt_m: float | None = None,
    progress: Callable[[float, float], None] | None = None,
    hold_at_end: bool = True,
    before_begin: Callable[[], None] | None = None,
    wait_step: Callable[[float], None] | None = None,
    on_fell_behind: Callable[[str], None] | None = None,
) -> OffboardReport:
    """Fly ``streamer``'s schedule: stream ≥ ``prestream_s``, request OFFBOARD/GUIDED, arm,
    (ArduPilot copter: take off to ``takeoff_alt_m``), run the schedule, then HOLD and stop.

    ``commander`` is a :class:`gcs_planner.link.vehicle.VehicleCommander`; ``progress(t, T)``
    is called about twice a second with schedule time and duration.  ``before_begin`` runs
    after arming, while the first setpoint is held (e.g. wait for the climb to cruise altitude
    so the route is not cut while low).  ``wait_step(dt_s)`` waits between progress reports
    (default ``clock.sleep``); it may watch the vehicle and raise :class:`LinkError` when it
    leaves offboard (a failsafe).  The stream runs in a background thread and is stopped
    on every exit path.  When the stream falls behind (:attr:`OffboardStreamer.fell_behind`)
    ``on_fell_behind(reason)`` is called (default: command HOLD) and :class:`FlightAborted`
    is raised.
    """
    from gcs_planner.link.vehicle import FlightMode
    from gcs_planner.mission.items import Firmware, VehicleKind

    if prestream_s < 1.0:
        raise ConfigError(f"prestream_s: offboard needs >= 1 s of setpoints first, got {prestream_s}")
    clock = streamer.transport.clock
    streamer.start()
    try:
        t_start = clock.monotonic()
        clock.sleep(prestream_s)
        prestreamed = clock.monotonic() - t_start
        commander.set_mode(FlightMode.OFFBOARD)
        commander.arm()
        if (takeoff_alt_m is not None and commander.firmware is Firmware.ARDUPILOT
                and commander.vehicle is VehicleKind.COPTER):
            commander.takeoff(takeoff_alt_m)
        if before_begin is not None:
            before_begin()
        streamer.begin()
        step = wait_step or clock.sleep
        # look at the stream at least every max_lag_s of trajectory time
        dt = min(0.5, streamer.max_lag_s / streamer.time_scale)
        next_report = clock.monotonic()
        while not streamer.finished:
            if progress is not None and clock.monotonic() >= next_report:
                progress(streamer.elapsed_s(), streamer.duration_s)
                next_report = clock.monotonic() + 0.5
            step(dt)
        if streamer.fell_behind is not None:
            _hold_after_lag(streamer, commander, on_fell_behind)
        if progress is not None:
            progress(streamer.duration_s, streamer.duration_s)
        if hold_at_end:
            commander.set_mode(FlightMode.HOLD)
    finally:
        streamer.stop()
    return OffboardReport(len(streamer.send_times_s), streamer.duration_s, streamer.max_gap_s(),
                          prestreamed)


def _hold_after_lag(streamer: OffboardStreamer, commander: Any,
                    on_fell_behind: Callable[[str], None] | None) -> None:
    from gcs_planner.errors import FlightAborted
    from gcs_planner.link.vehicle import FlightMode

    why = streamer.fell_behind or "fell behind"
    streamer.stop()
    if on_fell_behind is not None:
        on_fell_behind(why)  # may raise FlightAborted itself (the flight watch does)
        raise FlightAborted(f"offboard stream fell behind: {why}; hold commanded",
                            action="hold")
    try:
        commander.set_mode(FlightMode.HOLD)
        outcome = "hold commanded (acknowledged)"
    except Exception as exc:  # report, never mask the abort
        outcome = f"hold commanded, not acknowledged: {exc}"
    raise FlightAborted(f"offboard stream fell behind: {why}; {outcome}", action="hold")
