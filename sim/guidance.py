"""Guidance laws: path following with turn anticipation, loiter circles, point holds, velocity.

Everything is planar ENU (x east, y north, metres; headings CCW from east, radians).  Each law
returns the commanded heading rate and speed for :func:`sim.dynamics.step`; the altitude target is
set by the caller.

Path following is a lookahead law on the current geometric element (a straight leg, or the entry
arc that joins the previous leg to this one)::

    θ_d = θ_path − atan(e / L),   ω_cmd = ω_ff + k (θ_d − θ)

with e the signed cross-track error, L = 4 v / k (critical damping of the linearised loop) and
ω_ff = ±v / R on arcs.  Turns are anticipated: a leg towards waypoint P that continues to the next
waypoint starts its fillet arc of radius R = v / (0.95 ω_max) at the tangent distance
R tan(|Δ|/2) before P (plus half the heading-rate ramp), so the flown path is the Dubins-like
"legs joined by min-radius arcs" shape the planner assumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.dynamics import VehicleProfile, VehicleState

HEADING_GAIN_1_S = 1.2       # k in ω_cmd = ω_ff + k (θ_d − θ)
MIN_LOOKAHEAD_M = 3.0
TURN_RATE_MARGIN = 0.95      # fly fillets at 95 % of the turn-rate limit (authority to correct)
COPTER_CORNER_MISS_FRACTION = 0.5  # copter slows so a fillet passes within this × acc radius
BRAKE_FRACTION = 0.7         # plan decelerations at 70 % of accel_max


def wrap(angle_rad: float) -> float:
    """Wrap an angle to (-π, π]."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass(frozen=True)
class Arc:
    """A fillet arc: centre, radius, direction (+1 counter-clockwise, −1 clockwise)."""

    cx_m: float
    cy_m: float
    radius_m: float
    direction: int


@dataclass(frozen=True)
class Leg:
    """A straight leg from ``start`` to ``end`` with an optional entry arc and turn look-ahead.

    ``next_xy`` is the waypoint after ``end`` (used to anticipate the turn at ``end``);
    ``stop_at_end`` makes a hovering vehicle brake to rest at ``end``.
    """

    start_x_m: float
    start_y_m: float
    end_x_m: float
    end_y_m: float
    next_xy: tuple[float, float] | None = None
    entry_arc: Arc | None = None
    entry_tangent_m: float = 0.0
    stop_at_end: bool = False


@dataclass(frozen=True)
class Steer:
    """Guidance output: heading-rate and speed commands, and the progress flags."""

    heading_rate_rad_s: float
    speed_m_s: float
    reached: bool = False          # the leg's end waypoint counts as reached
    turn_started: bool = False     # reached by starting the fillet towards next_xy


def _lookahead_m(speed_m_s: float) -> float:
    return max(MIN_LOOKAHEAD_M, 4.0 * speed_m_s / HEADING_GAIN_1_S)


def _heading_rate(theta_d: float, state: VehicleState, ff: float,
                  heading_accel_rad_s2: float) -> float:
    """Feedback on heading error, capped so the rate can still be unwound within the
    heading-acceleration limit (ω ≤ √(2 α' |Δθ|), the time-optimal profile) — no overshoot."""
    err = wrap(theta_d - state.heading_rad)
    fb = HEADING_GAIN_1_S * err
    cap = math.sqrt(2.0 * BRAKE_FRACTION * heading_accel_rad_s2 * abs(err))
    if abs(fb) > cap:
        fb = math.copysign(cap, err)
    return ff + fb


def _turn_in_place(speed_m_s: float, theta_d: float, state: VehicleState,
                   profile: VehicleProfile) -> float:
    """A hovering vehicle slows while it turns towards its course (cos of the heading error,
    nothing beyond 90°), so it never orbits a point it cannot turn tightly enough to reach."""
    if not profile.can_hover:
        return speed_m_s
    return speed_m_s * max(0.0, math.cos(wrap(theta_d - state.heading_rad)))


