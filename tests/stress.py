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
import subprocess
import sys
import time

import pytest

#: A busy loop that exits by itself after ``max_s`` or when its parent (pytest) is gone.
_SPIN = """
import os, sys, time
end = time.monotonic() + float(sys.argv[1])
parent = os.getppid()
n = 0
while time.monotonic() < end:
    n += 1
    if n % 200000 == 0 and os.getppid() != parent:
        break
"""

_PROCS: list[subprocess.Popen] = []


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
    max_s = float(config.getoption("stress_max_s"))
    for _ in range(n):
        _PROCS.append(subprocess.Popen([sys.executable, "-c", _SPIN, repr(max_s)],
                                       stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL))
    config.stash[_STARTED] = (time.monotonic(), os.getloadavg()[0])


def stop_load() -> None:
    while _PROCS:
        proc = _PROCS.pop()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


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
    return (f"stress: {len(_PROCS)} busy processes started by this run "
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
