"""MAVProxy (the PyPI package, ``mavproxy.py``) as ground station: it connects, ``wp load`` of a
QGC WPL 110 file uploads it, ``wp list`` reads it back.

MAVProxy is driven through its interactive prompt on a pipe; each command is sent only after
the output line that shows the previous step finished, so the test waits on events, not sleeps.
"""

from __future__ import annotations

import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sim, pytest.mark.slow]

SQUARE = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t47.397742\t8.545594\t20.000000\t1
2\t0\t3\t16\t0\t0\t0\t0\t47.398642\t8.545594\t20.000000\t1
3\t0\t3\t16\t0\t0\t0\t0\t47.398642\t8.546494\t25.000000\t1
4\t0\t3\t16\t0\t0\t0\t0\t47.397742\t8.546494\t25.000000\t1
5\t0\t3\t20\t0\t0\t0\t0\t0.000000\t0.000000\t0.000000\t1
"""


def _mavproxy() -> str:
    exe = Path(sys.executable).with_name("mavproxy.py")
    if exe.exists():
        return str(exe)
    found = shutil.which("mavproxy.py")
    # MAVProxy is a test dependency (pyproject [test]): its absence is a failure, not a skip
    assert found, "mavproxy.py is not installed (pip install -e '.[test]')"
    return found


def test_mavproxy_wp_load_and_list(sim_factory, tmp_path):
    sim = sim_factory("ardupilot", "copter", speedup=5.0, home=(47.397742, 8.545594, 488.0))
    wpl = tmp_path / "square.waypoints"
    wpl.write_text(SQUARE)
    proc = subprocess.Popen(
        [sys.executable, _mavproxy(), f"--master={sim.gcs_connection}",
         f"--state-basedir={tmp_path}", f"--logfile={tmp_path / 'mavproxy.tlog'}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=tmp_path,
        env={**os.environ, "TERM": "dumb"})
    lines: queue.Queue[str] = queue.Queue()
    seen: list[str] = []

    def reader() -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            lines.put(raw.decode(errors="replace"))

    threading.Thread(target=reader, daemon=True).start()

    def expect(fragment: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            seen.append(line)
            if fragment in line:
                return
        raise AssertionError(f"MAVProxy never printed {fragment!r}; output:\n{''.join(seen)}")

    def send(cmd: str) -> None:
        assert proc.stdin is not None
        proc.stdin.write((cmd + "\n").encode())
        proc.stdin.flush()

    try:
        expect("online system 1", 30.0)
        send(f"wp load {wpl}")
        expect("Sent all 6 waypoints", 30.0)
        expect("ACCEPTED", 15.0)
        send("wp list")
        expect("Saved 6 waypoints", 30.0)
    finally:
        if proc.poll() is None:
            send("exit")
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
    listed = [ln.split() for ln in seen if ln.strip()[:2] in ("16", "22", "20")]
    assert [row[0] for row in listed[-6:]] == ["16", "22", "16", "16", "16", "20"]
    assert sim.state()["mission_count"] == 6
