"""Run the daemon as a real process for tests and benchmarks (``DaemonProcess``).

Starts ``python -m gcs_planner serve`` in its own process group on a free port
(``--listen 127.0.0.1:0``), waits for ``DATA_DIR/daemon.json``, and hands out an ``httpx``
client carrying the token.  ``kill9()`` simulates a crash (SIGKILL to the daemon only: its
planning workers notice and exit on their own); ``stop()`` is the graceful SIGTERM; leaving the
context kills whatever is left of the process group, so nothing outlives a test.

Deadlines here are generous wall times that fit a loaded machine (the daemon shares 2 cores
with planning workers and simulators): HTTP clients wait 60 s for an answer, and every wall
deadline is multiplied by ``GCS_PLANNER_TEST_TIME_FACTOR`` (default 1) when it is set.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import httpx

#: HTTP client timeout (s): generous, since a loaded 2-core machine may starve the daemon.
CLIENT_TIMEOUT_S = 60.0


def time_factor() -> float:
    """``GCS_PLANNER_TEST_TIME_FACTOR`` (>= 1, default 1): scales every wall deadline here."""
    try:
        return max(1.0, float(os.environ.get("GCS_PLANNER_TEST_TIME_FACTOR", "1")))
    except ValueError:
        return 1.0


#: A busy loop that ends by itself after ``argv[1]`` seconds or when its parent is gone.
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


class BusyLoad:
    """``n`` processes spinning on the CPU (a loaded machine for stress tests and benchmarks).

    Each ends by itself after ``max_s`` seconds or when its parent dies, so no spinner outlives
    its run even after a ``kill -9``; :meth:`stop` (or leaving the context) ends them at once.
    """

    def __init__(self, n: int = 4, *, max_s: float = 600.0) -> None:
        if n < 0 or not max_s > 0:
            raise ValueError(f"BusyLoad: n >= 0 and max_s > 0, got {n!r}, {max_s!r}")
        self.n = n
        self.max_s = max_s
        self.procs: list[subprocess.Popen] = []
        self.started_s: float | None = None

    def start(self) -> BusyLoad:
        for _ in range(self.n):
            self.procs.append(subprocess.Popen(
                [sys.executable, "-c", _SPIN, repr(float(self.max_s))], stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        self.started_s = time.monotonic()
        return self

    def stop(self) -> None:
        while self.procs:
            proc = self.procs.pop()
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=5)

    def __enter__(self) -> BusyLoad:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class DaemonProcess:
    """``gcs-planner serve`` in a subprocess.

    Parameters
    ----------
    map_path : Path
    data_dir : Path
    connections : sequence of str
        ``--connect`` strings.
    extra_args : sequence of str
        More ``serve`` flags (``--preset``, ``--auto-upload``...).
    log_path : Path, optional
        Where the daemon's stdout/stderr (JSON log lines) go; default ``DATA_DIR/../daemon-N.log``.
    """

    def __init__(self, map_path: Path, data_dir: Path, *, connections: Sequence[str] = (),
                 extra_args: Sequence[str] = (), log_path: Path | None = None,
                 python: str = sys.executable, env: dict[str, str] | None = None) -> None:
        self.map_path = Path(map_path)
        self.data_dir = Path(data_dir)
        self.connections = list(connections)
        self.extra_args = list(extra_args)
        self.python = python
        self.env = None if env is None else {**os.environ, **env}
        self._log_path = log_path
        self.proc: subprocess.Popen | None = None
        self.starts = 0
        self.url: str | None = None
        self.token: str | None = None
        self.log_paths: list[Path] = []
        self.worker_pids: set[int] = set()

    # ----------------------------------------------------------------- process
    def start(self, timeout_s: float = 120.0) -> DaemonProcess:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        info = self.data_dir / "daemon.json"
        info.unlink(missing_ok=True)
        self.starts += 1
        log_path = self._log_path or self.data_dir.parent / f"daemon-{self.starts}.log"
        self.log_paths.append(log_path)
        cmd = [self.python, "-m", "gcs_planner", "serve", "--map", str(self.map_path),
               "--data-dir", str(self.data_dir), "--listen", "127.0.0.1:0", *self.extra_args]
        for conn in self.connections:
            cmd += ["--connect", conn]
        with open(log_path, "ab") as fh:
            self.proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, start_new_session=True,
                                         env=self.env)
        timeout_s *= time_factor()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.proc.returncode}:\n{self.log_text()}")
            if info.exists():
                try:
                    data = json.loads(info.read_text())
                except ValueError:
                    data = None
                if data and data.get("pid") == self.proc.pid:
                    self.url = data["url"]
                    break
            time.sleep(0.05)
        else:
            self.close()
            raise RuntimeError(f"daemon did not come up in {timeout_s} s:\n{self.log_text()}")
        self.token = (self.data_dir / "api-token").read_text().strip()
        return self

    def log_text(self) -> str:
        return "".join(p.read_text(errors="replace") for p in self.log_paths if p.exists())

    def log_events(self) -> list[dict[str, Any]]:
        out = []
        for line in self.log_text().splitlines():
            line = line.strip()
            if line.startswith("{"):
                try:
                    out.append(json.loads(line))
                except ValueError:
                    pass
        return out

    def client(self, *, token: str | None = "default",
               timeout_s: float = CLIENT_TIMEOUT_S) -> httpx.Client:
        headers = {}
        if token is not None:
            headers["Authorization"] = f"Bearer {self.token if token == 'default' else token}"
        return httpx.Client(base_url=self.url, headers=headers, timeout=timeout_s)

    def children(self) -> list[int]:
        """Pids of live processes in the daemon's process group (the daemon and its workers)."""
        if self.proc is None:
            return []
        pgid = self.proc.pid
        pids = []
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if fields[0] != "Z" and int(fields[2]) == pgid:
                pids.append(int(entry.name))
        return pids

    def kill9(self) -> None:
        """SIGKILL the daemon process only (a crash); its workers must exit by themselves."""
        assert self.proc is not None
        self.worker_pids = {p for p in self.children() if p != self.proc.pid}
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)

    def wait_group_gone(self, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s * time_factor()
        while time.monotonic() < deadline:
            if not self.children():
                return True
            time.sleep(0.1)
        return False

    def stop(self, timeout_s: float = 30.0) -> int:
        """Graceful stop (SIGTERM); returns the exit code."""
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.close()
        return self.proc.returncode

    def close(self) -> None:
        """Kill whatever is left of the process group, and wait (bounded) until it is gone."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        for pid in self.worker_pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        # SIGKILL is delivered asynchronously: a worker can still show as running for a moment.
        self.wait_group_gone(10)

    def __enter__(self) -> DaemonProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_state(client: httpx.Client, url: str, states: Sequence[str], timeout_s: float,
               *, key: str = "state") -> dict[str, Any]:
    """Poll ``url`` until its ``key`` is one of ``states``; returns the last body.

    ``timeout_s`` is a generous wall deadline (× ``GCS_PLANNER_TEST_TIME_FACTOR``); the error
    names the URL, the states waited for and the last body."""
    timeout_s *= time_factor()
    deadline = time.monotonic() + timeout_s
    body: dict[str, Any] = {}
    while time.monotonic() < deadline:
        r = client.get(url)
        if r.status_code == 200:
            body = r.json()
            if body.get(key) in states:
                return body
        time.sleep(0.1)
    raise TimeoutError(f"{url}: {key} not in {list(states)} after {timeout_s} s (last {body})")
