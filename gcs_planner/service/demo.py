"""The main job: the paper's two scenarios on the embedded Chicago map (``gcs-planner demo``).

Scenario 1 — heading-rate control at max speed, seeded at R = 68 ft; scenario 2 — speed and
heading-rate control, seeded at R = 22.9 ft (plus corridor blending from the 68 ft corridor).
For each: the seed and the optimal trajectory, a Table-2-style comparison with the paper's
numbers and the lower bound, the paper's figures (6–11) as PNG, an altitude/speed profile, a
``report.md``, and a flight of the scenario-2 result in the built-in SITL with its
planned-vs-flown summary.
"""

from __future__ import annotations

import json
import logging
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from gcs_planner.enums import Scenario, SearchMode
from gcs_planner.mission.items import VehicleKind
from gcs_planner.plan import PlanBundle, PlanStatus, plan_document
from gcs_planner.service.pipeline import PlanContext, run_plan
from gcs_planner.service.request import PAPER_MARGIN_NOTE, Method, chicago_paper_request
from gcs_planner.units import m_to_ft

log = logging.getLogger(__name__)


#: Table 2 of the paper: (control, method, seed, objective s, compute time text).
PAPER_TABLE = (
    ("ψ", "Triplanner (R = 68 ft)", "—", 134.0, "4.07 ms"),
    ("ψ", "GPOPS-II", "Triplanner", 129.9, "2.12 s"),
    ("a, ψ", "Triplanner (R = 22.9 ft, flown at 10 ft/s)", "—", 364.0, "10.4 ms"),
    ("a, ψ", "GPOPS-II", "Triplanner", 120.4, "2.9 s"),
)


@dataclass
class DemoRow:
    control: str
    method: str
    seed: str
    objective_s: float | None
    compute_time: str
    compute_time_s: float | None
    paper_objective_s: float
    paper_time: str
    lower_bound_s: float | None = None
    corridor_bound_s: float | None = None
    seed_clearance_shortest_s: float | None = None
    verified: bool | None = None

    def gap(self, bound_s: float | None) -> float | None:
        """``objective / bound - 1`` (fraction), when both are known."""
        if self.objective_s is None or bound_s is None or bound_s <= 0:
            return None
        return self.objective_s / bound_s - 1.0


@dataclass
class DemoResult:
    out_dir: Path
    rows: list[DemoRow]
    outcomes: dict[str, PlanBundle]
    figures: list[str]
    flight: dict | None
    elapsed_s: float
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "rows": [r.__dict__ for r in self.rows],
            "figures": self.figures,
            "flight": self.flight,
            "elapsed_s": self.elapsed_s,
            "plans": {k: plan_document(v) for k, v in self.outcomes.items()},
            "notes": self.notes,
        }


class Progress:
    """Progress lines on stderr: ``[ 12.3 s] step: message``."""

    def __init__(self, stream=sys.stderr, enabled: bool = True) -> None:
        self.t0 = time.perf_counter()
        self.stream = stream
        self.enabled = enabled

    def __call__(self, step: str, message: str) -> None:
        if self.enabled:
            dt = time.perf_counter() - self.t0
            print(f"[{dt:6.1f} s] {step}: {message}", file=self.stream, flush=True)


