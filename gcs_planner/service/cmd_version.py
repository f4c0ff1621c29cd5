"""``gcs-planner version``: versions of gcs-planner and its key dependencies."""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import platform

import gcs_planner

KEY_DEPENDENCIES = (
    "numpy", "scipy", "shapely", "pyproj", "matplotlib", "casadi", "pythoncdt",
    "pymavlink", "pyulog", "fastapi", "uvicorn", "mavsdk",
)


def dependency_versions() -> dict[str, str]:
    """Installed versions of the key dependencies (``"not installed"`` where absent)."""
    out: dict[str, str] = {}
    for name in KEY_DEPENDENCIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("version", help="versions of gcs-planner and its key dependencies")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    info = {"gcs_planner": gcs_planner.__version__, "python": platform.python_version()}
    info.update(dependency_versions())
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        width = max(len(k) for k in info)
        for key, value in info.items():
            print(f"{key:<{width}}  {value}")
    return 0
