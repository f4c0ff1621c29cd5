"""Fuzz suite, planner surface (issue 12): random valid-but-nasty maps, generated from seeds,
planned end to end (``run_plan``: load, mesh, seed, bounds, outputs; now and then optimal).

Maps: tiny slivers, touching and nested buildings (a building in another's courtyard, one on
top of another), spikes and duplicate vertices, many tiny polygons (``2,000 x GCS_FUZZ_SCALE``
of them in one case: 100,000 in ``make fuzz``), huge coordinates (next to the antimeridian and
the poles, footprints kilometres wide), endpoints anywhere (in buildings, on edges, outside).

Every case gives a plan (a seed that keeps its clearance from every obstacle, checked here with
shapely) or exactly one clear error line (a ``PlannerError`` whose message is one line of at
most 400 characters).  Anything else (another exception, a traceback, a multi-line or huge
message, a seed closer than its radius) fails the test.  No case can hang: every stage of the
plan runs under its time budget (gcs_planner.service.stages), and a stage past it is a clear
error line like any other; those are counted apart (``budget_stops``) in the report."""

from __future__ import annotations

import json
import math
import random
import traceback
from pathlib import Path

import numpy as np
import shapely
from fuzzing import Tally, cases, scale

from gcs_planner.enums import Scenario
from gcs_planner.errors import MAX_REASON_CHARS, PlannerError, StageBudgetExceeded
from gcs_planner.frames import GeoPoint, LocalFrame
from gcs_planner.service.pipeline import run_plan
from gcs_planner.service.request import Method, PlanRequest, Position

#: planner cases per run in CI (x GCS_FUZZ_SCALE in ``make fuzz``)
BASE_PLANNER_CASES = 40
#: tiny polygons in the "many" case in CI (x GCS_FUZZ_SCALE: 100,000 at the fuzz scale of 50)
BASE_TINY_POLYGONS = 2000


def _rect(x0, y0, w, h, angle=0.0):
    c, s = math.cos(angle), math.sin(angle)
    pts = [(0, 0), (w, 0), (w, h), (0, h)]
    return [(x0 + c * x - s * y, y0 + s * x + c * y) for x, y in pts]


def _height(rng: random.Random, junk: bool):
    """A height in one of the conventions (or none; or, with ``junk``, values no convention
    reads: a clear error naming the feature)."""
    k = rng.randrange(7 if junk else 6)
    if k == 0:
        return {"height": rng.uniform(0, 600)}
    if k == 1:
        return {"height": f"{rng.uniform(100, 900):.0f} ft"}
    if k == 2:
        return {"building:levels": str(rng.randint(1, 120))}
    if k == 3:
        return {"height_roof": f"{rng.uniform(0, 2000):.2f}"}
    if k == 4:
        return {"height_m": rng.choice([0, 1e-9, 250.0, 1e4])}
    if k == 5:
        return {}
    return {"height": rng.choice(["tall", "", None, "1e999", -5])}


def _buildings(rng: random.Random, kind: str) -> list[list[tuple[float, float]]]:
    """Rings (ENU m, around 0, 0) of one nasty kind."""
    rings = []
    if kind == "slivers":
        for _ in range(rng.randint(1, 30)):
            w = 10 ** rng.uniform(-7, -1)
            rings.append(_rect(rng.uniform(-800, 800), rng.uniform(-800, 800),
                               rng.uniform(5, 400), w, rng.uniform(0, math.pi)))
    elif kind == "touching":
        x = -600.0
        for _ in range(rng.randint(2, 20)):
            w = rng.uniform(5, 80)
            rings.append(_rect(x, 0.0, w, rng.uniform(20, 90)))
            x += w  # exactly touching the next one
        rings.append(_rect(-600.0, -50.0, x + 600.0, 50.0))  # touching all from below
    elif kind == "nested":
        for _ in range(rng.randint(1, 8)):
            cx, cy = rng.uniform(-700, 700), rng.uniform(-700, 700)
            big = rng.uniform(60, 200)
            rings.append(_rect(cx - big, cy - big, 2 * big, 2 * big))
            for _ in range(rng.randint(1, 3)):  # inside the other (duplicated area)
                s = rng.uniform(1, big)
                rings.append(_rect(cx - s / 2, cy - s / 2, s, s, rng.uniform(0, 1)))
            rings.append(_rect(cx - big, cy - big, 2 * big, 2 * big))  # the very same again
    elif kind == "spikes":
        for _ in range(rng.randint(1, 10)):
            cx, cy = rng.uniform(-700, 700), rng.uniform(-700, 700)
            ring = _rect(cx, cy, rng.uniform(10, 100), rng.uniform(10, 100))
            ring.insert(2, (cx + rng.uniform(-500, 500), cy + rng.uniform(-500, 500)))
            ring.insert(1, ring[1])  # a duplicate vertex
            ring.insert(1, ((ring[0][0] + ring[1][0]) / 2, (ring[0][1] + ring[1][1]) / 2))
            rings.append(ring)
    elif kind == "huge":
        for _ in range(rng.randint(1, 4)):
            rings.append(_rect(rng.uniform(-3000, 3000), rng.uniform(-3000, 3000),
                               rng.uniform(500, 12_000), rng.uniform(500, 12_000),
                               rng.uniform(0, 1)))
    else:  # "mixed": ordinary rectangles
        for _ in range(rng.randint(1, 40)):
            rings.append(_rect(rng.uniform(-900, 900), rng.uniform(-900, 900),
                               rng.uniform(3, 120), rng.uniform(3, 120), rng.uniform(0, 1)))
    return rings


