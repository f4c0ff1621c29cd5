"""Shared test configuration.

``SHARED_DIR`` is the read-only ``../shared`` folder beside the repository (real Chicago footprints,
recorded MAVLink logs).  Tests that need it use the ``shared_dir`` fixture, which skips with a clear
reason only when the folder is absent (CI always has it).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_DIR = Path(__file__).resolve().parents[1]
SHARED_DIR = Path(os.environ.get("GCS_PLANNER_SHARED", REPO_DIR.parent / "shared"))
GEODATA_DIR = REPO_DIR / "geodata"

pytest_plugins = ["fixtures_sim"]


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The ``../shared`` folder (skips with a reason when it is absent)."""
    if not SHARED_DIR.is_dir():
        pytest.skip(f"../shared is absent (looked at {SHARED_DIR}); real data tests need it")
    return SHARED_DIR


@pytest.fixture(scope="session")
def repo_dir() -> Path:
    return REPO_DIR
