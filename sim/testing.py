"""Python fixture: run ``python -m sim`` as a subprocess on a free UDP port.

>>> with SimProcess(autopilot="px4", vehicle="copter", speedup=10) as sim:   # doctest: +SKIP
...     conn = mavutil.mavlink_connection(sim.gcs_connection, source_system=255)
...     sim.fault("link", loss=0.2)           # 20 % loss both ways from now on
...     sim.fault("reboot", duration_s=1.0)   # silent for 1 s, then back (mission per flavour)
...     print(sim.state()["mode"])

The sim binds ``udpin:127.0.0.1:0`` itself and reports the port it got on its first stdout line,
so there is no race for the port.  ``stop()`` (also on ``__exit__``, at interpreter exit and on
garbage collection) asks the process to stop over the control channel, then terminates and
finally kills it; the sim also runs with ``--exit-with-parent`` and a wall-time limit, so no
process outlives its test.
"""

from __future__ import annotations

import atexit
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import weakref
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

READY_PREFIX = "SIM READY "
_LIVE: weakref.WeakSet[SimProcess] = weakref.WeakSet()


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=3)


@atexit.register
def _kill_all() -> None:
    for sim in list(_LIVE):
        sim.stop()


class SimError(RuntimeError):
    """The sim process failed to start or to answer its control channel."""


