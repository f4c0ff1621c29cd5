"""``gcs-planner upload`` and ``gcs-planner fly``: send a plan to a vehicle over MAVLink.

::

    gcs-planner upload --connect CONN PLAN [--firmware px4|ardupilot] [--fence] [--no-verify]
                       [--timeout-s 1.5] [--retries 5] [--start [--yes] [--force]]
    gcs-planner fly --connect CONN PLAN [--mode mission|offboard] [--fence] [--yes] [--force]
                    [--home-limit 100m] [--on-breach hold|rtl|land] ...

Before ``fly`` and ``upload --start`` the pre-flight checks run (vehicle and home position
against the plan's start, GPS fix, EKF and sensor health, armed state and mode, battery,
firmware and airframe, mission/fence sizes against the vehicle's capacity): each line is
printed, and a failed check refuses the flight with exit 7 unless ``--force`` (the override
is logged).  Arming asks for confirmation on a terminal; without a terminal ``--yes`` is
required.  During ``fly`` the flight watch follows the vehicle: a breach of the planned
clearance less the tracking tolerance, a fence breach or a lost link commands ``--on-breach``
(hold by default) and exits 8.

PLAN is a ``plan --out`` directory (its ``plan.json`` must not say the trajectory is unverified),
a ``.plan`` file or a ``.waypoints`` file.  CONN is a pymavlink connection string
(``udpin:0.0.0.0:14550``, ``udpout:127.0.0.1:14550``, ``tcp:127.0.0.1:5760``,
``/dev/ttyUSB0,57600``).  Exit 6 on a link or upload failure, 5 for an unverified plan.
"""

from __future__ import annotations

import argparse
import sys

from gcs_planner.errors import ConfigError
from gcs_planner.mission.items import Firmware, VehicleKind

_EPILOG = ("exit codes: 0 ok, 2 usage, 3 bad plan file, 5 plan not verified, "
           "6 link or upload failure, 7 pre-flight check failed, 8 flight aborted by the "
           "flight watch (safety action taken)")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected > 0, got {text!r}")
    return value


