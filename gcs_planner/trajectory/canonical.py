"""Canonical corridors with known answers (straight strip, L-turn), for tests and benchmarks.

Built as a chain of triangles between consecutive cross-sections (left, right) of a channel; where
one side stays put the pair collapses to a single fan triangle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gcs_planner.trajectory.problem import Corridor


def chain_from_sections(sections: Sequence[tuple[Sequence[float], Sequence[float]]]) -> list[np.ndarray]:
    """Triangles between consecutive (left, right) cross-sections, each sharing an edge with the next."""
    tris: list[np.ndarray] = []
    for (l0, r0), (l1, r1) in zip(sections[:-1], sections[1:], strict=True):
        l0, r0, l1, r1 = (np.asarray(v, float) for v in (l0, r0, l1, r1))
        same_l, same_r = np.allclose(l0, l1), np.allclose(r0, r1)
        if same_l and same_r:
            continue
        if same_l:
            tris.append(np.array([l0, r0, r1]))
        elif same_r:
            tris.append(np.array([l0, r0, l1]))
        else:
            tris.append(np.array([l0, r0, l1]))
            tris.append(np.array([r0, r1, l1]))
    return tris


def straight_corridor(length_m: float = 200.0, width_m: float = 40.0, n_sections: int = 6,
                      margin_m: float = 5.0) -> Corridor:
    """A strip along +x of ``length_m`` × ``width_m``; start/goal on its axis ``margin_m`` inside."""
    xs = np.linspace(0.0, length_m, n_sections)
    sec = [((x, width_m / 2), (x, -width_m / 2)) for x in xs]
    return Corridor(tuple(chain_from_sections(sec)), (margin_m, 0.0), (length_m - margin_m, 0.0))


def l_corridor(leg1_m: float = 110.0, leg2_m: float = 200.0, width_m: float = 100.0,
               start_xy_m: tuple[float, float] = (-8.0, 0.0), goal_xy_m: tuple[float, float] = (70.0, 180.0),
               x0_m: float = -10.0, n_sections: int = 3) -> Corridor:
    """An L: a leg along +x (y ∈ ±width/2, x from ``x0_m`` to ``leg1_m``), then a leg up +y of the
    same width at its far end, up to y = ``leg2_m``; the inner corner is (leg1 − width, width/2)."""
    h = width_m / 2
    cx = leg1_m - width_m
    sec = [((x, h), (x, -h)) for x in np.linspace(x0_m, cx, n_sections)]
    corner = (cx, h)
    sec += [(corner, (leg1_m, -h)), (corner, (leg1_m, h))]
    sec += [((cx, y), (leg1_m, y)) for y in np.linspace(h, leg2_m, n_sections)[1:]]
    return Corridor(tuple(chain_from_sections(sec)), start_xy_m, goal_xy_m)


def dubins_cs_time_s(start_xy_m: Sequence[float], heading_rad: float, goal_xy_m: Sequence[float],
                     radius_m: float, speed_m_s: float, left: bool = True) -> float:
    """Time of the turn-then-straight path (arc of ``radius_m`` then the tangent to the goal)."""
    sx, sy = start_xy_m
    sgn = 1.0 if left else -1.0
    cx = sx - sgn * radius_m * math.sin(heading_rad)
    cy = sy + sgn * radius_m * math.cos(heading_rad)
    dx, dy = goal_xy_m[0] - cx, goal_xy_m[1] - cy
    d = math.hypot(dx, dy)
    if d < radius_m:
        raise ValueError("goal inside the turning circle: no CS path")
    tangent = math.sqrt(d * d - radius_m * radius_m)
    # angle of the tangent point seen from the centre
    base = math.atan2(dy, dx)
    off = math.acos(radius_m / d)
    ang_t = base - sgn * off
    ang_s = math.atan2(sy - cy, sx - cx)
    sweep = (sgn * (ang_t - ang_s)) % (2 * math.pi)
    return (radius_m * sweep + tangent) / speed_m_s


def turn_then_straight_time_s(start_xy_m: Sequence[float], heading_rad: float, goal_xy_m: Sequence[float],
                              speed_m_s: float, turn_rate_max_rad_s: float,
                              heading_accel_max_rad_s2: float) -> float:
    """Minimum time from a pose (turn rate free at the start) to a point, turning left at the limit.

    The bang-bang answer: an arc at ω_max (radius v/ω_max), then ψ = −ψ_max for ω_max/ψ_max
    seconds (a clothoid) down to ω = 0, then the straight line to the goal; the arc's duration is
    the root of "the straight line passes through the goal".  Clothoid by adaptive quadrature.
    """
    from scipy.integrate import quad
    from scipy.optimize import brentq

    v, wmax, psi = speed_m_s, turn_rate_max_rad_s, heading_accel_max_rad_s2
    tau = wmax / psi
    r = v / wmax
    sx, sy = start_xy_m
    cx, cy = sx - r * math.sin(heading_rad), sy + r * math.cos(heading_rad)
    goal = np.asarray(goal_xy_m, float)

    def end_of_ramp(t1: float) -> tuple[np.ndarray, float]:
        th1 = heading_rad + wmax * t1
        p1 = np.array([cx + r * math.sin(th1), cy - r * math.cos(th1)])

        def th(t: float) -> float:
            return th1 + wmax * t - psi * t * t / 2

        dx = quad(lambda t: v * math.cos(th(t)), 0.0, tau, epsabs=1e-13, epsrel=1e-13)[0]
        dy = quad(lambda t: v * math.sin(th(t)), 0.0, tau, epsabs=1e-13, epsrel=1e-13)[0]
        return p1 + np.array([dx, dy]), th1 + wmax * tau / 2

    def miss(t1: float) -> float:
        p2, th2 = end_of_ramp(t1)
        d = goal - p2
        return math.cos(th2) * d[1] - math.sin(th2) * d[0]

    ts = np.linspace(0.0, 2 * math.pi / wmax, 400)
    vals = [miss(t) for t in ts]
    for a, b, fa, fb in zip(ts[:-1], ts[1:], vals[:-1], vals[1:], strict=True):
        if fa > 0 >= fb:
            t1 = brentq(miss, a, b, xtol=1e-14)
            p2, _ = end_of_ramp(t1)
            return float(t1 + tau + np.hypot(*(goal - p2)) / v)
    raise ValueError("no left turn-then-straight path reaches the goal")