class SimProcess:
    """A running ``python -m sim`` (context manager).

    Parameters mirror the CLI flags (``autopilot``, ``vehicle``, ``home`` as (lat, lon, alt_m),
    ``speedup``, ``seed``, ``loss``/``dup``/``reorder``/``latency_ms`` both ways, ``tlog`` path,
    ``sysid``, ``signing_key`` (32 bytes)); ``extra_args`` are passed through verbatim (e.g. ``["--loss-in", "0.2"]``).

    Attributes (after :meth:`start`): ``gcs_connection`` (pymavlink string, ``udpout:127.0.0.1:
    PORT``), ``mavsdk_connection`` (``udpout://127.0.0.1:PORT``), ``port``, ``control_address``,
    ``tlog_path``, ``pid``, ``log_path`` (the sim's stderr).
    """

    def __init__(self, autopilot: str = "ardupilot", vehicle: str = "plane", *,
                 home: tuple[float, float, float] = (41.8781, -87.6298, 180.0),
                 speedup: float = 10.0, seed: int = 0, loss: float = 0.0, dup: float = 0.0,
                 reorder: float = 0.0, latency_ms: float = 0.0, tlog: str | Path | None = None,
                 sysid: int = 1, signing_key: bytes | None = None,
                 extra_args: Sequence[str] = (), startup_timeout_s: float = 30.0,
                 max_wall_s: float = 900.0, log_level: str = "INFO") -> None:
        self.argv = [
            sys.executable, "-m", "sim", "--connect", "udpin:127.0.0.1:0",
            "--autopilot", autopilot, "--vehicle", vehicle,
            "--home", f"{home[0]!r},{home[1]!r},{home[2]!r}", "--speedup", repr(float(speedup)),
            "--seed", str(seed), "--loss", repr(loss), "--dup", repr(dup),
            "--reorder", repr(reorder), "--latency-ms", repr(latency_ms), "--sysid", str(sysid),
            "--control-port", "0", "--exit-with-parent", "--max-wall-s", repr(max_wall_s),
            "--log-level", log_level, *extra_args,
        ]
        if signing_key is not None:
            self.argv += ["--signing-key", bytes(signing_key).hex()]
        self.tlog_path = Path(tlog) if tlog is not None else None
        if self.tlog_path is not None:
            self.argv += ["--tlog", str(self.tlog_path)]
        self.autopilot = autopilot
        self.vehicle = vehicle
        self.sysid = sysid
        self.speedup = float(speedup)
        self.startup_timeout_s = startup_timeout_s
        self.proc: subprocess.Popen | None = None
        self.ready: dict[str, Any] = {}
        self.log_path: Path | None = None
        self._log_fh = None
        self._ctl: socket.socket | None = None

    # --- life cycle ----------------------------------------------------------------------------
    def start(self) -> SimProcess:
        fd, log_name = tempfile.mkstemp(prefix="sim-", suffix=".log")
        os.close(fd)
        self.log_path = Path(log_name)
        self._log_fh = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        repo = Path(__file__).resolve().parents[1]
        env = dict(os.environ)
        env["PYTHONPATH"] = str(repo) + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=self._log_fh,
                                     stdin=subprocess.DEVNULL, env=env, cwd=str(repo))
        _LIVE.add(self)
        weakref.finalize(self, _kill, self.proc)
        assert self.proc.stdout is not None
        deadline = time.monotonic() + self.startup_timeout_s
        line = ""
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline().decode(errors="replace")
            if line.startswith(READY_PREFIX) or not line:
                break
        if not line.startswith(READY_PREFIX):
            self.stop()
            raise SimError(f"sim did not start: {line!r}; log: {self.log_text()[-2000:]}")
        self.ready = json.loads(line[len(READY_PREFIX):])
        self._ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._ctl.bind(("127.0.0.1", 0))
        return self

    def __enter__(self) -> SimProcess:
        return self.start() if self.proc is None else self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """Stop the process (control ``stop``, then SIGTERM, then SIGKILL); its exit code."""
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None and self._ctl is not None:
            try:
                self._request({"op": "stop"}, timeout_s=1.0)
            except (SimError, OSError):
                pass
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                pass
        _kill(proc)
        if proc.stdout is not None:
            proc.stdout.close()
        if self._ctl is not None:
            self._ctl.close()
            self._ctl = None
        if self._log_fh is not None:
            self._log_fh.close()
            self._log_fh = None
        _LIVE.discard(self)
        return proc.returncode

    # --- addresses -----------------------------------------------------------------------------
    @property
    def gcs_connection(self) -> str:
        return self.ready["gcs_connection"]

    @property
    def port(self) -> int:
        return int(self.gcs_connection.rsplit(":", 1)[1])

    @property
    def mavsdk_connection(self) -> str:
        return f"udpout://127.0.0.1:{self.port}"

    @property
    def control_address(self) -> tuple[str, int]:
        host, port = self.ready["control"].rsplit(":", 1)
        return host, int(port)

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_text(self) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return self.log_path.read_text(errors="replace")

    # --- control channel -----------------------------------------------------------------------
    def _request(self, req: dict, timeout_s: float = 3.0) -> dict:
        if self._ctl is None:
            raise SimError("sim is not running")
        payload = json.dumps(req).encode()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._ctl.sendto(payload, self.control_address)
            self._ctl.settimeout(0.5)
            try:
                data, _ = self._ctl.recvfrom(65535)
            except TimeoutError:
                continue
            return json.loads(data.decode())
        raise SimError(f"no answer on the control channel to {req!r}")

    def fault(self, kind: str, **kwargs: Any) -> dict:
        """Inject a fault: ``fault("reboot", duration_s=2.0, keep_mission=None)`` or
        ``fault("link", direction="both"|"in"|"out", loss=.., dup=.., reorder=.., latency_ms=..)``.
        """
        reply = self._request({"op": "fault", "kind": kind, **kwargs})
        if not reply.get("ok"):
            raise SimError(reply.get("error", "fault refused"))
        return reply

    def state(self) -> dict:
        """Snapshot of the vehicle (mode, armed, position, mission/fence counts, faults...)."""
        return self._request({"op": "state"})

    def wait_for(self, predicate: Callable[[dict], bool], timeout_s: float,
                 poll_s: float = 0.05) -> dict:
        """Poll :meth:`state` until ``predicate(state)``; raises ``TimeoutError`` (wall time)."""
        deadline = time.monotonic() + timeout_s
        st = self.state()
        while not predicate(st):
            if time.monotonic() > deadline:
                raise TimeoutError(f"sim state never matched; last: {st}")
            time.sleep(poll_s)
            st = self.state()
        return st
