"""CLI start-up: wall time of ``gcs-planner --help``, ``version`` and ``map info`` against a
baseline revision (default ``3ade494``, before the lazy start-up), in the same run.

The baseline is checked out in a temporary ``git worktree``; both trees run with this
interpreter as ``python -m gcs_planner ...`` from their own root (so each imports its own
package).  Runs alternate (baseline, current, baseline, ...) so that a change in the machine's
load hits both alike; the figures are medians over ``--runs`` and the current/baseline ratio.
Writes ``bench/results/startup.json`` (or ``--out``) and prints the same JSON.

    .venv/bin/python bench/startup.py [--runs 9] [--baseline 3ade494] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COMMANDS = {
    "help": ["--help"],
    "version": ["version"],
    "map_info": ["map", "info", "{embedded_map}"],
}


def embedded_map(tree: Path) -> str:
    """The embedded Chicago map of ``tree`` (package data now, ``geodata/`` in older trees)."""
    for rel in ("gcs_planner/geodata/chicago_loop.geojson", "geodata/chicago_loop.geojson"):
        if (tree / rel).is_file():
            return rel
    raise FileNotFoundError(f"no embedded chicago_loop.geojson in {tree}")


def time_once(tree: Path, argv: list[str]) -> tuple[float, float]:
    """(wall s, child CPU s) of one ``python -m gcs_planner ARGV`` run in ``tree``."""
    before = os.times()
    t0 = time.perf_counter()
    argv = [a.replace("{embedded_map}", embedded_map(tree)) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "gcs_planner", *argv], cwd=tree,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=600,
                          env={**os.environ, "PYTHONPATH": str(tree)})
    wall = time.perf_counter() - t0
    after = os.times()
    if proc.returncode != 0:
        raise RuntimeError(f"{argv} in {tree} exited {proc.returncode}: {proc.stderr[-500:]!r}")
    cpu = (after.children_user - before.children_user) + (after.children_system
                                                          - before.children_system)
    return wall, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--baseline", default="3ade494")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "startup.json")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="startup-baseline-"))
    base = tmp / "tree"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(base),
                    args.baseline], check=True)
    try:
        samples: dict[str, dict[str, list[tuple[float, float]]]] = {
            k: {"baseline": [], "current": []} for k in COMMANDS}
        for cmd in COMMANDS.values():  # one warm-up each (disk cache, .pyc files)
            time_once(base, cmd)
            time_once(REPO, cmd)
        for _ in range(args.runs):
            for name, cmd in COMMANDS.items():
                samples[name]["baseline"].append(time_once(base, cmd))
                samples[name]["current"].append(time_once(REPO, cmd))
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)],
                       check=False)
    out: dict = {"bench": "startup", "runs": args.runs, "baseline": args.baseline,
                 "python": sys.version.split()[0], "load_average_1m_end": os.getloadavg()[0],
                 "commands": {}}
    for name, by_tree in samples.items():
        entry = {}
        for tree, vals in by_tree.items():
            entry[tree] = {"wall_median_s": round(statistics.median(v[0] for v in vals), 4),
                           "wall_min_s": round(min(v[0] for v in vals), 4),
                           "cpu_median_s": round(statistics.median(v[1] for v in vals), 4)}
        entry["wall_ratio_current_over_baseline"] = round(
            entry["current"]["wall_median_s"] / entry["baseline"]["wall_median_s"], 3)
        entry["cpu_ratio_current_over_baseline"] = round(
            entry["current"]["cpu_median_s"] / max(entry["baseline"]["cpu_median_s"], 1e-9), 3)
        out["commands"][name] = entry
    out["load_average_1m_start_end"] = out.pop("load_average_1m_end")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
