"""Vehicle limits and the two scenarios of the paper (heading-rate control, speed control).

Core module: plain values.  The paper's group-1 SUAS numbers live in :mod:`gcs_planner.presets`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs_planner import presets
from gcs_planner.enums import Scenario
from gcs_planner.errors import ConfigError

__all__ = ["Scenario", "VehicleLimits"]


@dataclass(frozen=True)
class VehicleLimits:
    """Point-mass limits (SI).

    Parameters
    ----------
    speed_max_m_s, speed_min_m_s : float
        Airspeed limits, m/s (``0 < min <= max``).
    turn_rate_max_rad_s : float
        Heading-rate limit |ω|, rad/s.
    heading_accel_max_rad_s2 : float
        Heading-acceleration limit |ψ| = |ω̇|, rad/s².
    accel_max_m_s2 : float
        Speed-rate limit |a| = |v̇|, m/s².
    """

    speed_max_m_s: float
    speed_min_m_s: float
    turn_rate_max_rad_s: float
    heading_accel_max_rad_s2: float
    accel_max_m_s2: float

    def __post_init__(self) -> None:
        for name in ("speed_max_m_s", "speed_min_m_s", "turn_rate_max_rad_s",
                     "heading_accel_max_rad_s2", "accel_max_m_s2"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"VehicleLimits.{name} must be a finite number > 0, got {value!r}")
        if self.speed_min_m_s > self.speed_max_m_s:
            raise ConfigError(
                f"VehicleLimits.speed_min_m_s ({self.speed_min_m_s}) must be <= "
                f"speed_max_m_s ({self.speed_max_m_s})"
            )

    @classmethod
    def paper(cls) -> VehicleLimits:
        """The paper's group-1 SUAS profile: 30 ft/s, 10 ft/s, 25 deg/s, 1 deg/s², 2 ft/s²."""
        return cls(
            speed_max_m_s=presets.PAPER_SPEED_MAX_M_S,
            speed_min_m_s=presets.PAPER_SPEED_MIN_M_S,
            turn_rate_max_rad_s=presets.PAPER_TURN_RATE_MAX_RAD_S,
            heading_accel_max_rad_s2=presets.PAPER_HEADING_ACCEL_MAX_RAD_S2,
            accel_max_m_s2=presets.PAPER_ACCEL_MAX_M_S2,
        )

    def turn_radius_m(self, speed_m_s: float) -> float:
        """Minimum turn radius at ``speed_m_s``: R = v / ω_max (m)."""
        return float(speed_m_s) / self.turn_rate_max_rad_s

    def speed_for_radius_m_s(self, radius_m: float) -> float:
        """Fastest speed at which a turn of ``radius_m`` is flyable, clipped to [min, max] (m/s)."""
        return min(self.speed_max_m_s, max(self.speed_min_m_s, radius_m * self.turn_rate_max_rad_s))
