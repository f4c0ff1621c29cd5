"""Planned versus flown: a recorded track compared with a plan directory's trajectory (pure).

The planned trajectory (the plan bundle's samples in its local ENU frame), its origin and its
obstacles and corridor (the bundle's geometry) are compared with a :class:`FlownTrack` (WGS84 samples): the
flown positions are projected into the plan's ENU frame, and for the part of the flight that
runs along the route (see :func:`compare_track`) we report the cross-track error to the planned
path, the minimum horizontal distance to any obstacle footprint, corridor exits, and time and
speed against the plan.

Everything here takes its inputs as arguments; :func:`load_planned_route` reads a plan directory
through :func:`gcs_planner.plan.read_bundle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon

from gcs_planner.errors import ConfigError, PlanFileError
from gcs_planner.frames import LocalFrame

_TRACK_FIELDS = ("t_s", "lat_deg", "lon_deg", "alt_amsl_m", "alt_rel_home_m",
                 "v_east_m_s", "v_north_m_s", "v_up_m_s")


@dataclass(frozen=True, eq=False)
class FlownTrack:
    """Positions of one vehicle over time (GLOBAL_POSITION_INT, DataFlash POS, ULog).

    Parameters
    ----------
    system, component : int
        MAVLink ids of the vehicle (0/0 for onboard logs).
    t_s : ndarray
        Seconds from the log start.
    lat_deg, lon_deg : ndarray
        WGS84 degrees.
    alt_amsl_m, alt_rel_home_m : ndarray
        Altitude above mean sea level / above home, metres (NaN where unknown).
    v_east_m_s, v_north_m_s, v_up_m_s : ndarray
        Velocity, ENU, m/s (NaN where unknown).
    source : str
        Which record the samples came from (``"GLOBAL_POSITION_INT"``, ``"POS"``, ...).
    """

    system: int
    component: int
    t_s: NDArray[np.float64]
    lat_deg: NDArray[np.float64]
    lon_deg: NDArray[np.float64]
    alt_amsl_m: NDArray[np.float64]
    alt_rel_home_m: NDArray[np.float64]
    v_east_m_s: NDArray[np.float64]
    v_north_m_s: NDArray[np.float64]
    v_up_m_s: NDArray[np.float64]
    source: str = "GLOBAL_POSITION_INT"

    def __post_init__(self) -> None:
        n = None
        for name in _TRACK_FIELDS:
            arr = np.array(getattr(self, name), dtype=float).reshape(-1)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
            if n is None:
                n = arr.size
            elif arr.size != n:
                raise ConfigError(f"FlownTrack.{name}: length {arr.size}, expected {n} (as t_s)")

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    @classmethod
    def from_rows(cls, system: int, component: int, rows, source: str) -> FlownTrack:
        """From rows ``(t_s, lat_deg, lon_deg, alt_amsl_m, alt_rel_home_m, ve, vn, vu)``."""
        arr = np.asarray(rows, dtype=float).reshape(-1, len(_TRACK_FIELDS))
        return cls(system, component, *(arr[:, i] for i in range(len(_TRACK_FIELDS))),
                   source=source)

    def to_json(self, *, include_samples: bool = False) -> dict:
        """JSON-ready dict; with ``include_samples`` every sample (arrays by field)."""
        out: dict = {"system": self.system, "component": self.component, "source": self.source,
                     "samples": len(self), "duration_s": self.duration_s}
        if len(self):
            for key, i in (("first", 0), ("last", -1)):
                out[key] = {"t_s": float(self.t_s[i]), "lat_deg": float(self.lat_deg[i]),
                            "lon_deg": float(self.lon_deg[i])}
        if include_samples:
            for name in _TRACK_FIELDS:
                out[name] = [None if not math.isfinite(v) else round(float(v), 7)
                             for v in getattr(self, name)]
        return out


@runtime_checkable
class HasTrack(Protocol):
    """Anything that can give its main flown track (``LogReport`` does)."""

    def main_track(self) -> FlownTrack | None: ...


@dataclass(frozen=True, eq=False)
class PlannedRoute:
    """The planned trajectory and its surroundings, in the plan's local ENU frame (metres).

    Parameters
    ----------
    origin_lat_deg, origin_lon_deg : float
        Origin of the plan's ENU frame.
    t_s, x_m, y_m : ndarray
        Planned samples (seconds from the start; ENU metres).
    obstacles : tuple of Polygon
        Obstacle footprints (ENU metres).
    corridor : tuple of Polygon
        Search-corridor triangles (ENU metres); may be empty.
    clearance_m : float or None
        The planned clearance (the seed's radius), metres.
    """

    origin_lat_deg: float
    origin_lon_deg: float
    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    obstacles: tuple[Polygon, ...] = ()
    corridor: tuple[Polygon, ...] = ()
    clearance_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("t_s", "x_m", "y_m"):
            arr = np.array(getattr(self, name), dtype=float).reshape(-1)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not self.t_s.size == self.x_m.size == self.y_m.size:
            raise ConfigError("PlannedRoute: t_s, x_m and y_m must have the same length")
        if self.t_s.size < 2:
            raise ConfigError(f"PlannedRoute.t_s: need at least 2 samples, got {self.t_s.size}")
        if not np.all(np.isfinite(self.x_m)) or not np.all(np.isfinite(self.y_m)):
            raise ConfigError("PlannedRoute.x_m/y_m: must be finite")
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "corridor", tuple(self.corridor))

    @property
    def frame(self) -> LocalFrame:
        return LocalFrame(self.origin_lat_deg, self.origin_lon_deg)

    @property
    def line(self) -> LineString:
        return LineString(np.column_stack([self.x_m, self.y_m]))

    @property
    def length_m(self) -> float:
        return float(self.line.length)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


def planned_route_of(bundle, *, source: str = "plan") -> PlannedRoute:
    """The :class:`PlannedRoute` of a :class:`~gcs_planner.plan.PlanBundle`: its frame, its
    trajectory samples, its obstacles and corridor (from the bundle's geometry) and its seed's
    clearance radius.

    Raises
    ------
    PlanFileError
        The bundle has no frame or no trajectory samples (names ``source``).
    """
    if bundle.frame is None:
        raise PlanFileError("the plan has no origin (needs origin.lat_deg and origin.lon_deg)",
                            path=source)
    traj = bundle.trajectory
    if traj is None:
        raise PlanFileError("the plan has no trajectory samples", path=source)
    g = bundle.geometry
    obstacles = tuple(g.obstacles) if g is not None else ()
    corridor = tuple(Polygon(np.asarray(t, float)) for t in g.corridor) if g is not None else ()
    clearance = bundle.seed.radius_m if bundle.seed is not None else None
    try:
        return PlannedRoute(bundle.frame.origin_lat_deg, bundle.frame.origin_lon_deg,
                            traj.t_s, traj.x_m, traj.y_m, obstacles, corridor, clearance)
    except ConfigError as exc:
        raise PlanFileError(f"trajectory: {exc}", path=source) from None


def load_planned_route(plan_dir: str | Path) -> PlannedRoute:
    """The :class:`PlannedRoute` of a plan directory (read with
    :func:`gcs_planner.plan.read_bundle`)."""
    from gcs_planner.plan import read_bundle

    return planned_route_of(read_bundle(plan_dir, mission=False), source=str(plan_dir))


@dataclass(frozen=True)
class CorridorExit:
    """A stretch of the flight outside the planned corridor (seconds from log start, metres)."""

    start_s: float
    end_s: float
    max_distance_m: float


@dataclass(frozen=True, eq=False)
class ConformanceReport:
    """Planned versus flown, over the part of the flight that runs along the route.

    Distances are horizontal, metres, in the plan's ENU frame; times are seconds from the log
    start (``window_*``) or durations. ``None`` means "not available" (no obstacles in the plan,
    no corridor, ...).
    """

    samples_used: int
    window_start_s: float
    window_end_s: float
    reached_goal: bool
    start_distance_m: float
    goal_distance_m: float
    cross_track_max_m: float
    cross_track_mean_m: float
    cross_track_rms_m: float
    cross_track_p95_m: float
    cross_track_max_at_s: float
    min_obstacle_distance_m: float | None
    min_obstacle_distance_at_s: float | None
    samples_inside_obstacles: int
    planned_clearance_m: float | None
    clearance_violation_m: float | None
    corridor_exits: tuple[CorridorExit, ...]
    corridor_inside_fraction: float | None
    planned_duration_s: float
    flown_duration_s: float
    planned_length_m: float
    flown_length_m: float
    planned_mean_speed_m_s: float
    flown_mean_speed_m_s: float
    flown_max_speed_m_s: float
    # along-route profiles for figures (not compared)
    t_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    x_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    y_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    along_track_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    cross_track_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def duration_ratio(self) -> float:
        """Flown over planned duration."""
        return self.flown_duration_s / self.planned_duration_s if self.planned_duration_s else \
            math.nan

    def to_json(self) -> dict:
        """JSON-ready summary (SI, unit in every key)."""
        def f(v):
            return None if v is None or not math.isfinite(v) else round(float(v), 4)

        return {
            "samples_used": self.samples_used,
            "window_start_s": f(self.window_start_s), "window_end_s": f(self.window_end_s),
            "reached_goal": self.reached_goal,
            "start_distance_m": f(self.start_distance_m),
            "goal_distance_m": f(self.goal_distance_m),
            "cross_track_m": {"max": f(self.cross_track_max_m), "mean": f(self.cross_track_mean_m),
                              "rms": f(self.cross_track_rms_m), "p95": f(self.cross_track_p95_m),
                              "max_at_s": f(self.cross_track_max_at_s)},
            "min_obstacle_distance_m": f(self.min_obstacle_distance_m),
            "min_obstacle_distance_at_s": f(self.min_obstacle_distance_at_s),
            "samples_inside_obstacles": self.samples_inside_obstacles,
            "planned_clearance_m": f(self.planned_clearance_m),
            "clearance_violation_m": f(self.clearance_violation_m),
            "corridor_exits": [{"start_s": f(e.start_s), "end_s": f(e.end_s),
                                "max_distance_m": f(e.max_distance_m)}
                               for e in self.corridor_exits],
            "corridor_inside_fraction": f(self.corridor_inside_fraction),
            "planned_duration_s": f(self.planned_duration_s),
            "flown_duration_s": f(self.flown_duration_s),
            "duration_ratio": f(self.duration_ratio),
            "planned_length_m": f(self.planned_length_m),
            "flown_length_m": f(self.flown_length_m),
            "planned_mean_speed_m_s": f(self.planned_mean_speed_m_s),
            "flown_mean_speed_m_s": f(self.flown_mean_speed_m_s),
            "flown_max_speed_m_s": f(self.flown_max_speed_m_s),
        }


def _route_window(s_m: NDArray, d_start: NDArray, d_goal: NDArray, length_m: float,
                  gate_m: float) -> tuple[int, int, bool]:
    """Indices [i0, i1] of the flight along the route, and whether the goal was reached.

    The window ends at the first sample within ``gate_m`` of the goal and at least
    ``length_m - gate_m`` along the route (then on while the distance to the goal still
    shrinks), or at the last sample; it starts at the last sample within ``gate_m`` of the start
    before that (then back while the distance to the start still shrinks), or at the sample
    nearest the start.
    """
    n = s_m.size
    near_goal = np.flatnonzero((d_goal <= gate_m) & (s_m >= length_m - gate_m))
    reached = near_goal.size > 0
    i1 = int(near_goal[0]) if reached else n - 1
    near_start = np.flatnonzero(d_start[: i1 + 1] <= gate_m)
    i0 = int(near_start[-1]) if near_start.size else int(np.argmin(d_start[: i1 + 1]))
    while i0 > 0 and d_start[i0 - 1] < d_start[i0]:  # back to the closest approach to start
        i0 -= 1
    if reached:
        while i1 + 1 < n and d_goal[i1 + 1] < d_goal[i1]:  # on to the closest approach to goal
            i1 += 1
    if i0 >= i1:  # never left the start: use everything up to i1
        i0 = 0
    return i0, i1, reached


def compare_track(route: PlannedRoute, track: FlownTrack, *, gate_m: float | None = None,
                  corridor_tolerance_m: float = 0.5) -> ConformanceReport:
    """Compare a flown track with a planned route.

    Parameters
    ----------
    route : PlannedRoute
    track : FlownTrack
        Must share the plan's area (positions are projected into the plan's ENU frame).
    gate_m : float, optional
        Radius around the planned start and goal that opens and closes the along-route
        window, metres. Default: max(10 m, 2 x clearance, 2 % of the route length).
    corridor_tolerance_m : float
        Distance outside the corridor polygons still counted as inside, metres.

    Raises
    ------
    ConfigError
        When the track has fewer than two samples.
    """
    if len(track) < 2:
        raise ConfigError(f"compare_track: the flown track has {len(track)} samples; need >= 2")
    frame = route.frame
    x, y, _ = frame.geodetic_to_enu(track.lat_deg, track.lon_deg, 0.0)
    x, y = np.asarray(x, float), np.asarray(y, float)
    line = route.line
    length = float(line.length)
    if gate_m is None:
        gate_m = max(10.0, 2.0 * (route.clearance_m or 0.0), 0.02 * length)
    pts = shapely.points(x, y)
    s_all = np.asarray(shapely.line_locate_point(line, pts), float)
    start = np.array([route.x_m[0], route.y_m[0]])
    goal = np.array([route.x_m[-1], route.y_m[-1]])
    d_start = np.hypot(x - start[0], y - start[1])
    d_goal = np.hypot(x - goal[0], y - goal[1])
    i0, i1, reached = _route_window(s_all, d_start, d_goal, length, gate_m)
    sl = slice(i0, i1 + 1)
    t_w, x_w, y_w, p_w = track.t_s[sl], x[sl], y[sl], pts[sl]
    xte = np.asarray(shapely.distance(line, p_w), float)
    imax = int(np.argmax(xte))

    min_obs = min_obs_t = violation = None
    inside = 0
    if route.obstacles:
        union = shapely.union_all(route.obstacles)
        d_obs = np.asarray(shapely.distance(union, p_w), float)
        inside = int(np.count_nonzero(d_obs <= 0.0))
        j = int(np.argmin(d_obs))
        min_obs, min_obs_t = float(d_obs[j]), float(t_w[j])
        if route.clearance_m is not None:
            violation = max(0.0, route.clearance_m - min_obs)

    exits: list[CorridorExit] = []
    inside_frac = None
    if route.corridor:
        corr = shapely.union_all([shapely.buffer(p, 1e-6) for p in route.corridor])
        d_corr = np.asarray(shapely.distance(corr, p_w), float)
        out = d_corr > corridor_tolerance_m
        inside_frac = float(1.0 - np.count_nonzero(out) / out.size)
        k = 0
        while k < out.size:
            if out[k]:
                e = k
                while e + 1 < out.size and out[e + 1]:
                    e += 1
                exits.append(CorridorExit(float(t_w[k]), float(t_w[e]),
                                          float(np.max(d_corr[k:e + 1]))))
                k = e + 1
            else:
                k += 1

    seg = np.hypot(np.diff(x_w), np.diff(y_w))
    flown_len = float(np.sum(seg))
    flown_dur = float(t_w[-1] - t_w[0])
    dt = np.diff(t_w)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(dt > 0, seg / np.where(dt > 0, dt, 1.0), np.nan)
    vmax = float(np.nanmax(v)) if np.any(np.isfinite(v)) else math.nan
    return ConformanceReport(
        samples_used=int(t_w.size),
        window_start_s=float(t_w[0]), window_end_s=float(t_w[-1]),
        reached_goal=bool(reached),
        start_distance_m=float(d_start[i0]), goal_distance_m=float(np.min(d_goal[sl])),
        cross_track_max_m=float(xte[imax]), cross_track_mean_m=float(np.mean(xte)),
        cross_track_rms_m=float(np.sqrt(np.mean(xte**2))),
        cross_track_p95_m=float(np.percentile(xte, 95)), cross_track_max_at_s=float(t_w[imax]),
        min_obstacle_distance_m=min_obs, min_obstacle_distance_at_s=min_obs_t,
        samples_inside_obstacles=inside, planned_clearance_m=route.clearance_m,
        clearance_violation_m=violation,
        corridor_exits=tuple(exits), corridor_inside_fraction=inside_frac,
        planned_duration_s=route.duration_s, flown_duration_s=flown_dur,
        planned_length_m=length, flown_length_m=flown_len,
        planned_mean_speed_m_s=length / route.duration_s if route.duration_s > 0 else math.nan,
        flown_mean_speed_m_s=flown_len / flown_dur if flown_dur > 0 else math.nan,
        flown_max_speed_m_s=vmax,
        t_s=np.asarray(t_w, float), x_m=x_w, y_m=y_w, along_track_m=s_all[sl], cross_track_m=xte,
    )


def compare_flight(plan: str | Path | PlannedRoute, flight: HasTrack | FlownTrack,
                   **options) -> ConformanceReport:
    """Planned versus flown in one call: ``compare_flight(plan_dir, read_log(tlog))``.

    Parameters
    ----------
    plan : path or PlannedRoute
        A ``plan --out`` directory, or an already loaded route.
    flight : LogReport (anything with ``main_track()``) or FlownTrack
    **options
        Passed to :func:`compare_track` (``gate_m``, ``corridor_tolerance_m``).

    Raises
    ------
    PlanFileError
        When the plan directory cannot be read.
    InputError
        When the flight has no track.
    """
    from gcs_planner.errors import InputError

    route = plan if isinstance(plan, PlannedRoute) else load_planned_route(plan)
    track = flight if isinstance(flight, FlownTrack) else flight.main_track()
    if track is None or len(track) < 2:
        raise InputError("compare_flight: the log has no flown track (no GLOBAL_POSITION_INT)")
    return compare_track(route, track, **options)