#: (lat, lon) of the map's centre: a city, next to the antimeridian, next to a pole, (0, 0)
CENTRES = ((41.88, -87.63), (-33.86, 151.21), (0.0, 179.9999), (0.0, -179.9995),
           (89.99, 10.0), (-89.995, 0.0), (0.0, 0.0), (64.1, -21.9))


def _document(rings, heights, centre) -> dict:
    frame = LocalFrame(*centre)
    feats = []
    for ring, props in zip(rings, heights, strict=True):
        xy = np.asarray(ring + [ring[0]], float)
        lat, lon, _ = frame.enu_to_geodetic(xy[:, 0], xy[:, 1])
        lon = (np.asarray(lon) + 180.0) % 360.0 - 180.0  # positions as a file would hold them
        coords = [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "Polygon", "coordinates": [coords]}})
    return {"type": "FeatureCollection", "features": feats}


def _endpoint(rng: random.Random, frame: LocalFrame, rings) -> Position:
    k = rng.randrange(8)
    if k == 0 and rings:  # a building's vertex or centre
        ring = rng.choice(rings)
        x, y = ring[0] if rng.random() < 0.5 else np.mean(ring, axis=0)
    elif k == 1 and rng.random() < 0.3:
        x, y = rng.uniform(-5e4, 5e4), rng.uniform(-5e4, 5e4)
    else:
        x, y = rng.uniform(-1000, 1000), rng.uniform(-1000, 1000)
    lat, lon, _ = frame.enu_to_geodetic(float(x), float(y))
    lat = float(np.clip(lat, -90.0, 90.0))
    return Position(geo=GeoPoint(lat, float((lon + 180.0) % 360.0 - 180.0)))


def _seed_keeps_clearance(bundle) -> bool:
    """The flown seed keeps its radius from every obstacle (2 cm), start to goal: no obstacle
    within ``radius - 2 cm`` of the sampled path (shapely's tree, so 100,000 obstacles cost
    little)."""
    run = bundle.run
    om = run.obstacle_map
    smp = run.seed.sample(1.0)
    line = shapely.LineString(np.column_stack([smp.x_m, smp.y_m]))
    if not om.obstacles:
        return True
    tree = shapely.STRtree(list(om.obstacles))
    near = tree.query(line, predicate="dwithin", distance=run.seed.radius_m - 0.02)
    return near.size == 0


