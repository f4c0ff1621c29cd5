"""Offboard streaming: SET_POSITION_TARGET_LOCAL_NED from a setpoint schedule.

The rules (PX4 offboard; ArduPilot GUIDED accepts the same message):

* setpoints start at least ``prestream_s`` (1 s) before OFFBOARD / GUIDED is requested — PX4
  refuses the mode switch otherwise;
* they keep coming at ``rate_hz`` (≥ 2 Hz; default the schedule's 10 Hz) or PX4 fails safe;
* before the trajectory starts the first setpoint is held, after it ends the last one is held,
  until :meth:`OffboardStreamer.stop`.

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
MIN_RATE_HZ = 2.0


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
    """

    def __init__(self, transport: Transport, target_system: int, target_component: int,
                 schedule: Any, *, rate_hz: float | None = None,
                 time_scale: float = 1.0) -> None:
        self.transport = transport
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.t_s, self.pos, self.vel, self.yaw = schedule_arrays(schedule)
        rate = float(rate_hz if rate_hz is not None else getattr(schedule, "rate_hz", 10.0))
        if not (math.isfinite(rate) and rate >= MIN_RATE_HZ):
            raise ConfigError(f"rate_hz: offboard needs >= {MIN_RATE_HZ:g} Hz, got {rate!r}")
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ConfigError(f"time_scale: expected > 0, got {time_scale!r}")
        self.rate_hz = rate
        self.time_scale = float(time_scale)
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

    def elapsed_s(self) -> float:
        """Schedule time since :meth:`begin` (0 before), clamped to the duration."""
        if self._t0_clock_s is None:
            return 0.0
        dt = (self.transport.clock.monotonic() - self._t0_clock_s) * self.time_scale
        return min(max(0.0, dt), self.duration_s)

    @property
    def finished(self) -> bool:
        return self.started and self.elapsed_s() >= self.duration_s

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

    def message_for(self, sp: Setpoint) -> Any:
        boot_ms = int((self.transport.clock.monotonic() - self._boot_s) * 1000) & 0xFFFFFFFF
        return self.transport.mav.set_position_target_local_ned_encode(
            boot_ms, self.target_system, self.target_component, mavlink.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POS_VEL_YAW, sp.north_m, sp.east_m, sp.down_m, sp.vn_m_s, sp.ve_m_s,
            sp.vd_m_s, 0.0, 0.0, 0.0, sp.yaw_rad, 0.0)

    def send_now(self) -> Setpoint:
        """Send the setpoint for the current schedule time."""
        sp = self.setpoint_at(self.elapsed_s())
        self.transport.send(self.message_for(sp))
        now_s = self.transport.clock.monotonic()
        self._last_send_s = now_s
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
                self.send_now()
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
) -> OffboardReport:
    """Fly ``streamer``'s schedule: stream ≥ ``prestream_s``, request OFFBOARD/GUIDED, arm,
    (ArduPilot copter: take off to ``takeoff_alt_m``), run the schedule, then HOLD and stop.

    ``commander`` is a :class:`gcs_planner.link.vehicle.VehicleCommander`; ``progress(t, T)``
    is called about twice a second with schedule time and duration.  ``before_begin`` runs
    after arming, while the first setpoint is held (e.g. wait for the climb to cruise altitude
    so the route is not cut while low).  ``wait_step(dt_s)`` waits between progress reports
    (default ``clock.sleep``); it may watch the vehicle and raise :class:`LinkError` when it
    leaves offboard (a failsafe).  The stream runs in a background thread and is stopped
    on every exit path.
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
        while not streamer.finished:
            if progress is not None:
                progress(streamer.elapsed_s(), streamer.duration_s)
            step(0.5)
        if progress is not None:
            progress(streamer.duration_s, streamer.duration_s)
        if hold_at_end:
            commander.set_mode(FlightMode.HOLD)
    finally:
        streamer.stop()
    return OffboardReport(len(streamer.send_times_s), streamer.duration_s, streamer.max_gap_s(),
                          prestreamed)