def fillet(start: tuple[float, float], corner: tuple[float, float], nxt: tuple[float, float],
           radius_m: float) -> tuple[float, Arc | None, float]:
    """Fillet of radius ``radius_m`` at ``corner`` between legs start→corner and corner→nxt.

    Returns ``(tangent_distance_m, arc, turn_angle_rad)``; ``arc`` is None for a straight
    continuation.  The tangent distance is clamped to the shorter adjoining leg, shrinking the
    radius accordingly (the guidance then saturates rather than fails).
    """
    ax, ay = corner[0] - start[0], corner[1] - start[1]
    bx, by = nxt[0] - corner[0], nxt[1] - corner[1]
    la, lb = math.hypot(ax, ay), math.hypot(bx, by)
    if la < 1e-6 or lb < 1e-6:
        return 0.0, None, 0.0
    delta = wrap(math.atan2(by, bx) - math.atan2(ay, ax))
    if abs(delta) < 1e-3:
        return 0.0, None, delta
    half = min(abs(delta) / 2.0, math.radians(89.0))
    d = radius_m * math.tan(half)
    d_max = min(la, 0.9 * lb)
    if d > d_max:
        d = d_max
        radius_m = d / math.tan(half)
    ux, uy = ax / la, ay / la
    s = 1 if delta > 0 else -1
    t1x, t1y = corner[0] - ux * d, corner[1] - uy * d
    # left normal of u is (-uy, ux); a left (CCW) turn has its centre on the left
    cx, cy = t1x - s * uy * radius_m, t1y + s * ux * radius_m
    return d, Arc(cx, cy, radius_m, s), delta


def corner_speed_m_s(profile: VehicleProfile, cruise_m_s: float, turn_angle_rad: float,
                     acceptance_radius_m: float) -> float:
    """Speed at which to fly the fillet at a corner: cruise for a plane; a copter slows down so
    the fillet passes within ``COPTER_CORNER_MISS_FRACTION`` × the acceptance radius."""
    if not profile.can_hover or abs(turn_angle_rad) < 1e-3:
        return cruise_m_s
    half = min(abs(turn_angle_rad) / 2.0, math.radians(89.5))
    miss_per_radius = 1.0 / math.cos(half) - 1.0
    r_allowed = COPTER_CORNER_MISS_FRACTION * acceptance_radius_m / max(miss_per_radius, 1e-6)
    return max(0.3, min(cruise_m_s, TURN_RATE_MARGIN * profile.turn_rate_max_rad_s * r_allowed))


class LegFollower:
    """Follows one :class:`Leg`: entry arc (if any), then the straight line, then reports
    reaching the end waypoint (turn start, acceptance radius, or passing its perpendicular)."""

    def __init__(self, leg: Leg, profile: VehicleProfile, cruise_m_s: float,
                 acceptance_radius_m: float) -> None:
        self.leg = leg
        self.profile = profile
        self.cruise_m_s = cruise_m_s
        self.acceptance_radius_m = acceptance_radius_m
        self.on_arc = leg.entry_arc is not None
        dx, dy = leg.end_x_m - leg.start_x_m, leg.end_y_m - leg.start_y_m
        self.length_m = math.hypot(dx, dy)
        if self.length_m < 1e-6:
            self.ux, self.uy = 1.0, 0.0
        else:
            self.ux, self.uy = dx / self.length_m, dy / self.length_m
        self.theta_line = math.atan2(self.uy, self.ux)
        self.turn_distance_m = 0.0
        self.turn_angle_rad = 0.0
        self.v_corner = cruise_m_s
        self.next_arc: Arc | None = None
        if leg.next_xy is not None:
            self.turn_angle_rad = fillet((leg.start_x_m, leg.start_y_m),
                                         (leg.end_x_m, leg.end_y_m), leg.next_xy, 1.0)[2]
            self.v_corner = corner_speed_m_s(profile, cruise_m_s, self.turn_angle_rad,
                                             acceptance_radius_m)
            radius = self.v_corner / (TURN_RATE_MARGIN * profile.turn_rate_max_rad_s)
            self.turn_distance_m, self.next_arc, _ = fillet(
                (leg.start_x_m, leg.start_y_m), (leg.end_x_m, leg.end_y_m), leg.next_xy, radius)

    def _arc_steer(self, state: VehicleState, arc: Arc, speed: float) -> float:
        rx, ry = state.x_m - arc.cx_m, state.y_m - arc.cy_m
        dist = math.hypot(rx, ry)
        e_r = dist - arc.radius_m
        theta_t = math.atan2(ry, rx) + arc.direction * math.pi / 2.0
        theta_d = theta_t + arc.direction * math.atan(e_r / _lookahead_m(speed))
        ff = arc.direction * max(state.speed_m_s, 0.1) / max(arc.radius_m, 0.1)
        return _heading_rate(theta_d, state, ff, self.profile.heading_accel_max_rad_s2)

    def update(self, state: VehicleState) -> Steer:
        """One guidance step."""
        leg = self.leg
        px, py = state.x_m - leg.start_x_m, state.y_m - leg.start_y_m
        along = px * self.ux + py * self.uy
        cross = self.ux * py - self.uy * px          # + left of the leg
        to_go = self.length_m - along
        speed = self.cruise_m_s
        if leg.stop_at_end and self.profile.can_hover:
            speed = min(speed, math.sqrt(2.0 * BRAKE_FRACTION * self.profile.accel_max_m_s2
                                         * max(to_go, 0.0)))
        elif self.next_arc is not None and self.v_corner < speed:
            brake_d = max(to_go - self.turn_distance_m, 0.0)
            speed = min(speed, math.sqrt(self.v_corner ** 2 + 2.0 * BRAKE_FRACTION
                                         * self.profile.accel_max_m_s2 * brake_d))
        if self.on_arc:
            arc = leg.entry_arc
            assert arc is not None
            heading_err = wrap(self.theta_line - state.heading_rad)
            omega = state.heading_rate_rad_s
            unwind = omega * omega / (2.0 * self.profile.heading_accel_max_rad_s2)
            # leave the entry arc at its tangent point, once aligned with the leg, past the
            # leg's end (a leg shorter than the turn), or when pushed off the arc (over twice
            # its radius from its centre: a plane following it would circle away from the route)
            off_arc = not self.profile.can_hover and \
                math.hypot(state.x_m - arc.cx_m, state.y_m - arc.cy_m) > 2.0 * arc.radius_m
            if (along >= leg.entry_tangent_m or abs(heading_err) <= max(0.03, unwind)
                    or heading_err * arc.direction < 0 or to_go <= 0.0 or off_arc):
                self.on_arc = False
            else:
                return Steer(self._arc_steer(state, arc, speed), speed)
        dist_end = math.hypot(state.x_m - leg.end_x_m, state.y_m - leg.end_y_m)
        # turn anticipation: start the fillet at the tangent point, early by half the rate ramp
        if self.next_arc is not None:
            omega = state.speed_m_s / max(self.next_arc.radius_m, 0.1)
            lead = 0.5 * state.speed_m_s * omega / self.profile.heading_accel_max_rad_s2
            if to_go <= self.turn_distance_m + lead:
                return Steer(self._arc_steer(state, self.next_arc, speed), speed,
                             reached=True, turn_started=True)
        if dist_end <= self.acceptance_radius_m or to_go <= 0.0:
            return Steer(0.0, speed, reached=True)
        theta_d = self.theta_line - math.atan(cross / _lookahead_m(max(state.speed_m_s, speed)))
        speed = _turn_in_place(speed, theta_d, state, self.profile)
        return Steer(_heading_rate(theta_d, state, 0.0, self.profile.heading_accel_max_rad_s2),
                     speed)


