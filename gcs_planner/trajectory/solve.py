"""Solve the optimal trajectory: problem → LGR + ph refinement → independent verification → result.

``solve_corridor`` is the core (minimal corridor + guess samples in); ``solve_optimal`` adapts a
planning ``SeedPath``.  ``seed_trajectory`` re-times a seed (the ``--method seed`` trajectory and
the initial guess).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from shapely.geometry import Polygon

from gcs_planner.errors import TrajectoryInfeasible, VerificationFailed
from gcs_planner.trajectory.dense import dense_phase
from gcs_planner.trajectory.guess import GuessPath, SeedTiming, retime_seed
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.problem import Corridor, OptimalControlProblem
from gcs_planner.trajectory.result import SolveProgress, TrajectoryResult
from gcs_planner.trajectory.verify import ControlHistory, verify

if TYPE_CHECKING:  # the LGR modules import casadi: only when something is solved
    from gcs_planner.trajectory.collocation import LGRTranscription, PhaseMesh

log = logging.getLogger(__name__)

Progress = Callable[[SolveProgress], None]

#: After a failed re-integration check the mesh tolerance is multiplied by (0.5 / ratio) ** this
#: (clipped to [0.05, 0.3]); ratio = re-integration error / its tolerance.  The position error
#: falls faster than linearly with the mesh tolerance (≈ tol^1.5–2 on the Chicago runs), so a
#: proportional cut (exponent 1) over-refines; 1/2 took the fewest passes over a 9-query Chicago
#: suite (3 start/goal pairs × heading / speed / speed from the wide corridor).
TIGHTEN_EXPONENT = 0.5


@dataclass(frozen=True)
class SolveOptions:
    """Settings of the optimal solve (defaults: the brief's).

    ``transcription``: "lgr" (default) or "trapezoid" (the uniform-mesh baseline).
    ``start_*`` / ``goal_*``: fixed boundary values (None = free, as the paper).
    """

    transcription: str = "lgr"
    mesh_tolerance: float = 1e-3
    initial_intervals: int = 2
    #: first mesh: one interval per this many seconds of the guess's time in a phase.  5 s (was 3 s)
    #: took 7-9 % less CPU over the 8-query Chicago suite (4 start/goal pairs x heading / speed),
    #: objectives within 4e-6 relative, all verified; 4 s and 6 s, or degree 5, did no better
    initial_interval_s: float | None = 5.0
    initial_degree: int = 4
    min_degree: int = 4
    max_degree: int = 10
    max_refinements: int = 8
    nlp_tolerance: float = 1e-6
    max_iterations: int = 1000
    verify_tolerance_m: float = 1.0
    #: integrator of the reported (independent) verification: scipy's solve_ivp (DOP853)
    verify_method: str = "solve_ivp"
    #: solve_ivp's tolerances in the verification (were 1e-10 / 1e-9): its own error on the
    #: Chicago routes (~1 km, 120 s) is then ~1e-5 m against the 1 m tolerance (reported errors
    #: moved by < 1e-6 m) and the speed scenario's verification takes ~25 % less
    verify_rtol: float = 1e-8
    verify_atol: float = 1e-7
    #: integrator of the checks inside mesh refinement: "solve_ivp" (the verification's own, so
    #: that the last passing check *is* the reported verification, not repeated) or "auto"
    #: (piecewise exact).  "solve_ivp" at verify_rtol took ~35 % less CPU a solve over the 8-query
    #: Chicago suite than "auto" + a separate solve_ivp verification, same objectives and passes
    refine_check_method: str = "solve_ivp"
    safety_margin_m: float = 0.0
    inset_m: float = 0.25
    guess_spacing_m: float = 1.0
    warm_barrier: bool = False
    #: refinement passes start from the previous pass's primal *and* dual solution (multipliers
    #: transferred to the new mesh) with IPOPT's warm-start point and a small barrier parameter
    warm_start: bool = True
    warm_start_mu: float = 1e-5
    expand: bool = False  # True: one flat SX graph (faster iterations, slower build); False: MX + map
    control_regularization: float = 1e-4
    position_budget_fraction: float = 0.0  # >0: goal-oriented refinement (experimental, pessimistic)
    trapezoid_segments: int = 8
    trapezoid_target_error_m: float = 1.0
    trapezoid_target_objective_s: float | None = None
    trapezoid_objective_rtol: float = 1e-5
    require_verified: bool = False
    start_heading_rad: float | None = None
    start_turn_rate_rad_s: float | None = None
    start_speed_m_s: float | None = None
    goal_heading_rad: float | None = None
    goal_turn_rate_rad_s: float | None = None
    goal_speed_m_s: float | None = None
    ipopt_options: tuple[tuple[str, Any], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        from gcs_planner.errors import ConfigError
        if self.transcription not in ("lgr", "trapezoid"):
            raise ConfigError(f"SolveOptions.transcription must be 'lgr' or 'trapezoid', got {self.transcription!r}")
        for name in ("mesh_tolerance", "nlp_tolerance", "verify_tolerance_m", "guess_spacing_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"SolveOptions.{name} must be > 0, got {getattr(self, name)!r}")
        if not 1 <= self.min_degree <= self.initial_degree <= self.max_degree:
            raise ConfigError("SolveOptions: need 1 <= min_degree <= initial_degree <= max_degree, got "
                              f"{self.min_degree}, {self.initial_degree}, {self.max_degree}")


def build_problem(corridor: Corridor, timing: SeedTiming, limits: VehicleLimits, scenario: Scenario,
                  options: SolveOptions) -> OptimalControlProblem:
    """The stated problem for a corridor, with the heading bound widened around the guess."""
    lo = float(timing.heading_rad.min()) - 2 * math.pi
    hi = float(timing.heading_rad.max()) + 2 * math.pi
    for h in (options.start_heading_rad, options.goal_heading_rad):
        if h is not None:
            lo, hi = min(lo, h - math.pi), max(hi, h + math.pi)
    return OptimalControlProblem(
        corridor, limits, scenario,
        start_heading_rad=options.start_heading_rad, start_turn_rate_rad_s=options.start_turn_rate_rad_s,
        start_speed_m_s=options.start_speed_m_s, goal_heading_rad=options.goal_heading_rad,
        goal_turn_rate_rad_s=options.goal_turn_rate_rad_s, goal_speed_m_s=options.goal_speed_m_s,
        heading_bounds_rad=(lo, hi), inset_m=options.inset_m)


# ---------------------------------------------------------------------- post-processing
def assemble(problem: OptimalControlProblem, phases: list, obstacles: Sequence[Polygon],
             options: SolveOptions, *, dense: bool = True,
             verification: Any = None, method: str = "solve_ivp", events_out: list[float] | None = None,
             events_s: Sequence[float] | None = None) -> tuple[dict[str, np.ndarray], Any]:
    """Dense samples, control history and verification of a solution (any transcription).

    ``dense=False`` skips the samples (returns ``{}``); a given ``verification`` is returned as it
    is instead of verifying again.  ``events_out`` / ``events_s``: see :func:`.verify.verify`."""
    lim = problem.limits
    cscale = problem.control_scale()
    starts = np.concatenate([[0.0], np.cumsum([ph.duration_s for ph in phases])])
    breaks, coeffs = [], []
    st_t, st_xy = [], []
    samples: dict[str, list] = {k: [] for k in ("t_s", "x_m", "y_m", "heading_rad", "heading_rate_rad_s",
                                              "speed_m_s", "u_heading_accel_rad_s2", "u_accel_m_s2", "phase")}
    for p, ph in enumerate(phases):
        t0, T = starts[p], ph.duration_s
        for s0, _s1, c in ph.control_pieces():
            breaks.append(t0 + T * s0)
            coeffs.append(c * cscale[:, None])
        s_pts = ph.state_points()
        phys = problem.to_physical(p, ph.x)
        st_t.append(t0 + T * s_pts)
        st_xy.append(np.stack([phys["x_m"], phys["y_m"]], -1))
    breaks.append(starts[-1])
    lo = -problem.control_scale()
    hist = ControlHistory(np.asarray(breaks), coeffs, lo, -lo)
    # dense samples: every mesh interval of every phase on a grid fine enough for plots and
    # missions, both ends included, so the CSV holds both sides of every control jump (two rows
    # at one time: the end of an interval, then the start of the next); states are the
    # collocation interpolants, controls the polynomials the verification integrates, unclipped
    # (where they cross a limit between collocation points the verification's integrator clips,
    # as a vehicle does, and its bounds check measures by how much: ControlHistory.excess)
    for p, ph in enumerate(phases if dense else ()):
        dense_phase(problem, p, ph, float(starts[p]), float(starts[p + 1]), cscale, samples)
    arrays = {k: np.concatenate(v) for k, v in samples.items()} if dense else {}
    if dense:  # round-off at the joints must not make time go back
        arrays["t_s"] = np.maximum.accumulate(arrays["t_s"])
    if verification is not None:
        return arrays, verification
    keys = ("x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s")
    # every phase is re-integrated from its own collocated start state (the drift measured is
    # the phase's and does not grow with the route: see verify's ``anchors``)
    anchors = []
    for p, ph in enumerate(phases):
        first = problem.to_physical(p, ph.x[:, :1])
        anchors.append((float(starts[p]), [float(first[k][0]) for k in keys]))
    start_state = anchors[0][1]
    t_all = np.concatenate(st_t)
    xy_all = np.concatenate(st_xy)
    ver = verify(control=hist, start_state=start_state, duration_s=float(starts[-1]), state_t_s=t_all,
                 state_xy_m=xy_all, limits=lim, scenario=problem.scenario, obstacles=obstacles,
                 tolerance_m=options.verify_tolerance_m, safety_margin_m=options.safety_margin_m,
                 method=method, events_out=events_out, events_s=events_s, anchors=anchors,
                 rtol=options.verify_rtol, atol=options.verify_atol)
    return arrays, ver


# ---------------------------------------------------------------------- the LGR solve
def solve_corridor(corridor: Corridor, guess: GuessPath, *, limits: VehicleLimits, scenario: Scenario | str,
                   obstacles: Sequence[Polygon] = (), options: SolveOptions = SolveOptions(),
                   progress: Progress | None = None, seed_objective_s: float | None = None,
                   lower_bound_s: float | None = None, label: str = "",
                   pass_hook: Callable[[int, float], None] | None = None) -> TrajectoryResult:
    """Minimum-time trajectory through ``corridor`` from the guess samples (see the module doc).

    ``pass_hook(pass, objective_s)``, if given, is called after every mesh pass's NLP solve.

    Raises
    ------
    TrajectoryInfeasible
        IPOPT failed (``solver_status`` carries its return status).
    VerificationFailed
        Only with ``options.require_verified``: solved but not verified.
    """
    t_start = time.perf_counter()
    scenario = Scenario.parse(scenario)
    timing = retime_seed(guess, limits, scenario)
    problem = build_problem(corridor, timing, limits, scenario, options)
    if seed_objective_s is None:
        seed_objective_s = float(guess.s_m[-1] - guess.s_m[0]) / limits.speed_max_m_s
    checked: dict = {}

    def check(phases: list) -> bool:
        """The whole verification passes; ``last_ratio`` = error / tolerance, at least 1.5 when
        only the clearance fails (the re-integrated path strays into an obstacle)."""
        checked["events"] = []
        checked["out"] = assemble(problem, phases, obstacles, options, dense=False,
                                  method=options.refine_check_method, events_out=checked["events"])
        checked["phases"] = phases
        ver = checked["out"][1]
        check.last_ratio = ver.max_reintegration_error_m / options.verify_tolerance_m
        if ver.min_obstacle_distance_m < options.safety_margin_m:
            check.last_ratio = max(check.last_ratio, 1.5)
        return ver.verified

    if options.transcription == "trapezoid":
        from gcs_planner.trajectory.trapezoid import solve_trapezoid
        phases, outcome, passes = solve_trapezoid(problem, timing, options, progress, label)
    else:
        phases, outcome, passes = _solve_lgr(problem, timing, options, progress, label, check, pass_hook)
    # The verification reported (and required before any mission) is always recomputed with
    # scipy's solve_ivp, independent of the integrator the refinement loop used for speed.
    reuse = checked.get("phases") is phases and options.refine_check_method == options.verify_method
    if reuse:
        arrays, ver = assemble(problem, phases, obstacles, options, verification=checked["out"][1])
    else:
        # the last check's kink / jump times of the same control history (if it was that one)
        # become solve_ivp's restart points: fewer rejected steps, and no step across a jump
        hints = checked["events"] if checked.get("phases") is phases else None
        arrays, ver = assemble(problem, phases, obstacles, options, method=options.verify_method,
                               events_s=hints)
    total = time.perf_counter() - t_start
    result = TrajectoryResult(
        scenario=scenario, **arrays, objective_s=outcome.objective_s, seed_objective_s=float(seed_objective_s),
        solve_time_s=total, iterations=outcome.iterations, mesh_refinements=passes,
        solver_status=outcome.status, verification=ver, guess_objective_s=timing.duration_s,
        lower_bound_s=lower_bound_s, method=options.transcription,
        collocation_points=int(sum(len(ph.state_points()) - 1 for ph in phases)),
        nlp_variables=int(outcome.w.size), build_time_s=outcome.build_time_s, label=label)
    log.info("%s %s: objective %.3f s (seed %.3f s), %d it, %d refinements, verified %s, %.3f s",
             options.transcription, scenario.value, result.objective_s, result.seed_objective_s,
             result.iterations, passes, ver.verified, total)
    if options.require_verified and not ver.verified:
        raise VerificationFailed(
            f"trajectory not verified: re-integration error {ver.max_reintegration_error_m:.3g} m, "
            f"clearance {ver.min_obstacle_distance_m:.3g} m, bounds_ok {ver.bounds_ok}",
            solver_status=outcome.status)
    return result


def initial_meshes(problem: OptimalControlProblem, timing: SeedTiming, options: SolveOptions) -> list[PhaseMesh]:
    """``initial_intervals`` per phase, or — with ``initial_interval_s`` — one interval per that
    many seconds of the guess's time in the phase (at least 1, at most 8)."""
    from gcs_planner.trajectory.collocation import PhaseMesh

    if options.initial_interval_s is None:
        return [PhaseMesh.uniform(options.initial_intervals, options.initial_degree)
                for _ in range(problem.n_phases)]
    from gcs_planner.trajectory.guess import junction_times
    tj = np.concatenate([[0.0], junction_times(problem.corridor, timing), [timing.t_s[-1]]])
    counts = np.clip(np.ceil(np.diff(tj) / options.initial_interval_s), 1, 8).astype(int)
    return [PhaseMesh.uniform(int(c), options.initial_degree) for c in counts]


def _ipopt(options: SolveOptions) -> dict:
    return {"tol": options.nlp_tolerance, "max_iter": options.max_iterations, **dict(options.ipopt_options)}


def _solve_lgr(problem: OptimalControlProblem, timing: SeedTiming, options: SolveOptions,
               progress: Progress | None, label: str,
               check: Callable[[list], bool] | None = None,
               pass_hook: Callable[[int, float], None] | None = None) -> tuple[list, Any, int]:
    """LGR solve with ph refinement to ``options.mesh_tolerance``; then, while ``check`` (the
    whole verification) fails, the tolerance is tightened (×0.05–0.3, by how far the error is off,
    see ``TIGHTEN_EXPONENT``) and refinement goes on (within ``max_refinements`` passes in all).
    ``check`` sets ``check.last_ratio`` = error / tolerance.  With ``options.warm_start`` every pass
    after the first starts from the previous solution *and* its multipliers mapped to the new mesh
    (:func:`.mesh.transfer_multipliers`), typically 1–7 IPOPT iterations a pass."""
    from gcs_planner.trajectory.collocation import LGRTranscription, is_acceptable
    from gcs_planner.trajectory.guess import guess_on_mesh
    from gcs_planner.trajectory.mesh import (
        PositionBudget,
        RefinementSettings,
        interval_errors,
        pass_errors,
        refine_phase,
        switch_brackets,
        transfer,
        transfer_multipliers,
    )

    settings = RefinementSettings(options.mesh_tolerance, options.min_degree, options.max_degree,
                                  options.max_refinements)
    tol = settings.tolerance
    meshes = initial_meshes(problem, timing, options)
    guess, t_ref = guess_on_mesh(problem, timing, meshes)
    lam = None
    prev_tr: LGRTranscription | None = None
    prev_out: Any = None
    iterations = 0
    build = 0.0
    passes = 0
    for refinement in range(settings.max_passes + 1):
        cb = None
        if progress is not None:
            def cb(it: int, obj: float, inf: float, r: int = refinement) -> None:
                progress(SolveProgress(r, it, obj, inf, label))
        ipopt = _ipopt(options)
        if refinement > 0 and options.warm_start:
            ipopt = {"warm_start_init_point": "yes", "mu_init": options.warm_start_mu,
                     "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
                     "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9,
                     "warm_start_mult_bound_push": 1e-9, **ipopt}
        elif refinement > 0 and options.warm_barrier:
            # primal warm start: start the barrier small and do not push the point off the bounds
            ipopt = {"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6, **ipopt}
        tr = LGRTranscription(problem, meshes, ipopt_options=ipopt, with_progress=progress is not None,
                              regularization=options.control_regularization, expand=options.expand)
        if refinement > 0 and options.warm_start and prev_tr is not None:
            lam = transfer_multipliers(prev_tr, prev_out.lam_x, prev_out.lam_g, tr)
        out = tr.solve(guess, t_ref_s=t_ref, lam_x=lam[0] if lam else None, lam_g=lam[1] if lam else None,
                       progress=cb)
        prev_tr, prev_out = tr, out
        iterations += out.iterations
        build += out.build_time_s
        if not is_acceptable(out.status):
            raise TrajectoryInfeasible(
                f"IPOPT failed on mesh pass {refinement} ({tr.n_w} variables, {problem.n_phases} phases)",
                solver_status=out.status)
        if pass_hook is not None:
            pass_hook(refinement, out.objective_s)
        budget = None
        if options.position_budget_fraction > 0:
            budget = PositionBudget(options.position_budget_fraction * options.verify_tolerance_m,
                                    out.objective_s, tol)
        starts = np.concatenate([[0.0], np.cumsum([ph.duration_s for ph in out.phases])])
        if budget is None:
            errs = pass_errors(problem, out.phases, tolerance=tol)
        else:
            errs = [interval_errors(problem, p, ph, position=budget, t0_s=float(starts[p]), tolerance=tol)
                    for p, ph in enumerate(out.phases)]
        worst = max(float(np.abs(e).max()) for e in errs)
        if log.isEnabledFor(logging.DEBUG):
            wp = int(np.argmax([np.abs(e).max() for e in errs]))
            wk = int(np.argmax(np.abs(errs[wp])))
            log.debug("worst interval: phase %d interval %d (h %.3g, N %d, T %.3g s, flagged %s)", wp, wk,
                      meshes[wp].fractions[wk], meshes[wp].degrees[wk], out.phases[wp].duration_s,
                      errs[wp][wk] < 0)
        log.debug("pass %d: objective %.4f s, %d it, max rel. ODE error %.2e", refinement,
                  out.objective_s, out.iterations, worst)
        if refinement == settings.max_passes:
            break
        if worst <= tol:
            if check is None or check(out.phases):
                break
            # tighten in proportion to how far the re-integration error is off (position error
            # scales about linearly with the local ODE error)
            tol *= float(np.clip((0.5 / max(check.last_ratio, 1e-9)) ** TIGHTEN_EXPONENT, 0.05, 0.3))
            log.debug("re-integration check failed: mesh tolerance tightened to %.1e", tol)
        step = RefinementSettings(tol, settings.min_degree, settings.max_degree, settings.max_passes)
        new_meshes = [refine_phase(m, e, step, switch_brackets(ph))
                      for m, e, ph in zip(meshes, errs, out.phases, strict=True)]
        guess = [transfer(ph, m) for ph, m in zip(out.phases, new_meshes, strict=True)]
        meshes = new_meshes
        lam = None
        passes += 1
    out.iterations = iterations
    out.build_time_s = build
    return out.phases, out, passes


# ---------------------------------------------------------------------- adapters from planning
def corridor_from_seed(seed: Any) -> Corridor:
    """The :class:`Corridor` of a planning ``SeedPath`` (its ordered corridor triangles)."""
    return Corridor(tuple(np.asarray(t.vertices_m, float) for t in seed.corridor),
                    tuple(seed.start_xy_m), tuple(seed.goal_xy_m))


def guess_path_from_seed(seed: Any, spacing_m: float = 1.0) -> GuessPath:
    """Samples of a planning ``SeedPath`` as a :class:`GuessPath`."""
    smp = seed.sample(spacing_m)
    return GuessPath(np.asarray(smp.s_m), np.asarray(smp.x_m), np.asarray(smp.y_m),
                     np.asarray(smp.heading_rad), np.asarray(smp.curvature_1_m))


def seed_objective_of(seed: Any, limits: VehicleLimits) -> float:
    """The seed flown at the fastest speed its radius allows (the paper's Triplanner objective)."""
    return float(seed.length_m) / limits.speed_for_radius_m_s(float(seed.radius_m))


def solve_optimal(seed: Any, *, limits: VehicleLimits, scenario: Scenario | str,
                  obstacles: Sequence[Polygon], options: SolveOptions = SolveOptions(),
                  progress: Progress | None = None, lower_bound_s: float | None = None,
                  label: str = "", pass_hook: Callable[[int, float], None] | None = None) -> TrajectoryResult:
    """Optimal trajectory through a planning ``SeedPath``'s corridor, seeded by its path
    (``pass_hook``: see :func:`solve_corridor`)."""
    return solve_corridor(corridor_from_seed(seed), guess_path_from_seed(seed, options.guess_spacing_m),
                          limits=limits, scenario=scenario, obstacles=obstacles, options=options,
                          progress=progress, seed_objective_s=seed_objective_of(seed, limits),
                          lower_bound_s=lower_bound_s, label=label, pass_hook=pass_hook)


def seed_trajectory(seed: Any, limits: VehicleLimits, scenario: Scenario | str, *,
                    spacing_m: float = 1.0, constant_speed: bool = False) -> TrajectoryResult:
    """The seed re-timed as a :class:`TrajectoryResult` (no verification: nothing was solved).

    ``constant_speed``: fly it at the one speed its radius allows (the paper's Triplanner timing);
    otherwise the paper's guess recipe (max speed on straights, radius-limited on arcs).
    """
    scenario = Scenario.parse(scenario)
    path = seed if isinstance(seed, GuessPath) else guess_path_from_seed(seed, spacing_m)
    speed = None
    if constant_speed:
        radius = getattr(seed, "radius_m", None)
        speed = limits.speed_max_m_s if radius is None else limits.speed_for_radius_m_s(float(radius))
    tm = retime_seed(path, limits, scenario, constant_speed_m_s=speed)
    phase = np.zeros(len(tm.t_s), dtype=int)
    if not isinstance(seed, GuessPath) and getattr(seed, "corridor", None):
        from gcs_planner.trajectory.guess import junction_times
        tj = junction_times(corridor_from_seed(seed), tm)
        phase = np.searchsorted(tj, tm.t_s, side="right")
    obj = seed_objective_of(seed, limits) if hasattr(seed, "length_m") else tm.duration_s
    return TrajectoryResult(
        scenario=scenario, t_s=tm.t_s, x_m=tm.x_m, y_m=tm.y_m, heading_rad=tm.heading_rad,
        heading_rate_rad_s=tm.heading_rate_rad_s, speed_m_s=tm.speed_m_s,
        u_heading_accel_rad_s2=tm.u_heading_accel_rad_s2, u_accel_m_s2=tm.u_accel_m_s2, phase=phase,
        objective_s=tm.duration_s, seed_objective_s=obj, solve_time_s=0.0, iterations=0,
        mesh_refinements=0, solver_status="seed", verification=None, guess_objective_s=tm.duration_s,
        method="seed")


def lower_bound_s(obstacles: Sequence[Polygon], area: Polygon, start_xy_m: Sequence[float],
                  goal_xy_m: Sequence[float], limits: VehicleLimits, radius_m: float = 0.0) -> float:
    """Exact shortest path length at clearance ``radius_m`` / max speed (planning's reference).

    With ``radius_m`` = the safety margin (0) this is a true lower bound of every objective; at the
    seed's radius it is the shortest *seed-like* path's time.
    """
    from gcs_planner.planning import exact_shortest_length_m
    r = max(float(radius_m), 1e-6)  # the reference needs r > 0; 1 µm is clearance 0 in effect
    return float(exact_shortest_length_m(obstacles, area, tuple(start_xy_m), tuple(goal_xy_m), r)) \
        / limits.speed_max_m_s
