"""The initial guess from the seed path, by the paper's recipe (Scenarios section).

Heading from consecutive seed points (unwrapped); heading rate and heading acceleration by forward
differences, each clipped to its limit; speed at the maximum on straights and, on arcs, the
fastest speed whose turn radius fits the arc (the minimum speed on minimum-radius turns); zero
speed rate; time = cumulative distance / speed.  For the speed scenario this *is* the paper's
re-timing of the min-radius seed "so straights are flown at max speed"; for the heading scenario
the speed is the maximum everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.problem import Corridor, OptimalControlProblem, barycentric_of

if TYPE_CHECKING:
    from gcs_planner.trajectory.collocation import PhaseMesh, PhaseSolution


@dataclass(frozen=True)
class GuessPath:
    """Samples of a geometric seed path (the minimal guess input; mirrors planning's PathSamples).

    Arrays of equal length, ENU metres / rad / 1/m: arc length ``s_m``, ``x_m``, ``y_m``,
    ``heading_rad``, signed ``curvature_1_m`` (0 on straights).
    """

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1_m: np.ndarray

    def __post_init__(self) -> None:
        arrs = {k: np.asarray(getattr(self, k), float) for k in
                ("s_m", "x_m", "y_m", "heading_rad", "curvature_1_m")}
        n = len(arrs["s_m"])
        for k, a in arrs.items():
            if a.shape != (n,):
                raise InputError(f"GuessPath.{k} must be 1-D of length {n}, got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise InputError(f"GuessPath.{k} has non-finite values")
            object.__setattr__(self, k, a)
        if n < 2:
            raise InputError(f"GuessPath needs at least 2 samples, got {n}")
        if np.any(np.diff(arrs["s_m"]) < 0):
            raise InputError("GuessPath.s_m must be non-decreasing")


@dataclass(frozen=True)
class SeedTiming:
    """The seed re-timed (Cartesian histories, SI, ENU)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    heading_rate_rad_s: np.ndarray
    speed_m_s: np.ndarray
    u_heading_accel_rad_s2: np.ndarray
    u_accel_m_s2: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


def retime_seed(path: GuessPath, limits: VehicleLimits, scenario: Scenario, *,
                constant_speed_m_s: float | None = None) -> SeedTiming:
    """Time the seed path by the paper's recipe (see the module docstring).

    ``constant_speed_m_s`` overrides the speed profile (the paper's "Triplanner flown at 10 ft/s").
    """
    scenario = Scenario.parse(scenario)
    # drop repeated points (zero-length steps) so headings are defined
    keep = np.concatenate([[True], np.hypot(np.diff(path.x_m), np.diff(path.y_m)) > 1e-9])
    x, y, kappa = path.x_m[keep], path.y_m[keep], path.curvature_1_m[keep]
    if len(x) < 2:
        raise InputError("GuessPath has fewer than 2 distinct points")
    ds = np.hypot(np.diff(x), np.diff(y))
    heading = np.arctan2(np.diff(y), np.diff(x))
    heading = np.unwrap(np.append(heading, heading[-1]))
    if constant_speed_m_s is not None:
        v = np.full(len(x), float(constant_speed_m_s))
    elif scenario is Scenario.HEADING:
        v = np.full(len(x), limits.speed_max_m_s)
    else:
        with np.errstate(divide="ignore"):
            r = np.where(np.abs(kappa) > 1e-9, 1.0 / np.abs(kappa), np.inf)
        v = np.minimum(limits.speed_max_m_s,
                       np.maximum(limits.speed_min_m_s, r * limits.turn_rate_max_rad_s))
    dt = ds / (0.5 * (v[:-1] + v[1:]))
    t = np.concatenate([[0.0], np.cumsum(dt)])
    w = np.clip(np.diff(heading) / dt, -limits.turn_rate_max_rad_s, limits.turn_rate_max_rad_s)
    w = np.append(w, w[-1] if len(w) else 0.0)
    psi = np.clip(np.diff(w) / dt, -limits.heading_accel_max_rad_s2, limits.heading_accel_max_rad_s2)
    psi = np.append(psi, 0.0)
    return SeedTiming(t, x, y, heading, w, v, psi, np.zeros(len(x)))


def junction_times(corridor: Corridor, timing: SeedTiming) -> np.ndarray:
    """Times at which the seed crosses each shared edge (len = phases - 1), non-decreasing."""
    from gcs_planner.trajectory.problem import shared_vertices

    tris = corridor.triangles_m
    px, py, t = timing.x_m, timing.y_m, timing.t_s
    out = []
    i0 = 0
    for p in range(len(tris) - 1):
        (ia, ib), _ = shared_vertices(tris[p], tris[p + 1], p)
        a, b = tris[p][ia], tris[p][ib]
        e = b - a
        # signed side, positive on the far (next-phase) side of the edge
        opp = tris[p][3 - ia - ib]
        sgn = -np.sign(e[0] * (opp[1] - a[1]) - e[1] * (opp[0] - a[0]))
        side = sgn * (e[0] * (py[i0:] - a[1]) - e[1] * (px[i0:] - a[0]))
        idx = np.nonzero((side[:-1] <= 0) & (side[1:] > 0))[0]
        if len(idx):
            k = int(idx[0])
            f = -side[k] / (side[k + 1] - side[k]) if side[k + 1] != side[k] else 0.0
            tc = t[i0 + k] + f * (t[i0 + k + 1] - t[i0 + k])
            i0 = i0 + k
        else:  # path grazes the edge: take the closest sample to the edge's line
            k = int(np.argmin(np.abs(side)))
            tc = t[i0 + k]
            i0 = i0 + k
        out.append(max(tc, out[-1] if out else 0.0))
    return np.asarray(out)


def guess_on_mesh(problem: OptimalControlProblem, timing: SeedTiming,
                  meshes: list[PhaseMesh]) -> tuple[list[PhaseSolution], float]:
    """Scaled per-phase guess on ``meshes`` from the timed seed; also returns T_ref (s)."""
    from gcs_planner.trajectory.collocation import PhaseSolution

    corridor = problem.corridor
    tj = junction_times(corridor, timing)
    t_end = timing.t_s[-1]
    starts = np.concatenate([[0.0], tj])
    ends = np.concatenate([tj, [t_end]])
    n = problem.n_phases
    t_ref = max(t_end / n, 1e-3)
    lim = problem.limits
    out = []
    for p, m in enumerate(meshes):
        dur = max(ends[p] - starts[p], 1e-3 * t_ref)
        s = m.state_points()
        tt = starts[p] + s * (ends[p] - starts[p])
        xy = np.stack([np.interp(tt, timing.t_s, timing.x_m), np.interp(tt, timing.t_s, timing.y_m)], -1)
        alpha = np.clip(barycentric_of(corridor.triangles_m[p], xy), 0.0, 1.0)
        alpha /= alpha.sum(axis=1, keepdims=True)
        rows = [alpha[:, 0], alpha[:, 1], alpha[:, 2],
                np.interp(tt, timing.t_s, timing.heading_rad),
                np.interp(tt, timing.t_s, timing.heading_rate_rad_s) / lim.turn_rate_max_rad_s]
        if problem.n_states == 6:
            rows.append(np.interp(tt, timing.t_s, timing.speed_m_s) / lim.speed_max_m_s)
        x = np.vstack(rows)
        tc = tt[:-1]
        u_rows = [np.interp(tc, timing.t_s, timing.u_heading_accel_rad_s2) / lim.heading_accel_max_rad_s2]
        if problem.n_controls == 2:
            u_rows.append(np.interp(tc, timing.t_s, timing.u_accel_m_s2) / lim.accel_max_m_s2)
        out.append(PhaseSolution(m, x, np.vstack(u_rows), float(dur)))
    return out, t_ref


def samples_line_arc(points_m: list[tuple[float, float]], radius_m: float, spacing_m: float = 1.0) -> GuessPath:
    """A G1 path through ``points_m`` with circular fillets of ``radius_m`` at interior corners.

    A small geometric helper for canonical problems and tests (the real seed comes from planning).
    """
    pts = np.asarray(points_m, float)
    segs: list[tuple[str, tuple]] = []
    cur = pts[0]
    for i in range(1, len(pts) - 1):
        d_in = pts[i] - pts[i - 1]
        d_out = pts[i + 1] - pts[i]
        d_in /= np.linalg.norm(d_in)
        d_out /= np.linalg.norm(d_out)
        turn = np.arctan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], d_in @ d_out)
        tlen = radius_m * np.tan(abs(turn) / 2)
        p_in = pts[i] - d_in * tlen
        p_out = pts[i] + d_out * tlen
        segs.append(("line", (cur, p_in)))
        normal = np.array([-d_in[1], d_in[0]]) * np.sign(turn)
        segs.append(("arc", (p_in, p_in + normal * radius_m, turn)))
        cur = p_out
    segs.append(("line", (cur, pts[-1])))
    xs, ys, hs, ks, ss = [], [], [], [], []
    s0 = 0.0
    for kind, data in segs:
        if kind == "line":
            a, b = data
            length = float(np.linalg.norm(b - a))
            n = max(int(np.ceil(length / spacing_m)), 1)
            f = np.linspace(0, 1, n + 1)[:-1]
            h = np.arctan2(*(b - a)[::-1])
            xs.append(a[0] + f * (b - a)[0])
            ys.append(a[1] + f * (b - a)[1])
            hs.append(np.full(n, h))
            ks.append(np.zeros(n))
            ss.append(s0 + f * length)
            s0 += length
        else:
            p_in, c, turn = data
            length = abs(turn) * radius_m
            n = max(int(np.ceil(length / spacing_m)), 1)
            f = np.linspace(0, 1, n + 1)[:-1]
            ang0 = np.arctan2(p_in[1] - c[1], p_in[0] - c[0])
            ang = ang0 + f * turn
            xs.append(c[0] + radius_m * np.cos(ang))
            ys.append(c[1] + radius_m * np.sin(ang))
            hs.append(ang + np.sign(turn) * np.pi / 2)
            ks.append(np.full(n, np.sign(turn) / radius_m))
            ss.append(s0 + f * length)
            s0 += length
    xs.append([pts[-1][0]])
    ys.append([pts[-1][1]])
    hs.append([hs[-1][-1]])
    ks.append([0.0])
    ss.append([s0])
    return GuessPath(np.concatenate(ss), np.concatenate(xs), np.concatenate(ys),
                     np.unwrap(np.concatenate(hs)), np.concatenate(ks))
