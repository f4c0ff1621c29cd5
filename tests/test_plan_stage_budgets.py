"""Per-stage time budgets of ``plan`` (issue 12, "no step without a bound").

The stage clock is driven by a fake clock (each reading advances it by a fixed step), so every
outcome here follows from the number of clock readings, never from the machine's speed."""

from __future__ import annotations

import json

import pytest

from gcs_planner.checkpoints import checkpoint
from gcs_planner.errors import ConfigError, StageBudgetExceeded
from gcs_planner.service import stages as stages_mod
from gcs_planner.service.cli import main
from gcs_planner.service.request import Method, chicago_paper_request
from gcs_planner.service.stages import DEFAULT_STAGE_BUDGETS_S, StageClock, parse_stage_budgets


class FakeClock:
    """Seconds that advance by ``step_s`` at every reading."""

    def __init__(self, step_s: float) -> None:
        self.t = 0.0
        self.step_s = step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t


def test_a_checkpoint_past_the_budget_stops_the_stage_and_names_it():
    clock = StageClock({"mesh": 2.5}, clock=FakeClock(1.0))
    with pytest.raises(StageBudgetExceeded) as info, clock.stage("mesh"):
        for k in range(100):
            checkpoint(f"round {k}")
    msg = str(info.value)
    assert "stage 'mesh' exceeded its time budget of 2.5 s" in msg
    assert "--stage-budget mesh=SECONDS" in msg and "\n" not in msg
    assert info.value.stage == "mesh" and info.value.exit_code == 4
    assert clock.record["mesh"]["status"] == "exceeded"


def test_progress_is_reported_once_a_second_after_the_first_second():
    lines = []
    clock = StageClock(progress=lambda stage, f, msg: lines.append((stage, msg)),
                       clock=FakeClock(0.25))
    with clock.stage("seed", 0.1, "seed path"):
        for _ in range(20):
            checkpoint("channel search")
    # readings at 0.5, 0.75, ... s after the start: one line at >= 1 s, then one per second
    assert lines and all(stage == "seed" for stage, _ in lines)
    assert "seed path: 1.0 s of its 30 s budget (channel search)" == lines[0][1]
    assert 4 <= len(lines) <= 5
    assert clock.record["seed"]["status"] == "ok"


def test_a_stage_without_checkpoints_is_judged_at_its_end():
    clock = StageClock({"outputs": 0.5}, clock=FakeClock(1.0))
    with pytest.raises(StageBudgetExceeded, match="'outputs'"), clock.stage("outputs"):
        pass
    lenient = StageClock({"bounds": 0.5}, clock=FakeClock(1.0))
    with lenient.stage("bounds", fatal=False):
        pass
    assert lenient.record["bounds"]["status"] == "exceeded"


def test_no_checker_outside_a_stage():
    checkpoint("anything")  # no stage: nothing installed, nothing raised


@pytest.mark.parametrize("bad", ["mesh", "nope=3", "mesh=0", "mesh=-1", "mesh=abc",
                                 "mesh=inf", "mesh=1e9"])
def test_bad_stage_budget_values_are_config_errors(bad):
    with pytest.raises(ConfigError, match="--stage-budget"):
        parse_stage_budgets([bad])


def test_stage_budget_values_parse():
    assert parse_stage_budgets(["mesh=300", " Seed = 5s "]) == (("mesh", 300.0), ("seed", 5.0))
    assert set(DEFAULT_STAGE_BUDGETS_S) == {"load", "mesh", "seed", "optimal", "bounds",
                                            "outputs"}


def test_plan_json_records_every_stage_and_the_map_input(tmp_path):
    from gcs_planner.service.pipeline import run_plan

    bundle = run_plan(chicago_paper_request(method=Method.SEED), tmp_path / "p",
                      write_figures=False)
    doc = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert list(doc["stages"]) == ["load", "mesh", "seed", "bounds", "outputs"]
    for rec in doc["stages"].values():
        assert rec["status"] == "ok" and rec["budget_s"] > 0 and rec["time_s"] >= 0
    assert doc["map_input"]["repaired"] == 0
    assert doc["map_input"]["features_read"] >= doc["map_input"]["buildings"] > 0
    assert bundle.summary.stages == doc["stages"]


