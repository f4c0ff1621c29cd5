"""``gcs-planner demo``: the paper's two scenarios on the embedded Chicago map."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo", help="the main job: the paper's scenarios on the embedded Chicago map",
        description="Seed and optimal trajectories for both paper scenarios on "
        "geodata/chicago_loop.geojson, a Table-2-style comparison, the paper's figures, a "
        "report.md, and a SITL flight of the scenario-2 result.",
    )
    p.add_argument("--out", default="out", help="output directory (default out/)")
    p.add_argument("--quick", action="store_true", help="faster settings (used by the tests)")
    p.add_argument("--no-fly", action="store_true", help="skip the SITL flight")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gcs_planner.service.cmd_plan import check_out_dir
    from gcs_planner.service.demo import Progress, format_table, run_demo
    from gcs_planner.service.request import PAPER_MARGIN_NOTE

    result = run_demo(check_out_dir(Path(args.out)), quick=args.quick, fly=not args.no_fly, progress=Progress())
    print()
    print("Table 2 — ours beside the paper's (Chicago, embedded map; scenarios 1 and 2: "
          f"{PAPER_MARGIN_NOTE})")
    print(format_table(result.rows))
    if result.flight:
        f = result.flight
        if f.get("ok"):
            fp = result.outcomes["flight_plan"]
            print(f"\nSITL flight of scenario 2 re-planned with a {fp.query.safety_margin_m:g} m "
                  f"safety margin (optimal {fp.optimal.objective_s:.1f} s, min obstacle "
                  f"distance {fp.verification.min_obstacle_distance_m:.2f} m, mission ends in "
                  f"{(fp.query.end_action or 'loiter').upper()}), flown with the checks on —")
            pre = f.get("preflight") or {}
            print("pre-flight checks: " + ("all passed" if pre.get("ok") else "FAILED"))
            for c in pre.get("checks", ()):
                print(f"  {c['name']:<9} {c['status']:<7} {c['message']}")
            w = f.get("watch") or {}
            print(f"flight watch: {len(w.get('events', ()))} events, "
                  f"{w.get('fence_breaches', 0)} fence breaches, action taken: "
                  f"{w.get('action_taken') or 'none'}")
            print(f"flown by the SITL ({f.get('autopilot')} {f.get('vehicle')}, "
                  f"{f.get('mode')} mode, {f.get('items_total')} items): "
                  f"last item reached: {'yes' if f.get('last_item_reached') else 'NO'}, "
                  f"max cross-track error {f.get('max_cross_track_m', float('nan')):.2f} m, "
                  f"min obstacle distance {f.get('min_obstacle_distance_m', float('nan')):.2f} m")
        else:
            print(f"\nSITL flight: failed — {f.get('error')}")
    print(f"\nFiles in {result.out_dir}/: report.md, demo.json, "
          f"{', '.join(result.figures)}, scenario1/, scenario2/, flight_plan/"
          + (", flight/" if result.flight else ""))
    print(f"Demo finished in {result.elapsed_s:.1f} s.")
    failed = [k for k, o in result.outcomes.items() if not o.uploadable()]
    if failed:
        print(f"Not verified: {', '.join(failed)}")
        return 5
    if result.flight and not result.flight.get("ok"):
        return 6
    return 0
