"""First paint of the operator page on the embedded Chicago map, in headless Chromium.

Starts ``gcs-planner serve`` (Chicago map, paper preset) and one headless Chromium, opens the
page with the one-time link, then reloads it ``--runs`` times (the token stays in the tab's
sessionStorage).  "First paint" is the page's own mark ``gcsApp.firstPaintMs``: milliseconds
from the start of the navigation until the map with all its buildings and obstacle outlines
has been drawn (two animation frames after the layers were added).  Also reported: the
browser's first-contentful-paint and, as a same-process baseline, the time of the page's one
big request (``GET /v1/map``) made directly with httpx.  Prints one JSON document.

Writes ``bench/results/web.json`` (or ``--out``) and prints the same JSON, with the machine's load.

Usage: ``python bench/web.py [--runs 7]`` (needs chromium and chromium-driver: ``make browser``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGET_MS = 1000.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "web.json")
    args = ap.parse_args()
    load_start = os.getloadavg()[0]
    from gcs_planner.service.daemon.testing import DaemonProcess
    from gcs_planner.service.daemon.web.testing import Browser, browser_available, one_time_url

    missing = browser_available()
    if missing:
        print(json.dumps({"ok": False, "error": f"headless browser {missing}"}))
        return 1
    from gcs_planner.maps import default_geodata_dir

    chicago = default_geodata_dir() / "chicago_loop.geojson"
    with tempfile.TemporaryDirectory() as tmp, \
            DaemonProcess(chicago, Path(tmp) / "data", extra_args=["--preset", "chicago-paper"]) as d, \
            Browser() as b:
        api = d.client()
        deadline = time.monotonic() + 60
        while api.get("/v1/map").status_code != 200 and time.monotonic() < deadline:
            time.sleep(0.2)
        map_ms = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            r = api.get("/v1/map")
            map_ms.append((time.perf_counter() - t0) * 1000.0)
            assert r.status_code == 200
        url = one_time_url(d.log_text())
        paint, fcp, after_sign_in = [], [], []
        for i in range(args.runs + 1):
            b.driver.get(url if i == 0 else url.split("#", 1)[0])
            b.wait_for(lambda: b.js("return window.gcsApp && gcsApp.ready"), 30, "the page")
            ms = b.js("return gcsApp.firstPaintMs")
            entry = b.js("const e = performance.getEntriesByName('first-contentful-paint');"
                         "return e.length ? e[0].startTime : null;")
            if i == 0:
                first = {"first_paint_ms": ms, "first_contentful_paint_ms": entry}
                continue
            paint.append(ms)
            after_sign_in.append(b.js("return gcsApp.startMs"))
            if entry is not None:
                fcp.append(entry)
        errors = b.console_errors()
    med = statistics.median(paint)
    out = {
        "bench": "web",
        "what": "operator page: navigation start to the Chicago map drawn (ms)",
        "runs": args.runs,
        "first_paint_ms": {"median": round(med, 1), "min": round(min(paint), 1),
                           "max": round(max(paint), 1)},
        "map_drawn_after_sign_in_ms_median": round(statistics.median(after_sign_in), 1),
        "first_contentful_paint_ms_median": round(statistics.median(fcp), 1) if fcp else None,
        "one_time_link_load": first,
        "baseline_get_map_ms_median": round(statistics.median(map_ms), 1),
        "first_paint_over_get_map": round(med / statistics.median(map_ms), 2),
        "target_ms": TARGET_MS,
        "under_target": med < TARGET_MS,
        "console_errors": len(errors),
        "machine": {"cpus": os.cpu_count(), "load_avg_1min_start": load_start,
                    "load_avg_1min_end": os.getloadavg()[0]},
    }
    text = json.dumps(out, indent=1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
