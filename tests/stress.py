"""``pytest --stress``: run the tests while busy processes of the run's own load the machine.

With ``--stress`` the pytest controller (not each xdist worker) starts ``--stress-procs`` (default
4) processes that spin on the CPU, each ending by itself after ``--stress-max-s`` (default
1800 s) even if pytest is killed, and stops them at the end of the session.  Unless ``-m`` is
given, only the integration and simulator tests run (markers ``sim`` and ``integration``).  The
load is real competition for the cores: it checks that no test depends on the machine's speed
(deadlines in simulated time, or generous ones that say what they waited for).
``make test-stress`` runs it; CI runs ``make test``.
"""

from __future__ import annotations

import os
import time

import pytest

from gcs_planner.service.daemon.testing import BusyLoad

_LOAD: list[BusyLoad] = []


def add_options(parser: pytest.Parser) -> None:
    group = parser.getgroup("stress", "load the machine while the tests run")
    group.addoption("--stress", action="store_true",
                    help="start busy processes for the session and run the integration and "
                         "simulator tests (markers sim, integration) under that load")
    group.addoption("--stress-procs", type=int, default=4, metavar="N",
                    help="busy processes with --stress (default 4)")
    group.addoption("--stress-max-s", type=float, default=1800.0, metavar="S",
                    help="each busy process ends by itself after S seconds (default 1800)")


def _is_controller(config: pytest.Config) -> bool:
    return not hasattr(config, "workerinput")


def start_load(config: pytest.Config) -> None:
    if not config.getoption("stress") or not _is_controller(config):
        return
    n = max(0, int(config.getoption("stress_procs")))
    _LOAD.append(BusyLoad(n, max_s=float(config.getoption("stress_max_s"))).start())
    config.stash[_STARTED] = (time.monotonic(), os.getloadavg()[0])


def stop_load() -> None:
    while _LOAD:
        _LOAD.pop().stop()


def select(config: pytest.Config, items: list[pytest.Item]) -> None:
    """With --stress and no -m: keep the sim and integration tests only."""
    if not config.getoption("stress") or config.getoption("markexpr"):
        return
    keep, drop = [], []
    for item in items:
        (keep if item.get_closest_marker("sim") or item.get_closest_marker("integration")
         else drop).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


def report_header(config: pytest.Config) -> str | None:
    if not config.getoption("stress"):
        return None
    return (f"stress: {sum(load.n for load in _LOAD)} busy processes started by this run "
            f"(each ends after {config.getoption('stress_max_s'):g} s), "
            f"load average {os.getloadavg()[0]:.1f} at start")


def summary(config: pytest.Config) -> str | None:
    started = config.stash.get(_STARTED, None)
    if started is None:
        return None
    t0, load0 = started
    return (f"stress: {config.getoption('stress_procs')} busy processes for "
            f"{time.monotonic() - t0:.0f} s; load average {load0:.1f} at start, "
            f"{os.getloadavg()[0]:.1f} at the end")


_STARTED = pytest.StashKey[tuple[float, float]]()
