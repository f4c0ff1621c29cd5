"""Vehicle profiles: validation naming the field, TOML loading, CLI flags, and plans that follow
the profile (seed radius, OCP bounds, objective, plan.json)."""

from __future__ import annotations

import json
import math

import pytest

from gcs_planner.errors import ConfigError
from gcs_planner.mission.items import VehicleKind
from gcs_planner.plan import PlanStatus, plan_document
from gcs_planner.units import deg_to_rad, ft_to_m
from gcs_planner.vehicle import (
    BUILTIN_PROFILES,
    PAPER_GROUP1,
    AltitudeDatum,
    VehicleProfile,
    load_vehicle_profile,
    parse_altitude,
)


def test_paper_profile_matches_the_paper_constants():
    p = load_vehicle_profile("paper-group1")
    assert p is PAPER_GROUP1
    assert math.isclose(p.speed_max_m_s, ft_to_m(30))
    assert math.isclose(p.speed_min_m_s, ft_to_m(10))
    assert math.isclose(p.turn_rate_max_rad_s, deg_to_rad(25))
    assert math.isclose(p.heading_accel_max_rad_s2, deg_to_rad(1))
    assert math.isclose(p.accel_max_m_s2, ft_to_m(2))
    assert math.isclose(p.turn_radius_m, 20.96, abs_tol=0.01)  # 68 ft
    assert math.isclose(p.turn_radius_min_speed_m, 6.99, abs_tol=0.01)  # 22.9 ft
    lim = p.limits()
    assert lim.speed_max_m_s == p.speed_max_m_s and lim.accel_max_m_s2 == p.accel_max_m_s2


@pytest.mark.parametrize("name", sorted(BUILTIN_PROFILES))
def test_builtins_have_sources_and_json(name):
    p = BUILTIN_PROFILES[name]
    assert len(p.source) > 80
    js = p.to_json()
    json.dumps(js)
    assert js["name"] == name and js["turn_radius_m"] == pytest.approx(p.turn_radius_m)


@pytest.mark.parametrize("change, field", [
    (dict(speed_min_m_s=20.0), "speed_min_m_s"),
    (dict(speed_max_m_s=-1.0), "speed_max_m_s"),
    (dict(speed_max_m_s=float("nan")), "speed_max_m_s"),
    (dict(turn_rate_max_rad_s=1e-4), "turn_rate_max_rad_s"),
    (dict(accel_max_m_s2=0.0), "accel_max_m_s2"),
    (dict(climb_rate_max_m_s=True), "climb_rate_max_m_s"),
    (dict(tracking_error_m=-1.0), "tracking_error_m"),
    (dict(fence_capacity_items=0), "fence_capacity_items"),
    (dict(mission_capacity_items=2.5), "mission_capacity_items"),
    (dict(cruise_alt_m=-3.0), "cruise_alt_m"),
    (dict(speed_max_m_s=1e308), "speed_max_m_s"),
    (dict(vehicle_kind="boat"), "vehicle_kind"),
])
def test_meaningless_profiles_are_refused_naming_the_field(change, field):
    with pytest.raises(ConfigError, match=field):
        PAPER_GROUP1.with_(**change)


def test_unknown_field_is_refused():
    with pytest.raises(ConfigError, match="unknown field"):
        PAPER_GROUP1.with_(top_speed=3)


