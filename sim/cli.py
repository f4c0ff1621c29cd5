"""Command line of ``python -m sim`` (README, Command line), plus test-bench extras.

On start the process prints one line to stdout and flushes it::

    SIM READY {"mavlink": "udpin:127.0.0.1:40123", "gcs_connection": "udpout:127.0.0.1:40123",
               "control": "127.0.0.1:40124", "pid": 1234, ...}

Logs go to stderr.  Exit code 0 on a clean stop, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys

from gcs_planner.units import (
    ANGULAR_ACCEL_UNITS,
    parse_angular_rate_rad_s,
    parse_length_m,
    parse_quantity,
    parse_speed_m_s,
)
from sim.autopilot import Autopilot, SimConfig
from sim.dynamics import VehicleProfile
from sim.link import LinkFaults

log = logging.getLogger("sim")


def _probability(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be within [0, 1], got {text!r}")
    return value


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"expected LAT,LON[,ALT_M], got {text!r}")
    try:
        lat, lon = float(parts[0]), float(parts[1])
        alt = parse_length_m(parts[2], "--home altitude") if len(parts) == 3 else 0.0
    except ValueError as exc:  # ConfigError is a ValueError
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"latitude/longitude out of range in {text!r}")
    return lat, lon, alt


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim",
        description="Point-mass SITL autopilot speaking MAVLink 2 over UDP (PX4 or ArduPilot "
                    "flavour). The sim listens with udpin:HOST:PORT (PORT 0 = free port); the "
                    "GCS connects with udpout:HOST:PORT.")
    p.add_argument("--connect", default="udpin:127.0.0.1:14550",
                   help="udpin:HOST:PORT (listen) or udpout:HOST:PORT (send to a listening GCS)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="ardupilot")
    p.add_argument("--vehicle", choices=("plane", "copter"), default="plane")
    p.add_argument("--home", type=_home, default=(41.8781, -87.6298, 180.0),
                   help="LAT,LON,ALT_M (AMSL; units allowed, e.g. 600ft)")
    p.add_argument("--speedup", type=float, default=1.0, help="sim seconds per wall second")
    p.add_argument("--seed", type=int, default=0, help="seed of the link-fault generators")
    for name, helptext in (("loss", "packet loss probability"), ("dup", "duplication probability"),
                           ("reorder", "reordering probability")):
        p.add_argument(f"--{name}", type=_probability, default=0.0,
                       help=f"{helptext}, both directions")
        p.add_argument(f"--{name}-in", type=_probability, default=None,
                       help=f"{helptext}, GCS→sim only (overrides --{name})")
        p.add_argument(f"--{name}-out", type=_probability, default=None,
                       help=f"{helptext}, sim→GCS only (overrides --{name})")
    p.add_argument("--latency-ms", type=float, default=0.0, help="one-way latency, both ways")
    p.add_argument("--latency-in-ms", type=float, default=None)
    p.add_argument("--latency-out-ms", type=float, default=None)
    p.add_argument("--drop-in-msg", type=_msgids, default=frozenset(), metavar="NAME[,NAME]",
                   help="lose every GCS→sim packet of these MAVLink message types (e.g. "
                        "SET_POSITION_TARGET_LOCAL_NED: a router that filters setpoints)")
    p.add_argument("--tlog", default=None, help="record both directions to this .tlog")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id of the vehicle")
    p.add_argument("--fence-action", choices=("report", "hold", "rtl", "land"), default="report")
    p.add_argument("--reboot-at", type=float, default=None, metavar="SIM_S",
                   help="reboot fault at this simulated time")
    p.add_argument("--reboot-duration", type=float, default=2.0, metavar="WALL_S",
                   help="how long a reboot stays silent (wall seconds)")
    p.add_argument("--reboot-keeps-mission", choices=("yes", "no", "flavour"), default="flavour",
                   help="mission after a reboot (flavour: ArduPilot keeps, PX4 clears)")
    p.add_argument("--control-port", type=int, default=0,
                   help="UDP JSON control port on 127.0.0.1 (0 = free port, -1 = none)")
    p.add_argument("--max-wall-s", type=float, default=0.0, help="exit after this long (0 = never)")
    p.add_argument("--exit-with-parent", action="store_true",
                   help="exit when the parent process goes away (test fixtures)")
    p.add_argument("--max-items", type=int, default=1000, help="mission capacity")
    p.add_argument("--max-fence-items", type=int, default=256, help="fence capacity (items)")
    p.add_argument("--gps-fix-type", type=int, default=3, choices=range(0, 7), metavar="0..6",
                   help="GPS_FIX_TYPE reported at boot (default 3, a 3D fix; 0/1: no fix)")
    p.add_argument("--cruise", default=None, help="cruise speed (e.g. 9, 30ft/s)")
    p.add_argument("--turn-rate", default=None, help="turn-rate limit (e.g. 25deg/s)")
    p.add_argument("--heading-accel", default=None, help="heading-acceleration limit (1deg/s2)")
    p.add_argument("--signing-key", default=None, metavar="HEX",
                   help="MAVLink 2 signing key (64 hex digits): sign everything, drop unsigned")
    p.add_argument("--ekf-delay", type=float, default=0.0, metavar="SIM_S",
                   help="ArduCopter: no position estimate for this long after boot (sim s; a "
                        "real SITL takes 10-20 s): arming in GUIDED/LOITER/AUTO is refused with "
                        "'PreArm: Need Position Estimate' meanwhile")
    p.add_argument("--auto-options", type=int, default=0,
                   help="ArduCopter AUTO_OPTIONS (bit 0 allows arming in AUTO; default 0)")
    p.add_argument("--lockstep-lead", type=float, default=0.0, metavar="SIM_S",
                   help="lockstep: advance at most SIM_S simulated seconds past the last packet "
                        "from the GCS, then wait for it (0 = free-running)")
    p.add_argument("--dt", type=float, default=0.02, help="simulation step, s")
    p.add_argument("--log-level", default="WARNING")
    return p


def _msgids(text: str) -> frozenset[int]:
    """``NAME[,NAME]`` MAVLink message names → their ids (pymavlink's ardupilotmega dialect)."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    ids = set()
    for name in filter(None, (n.strip().upper() for n in text.split(","))):
        msgid = getattr(mav, f"MAVLINK_MSG_ID_{name}", None)
        if msgid is None:
            raise argparse.ArgumentTypeError(f"unknown MAVLink message {name!r}")
        ids.add(int(msgid))
    return frozenset(ids)


def config_from_args(args: argparse.Namespace) -> SimConfig:
    def pick(specific, common):
        return common if specific is None else specific

    faults_in = LinkFaults(pick(args.loss_in, args.loss), pick(args.dup_in, args.dup),
                           pick(args.reorder_in, args.reorder),
                           pick(args.latency_in_ms, args.latency_ms), args.drop_in_msg)
    faults_out = LinkFaults(pick(args.loss_out, args.loss), pick(args.dup_out, args.dup),
                            pick(args.reorder_out, args.reorder),
                            pick(args.latency_out_ms, args.latency_ms))
    profile = VehicleProfile.plane() if args.vehicle == "plane" else VehicleProfile.copter()
    changes = {}
    if args.cruise is not None:
        changes["cruise_m_s"] = parse_speed_m_s(args.cruise, "--cruise")
    if args.turn_rate is not None:
        changes["turn_rate_max_rad_s"] = parse_angular_rate_rad_s(args.turn_rate, "--turn-rate")
    if args.heading_accel is not None:
        changes["heading_accel_max_rad_s2"] = parse_quantity(args.heading_accel,
                                                             ANGULAR_ACCEL_UNITS,
                                                             "--heading-accel")
    if changes:
        from dataclasses import replace
        profile = replace(profile, **changes)
    keeps = {"yes": True, "no": False, "flavour": None}[args.reboot_keeps_mission]
    key = None
    if args.signing_key is not None:
        try:
            key = bytes.fromhex(args.signing_key)
        except ValueError:
            raise ValueError("--signing-key: expected 64 hex digits") from None
        if len(key) != 32:
            raise ValueError(f"--signing-key: expected 32 bytes, got {len(key)}")
    lat, lon, alt = args.home
    return SimConfig(
        connect=args.connect, autopilot=args.autopilot, vehicle=args.vehicle, home_lat_deg=lat,
        home_lon_deg=lon, home_alt_m=alt, speedup=args.speedup, seed=args.seed,
        faults_in=faults_in, faults_out=faults_out, tlog=args.tlog, sysid=args.sysid,
        dt_s=args.dt, fence_action=args.fence_action, reboot_keeps_mission=keeps,
        reboot_at_s=args.reboot_at, reboot_duration_s=args.reboot_duration,
        control_port=args.control_port, max_wall_s=args.max_wall_s,
        exit_with_parent=args.exit_with_parent, max_items=args.max_items,
        max_fence_items=args.max_fence_items, gps_fix_type=args.gps_fix_type, profile=profile,
        signing_key=key, ekf_delay_s=args.ekf_delay, auto_options=args.auto_options,
        lockstep_lead_s=args.lockstep_lead)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
                        stream=sys.stderr, format="sim %(levelname)s %(name)s: %(message)s")
    try:
        cfg = config_from_args(args)
        ap = Autopilot(cfg)
    except (ValueError, OSError) as exc:  # ConfigError is a ValueError
        print(f"python -m sim: error: {exc}", file=sys.stderr)
        return 2

    def _stop(_signum, _frame):
        ap.stopping = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    control = ap.control_address
    ready = {
        "mavlink": f"{ap.link.endpoint.mode}:{ap.link.endpoint.host}:{ap.link.local_port}"
        if ap.link.endpoint.mode == "udpin" else cfg.connect,
        "gcs_connection": ap.link.gcs_connection,
        "control": f"{control[0]}:{control[1]}" if control else None,
        "pid": os.getpid(), "autopilot": cfg.autopilot, "vehicle": cfg.vehicle,
        "sysid": cfg.sysid, "speedup": cfg.speedup, "tlog": cfg.tlog,
    }
    print("SIM READY " + json.dumps(ready), flush=True)
    return ap.run()
