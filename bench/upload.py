"""Upload benchmark: verified upload (upload, download, compare) of the Chicago plan.

Prints one JSON document:

* ``memory``: the mission protocol client against the in-memory scripted vehicle in this process
  (no network, fake clock) — the in-run baseline: protocol and encoding cost only;
* ``sitl``: the same client over real UDP on 127.0.0.1 to the built-in SITL (``python -m sim``),
  mission and fence on a clean link; the mission alone on a clean link and at 20 % loss both
  ways (retries at work: every lost packet costs the protocol's 1.5 s timeout).

Each figure is the median (with min and max) of ``--runs`` uploads; ratios are against the
in-memory baseline of the same run.

Usage: ``python bench/upload.py [--runs N] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from gcs_planner.link.fake_vehicle import ScriptedVehicle
from gcs_planner.link.memory import FakeClock, MemoryTransport
from gcs_planner.link.mission_client import MissionClient
from gcs_planner.link.plan_source import load_plan
from gcs_planner.link.session import VehicleSession
from gcs_planner.mission.items import Firmware, MissionType, VehicleKind
from gcs_planner.service.demo_flight import SitlProcess
from gcs_planner.service.pipeline import run_plan
from gcs_planner.service.request import Method, chicago_paper_request


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values),
            "runs": len(values)}


def bench_memory(plan, runs: int) -> dict:
    times = []
    for _ in range(runs):
        gcs, veh = MemoryTransport.pair(FakeClock())
        ScriptedVehicle(veh)
        client = MissionClient(gcs, target_system=1)
        t0 = time.perf_counter()
        client.upload_verified(plan.mission.items, firmware=Firmware.ARDUPILOT)
        if plan.fence is not None:
            client.upload_verified(plan.fence.items, MissionType.FENCE)
        times.append(time.perf_counter() - t0)
    return _stats(times)


def bench_sitl(plan_dir: Path, runs: int, loss: float, *, fence: bool = True) -> dict:
    times, retries = [], []
    for k in range(runs):
        args = dict(autopilot="ardupilot", vehicle="copter", home=(41.8804, -87.6372, 180.0),
                    speedup=1.0, tlog=None)
        sitl = SitlProcess(**args)
        if loss:
            sitl.argv += ["--loss", repr(loss), "--seed", str(k)]
        with sitl, VehicleSession.connect(sitl.gcs_connection, firmware=Firmware.ARDUPILOT,
                                          vehicle=VehicleKind.COPTER) as session:
            plan = load_plan(plan_dir, firmware=Firmware.ARDUPILOT, vehicle=VehicleKind.COPTER)
            t0 = time.perf_counter()
            results = session.upload(plan, fence=fence, verify=True)
            times.append(time.perf_counter() - t0)
            retries.append(sum(int(getattr(r, "retries", 0) or 0) for r in results))
            if not all(getattr(r, "verified", False) for r in results):
                raise SystemExit(f"upload not verified: {results}")
    out = _stats(times)
    out["retries_median"] = statistics.median(retries)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="3 runs, no lossy link")
    args = ap.parse_args()
    runs = 3 if args.quick else args.runs
    with tempfile.TemporaryDirectory() as tmp:
        plan_dir = Path(tmp) / "plan"
        run_plan(chicago_paper_request(method=Method.SEED), plan_dir, write_figures=False)
        plan = load_plan(plan_dir, firmware=Firmware.ARDUPILOT)
        n_items = len(plan.mission.items)
        n_fence = len(plan.fence.items) if plan.fence is not None else 0
        memory = bench_memory(plan, runs)
        clean = bench_sitl(plan_dir, runs, 0.0)
        result = {
            "benchmark": "upload",
            "machine": {"python": platform.python_version(), "machine": platform.machine()},
            "mission_items": n_items,
            "fence_items": n_fence,
            "memory_s": memory,
            "sitl_clean_s": clean,
            "sitl_clean_over_memory": clean["median"] / memory["median"],
        }
        if not args.quick:
            # at 20 % loss each lost packet costs a 1.5 s protocol timeout: the mission alone
            # (not the 234-item fence) keeps this part to about a minute
            clean_mission = bench_sitl(plan_dir, runs, 0.0, fence=False)
            lossy = bench_sitl(plan_dir, runs, 0.2, fence=False)
            result["sitl_clean_mission_only_s"] = clean_mission
            result["sitl_loss20_mission_only_s"] = lossy
            result["sitl_loss20_over_clean_mission_only"] = lossy["median"] / clean_mission["median"]
    json.dump(result, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
