"""Independent verification of a solved trajectory.

The solved *control* history alone is re-integrated (:mod:`.reintegration`: exactly, with
``scipy.integrate.solve_ivp`` as its reference and fallback) in Cartesian coordinates (x, y, θ, ω, v)
— no barycentric coordinates, no collocation — each corridor phase from its own collocated start
state (``anchors``: the error is the phase's own and does not grow with the route).  Reported:
the max position error against the collocated states, the min signed distance of the
re-integrated path to the *original* obstacle polygons (negative = inside, also when a chord
between samples cuts a corner), and bound violations (of the re-integrated states, whose applied
control saturates at the state limits as a rate limiter does, and of the control polynomials
over their whole intervals, between the collocation points too: :meth:`.ControlHistory.excess`).
The control history is the transcription's own interpolant (LGR: the per-interval Lagrange
polynomial through the collocated controls; trapezoid: piecewise linear), applied clipped to the
control limits, as a vehicle's limiter does.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.reintegration import ControlHistory, reintegrate

log = logging.getLogger(__name__)


#: Relative tolerance of every bound check: heading rate and speed within it of their limits,
#: and the change clipping the control polynomials makes to them (mesh refinement aims at a
#: quarter of it, :data:`.mesh.CONTROL_IMPULSE_SHARE`).
BOUNDS_REL_TOL = 1e-3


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


_UNION_CACHE: list[tuple[tuple[Polygon, ...], object]] = []


def _obstacle_union(obstacles: Sequence[Polygon]) -> object:
    """``shapely.union_all`` of ``obstacles``, remembered for the last obstacle set (the refinement
    checks and the final verification of one solve all use the same polygons).  Keyed by the
    polygons' identity; the cache holds them, so an id cannot be reused while cached."""
    key = tuple(obstacles)
    if _UNION_CACHE:
        cached, union = _UNION_CACHE[0]
        if len(cached) == len(key) and all(a is b for a, b in zip(cached, key, strict=True)):
            return union
    union = shapely.union_all(list(key))
    _UNION_CACHE[:] = [(key, union)]
    return union


def signed_clearance_m(xy_m: np.ndarray, obstacles: Sequence[Polygon]) -> float:
    """Min distance of the polyline ``xy_m`` (n, 2) to the obstacles; negative = depth inside."""
    if not len(obstacles):
        return float("inf")
    union = _obstacle_union(obstacles)
    line = LineString(xy_m) if len(xy_m) > 1 else shapely.Point(xy_m[0])
    if not line.intersects(union):
        return float(line.distance(union))
    pts = shapely.points(xy_m)
    inside = shapely.contains(union, pts)
    if not inside.any():
        # touches the boundary (0) or cuts a corner between samples: then the depth of the chord
        # inside, sampled along it (at least 1e-9 m, so that it counts as a violation)
        inter = line.intersection(union)
        if inter.length <= 1e-9:
            return 0.0
        parts = getattr(inter, "geoms", [inter])
        chord = [p.interpolate(f, normalized=True) for p in parts if p.length > 0
                 for f in np.linspace(0.0, 1.0, 21)]
        depth = float(shapely.distance(union.boundary, np.asarray(chord, dtype=object)).max()) if chord else 0.0
        return -max(depth, 1e-9)
    return -float(shapely.distance(union.boundary, pts[inside]).max())


