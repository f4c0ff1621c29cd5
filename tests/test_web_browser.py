"""The operator page end to end in a real headless Chromium (Selenium), against a real
``gcs-planner serve`` with the real plan pipeline on the embedded Chicago map and the built-in
SITL over UDP.

One flow, as an operator would use it: open the one-time link; plan by clicking start and goal
on the map (the route layer must hold exactly the API's coordinates); look at the 2D and 3D views
(screenshots saved under ``out/test-artifacts/web/`` and checked for the route colour); pass the
accessibility lint (axe-core, vendored in ``tests/vendor``); fly the plan to the SITL after the
pre-flight checks (the link layer's, as ``fly``) and watch the copter's marker move along the route until the mission completes;
load the flight's tlog and see its track.  No console errors anywhere.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.frames import LocalFrame
from gcs_planner.maps import default_geodata_dir
from gcs_planner.service.daemon.testing import DaemonProcess, wait_state
from gcs_planner.service.daemon.web.testing import Browser, browser_available, one_time_url

# the real plan pipeline, a flight and a browser on a shared 2-core machine: a generous deadline
pytestmark = [pytest.mark.sim, pytest.mark.slow, pytest.mark.timeout(900)]

ROUTE_RGB = (230, 0, 126)  # COLORS.route in app.js
AXE = Path(__file__).resolve().parent / "vendor" / "axe-core-4.14.1" / "axe.min.js"


@pytest.fixture()
def browser():
    missing = browser_available()
    if missing:  # make test installs chromium and chromium-driver; fail loudly if it did not
        pytest.fail(f"headless browser {missing}")
    b = Browser()
    yield b
    b.close()


def artifacts_dir(repo_dir: Path) -> Path:
    d = repo_dir / "out" / "test-artifacts" / "web"
    d.mkdir(parents=True, exist_ok=True)
    return d


def route_pixels(png: Path) -> int:
    """Pixels of the route colour in a screenshot (a tolerance for antialiasing)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(png)[:, :, :3]
    if img.dtype != np.uint8:
        img = (img * 255).round()
    diff = np.abs(img.astype(float) - np.array(ROUTE_RGB, float)).max(axis=2)
    return int((diff < 40).sum())


def click_at(b: Browser, lat: float, lon: float) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    el = b.driver.find_element(By.ID, "map")
    x, y = b.js("const p = gcsApp.map.latLngToContainerPoint([arguments[0], arguments[1]]);"
                "return [p.x, p.y];", lat, lon)
    w, h = el.size["width"], el.size["height"]
    assert 0 < x < w and 0 < y < h, f"point {lat},{lon} is off the map view ({x}, {y})"
    ActionChains(b.driver).move_to_element_with_offset(el, int(x - w / 2), int(y - h / 2)) \
        .click().perform()


def run_axe(b: Browser) -> list[dict]:
    b.js(AXE.read_text(encoding="utf-8"))
    return b.driver.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "axe.run(document, {resultTypes: ['violations']})"
        ".then(r => done(r.violations.map(v => ({id: v.id, impact: v.impact, help: v.help,"
        " nodes: v.nodes.slice(0, 3).map(n => n.target.join(' '))}))))"
        ".catch(e => done([{id: 'axe-error', help: String(e)}]));")


