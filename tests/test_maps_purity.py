"""Core purity: the core (units, frames, maps, planning, trajectory, mission, presets and their
submodules) never imports pymavlink, mavsdk, socket, asyncio, or the shell packages.

Every core module is imported in a fresh subprocess with ``builtins.__import__`` wrapped, so each
import *statement* executed by a ``gcs_planner`` core module is recorded with its importer (a
third-party library such as pyproj importing ``socket`` for its own network code is not the
core's doing and is reported separately).  Afterwards ``sys.modules`` must hold no MAVLink
library and no shell package at all.  A static pass over the source files backs this up
(imports inside functions that did not run are still seen).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import gcs_planner

CORE_PACKAGES = ("gcs_planner.units", "gcs_planner.frames", "gcs_planner.maps",
                 "gcs_planner.planning", "gcs_planner.trajectory", "gcs_planner.mission",
                 "gcs_planner.presets", "gcs_planner.vehicle")
#: never imported by core code
FORBIDDEN_ROOTS = ("pymavlink", "mavsdk", "socket", "asyncio")
FORBIDDEN_PACKAGES = ("gcs_planner.link", "gcs_planner.service", "sim")
#: never present in sys.modules after importing the whole core (whoever imported them)
NEVER_LOADED = ("pymavlink", "mavsdk", "gcs_planner.link", "gcs_planner.service", "sim")

PROBE = r"""
import builtins, importlib, json, pkgutil, sys
events = []
_orig = builtins.__import__
def _spy(name, globals=None, locals=None, fromlist=(), level=0):
    importer = (globals or {}).get("__name__") or ""
    if importer.startswith("gcs_planner"):
        base = name
        if level:
            pkg = (globals or {}).get("__package__") or ""
            parts = pkg.split(".")
            base = ".".join(parts[: len(parts) - level + 1] + ([name] if name else []))
        for full in [base] + [base + "." + f for f in (fromlist or ()) if f != "*"]:
            if (full.split(".")[0] in FORBIDDEN_ROOTS
                    or any(full == p or full.startswith(p + ".") for p in FORBIDDEN_PACKAGES)):
                events.append([full, importer])
    return _orig(name, globals, locals, fromlist, level)
builtins.__import__ = _spy
imported, failed = [], {}
for name in NAMES:
    try:
        mod = importlib.import_module(name)
    except ImportError as exc:
        failed[name] = repr(exc)
        continue
    imported.append(name)
    if getattr(mod, "__path__", None):
        for info in pkgutil.walk_packages(mod.__path__, prefix=name + "."):
            try:
                importlib.import_module(info.name)
                imported.append(info.name)
            except ImportError as exc:
                failed[info.name] = repr(exc)
loaded = sorted(m for m in sys.modules
                if any(m == f or m.startswith(f + ".") for f in NEVER_LOADED))
third_party = sorted(m for m in ("socket", "asyncio") if m in sys.modules)
print(json.dumps({"imported": imported, "failed": failed, "events": events, "loaded": loaded,
                  "third_party": third_party}))
"""


def _probe(names: tuple[str, ...]) -> dict:
    code = (f"NAMES = {names!r}\nFORBIDDEN_ROOTS = {FORBIDDEN_ROOTS!r}\n"
            f"FORBIDDEN_PACKAGES = {FORBIDDEN_PACKAGES!r}\nNEVER_LOADED = {NEVER_LOADED!r}\n"
            + PROBE)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=180, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_core_modules_do_not_import_shell_or_mavlink():
    result = _probe(CORE_PACKAGES)
    assert "gcs_planner.maps.obstacles" in result["imported"]
    assert "gcs_planner.maps.synthetic" in result["imported"]
    assert not result["failed"], f"core modules failed to import: {result['failed']}"
    assert result["events"] == [], f"core modules imported forbidden modules: {result['events']}"
    assert result["loaded"] == [], f"sys.modules holds {result['loaded']} after the core import"


def _core_files() -> list[Path]:
    root = Path(gcs_planner.__file__).parent
    files = [root / "units.py", root / "frames.py", root / "presets.py"]
    for pkg in ("maps", "planning", "trajectory", "mission"):
        files.extend(sorted((root / pkg).rglob("*.py")))
    return [f for f in files if f.exists()]


def test_core_sources_have_no_forbidden_import_statements():
    offenders = []
    for path in _core_files():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for n in names:
                if (n.split(".")[0] in FORBIDDEN_ROOTS
                        or any(n == p or n.startswith(p + ".") for p in FORBIDDEN_PACKAGES)):
                    offenders.append(f"{path.name}:{node.lineno}: {n}")
    assert offenders == []


def test_probe_detects_a_forbidden_import(tmp_path):
    """The probe itself works: a gcs_planner-named module importing socket is caught."""
    pkg = tmp_path / "gcs_planner_probe_fixture"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("import socket\nfrom gcs_planner import service\n")
    code = (f"import sys; sys.path.insert(0, {str(tmp_path)!r})\n"
            f"NAMES = ('gcs_planner_probe_fixture',)\nFORBIDDEN_ROOTS = {FORBIDDEN_ROOTS!r}\n"
            f"FORBIDDEN_PACKAGES = {FORBIDDEN_PACKAGES!r}\nNEVER_LOADED = {NEVER_LOADED!r}\n"
            + PROBE)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    caught = {e[0] for e in result["events"]}
    assert "socket" in caught and "gcs_planner.service" in caught
    assert "gcs_planner.service" in result["loaded"]
