"""Run every benchmark and write one JSON with all their figures.

Runs ``bench/seed.py``, ``bench/ocp.py`` (with ``--scaling``), ``bench/fresh.py``, ``bench/upload.py`` and ``bench/web.py`` (each prints one JSON document)
as separate processes, so one's warm caches do not flatter another, and writes
``bench/results/all.json`` (or ``--out``) with the machine, versions and every figure.

Usage: ``python bench/run_all.py [--quick] [--out FILE]`` (``make bench`` runs it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = ("seed", "ocp", "fresh", "upload", "web")


def run_one(name: str, quick: bool) -> dict:
    argv = [sys.executable, str(HERE / f"{name}.py")]
    if quick and name in ("seed", "upload"):
        argv.append("--quick")
    if quick and name in ("ocp", "fresh"):
        argv += ["--runs", "3"]
    if name == "ocp":
        argv.append("--scaling")
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, cwd=HERE.parent, timeout=3600)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"ok": False, "returncode": proc.returncode, "stderr": proc.stderr[-4000:],
                "wall_s": wall}
    text = proc.stdout
    start = text.find("{")
    data = json.loads(text[start:]) if start >= 0 else {}
    return {"ok": True, "wall_s": wall, "result": data}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results" / "all.json"))
    ap.add_argument("--only", nargs="*", choices=BENCHES, default=list(BENCHES))
    args = ap.parse_args()
    sys.path.insert(0, str(HERE.parent))
    from gcs_planner.service.cmd_version import dependency_versions

    out = {
        "machine": {"python": platform.python_version(), "machine": platform.machine(),
                    "cpus": os.cpu_count(), "system": f"{platform.system()} {platform.release()}",
                    "loadavg_1m_at_start": os.getloadavg()[0]},
        "versions": dependency_versions(),
        "quick": args.quick,
    }
    for name in args.only:
        print(f"running bench/{name}.py ...", file=sys.stderr, flush=True)
        out[name] = run_one(name, args.quick)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    json.dump(out, sys.stdout, indent=2)
    print()
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if all(out[n]["ok"] for n in args.only) else 1


if __name__ == "__main__":
    raise SystemExit(main())