def test_operator_page_plan_fly_and_replay(tmp_path: Path, repo_dir: Path, sim_factory,
                                           browser: Browser) -> None:
    from shapely.geometry import LineString, Point

    from gcs_planner.presets import CHICAGO_PAPER as P

    frame = LocalFrame(P.origin_lat_deg, P.origin_lon_deg)
    # start and goal a little off the preset's (clear of every tower), clicked on the map
    start_xy = (P.start_xy_m[0] + 15.0, P.start_xy_m[1] + 10.0)
    goal_xy = P.goal_xy_m
    (s_lat, s_lon), (g_lat, g_lon) = (
        tuple(float(v) for v in frame.enu_to_geodetic(x, y)[:2]) for x, y in (start_xy, goal_xy))
    # the ArduCopter start flow through the daemon (GUIDED, arm once the EKF has a position,
    # takeoff, AUTO) with the strict sim's 15 s "Need Position Estimate" delay
    sim = sim_factory("ardupilot", "copter", speedup=20.0, home=(s_lat, s_lon, 180.0),
                      extra_args=["--ekf-delay", "15"])
    chicago = default_geodata_dir() / "chicago_loop.geojson"
    out = artifacts_dir(repo_dir)
    with DaemonProcess(chicago, tmp_path / "data", connections=[sim.gcs_connection],
                       extra_args=["--preset", "chicago-paper"]) as d:
        api = d.client()
        b = browser
        # ---------------------------------------------------------------- sign in
        url = one_time_url(d.log_text())
        assert d.token not in url
        b.driver.get(url)
        b.wait_for(lambda: b.js("return window.gcsApp && gcsApp.ready"), 30, "the page to load")
        assert "code=" not in b.driver.current_url and d.token not in b.driver.current_url
        assert b.js("return sessionStorage.getItem('gcs-planner-token')") == d.token
        n_buildings = b.js("return gcsApp.layers.buildings.getLayers().length")
        assert n_buildings == len(json.loads(chicago.read_text())["features"])
        assert b.js("return gcsApp.layers.obstacles.getLayers().length") > 10
        assert "lat" in b.js("return document.querySelector('.latlon').textContent")
        assert b.js("return document.querySelector('.leaflet-control-scale-line').textContent")

        # ---------------------------------------------------- plan by clicking
        click_at(b, s_lat, s_lon)
        click_at(b, g_lat, g_lon)
        assert b.js("return document.getElementById('goal').value")
        b.js("document.getElementById('method').value = 'optimal';"
             "document.getElementById('profile').value = 'kind:copter';")
        t_plan = time.monotonic()
        b.driver.find_element("id", "plan-btn").click()
        b.wait_for(lambda: b.js("return gcsApp.shownPlanId"), 180, "the plan to be shown")
        plan_id = b.js("return gcsApp.shownPlanId")
        print(f"plan shown after {time.monotonic() - t_plan:.1f} s")
        view = api.get(f"/v1/plans/{plan_id}").json()
        assert view["state"] == "done" and view["verified"], view
        req_start = view["request"]["start"]
        # the click landed where intended, within a few pixels' worth of metres
        e, n, _ = frame.geodetic_to_enu(req_start["lat_deg"], req_start["lon_deg"])
        assert np.hypot(float(e) - start_xy[0], float(n) - start_xy[1]) < 5.0
        geo = api.get(f"/v1/plans/{plan_id}/files/path.geojson").json()
        optimal = next(f["geometry"]["coordinates"] for f in geo["features"]
                       if f["properties"].get("kind") == "optimal")
        shown = b.js("return gcsApp.layers.route.getLatLngs().map(p => [p.lng, p.lat]);")
        assert len(shown) == len(optimal) > 10
        assert np.abs(np.array(shown) - np.array(optimal)).max() < 1e-9
        labels = b.js("return Array.from(document.querySelectorAll('.wp-label'))"
                      ".map(e => e.textContent);")
        seqs = [f["properties"]["seq"] for f in geo["features"]
                if f["properties"].get("kind") in ("waypoint", "home")
                and any(f["geometry"]["coordinates"])]
        assert len(seqs) > 5 and sorted(labels, key=int) == [str(s) for s in sorted(seqs)]
        summary = b.js("return document.getElementById('summary').textContent")
        assert "verified" in summary and "lower bound" in summary and "min clearance" in summary
        assert b.js("return document.querySelectorAll('#chart-speed path').length") >= 1
        assert b.js("return document.querySelectorAll('#chart-profile path').length") >= 3
        profile = api.get(f"/v1/plans/{plan_id}/profile").json()
        assert b.js("return gcsApp.profile.distance_m.length") == len(profile["distance_m"])

        # ------------------------------------------- screenshots and the a11y lint
        shot2d = out / "map-2d.png"
        b.driver.save_screenshot(str(shot2d))
        assert route_pixels(shot2d) > 300, "the route colour is missing from the 2D view"
        b.js("gcsApp.selectTab('3d')")
        time.sleep(0.3)
        shot3d = out / "view-3d.png"
        b.driver.save_screenshot(str(shot3d))
        assert route_pixels(shot3d) > 300, "the route colour is missing from the 3D view"
        b.js("gcsApp.selectTab('2d')")
        violations = run_axe(b)
        assert violations == [], json.dumps(violations, indent=1)

        # --------------------------------------------------- fly to the SITL
        b.wait_for(lambda: b.js("return document.getElementById('vehicle').value") == "1", 30,
                   "vehicle 1 in the vehicle list")
        b.wait_for(lambda: not b.js("return document.getElementById('fly-btn').disabled"), 10,
                   "the Fly button")
        b.driver.find_element("id", "fly-btn").click()
        b.wait_for(lambda: b.js("return document.getElementById('confirm').open"), 20,
                   "the pre-flight dialog")
        checks = b.js("return Array.from(document.querySelectorAll('#confirm-checks li'))"
                      ".map(li => [li.className, li.textContent]);")
        # the link layer's pre-flight checks against the vehicle: none failed, position checked
        assert checks and not [t for c, t in checks if c == "fail"], checks
        assert any(c == "ok" and t.startswith("position") for c, t in checks), checks
        assert any(c == "ok" and t.startswith("gps") for c, t in checks), checks
        b.driver.find_element("id", "confirm-ok").click()
        t_fly = time.monotonic()
        route = LineString(np.column_stack(frame.geodetic_to_enu(
            np.array(optimal)[:, 1], np.array(optimal)[:, 0])[:2]))
        samples: list[tuple[float, float]] = []
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            pos = b.js("const m = gcsApp.vehicleMarkers[1]; if (!m) return null;"
                       "const p = m.getLatLng(); return [p.lat, p.lng];")
            if pos and (not samples or pos != samples[-1]):
                samples.append(tuple(pos))
            if b.js("return gcsApp.missionComplete === 1"):
                break
            time.sleep(0.1)
        print(f"flight watched for {time.monotonic() - t_fly:.1f} s")
        assert b.js("return gcsApp.missionComplete === 1"), "the page never showed the mission complete"
        assert "mission complete" in b.js("return document.getElementById('vehicle-info').textContent")
        up = wait_state(api, f"/v1/uploads/{b.js('return gcsApp.upload.id')}",
                        ("done", "failed", "interrupted"), 30)
        assert up["state"] == "done" and up["verified"], up
        # every position the page moved the marker to is in its track (the marker is the last)
        # (one script, one snapshot: the vehicle keeps reporting after the mission's end)
        track, marker = b.js("const p = gcsApp.vehicleMarkers[1].getLatLng();"
                             "return [gcsApp.tracks[1].map(q => [q[0], q[1]]), [p.lat, p.lng]];")
        assert track[-1] == marker
        print(f"{len(samples)} marker positions polled, {len(track)} in the page's track")
        lat, lon = np.array(track).T
        e, n, _ = frame.geodetic_to_enu(lat, lon)
        airborne = [Point(x, y) for x, y in zip(e, n, strict=True)]
        along = np.array([route.project(p) for p in airborne])
        off = np.array([route.distance(p) for p in airborne])
        assert len(airborne) >= 8, f"only {len(airborne)} marker positions seen"
        assert along.max() > 0.85 * route.length, "the marker did not get near the goal"
        # a copter takes off over the start and follows the route
        assert np.median(off) < 15.0 and np.mean(off < 30.0) > 0.8, np.round(off, 1).tolist()
        # moving along the route: seen on its way (not only at the ends), progress growing.
        # The mission's end action flies the route back to the start (the straight way home
        # crosses towers above the cruise altitude): the outbound part ends at the goal.
        outbound = slice(0, int(np.argmax(along)) + 1)
        along, off = along[outbound], off[outbound]
        mid = (along > 0.1 * route.length) & (along < 0.9 * route.length)
        assert mid.sum() >= 5, np.round(along).tolist()
        steps = np.diff(along[mid])
        assert np.mean(steps >= 0) > 0.8, np.round(along).tolist()
        assert along[mid][-1] - along[mid][0] > 0.5 * route.length, np.round(along).tolist()
        events = b.js("return gcsApp.events.map(e => e.kind)")
        assert "upload.done" in events and "upload.starting" in events
        assert "flight.preflight" in events and "upload.flying" in events
        assert events.count("flight.step") >= 6  # state, current, GUIDED, arm, takeoff, ...
        # the daemon's flight watch ran the whole flight and took no action
        assert up["result"]["watch"]["action_taken"] is None, up["result"]["watch"]
        assert b.js("return gcsApp.watchEvents.filter(e => e.kind !== 'watch.mode_change')"
                    ".length") == 0

        # ------------------------------------------------ history: the plan and the flight
        b.wait_for(lambda: b.js("return Array.from(document.querySelectorAll("
                                "'#history-uploads li')).some(li => li.textContent.includes("
                                "'flight of ' + arguments[0]))", plan_id), 20,
                   "the flight in the history")
        assert plan_id in b.js("return document.getElementById('history-plans').textContent")

        # ------------------------------------------------ replay the flight's tlog
        tlogs = sorted((d.data_dir / "tlogs").glob("*.tlog"))
        assert tlogs
        b.driver.find_element("id", "tlog-file").send_keys(str(tlogs[-1]))
        # the daemon parses the whole flight's tlog (pymavlink, pure Python): seconds when
        # quiet, and a stress run at twice its load once took over a minute; a generous cap
        b.wait_for(lambda: b.js("return gcsApp.replay && gcsApp.replay.track"), 300,
                   "the replayed track (the daemon parsing the flight's tlog)")
        flown = b.js("return gcsApp.layers.replay.getLatLngs().map(p => [p.lat, p.lng]);")
        assert len(flown) > 20
        fl = np.array(flown)
        e, n, _ = frame.geodetic_to_enu(fl[:, 0], fl[:, 1])
        near = [route.distance(Point(x, y)) for x, y in zip(e, n, strict=True)]
        assert np.median(near) < 15.0, "the replayed track is not the flight along the route"
        assert b.js("return gcsApp.replay.conformance !== null")
        shot = out / "replay.png"
        b.driver.save_screenshot(str(shot))

        errors = browser.console_errors()
        assert errors == [], errors

        # the one-time link is spent: a second browser is asked to sign in
        with Browser() as other:
            other.driver.get(url)
            other.wait_for(lambda: not other.js("return document.getElementById('login').hidden"),
                           20, "the sign-in form")
            assert "used or has expired" in other.js(
                "return document.getElementById('login-msg').textContent")
            assert other.js("return sessionStorage.getItem('gcs-planner-token')") is None
