"""The demo's last step: fly a plan in the built-in SITL and compare planned with flown.

The SITL is started as a separate process (``python -m sim``); the package never imports
``sim``.  The flight is recorded to a tlog by the sim, read back with the replay reader and
compared with the plan (cross-track error, obstacle distance).
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from gcs_planner.errors import LinkError

log = logging.getLogger(__name__)

READY_PREFIX = "SIM READY "


class SitlProcess:
    """``python -m sim`` on a free UDP port of 127.0.0.1 (context manager)."""

    def __init__(self, *, autopilot: str, vehicle: str, home: tuple[float, float, float],
                 speedup: float, tlog: Path | None, startup_timeout_s: float = 30.0,
                 max_wall_s: float = 600.0) -> None:
        self.argv = [
            sys.executable, "-m", "sim", "--connect", "udpin:127.0.0.1:0",
            "--autopilot", autopilot, "--vehicle", vehicle,
            "--home", f"{home[0]!r},{home[1]!r},{home[2]!r}", "--speedup", repr(float(speedup)),
            "--exit-with-parent", "--max-wall-s", repr(max_wall_s), "--log-level", "WARNING",
        ]
        if tlog is not None:
            self.argv += ["--tlog", str(tlog)]
        self.startup_timeout_s = startup_timeout_s
        self.proc: subprocess.Popen | None = None
        self.ready: dict = {}

    def __enter__(self) -> SitlProcess:
        repo = Path(__file__).resolve().parents[2]
        env = dict(os.environ)
        env["PYTHONPATH"] = str(repo) + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
                                     env=env)
        assert self.proc.stdout is not None
        deadline = time.monotonic() + self.startup_timeout_s
        line = ""
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline().decode(errors="replace")
            if not line or line.startswith(READY_PREFIX):
                break
        if not line.startswith(READY_PREFIX):
            self.__exit__(None, None, None)
            raise LinkError(f"the SITL did not start ({line.strip() or 'no output'})")
        self.ready = json.loads(line[len(READY_PREFIX):])
        return self

    @property
    def gcs_connection(self) -> str:
        return self.ready["gcs_connection"]

    def __exit__(self, *exc) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self.proc = None


def fly_in_sitl(plan_dir: Path, out_dir: Path, *, autopilot: str = "ardupilot",
                vehicle: str = "copter", mode: str = "mission", speedup: float = 50.0,
                progress: Callable[[str], None] | None = None) -> dict:
    """Upload ``plan_dir``'s mission (and fence) to a fresh SITL, fly it, compare with the plan.

    Returns a JSON-ready summary: items reached, max cross-track error, min obstacle distance.
    """
    from gcs_planner.link.plan_source import load_plan
    from gcs_planner.link.preflight import plan_profile, run_preflight
    from gcs_planner.link.session import VehicleSession
    from gcs_planner.link.vehicle import mission_complete_seq
    from gcs_planner.link.watch import (
        FlightWatch,
        apply_link_loss_failsafe,
        apply_rtl_altitude,
        watch_settings,
    )
    from gcs_planner.mission.items import Firmware, VehicleKind
    from gcs_planner.plan import read_bundle
    from gcs_planner.replay.conformance import compare_flight
    from gcs_planner.replay.logread import read_log

    say = progress or (lambda m: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tlog = out_dir / "flight.tlog"
    planned = read_bundle(plan_dir, mission=False)
    home = (planned.query.start.lat_deg, planned.query.start.lon_deg, 180.0)
    firmware = Firmware.parse(autopilot)
    kind = VehicleKind.parse(vehicle)
    t0 = time.perf_counter()
    with SitlProcess(autopilot=autopilot, vehicle=vehicle, home=home, speedup=speedup,
                     tlog=tlog) as sitl:
        say(f"SITL up on {sitl.gcs_connection} (speedup {speedup:g}x)")
        with VehicleSession.connect(sitl.gcs_connection, firmware=firmware,
                                    vehicle=kind) as session:
            plan = load_plan(plan_dir, firmware=firmware, vehicle=kind)
            session.adopt_plan(plan)
            # the same checks as `fly`: refused (PreflightFailed) unless every check passes
            preflight = run_preflight(session, plan, plan_profile(plan), with_fence=True)
            for line in preflight.lines():
                say(f"pre-flight {line}")
            preflight.enforce()
            watch = FlightWatch(session, plan, watch_settings(plan, profile=plan_profile(plan)))
            say(f"flight watch: {watch.describe()}")
            line = session.set_loiter_radius(watch.settings.hold_radius_m)
            if line:
                say(line)
            for line, _ in (apply_link_loss_failsafe(session, watch.settings),
                            apply_rtl_altitude(session, plan)):
                say(line)
            results = session.upload(plan, fence=True, verify=True)
            say(f"uploaded and read back: {', '.join(_describe(r) for r in results)}")
            n_items = len(plan.mission.items)
            last = {"n": -1}

            def on_progress(ev) -> None:
                if ev.reached is not None and ev.reached > last["n"]:
                    last["n"] = ev.reached
                    say(f"item {ev.reached} of {n_items - 1} reached")

            try:
                if mode == "mission":
                    reached = session.fly_mission(plan.mission, progress=on_progress,
                                                  stall_timeout_s=120.0, watch=watch)
                else:
                    session.fly_offboard(plan, time_scale=speedup, watch=watch)
                    reached = []
            finally:
                watched = watch.summary().to_json()
                say(f"flight watch: max cross-track {watched['max_cross_track_m']:.1f} m, "
                    f"min obstacle distance {watched['min_obstacle_distance_m'] or 0:.1f} m, "
                    f"{watched['fence_breaches']} fence breaches, "
                    f"{len(watched['events'])} events")
    wall = time.perf_counter() - t0
    report = read_log(tlog)
    conf = compare_flight(plan_dir, report)
    cj = conf.to_json()
    summary = {
        "ok": True,
        "autopilot": autopilot,
        "vehicle": vehicle,
        "mode": mode,
        "speedup": speedup,
        "wall_time_s": round(wall, 2),
        "items_total": n_items,
        "items_reached": len(set(reached)),
        # an RTL end: the item before the RTL item (the vehicle then returns on its own)
        "last_item_reached": bool(reached) and max(reached) >= mission_complete_seq(plan.mission),
        "end_action": planned.query.end_action,
        "preflight": preflight.to_json(),
        "watch": watched,
        "max_cross_track_m": cj["cross_track_m"]["max"],
        "rms_cross_track_m": cj["cross_track_m"]["rms"],
        "min_obstacle_distance_m": cj["min_obstacle_distance_m"],
        "planned_clearance_m": cj["planned_clearance_m"],
        # the flown plan's own clearance: the optimal path's when it verified, else the seed's
        "planned_path_clearance_m": planned.path_clearance_m,
        "planned_duration_s": cj["planned_duration_s"],
        "flown_duration_s": cj["flown_duration_s"],
        "reached_goal": cj["reached_goal"],
        "tlog": str(tlog),
        "conformance": cj,
    }
    (out_dir / "flight.json").write_text(json.dumps(summary, indent=2))
    from gcs_planner.figures.replay import plot_conformance
    from gcs_planner.replay.conformance import load_planned_route

    plot_conformance(out_dir / "planned_vs_flown.png", load_planned_route(plan_dir), conf,
                     report.main_track(),
                     title=f"SITL flight ({autopilot} {vehicle}, {mode} mode): planned vs flown")
    summary["figure"] = f"{out_dir.name}/planned_vs_flown.png"
    return summary


def _describe(result) -> str:
    kind = getattr(getattr(result, "mission_type", None), "name", "mission").lower()
    n = getattr(result, "count", None) or getattr(result, "items_sent", None)
    ok = "verified" if getattr(result, "verified", False) else "not verified"
    return f"{kind} {n} items {ok}" if n is not None else f"{kind} {ok}"
