"""Units: the only home of conversion factors, and the parsers used at the CLI/config edge.

Inside the package every quantity is SI (m, s, rad, m/s, rad/s, m/s²).  Feet, knots and
degrees appear only at the edges, written with an explicit suffix (``"600ft"``, ``"25deg/s"``)
and converted here.  A plain number (``"183"`` or ``183``) is taken as SI.

MAVLink integer scalings (degE7, mm, cm/s, cdeg) also live here so that message encoders
never spell a factor themselves.
"""

from __future__ import annotations

import math
import re
from typing import Final

from gcs_planner.errors import ConfigError

# --- exact factors ----------------------------------------------------------------------
M_PER_FT: Final = 0.3048
M_PER_NMI: Final = 1852.0
M_PER_KM: Final = 1000.0
M_PER_MI: Final = 1609.344
S_PER_H: Final = 3600.0
M_S_PER_KNOT: Final = M_PER_NMI / S_PER_H
M_S_PER_KM_H: Final = M_PER_KM / S_PER_H
M_S_PER_MPH: Final = M_PER_MI / S_PER_H
RAD_PER_DEG: Final = math.pi / 180.0

# --- MAVLink integer scalings -------------------------------------------------------------
DEGE7_PER_DEG: Final = 1e7
MM_PER_M: Final = 1000.0
CM_PER_M: Final = 100.0
CDEG_PER_DEG: Final = 100.0
#: MAVLink 2 signing timestamps count 10 µs units since 2015-01-01 00:00 UTC (this UNIX time).
SIGNING_EPOCH_UNIX_S: Final = 1_420_070_400
SIGNING_TICKS_PER_S: Final = 100_000


def signing_timestamp(unix_s: float) -> int:
    """The MAVLink signing timestamp for a UNIX time (10 µs units since 2015-01-01).

    The signing spec: a sender's timestamp is at least this value of the current time and never
    decreases (+1 per packet between clock readings); receivers refuse a new stream whose
    timestamp is more than a minute behind theirs.
    """
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * SIGNING_TICKS_PER_S))


def ft_to_m(value_ft: float) -> float:
    """Feet to metres."""
    return value_ft * M_PER_FT


def m_to_ft(value_m: float) -> float:
    """Metres to feet."""
    return value_m / M_PER_FT


def deg_to_rad(value_deg: float) -> float:
    """Degrees to radians."""
    return value_deg * RAD_PER_DEG


def rad_to_deg(value_rad: float) -> float:
    """Radians to degrees."""
    return value_rad / RAD_PER_DEG


def knots_to_m_s(value_kn: float) -> float:
    """Knots to metres per second."""
    return value_kn * M_S_PER_KNOT


def m_s_to_knots(value_m_s: float) -> float:
    """Metres per second to knots."""
    return value_m_s / M_S_PER_KNOT


def deg_to_dege7(value_deg: float) -> int:
    """Degrees to MAVLink degE7 integer (rounded to nearest)."""
    return int(round(value_deg * DEGE7_PER_DEG))


def dege7_to_deg(value_dege7: int) -> float:
    """MAVLink degE7 integer to degrees."""
    return value_dege7 / DEGE7_PER_DEG


def m_to_mm(value_m: float) -> int:
    """Metres to integer millimetres (MAVLink ``alt``/``relative_alt``)."""
    return int(round(value_m * MM_PER_M))


def mm_to_m(value_mm: float) -> float:
    """Millimetres to metres."""
    return value_mm / MM_PER_M


def m_s_to_cm_s(value_m_s: float) -> int:
    """Metres per second to integer centimetres per second (MAVLink ``vx``/``vy``/``vz``)."""
    return int(round(value_m_s * CM_PER_M))


def cm_s_to_m_s(value_cm_s: float) -> float:
    """Centimetres per second to metres per second."""
    return value_cm_s / CM_PER_M