def run_demo(out_dir: Path, *, quick: bool = False, fly: bool = True,
             progress: Progress | None = None) -> DemoResult:
    """Run both scenarios, write figures and report, fly scenario 2 in the SITL."""
    progress = progress or Progress()
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # The paper's Triplanner takes the first channel A* finds (SearchMode.FIRST).  The paper's
    # limits (3-9 m/s, 25 deg/s) fit a small multirotor, which also takes off vertically at the
    # start point: the SITL flight uses ArduPilot's copter conventions.
    base = chicago_paper_request(search=SearchMode.FIRST, vehicle=VehicleKind.COPTER)
    progress("map", f"loading {base.map_path.name}, triangulating free space")
    context = PlanContext.load(base)
    om = context.obstacle_map
    progress("map", f"{len(om.obstacles)} obstacles above "
             f"{m_to_ft(base.alt_cap_m - base.vertical_margin_m):.0f} ft; mesh built in "
             f"{context.build_time_s * 1e3:.0f} ms")

    def stage_progress(name):
        return lambda stage, frac, msg: progress(name, f"{stage} {frac * 100:3.0f}% {msg}")

    outcomes: dict[str, PlanBundle] = {}
    method = Method.OPTIMAL
    for key, scenario in (("scenario1", Scenario.HEADING), ("scenario2", Scenario.SPEED)):
        progress(key, f"{scenario.value} scenario: seed and optimal")
        req = base.with_(method=method, scenario=scenario)
        outcomes[key] = run_plan(req, out_dir / key, progress=stage_progress(key),
                                 context=context)

    rows = table_rows(outcomes)
    progress("figures", "paper figures 6-11 and the profile")
    figures = write_figures(out_dir, om, outcomes)
    flight = None
    notes: list[str] = []
    if fly:
        # The paper plans with no safety margin: its optimum grazes building corners (~0.2 m),
        # closer than any autopilot tracks (~2-3 m here).  The flight re-plans scenario 2 with
        # a margin larger than the tracking error, as an operator would.
        flight_req = base.with_(method=method, scenario=Scenario.SPEED,
                                safety_margin_m=None)  # the flight default margin
        progress("flight", f"re-planning scenario 2 with a {flight_req.safety_margin_m:g} m "
                 "safety margin for the flight (the profile's tracking error + the map's "
                 "position error, at least 5 m)")
        outcomes["flight_plan"] = run_plan(flight_req, out_dir / "flight_plan",
                                           progress=stage_progress("flight plan"))
        progress("flight", "flying it in the SITL (ArduPilot copter, mission mode)")
        try:
            from gcs_planner.service.demo_flight import fly_in_sitl

            if outcomes["flight_plan"].status is not PlanStatus.OK:
                raise RuntimeError("the flight plan did not verify; nothing is flown")
            flight = fly_in_sitl(out_dir / "flight_plan", out_dir / "flight",
                                 speedup=50.0 if not quick else 100.0,
                                 progress=lambda m: progress("flight", m))
        except Exception as exc:  # noqa: BLE001 - the demo reports, never hides, a failed flight
            log.exception("SITL flight failed")
            notes.append(f"SITL flight failed: {exc}")
            flight = {"ok": False, "error": str(exc)}
    elapsed = time.perf_counter() - t0
    result = DemoResult(out_dir, rows, outcomes, figures, flight, elapsed, notes)
    write_report(out_dir, result, context)
    (out_dir / "demo.json").write_text(json.dumps(result.to_json(), indent=2, default=str))
    return result


def table_rows(outcomes: dict[str, PlanBundle]) -> list[DemoRow]:
    """Table 2 rows, ours beside the paper's."""
    rows = []
    for key, (seed_row, opt_row) in (("scenario1", PAPER_TABLE[0:2]),
                                      ("scenario2", PAPER_TABLE[2:4])):
        b = outcomes[key]
        seed = b.seed
        bounds = b.bounds
        rows.append(DemoRow(seed_row[0], f"seed, Triplanner-style (R = "
                            f"{m_to_ft(seed.radius_m):.1f} ft)", "—", seed.objective_s,
                            f"{seed.query_ms:.2f} ms", seed.query_ms / 1e3, seed_row[3],
                            seed_row[4], lower_bound_s=bounds.lower_bound_s,
                            seed_clearance_shortest_s=bounds.seed_clearance_shortest_s))
        opt = b.optimal
        has = opt is not None and opt.objective_s is not None
        rows.append(DemoRow(opt_row[0], "optimal (LGR + IPOPT)", "seed",
                            opt.objective_s if has else None,
                            f"{opt.compute_time_s:.2f} s" if has else "failed",
                            opt.compute_time_s if has else None, opt_row[3], opt_row[4],
                            lower_bound_s=bounds.lower_bound_s,
                            corridor_bound_s=bounds.corridor_bound_s,
                            verified=None if b.verification is None else b.verification.verified))
    return rows


TABLE_HEAD = ("control", "method", "seed", "objective (s)", "compute time",
              "paper objective (s)", "paper time", "lower bound (s)", "corridor bound (s)",
              "gap to lower / corridor", "shortest at seed R (s)", "verified")


def _s(value: float | None, fmt: str = ".1f") -> str:
    return "—" if value is None else format(value, fmt)


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value * 100:.2f} %"


def format_table(rows: list[DemoRow]) -> str:
    """A terminal table (also valid Markdown); :data:`TABLE_NOTES` says what each bound is."""
    body = []
    for r in rows:
        optimal = r.corridor_bound_s is not None or r.verified is not None
        body.append((
            r.control, r.method, r.seed, _s(r.objective_s), r.compute_time,
            f"{r.paper_objective_s:.1f}", r.paper_time, _s(r.lower_bound_s),
            _s(r.corridor_bound_s),
            f"{_pct(r.gap(r.lower_bound_s))} / {_pct(r.gap(r.corridor_bound_s))}"
            if optimal else "",
            _s(r.seed_clearance_shortest_s),
            "" if r.verified is None else ("yes" if r.verified else "NO"),
        ))
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(TABLE_HEAD)]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(TABLE_HEAD), sep, *(line(b) for b in body)])


