"""What is solved: the multi-phase minimum-time problem in barycentric coordinates.

One phase per corridor triangle (paper eqs. 15–40, typos fixed as listed in ``gcs_planner/presets.py``).  The state
of phase p is its triangle's barycentric weights α₁..α₃, heading θ (continuous, unwrapped), heading
rate ω and — in the speed scenario — speed v; controls ψ = ω̇ (and a = v̇).  This module states the
problem (dynamics, bounds, phase links, boundary conditions, objective) in a *scaled* form that the
transcriptions (:mod:`.collocation`, :mod:`.trapezoid`) turn into NLPs; it knows nothing of how.

Scaling (so that every NLP variable is O(1)): α as is; θ in rad; ω̂ = ω/ω_max; v̂ = v/v_max;
controls ψ̂ = ψ/ψ_max, â = a/a_max; phase duration T_p = T_ref · τ_p.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.trajectory.limits import Scenario, VehicleLimits

#: Coordinates closer than this are the same corridor vertex (m).
VERTEX_MATCH_TOL_M = 1e-6
#: A point is inside a triangle if every barycentric weight is ≥ -this.
INSIDE_TOL = 1e-7


def barycentric_of(tri_m: np.ndarray, xy_m: np.ndarray) -> np.ndarray:
    """Barycentric weights of point(s) ``xy_m`` (…, 2) in triangle ``tri_m`` (3, 2) (eqs. 9–11)."""
    (x1, y1), (x2, y2), (x3, y3) = tri_m
    det = (x1 - x3) * (y2 - y3) - (x2 - x3) * (y1 - y3)
    xy = np.asarray(xy_m, dtype=float)
    dx, dy = xy[..., 0] - x3, xy[..., 1] - y3
    a1 = ((y2 - y3) * dx + (x3 - x2) * dy) / det
    a2 = ((y3 - y1) * dx + (x1 - x3) * dy) / det
    return np.stack([a1, a2, 1.0 - a1 - a2], axis=-1)


@dataclass(frozen=True)
class Corridor:
    """The minimal corridor input: ordered triangles, consecutive ones sharing an edge.

    Parameters
    ----------
    triangles_m : tuple of ndarray (3, 2)
        Triangle vertices, ENU metres.
    start_xy_m, goal_xy_m : tuple of float
        Start (inside the first triangle) and goal (inside the last), ENU metres.
    """

    triangles_m: tuple[np.ndarray, ...]
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]

    def __post_init__(self) -> None:
        tris = tuple(np.array(t, dtype=float).reshape(3, 2) for t in self.triangles_m)
        if not tris:
            raise InputError("Corridor.triangles_m must hold at least one triangle, got none")
        for i, t in enumerate(tris):
            if not np.all(np.isfinite(t)):
                raise InputError(f"Corridor.triangles_m[{i}] has non-finite vertices: {t.tolist()}")
            area2 = (t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[2, 0] - t[0, 0]) * (t[1, 1] - t[0, 1])
            if abs(area2) < 1e-9:
                raise InputError(f"Corridor.triangles_m[{i}] is degenerate (collinear vertices)")
        object.__setattr__(self, "triangles_m", tris)
        object.__setattr__(self, "start_xy_m", (float(self.start_xy_m[0]), float(self.start_xy_m[1])))
        object.__setattr__(self, "goal_xy_m", (float(self.goal_xy_m[0]), float(self.goal_xy_m[1])))
        for name, tri, pt in (("start_xy_m", tris[0], self.start_xy_m),
                              ("goal_xy_m", tris[-1], self.goal_xy_m)):
            w = barycentric_of(tri, np.array(pt))
            if w.min() < -1e-6:
                raise InputError(f"Corridor.{name} {pt} is outside its triangle (weights {w.round(6)})")
        for p in range(len(tris) - 1):
            shared_vertices(tris[p], tris[p + 1], p)  # raises when no shared edge


def shared_vertices(tri_a: np.ndarray, tri_b: np.ndarray, index: int = 0) -> tuple[tuple[int, int], tuple[int, int]]:
    """Indices of the two shared vertices in ``tri_a`` and the matching ones in ``tri_b``."""
    a, b = np.asarray(tri_a, float).tolist(), np.asarray(tri_b, float).tolist()  # floats: ~10x faster
    pairs = [(i, j) for i in range(3) for j in range(3)
             if math.hypot(a[i][0] - b[j][0], a[i][1] - b[j][1]) <= VERTEX_MATCH_TOL_M]
    if len(pairs) != 2:
        raise InputError(
            f"Corridor triangles {index} and {index + 1} must share exactly one edge "
            f"(2 vertices), found {len(pairs)} shared vertices"
        )
    return (pairs[0][0], pairs[1][0]), (pairs[0][1], pairs[1][1])


@dataclass(frozen=True)
class PhaseLink:
    """Eq. 40 through the shared edge between phase p and p+1.

    ``opp_prev`` / ``opp_next``: vertex (in p / p+1) opposite the shared edge — its weight is 0 at the
    junction; ``shared_prev[k]`` in p is the same point as ``shared_next[k]`` in p+1.
    """

    opp_prev: int
    opp_next: int
    shared_prev: tuple[int, int]
    shared_next: tuple[int, int]


@dataclass(frozen=True)
class OptimalControlProblem:
    """The stated problem (scaled form; see the module docstring).

    Parameters
    ----------
    corridor : Corridor
    limits : VehicleLimits
    scenario : Scenario
    start_heading_rad, start_turn_rate_rad_s, start_speed_m_s : float or None
        Fixed initial values (None = free, the paper's eq. 30).
    goal_heading_rad, goal_turn_rate_rad_s, goal_speed_m_s : float or None
        Fixed final values (None = free, eq. 31).
    heading_bounds_rad : (float, float)
        The wide bound on the unwrapped heading (replaces eq. 35).
    inset_m : float
        Keep collocated positions this far from corridor vertices and from triangle edges that are
        not phase junctions (a numerical buffer so re-integration does not graze the obstacles).
    """

    corridor: Corridor
    limits: VehicleLimits
    scenario: Scenario
    start_heading_rad: float | None = None
    start_turn_rate_rad_s: float | None = None
    start_speed_m_s: float | None = None
    goal_heading_rad: float | None = None
    goal_turn_rate_rad_s: float | None = None
    goal_speed_m_s: float | None = None
    heading_bounds_rad: tuple[float, float] = (-4 * math.pi, 4 * math.pi)
    inset_m: float = 0.25
    # derived, filled in __post_init__
    links: tuple[PhaseLink, ...] = field(init=False, repr=False)
    bary_rate_coeffs: np.ndarray = field(init=False, repr=False)
    alpha_lower: np.ndarray = field(init=False, repr=False)
    alpha_upper: np.ndarray = field(init=False, repr=False)
    duration_max_s: np.ndarray = field(init=False, repr=False)
    start_alpha: np.ndarray = field(init=False, repr=False)
    goal_alpha: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenario", Scenario.parse(self.scenario))
        if not (self.inset_m >= 0 and math.isfinite(self.inset_m)):
            raise InputError(f"OptimalControlProblem.inset_m must be finite and >= 0, got {self.inset_m!r}")
        lo, hi = self.heading_bounds_rad
        if not lo < hi:
            raise InputError(f"OptimalControlProblem.heading_bounds_rad must be (lo < hi), got {self.heading_bounds_rad}")
        lim = self.limits
        if self.start_speed_m_s is not None and not (
            lim.speed_min_m_s - 1e-9 <= self.start_speed_m_s <= lim.speed_max_m_s + 1e-9
        ):
            raise InputError(f"OptimalControlProblem.start_speed_m_s {self.start_speed_m_s} outside the speed limits")
        tris = self.corridor.triangles_m
        n = len(tris)
        links = []
        junction = np.zeros((n, 3), dtype=bool)  # junction[p, j]: edge opposite vertex j is shared
        for p in range(n - 1):
            sp, sn = shared_vertices(tris[p], tris[p + 1], p)
            opp_p = 3 - sum(sp)
            opp_n = 3 - sum(sn)
            links.append(PhaseLink(opp_p, opp_n, sp, sn))
            junction[p, opp_p] = True
            junction[p + 1, opp_n] = True
        coeffs = np.empty((n, 2, 2))
        a_lo = np.zeros((n, 3))
        a_hi = np.ones((n, 3))
        tmax = np.empty(n)
        v_ref = lim.speed_max_m_s if self.scenario is Scenario.HEADING else lim.speed_min_m_s
        for p, t in enumerate(tris):
            (x1, y1), (x2, y2), (x3, y3) = t
            det = (x1 - x3) * (y2 - y3) - (x2 - x3) * (y1 - y3)
            coeffs[p] = np.array([[y2 - y3, x3 - x2], [y3 - y1, x1 - x3]]) / det
            edges = [np.hypot(*(t[(j + 2) % 3] - t[(j + 1) % 3])) for j in range(3)]  # opposite j
            area = abs(det) / 2.0
            for j in range(3):
                h_j = 2.0 * area / edges[j]  # altitude from vertex j
                eps = self.inset_m / h_j
                if eps < 0.45:
                    a_hi[p, j] = 1.0 - eps
                if not junction[p, j]:
                    a_lo[p, j] = min(eps, 0.2)
            tmax[p] = 2.0 * sum(edges) / v_ref + 1.0
        start_alpha = barycentric_of(tris[0], np.array(self.corridor.start_xy_m))
        goal_alpha = barycentric_of(tris[-1], np.array(self.corridor.goal_xy_m))
        start_alpha = np.clip(start_alpha, 0.0, 1.0)
        start_alpha /= start_alpha.sum()
        goal_alpha = np.clip(goal_alpha, 0.0, 1.0)
        goal_alpha /= goal_alpha.sum()
        a_lo[0] = np.minimum(a_lo[0], start_alpha)
        a_hi[0] = np.maximum(a_hi[0], start_alpha)
        a_lo[-1] = np.minimum(a_lo[-1], goal_alpha)
        a_hi[-1] = np.maximum(a_hi[-1], goal_alpha)
        for name, val in (("links", tuple(links)), ("bary_rate_coeffs", coeffs), ("alpha_lower", a_lo),
                          ("alpha_upper", a_hi), ("duration_max_s", tmax),
                          ("start_alpha", start_alpha), ("goal_alpha", goal_alpha)):
            object.__setattr__(self, name, val)

    # ------------------------------------------------------------------ sizes and scales
    @property
    def n_phases(self) -> int:
        return len(self.corridor.triangles_m)

    @property
    def n_states(self) -> int:
        """5 (heading scenario: α₁ α₂ α₃ θ ω̂) or 6 (speed: … v̂)."""
        return 5 if self.scenario is Scenario.HEADING else 6

    @property
    def n_controls(self) -> int:
        return 1 if self.scenario is Scenario.HEADING else 2

    def state_scale(self) -> np.ndarray:
        """Physical = scaled × this, per state (α, α, α, θ, ω, v)."""
        s = [1.0, 1.0, 1.0, 1.0, self.limits.turn_rate_max_rad_s]
        if self.scenario is Scenario.SPEED:
            s.append(self.limits.speed_max_m_s)
        return np.array(s)

    def control_scale(self) -> np.ndarray:
        """Physical = scaled × this, per control (ψ, a)."""
        s = [self.limits.heading_accel_max_rad_s2]
        if self.scenario is Scenario.SPEED:
            s.append(self.limits.accel_max_m_s2)
        return np.array(s)

    # ------------------------------------------------------------------ dynamics (eqs. 20–25)
    def rhs_scaled(self, coeffs: Any, x: Any, u: Any, lib: Any = np) -> list:
        """Time derivative (per physical second) of the scaled state.

        ``coeffs`` = (c00, c01, c10, c11) of the phase (α̇₁ = v(c00 cos θ + c01 sin θ), …);
        ``x`` rows are the scaled states, ``u`` rows the scaled controls (2-D: numpy arrays or
        CasADi matrices, one column per point); ``lib`` supplies ``cos`` and ``sin``.  Returns a list of rows.
        """
        lim = self.limits
        c00, c01, c10, c11 = coeffs
        def row(m: Any, i: int) -> Any:
            return m[i, :]

        th = row(x, 3)
        ct, st = lib.cos(th), lib.sin(th)
        if self.scenario is Scenario.HEADING:
            v = lim.speed_max_m_s
        else:
            v = lim.speed_max_m_s * row(x, 5)
        d1 = v * (c00 * ct + c01 * st)
        d2 = v * (c10 * ct + c11 * st)
        out = [d1, d2, -(d1 + d2),
               lim.turn_rate_max_rad_s * row(x, 4),
               (lim.heading_accel_max_rad_s2 / lim.turn_rate_max_rad_s) * row(u, 0)]
        if self.scenario is Scenario.SPEED:
            out.append((lim.accel_max_m_s2 / lim.speed_max_m_s) * row(u, 1))
        return out

    # ------------------------------------------------------------------ bounds (eqs. 32–39)
    def state_bounds(self, phase: int) -> tuple[np.ndarray, np.ndarray]:
        """Scaled lower/upper path bounds of the state in ``phase``."""
        lo = [*self.alpha_lower[phase], self.heading_bounds_rad[0], -1.0]
        hi = [*self.alpha_upper[phase], self.heading_bounds_rad[1], 1.0]
        if self.scenario is Scenario.SPEED:
            lo.append(self.limits.speed_min_m_s / self.limits.speed_max_m_s)
            hi.append(1.0)
        return np.array(lo), np.array(hi)

    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return -np.ones(self.n_controls), np.ones(self.n_controls)

    def start_fixed(self) -> dict[int, float]:
        """Scaled state index → fixed initial value (eq. 30 and any given start values)."""
        fixed = {j: float(self.start_alpha[j]) for j in range(3)}
        if self.start_heading_rad is not None:
            fixed[3] = float(self.start_heading_rad)
        if self.start_turn_rate_rad_s is not None:
            fixed[4] = float(self.start_turn_rate_rad_s) / self.limits.turn_rate_max_rad_s
        if self.scenario is Scenario.SPEED and self.start_speed_m_s is not None:
            fixed[5] = float(self.start_speed_m_s) / self.limits.speed_max_m_s
        return fixed

    def goal_fixed(self) -> dict[int, float]:
        """Scaled state index → fixed final value (eq. 31).  Only two weights are fixed: the
        third follows from Σα = 1, which the dynamics conserve (fixing all three would make the
        constraint Jacobian rank deficient)."""
        keep = np.argsort(self.goal_alpha)[:2]  # the two smallest weights: best conditioned
        fixed = {int(j): float(self.goal_alpha[j]) for j in keep}
        if self.goal_heading_rad is not None:
            fixed[3] = float(self.goal_heading_rad)
        if self.goal_turn_rate_rad_s is not None:
            fixed[4] = float(self.goal_turn_rate_rad_s) / self.limits.turn_rate_max_rad_s
        if self.scenario is Scenario.SPEED and self.goal_speed_m_s is not None:
            fixed[5] = float(self.goal_speed_m_s) / self.limits.speed_max_m_s
        return fixed

    def junction_fixed(self, phase: int) -> tuple[dict[int, float], dict[int, float]]:
        """Fixed weights (scaled index → 0) at the start and the end of ``phase`` (eq. 40)."""
        start = {self.links[phase - 1].opp_next: 0.0} if phase > 0 else {}
        end = {self.links[phase].opp_prev: 0.0} if phase < self.n_phases - 1 else {}
        return start, end

    def state_bound_columns(self, phase: int, n_points: int) -> tuple[np.ndarray, np.ndarray]:
        """Scaled bounds (nx, n_points) on the state points of ``phase``, with the start, goal and
        junction weights (eqs. 30, 31, 40) fixed in the first/last column."""
        lo, hi = self.state_bounds(phase)
        xl = np.repeat(lo[:, None], n_points, axis=1)
        xh = np.repeat(hi[:, None], n_points, axis=1)
        js, je = self.junction_fixed(phase)
        for j, val in js.items():
            xl[j, 0] = xh[j, 0] = val
        for j, val in je.items():
            xl[j, -1] = xh[j, -1] = val
        if phase == 0:
            for j, val in self.start_fixed().items():
                xl[j, 0] = xh[j, 0] = val
        if phase == self.n_phases - 1:
            for j, val in self.goal_fixed().items():
                xl[j, -1] = xh[j, -1] = val
        return xl, xh

    # ------------------------------------------------------------------ conversions
    def to_physical(self, phase: int, x_scaled: np.ndarray) -> dict[str, np.ndarray]:
        """Scaled state columns (nx, k) of ``phase`` → Cartesian x, y, θ, ω, v (m, rad, rad/s, m/s)."""
        tri = self.corridor.triangles_m[phase]
        alpha = np.asarray(x_scaled[:3])
        xy = tri.T @ alpha
        out = {"x_m": xy[0], "y_m": xy[1], "heading_rad": np.asarray(x_scaled[3]),
               "heading_rate_rad_s": np.asarray(x_scaled[4]) * self.limits.turn_rate_max_rad_s}
        if self.scenario is Scenario.SPEED:
            out["speed_m_s"] = np.asarray(x_scaled[5]) * self.limits.speed_max_m_s
        else:
            out["speed_m_s"] = np.full(alpha.shape[1:], self.limits.speed_max_m_s)
        return out

    def coeff_vector(self, phase: int) -> np.ndarray:
        return self.bary_rate_coeffs[phase].reshape(4)


def corridor_from_triangles(triangles_m: Sequence[np.ndarray], start_xy_m: Sequence[float],
                            goal_xy_m: Sequence[float]) -> Corridor:
    """Build a :class:`Corridor` from plain arrays (validated)."""
    return Corridor(tuple(np.asarray(t, float) for t in triangles_m),
                    (float(start_xy_m[0]), float(start_xy_m[1])),
                    (float(goal_xy_m[0]), float(goal_xy_m[1])))