def test_toml_profiles(tmp_path):
    f = tmp_path / "fleet.toml"
    f.write_text(
        '[quad]\nbase = "multirotor-small"\nspeed_max_m_s = "15m/s"\nturn_rate_max_rad_s = '
        '"40deg/s"\ncruise_alt_m = "80m"\n\n'
        '[wing]\nvehicle_kind = "plane"\nspeed_max_m_s = "40kn"\nspeed_min_m_s = 10\n'
        'turn_rate_max_rad_s = "20deg/s"\nheading_accel_max_rad_s2 = "5deg/s2"\n'
        'accel_max_m_s2 = 1\nclimb_rate_max_m_s = 3\ndescent_rate_max_m_s = 3\n'
        'cruise_alt_m = 320\ncruise_alt_datum = "amsl"\n\n'
        '[bad]\nbase = "multirotor-small"\nspeed_min_m_s = "20m/s"\n'
    )
    quad = load_vehicle_profile(f"{f}:quad")
    assert quad.name == "quad" and quad.vehicle_kind is VehicleKind.COPTER
    assert quad.speed_max_m_s == 15.0 and quad.cruise_alt_m == 80.0
    assert math.isclose(quad.turn_rate_max_rad_s, deg_to_rad(40))
    wing = load_vehicle_profile(f"{f}:wing")
    assert math.isclose(wing.speed_max_m_s, 40 * 1852 / 3600)
    assert wing.cruise_alt_datum is AltitudeDatum.AMSL
    with pytest.raises(ConfigError, match="speed_min_m_s"):
        load_vehicle_profile(f"{f}:bad")
    with pytest.raises(ConfigError, match="no profile \\[nope\\].*bad, quad, wing"):
        load_vehicle_profile(f"{f}:nope")
    with pytest.raises(ConfigError, match="no such file"):
        load_vehicle_profile(f"{tmp_path}/missing.toml:quad")
    (tmp_path / "broken.toml").write_text("[x\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_vehicle_profile(f"{tmp_path}/broken.toml:x")
    (tmp_path / "partial.toml").write_text('[p]\nspeed_max_m_s = 3\n')
    with pytest.raises(ConfigError, match="missing"):
        load_vehicle_profile(f"{tmp_path}/partial.toml:p")
    with pytest.raises(ConfigError, match="unknown profile"):
        load_vehicle_profile("jumbo-jet")


def test_parse_altitude_datum():
    assert parse_altitude("120m") == (120.0, AltitudeDatum.HOME)
    alt, datum = parse_altitude("1000ft:amsl")
    assert math.isclose(alt, 304.8) and datum is AltitudeDatum.AMSL
    with pytest.raises(ConfigError, match="datum"):
        parse_altitude("100m:agl2")


def _args(*argv):
    import argparse

    from gcs_planner.service.cmd_plan import add_plan_options

    p = argparse.ArgumentParser()
    add_plan_options(p)
    return p.parse_args(list(argv))


def test_cli_flags_override_the_profile():
    from gcs_planner.service.cmd_plan import request_from_args

    req = request_from_args(_args("--preset", "chicago-paper", "--vehicle-profile",
                                  "multirotor-small", "--max-speed", "12m/s", "--turn-rate",
                                  "40deg/s", "--tracking-error", "4m", "--fence-capacity", "90",
                                  "--cruise-alt", "100m"))
    p = req.profile
    assert p.speed_max_m_s == 12.0 and math.isclose(p.turn_rate_max_rad_s, deg_to_rad(40))
    assert p.tracking_error_m == 4.0 and p.fence_capacity_items == 90
    assert req.vehicle is VehicleKind.COPTER  # from the profile, no --vehicle given
    assert req.cruise_alt_rel_home_m == 100.0
    # a cruise altitude below the cap makes buildings above it obstacles
    assert math.isclose(req.obstacle_cutoff_m, 100.0 - ft_to_m(50))
    with pytest.raises(ConfigError, match="speed_min_m_s"):
        request_from_args(_args("--preset", "chicago-paper", "--min-speed", "40ft/s"))
    with pytest.raises(ConfigError, match="--turn-rate"):
        request_from_args(_args("--preset", "chicago-paper", "--turn-rate", "25furlongs"))
    with pytest.raises(ConfigError, match="--home-elevation"):
        request_from_args(_args("--preset", "chicago-paper", "--cruise-alt", "300m:amsl"))
    amsl = request_from_args(_args("--preset", "chicago-paper", "--cruise-alt", "300m:amsl",
                                   "--home-elevation", "180m"))
    assert math.isclose(amsl.cruise_alt_rel_home_m, 120.0)


def test_daemon_options_take_the_profile_fields():
    from pydantic import ValidationError

    from gcs_planner.service.daemon.models import PlanRequestBody
    from gcs_planner.service.daemon.planwork import to_plan_request

    body = PlanRequestBody.model_validate({
        "preset": "chicago-paper", "method": "seed",
        "options": {"vehicle_profile": "fixedwing-small", "max_speed": "20m/s",
                    "turn_rate": "30deg/s", "fence_capacity": 100}})
    req = to_plan_request("gcs_planner/geodata/chicago_loop.geojson", None, body.normalized())
    assert req.profile.speed_max_m_s == 20.0 and req.profile.fence_capacity_items == 100
    assert math.isclose(req.profile.turn_rate_max_rad_s, deg_to_rad(30))
    assert req.vehicle is VehicleKind.PLANE
    for bad in ({"min_speed": "50m/s"}, {"fence_capacity": True}, {"max_speed": True},
                {"vehicle_profile": "jumbo"}, {"turn_rate": "1e999deg/s"}):
        with pytest.raises(ValidationError):
            PlanRequestBody.model_validate({"preset": "chicago-paper", "options": bad})


@pytest.fixture(scope="module")
def profile_plans(tmp_path_factory):
    """The paper's query planned (seed) with each builtin profile, both scenarios."""
    from gcs_planner.enums import Scenario
    from gcs_planner.errors import NoPathError
    from gcs_planner.service.pipeline import PlanContext, run_plan
    from gcs_planner.service.request import Method, chicago_paper_request

    out = {}
    ctx = None
    for name, profile in BUILTIN_PROFILES.items():
        for scenario in Scenario:
            req = chicago_paper_request(method=Method.SEED, profile=profile, scenario=scenario)
            if ctx is None:
                ctx = PlanContext.load(req)
            try:
                out[name, scenario.value] = run_plan(
                    req, tmp_path_factory.mktemp(name), context=ctx, write_figures=False)
            except (NoPathError, PlannerInputError) as exc:
                out[name, scenario.value] = exc
    return out


from gcs_planner.errors import InputError as PlannerInputError  # noqa: E402


@pytest.mark.parametrize("name", sorted(BUILTIN_PROFILES))
@pytest.mark.parametrize("scenario", ["heading", "speed"])
def test_each_builtin_profile_plans_as_it_says(profile_plans, name, scenario):
    p = BUILTIN_PROFILES[name]
    o = profile_plans[name, scenario]
    radius = p.turn_radius_m if scenario == "heading" else p.turn_radius_min_speed_m
    if name == "fixedwing-small" and scenario == "heading":
        # documented: a 49 m turn radius at 22 m/s fits neither the paper's goal (45.7 m from
        # the area's north edge) nor a channel through its 853 m tall area
        assert isinstance(o, Exception) and f"{radius:.2f}" in str(o)
        return
    assert not isinstance(o, Exception), o
    pj = plan_document(o)
    assert o.status is PlanStatus.OK, o.error
    assert pj["vehicle_profile"]["name"] == name
    assert pj["vehicle_profile"]["speed_max_m_s"] == p.speed_max_m_s
    assert pj["vehicle"] == p.vehicle_kind.value
    # the seed keeps the profile's turn radius and is flown at the speed that radius allows
    assert pj["seed"]["radius_m"] == pytest.approx(radius)
    speed = p.speed_max_m_s if scenario == "heading" else p.speed_min_m_s
    assert pj["seed"]["objective_s"] == pytest.approx(pj["seed"]["length_m"] / speed, rel=1e-6)
    assert pj["limits"]["turn_rate_max_rad_s"] == p.turn_rate_max_rad_s
    # the free lower bound is one distance over each profile's max speed
    ref = profile_plans["paper-group1", "heading"]
    assert o.bounds.lower_bound_s * p.speed_max_m_s == pytest.approx(
        ref.bounds.lower_bound_s * PAPER_GROUP1.speed_max_m_s, rel=1e-6)


def test_profiles_change_objective_and_radius_in_order(profile_plans):
    pj = {k: plan_document(o) for k, o in profile_plans.items() if not isinstance(o, Exception)}
    paper_h, paper_s = pj["paper-group1", "heading"], pj["paper-group1", "speed"]
    # multirotor: 10 m/s against 9.144 m/s and a tighter turn: shorter and faster
    quad = pj["multirotor-small", "heading"]
    assert quad["seed"]["radius_m"] < paper_h["seed"]["radius_m"]
    assert quad["seed"]["length_m"] <= paper_h["seed"]["length_m"] + 1e-6
    assert quad["seed"]["objective_s"] < paper_h["seed"]["objective_s"]
    # min-speed seeds: the fixed wing turns wider (20.2 m vs 7.0 m) but flies 9 m/s, not 3 m/s
    wing = pj["fixedwing-small", "speed"]
    assert wing["seed"]["radius_m"] > 2 * paper_s["seed"]["radius_m"]
    assert wing["seed"]["length_m"] >= paper_s["seed"]["length_m"] - 1e-6
    assert wing["seed"]["objective_s"] < paper_s["seed"]["objective_s"]


def test_optimal_follows_the_profile_bounds(tmp_path):
    """The OCP's bounds come from the profile: a faster turn rate and speed change the optimum,
    and the verified trajectory keeps the profile's limits."""
    import numpy as np

    from gcs_planner.service.pipeline import run_plan
    from gcs_planner.service.request import Method, chicago_paper_request

    fast = PAPER_GROUP1.with_(name="fast", speed_max_m_s=12.0, turn_rate_max_rad_s=deg_to_rad(35))
    o = run_plan(chicago_paper_request(method=Method.OPTIMAL, profile=fast), tmp_path,
                 write_figures=False)
    assert o.status is PlanStatus.OK, o.error
    t = o.trajectory
    assert float(np.max(t.speed_m_s)) <= 12.0 + 1e-6
    assert float(np.max(np.abs(t.heading_rate_rad_s))) <= deg_to_rad(35) + 1e-6
    # the paper's aircraft needs at least 116 s here (lower bound at 9.144 m/s); 12 m/s beats it
    assert o.objective_s < 116.28 * ft_to_m(30) / 12.0 * 1.06
    assert o.seed.radius_m == pytest.approx(fast.turn_radius_m)
    assert o.profile == fast


def test_vehicle_profile_is_a_frozen_value():
    with pytest.raises(AttributeError):
        PAPER_GROUP1.speed_max_m_s = 3.0  # type: ignore[misc]
    assert isinstance(PAPER_GROUP1, VehicleProfile)
