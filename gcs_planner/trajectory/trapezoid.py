"""How (2): the same problem by a plain uniform-mesh trapezoidal transcription (the baseline).

Each phase has ``n`` equal segments; states and controls live at the ``n + 1`` nodes; defects
``X_{i+1} − X_i = (T/2n)(f_i + f_{i+1})``.  Links, bounds and objective come from the same
:class:`~gcs_planner.trajectory.problem.OptimalControlProblem` as the LGR transcription.  The mesh
is refined uniformly (segments doubled) until the re-integration error meets the target.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from gcs_planner.errors import TrajectoryInfeasible
from gcs_planner.trajectory.collocation import DEFAULT_IPOPT, NlpOutcome, PhaseMesh, is_acceptable
from gcs_planner.trajectory.guess import SeedTiming, guess_on_mesh
from gcs_planner.trajectory.problem import OptimalControlProblem
from gcs_planner.trajectory.result import SolveProgress

log = logging.getLogger(__name__)


@dataclass
class TrapPhase:
    """A phase on a uniform trapezoidal mesh (scaled variables)."""

    x: np.ndarray   #: (nx, n+1)
    u: np.ndarray   #: (nu, n+1)
    duration_s: float

    def state_points(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.x.shape[1])

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, 1.0)
        nodes = self.state_points()
        return (np.vstack([np.interp(s, nodes, row) for row in self.x]),
                np.vstack([np.interp(s, nodes, row) for row in self.u]))

    def dense_states(self, per_point: int = 2) -> tuple[np.ndarray, np.ndarray]:
        s = np.linspace(0.0, 1.0, per_point * (self.x.shape[1] - 1) + 1)
        return s, self.evaluate(s)[0]

    def control_pieces(self) -> list[tuple[float, float, np.ndarray]]:
        nodes = self.state_points()
        return [(float(nodes[i]), float(nodes[i + 1]),
                 np.stack([self.u[:, i + 1] - self.u[:, i], self.u[:, i]], axis=1))
                for i in range(len(nodes) - 1)]


def _build(problem: OptimalControlProblem, n: int, ipopt: dict) -> tuple[ca.Function, int, int]:
    nx, nu, n_ph = problem.n_states, problem.n_controls, problem.n_phases
    per = nx * (n + 1) + nu * (n + 1) + 1
    w = ca.SX.sym("w", per * n_ph)
    par = ca.SX.sym("p", 1 + 4 * n_ph)
    g = []
    xs = []
    for p in range(n_ph):
        o = p * per
        x = ca.reshape(w[o:o + nx * (n + 1)], nx, n + 1)
        u = ca.reshape(w[o + nx * (n + 1):o + per - 1], nu, n + 1)
        tau = w[o + per - 1]
        c = [par[1 + 4 * p + i] for i in range(4)]
        f = ca.vertcat(*problem.rhs_scaled(c, x, u, lib=ca))
        dt = par[0] * tau / n
        g.append(ca.vec(x[:, 1:] - x[:, :-1] - 0.5 * dt * (f[:, 1:] + f[:, :-1])))
        xs.append(x)
    for p, lk in enumerate(problem.links):
        xa, xb = xs[p][:, -1], xs[p + 1][:, 0]
        for i, j in zip(lk.shared_prev, lk.shared_next, strict=True):
            g.append(xa[i] - xb[j])
        g.append(xa[3:] - xb[3:])
    obj = ca.sum1(ca.vertcat(*[w[p * per + per - 1] for p in range(n_ph)])) / n_ph
    gg = ca.vertcat(*g)
    solver = ca.nlpsol("trap", "ipopt", {"x": w, "p": par, "f": obj, "g": gg},
                       {"ipopt": dict(ipopt), "print_time": False})
    return solver, per, int(gg.shape[0])


def _solve_once(problem: OptimalControlProblem, n: int, guess: list[TrapPhase], t_ref: float,
                ipopt: dict) -> tuple[list[TrapPhase], NlpOutcome]:
    t0 = time.perf_counter()
    solver, per, ng = _build(problem, n, ipopt)
    bt = time.perf_counter() - t0
    nx, nu = problem.n_states, problem.n_controls
    lbx, ubx, x0 = [], [], []
    ulo, uhi = problem.control_bounds()
    for p, ph in enumerate(guess):
        xl, xh = problem.state_bound_columns(p, n + 1)
        lbx += [xl.ravel(order="F"), np.repeat(ulo[:, None], n + 1, 1).ravel(order="F"), [0.0]]
        ubx += [xh.ravel(order="F"), np.repeat(uhi[:, None], n + 1, 1).ravel(order="F"),
                [problem.duration_max_s[p] / t_ref]]
        x0 += [ph.x.ravel(order="F"), ph.u.ravel(order="F"), [ph.duration_s / t_ref]]
    lbx, ubx, x0 = (np.concatenate(v) for v in (lbx, ubx, x0))
    par = np.concatenate([[t_ref]] + [problem.coeff_vector(p) for p in range(problem.n_phases)])
    t1 = time.perf_counter()
    res = solver(x0=np.clip(x0, lbx, ubx), p=par, lbx=lbx, ubx=ubx, lbg=np.zeros(ng), ubg=np.zeros(ng))
    st = time.perf_counter() - t1
    stats = solver.stats()
    w = np.asarray(res["x"]).ravel()
    phases = []
    for p in range(problem.n_phases):
        o = p * per
        phases.append(TrapPhase(w[o:o + nx * (n + 1)].reshape((nx, n + 1), order="F"),
                                w[o + nx * (n + 1):o + per - 1].reshape((nu, n + 1), order="F"),
                                float(w[o + per - 1] * t_ref)))
    out = NlpOutcome(phases, float(sum(ph.duration_s for ph in phases)), int(stats.get("iter_count", -1)),
                     str(stats.get("return_status", "unknown")), bool(stats.get("success", False)), w,
                     np.asarray(res["lam_x"]).ravel(), np.asarray(res["lam_g"]).ravel(), st, bt)
    return phases, out


def _guess(problem: OptimalControlProblem, timing: SeedTiming, n: int) -> tuple[list[TrapPhase], float]:
    lgr, t_ref = guess_on_mesh(problem, timing, [PhaseMesh.uniform(n, 1)] * problem.n_phases)
    return [TrapPhase(ph.x, np.hstack([ph.u, ph.u[:, -1:]]), ph.duration_s) for ph in lgr], t_ref


def _resample(ph: TrapPhase, n: int) -> TrapPhase:
    s = np.linspace(0.0, 1.0, n + 1)
    x, u = ph.evaluate(s)
    return TrapPhase(x, u, ph.duration_s)


def solve_trapezoid(problem: OptimalControlProblem, timing: SeedTiming, options: Any,
                    progress: Any = None, label: str = "") -> tuple[list[TrapPhase], NlpOutcome, int]:
    """Uniform trapezoid solve, doubling segments per phase until the re-integration error is
    below ``options.trapezoid_target_error_m`` and — when ``trapezoid_target_objective_s`` is set —
    the objective is within ``trapezoid_objective_rtol`` of it (or 6 doublings)."""
    from gcs_planner.trajectory.solve import assemble

    ipopt = {**DEFAULT_IPOPT, "tol": options.nlp_tolerance, "max_iter": options.max_iterations,
             **dict(options.ipopt_options)}
    n = options.trapezoid_segments
    guess, t_ref = _guess(problem, timing, n)
    iterations, build = 0, 0.0
    target = getattr(options, "trapezoid_target_error_m", options.verify_tolerance_m)
    for doubling in range(7):
        phases, out = _solve_once(problem, n, guess, t_ref, ipopt)
        iterations += out.iterations
        build += out.build_time_s
        if progress is not None:
            progress(SolveProgress(doubling, out.iterations, out.objective_s, 0.0, label))
        if not is_acceptable(out.status):
            raise TrajectoryInfeasible(f"IPOPT failed on the trapezoid mesh of {n} segments/phase",
                                       solver_status=out.status)
        _, ver = assemble(problem, phases, (), options, dense=False)
        log.debug("trapezoid n=%d: objective %.4f s, error %.3g m", n, out.objective_s,
                  ver.max_reintegration_error_m)
        j_ref = getattr(options, "trapezoid_target_objective_s", None)
        j_ok = j_ref is None or abs(out.objective_s - j_ref) <= options.trapezoid_objective_rtol * j_ref
        if (ver.max_reintegration_error_m <= target and j_ok) or doubling == 6:
            break
        n *= 2
        guess = [_resample(ph, n) for ph in phases]
    out.iterations = iterations
    out.build_time_s = build
    return phases, out, doubling
