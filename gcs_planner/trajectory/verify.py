"""Independent verification of a solved trajectory.

The solved *control* history alone is re-integrated with ``scipy.integrate.solve_ivp`` (DOP853,
tight tolerances) in Cartesian coordinates (x, y, θ, ω, v) from the solved start state — no
barycentric coordinates, no collocation.  Reported: the max position error against the collocated
states, the min signed distance of the re-integrated path to the *original* obstacle polygons
(negative = inside), and bound violations (of the collocated states and controls, and of the
re-integrated states; the applied control saturates at the state limits as a rate limiter does).  The control history is the transcription's own
interpolant (LGR: the per-interval Lagrange polynomial through the collocated controls;
trapezoid: piecewise linear), clipped to the control limits so that it is flyable.
"""

from __future__ import annotations

import bisect
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.integrate import solve_ivp
from shapely.geometry import LineString, Polygon

from gcs_planner.trajectory.limits import Scenario, VehicleLimits

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Verification:
    """Outcome of the independent check (SI).

    ``details``: (name, value) pairs — max bound violations per quantity, tolerances used.
    """

    max_reintegration_error_m: float
    min_obstacle_distance_m: float
    bounds_ok: bool
    verified: bool
    details: tuple[tuple[str, float], ...] = ()

    def as_dict(self) -> dict[str, float | bool]:
        out: dict[str, float | bool] = {
            "max_reintegration_error_m": self.max_reintegration_error_m,
            "min_obstacle_distance_m": self.min_obstacle_distance_m,
            "bounds_ok": self.bounds_ok, "verified": self.verified}
        out.update(dict(self.details))
        return out


class ControlHistory:
    """Piecewise-polynomial control u(t) (physical units), clipped to [lower, upper].

    Parameters
    ----------
    breaks_s : ndarray (K+1,)
        Interval boundaries, absolute time, non-decreasing.
    coeffs : sequence of ndarray (nu, d+1)
        Per interval, power-basis coefficients (highest first) in σ = (t − b_k)/(b_{k+1} − b_k).
    """

    def __init__(self, breaks_s: np.ndarray, coeffs: Sequence[np.ndarray], lower: np.ndarray,
                 upper: np.ndarray) -> None:
        keep = [k for k in range(len(coeffs)) if breaks_s[k + 1] - breaks_s[k] > 1e-12]
        self.starts = [float(breaks_s[k]) for k in keep]
        self.widths = [float(breaks_s[k + 1] - breaks_s[k]) for k in keep]
        self.coeffs = [[list(map(float, row)) for row in np.asarray(coeffs[k])] for k in keep]
        self.lower = [float(v) for v in lower]
        self.upper = [float(v) for v in upper]
        self.t_end = float(breaks_s[-1])

    @property
    def breaks(self) -> list[float]:
        return self.starts + [self.t_end]

    def __call__(self, t: float) -> list[float]:
        if not self.starts:
            return [0.0] * len(self.lower)
        k = min(max(bisect.bisect_right(self.starts, t) - 1, 0), len(self.starts) - 1)
        return self.eval_in(k, t)

    def eval_in(self, k: int, t: float) -> list[float]:
        """u(t) from interval ``k``'s polynomial (also at its right end, where u may jump)."""
        s = (t - self.starts[k]) / self.widths[k]
        out = []
        for row, lo, hi in zip(self.coeffs[k], self.lower, self.upper, strict=True):
            acc = 0.0
            for c in row:
                acc = acc * s + c
            out.append(lo if acc < lo else hi if acc > hi else acc)
        return out


def _limit(u: float, x: float, cap: float) -> float:
    """The vehicle's rate limiter: a rate that would push the state beyond ±cap is zeroed there."""
    if (x >= cap and u > 0.0) or (x <= -cap and u < 0.0):
        return 0.0
    return u