def _one_case(tally: Tally, counters: dict, doc: dict, start: Position, goal: Position,
              method: Method, scenario: Scenario, tmp: Path, label: str) -> None:
    path = tmp / "map.geojson"
    path.write_text(json.dumps(doc))
    tally.cases += 1
    try:
        req = PlanRequest(map_path=path, start=start, goal=goal, method=method,
                          scenario=scenario)
        bundle = run_plan(req, tmp / "plan", write_figures=False)
    except PlannerError as exc:
        msg = str(exc)
        if msg and "\n" not in msg and len(msg) <= MAX_REASON_CHARS + 200:
            tally.clean_errors += 1
            if isinstance(exc, StageBudgetExceeded):
                counters["budget_stops"] += 1
        else:
            tally.wrong += 1
            tally.examples.add(f"{label}: not one clear line ({len(msg)} chars): {msg[:150]!r}")
        return
    except Exception as exc:  # noqa: BLE001 - the point: any other exception is a crash
        tally.crashes += 1
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        tally.examples.add(f"{label}: {type(exc).__name__}: {str(exc)[:100]} at "
                           f"{Path(tb.filename).name}:{tb.lineno}")
        return
    if not _seed_keeps_clearance(bundle):
        tally.wrong += 1
        tally.examples.add(f"{label}: seed closer than its radius")
    elif bundle.status.value == "ok" and method is Method.OPTIMAL and not bundle.uploadable():
        tally.wrong += 1
        tally.examples.add(f"{label}: status ok but not uploadable")
    else:
        tally.accepted += 1


def _finish(tally: Tally, counters: dict) -> None:
    tally.examples.update(f"{k}={v}" for k, v in counters.items())
    tally.report()
    tally.check()


KINDS = ("slivers", "touching", "nested", "spikes", "huge", "mixed")


def test_fuzz_planner_on_nasty_maps(tmp_path):
    rng = random.Random("fuzz:planner")
    tally = Tally("planner on nasty maps")
    counters = {"budget_stops": 0}
    for i in range(cases(BASE_PLANNER_CASES)):
        kind = rng.choice(KINDS)
        rings = [r for _ in range(rng.randint(1, 2)) for r in _buildings(rng, kind)]
        if rng.random() < 0.3:
            rings += _buildings(rng, rng.choice(KINDS))
        centre = rng.choice(CENTRES)
        junk = rng.random() < 0.05
        doc = _document(rings, [_height(rng, junk) for _ in rings], centre)
        frame = LocalFrame(*centre)
        start, goal = _endpoint(rng, frame, rings), _endpoint(rng, frame, rings)
        method = Method.OPTIMAL if rng.random() < 0.1 else Method.SEED
        scenario = rng.choice(list(Scenario))
        case_dir = tmp_path / f"c{i}"
        case_dir.mkdir()
        _one_case(tally, counters, doc, start, goal, method, scenario, case_dir,
                  f"case {i} ({kind}, centre {centre})")
    assert tally.accepted > 0 and tally.clean_errors > 0  # both outcomes are exercised
    _finish(tally, counters)


def test_fuzz_planner_many_tiny_polygons(tmp_path):
    """``2,000 x GCS_FUZZ_SCALE`` tiny polygons (0.5-3 m, some touching or overlapping), no
    heights (every one an obstacle), in 60 m blocks of 25 between 60 m streets: a plan along
    the streets, or one clear error line (a stage budget)."""
    n = BASE_TINY_POLYGONS * scale()
    rng = np.random.default_rng(20261223)
    per_side = math.ceil(math.sqrt(n / 25))
    pitch = 120.0
    block = rng.integers(0, per_side, size=(n, 2)) * pitch
    xy = block + rng.uniform(0.0, 60.0, size=(n, 2))
    size = rng.uniform(0.5, 3.0, size=(n, 2))
    rings = [_rect(x, y, w, h) for (x, y), (w, h) in zip(xy.tolist(), size.tolist(),
                                                          strict=True)]
    doc = _document(rings, [{}] * n, (41.88, -87.63))
    frame = LocalFrame(41.88, -87.63)
    far = (per_side - 1) * pitch + 90.0  # the last street
    tally = Tally(f"planner on {n} tiny polygons")
    counters = {"budget_stops": 0}
    for i, (a, b) in enumerate((((-30.0, -30.0), (far, far)), ((far / 2 + 30, -30.0),
                                                               (far / 2 + 30, far)))):
        ends = []
        for x, y in (a, b):
            lat, lon, _ = frame.enu_to_geodetic(x, y)
            ends.append(Position(geo=GeoPoint(float(lat), float(lon))))
        case_dir = tmp_path / f"c{i}"
        case_dir.mkdir()
        _one_case(tally, counters, doc, ends[0], ends[1], Method.SEED, Scenario.HEADING,
                  case_dir, f"tiny polygons case {i}")
    assert tally.accepted + counters["budget_stops"] == tally.cases, tally
    _finish(tally, counters)
