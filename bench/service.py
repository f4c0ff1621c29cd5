"""Daemon throughput: N plan requests submitted at once to a real ``gcs-planner serve``.

Starts the daemon (real plan pipeline, ``--preset chicago-paper``, map triangulated once per
worker) in a subprocess on a free port, POSTs N requests concurrently, polls until every one
has ended, and prints JSON: wall time, plans per second, per-plan latency (queue + planning)
median/p95, states, and the planning time of one request in-process for an in-run ratio
(throughput vs. one process planning serially).

    .venv/bin/python bench/service.py [--n 50] [--method seed] [--workers 2] [--figures]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gcs_planner.service.daemon.testing import DaemonProcess  # noqa: E402


def _request(method: str, figures: bool, i: int) -> dict:
    # the paper's query, with the goal nudged so no two requests are identical
    return {"preset": "chicago-paper", "method": method, "start": f"{61 + (i % 5)}m,61m",
            "goal": "801.6m,807.7m", "options": {"figures": figures}}


def serial_baseline_s(method: str, figures: bool, repeats: int = 3) -> float:
    """Median in-process time of one plan with a prebuilt context (no daemon)."""
    from gcs_planner.service.daemon import planwork

    map_path = str(REPO / "geodata" / "chicago_loop.geojson")
    contexts = planwork.load_context(map_path, "chicago-paper")
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            req = {**_request(method, figures, i), "preset": "chicago-paper"}
            from gcs_planner.service.daemon.models import PlanRequestBody

            body = PlanRequestBody.model_validate(req).normalized()
            t0 = time.perf_counter()
            planwork.run_request(contexts, body, Path(tmp) / str(i), lambda p: None)
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--method", choices=["seed", "optimal"], default="seed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--figures", action="store_true", help="also render plan.png/states.png")
    ap.add_argument("--timeout-s", type=float, default=600.0)
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        d = DaemonProcess(REPO / "geodata" / "chicago_loop.geojson", Path(tmp) / "data",
                          extra_args=["--preset", "chicago-paper", "--workers", str(args.workers)])
        t_start = time.perf_counter()
        with d:
            t_up = time.perf_counter() - t_start
            client = d.client(timeout_s=30)
            t0 = time.perf_counter()
            with cf.ThreadPoolExecutor(max_workers=16) as pool:
                ids = list(pool.map(lambda i: client.post(
                    "/v1/plans", json=_request(args.method, args.figures, i)).json()["id"],
                    range(args.n)))
            t_submitted = time.perf_counter() - t0
            pending = set(ids)
            bodies = {}
            deadline = time.monotonic() + args.timeout_s
            while pending and time.monotonic() < deadline:
                listing = client.get("/v1/plans").json()["plans"]
                for p in listing:
                    if p["id"] in pending and p["state"] in ("done", "failed", "interrupted"):
                        pending.discard(p["id"])
                if pending:
                    time.sleep(0.25)
            wall = time.perf_counter() - t0
            for pid in ids:
                bodies[pid] = client.get(f"/v1/plans/{pid}").json()
            rc = d.stop()
    latencies = [b["updated_s"] - b["created_s"] for b in bodies.values()]
    states: dict[str, int] = {}
    for b in bodies.values():
        states[b["state"]] = states.get(b["state"], 0) + 1
    baseline = serial_baseline_s(args.method, args.figures)
    done = states.get("done", 0)
    out = {
        "bench": "service",
        "n_requests": args.n,
        "method": args.method,
        "figures": args.figures,
        "workers": args.workers,
        "cpu_count": os.cpu_count(),
        "daemon_startup_s": round(t_up, 3),
        "submit_all_s": round(t_submitted, 3),
        "wall_s": round(wall, 3),
        "throughput_plans_per_s": round(done / wall, 3) if wall > 0 else None,
        "latency_s": {"median": round(statistics.median(latencies), 3),
                      "p95": round(sorted(latencies)[int(0.95 * (len(latencies) - 1))], 3),
                      "max": round(max(latencies), 3)},
        "states": states,
        "unfinished": len(pending),
        "serial_in_process_s_per_plan": round(baseline, 4),
        "speedup_vs_serial": round(baseline * done / wall, 3) if wall > 0 else None,
        "daemon_exit_code": rc,
    }
    print(json.dumps(out, indent=2))
    return 0 if not pending and done == args.n else 1


if __name__ == "__main__":
    raise SystemExit(main())
