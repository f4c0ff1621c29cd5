"""Daemon throughput: N plan requests submitted at once to a real ``gcs-planner serve``.

Starts the daemon (real plan pipeline, ``--preset chicago-paper``, map triangulated once per
worker) in a subprocess on a free port, POSTs N requests concurrently, polls until every one
has ended, and prints JSON: wall time, plans per second, per-plan latency (queue + planning)
median/p95, states, and the planning time of one request in-process for an in-run ratio
(throughput vs. one process planning serially).

    .venv/bin/python bench/service.py [--n 50] [--method seed] [--workers 2] [--figures]

``--post-latency``: the answer time of ``POST /v1/plans`` (accept, persist, 202) while both
planning workers are busy with optimal plans, first as the machine is, then with ``--load``
(default 4) busy processes started by the bench (each bounded to ``--load-max-s``).  Prints JSON
and writes ``bench/results/service_post_latency.json``: median/p95/max per phase, the share
under 100 ms, and in how many samples both workers were planning.

    .venv/bin/python bench/service.py --post-latency [--posts 60] [--load 4]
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

from gcs_planner.maps import default_geodata_dir  # noqa: E402
from gcs_planner.service.daemon.testing import BusyLoad, DaemonProcess  # noqa: E402

#: Optimal plans of the speed scenario (corridor blending: the longest request) keep the workers
#: busy while the POST latency is measured.
BUSY_REQUEST = {"preset": "chicago-paper", "method": "optimal", "scenario": "speed",
                "options": {"figures": False}}


def _request(method: str, figures: bool, i: int) -> dict:
    # the paper's query, with the goal nudged so no two requests are identical
    return {"preset": "chicago-paper", "method": method, "start": f"{61 + (i % 5)}m,61m",
            "goal": "801.6m,807.7m", "options": {"figures": figures}}


def serial_baseline_s(method: str, figures: bool, repeats: int = 3) -> float:
    """Median in-process time of one plan with a prebuilt context (no daemon)."""
    from gcs_planner.service.daemon import planwork

    map_path = str(default_geodata_dir() / "chicago_loop.geojson")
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


def _planning(client) -> int:
    return len(client.get("/v1/plans", params={"state": "planning"}).json()["plans"])


def post_latency_phase(workers: int, posts: int, load: int, load_max_s: float) -> dict:
    """POST latencies (s) with both workers busy, under ``load`` extra busy processes."""
    with tempfile.TemporaryDirectory() as tmp, BusyLoad(load, max_s=load_max_s):
        d = DaemonProcess(default_geodata_dir() / "chicago_loop.geojson", Path(tmp) / "data",
                          extra_args=["--preset", "chicago-paper", "--workers", str(workers)])
        with d:
            client = d.client()
            queued = [client.post("/v1/plans", json=BUSY_REQUEST).json()["id"]
                      for _ in range(4 * workers)]
            t_wait = time.monotonic()
            while _planning(client) < workers:
                if time.monotonic() - t_wait > 300:
                    raise RuntimeError("the planning workers never became busy")
                time.sleep(0.1)
            lat, busy, codes = [], 0, {}
            for i in range(posts):
                if _planning(client) < workers:  # keep the queue of long plans filled
                    queued += [client.post("/v1/plans", json=BUSY_REQUEST).json()["id"]
                               for _ in range(workers)]
                busy += _planning(client) >= workers
                t0 = time.perf_counter()
                r = client.post("/v1/plans", json=_request("seed", False, i))
                lat.append(time.perf_counter() - t0)
                codes[r.status_code] = codes.get(r.status_code, 0) + 1
                time.sleep(0.05)
            load_avg = os.getloadavg()[0]
            d.stop()
    lat_sorted = sorted(lat)
    return {"extra_busy_processes": load, "posts": posts,
            "status_codes": {str(k): v for k, v in codes.items()},
            "samples_with_all_workers_planning": busy,
            "load_average_1m": round(load_avg, 2),
            "latency_ms": {"median": round(1e3 * statistics.median(lat), 1),
                           "p95": round(1e3 * lat_sorted[int(0.95 * (len(lat) - 1))], 1),
                           "max": round(1e3 * lat_sorted[-1], 1)},
            "share_within_100ms": round(sum(x <= 0.1 for x in lat) / len(lat), 3)}


def post_latency_main(args) -> int:
    phases = [post_latency_phase(args.workers, args.posts, 0, args.load_max_s),
              post_latency_phase(args.workers, args.posts, args.load, args.load_max_s)]
    out = {"bench": "service_post_latency", "workers": args.workers,
           "cpu_count": os.cpu_count(), "target_ms": 100, "phases": phases,
           "p95_ratio_loaded_over_as_is": round(phases[1]["latency_ms"]["p95"]
                                                / max(phases[0]["latency_ms"]["p95"], 1e-9), 3)}
    text = json.dumps(out, indent=2)
    out_path = REPO / "bench" / "results" / "service_post_latency.json"
    out_path.write_text(text + "\n")
    print(text)
    return 0 if all(set(p["status_codes"]) == {"202"} for p in phases) else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--method", choices=["seed", "optimal"], default="seed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--figures", action="store_true", help="also render plan.png/states.png")
    ap.add_argument("--timeout-s", type=float, default=600.0)
    ap.add_argument("--post-latency", action="store_true",
                    help="measure POST /v1/plans latency with busy workers, without and with load")
    ap.add_argument("--posts", type=int, default=60)
    ap.add_argument("--load", type=int, default=4, help="busy processes in the loaded phase")
    ap.add_argument("--load-max-s", type=float, default=300.0,
                    help="each busy process ends by itself after this long")
    args = ap.parse_args(argv)
    if args.post_latency:
        return post_latency_main(args)

    with tempfile.TemporaryDirectory() as tmp:
        d = DaemonProcess(default_geodata_dir() / "chicago_loop.geojson", Path(tmp) / "data",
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
