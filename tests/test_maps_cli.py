"""``gcs-planner map info|show``: the acceptance count on the city footprints, PNG output, exits."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.maps import default_geodata_dir
from gcs_planner.presets import CHICAGO_PAPER
from gcs_planner.service.cli import main

CHICAGO = default_geodata_dir() / "chicago_loop.geojson"


def run_cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_planner", *argv], capture_output=True,
                          text=True, timeout=120)


def test_info_city_footprints_acceptance(shared_dir: Path):
    """687 features; at 4.0 m/storey and > 167.6 m: 76 obstacles before merging (PROVENANCE.md)."""
    path = shared_dir / "geodata" / "chicago_loop_city_footprints_2018.geojson"
    res = run_cli("map", "info", str(path), "--json", "--level-height", "4m")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["features_read"] == 687
    assert info["obstacle_cutoff_m"] == pytest.approx(167.64)
    assert info["obstacles_before_merge"] == 76
    assert info["heights_by_source"]["levels"] == 687
    assert info["obstacles"] + info["merged"] == 76
    assert info["area"]["source"] == "features bbox"
    assert info["origin"]["lat_deg"] == pytest.approx(info["bbox_lonlat"]["min_lat_deg"])
    assert info["origin"]["lon_deg"] == pytest.approx(info["bbox_lonlat"]["min_lon_deg"])


def test_info_level_height_and_cap_flags(shared_dir: Path, capsys):
    path = shared_dir / "geodata" / "chicago_loop_city_footprints_2018.geojson"
    assert main(["map", "info", str(path), "--json", "--level-height", "3.5m"]) == 0
    assert json.loads(capsys.readouterr().out)["obstacles_before_merge"] == 47
    assert main(["map", "info", str(path), "--json", "--alt-cap", "150m",
                 "--vertical-margin", "50m"]) == 0
    assert json.loads(capsys.readouterr().out)["obstacles_before_merge"] == 211


def test_info_embedded_map_uses_paper_preset(capsys):
    assert main(["map", "info", str(CHICAGO), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["area"]["source"] == "preset chicago-paper"
    assert info["area"]["width_m"] == pytest.approx(1706.88)
    assert info["origin"] == {"lat_deg": CHICAGO_PAPER.origin_lat_deg,
                              "lon_deg": CHICAGO_PAPER.origin_lon_deg}
    assert info["obstacles"] >= 10
    assert main(["map", "info", str(CHICAGO)]) == 0
    text = capsys.readouterr().out
    assert "features read" in text and "ENU origin" in text


def test_info_origin_flag(capsys, tmp_path):
    p = tmp_path / "one.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"height": "600 ft"},
        "geometry": {"type": "Polygon", "coordinates": [[[-87.63, 41.88], [-87.629, 41.88],
                                                         [-87.629, 41.881], [-87.63, 41.88]]]}}]}))
    assert main(["map", "info", str(p), "--json", "--origin", "41.87,-87.64"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["origin"] == {"lat_deg": 41.87, "lon_deg": -87.64}
    assert info["obstacles"] == 1 and info["heights_by_source"]["height"] == 1


def test_show_writes_png(tmp_path):
    out = tmp_path / "sub" / "map.png"
    res = run_cli("map", "show", str(CHICAGO), "--out", str(out))
    assert res.returncode == 0, res.stderr
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


@pytest.mark.parametrize("argv, code", [
    (["map", "info", "/nonexistent/map.geojson"], 3),
    (["map", "info", str(CHICAGO), "--alt-cap", "tall"], 2),
    (["map", "info", str(CHICAGO), "--origin", "north"], 2),
    (["map", "info", str(CHICAGO), "--level-height", "0m"], 2),
    (["map", "info", str(CHICAGO), "--alt-cap", "10m"], 2),
    (["map", "info", str(CHICAGO), "--unknown-height", "maybe"], 2),
    (["map", "show", str(CHICAGO)], 2),
    (["map", "info"], 2),
])
def test_exit_codes(argv, code):
    res = run_cli(*argv)
    assert res.returncode == code, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    assert res.stderr.strip()


def test_bad_map_exit_3_names_feature(tmp_path):
    p = tmp_path / "bad.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point",
                                                           "coordinates": [0, 0]}}]}))
    res = run_cli("map", "info", str(p))
    assert res.returncode == 3
    assert "feature 0" in res.stderr and "geometry.type" in res.stderr
