"""ph mesh refinement for the LGR transcription (after Patterson & Rao's hp/ph method in GPOPS-II).

The error of interval k is the relative ODE error: take N_k + 1 new LGR points in the interval,
interpolate states (degree N_k) and controls (degree N_k − 1) there, integrate the dynamics with
the LGR integration matrix from the interval's start, and compare with the interpolated state::

    e_k = max_states max_points |X̂ − X| / (1 + max_points |X|)

(for the heading the error is absolute, in rad: the unwrapped heading grows along the route,
which would dilute the relative measure, and the position error grows with it).
Beyond GPOPS-II: the interpolated control is clipped to its limits before integrating (the
flyable control), and an overshoot of the interpolated ω̂ / v̂ beyond their bounds counts as error.
For states linear in the control (ω̇ = ψ, v̇ = a) the plain estimate is identically zero — the
polynomials are self-consistent — so without this a bang-bang switch inside an interval (the
polynomial control overshooting ±1) would never be refined, and re-integration would disagree.

Where e_k > tol the degree rises by P = ⌈log(e_k/tol) / log N_k⌉; above ``max_degree`` the
interval splits into max(⌈(N_k + P)/min_degree⌉, 2) equal parts of ``min_degree`` points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gcs_planner.trajectory.collocation import (
    LGRTranscription,
    PhaseMesh,
    PhaseSolution,
    _control_fit_matrix,
    lagrange_matrix,
    lgr_diff_matrix,
    lgr_points,
    lgr_quadrature_weights,
)
from gcs_planner.trajectory.polybatch import outside_integrals
from gcs_planner.trajectory.problem import OptimalControlProblem
from gcs_planner.trajectory.reintegration import outside_integral, poly_range
from gcs_planner.trajectory.verify import BOUNDS_REL_TOL


@dataclass(frozen=True)
class RefinementSettings:
    tolerance: float = 1e-3
    min_degree: int = 4
    max_degree: int = 10
    max_passes: int = 6


#: Overshoot of the scaled ω̂ / v̂ interpolant beyond its bound that is tolerated (= the
#: verification's relative bound tolerance); more counts as interval error.
OVERSHOOT_TOL = 1e-3
#: Share of the verification's control tolerance (the change clipping makes to ω / v, see
#: :meth:`.reintegration.ControlHistory.excess`) above which an interval is refined.  0.5 (was 0.25):
#: 2 refinement passes instead of 4 on the Chicago heading query, objectives within 7e-7 relative
#: over the 8-query Chicago suite, all verified (re-integration error <= 0.031 m of 1 m; the
#: verification's own control-bound check is unchanged)
CONTROL_IMPULSE_SHARE = 0.5
#: Flagged (switch) intervals are cut at their switch once their error exceeds this × tolerance.
SWITCH_FACTOR = 0.1


@lru_cache(maxsize=64)
def lgr_integration_matrix(n: int) -> np.ndarray:
    """A (n, n): X[1:] − X[0] = A @ F for the n LGR points plus the right end."""
    return np.linalg.inv(lgr_diff_matrix(n)[:, 1:])


@dataclass(frozen=True)
class PositionBudget:
    """Goal-oriented refinement (beyond GPOPS-II): each interval's local state errors are
    propagated to a predicted end-position error — α error × triangle size, heading error × v ×
    time left, heading-rate error × ω_max v (time left)²/2, speed error × time left — and compared
    with its time share of ``budget_m`` (a fraction of the verification tolerance)."""

    budget_m: float
    total_s: float
    tolerance: float


@lru_cache(maxsize=64)
def _error_matrices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sig = np.append(lgr_points(n + 1), 1.0)
    return (lagrange_matrix(np.append(lgr_points(n), 1.0), sig).T,
            lagrange_matrix(lgr_points(n), sig[:n + 1]).T,
            lgr_integration_matrix(n + 1).T)


def interval_errors(problem: OptimalControlProblem, phase: int, ph: PhaseSolution, *,
                    position: PositionBudget | None = None, t0_s: float = 0.0,
                    tolerance: float = 1e-3) -> np.ndarray:
    """Relative ODE error of every interval of ``ph`` (see the module docstring); negative where
    the error comes with a saturated control or a state overshoot (a switch inside the interval).

    With ``position`` the error is max(relative error, tolerance × (predicted end-position error
    of the interval's local errors / its share of the position budget)) — see
    :class:`PositionBudget`; ``t0_s`` is the phase's start time.  An interval whose control
    polynomial crosses its limit by enough that clipping changes ω or v by more than
    :data:`CONTROL_IMPULSE_SHARE` of the verification's tolerance gets an error above
    ``tolerance`` (flagged: it is split at its switch)."""
    coeffs = problem.coeff_vector(phase)
    lo, hi = problem.state_bounds(phase)
    lim = problem.limits
    tri = problem.corridor.triangles_m[phase]
    diam = float(max(np.hypot(*(tri[i] - tri[j])) for i, j in ((0, 1), (1, 2), (0, 2))))
    b = ph.mesh.breaks()
    errs = []
    for k, h in enumerate(ph.mesh.fractions):
        xk, uk, n = ph.interval(k)
        lx, lu, at = _error_matrices(n)
        L = n + 1
        xi = xk @ lx                                          # (nx, L+1)
        raw = uk @ lu
        ui = np.clip(raw, -1.0, 1.0)                          # (nu, L), flyable
        f = np.vstack(problem.rhs_scaled(coeffs, xi[:, :L], ui, lib=np))
        f *= 0.5 * ph.duration_s * h
        xhat = xi[:, :1] + f @ at
        denom = 1.0 + np.abs(xi).max(axis=1)
        denom[3] = 1.0  # heading: absolute (rad) — unwrapped headings grow, positions do not care
        err = np.abs(xhat - xi[:, 1:]).max(axis=1) / denom
        over = max(0.0, float(np.max(xi[4:] - hi[4:, None])), float(np.max(lo[4:, None] - xi[4:])))
        over = over if over > OVERSHOOT_TOL else 0.0
        clipped = bool(np.any(np.abs(raw) > 1.0 + 1e-6))
        e = max(float(err.max()), over)
        # the control polynomial's excess over its limit, integrated over the interval, is what
        # clipping it changes in ω (ψ) or v (a): past CONTROL_IMPULSE_SHARE of the verification's
        # bound tolerance it counts as error (it shrinks with the interval, so splitting helps)
        imp = control_impulse_ratio(problem, uk @ _control_fit_matrix(n), ph.duration_s * h)
        if imp > CONTROL_IMPULSE_SHARE:
            clipped = True
            e = max(e, tolerance * imp / CONTROL_IMPULSE_SHARE)
        if position is not None and position.total_s > 0:
            d = np.abs(xhat - xi[:, 1:]).max(axis=1)          # absolute, scaled units
            t_left = max(position.total_s - (t0_s + b[k + 1] * ph.duration_s), 0.0)
            v = lim.speed_max_m_s
            e_pos = (d[:3].max() * diam + d[3] * v * t_left
                     + 0.5 * d[4] * lim.turn_rate_max_rad_s * v * t_left ** 2)
            if len(d) > 5:
                e_pos += d[5] * v * t_left
            share = position.budget_m * max(h * ph.duration_s, 1e-6) / position.total_s
            e = max(e, position.tolerance * e_pos / share)
        # a negative error flags "non-smooth here" (saturated control / state overshoot): split
        errs.append(-e if (clipped or over > 0) and e > 0 else e)
    return np.asarray(errs)


def pass_errors(problem: OptimalControlProblem, phases: list[PhaseSolution], *,
                tolerance: float = 1e-3) -> list[np.ndarray]:
    """:func:`interval_errors` of every phase of a pass (no position budget), the intervals of one
    degree batched over all phases: the same arithmetic per interval (max 1e-12 relative apart from
    the one-interval form), about 3x faster a pass on the Chicago corridors."""
    nx = problem.n_states
    groups: dict[int, list[tuple[int, int]]] = {}
    for p, ph in enumerate(phases):
        for k, n in enumerate(ph.mesh.degrees):
            groups.setdefault(n, []).append((p, k))
    errs = [np.zeros(len(ph.mesh.degrees)) for ph in phases]
    bounds = [problem.state_bounds(p) for p in range(len(phases))]
    for n, members in groups.items():
        lx, lu, at = _error_matrices(n)
        L = n + 1
        X = np.empty((len(members), nx, n + 1))
        U = np.empty((len(members), problem.n_controls, n))
        width = np.empty(len(members))
        for i, (p, k) in enumerate(members):
            xk, uk, _ = phases[p].interval(k)
            X[i], U[i] = xk, uk
            width[i] = phases[p].duration_s * phases[p].mesh.fractions[k]
        cf = np.array([problem.coeff_vector(p) for p, _ in members]).T[:, :, None]  # (4, B, 1)
        lo = np.array([bounds[p][0] for p, _ in members])                         # (B, nx)
        hi = np.array([bounds[p][1] for p, _ in members])
        xi = np.matmul(X, lx).transpose(1, 0, 2)                                  # (nx, B, L+1)
        raw = np.matmul(U, lu)                                                    # (B, nu, L)
        ui = np.clip(raw, -1.0, 1.0).transpose(1, 0, 2)
        f = np.stack(problem.rhs_scaled(cf, xi[:, :, :L], ui, lib=np))            # (nx, B, L)
        f *= 0.5 * width[None, :, None]
        xhat = xi[:, :, :1] + np.matmul(f, at)
        denom = 1.0 + np.abs(xi).max(axis=2)
        denom[3] = 1.0
        err = (np.abs(xhat - xi[:, :, 1:]).max(axis=2) / denom).max(axis=0)      # (B,)
        over = np.maximum(0.0, np.maximum((xi[4:] - hi.T[4:, :, None]).max(axis=(0, 2)),
                                          (lo.T[4:, :, None] - xi[4:]).max(axis=(0, 2))))
        over = np.where(over > OVERSHOOT_TOL, over, 0.0)
        clipped = np.any(np.abs(raw) > 1.0 + 1e-6, axis=(1, 2))
        e = np.maximum(err, over)
        coef = np.matmul(U, _control_fit_matrix(n))                               # (B, nu, n)
        spread = np.abs(coef[:, :, :-1]).sum(axis=2)
        inside = np.all((coef[:, :, -1] - spread > -1.0) & (coef[:, :, -1] + spread < 1.0), axis=1)
        # where the cheap bound leaves it open: the exact ratio (control_impulse_ratio),
        # batched over the group's open intervals
        imps = np.zeros(len(members))
        open_ = np.nonzero(~inside)[0]
        if open_.size:
            imps[open_] = _impulse_ratios(problem, coef[open_], width[open_])
        for i, (p, k) in enumerate(members):
            ei, ci = float(e[i]), bool(clipped[i])
            if not inside[i]:
                imp = float(imps[i])
                if imp > CONTROL_IMPULSE_SHARE:
                    ci = True
                    ei = max(ei, tolerance * imp / CONTROL_IMPULSE_SHARE)
            errs[p][k] = -ei if (ci or over[i] > 0) and ei > 0 else ei
    return errs


def control_impulse_ratio(problem: OptimalControlProblem, coeffs: np.ndarray, width_s: float) -> float:
    """The largest change clipping the scaled control polynomials ``coeffs`` (nu, N) of an
    interval of ``width_s`` seconds makes to the state each drives (ω for ψ, v for a), over the
    verification's tolerance for that state (``BOUNDS_REL_TOL`` of its limit)."""
    lim = problem.limits
    caps = [lim.turn_rate_max_rad_s, lim.speed_max_m_s]
    scale = problem.control_scale()
    worst = 0.0
    for c, sc, cap in zip(coeffs, scale, caps, strict=False):
        c = np.asarray(c, float)
        lo, hi = poly_range(c, -1.0, 1.0)
        if lo >= -1.0 and hi <= 1.0:
            continue
        worst = max(worst, outside_integral(c, -1.0, 1.0) * width_s * sc / (BOUNDS_REL_TOL * cap))
    return worst


def _impulse_ratios(problem: OptimalControlProblem, coeffs: np.ndarray, width_s: np.ndarray) -> np.ndarray:
    """:func:`control_impulse_ratio` of every interval of ``coeffs`` (B, nu, N), ``width_s`` (B,)
    (the same arithmetic, its roots batched: :func:`.polybatch.outside_integrals`)."""
    lim = problem.limits
    caps = [lim.turn_rate_max_rad_s, lim.speed_max_m_s]
    scale = problem.control_scale()
    worst = np.zeros(len(coeffs))
    for j, (sc, cap) in enumerate(zip(scale, caps, strict=False)):
        worst = np.maximum(worst, outside_integrals(coeffs[:, j, :], -1.0, 1.0) * width_s * sc
                           / (BOUNDS_REL_TOL * cap))
    return worst


def switch_brackets(ph: PhaseSolution) -> list[tuple[float, float]]:
    """Per interval, the normalised (σ_a, σ_b) ⊂ [0, 1] between the two consecutive collocation
    points where the control jumps most: where a bang-bang switch sits."""
    out = []
    for k in range(len(ph.mesh.degrees)):
        _, uk, n = ph.interval(k)
        sig = (lgr_points(n) + 1.0) / 2.0
        if n < 2:
            out.append((0.0, 1.0))
            continue
        jump = np.abs(np.diff(uk, axis=1)).max(axis=0)
        j = int(np.argmax(jump))
        out.append((float(sig[j]), float(sig[j + 1])))
    return out


def refine_phase(mesh: PhaseMesh, errors: np.ndarray, settings: RefinementSettings,
                 switches: list[tuple[float, float]] | None = None) -> PhaseMesh:
    """The ph update of one phase's mesh (unchanged intervals stay as they are).

    A flagged interval (negative error: a switch inside) is cut around its switch bracket
    (``switches``, from :func:`switch_brackets`): [0, a], [a, b], [b, 1] — the switch is then
    isolated in a short interval; without brackets it is split into equal parts."""
    fr: list[float] = []
    dg: list[int] = []
    for k, (h, n, e) in enumerate(zip(mesh.fractions, mesh.degrees, errors, strict=True)):
        cuts = []
        if e < -SWITCH_FACTOR * settings.tolerance and switches is not None:
            cuts = [c for c in switches[k] if 0.02 < c < 0.98]
        if cuts:
            edges = [0.0, *cuts, 1.0]
            for lo_, hi_ in zip(edges[:-1], edges[1:], strict=True):
                fr.append(h * (hi_ - lo_))
                dg.append(max(settings.min_degree, n - 1))
            continue
        if abs(e) <= settings.tolerance:
            fr.append(h)
            dg.append(n)
            continue
        if e < 0:  # a switch inside: h-refine (a higher degree cannot fit a kink)
            parts = int(min(6, max(2, math.ceil(math.sqrt(abs(e) / settings.tolerance)) + 1)))
            fr.extend([h / parts] * parts)
            dg.extend([max(settings.min_degree, n - 1)] * parts)
            continue
        p_inc = max(1, math.ceil(math.log(e / settings.tolerance) / math.log(max(n, 2))))
        n_new = n + p_inc
        if n_new <= settings.max_degree:
            fr.append(h)
            dg.append(n_new)
        else:
            parts = max(math.ceil(n_new / settings.min_degree), 2)
            fr.extend([h / parts] * parts)
            dg.extend([settings.min_degree] * parts)
    total = sum(fr)
    return PhaseMesh(tuple(f / total for f in fr), tuple(dg))


def _same_mesh(a: PhaseMesh, b: PhaseMesh) -> bool:
    """Equal degrees and fractions within 1e-13 (``np.allclose(rtol=0, atol=1e-13)`` without its
    overhead: this runs for every phase of every pass, twice)."""
    return a.degrees == b.degrees and all(abs(x - y) <= 1e-13 for x, y in zip(a.fractions, b.fractions, strict=True))


def _interpolate(ph: PhaseSolution, s: np.ndarray, *, states: bool) -> np.ndarray:
    """``ph.evaluate(s)[0]`` (``states``) or ``[1]`` alone: the same arithmetic, without
    interpolating the other one."""
    s = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, 1.0)
    b = ph.mesh.breaks()
    k_of = np.clip(np.searchsorted(b, s, side="right") - 1, 0, len(ph.mesh.degrees) - 1)
    out = np.empty(((ph.x if states else ph.u).shape[0], len(s)))
    for k in np.unique(k_of):
        sel = k_of == k
        xk, uk, n = ph.interval(int(k))
        tau = 2.0 * (s[sel] - b[k]) / ph.mesh.fractions[k] - 1.0
        nodes = np.append(lgr_points(n), 1.0) if states else lgr_points(n)
        out[:, sel] = (xk if states else uk) @ lagrange_matrix(nodes, tau).T
    return out


def transfer(ph: PhaseSolution, new_mesh: PhaseMesh) -> PhaseSolution:
    """Interpolate ``ph`` onto ``new_mesh`` (warm start of the next pass); an unchanged mesh keeps
    the solution as it is."""
    old = ph.mesh
    if _same_mesh(old, new_mesh):
        return PhaseSolution(new_mesh, ph.x.copy(), ph.u.copy(), ph.duration_s)
    s = new_mesh.state_points()
    x = _interpolate(ph, s, states=True)
    u = _interpolate(ph, s[:-1], states=False)
    return PhaseSolution(new_mesh, x, u, ph.duration_s)


def _column_weights(mesh: PhaseMesh) -> np.ndarray:
    """h_k · w_j per collocation column (the quadrature weight of the point in the phase)."""
    return np.concatenate([h * lgr_quadrature_weights(n) for h, n in zip(mesh.fractions, mesh.degrees, strict=True)])


def _nearest(src_s: np.ndarray, dst_s: np.ndarray) -> np.ndarray:
    """Index into sorted ``src_s`` of the nearest point to each of ``dst_s``."""
    i = np.clip(np.searchsorted(src_s, dst_s), 1, len(src_s) - 1)
    return np.where(np.abs(dst_s - src_s[i - 1]) <= np.abs(src_s[i] - dst_s), i - 1, i)


def transfer_multipliers(old: LGRTranscription, lam_x: np.ndarray, lam_g: np.ndarray,
                         new: LGRTranscription) -> tuple[np.ndarray, np.ndarray]:
    """Multipliers of ``old``'s solution mapped onto ``new``'s NLP (the dual warm start of the
    next pass).  Unchanged phases keep theirs exactly.  In a refined phase the defect multipliers
    ν_j are LGR costate samples times quadrature weights (λ_j = ν_j / w_j, Garg et al. 2010):
    λ is interpolated like a control and re-weighted; bound multipliers, which jump where a bound
    becomes active, are taken from the nearest old point and re-weighted (h_k w_j); the phase
    durations' and the links' multipliers are copied."""
    pr = new.problem
    nx, nu = pr.n_states, pr.n_controls
    lx = np.zeros(new.n_w)
    lg = np.zeros(new.compiled.n_g)
    for p, (mo, mn) in enumerate(zip(old.meshes, new.meshes, strict=True)):
        oxo, ouo, oto = old.offsets[p]
        oxn, oun, otn = new.offsets[p]
        same = _same_mesh(mo, mn)
        if same:
            lx[oxn:otn + 1] = lam_x[oxo:oto + 1]
            for a, b, n in zip(old.defect_offsets[p], new.defect_offsets[p], mo.degrees, strict=True):
                lg[b:b + nx * n] = lam_g[a:a + nx * n]
            continue
        # defects → costate samples at the old collocation points
        cols = []
        for a, n in zip(old.defect_offsets[p], mo.degrees, strict=True):
            cols.append(lam_g[a:a + nx * n].reshape((nx, n), order="F") / lgr_quadrature_weights(n)[None, :])
        costate = PhaseSolution(mo, np.zeros((nx, mo.n_collocation + 1)), np.hstack(cols), 1.0)
        s_new = mn.state_points()
        lam_new = _interpolate(costate, s_new[:-1], states=False)
        col = 0
        for b, n in zip(new.defect_offsets[p], mn.degrees, strict=True):
            blk = lam_new[:, col:col + n] * lgr_quadrature_weights(n)[None, :]
            lg[b:b + nx * n] = blk.ravel(order="F")
            col += n
        # bound multipliers: nearest old point, re-weighted
        s_old = mo.state_points()
        wo, wn = _column_weights(mo), _column_weights(mn)
        zx = lam_x[oxo:ouo].reshape((nx, mo.n_collocation + 1), order="F")
        zu = lam_x[ouo:oto].reshape((nu, mo.n_collocation), order="F")
        idx = np.zeros(mn.n_collocation, dtype=int)
        if mo.n_collocation > 1:  # interior points from interior points (the end ones are point-like)
            idx[1:] = 1 + _nearest(s_old[1:-1], s_new[1:-1])
        scale = wn / np.maximum(wo[idx], 1e-300)
        zx_new = np.empty((nx, mn.n_collocation + 1))
        zx_new[:, :-1] = zx[:, idx] * scale[None, :]
        zx_new[:, 0] = zx[:, 0]    # the phase's end points carry point (junction / boundary)
        zx_new[:, -1] = zx[:, -1]  # multipliers as well: kept as they are
        lx[oxn:oun] = zx_new.ravel(order="F")
        lx[oun:otn] = (zu[:, idx] * scale[None, :]).ravel(order="F")
        lx[otn] = lam_x[oto]
    lg[new.link_offset:] = lam_g[old.link_offset:]
    return lx, lg