def test_the_mesh_stage_stops_at_its_budget_through_the_cli(tmp_path, monkeypatch, capsys):
    """The mesh build calls a checkpoint at each phase (free-space rings, constraints,
    triangulation, each clearance refinement round): with a clock that advances 100 s a
    reading, the first one is past a 50 s budget."""
    monkeypatch.setattr(stages_mod, "_perf_counter", FakeClock(100.0))
    out = tmp_path / "plan"
    code = main(["plan", "--preset", "chicago-paper", "--method", "seed", "--out", str(out),
                 "--no-figures", "--quiet", "--stage-budget", "load=1000",
                 "--stage-budget", "mesh=50"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 4, err
    assert err[-1].startswith("gcs-planner plan: error: stage 'mesh' exceeded its time budget "
                              "of 50 s"), err
    assert "free-space rings" in err[-1]
    assert not out.exists()  # a failed plan leaves no empty output folder


def test_the_seed_stage_stops_at_its_budget(tmp_path, monkeypatch):
    from gcs_planner.service.pipeline import run_plan

    monkeypatch.setattr(stages_mod, "_perf_counter", FakeClock(1.0))
    req = chicago_paper_request(method=Method.SEED,
                                stage_budgets_s=(("load", 1e4), ("mesh", 1e4), ("seed", 1.5)))
    with pytest.raises(StageBudgetExceeded, match="stage 'seed'"):
        run_plan(req, tmp_path / "p", write_figures=False)


def test_the_outputs_stage_stops_inside_the_mission_waypoint_selection(tmp_path, monkeypatch):
    """The mission's waypoint selection calls a checkpoint each pass: with a clock that
    advances 1 s a reading and an outputs budget of 1.5 s, it stops there, named."""
    from gcs_planner.service.pipeline import run_plan

    monkeypatch.setattr(stages_mod, "_perf_counter", FakeClock(1.0))
    req = chicago_paper_request(method=Method.SEED, stage_budgets_s=(
        ("load", 1e4), ("mesh", 1e4), ("seed", 1e4), ("bounds", 1e4), ("outputs", 1.5)))
    with pytest.raises(StageBudgetExceeded, match="stage 'outputs'") as exc:
        run_plan(req, tmp_path / "p", write_figures=False)
    assert "waypoints" in str(exc.value)


def test_an_optimal_stage_past_its_budget_keeps_the_seed_and_says_why(tmp_path, monkeypatch):
    from gcs_planner.plan import PlanStatus
    from gcs_planner.service.pipeline import run_plan

    monkeypatch.setattr(stages_mod, "_perf_counter", FakeClock(1.0))
    req = chicago_paper_request(stage_budgets_s={"load": 1e4, "mesh": 1e4, "seed": 1e4,
                                                 "optimal": 0.5, "bounds": 1e4,
                                                 "outputs": 1e4})
    bundle = run_plan(req, tmp_path / "p", write_figures=False)
    assert bundle.status is PlanStatus.SEED_ONLY and not bundle.uploadable()
    assert "stage 'optimal' exceeded its time budget of 0.5 s" in bundle.error
    assert bundle.summary.stages["optimal"]["status"] == "exceeded"


def test_repairs_are_counted_in_plan_json_and_the_plan_output(tmp_path, capsys):
    """Two swapped vertices (a bow-tie) in one footprint: repaired, never shrunk, and counted
    where the user looks: the plan's summary and plan.json (not only ``map info``)."""
    from gcs_planner.presets import CHICAGO_PAPER, geodata_dir

    doc = json.loads((geodata_dir() / CHICAGO_PAPER.map_file).read_text())
    ring = next(f["geometry"]["coordinates"][0] for f in doc["features"]
                if f["geometry"]["type"] == "Polygon" and len(f["geometry"]["coordinates"][0]) == 5)
    ring[1], ring[2] = ring[2], ring[1]
    city = tmp_path / "city.geojson"
    city.write_text(json.dumps(doc))
    out = tmp_path / "plan"
    code = main(["plan", "--preset", "chicago-paper", "--map", str(city), "--method", "seed",
                 "--out", str(out), "--no-figures", "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    plan = json.loads((out / "plan.json").read_text())
    assert plan["map_input"]["repaired"] == 1
    assert "1 footprint(s) repaired (never shrunk)" in text
    assert "stages     load " in text and "outputs " in text
