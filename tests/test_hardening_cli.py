"""Issue 18: CLI quantities outside their sane ranges, bad output paths and unreadable inputs
end with a one-line error and their documented exit code, never a traceback or a hang."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from gcs_planner.service.cli import main

PRESET = ["plan", "--preset", "chicago-paper", "--method", "seed"]


@pytest.mark.parametrize("flags, what", [
    (["--alt-cap", "1e308m"], "--alt-cap"),
    (["--alt-cap", "0m"], "--alt-cap"),
    (["--safety-margin", "1e9m"], "--safety-margin"),
    (["--radius", "1e10m"], "--radius"),
    (["--radius", "1e308m"], "--radius"),
    (["--area", "1e9m,1e9m"], "--area"),
    (["--vertical-margin", "1" * 400], "--vertical-margin"),
    (["--level-height=-4m"], "--level-height"),
    (["--cruise-alt", "1e400ft"], "--cruise-alt"),
])
def test_out_of_range_quantities_exit_2(flags, what, tmp_path: Path, capsys) -> None:
    code = main(PRESET + ["--out", str(tmp_path / "o")] + flags)
    err = capsys.readouterr().err
    assert code == 2, err
    assert what in err and "Traceback" not in err and len(err) < 400


@pytest.mark.parametrize("target", ["/dev/null", "file"])
def test_out_that_is_not_a_directory_exits_2(target: str, tmp_path: Path, capsys) -> None:
    out = Path(target) if target.startswith("/") else tmp_path / "existing.txt"
    if target == "file":
        out.write_text("keep me")
    code = main(PRESET + ["--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "--out" in err and "not a directory" in err, err
    if target == "file":
        assert out.read_text() == "keep me"


def _map(tmp_path: Path, props: str, coords: str = "[-87.63, 41.88]") -> Path:
    text = ('{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": '
            + props + ', "geometry": {"type": "Polygon", "coordinates": [[' + coords
            + ', [-87.629, 41.88], [-87.629, 41.881], [-87.63, 41.88]]]}}]}')
    p = tmp_path / "m.geojson"
    p.write_text(text)
    return p


@pytest.mark.parametrize("props, coords", [
    ('{"height": ' + "9" * 400 + "}", "[-87.63, 41.88]"),
    ('{"building:levels": ' + "9" * 400 + "}", "[-87.63, 41.88]"),
    ('{"height_m": 50}', "[-87.63, " + "4" * 400 + "]"),
])
def test_huge_integers_in_maps_exit_3(props, coords, tmp_path: Path, capsys) -> None:
    code = main(["map", "info", str(_map(tmp_path, props, coords))])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "feature 0" in err and "Traceback" not in err and len(err) < 600


def test_map_info_on_a_fifo_or_a_device_exits_3(tmp_path: Path, capsys) -> None:
    fifo = tmp_path / "m.geojson"
    os.mkfifo(fifo)
    assert main(["map", "info", str(fifo)]) == 3  # would block forever if opened for reading
    assert "FIFO" in capsys.readouterr().err
    assert main(["map", "info", "/dev/zero"]) == 3  # would read until memory runs out
    assert "device" in capsys.readouterr().err


def _plan_file(tmp_path: Path, lat_text: str = "41.881", command: int = 16) -> Path:
    doc = {"fileType": "Plan", "version": 1,
           "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2,
                       "plannedHomePosition": [41.88, -87.63, 180],
                       "items": [{"type": "SimpleItem", "autoContinue": True, "command": command,
                                  "doJumpId": 1, "frame": 3,
                                  "params": [0, 0, 0, 0, 12.25, -87.631, 60]}]}}
    p = tmp_path / "m.plan"
    p.write_text(json.dumps(doc).replace("12.25", lat_text))
    return p


@pytest.mark.parametrize("lat_text, command", [("Infinity", 16), ("4" * 400, 16),
                                               ("41.881", 10**12)])
def test_upload_of_a_bad_plan_exits_3_before_the_link_opens(lat_text, command, tmp_path: Path,
                                                            capsys) -> None:
    # the port is never opened: the plan file is refused first
    plan = _plan_file(tmp_path, lat_text, command)
    code = main(["upload", "--connect", "udpout:127.0.0.1:9", "--wait-s", "0.2", str(plan)])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "m.plan" in err and "Traceback" not in err