def verify(*, control: ControlHistory, start_state: Sequence[float], duration_s: float,
           state_t_s: np.ndarray, state_xy_m: np.ndarray, limits: VehicleLimits,
           scenario: Scenario, obstacles: Sequence[Polygon], tolerance_m: float = 1.0,
           safety_margin_m: float = 0.0, dense_dt_s: float = 0.1,
           bounds_rel_tol: float = BOUNDS_REL_TOL,
           method: str = "solve_ivp", events_out: list[float] | None = None,
           events_s: Sequence[float] | None = None,
           anchors: Sequence[tuple[float, Sequence[float]]] | None = None,
           rtol: float = 1e-10, atol: float = 1e-9) -> Verification:
    """Re-integrate ``control`` and check error, clearance and bounds (see the module docstring).

    ``state_t_s`` / ``state_xy_m`` (n,), (n, 2) are the collocated positions to compare with.
    The control bounds are checked on ``control``'s unclipped polynomials over every whole piece
    (:meth:`.ControlHistory.excess`): a polynomial may cross its limit between collocation
    points only where the excess, integrated over the piece, changes the state it drives (ω
    for ψ, v for a) by at most ``bounds_rel_tol`` of that state's limit — the tolerance of the
    state bounds; ``control_violation_rel`` is that change over the tolerance's base, and
    ``control_peak_excess_rel`` / ``_t_s`` the largest pointwise excess and when.
    ``method``: ``"solve_ivp"`` (default: the independent verification, scipy's DOP853) or
    ``"auto"`` (the piecewise-exact integrator, used inside mesh refinement for speed).
    ``events_out`` / ``events_s``: see :func:`.reintegration.reintegrate` (an exact run's kink and
    jump times, reused as solve_ivp's restart points when the same history is verified again).
    ``anchors``: (time s, state x, y, θ, ω, v) of every phase's start, increasing from 0: each
    phase is then re-integrated from its own collocated start state, so that the error measured
    is the phase's own and does not accumulate along the route (a heading error of 1e-3 rad
    early on would otherwise grow to 1 m over a kilometre); without them the whole trajectory is
    integrated from ``start_state``.  ``rtol`` / ``atol``: solve_ivp's (where it integrates).
    """
    dense = np.arange(0.0, duration_s, dense_dt_s) if duration_s > 0 else np.zeros(0)
    t_all = np.unique(np.concatenate([state_t_s, dense, [duration_s]]))
    if anchors is None or len(anchors) < 2:
        anchors = [(0.0, start_state)]
    parts, errs = [], []
    for i, (ta, state_a) in enumerate(anchors):
        ta = float(ta)
        tb = float(anchors[i + 1][0]) if i + 1 < len(anchors) else float(duration_s)
        t_seg = t_all[(t_all >= ta) & (t_all <= tb)]
        hist = control if len(anchors) == 1 else control.window(ta, tb)
        seg = reintegrate(hist, state_a, tb, t_seg, scenario, limits, method=method, rtol=rtol, atol=atol,
                          events_out=events_out, events_s=events_s)
        # the collocated states of (ta, tb] are compared with this phase's re-integration (the
        # phase's end with its own drift, not with the next phase's anchor)
        sel = ((state_t_s > ta) | (i == 0)) & (state_t_s <= tb)
        k = np.searchsorted(t_seg, state_t_s[sel])
        errs.append(np.hypot(seg[0, k] - state_xy_m[sel, 0], seg[1, k] - state_xy_m[sel, 1]))
        parts.append(seg)
    traj = np.concatenate(parts, axis=1)
    err = np.concatenate(errs) if errs else np.zeros(0)
    max_err = float(err.max()) if err.size else 0.0
    clearance = signed_clearance_m(traj[:2].T, obstacles)
    w_max, v_lo, v_hi = limits.turn_rate_max_rad_s, limits.speed_min_m_s, limits.speed_max_m_s
    viol_w = max(0.0, float(np.abs(traj[3]).max()) - w_max)
    if scenario is Scenario.SPEED:
        viol_v = max(0.0, float(traj[4].max()) - v_hi, v_lo - float(traj[4].min()))
    else:
        viol_v = 0.0
    # the control polynomials over every whole interval (between the collocation points and
    # beyond the last one), not only at the points where the NLP holds them: the integrated
    # excess over a limit is what clipping it changes in ω (ψ) or v (a), held to the same
    # tolerance as ω and v themselves; the peak excess is reported
    peak_u, t_peak_u, impulses = control.excess()
    state_caps = [w_max, v_hi][:len(impulses)]
    viol_u = max([imp / cap for imp, cap in zip(impulses, state_caps, strict=True)], default=0.0)
    bounds_ok = (viol_w <= bounds_rel_tol * w_max and viol_v <= bounds_rel_tol * v_hi
                 and viol_u <= bounds_rel_tol)
    verified = bool(max_err < tolerance_m and clearance >= safety_margin_m and bounds_ok
                    and np.all(np.isfinite(traj)))
    details = (("turn_rate_violation_rad_s", viol_w), ("speed_violation_m_s", viol_v),
               ("control_violation_rel", viol_u), ("control_peak_excess_rel", peak_u),
               ("control_peak_excess_t_s", t_peak_u),
               ("tolerance_m", float(tolerance_m)),
               ("safety_margin_m", float(safety_margin_m)),
               ("final_position_error_m", float(err[-1]) if err.size else 0.0),
               ("reintegrated_segments", float(len(anchors))))
    log.debug("verification: err %.3g m, clearance %.3g m, bounds_ok %s", max_err, clearance, bounds_ok)
    return Verification(max_err, clearance, bool(bounds_ok), verified, details)
