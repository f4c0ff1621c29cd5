"""Plan requests and CLI edges: positions, units, presets, exit codes for bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from gcs_planner.enums import Scenario
from gcs_planner.errors import ConfigError
from gcs_planner.frames import LocalFrame
from gcs_planner.service.cli import main
from gcs_planner.service.request import (
    Method,
    PlanRequest,
    Position,
    chicago_paper_request,
    parse_position,
)


def test_parse_position_latlon_and_local_with_units():
    p = parse_position("41.8787,-87.6360")
    assert p.geo is not None and p.xy_m is None
    assert p.geo.lat_deg == pytest.approx(41.8787)
    q = parse_position("200ft,200ft")
    assert q.xy_m == pytest.approx((60.96, 60.96))
    r = parse_position(" 61m , 62.5m ")
    assert r.xy_m == pytest.approx((61.0, 62.5))


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("200ft", "expected 'LAT,LON'"),
        ("200ft,200", "mixes a bare number"),
        ("95,10", "latitude"),
        ("10,200", "longitude"),
        ("200parsec,1m", "unknown unit"),
        ("1,2,3", "expected 'LAT,LON'"),
    ],
)
def test_parse_position_errors_name_the_problem(text, fragment):
    with pytest.raises(ConfigError) as exc:
        parse_position(text, "--start")
    assert fragment in str(exc.value)
    assert "--start" in str(exc.value) or "LAT,LON" in str(exc.value)


def test_position_to_enu_round_trip():
    frame = LocalFrame(41.87, -87.64)
    lat, lon, _ = frame.enu_to_geodetic(500.0, 300.0, 0.0)
    p = Position(geo=parse_position(f"{float(lat):.9f},{float(lon):.9f}").geo)
    x, y = p.to_enu(frame)
    assert x == pytest.approx(500.0, abs=1e-3) and y == pytest.approx(300.0, abs=1e-3)


def test_chicago_preset_matches_paper_constants():
    req = chicago_paper_request()
    assert req.start.xy_m == pytest.approx((61.0, 61.0), abs=0.05)
    assert req.goal.xy_m == pytest.approx((801.6, 807.7), abs=0.05)
    assert req.alt_cap_m - req.vertical_margin_m == pytest.approx(167.64, abs=0.01)
    assert req.area_size_m == pytest.approx((1706.88, 853.44), abs=0.01)
    assert req.map_path.name == "chicago_loop.geojson"


def test_plan_request_validates_fields():
    base = chicago_paper_request()
    with pytest.raises(ConfigError, match="radius_m"):
        base.with_(radius_m=-1.0)
    with pytest.raises(ConfigError, match="vertical_margin_m"):
        base.with_(vertical_margin_m=500.0)
    with pytest.raises(ConfigError, match="cruise_alt_m"):
        base.with_(cruise_alt_m=base.alt_cap_m + 10)
    assert base.with_(method=Method.SEED, scenario=Scenario.SPEED).method is Method.SEED
    assert math.isclose(base.cruise_alt_rel_home_m, base.alt_cap_m)
    assert isinstance(base, PlanRequest)


def test_cli_usage_errors_exit_2(tmp_path, capsys):
    assert main(["plan", "--out", str(tmp_path), "--start", "1m,1m"]) == 2
    err = capsys.readouterr().err
    assert "missing" in err and "--map" in err
    assert main(["plan", "--preset", "chicago-paper", "--out", str(tmp_path),
                 "--radius", "12 parsecs"]) == 2
    assert "unknown unit" in capsys.readouterr().err
    assert main(["plan", "--preset", "chicago-paper", "--out", str(tmp_path),
                 "--method", "magic"]) == 2
    assert "valid: seed, optimal" in capsys.readouterr().err


def test_cli_without_command_prints_help_and_exits_2(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().err


def test_python_dash_m_runs_version():
    out = subprocess.run([sys.executable, "-m", "gcs_planner", "version", "--json"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert '"casadi"' in out.stdout and '"pymavlink"' in out.stdout
