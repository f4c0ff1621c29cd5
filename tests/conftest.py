"""Shared test configuration.

``SHARED_DIR`` is the read-only ``../shared`` folder beside the repository (real Chicago footprints,
recorded MAVLink logs).  Tests that need it use the ``shared_dir`` fixture, which skips with a clear
reason only when the folder is absent (CI always has it).

``--stress`` (``make test-stress``) loads the machine with busy processes of the run's own while
the integration and simulator tests run: see ``tests/stress.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import stress

REPO_DIR = Path(__file__).resolve().parents[1]
SHARED_DIR = Path(os.environ.get("GCS_PLANNER_SHARED", REPO_DIR.parent / "shared"))
GEODATA_DIR = REPO_DIR / "geodata"

pytest_plugins = ["fixtures_sim"]


def pytest_addoption(parser: pytest.Parser) -> None:
    stress.add_options(parser)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "integration: real processes, sockets or HTTP between "
                                       "components (run by --stress with the sim tests)")
    stress.start_load(config)


def pytest_unconfigure(config: pytest.Config) -> None:
    stress.stop_load()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    stress.select(config, items)


def pytest_report_header(config: pytest.Config) -> str | None:
    return stress.report_header(config)


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    line = stress.summary(config)
    if line:
        terminalreporter.write_line(line)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The ``../shared`` folder (skips with a reason when it is absent)."""
    if not SHARED_DIR.is_dir():
        pytest.skip(f"../shared is absent (looked at {SHARED_DIR}); real data tests need it")
    return SHARED_DIR


@pytest.fixture(scope="session")
def repo_dir() -> Path:
    return REPO_DIR
