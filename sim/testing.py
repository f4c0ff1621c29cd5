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

Time in tests is simulated time
-------------------------------
A loaded machine slows the sim down (its schedule slips rather than bursts), so a wall-clock
deadline fails on a busy machine and a fast one hides bugs.  Wait on the sim's own clock::

    sim.sim_time_s()                                   # the vehicle's clock (control channel)
    sim.wait_until(lambda s: s["mission_status"] == "complete", sim_s=300,
                   what="mission complete")            # 300 s of *simulated* time
    sim.wait_sim_time(5.0)                             # let 5 simulated seconds pass
    wait_until(lambda: client.get(url).json()["state"] == "done", what="plan done")

:meth:`SimProcess.wait_until` fails only when the sim clock has advanced ``sim_s`` without the
predicate holding, or when the generous wall cap (:func:`wall_cap_s`) is exhausted — the error
says what it waited for, for how long in both clocks, and the last state.  The module-level
:func:`wait_until` does the same for conditions without a sim (HTTP jobs, in-memory links): a
generous wall deadline (scaled by ``GCS_PLANNER_TEST_TIME_FACTOR``, default 1) that names its
condition.  ``lockstep_lead_s`` starts the sim in lockstep (``--lockstep-lead``): it never runs
more than that many simulated seconds ahead of the last packet from the GCS, so a streaming GCS
starved of CPU pauses the vehicle instead of losing it (offboard flights in tests use it).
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
#: Multiplies every wall-clock cap in this module (set it > 1 on a very slow machine).
TIME_FACTOR_ENV = "GCS_PLANNER_TEST_TIME_FACTOR"


def time_factor() -> float:
    """``GCS_PLANNER_TEST_TIME_FACTOR`` (default 1.0): scales wall caps and wall deadlines."""
    try:
        value = float(os.environ.get(TIME_FACTOR_ENV, "1"))
    except ValueError:
        return 1.0
    return value if value >= 1.0 else 1.0


def wall_cap_s(sim_s: float, speedup: float) -> float:
    """A generous wall-time cap for ``sim_s`` simulated seconds at ``speedup``: 30 s plus ten
    times the unloaded wall time (a machine loaded ~8 on 2 cores runs the sim at ~1/4 speed)."""
    return (30.0 + 10.0 * sim_s / max(speedup, 1e-9)) * time_factor()