def reintegrate(control: ControlHistory, start_state: Sequence[float], duration_s: float,
                t_eval: np.ndarray, scenario: Scenario, limits: VehicleLimits, *, rtol: float = 1e-10,
                atol: float = 1e-9) -> np.ndarray:
    """Integrate ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, ω̇ = ψ(t), v̇ = a(t); rows x, y, θ, ω, v at ``t_eval``.

    The applied control is the history's value, except that (like any autopilot's limiter) a rate
    that would drive ω beyond ±ω_max or v outside [v_min, v_max] is zeroed while the state sits
    at that limit.  Integrated piece by piece between control breaks (u may jump there).
    """
    speed_ctrl = scenario is Scenario.SPEED
    cos, sin = np.cos, np.sin
    w_max = limits.turn_rate_max_rad_s
    v_mid = 0.5 * (limits.speed_max_m_s + limits.speed_min_m_s)
    v_half = 0.5 * (limits.speed_max_m_s - limits.speed_min_m_s)
    out = np.full((5, len(t_eval)), np.nan)
    y = np.asarray(start_state, float)
    n = len(control.starts)
    t_eval = np.asarray(t_eval, float)
    for k in range(n):
        a = control.starts[k]
        b = control.starts[k + 1] if k + 1 < n else max(control.t_end, duration_s)

        def rhs(t: float, s: np.ndarray, k: int = k) -> list[float]:
            u = control.eval_in(k, t)
            v = s[4]
            psi = _limit(u[0], s[3], w_max)
            acc = _limit(u[1], v - v_mid, v_half) if speed_ctrl else 0.0
            return [v * cos(s[2]), v * sin(s[2]), s[3], psi, acc]

        last = k == n - 1
        sel = (t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))
        if k == 0:
            sel |= t_eval < a
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True)
        if sel.any():
            out[:, sel] = sol.sol(np.clip(t_eval[sel], a, b))
        y = sol.y[:, -1]
    if n == 0:
        out[:] = np.asarray(start_state, float)[:, None]
    return out


def signed_clearance_m(xy_m: np.ndarray, obstacles: Sequence[Polygon]) -> float:
    """Min distance of the polyline ``xy_m`` (n, 2) to the obstacles; negative = depth inside."""
    if not len(obstacles):
        return float("inf")
    union = shapely.union_all(list(obstacles))
    line = LineString(xy_m) if len(xy_m) > 1 else shapely.Point(xy_m[0])
    if not line.intersects(union):
        return float(line.distance(union))
    pts = shapely.points(xy_m)
    inside = shapely.contains(union, pts)
    if not inside.any():
        return 0.0  # touches the boundary or crosses between samples
    return -float(shapely.distance(union.boundary, pts[inside]).max())


def verify(*, control: ControlHistory, start_state: Sequence[float], duration_s: float,
           state_t_s: np.ndarray, state_xy_m: np.ndarray, limits: VehicleLimits,
           scenario: Scenario, obstacles: Sequence[Polygon], tolerance_m: float = 1.0,
           safety_margin_m: float = 0.0, dense_dt_s: float = 0.1,
           bounds_rel_tol: float = 1e-3, collocated_controls: np.ndarray | None = None) -> Verification:
    """Re-integrate ``control`` and check error, clearance and bounds (see the module docstring).

    ``state_t_s`` / ``state_xy_m`` (n,), (n, 2) are the collocated positions to compare with;
    ``collocated_controls`` (nu, m) physical, checked against the limits too when given.
    """
    dense = np.arange(0.0, duration_s, dense_dt_s) if duration_s > 0 else np.zeros(0)
    t_all = np.unique(np.concatenate([state_t_s, dense, [duration_s]]))
    traj = reintegrate(control, start_state, duration_s, t_all, scenario, limits)
    idx = np.searchsorted(t_all, state_t_s)
    err = np.hypot(traj[0, idx] - state_xy_m[:, 0], traj[1, idx] - state_xy_m[:, 1])
    max_err = float(err.max()) if err.size else 0.0
    clearance = signed_clearance_m(traj[:2].T, obstacles)
    w_max, v_lo, v_hi = limits.turn_rate_max_rad_s, limits.speed_min_m_s, limits.speed_max_m_s
    viol_w = max(0.0, float(np.abs(traj[3]).max()) - w_max)
    if scenario is Scenario.SPEED:
        viol_v = max(0.0, float(traj[4].max()) - v_hi, v_lo - float(traj[4].min()))
    else:
        viol_v = 0.0
    viol_u = 0.0
    if collocated_controls is not None and collocated_controls.size:
        caps = [limits.heading_accel_max_rad_s2, limits.accel_max_m_s2][:collocated_controls.shape[0]]
        viol_u = max(max(0.0, float(np.abs(row).max()) - cap) / cap for row, cap in zip(collocated_controls, caps, strict=True))
    bounds_ok = (viol_w <= bounds_rel_tol * w_max and viol_v <= bounds_rel_tol * v_hi
                 and viol_u <= bounds_rel_tol)
    verified = bool(max_err < tolerance_m and clearance >= safety_margin_m and bounds_ok
                    and np.all(np.isfinite(traj)))
    details = (("turn_rate_violation_rad_s", viol_w), ("speed_violation_m_s", viol_v),
               ("control_violation_rel", viol_u), ("tolerance_m", float(tolerance_m)),
               ("safety_margin_m", float(safety_margin_m)),
               ("final_position_error_m", float(err[-1]) if err.size else 0.0))
    log.debug("verification: err %.3g m, clearance %.3g m, bounds_ok %s", max_err, clearance, bounds_ok)
    return Verification(max_err, clearance, bool(bounds_ok), verified, details)
