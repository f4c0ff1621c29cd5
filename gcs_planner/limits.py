"""Sane physical ranges of the quantities accepted at the edges (CLI flags, plan files, API
bodies): the one table every edge checks against, so a value outside it is refused with a clear
error instead of overflowing, hanging or being flown.

The ranges are the envelope of a small unmanned aircraft flying a city, not of one airframe:
a vehicle profile can only narrow them (:func:`ranges_for`).  Each range is closed unless
``lo_open`` says the lower end is excluded (a radius of 0 m is not a radius).

=====================  ===================  ==================================================
name                   range (SI)           why
=====================  ===================  ==================================================
``radius``             (0, 5000] m          the widest turn radius of a small fixed wing
``safety_margin``      [0, 1000] m          a margin wider than a city block plans nothing
``vertical_margin``    [0, 1000] m
``alt_cap``            (0, 10000] m         above any small-UAS ceiling
``cruise_alt``         (0, 10000] m
``level_height``       (0, 20] m            one storey
``area_side``          (0, 200000] m        200 km: beyond that a local ENU frame is wrong
``local_xy``           [-200000, 200000] m  positions in the local frame
``mission_alt``        [-450, 10000] m      item altitudes (-450 m: below the lowest land,
                                            the Dead Sea shore at -430 m AMSL)
``speed``              [0, 150] m/s
``time_scale``         (0, 1000]            SITL speed-up
=====================  ===================  ==================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from gcs_planner.errors import ConfigError


@dataclass(frozen=True)
class Range:
    """A closed range ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``) in SI ``unit``."""

    lo: float
    hi: float
    unit: str = "m"
    lo_open: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo <= self.hi):
            raise ConfigError(f"Range: expected finite lo <= hi, got [{self.lo}, {self.hi}]")

    def contains(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        return (value > self.lo if self.lo_open else value >= self.lo) and value <= self.hi

    def text(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]{u}"

    def check(self, value: float, what: str, error: type[Exception] = ConfigError) -> float:
        """``value`` if inside the range, else ``error`` naming ``what`` and the range."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise error(f"{what}: expected a number, got {type(value).__name__}")
        try:
            v = float(value)
        except OverflowError:
            raise error(f"{what}: {str(value)[:20]}... is far outside {self.text()}") from None
        if not self.contains(v):
            u = f" {self.unit}" if self.unit else ""
            raise error(f"{what}: {v:g}{u} is outside the sane range {self.text()}")
        return v

    def narrowed(self, lo: float | None = None, hi: float | None = None) -> Range:
        """This range intersected with ``[lo, hi]``."""
        return replace(self, lo=self.lo if lo is None else max(self.lo, lo),
                       hi=self.hi if hi is None else min(self.hi, hi))


RANGES: dict[str, Range] = {
    "radius": Range(0.0, 5000.0, lo_open=True),
    "safety_margin": Range(0.0, 1000.0),
    "vertical_margin": Range(0.0, 1000.0),
    "alt_cap": Range(0.0, 10000.0, lo_open=True),
    "cruise_alt": Range(0.0, 10000.0, lo_open=True),
    "level_height": Range(0.0, 20.0, lo_open=True),
    "area_side": Range(0.0, 200_000.0, lo_open=True),
    "local_xy": Range(-200_000.0, 200_000.0),
    "mission_alt": Range(-450.0, 10000.0),
    "speed": Range(0.0, 150.0, unit="m/s"),
    "time_scale": Range(0.0, 1000.0, unit="", lo_open=True),
}


def ranges_for(profile: Any | None = None) -> dict[str, Range]:
    """The range table, narrowed by a vehicle profile's own limits when one is given.

    A profile (``gcs_planner.vehicle.VehicleProfile``) narrows ``speed`` to its
    ``speed_max_m_s`` and the horizontal lengths to its ``home_distance_limit_m`` where it has
    them; attributes it lacks leave the table as it is.
    """
    table = dict(RANGES)
    if profile is None:
        return table
    v_max = getattr(profile, "speed_max_m_s", None)
    if isinstance(v_max, (int, float)) and math.isfinite(v_max) and v_max > 0:
        table["speed"] = table["speed"].narrowed(hi=float(v_max))
    reach = getattr(profile, "home_distance_limit_m", None)
    if isinstance(reach, (int, float)) and math.isfinite(reach) and reach > 0:
        for name in ("radius", "safety_margin", "area_side"):
            table[name] = table[name].narrowed(hi=max(float(reach), table[name].lo))
        table["local_xy"] = table["local_xy"].narrowed(lo=-float(reach), hi=float(reach))
    return table


def check_range(name: str, value: float, what: str, *, profile: Any | None = None,
                error: type[Exception] = ConfigError) -> float:
    """Check ``value`` against the range ``name`` of :data:`RANGES` (narrowed by ``profile``)."""
    return ranges_for(profile)[name].check(value, what, error)


__all__ = ["RANGES", "Range", "check_range", "ranges_for"]