def _retries(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected >= 0, got {text!r}")
    return value


def _param_arg(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name or len(name) > 16:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE (name up to 16 chars), got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: value {value!r} is not a number") from None


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("plan", metavar="PLAN", help="plan directory, .plan or .waypoints file")
    p.add_argument("--connect", required=True, metavar="CONN",
                   help="pymavlink connection string, e.g. udpin:0.0.0.0:14550")
    p.add_argument("--firmware", choices=[f.value for f in Firmware],
                   help="firmware convention (default: what the vehicle's heartbeat says)")
    p.add_argument("--vehicle", choices=[v.value for v in VehicleKind],
                   help="airframe (default: from the heartbeat)")
    p.add_argument("--fence", action="store_true", help="also upload the plan's geofence")
    p.add_argument("--no-verify", action="store_true",
                   help="skip the read-back check (the upload is then not reported verified)")
    p.add_argument("--timeout-s", type=_positive_float, default=1.5,
                   help="mission protocol timeout per message, s (default 1.5)")
    p.add_argument("--retries", type=_retries, default=5,
                   help="re-sends before giving up (default 5)")
    p.add_argument("--system-id", type=int, default=None,
                   help="talk to this vehicle system id (default: the first autopilot heard)")
    p.add_argument("--wait-s", type=_positive_float, default=15.0,
                   help="how long to wait for the vehicle's heartbeat, s (default 15)")
    p.add_argument("--tlog", metavar="FILE", help="record the session to this .tlog")
    p.add_argument("--signing-key", default=None, metavar="HEX",
                   help="MAVLink 2 signing key of the vehicle (64 hex digits): sign everything, "
                   "accept only messages signed with it")


def _preflight_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--yes", action="store_true",
                   help="arm without asking (required when not on a terminal)")
    p.add_argument("--force", action="store_true",
                   help="fly even if pre-flight checks fail (the override is logged)")
    p.add_argument("--home-limit", default=None, metavar="LENGTH",
                   help="largest distance of the vehicle and its home from the plan's start "
                        "(default: the vehicle profile's, else 100m)")
    p.add_argument("--fence-capacity", type=int, default=None, metavar="ITEMS",
                   help="fence items the vehicle stores (default: the vehicle profile's)")
    p.add_argument("--mission-capacity", type=int, default=None, metavar="ITEMS",
                   help="mission items the vehicle stores (default: the vehicle profile's)")


def register(sub: argparse._SubParsersAction) -> None:
    up = sub.add_parser("upload", help="upload a plan's mission (and fence) to a vehicle",
                        description=__doc__, epilog=_EPILOG,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(up)
    up.add_argument("--start", action="store_true",
                    help="after the upload: pre-flight checks, arm and start the mission")
    _preflight_options(up)
    up.set_defaults(func=run_upload)

    fly = sub.add_parser("fly", help="upload or stream a plan, arm, start, follow to the end",
                         description=__doc__, epilog=_EPILOG,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(fly)
    _preflight_options(fly)
    fly.add_argument("--on-breach", choices=["hold", "rtl", "land"], default="hold",
                     help="what the flight watch commands on a clearance or fence breach or a "
                          "lost link (default hold: loiter where it is)")
    fly.add_argument("--tracking-tolerance", default=None, metavar="LENGTH",
                     help="allowed eating into the planned clearance before the watch acts "
                          "(default: the vehicle profile's tracking error, else 3m)")
    fly.add_argument("--link-timeout-s", type=_positive_float, default=5.0,
                     help="no telemetry for this long (s of vehicle time) counts as a lost link")
    fly.add_argument("--no-watch", action="store_true",
                     help="do not watch the flight (not for real flights)")
    fly.add_argument("--mode", choices=["mission", "offboard"], default="mission",
                     help="fly the uploaded mission, or stream the trajectory offboard")
    fly.add_argument("--max-lag-s", type=_positive_float, default=1.0,
                     help="offboard: hold when the stream falls behind by more than this many "
                          "seconds of trajectory time (default 1)")
    fly.add_argument("--rate-hz", type=_positive_float, default=10.0,
                     help="offboard setpoint rate, Hz (default 10, at least 2)")
    fly.add_argument("--time-scale", type=_positive_float, default=1.0,
                     help="simulated seconds per wall second (match the SITL's --speedup)")
    fly.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     type=_param_arg,
                     help="set a vehicle parameter before flying (repeatable), e.g. "
                          "COM_OF_LOSS_T=1.0")
    fly.add_argument("--stall-timeout-s", type=_positive_float, default=60.0,
                     help="give up when no mission progress is seen for this long, s")
    fly.set_defaults(func=run_fly)


class _Bar:
    """A one-line progress bar on stderr (only redrawn on a terminal, else a line per 25%)."""

    def __init__(self, width: int = 30) -> None:
        self.width = width
        self.tty = sys.stderr.isatty()
        self._last_quarter: dict[str, int] = {}

    def show(self, label: str, k: float, n: float, unit: str = "") -> None:
        frac = 0.0 if n <= 0 else min(1.0, k / n)
        if self.tty:
            filled = int(round(frac * self.width))
            bar = "#" * filled + "." * (self.width - filled)
            end = "\n" if frac >= 1.0 else ""
            sys.stderr.write(f"\r{label:>8} [{bar}] {k:g}/{n:g}{unit}{end}")
            sys.stderr.flush()
            return
        quarter = int(frac * 4)
        if self._last_quarter.get(label, -1) < quarter:
            self._last_quarter[label] = quarter
            print(f"{label}: {k:g}/{n:g}{unit}", file=sys.stderr)


def _open(args: argparse.Namespace):
    from gcs_planner.link.connection import parse_connection
    from gcs_planner.link.plan_source import load_plan
    from gcs_planner.link.session import VehicleSession

    parse_connection(args.connect)  # a bad string is a usage error before anything opens
    firmware = Firmware(args.firmware) if args.firmware else None
    vehicle = VehicleKind(args.vehicle) if args.vehicle else None
    # refuse an unverified plan, or a plan file with bad values, before touching the link
    load_plan(args.plan, firmware=firmware, vehicle=vehicle)
    if args.system_id is not None and not 1 <= args.system_id <= 255:
        raise ConfigError(f"--system-id: expected 1..255, got {args.system_id}")
    from gcs_planner.service.daemon.settings import parse_signing_key

    key = parse_signing_key(args.signing_key)
    return VehicleSession.connect(args.connect, firmware=firmware, vehicle=vehicle,
                                  system_id=args.system_id, timeout_s=args.timeout_s,
                                  retries=args.retries, wait_s=args.wait_s, tlog_path=args.tlog,
                                  signing_key=key)


def _upload(session, args, bar: _Bar):
    from gcs_planner.link.plan_source import load_plan

    plan = load_plan(args.plan, firmware=session.firmware, vehicle=session.vehicle)
    results = session.upload(plan, fence=args.fence, verify=not args.no_verify,
                             progress=lambda name, k, n: bar.show(name, k, n))
    for note in session.notes:
        print(f"note: {note}", file=sys.stderr)
    for r in results:
        state = "uploaded and verified" if r.verified else "uploaded (not verified)"
        extra = f", {r.retries} retries" if r.retries else ""
        print(f"{r.mission_type.name.lower()}: {r.count} items {state} to system "
              f"{session.info.system_id} ({session.firmware.value}) in {r.duration_s:.3f} s"
              f"{extra}")
    return plan, results


def _preflight(session, plan, args, *, with_fence: bool):
    """Run the pre-flight checks, print them, refuse (exit 7) unless ``--force``."""
    import logging

    from gcs_planner.link.preflight import plan_profile, run_preflight
    from gcs_planner.units import parse_length_m

    limit = parse_length_m(args.home_limit, "--home-limit") if args.home_limit else None
    session.adopt_plan(plan)
    report = run_preflight(session, plan, plan_profile(plan), home_distance_limit_m=limit,
                           mission_capacity_items=args.mission_capacity,
                           fence_capacity_items=args.fence_capacity, with_fence=with_fence)
    print("pre-flight checks:")
    for line in report.lines():
        print(f"  {line}")
    report = report.enforce(force=args.force)
    if report.forced:
        msg = ("pre-flight checks FAILED and were overridden with --force: "
               + "; ".join(f"{c.name}: {c.message}" for c in report.failures))
        logging.getLogger(__name__).warning(msg)
        print(f"warning: {msg}", file=sys.stderr)
    return report


def _confirm_arm(session, args, what: str) -> None:
    """Ask before arming on a terminal; without one, ``--yes`` is required (exit 2)."""
    if args.yes:
        return
    if not sys.stdin.isatty():
        raise ConfigError(f"{what} arms the vehicle: confirm on a terminal or pass --yes")
    answer = input(f"Arm system {session.info.system_id} and {what}? [y/N] ")
    if answer.strip().lower() not in ("y", "yes"):
        raise ConfigError("arming not confirmed; nothing was armed")


def run_upload(args: argparse.Namespace) -> int:
    bar = _Bar()
    session = _open(args)
    with session:
        if not args.start:
            _upload(session, args, bar)
            return 0
        from gcs_planner.link.plan_source import load_plan

        plan = load_plan(args.plan, firmware=session.firmware, vehicle=session.vehicle)
        _preflight(session, plan, args, with_fence=args.fence)
        session.check_startable(plan.mission)  # refused before its mission is replaced
        _confirm_arm(session, args, "start the mission")
        plan, _ = _upload(session, args, bar)
        session.fly_mission(plan.mission, follow=False)
        print(f"mission started on system {session.info.system_id}")
    return 0


def _watch_for(session, plan, args):
    from gcs_planner.link.preflight import plan_profile
    from gcs_planner.link.watch import FlightWatch, WatchAction, watch_settings

    if args.no_watch:
        print("warning: --no-watch: the flight is not watched", file=sys.stderr)
        return None
    settings = watch_settings(plan, action=WatchAction(args.on_breach),
                              tracking_tolerance=args.tracking_tolerance,
                              link_timeout_s=args.link_timeout_s, profile=plan_profile(plan))
    watch = FlightWatch(session, plan, settings)
    print(f"flight watch: {watch.describe()}")
    if settings.action is WatchAction.RTL:
        from gcs_planner.link.watch import straight_home_crossings

        n = straight_home_crossings(settings.geometry)
        if n:
            print(f"warning: --on-breach rtl: RTL flies straight home at the vehicle's RTL "
                  f"altitude; from parts of this route that line crosses {n} obstacle(s): "
                  f"set the RTL altitude above them or use --on-breach hold", file=sys.stderr)
    return watch


def _set_link_loss_failsafe(session, watch) -> None:
    """Set the vehicle's own link-loss action to the watch's (a lost link cannot carry the
    watch's command); a vehicle without those parameters is warned about, not refused."""
    from gcs_planner.link.watch import apply_link_loss_failsafe

    line, ok = apply_link_loss_failsafe(session, watch.settings)
    print(line if ok else f"warning: {line}", file=sys.stdout if ok else sys.stderr)


def _set_rtl_altitude(session, plan) -> None:
    """The vehicle's RTL altitude = the plan's cruise altitude (warned about when not set)."""
    from gcs_planner.link.watch import apply_rtl_altitude

    line, ok = apply_rtl_altitude(session, plan)
    print(line if ok else f"warning: {line}", file=sys.stdout if ok else sys.stderr)


def _report_watch(watch) -> None:
    if watch is None:
        return
    s = watch.summary()
    print(f"flight watch: max cross-track {s.max_cross_track_m:.1f} m, min obstacle distance "
          f"{s.min_obstacle_distance_m:.1f} m, {s.fence_breaches} fence breaches, "
          f"{len(s.events)} events")


def _end_text(mission, reached) -> str:
    """How the mission ended: its last item reached, or (an RTL end) the item before it, the
    vehicle then returning home on its own."""
    from gcs_planner.link.vehicle import mission_ends_rtl

    last = len(mission.items) - 1
    if mission_ends_rtl(mission):
        return (f"item {max(reached) if reached else last - 1} of {last} reached, RTL under "
                f"way (the vehicle returns to launch on its own)")
    return f"last item {last} reached"


def run_fly(args: argparse.Namespace) -> int:
    from gcs_planner.errors import FlightAborted
    from gcs_planner.link.plan_source import load_plan

    bar = _Bar()
    session = _open(args)
    with session:
        plan = load_plan(args.plan, firmware=session.firmware, vehicle=session.vehicle)
        _preflight(session, plan, args, with_fence=args.fence)
        _confirm_arm(session, args, f"fly {args.mode}")
        for name, value in args.param:
            got = session.commander().set_param(name, value)
            print(f"parameter {name} = {got:g}")
        watch = _watch_for(session, plan, args)
        if watch is not None:
            line = session.set_loiter_radius(watch.settings.hold_radius_m)
            if line:
                print(line)
            _set_link_loss_failsafe(session, watch)
        _set_rtl_altitude(session, plan)
        try:
            if args.mode == "mission":
                session.check_startable(plan.mission)  # refused before its mission is replaced
                plan, _ = _upload(session, args, bar)
                last = len(plan.mission.items) - 1

                def on_progress(ev) -> None:
                    done = (ev.reached + 1) if ev.reached is not None else max(ev.current, 0)
                    bar.show("flight", done, last + 1, " items")

                reached = session.fly_mission(
                    plan.mission, progress=on_progress, stall_timeout_s=args.stall_timeout_s,
                    on_step=lambda st: print(f"start: {st}", flush=True), watch=watch)
                _report_watch(watch)
                print(f"mission complete: {_end_text(plan.mission, reached)} "
                      f"({len(reached)} items reported reached)")
            else:
                if args.fence:
                    session.upload(plan, fence=True, verify=not args.no_verify)
                report = session.fly_offboard(
                    plan, rate_hz=args.rate_hz, time_scale=args.time_scale, watch=watch,
                    max_lag_s=args.max_lag_s,
                    progress=lambda t, total: bar.show("offboard", round(t, 1), round(total, 1),
                                                       " s"))
                _report_watch(watch)
                print(f"offboard trajectory complete: {report.setpoints_sent} setpoints over "
                      f"{report.duration_s:.1f} s, largest gap {report.max_gap_s:.2f} s")
        except FlightAborted:
            _report_watch(watch)
            raise
    return 0