def wait_until(predicate: Callable[[], Any], *, what: str, wall_s: float = 60.0,
               poll_s: float = 0.05, sim: SimProcess | None = None,
               sim_s: float | None = None) -> Any:
    """Poll ``predicate()`` until it returns something truthy, and return that.

    Without ``sim``: a generous wall deadline ``wall_s`` (× :func:`time_factor`).  With ``sim``
    and ``sim_s``: the deadline is ``sim_s`` seconds of that sim's clock (capped by
    :func:`wall_cap_s`).  Raises ``TimeoutError`` naming ``what`` and both clocks.
    """
    t0 = time.monotonic()
    sim_t0 = sim.sim_time_s() if sim is not None and sim_s is not None else None
    cap = wall_s * time_factor() if sim_t0 is None else max(
        wall_s * time_factor(), wall_cap_s(float(sim_s), sim.speedup))  # type: ignore[union-attr]
    while True:
        value = predicate()
        if value:
            return value
        wall = time.monotonic() - t0
        if sim_t0 is not None:
            elapsed = sim.sim_time_s() - sim_t0  # type: ignore[union-attr]
            if elapsed > float(sim_s):  # type: ignore[arg-type]
                raise TimeoutError(f"timed out waiting for {what}: {elapsed:.1f} s of sim time "
                                   f"(limit {sim_s:g} s), {wall:.1f} s wall")
        if wall > cap:
            raise TimeoutError(f"timed out waiting for {what}: {wall:.1f} s wall (cap {cap:g} s)"
                               + ("" if sim_t0 is None else
                                  f", {sim.sim_time_s() - sim_t0:.1f} s of sim time"))  # type: ignore[union-attr]
        time.sleep(poll_s)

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
    ``sysid``, ``signing_key`` (32 bytes), ``lockstep_lead_s`` (``--lockstep-lead``: at most
    this many sim seconds ahead of the GCS)); ``extra_args`` are passed through verbatim (e.g. ``["--loss-in", "0.2"]``).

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
                 max_wall_s: float = 900.0, log_level: str = "INFO",
                 lockstep_lead_s: float | None = None) -> None:
        self.argv = [
            sys.executable, "-m", "sim", "--connect", "udpin:127.0.0.1:0",
            "--autopilot", autopilot, "--vehicle", vehicle,
            "--home", f"{home[0]!r},{home[1]!r},{home[2]!r}", "--speedup", repr(float(speedup)),
            "--seed", str(seed), "--loss", repr(loss), "--dup", repr(dup),
            "--reorder", repr(reorder), "--latency-ms", repr(latency_ms), "--sysid", str(sysid),
            "--control-port", "0", "--exit-with-parent", "--max-wall-s", repr(max_wall_s),
            "--log-level", log_level, *extra_args,
        ]
        if lockstep_lead_s:
            self.argv += ["--lockstep-lead", repr(float(lockstep_lead_s))]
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
        self._seq = 0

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
    def _request(self, req: dict, timeout_s: float = 20.0) -> dict:
        """One control request; resent every 0.5 s (same ``id``: the sim answers a repeat from
        its cache, so a resent fault is applied once) until answered or ``timeout_s`` (wall,
        generous: a loaded machine may leave the sim without CPU for seconds)."""
        if self._ctl is None:
            raise SimError("sim is not running")
        self._seq += 1
        rid = f"{os.getpid()}-{id(self)}-{self._seq}"
        payload = json.dumps({**req, "id": rid}).encode()
        deadline = time.monotonic() + timeout_s * time_factor()
        while time.monotonic() < deadline:
            self._ctl.sendto(payload, self.control_address)
            self._ctl.settimeout(0.5)
            try:
                while True:
                    data, _ = self._ctl.recvfrom(65535)
                    reply = json.loads(data.decode())
                    if reply.get("id", rid) == rid:  # else a late answer to an earlier request
                        return reply
            except TimeoutError:
                continue
        raise SimError(f"no answer on the control channel to {req!r} in {timeout_s:g} s")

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

    def sim_time_s(self) -> float:
        """The sim's clock (simulated seconds since it started)."""
        return float(self._request({"op": "ping"})["sim_time_s"])

    def wait_sim_time(self, duration_s: float, *, what: str | None = None) -> float:
        """Block until ``duration_s`` simulated seconds have passed; returns the sim time."""
        target = self.sim_time_s() + duration_s
        wait_until(lambda: (t := self.sim_time_s()) >= target and t, sim=self,
                   sim_s=duration_s + 1.0, what=what or f"{duration_s:g} s of sim time")
        return self.sim_time_s()

    def wait_until(self, predicate: Callable[[dict], bool], *, sim_s: float, what: str,
                   poll_s: float = 0.05, wall_cap: float | None = None) -> dict:
        """Poll :meth:`state` until ``predicate(state)``; the deadline is ``sim_s`` seconds of
        *simulated* time (wall cap :func:`wall_cap_s` unless ``wall_cap`` is given).

        Raises ``TimeoutError`` naming ``what``, the elapsed sim and wall time and the last state.
        """
        t0 = time.monotonic()
        cap = wall_cap if wall_cap is not None else wall_cap_s(sim_s, self.speedup)
        st = self.state()
        sim_t0 = float(st["sim_time_s"])
        while not predicate(st):
            sim_elapsed = float(st["sim_time_s"]) - sim_t0
            wall = time.monotonic() - t0
            if sim_elapsed > sim_s or wall > cap:
                raise TimeoutError(
                    f"sim never reached {what}: {sim_elapsed:.1f} s of sim time (limit "
                    f"{sim_s:g} s), {wall:.1f} s wall (cap {cap:g} s); last state: {st}")
            time.sleep(poll_s)
            st = self.state()
        return st

    def wait_for(self, predicate: Callable[[dict], bool], timeout_s: float,
                 poll_s: float = 0.05, what: str = "the expected state") -> dict:
        """Poll :meth:`state` until ``predicate(state)``.

        ``timeout_s`` is what the wait may take on an idle machine in wall seconds; the deadline
        is the sim time that passes in it (``timeout_s × speedup``), so a loaded machine that
        slows the sim down does not fail the wait (see :meth:`wait_until`).
        """
        return self.wait_until(predicate, sim_s=timeout_s * self.speedup, what=what,
                               poll_s=poll_s)
