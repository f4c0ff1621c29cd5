"""CLI start-up: ``--help``, ``version`` and ``map info`` import only what they need (the
timings are in bench/startup.py), and the lazy ``--help`` table matches the commands' own."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gcs_planner.service.cli import COMMANDS, build_parser

HEAVY = ("casadi", "matplotlib", "fastapi", "uvicorn", "scipy", "pymavlink", "mavsdk",
         "pydantic", "httpx", "pythoncdt")

PROBE = """
import json, sys
from gcs_planner.service.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print("MODULES " + json.dumps(sorted({m.split('.')[0] for m in sys.modules})))
"""


def _top_modules(repo_dir, *argv: str) -> set[str]:
    proc = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True,
                          cwd=repo_dir, timeout=300)
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("MODULES "))
    return set(json.loads(line.removeprefix("MODULES ")))


@pytest.mark.parametrize("argv", [["--help"], ["version"], ["version", "--json"], ["plan", "-h"]])
def test_help_and_version_import_no_numerical_or_service_stack(repo_dir, argv):
    mods = _top_modules(repo_dir, *argv)
    heavy = {"numpy", "pyproj", "shapely", "casadi", "matplotlib", "fastapi", "scipy",
             "pymavlink"} if argv[0] != "plan" else {"casadi", "matplotlib", "fastapi",
                                                     "uvicorn", "pymavlink"}
    assert not heavy & mods, f"{argv} imported {sorted(heavy & mods)}"


def test_map_info_imports_only_map_reading(repo_dir):
    mods = _top_modules(repo_dir, "map", "info", str(repo_dir / "gcs_planner" / "geodata" /
                                                     "chicago_loop.geojson"), "--json")
    assert {"shapely", "pyproj"} <= mods  # it does read the map
    assert not set(HEAVY) & mods, sorted(set(HEAVY) & mods)


def test_lazy_help_lines_match_the_command_modules():
    def help_lines(parser) -> dict[str, str]:
        sub = next(a for a in parser._actions if a.dest == "command")
        return {a.dest: a.help for a in sub._choices_actions}

    full = help_lines(build_parser(full=True))
    assert list(full) == list(COMMANDS)
    assert full == {name: help_line for name, (_, help_line) in COMMANDS.items()}
    # the lazy parser lists the same commands and, for the chosen one, parses its real flags
    lazy = build_parser("version")
    assert help_lines(lazy) == full
    assert lazy.parse_args(["version", "--json"]).json is True
    with pytest.raises(SystemExit):
        build_parser("map").parse_args(["version", "--json"])  # version not loaded: no --json


def test_plan_seed_imports_no_scipy_casadi_or_matplotlib(repo_dir, tmp_path):
    """A seed plan needs neither the optimizer nor scipy (the exact reference's Dijkstra is
    planning.shortest); its figures are drawn in the background process (``--no-figures`` here)."""
    mods = _top_modules(repo_dir, "plan", "--preset", "chicago-paper", "--method", "seed",
                        "--quiet", "--no-figures", "--out", str(tmp_path / "out"))
    assert "shapely" in mods  # it did plan
    assert not {"scipy", "casadi", "matplotlib", "fastapi", "pymavlink"} & mods, sorted(mods)