def loiter_steer(state: VehicleState, profile: VehicleProfile, cx_m: float, cy_m: float,
                 radius_m: float, speed_m_s: float, direction: int = -1) -> Steer:
    """Hold at (cx, cy): a copter brakes and hovers there, a plane circles it (CW by default)."""
    dx, dy = cx_m - state.x_m, cy_m - state.y_m
    dist = math.hypot(dx, dy)
    if profile.can_hover:
        if dist < 0.3:
            return Steer(0.0, 0.0, reached=True)
        speed = min(speed_m_s, math.sqrt(2.0 * BRAKE_FRACTION * profile.accel_max_m_s2 * dist))
        theta_d = math.atan2(dy, dx)
        speed = _turn_in_place(speed, theta_d, state, profile)
        return Steer(_heading_rate(theta_d, state, 0.0, profile.heading_accel_max_rad_s2),
                     speed, reached=dist < 1.0)
    radius = max(radius_m, profile.turn_radius_m(speed_m_s) / TURN_RATE_MARGIN * 1.05)
    arc = Arc(cx_m, cy_m, radius, direction)
    rx, ry = -dx, -dy
    e_r = dist - radius
    theta_t = math.atan2(ry, rx) + direction * math.pi / 2.0
    theta_d = theta_t + direction * math.atan(e_r / _lookahead_m(speed_m_s))
    ff = direction * max(state.speed_m_s, 0.1) / arc.radius_m if abs(e_r) < radius else 0.0
    return Steer(_heading_rate(theta_d, state, ff, profile.heading_accel_max_rad_s2), speed_m_s,
                 reached=abs(e_r) < 5.0)


def velocity_steer(state: VehicleState, profile: VehicleProfile, vx_m_s: float, vy_m_s: float,
                   turn_rate_ff_rad_s: float = 0.0) -> Steer:
    """Track an ENU ground-velocity vector (offboard velocity setpoints)."""
    speed = math.hypot(vx_m_s, vy_m_s)
    if speed < 1e-3:
        return Steer(0.0, 0.0)
    theta_d = math.atan2(vy_m_s, vx_m_s)
    speed = _turn_in_place(speed, theta_d, state, profile)
    return Steer(_heading_rate(theta_d, state, turn_rate_ff_rad_s,
                               profile.heading_accel_max_rad_s2), speed)
