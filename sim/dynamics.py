"""Point-mass flight model: the paper's planar kinematics plus a rate-limited altitude channel.

State (ENU, SI): position ``x_m`` (east), ``y_m`` (north) relative to the sim's local origin
(the boot home), heading ``heading_rad`` counter-clockwise from east, heading rate
``heading_rate_rad_s``, horizontal speed ``speed_m_s``; altitude ``alt_rel_m`` above the local
origin and climb rate ``climb_m_s``.

Dynamics (paper eqs. 15–18 with the typos fixed, listed in gcs_planner/presets.py)::

    ẋ = v cos θ,  ẏ = v sin θ,  θ̇ = ω,  ω̇ = u₁ (|u₁| ≤ heading_accel_max),  v̇ = u₂ (|u₂| ≤ accel_max)

with |ω| ≤ turn_rate_max and speed_min ≤ v ≤ speed_max while airborne (a plane's speed_min is
its stall margin; a copter's is 0, so it can hover).  The altitude channel follows a commanded
altitude with a proportional law, climb/sink-rate limits and a vertical-acceleration limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcs_planner.units import deg_to_rad, ft_to_m

VERTICAL_GAIN_1_S = 0.8  # climb-rate command per metre of altitude error, 1/s
TOUCHDOWN_SINK_M_S = 0.5


@dataclass(frozen=True)
class VehicleProfile:
    """Limits of the simulated airframe (SI units).

    ``cruise_m_s`` is the default mission speed; the others are hard limits of the model.
    """

    name: str
    speed_min_m_s: float
    speed_max_m_s: float
    cruise_m_s: float
    turn_rate_max_rad_s: float
    heading_accel_max_rad_s2: float
    accel_max_m_s2: float
    climb_max_m_s: float
    sink_max_m_s: float
    vertical_accel_max_m_s2: float
    can_hover: bool

    def __post_init__(self) -> None:
        for name in ("speed_max_m_s", "cruise_m_s", "turn_rate_max_rad_s",
                     "heading_accel_max_rad_s2", "accel_max_m_s2", "climb_max_m_s",
                     "sink_max_m_s", "vertical_accel_max_m_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"VehicleProfile.{name} must be > 0, got {value!r}")
        if not 0 <= self.speed_min_m_s <= self.cruise_m_s <= self.speed_max_m_s:
            raise ValueError(
                "VehicleProfile: need 0 <= speed_min_m_s <= cruise_m_s <= speed_max_m_s, got "
                f"{self.speed_min_m_s}, {self.cruise_m_s}, {self.speed_max_m_s}"
            )

    def turn_radius_m(self, speed_m_s: float) -> float:
        """Minimum turn radius at ``speed_m_s`` (v / ω_max), metres."""
        return max(speed_m_s, 0.0) / self.turn_rate_max_rad_s

    @classmethod
    def plane(cls) -> VehicleProfile:
        """Fixed wing: the paper's speeds and turn-rate limit (9.144/3.048 m/s, 25 deg/s).

        The heading-acceleration limit is a roll-rate-like 20 deg/s² rather than the paper's
        1 deg/s² (pass ``heading_accel_max_rad_s2`` explicitly for the paper's value).
        """
        return cls(
            name="plane", speed_min_m_s=ft_to_m(10.0), speed_max_m_s=ft_to_m(30.0),
            cruise_m_s=9.0, turn_rate_max_rad_s=deg_to_rad(25.0),
            heading_accel_max_rad_s2=deg_to_rad(20.0), accel_max_m_s2=ft_to_m(2.0),
            climb_max_m_s=3.0, sink_max_m_s=2.0, vertical_accel_max_m_s2=2.0, can_hover=False,
        )

    @classmethod
    def copter(cls) -> VehicleProfile:
        """Multicopter: hovers, 5 m/s cruise, 90 deg/s turn rate."""
        return cls(
            name="copter", speed_min_m_s=0.0, speed_max_m_s=12.0, cruise_m_s=5.0,
            turn_rate_max_rad_s=deg_to_rad(90.0), heading_accel_max_rad_s2=deg_to_rad(360.0),
            accel_max_m_s2=2.5, climb_max_m_s=3.0, sink_max_m_s=1.5,
            vertical_accel_max_m_s2=3.0, can_hover=True,
        )


@dataclass
class VehicleState:
    """Mutable kinematic state (see module docstring for frames and units)."""

    x_m: float = 0.0
    y_m: float = 0.0
    alt_rel_m: float = 0.0
    heading_rad: float = 0.0
    heading_rate_rad_s: float = 0.0
    speed_m_s: float = 0.0
    climb_m_s: float = 0.0
    on_ground: bool = True
    distance_flown_m: float = field(default=0.0)


@dataclass(frozen=True)
class Command:
    """What guidance asks of the airframe for one step."""

    heading_rate_rad_s: float
    speed_m_s: float
    alt_rel_m: float


def _step_toward(value: float, target: float, max_delta: float) -> float:
    delta = target - value
    if delta > max_delta:
        return value + max_delta
    if delta < -max_delta:
        return value - max_delta
    return target


def step(state: VehicleState, cmd: Command, profile: VehicleProfile, dt_s: float,
         *, airborne_allowed: bool) -> None:
    """Advance ``state`` by ``dt_s`` seconds of simulated time under ``cmd`` (in place).

    ``airborne_allowed`` is False while disarmed: the vehicle then stays on the ground and
    decelerates to rest.
    """
    p = profile
    # --- vertical channel ---------------------------------------------------------------
    alt_target = cmd.alt_rel_m if airborne_allowed else 0.0
    if state.on_ground and alt_target > 0.05 and airborne_allowed:
        # a plane needs flying speed before it leaves the ground
        if p.can_hover or state.speed_m_s >= p.speed_min_m_s - 1e-6:
            state.on_ground = False
    if state.on_ground:
        climb_cmd = 0.0
    else:
        climb_cmd = min(p.climb_max_m_s,
                        max(-p.sink_max_m_s, VERTICAL_GAIN_1_S * (alt_target - state.alt_rel_m)))
        if alt_target <= 0.05:  # landing: keep a touchdown sink rate instead of an asymptote
            climb_cmd = min(climb_cmd, -TOUCHDOWN_SINK_M_S)
    state.climb_m_s = _step_toward(state.climb_m_s, climb_cmd, p.vertical_accel_max_m_s2 * dt_s)
    state.alt_rel_m += state.climb_m_s * dt_s
    if state.alt_rel_m <= 0.0 and not state.on_ground:
        state.alt_rel_m = 0.0
        state.climb_m_s = 0.0
        if alt_target <= 0.05:
            state.on_ground = True
    if state.on_ground:
        state.alt_rel_m = 0.0

    # --- horizontal channel ---------------------------------------------------------------
    if state.on_ground:
        # on the ground: a plane rolls straight along its heading, a copter sits still
        lo, hi = 0.0, p.speed_max_m_s
        speed_cmd = cmd.speed_m_s if (airborne_allowed and not p.can_hover) else 0.0
        rate_cmd = 0.0
    else:
        lo, hi = p.speed_min_m_s, p.speed_max_m_s
        speed_cmd = cmd.speed_m_s
        rate_cmd = cmd.heading_rate_rad_s
    speed_cmd = min(hi, max(lo, speed_cmd))
    rate_cmd = min(p.turn_rate_max_rad_s, max(-p.turn_rate_max_rad_s, rate_cmd))
    omega0 = state.heading_rate_rad_s
    omega1 = _step_toward(omega0, rate_cmd, p.heading_accel_max_rad_s2 * dt_s)
    v0 = state.speed_m_s
    v1 = _step_toward(v0, speed_cmd, p.accel_max_m_s2 * dt_s)
    v1 = min(hi, max(0.0, v1))
    theta0 = state.heading_rad
    theta1 = theta0 + 0.5 * (omega0 + omega1) * dt_s
    v_mid = 0.5 * (v0 + v1)
    theta_mid = 0.5 * (theta0 + theta1)
    state.x_m += v_mid * math.cos(theta_mid) * dt_s
    state.y_m += v_mid * math.sin(theta_mid) * dt_s
    state.distance_flown_m += v_mid * dt_s
    state.heading_rad = math.atan2(math.sin(theta1), math.cos(theta1))
    state.heading_rate_rad_s = omega1
    state.speed_m_s = v1
