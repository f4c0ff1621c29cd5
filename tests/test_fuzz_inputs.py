"""Fuzz suite (issue 18), file and request surfaces: GeoJSON maps, .plan, .waypoints, .kml,
CLI quantities and API bodies.  Seeded, in-process, ``fuzzing.cases()`` cases per surface
(2,000 in CI, x ``GCS_FUZZ_SCALE`` in ``make fuzz``).

Every case must end in a clean error of the surface's documented kind, or in a result that is
right: a plan file that loads has only items MAVLink can carry with sane altitudes; a request
that is accepted has finite quantities within the range table; an API reply is 2xx/4xx, small,
and never 500.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import time
import traceback
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import pytest
from fuzzing import Tally, cases, dumps_loose, mutate_json, mutate_text, nasty_leaf

from gcs_planner.errors import ConfigError, GeodataError, PlannerError
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.limits import RANGES
from gcs_planner.mission.items import (
    Firmware,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionPlan,
    MissionType,
    VehicleKind,
)

REPO = Path(__file__).resolve().parents[1]
HANG_S = 5.0  # one case taking longer than this counts as a hang


def _mission(rng: random.Random, firmware: Firmware) -> MissionPlan:
    items = []
    if firmware is Firmware.ARDUPILOT:
        items.append(MissionItem(0, MavFrame.GLOBAL, MavCmd.NAV_WAYPOINT, current=1,
                                 x=418_800_000, y=-876_300_000, z=180.0))
    for _ in range(rng.randint(1, 6)):
        seq = len(items)
        if rng.random() < 0.2:
            items.append(MissionItem(seq, MavFrame.MISSION, MavCmd.DO_CHANGE_SPEED,
                                     param1=1.0, param2=rng.uniform(1, 30), param3=-1.0))
        else:
            items.append(MissionItem(seq, MavFrame.GLOBAL_RELATIVE_ALT, MavCmd.NAV_WAYPOINT,
                                     x=418_800_000 + rng.randint(-10**5, 10**5),
                                     y=-876_300_000 + rng.randint(-10**5, 10**5),
                                     z=rng.uniform(10, 200)))
    return MissionPlan(tuple(items), MissionType.MISSION, firmware,
                       rng.choice(list(VehicleKind)), GeoPoint(41.88, -87.63, 180.0))


def _packable(plan: MissionPlan) -> bool:
    """Every item encodes as MISSION_ITEM_INT, and positioned ones have sane altitudes."""
    from gcs_planner.link.dialect import mavlink

    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    if not plan.items:
        return False
    for it in plan.items:
        mavlink.MAVLink_mission_item_int_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
            it.param2, it.param3, it.param4, it.x, it.y, it.z, int(it.mission_type)).pack(mav)
        if it.is_global and not RANGES["mission_alt"].contains(it.z):
            return False
    return True


def _run(tally: Tally, fn, *args) -> None:
    """One case: ``fn`` returns True (accepted and right) / False (wrong) or raises."""
    t0 = time.monotonic()
    try:
        ok = fn(*args)
    except PlannerError as exc:
        if str(exc) and len(str(exc)) < 2000:
            tally.clean_errors += 1
        else:
            tally.wrong += 1
            tally.examples.add(f"error message of {len(str(exc))} chars: {str(exc)[:100]}")
    except Exception as exc:  # noqa: BLE001 - the point: any other exception is a crash
        tally.crashes += 1
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        tally.examples.add(f"{type(exc).__name__}: {str(exc)[:80]} at "
                           f"{Path(tb.filename).name}:{tb.lineno}")
    else:
        if ok:
            tally.accepted += 1
        else:
            tally.wrong += 1
            tally.examples.add(f"wrong result: {ok!r}"[:200] + f" args={args!r}"[:300])
    if time.monotonic() - t0 > HANG_S:
        tally.hangs += 1
    tally.cases += 1


def _finish(tally: Tally) -> None:
    tally.report()
    tally.check()


# ------------------------------------------------------------------------------ .plan
def test_fuzz_qgc_plan_reader() -> None:
    from gcs_planner.mission.qgc_plan import parse_plan_text, plan_document

    rng = random.Random("fuzz:.plan")
    tally = Tally(".plan reader")

    def case() -> bool:
        fw = rng.choice(list(Firmware))
        doc = plan_document(_mission(rng, fw))
        text = dumps_loose(mutate_json(rng, doc))
        if rng.random() < 0.25:
            text = mutate_text(rng, text)
        mission, fence = parse_plan_text(text, path="fuzz.plan",
                                         firmware=rng.choice([None, fw]))
        return _packable(mission) and (not fence.items or _packable(fence))

    for _ in range(cases()):
        _run(tally, case)
    _finish(tally)


# ------------------------------------------------------------------------------ .waypoints
def test_fuzz_waypoints_reader() -> None:
    from gcs_planner.mission.waypoints_file import parse_waypoints, waypoints_text

    rng = random.Random("fuzz:.waypoints")
    tally = Tally(".waypoints reader")

    def case() -> bool:
        fw = rng.choice(list(Firmware))
        lines = waypoints_text(_mission(rng, fw)).splitlines()
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(lines))
            cols = lines[i].split("\t")
            if rng.random() < 0.6 and len(cols) > 1:
                cols[rng.randrange(len(cols))] = str(nasty_leaf(rng))[:60]
                lines[i] = "\t".join(cols)
            else:
                lines[i] = mutate_text(rng, lines[i])
        plan = parse_waypoints("\n".join(lines) + "\n", path="fuzz.waypoints", firmware=fw)
        return _packable(plan)

    for _ in range(cases()):
        _run(tally, case)
    _finish(tally)


# ------------------------------------------------------------------------------ .kml
def test_fuzz_kml_writer_output_is_well_formed() -> None:
    from gcs_planner.mission.kml import kml_document

    rng = random.Random("fuzz:.kml")
    tally = Tally(".kml writer (XML well-formed)")
    frame = LocalFrame(41.88, -87.63)

    def case() -> bool:
        fw = rng.choice(list(Firmware))
        n = rng.randint(0, 40)
        path = [(rng.uniform(-5e4, 5e4), rng.uniform(-5e4, 5e4)) for _ in range(n)]
        name = str(nasty_leaf(rng)) if rng.random() < 0.7 else "gcs-planner"
        text = kml_document(_mission(rng, fw), frame=frame, path_xy_m=path or None,
                            seed_xy_m=path[::-1] or None, name=name,
                            alt_rel_home_m=rng.choice([None, 0.0, 60.0, 1e4]))
        ET.fromstring(text.encode("utf-8"))
        return True

    for _ in range(cases()):
        _run(tally, case)
    _finish(tally)


# ------------------------------------------------------------------------------ GeoJSON maps
def test_fuzz_geojson_maps_from_the_real_map() -> None:
    from gcs_planner.maps import build_obstacles, parse_feature_collection

    base = json.loads((REPO / "gcs_planner" / "geodata" / "chicago_loop.geojson").read_text())
    feats = base["features"]
    rng = random.Random("fuzz:geojson")
    tally = Tally("GeoJSON map reader")

    def case() -> bool:
        doc = {"type": "FeatureCollection",
               "features": rng.sample(feats, rng.randint(1, min(5, len(feats))))}
        doc = mutate_json(rng, doc)
        try:
            city = parse_feature_collection(doc, path="fuzz.geojson")
        except GeodataError:
            raise
        if city.buildings:
            min_lon, min_lat, _, _ = city.bbox_lonlat
            om = build_obstacles(city, frame=LocalFrame(min_lat, min_lon), area_m=None,
                                 alt_cap_m=182.88, vertical_margin_m=15.24)
            return all(p.is_valid for p in om.obstacles)
        return True

    for _ in range(cases()):
        _run(tally, case)
    _finish(tally)


# ------------------------------------------------------------------------------ CLI quantities
_QUANTITY_FLAGS = ("radius", "alt-cap", "vertical-margin", "level-height", "safety-margin",
                   "area", "start", "goal", "origin", "cruise-alt", "max-speed", "min-speed",
                   "turn-rate", "heading-accel", "accel", "climb-rate", "descent-rate",
                   "tracking-error", "fence-capacity", "home-elevation")


def _cli_value(rng: random.Random) -> str:
    k = rng.randrange(4)
    if k == 0:
        return str(nasty_leaf(rng))[:200]
    num = rng.choice(["0", "1", "-1", "5", "68", "1e9", "1e308", "9" * 400, "0.001", "nan",
                      "inf", "1e-9", "600", "41.88", "-87.63", "2.5"])
    unit = rng.choice(["", "m", "ft", "km", "deg/s", "m/s", "kn", "ft/s", "deg/s2", "g", "x",
                       "m:amsl", "m:agl", ":amsl", "'"])
    if k == 1:
        return num + unit
    if k == 2:
        return f"{num}{unit},{rng.choice(['5m', '200ft', num + unit, '', '87.6'])}"
    return mutate_text(rng, num + unit)


def test_fuzz_cli_quantities() -> None:
    from gcs_planner.service import cmd_plan

    parser = argparse.ArgumentParser(exit_on_error=False)
    sub = parser.add_subparsers()
    cmd_plan.register(sub)
    rng = random.Random("fuzz:cli")
    tally = Tally("CLI quantities (plan flags)")

    def case() -> bool:
        argv = ["plan", "--preset", "chicago-paper", "--method", "seed", "--out", "o"]
        for flag in rng.sample(_QUANTITY_FLAGS, rng.randint(1, 3)):
            argv.append(f"--{flag}={_cli_value(rng)}")
        try:
            args = parser.parse_args(argv)
        except (argparse.ArgumentError, SystemExit):
            tally.clean_errors -= 0  # argparse's own usage error (exit 2): clean
            raise ConfigError("argparse usage error") from None
        req = cmd_plan.request_from_args(args)
        values = [req.alt_cap_m, req.vertical_margin_m, req.safety_margin_m,
                  req.level_height_m]
        if req.radius_m is not None:
            values.append(req.radius_m)
        if req.area_size_m is not None:
            values.extend(req.area_size_m)
        ok = all(isinstance(v, float | int) and math.isfinite(v) for v in values)
        ok = ok and RANGES["safety_margin"].contains(req.safety_margin_m)
        ok = ok and (req.radius_m is None or RANGES["radius"].contains(req.radius_m))
        return ok and RANGES["alt_cap"].contains(req.alt_cap_m)

    for _ in range(cases()):
        _run(tally, case)
    _finish(tally)


# ------------------------------------------------------------------------------ API bodies
class _StubDaemon:
    def __init__(self) -> None:
        self.accepted: list[dict] = []

    def submit_plan(self, request, *, source):
        self.accepted.append(request)
        return SimpleNamespace(id="p1", state=SimpleNamespace(value="queued"))

    def request_upload(self, plan_id, body, *, source):
        self.accepted.append(body)
        return SimpleNamespace(id="u1", state=SimpleNamespace(value="queued"))


GOOD_PLAN = {"start": "61m,61m", "goal": {"lat_deg": 41.88, "lon_deg": -87.63},
             "method": "seed", "scenario": "heading",
             "options": {"radius": "68ft", "alt_cap": 180, "safety_margin": "5m",
                         "figures": False, "firmware": "px4", "vehicle": "copter",
                         "origin": "41.87,-87.64", "max_speed": "12m/s"}}
GOOD_UPLOAD = {"system_id": 1, "mode": "mission", "fence": True, "start": False,
               "time_scale": 1.0}


async def _asgi_post(app, url: str, body: bytes, token: str) -> tuple[int, bytes]:
    """One POST straight through the ASGI app (no test client threads: thousands per second)."""
    sent = False
    out: dict = {"status": 0, "body": b""}

    async def receive():
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return {"type": "http.disconnect"}

    async def send(message):
        if message["type"] == "http.response.start":
            out["status"] = message["status"]
        elif message["type"] == "http.response.body":
            out["body"] += message.get("body", b"")

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "POST", "scheme": "http", "path": url, "raw_path": url.encode(),
             "query_string": b"", "root_path": "", "client": ("127.0.0.1", 1),
             "server": ("127.0.0.1", 8765),
             "headers": [(b"authorization", f"Bearer {token}".encode()),
                         (b"content-type", b"application/json"),
                         (b"content-length", str(len(body)).encode())]}
    await app(scope, receive, send)
    return out["status"], out["body"]


def test_fuzz_api_bodies() -> None:
    import asyncio

    from gcs_planner.service.daemon.app import create_app

    daemon = _StubDaemon()
    app = create_app(daemon, "tok", manage_lifecycle=False)
    rng = random.Random("fuzz:api")
    tally = Tally("API bodies (POST /v1/plans, /upload)")

    async def main() -> None:
        for _ in range(cases()):
            base, url = rng.choice([(GOOD_PLAN, "/v1/plans"),
                                    (GOOD_UPLOAD, "/v1/plans/p1/upload")])
            body = dumps_loose(mutate_json(rng, base))
            if rng.random() < 0.2:
                body = mutate_text(rng, body)
            n_before = len(daemon.accepted)
            status, content = await _asgi_post(app, url, body.encode("utf-8", "surrogatepass"),
                                               "tok")

            def check(status=status, content=content, n_before=n_before) -> bool:
                if status >= 500 or status == 0 or len(content) > 20_000:
                    return False
                json.loads(content)
                if status in (400, 413, 422):
                    raise ConfigError(f"HTTP {status}")  # a clean refusal
                if status != 202 or len(daemon.accepted) != n_before + 1:
                    return False
                json.dumps(daemon.accepted[-1], allow_nan=False)  # stored request: plain JSON
                return True

            _run(tally, check)

    asyncio.run(main())
    _finish(tally)


@pytest.mark.parametrize("name", ["fuzz-none"])
def test_fuzz_scale_is_at_least_the_ci_minimum(name) -> None:
    assert cases() >= 2000
