"""``gcs-planner replay LOG [--plan DIR] [--json] [--out DIR]``: what a recorded log holds.

Reads a ``.tlog`` (MAVLink 1/2), ArduPilot ``.bin`` or PX4 ``.ulg`` and prints the systems seen,
every mission transfer (upload/download, mission/fence/rally, result, duration, retries), mode
changes, arming, items reached and the flown track; with ``--plan`` also planned versus flown
(cross-track error, obstacle distance, corridor exits, time and speed). ``--json`` prints the
same as JSON; ``--out DIR`` writes ``replay.json`` (with every track sample), ``track.csv`` and
``replay.png``. A damaged log is read up to the damage, with warnings on stderr.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

from gcs_planner.errors import InputError
from gcs_planner.replay.conformance import ConformanceReport, compare_flight, load_planned_route
from gcs_planner.replay.logread import LogReport, read_log
from gcs_planner.replay.transfers import MissionTransfer

_WARNINGS_SHOWN = 5


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="read a recorded MAVLink/onboard log; planned vs flown",
                       description=(__doc__ or "").replace("``", ""),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help=".tlog, DataFlash .bin or PX4 .ulg")
    p.add_argument("--plan", metavar="DIR", help="a `plan --out` directory to compare against")
    p.add_argument("--json", action="store_true", help="print JSON instead of a summary")
    p.add_argument("--out", metavar="DIR", help="write replay.json, track.csv, replay.png here")
    p.set_defaults(func=run)


def _num(v: float | None, nd: int = 3) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def transfer_to_json(t: MissionTransfer) -> dict:
    """One transfer as JSON (items as MISSION_ITEM_INT fields)."""
    return {
        "direction": t.direction.value, "mission_type": t.mission_type_name,
        "vehicle": {"system": t.vehicle_system, "component": t.vehicle_component},
        "gcs": {"system": t.gcs_system, "component": t.gcs_component},
        "count": t.count, "items_received": len(t.items), "missing_seqs": list(t.missing_seqs),
        "item_messages": dict(t.item_messages), "request_messages": dict(t.request_messages),
        "item_encoding": t.item_encoding, "retries": t.retries,
        "duplicate_items": t.duplicate_items, "invalid_items": t.invalid_items,
        "result": t.result, "result_name": t.result_name, "ended_by": t.ended_by.value,
        "complete": t.complete, "accepted": t.accepted, "inferred": t.inferred,
        "home_at_seq0": t.home_at_seq0,
        "home": None if t.home is None else {"lat_deg": t.home.lat_deg, "lon_deg": t.home.lon_deg,
                                             "alt_amsl_m": t.home.alt_m},
        "start_s": _num(t.start_s), "end_s": _num(t.end_s), "duration_s": _num(t.duration_s),
        "notes": list(t.notes),
        "items": [{"seq": i.seq, "frame": i.frame, "command": i.command, "current": i.current,
                   "autocontinue": i.autocontinue, "param1": i.param1, "param2": i.param2,
                   "param3": i.param3, "param4": i.param4, "x": i.x, "y": i.y, "z_m": i.z}
                  for i in t.items],
    }


def report_to_json(report: LogReport, conformance: ConformanceReport | None = None, *,
                   include_samples: bool = False) -> dict:
    """The whole report as a JSON-ready dict (SI, unit in every key)."""
    return {
        "log": report.path, "format": report.format.value, "size_bytes": report.size_bytes,
        "bytes_read": report.bytes_read, "unreadable_bytes": report.unreadable_bytes,
        "start_unix_s": report.start_unix_s, "duration_s": _num(report.duration_s),
        "packets": report.packets, "packets_v1": report.packets_v1,
        "packets_v2": report.packets_v2, "mavlink_versions": list(report.mavlink_versions),
        "systems": [{"system": s.system, "component": s.component, "autopilot": s.autopilot,
                     "autopilot_name": s.autopilot_name, "vehicle_type": s.vehicle_type,
                     "vehicle_type_name": s.vehicle_type_name,
                     "vehicle_types": list(s.vehicle_types),
                     "mavlink_versions": list(s.mavlink_versions), "packets_v1": s.packets_v1,
                     "packets_v2": s.packets_v2, "heartbeats": s.heartbeats,
                     "firmware": s.firmware, "role": "gcs" if s.is_gcs else
                     ("vehicle" if s.is_vehicle else "other")} for s in report.systems],
        "transfers": [transfer_to_json(t) for t in report.transfers],
        "mode_changes": [{"t_s": _num(m.t_s), "system": m.system, "component": m.component,
                          "mode": m.mode, "custom_mode": m.custom_mode, "base_mode": m.base_mode}
                         for m in report.mode_changes],
        "arming": [{"t_s": _num(a.t_s), "system": a.system, "armed": a.armed}
                   for a in report.arming],
        "items_reached": [{"t_s": _num(e.t_s), "system": e.system, "seq": e.seq}
                          for e in report.items_reached],
        "items_started": [{"t_s": _num(e.t_s), "system": e.system, "seq": e.seq}
                          for e in report.items_started],
        "tracks": [t.to_json(include_samples=include_samples) for t in report.tracks],
        "homes": [{"system": s, "lat_deg": g.lat_deg, "lon_deg": g.lon_deg, "alt_amsl_m": g.alt_m}
                  for s, g in report.homes],
        "banners": list(report.banners),
        "message_counts": dict(report.message_counts),
        "warnings": [{"offset_byte": w.offset_byte, "message": w.message}
                     for w in report.warnings],
        "conformance": None if conformance is None else conformance.to_json(),
    }


def _fmt_s(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.2f} s"


def format_summary(report: LogReport, conformance: ConformanceReport | None = None) -> str:
    """The human summary printed by default."""
    out: list[str] = []
    vers = "+".join(f"v{v}" for v in report.mavlink_versions) or "n/a"
    out.append(f"log {Path(report.path).name}: {report.format.value}, {report.size_bytes} bytes, "
               f"{report.duration_s:.1f} s, {report.packets} records (MAVLink {vers}: "
               f"{report.packets_v1} v1, {report.packets_v2} v2)")
    out.append("systems:")
    for s in report.systems:
        role = "GCS" if s.is_gcs else ("vehicle" if s.is_vehicle else "other")
        mv = "+".join(f"v{v}" for v in s.mavlink_versions) or "-"
        out.append(f"  {s.system}/{s.component}  {role:7s} autopilot {s.autopilot_name or '-'}"
                   f"  type {s.vehicle_type_name or '-'}  MAVLink {mv}  heartbeats {s.heartbeats}"
                   + (f"  firmware {s.firmware}" if s.firmware else ""))
    out.append(f"mission transfers: {len(report.transfers)}")
    for k, t in enumerate(report.transfers, 1):
        enc = t.item_encoding or "-"
        cnt = "?" if t.count is None else str(t.count)
        flags = [f for f, on in (("home@0", t.home_at_seq0), ("inferred", t.inferred)) if on]
        out.append(f"  {k:3d}. {t.direction.value:8s} {t.mission_type_name:7s} "
                   f"vehicle {t.vehicle_system} <-> gcs {t.gcs_system}: {len(t.items)}/{cnt} items "
                   f"({enc}), retries {t.retries}, result {t.result_name or '-'} "
                   f"[{t.ended_by.value}], at {t.start_s:.2f} s for {t.duration_s:.3f} s"
                   + (f"  {' '.join(flags)}" if flags else ""))
    if report.mode_changes:
        modes = ", ".join(f"{m.t_s:.1f} s {m.mode}" for m in report.mode_changes[:20])
        more = f" (+{len(report.mode_changes) - 20} more)" if len(report.mode_changes) > 20 else ""
        out.append(f"modes: {modes}{more}")
    if report.arming:
        out.append("arming: " + ", ".join(f"{a.t_s:.1f} s {'armed' if a.armed else 'disarmed'}"
                                          for a in report.arming[:20]))
    if report.items_reached:
        seqs = ", ".join(f"{e.seq}@{e.t_s:.0f}s" for e in report.items_reached[:40])
        out.append(f"items reached: {len(report.items_reached)}: {seqs}"
                   + (" ..." if len(report.items_reached) > 40 else ""))
    for tr in report.tracks:
        out.append(f"track: system {tr.system}/{tr.component} ({tr.source}): {len(tr)} samples "
                   f"over {tr.duration_s:.1f} s")
    if conformance is not None:
        c = conformance
        obs = "n/a" if c.min_obstacle_distance_m is None else f"{c.min_obstacle_distance_m:.2f} m"
        out.append("planned vs flown:")
        out.append(f"  window {c.window_start_s:.1f}..{c.window_end_s:.1f} s "
                   f"({c.samples_used} samples), goal reached: {c.reached_goal}")
        out.append(f"  cross-track error: max {c.cross_track_max_m:.2f} m, mean "
                   f"{c.cross_track_mean_m:.2f} m, rms {c.cross_track_rms_m:.2f} m, p95 "
                   f"{c.cross_track_p95_m:.2f} m")
        out.append(f"  min obstacle distance: {obs} (planned clearance "
                   f"{'n/a' if c.planned_clearance_m is None else f'{c.planned_clearance_m:.2f} m'})"
                   f", samples inside obstacles: {c.samples_inside_obstacles}")
        if c.corridor_inside_fraction is not None:
            out.append(f"  corridor: {100 * c.corridor_inside_fraction:.1f} % inside, "
                       f"{len(c.corridor_exits)} exits")
        out.append(f"  time: planned {_fmt_s(c.planned_duration_s)}, flown "
                   f"{_fmt_s(c.flown_duration_s)}; mean speed planned "
                   f"{c.planned_mean_speed_m_s:.2f} m/s, flown {c.flown_mean_speed_m_s:.2f} m/s")
    return "\n".join(out)


def _write_track_csv(path: Path, report: LogReport) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["system", "component", "t_s", "lat_deg", "lon_deg", "alt_amsl_m",
                    "alt_rel_home_m", "v_east_m_s", "v_north_m_s", "v_up_m_s"])
        for tr in report.tracks:
            for i in range(len(tr)):
                w.writerow([tr.system, tr.component] + [
                    f"{float(getattr(tr, k)[i]):.9g}" for k in (
                        "t_s", "lat_deg", "lon_deg", "alt_amsl_m", "alt_rel_home_m",
                        "v_east_m_s", "v_north_m_s", "v_up_m_s")])


def run(args: argparse.Namespace) -> int:
    report = read_log(args.log)
    if report.packets == 0:
        first = f" ({report.warnings[0]})" if report.warnings else ""
        raise InputError(f"{args.log}: no readable records in this {report.format.value} log"
                         f"{first}")
    conformance = None
    route = None
    if args.plan:
        route = load_planned_route(args.plan)
        conformance = compare_flight(route, report)
    for w in report.warnings[:_WARNINGS_SHOWN]:
        print(f"gcs-planner replay: warning: {w}", file=sys.stderr)
    if len(report.warnings) > _WARNINGS_SHOWN:
        print(f"gcs-planner replay: ... {len(report.warnings) - _WARNINGS_SHOWN} more warnings "
              "(all in --json)", file=sys.stderr)
    if args.out:
        from gcs_planner.figures.replay import plot_conformance, plot_track
        from gcs_planner.service.cmd_plan import check_out_dir

        out = check_out_dir(Path(args.out))
        out.mkdir(parents=True, exist_ok=True)
        (out / "replay.json").write_text(json.dumps(
            report_to_json(report, conformance, include_samples=True), indent=1))
        _write_track_csv(out / "track.csv", report)
        track = report.main_track()
        title = f"{Path(report.path).name}"
        if conformance is not None and route is not None and track is not None:
            plot_conformance(out / "replay.png", route, conformance, track, title=title)
        elif track is not None and len(track) >= 2:
            plot_track(out / "replay.png", track, title=title)
    if args.json:
        print(json.dumps(report_to_json(report, conformance), indent=1))
    else:
        print(format_summary(report, conformance))
    return 0
