"""The built wheel works on its own: installed into a fresh venv, run from a temporary directory
(no repository on the path), ``plan --preset chicago-paper`` and ``demo --no-fly`` find the
embedded map as package data.

The fresh venv takes the third-party dependencies from this environment's site-packages through a
``.pth`` line (installing casadi and friends again would only test pip); the project itself comes
only from the wheel, which the test checks.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]


def _run(argv, cwd, timeout=900, env=None):
    proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env)
    assert proc.returncode == 0, f"{argv} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed():
    # a directory of our own: pytest's numbered temporary folders are pruned by other sessions
    with tempfile.TemporaryDirectory(prefix="gcs-planner-wheel-") as name:
        yield _install(Path(name))


def _install(tmp: Path):
    # build from a copy, so the build leaves nothing in the repository
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for item in ("gcs_planner", "sim"):
        shutil.copytree(REPO / item, src / item, ignore=ignore)
    for item in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / item, src / item)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"),
          str(src)], cwd=tmp)
    wheels = list((tmp / "dist").glob("gcs_planner-*.whl"))
    assert len(wheels) == 1, wheels
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=tmp).stdout.strip())
    # dependencies from this environment (a plain path: its editable-install hooks stay off)
    (site / "zz_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q",
          str(wheels[0])], cwd=tmp)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["MPLBACKEND"] = "Agg"
    return env_dir, tmp / "work", env


def test_the_wheel_holds_the_map_and_runs_from_anywhere(installed):
    env_dir, work, env = installed
    work.mkdir(exist_ok=True)
    where = _run([str(env_dir / "bin" / "python"), "-c",
                  "import gcs_planner, gcs_planner.presets as p; print(gcs_planner.__file__); "
                  "print(p.geodata_dir() / p.CHICAGO_PAPER.map_file)"], cwd=work, env=env)
    pkg, map_file = where.stdout.split()
    assert Path(pkg).is_relative_to(env_dir), f"gcs_planner imported from {pkg}, not the wheel"
    assert Path(map_file).is_relative_to(env_dir) and Path(map_file).is_file()
    _run([str(env_dir / "bin" / "gcs-planner"), "plan", "--preset", "chicago-paper",
          "--method", "seed", "--out", "plan", "--quiet"], cwd=work, env=env)
    plan = json.loads((work / "plan" / "plan.json").read_text())
    assert plan["status"] == "ok" and plan["map"].startswith(str(env_dir))


def test_the_installed_demo_runs_without_the_repository(installed):
    env_dir, work, env = installed
    work.mkdir(exist_ok=True)
    proc = _run([str(env_dir / "bin" / "gcs-planner"), "demo", "--no-fly", "--out", "demo"],
                cwd=work, env=env)
    assert "Table 2" in proc.stdout
    assert (work / "demo" / "report.md").is_file()
    assert (work / "demo" / "scenario2" / "mission.plan").is_file()