TABLE_NOTES = (
    "Lower bound: the exact shortest obstacle-free path over max speed; no trajectory is "
    "faster. Corridor bound: the shortest zero-clearance path inside the optimum's corridor "
    "over max speed; no trajectory confined to that corridor (as the optimum is) is faster. "
    "Gap: objective / bound - 1. Shortest at seed R: the exact shortest path keeping the "
    "seed's clearance radius, over max speed; a path keeping R cannot be faster, but the "
    "optimum keeps only the safety margin, so it is not a bound on it. Compute time: the "
    "seed's query; for an optimum, every solve it took (in the speed scenario both blended "
    "candidates) with its verification."
)


def write_figures(out_dir: Path, om, outcomes: dict[str, PlanBundle]) -> list[str]:
    """The paper's figures: 6/9 seeds over corridors, 7/10 optimal over seed, 8/11 states."""
    from gcs_planner.figures.plan import plot_optimal_figure, plot_seed_figure
    from gcs_planner.figures.profile import plot_profile
    from gcs_planner.figures.states import plot_states
    from gcs_planner.trajectory import VehicleLimits

    names = []
    spec = (("scenario1", "fig06_seed_R68ft.png", "fig07_optimal_heading.png",
             "fig08_states_heading.png", "Scenario 1 (heading-rate control, 30 ft/s)"),
            ("scenario2", "fig09_seed_R22.9ft.png", "fig10_optimal_speed.png",
             "fig11_states_speed.png", "Scenario 2 (speed and heading-rate control)"))
    for key, f_seed, f_opt, f_states, label in spec:
        oc = outcomes[key].run
        seed = oc.seed
        plot_seed_figure(out_dir / f_seed, om, seed,
                         title=f"{label}: seed path, R = {m_to_ft(seed.radius_m):.1f} ft, "
                         f"{seed.length_m:.0f} m, query {seed.query_time_s * 1e3:.2f} ms")
        names.append(f_seed)
        if oc.trajectory is not None:
            plot_optimal_figure(out_dir / f_opt, om, seed, oc.trajectory,
                                title=f"{label}: optimal {oc.trajectory.objective_s:.1f} s "
                                f"over its seed")
            names.append(f_opt)
            plot_states(out_dir / f_states, optimal=oc.trajectory, seed=oc.seed_trajectory,
                        limits=VehicleLimits.paper(),
                        title=f"{label}: states and controls (seed guess dashed)")
            names.append(f_states)
    best = outcomes["scenario2"]
    traj = best.run.trajectory if best.status is PlanStatus.OK else best.run.seed_trajectory
    plot_profile(out_dir / "profile_altitude_speed.png", traj,
                 cruise_alt_m=best.query.cruise_alt_rel_home_m,
                 alt_cap_m=best.query.alt_cap_m,
                 cutoff_m=best.query.obstacle_cutoff_m,
                 title="Scenario 2: altitude and speed along the route")
    names.append("profile_altitude_speed.png")
    return names


def write_report(out_dir: Path, result: DemoResult, context: PlanContext) -> None:
    """``report.md`` embedding the figures, with machine and versions."""
    from gcs_planner.service.cmd_version import dependency_versions

    vers = dependency_versions()
    lines = [
        "# gcs-planner demo: the paper's scenarios on the embedded Chicago map",
        "",
        f"Machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
        f"Python {platform.python_version()}, {platform.system()} {platform.release()}",
        "",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in vers.items()),
        "",
        f"Map: `geodata/chicago_loop.geojson`, {len(context.obstacle_map.obstacles)} obstacles "
        f"above 550 ft, mesh built in {context.build_time_s * 1e3:.0f} ms. Total demo time "
        f"{result.elapsed_s:.1f} s.",
        "",
        "## Table 2, ours beside the paper's",
        "",
        f"Scenarios 1 and 2: {PAPER_MARGIN_NOTE}.",
        "",
        format_table(result.rows),
        "",
        TABLE_NOTES,
        "",
        "The paper's building polygons are not published, so objective values are not "
        "comparable number for number; compare seed query time, optimal solve time, the "
        "improvement of each optimal objective over its seed, and the distance from the lower "
        "bound and the corridor bound.",
        "",
        "## Figures",
        "",
    ]
    for name in result.figures:
        lines += [f"![{name}]({name})", ""]
    if result.flight:
        lines += ["## SITL flight of scenario 2", "", "```",
                  json.dumps(result.flight, indent=2, default=str), "```", ""]
    for note in result.notes:
        lines.append(f"- {note}")
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