# --- parsing at the edge ------------------------------------------------------------------
# Each table maps a lower-case suffix to the factor that converts the number to SI.
LENGTH_UNITS: Final[dict[str, float]] = {
    "": 1.0, "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
    "ft": M_PER_FT, "feet": M_PER_FT, "foot": M_PER_FT, "'": M_PER_FT,
    "km": M_PER_KM, "nmi": M_PER_NMI, "mi": M_PER_MI, "cm": 0.01, "mm": 0.001,
}
SPEED_UNITS: Final[dict[str, float]] = {
    "": 1.0, "m/s": 1.0, "mps": 1.0,
    "ft/s": M_PER_FT, "fps": M_PER_FT,
    "kn": M_S_PER_KNOT, "kt": M_S_PER_KNOT, "kts": M_S_PER_KNOT, "knot": M_S_PER_KNOT,
    "knots": M_S_PER_KNOT, "km/h": M_S_PER_KM_H, "kph": M_S_PER_KM_H, "mph": M_S_PER_MPH,
}
ANGLE_UNITS: Final[dict[str, float]] = {
    "": 1.0, "rad": 1.0, "deg": RAD_PER_DEG, "°": RAD_PER_DEG, "degrees": RAD_PER_DEG,
}
ANGULAR_RATE_UNITS: Final[dict[str, float]] = {
    "": 1.0, "rad/s": 1.0, "deg/s": RAD_PER_DEG, "°/s": RAD_PER_DEG,
}
ANGULAR_ACCEL_UNITS: Final[dict[str, float]] = {
    "": 1.0, "rad/s2": 1.0, "rad/s^2": 1.0, "rad/s²": 1.0,
    "deg/s2": RAD_PER_DEG, "deg/s^2": RAD_PER_DEG, "deg/s²": RAD_PER_DEG,
}
ACCEL_UNITS: Final[dict[str, float]] = {
    "": 1.0, "m/s2": 1.0, "m/s^2": 1.0, "m/s²": 1.0,
    "ft/s2": M_PER_FT, "ft/s^2": M_PER_FT, "ft/s²": M_PER_FT, "g": 9.80665,
}
TIME_UNITS: Final[dict[str, float]] = {
    "": 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3, "min": 60.0, "h": 3600.0,
}

_QUANTITY_RE = re.compile(
    r"^\s*(?P<num>[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(?P<unit>[^\s\d].*?)?\s*$"
)


def parse_quantity(text: str | float | int, units: dict[str, float], what: str) -> float:
    """Parse ``"<number><unit>"`` with a unit from ``units`` and return the SI value.

    Parameters
    ----------
    text : str or number
        ``"600ft"``, ``"183 m"``, ``"25deg/s"``; a bare number (or numeric string) is SI.
    units : dict
        Suffix → factor to SI (one of the ``*_UNITS`` tables of this module).
    what : str
        Name of the quantity, used in the error message (e.g. ``"--alt-cap"``).

    Raises
    ------
    ConfigError
        When the text is not a finite number followed by a known unit.
    """
    if isinstance(text, bool):
        raise ConfigError(f"{what}: expected a number with a unit, got {text!r}")
    if isinstance(text, (int, float)):
        try:
            value = float(text)
        except OverflowError:  # an integer of hundreds of digits
            raise ConfigError(f"{what}: value {str(text)[:20]}... is out of range") from None
        if not math.isfinite(value):
            raise ConfigError(f"{what}: value must be finite, got {text!r}")
        return value
    if not isinstance(text, str):
        raise ConfigError(f"{what}: expected a number with a unit, got {type(text).__name__}")
    if len(text) > 100:
        raise ConfigError(f"{what}: cannot read {text[:20]!r}...: longer than 100 characters")
    match = _QUANTITY_RE.match(text)
    if not match:
        raise ConfigError(
            f"{what}: cannot read {text!r}; expected a number and a unit such as "
            f"{_examples(units)}"
        )
    unit = (match.group("unit") or "").strip().lower()
    if unit not in units:
        raise ConfigError(
            f"{what}: unknown unit {unit!r} in {text!r}; valid units: "
            + ", ".join(repr(u) for u in units if u)
        )
    value = float(match.group("num")) * units[unit]
    if not math.isfinite(value):
        raise ConfigError(f"{what}: value must be finite, got {text!r}")
    return value


def _examples(units: dict[str, float]) -> str:
    names = [u for u in units if u][:3]
    return ", ".join(f"'10{u}'" for u in names)


def parse_length_m(text: str | float, what: str = "length") -> float:
    """``"600ft"`` → 182.88; ``"183m"`` → 183.0; plain numbers are metres."""
    return parse_quantity(text, LENGTH_UNITS, what)


def parse_speed_m_s(text: str | float, what: str = "speed") -> float:
    """``"30ft/s"`` → 9.144; ``"20kn"`` → 10.29; plain numbers are m/s."""
    return parse_quantity(text, SPEED_UNITS, what)


def parse_angle_rad(text: str | float, what: str = "angle") -> float:
    """``"90deg"`` → π/2; plain numbers are radians."""
    return parse_quantity(text, ANGLE_UNITS, what)


def parse_angular_rate_rad_s(text: str | float, what: str = "turn rate") -> float:
    """``"25deg/s"`` → 0.436; plain numbers are rad/s."""
    return parse_quantity(text, ANGULAR_RATE_UNITS, what)


def parse_angular_accel_rad_s2(text: str | float, what: str = "angular acceleration") -> float:
    """``"1deg/s2"`` → 0.01745; plain numbers are rad/s²."""
    return parse_quantity(text, ANGULAR_ACCEL_UNITS, what)


def parse_accel_m_s2(text: str | float, what: str = "acceleration") -> float:
    """``"2ft/s2"`` → 0.6096; plain numbers are m/s²."""
    return parse_quantity(text, ACCEL_UNITS, what)


def parse_duration_s(text: str | float, what: str = "duration") -> float:
    """``"1500ms"`` → 1.5; plain numbers are seconds."""
    return parse_quantity(text, TIME_UNITS, what)
