"""Offboard setpoints: a trajectory resampled at a fixed rate, in the vehicle's local NED frame.

The schedule is what a streamer sends as SET_POSITION_TARGET_LOCAL_NED (``MAV_FRAME_LOCAL_NED``):
position relative to the vehicle's local origin (home), velocity, and yaw, all NED. The ENU →
NED conversion happens here, at the edge (``frames.enu_to_ned``, ``frames.enu_yaw_to_ned_yaw``).
Pure: no clock is read; ``t_s`` is time since the first setpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_planner.errors import ConfigError
from gcs_planner.frames import GeoPoint, LocalFrame, enu_yaw_to_ned_yaw

DEFAULT_RATE_HZ = 10.0


def _frozen(a: NDArray) -> NDArray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SetpointSchedule:
    """Time-stamped NED setpoints (arrays are read-only copies).

    Attributes
    ----------
    t_s : ndarray (M,)
        Seconds since the first setpoint, strictly increasing, starting at 0.
    position_ned_m : ndarray (M, 3)
        North, east, down of the vehicle's local frame (origin = ``origin``), metres.
        Down is ``−alt_rel_home_m``.
    velocity_ned_m_s : ndarray (M, 3)
        North, east, down velocity, m/s.
    yaw_rad : ndarray (M,)
        NED yaw (clockwise from north), radians in (−π, π].
    rate_hz : float
        Nominal sample rate (the last interval may be shorter: the final sample is the end).
    origin : GeoPoint
        The local NED origin (home) the positions are relative to.
    """

    t_s: NDArray[np.float64]
    position_ned_m: NDArray[np.float64]
    velocity_ned_m_s: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    rate_hz: float = DEFAULT_RATE_HZ
    origin: GeoPoint | None = None

    def __post_init__(self) -> None:
        for name in ("t_s", "position_ned_m", "velocity_ned_m_s", "yaw_rad"):
            value = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(value)):
                raise ConfigError(f"SetpointSchedule.{name}: contains non-finite values")
            object.__setattr__(self, name, _frozen(value))
        m = len(self.t_s)
        if self.t_s.ndim != 1 or m < 1:
            raise ConfigError(f"SetpointSchedule.t_s: expected shape (M>=1,), got {self.t_s.shape}")
        for name, shape in (("position_ned_m", (m, 3)), ("velocity_ned_m_s", (m, 3)),
                            ("yaw_rad", (m,))):
            if getattr(self, name).shape != shape:
                raise ConfigError(
                    f"SetpointSchedule.{name}: expected shape {shape}, got {getattr(self, name).shape}"
                )
        if m > 1 and not np.all(np.diff(self.t_s) > 0):
            raise ConfigError("SetpointSchedule.t_s: expected strictly increasing times")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ConfigError(f"SetpointSchedule.rate_hz: expected > 0, got {self.rate_hz!r}")
        if np.any(np.abs(self.yaw_rad) > math.pi + 1e-9):
            raise ConfigError("SetpointSchedule.yaw_rad: expected values in (-pi, pi]")

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])


def setpoints_from_arrays(
    t_s: ArrayLike,
    x_m: ArrayLike,
    y_m: ArrayLike,
    heading_rad: ArrayLike,
    speed_m_s: ArrayLike,
    *,
    alt_rel_home_m: float,
    rate_hz: float = DEFAULT_RATE_HZ,
    home_xy_m: tuple[float, float] | None = None,
    origin: GeoPoint | None = None,
) -> SetpointSchedule:
    """Resample an ENU trajectory at ``rate_hz`` into NED setpoints relative to home.

    Parameters
    ----------
    t_s, x_m, y_m, heading_rad, speed_m_s : arrays (N,)
        Trajectory samples: time (s, increasing), ENU position (m), ENU heading (rad, CCW from
        east), speed (m/s).
    alt_rel_home_m : float
        Flight altitude above home, metres (> 0).
    rate_hz : float
        Setpoint rate, Hz (default 10).
    home_xy_m : (float, float), optional
        ENU position of the vehicle's local origin (home); default the trajectory's first point.
    origin : GeoPoint, optional
        Recorded on the schedule as the geodetic position of that origin.
    """
    t = np.asarray(t_s, float)
    arrays = {"x_m": x_m, "y_m": y_m, "heading_rad": heading_rad, "speed_m_s": speed_m_s}
    if t.ndim != 1 or len(t) < 2:
        raise ConfigError(f"t_s: expected shape (N>=2,), got {t.shape}")
    vals = {}
    for name, a in arrays.items():
        arr = np.asarray(a, float)
        if arr.shape != t.shape:
            raise ConfigError(f"{name}: expected shape {t.shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{name}: contains non-finite values")
        vals[name] = arr
    if not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise ConfigError("t_s: expected finite, strictly increasing times")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"rate_hz: expected > 0, got {rate_hz!r}")
    if not (math.isfinite(alt_rel_home_m) and alt_rel_home_m > 0):
        raise ConfigError(f"alt_rel_home_m: expected > 0, got {alt_rel_home_m!r}")
    duration = float(t[-1] - t[0])
    dt = 1.0 / rate_hz
    n = int(math.floor(duration / dt + 1e-9))
    tq = np.arange(n + 1) * dt
    if duration - tq[-1] > 1e-6:
        tq = np.append(tq, duration)
    ts = t - t[0]
    x = np.interp(tq, ts, vals["x_m"])
    y = np.interp(tq, ts, vals["y_m"])
    v = np.interp(tq, ts, vals["speed_m_s"])
    heading = np.interp(tq, ts, np.unwrap(vals["heading_rad"]))
    hx, hy = (float(vals["x_m"][0]), float(vals["y_m"][0])) if home_xy_m is None else home_xy_m
    pos = np.column_stack([y - hy, x - hx, np.full_like(x, -float(alt_rel_home_m))])
    vel = np.column_stack([v * np.sin(heading), v * np.cos(heading), np.zeros_like(v)])
    return SetpointSchedule(tq, pos, vel, enu_yaw_to_ned_yaw(heading), float(rate_hz), origin)


def build_setpoints(
    trajectory,
    frame: LocalFrame,
    rate_hz: float = DEFAULT_RATE_HZ,
    *,
    alt_rel_home_m: float,
    home: GeoPoint | None = None,
) -> SetpointSchedule:
    """Setpoints from a trajectory object (``TrajectoryResult`` or anything with ``t_s``,
    ``x_m``, ``y_m``, ``heading_rad``, ``speed_m_s``).

    Parameters
    ----------
    trajectory : TrajectoryResult-like
        ENU samples in ``frame``.
    frame : LocalFrame
        The ENU frame of the trajectory.
    rate_hz : float
        Setpoint rate (default 10 Hz).
    alt_rel_home_m : float
        Flight altitude above home, metres.
    home : GeoPoint, optional
        The vehicle's local origin; default the trajectory's first point.
    """
    if home is None:
        hx, hy = float(np.asarray(trajectory.x_m)[0]), float(np.asarray(trajectory.y_m)[0])
        origin = frame.enu_to_point(hx, hy, 0.0)
    else:
        hx, hy, _ = frame.point_to_enu(home)
        origin = home
    return setpoints_from_arrays(
        trajectory.t_s, trajectory.x_m, trajectory.y_m, trajectory.heading_rad,
        trajectory.speed_m_s, alt_rel_home_m=alt_rel_home_m, rate_hz=rate_hz,
        home_xy_m=(hx, hy), origin=origin,
    )
