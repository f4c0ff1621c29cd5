"""Units and frames: parsing (incl. errors), geodetic↔ENU round trips, ENU↔NED, headings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.errors import ConfigError
from gcs_planner.frames import (
    GeoPoint,
    LocalFrame,
    compass_deg_to_enu_yaw,
    enu_to_ned,
    enu_yaw_to_compass_deg,
    enu_yaw_to_ned_yaw,
    ned_to_enu,
    ned_yaw_to_enu_yaw,
    wrap_angle_rad,
)
from gcs_planner.units import (
    deg_to_dege7,
    dege7_to_deg,
    ft_to_m,
    m_to_ft,
    parse_angular_rate_rad_s,
    parse_length_m,
    parse_speed_m_s,
)


@pytest.mark.parametrize("text, expected", [
    ("600ft", 182.88), ("183m", 183.0), ("183", 183.0), (183, 183.0), ("550 ft", 167.64),
    ("550'", 167.64), ("167.6 m", 167.6), ("1.5km", 1500.0), ("-2m", -2.0), ("1e2 m", 100.0),
])
def test_parse_length(text, expected):
    assert parse_length_m(text) == pytest.approx(expected, abs=1e-9)


def test_parse_speed_and_rate():
    assert parse_speed_m_s("30ft/s") == pytest.approx(9.144)
    assert parse_speed_m_s("10kn") == pytest.approx(5.14444, rel=1e-5)
    assert parse_angular_rate_rad_s("25deg/s") == pytest.approx(math.radians(25))


@pytest.mark.parametrize("bad", ["", "ft", "12 parsecs", "1.2.3m", "nan", "inf m", True, None,
                                 "5 m m", "1e999m"])
def test_parse_length_errors(bad):
    with pytest.raises(ConfigError) as exc:
        parse_length_m(bad, what="--alt-cap")
    assert "--alt-cap" in str(exc.value)


def test_ft_m_and_dege7():
    assert m_to_ft(ft_to_m(550.0)) == pytest.approx(550.0)
    assert ft_to_m(5600.0) == pytest.approx(1706.88)
    assert dege7_to_deg(deg_to_dege7(41.8799)) == pytest.approx(41.8799, abs=1e-7)


def test_geodetic_enu_round_trip_1mm_over_10km():
    frame = LocalFrame(41.8799, -87.63795)
    rng = np.random.default_rng(0)
    x = rng.uniform(-10_000, 10_000, 500)
    y = rng.uniform(-10_000, 10_000, 500)
    z = rng.uniform(0, 500, 500)
    lat, lon, alt = frame.enu_to_geodetic(x, y, z)
    x2, y2, z2 = frame.geodetic_to_enu(lat, lon, alt)
    err = np.sqrt((x2 - x) ** 2 + (y2 - y) ** 2 + (z2 - z) ** 2)
    assert err.max() < 1e-3


def test_enu_axes_point_east_and_north():
    frame = LocalFrame(41.88, -87.63)
    x, y, _ = frame.geodetic_to_enu(41.88, -87.63 + 0.01)
    assert float(x) == pytest.approx(0.01 * 111_320 * math.cos(math.radians(41.88)), rel=3e-3)
    assert abs(float(y)) < 1.0
    x, y, _ = frame.geodetic_to_enu(41.88 + 0.01, -87.63)
    assert float(y) == pytest.approx(1111.0, rel=3e-3)
    assert abs(float(x)) < 1e-6
    p = frame.enu_to_point(100.0, 200.0)
    assert frame.point_to_enu(p) == pytest.approx((100.0, 200.0, 0.0), abs=1e-6)


def test_frame_rejects_bad_origin():
    with pytest.raises(ConfigError):
        LocalFrame(95.0, 0.0)
    with pytest.raises(ConfigError):
        GeoPoint(0.0, 181.0)


def test_with_enu_origin_at_puts_point_at_xy():
    frame = LocalFrame.with_enu_origin_at(41.88, -87.63, 300.0, 400.0)
    x, y, _ = frame.geodetic_to_enu(41.88, -87.63)
    assert (float(x), float(y)) == pytest.approx((300.0, 400.0), abs=0.05)


def test_enu_ned_round_trip():
    n, e, d = enu_to_ned(1.0, 2.0, 3.0)
    assert (float(n), float(e), float(d)) == (2.0, 1.0, -3.0)
    x, y, z = ned_to_enu(n, e, d)
    assert (float(x), float(y), float(z)) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("yaw_enu, compass", [(0.0, 90.0), (math.pi / 2, 0.0), (math.pi, 270.0),
                                              (-math.pi / 2, 180.0), (math.pi / 4, 45.0)])
def test_heading_conversions(yaw_enu, compass):
    assert float(enu_yaw_to_compass_deg(yaw_enu)) == pytest.approx(compass)
    assert float(wrap_angle_rad(compass_deg_to_enu_yaw(compass) - yaw_enu)) == pytest.approx(0.0)
    ned = enu_yaw_to_ned_yaw(yaw_enu)
    assert float(wrap_angle_rad(ned - math.radians(compass))) == pytest.approx(0.0, abs=1e-12)
    assert float(wrap_angle_rad(ned_yaw_to_enu_yaw(ned) - yaw_enu)) == pytest.approx(0.0)


def test_wrap_angle_range():
    a = wrap_angle_rad(np.linspace(-20, 20, 1001))
    assert (a > -math.pi).all() and (a <= math.pi).all()
    assert float(wrap_angle_rad(-math.pi)) == pytest.approx(math.pi)
