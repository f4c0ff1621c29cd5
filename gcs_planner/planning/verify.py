"""Exact clearance of path elements against segments (obstacle and area boundaries).

Used by the planner to check every path before returning it, and by the tests.  Distances are
exact (closed form for segment–segment and arc–segment), ENU metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray

__all__ = ["arc_segments_distance", "elements_clearance_m", "segment_segments_distance"]


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _pt_segs(p: NDArray, a: NDArray, b: NDArray) -> NDArray:
    d = b - a
    L2 = np.einsum("...i,...i->...", d, d)
    t = np.einsum("...i,...i->...", p - a, d) / np.where(L2 > 0, L2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[..., None] * d
    return np.hypot(*(p - q).T).T if p.ndim > 1 else np.hypot(*(p - q).T)


def segment_segments_distance(p0, p1, a: NDArray, b: NDArray) -> NDArray:
    """Distances (m) from segment ``p0``–``p1`` to each segment ``a[i]``–``b[i]``."""
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    n = a.shape[0]
    P0 = np.broadcast_to(p0, (n, 2))
    P1 = np.broadcast_to(p1, (n, 2))
    d = np.minimum.reduce([
        _pt_segs(P0, a, b), _pt_segs(P1, a, b), _pt_segs(a, P0, P1), _pt_segs(b, P0, P1),
    ])
    r = P1 - P0
    s = b - a
    d1 = _cross(r, a - P0)
    d2 = _cross(r, b - P0)
    d3 = _cross(s, P0 - a)
    d4 = _cross(s, P1 - a)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    d[crossing] = 0.0
    return d


def _angle_in(phi: NDArray, start: float, sweep: float) -> NDArray:
    """True where polar angle ``phi`` lies on the arc [start, start + sweep] (sweep signed)."""
    if sweep >= 0:
        rel = np.mod(phi - start, 2 * math.pi)
        return rel <= sweep + 1e-12
    rel = np.mod(start - phi, 2 * math.pi)
    return rel <= -sweep + 1e-12


def arc_segments_distance(
    center, radius: float, start_angle: float, sweep: float, a: NDArray, b: NDArray
) -> NDArray:
    """Distances (m) from an arc to each segment ``a[i]``–``b[i]`` (exact)."""
    c = np.asarray(center, float)
    n = a.shape[0]
    e0 = c + radius * np.array([math.cos(start_angle), math.sin(start_angle)])
    e1 = c + radius * np.array([math.cos(start_angle + sweep), math.sin(start_angle + sweep)])
    # arc end points to the segments
    d = np.minimum(_pt_segs(np.broadcast_to(e0, (n, 2)), a, b),
                   _pt_segs(np.broadcast_to(e1, (n, 2)), a, b))
    # segment end points radially to the arc
    for p in (a, b):
        v = p - c
        rho = np.hypot(v[:, 0], v[:, 1])
        inside = _angle_in(np.arctan2(v[:, 1], v[:, 0]), start_angle, sweep)
        d = np.where(inside, np.minimum(d, np.abs(rho - radius)), d)
    # foot of the centre on the segment, radially to the arc (line outside the circle)
    s = b - a
    L2 = np.einsum("ij,ij->i", s, s)
    t = np.einsum("ij,ij->i", c - a, s) / np.where(L2 > 0, L2, 1.0)
    foot = a + np.clip(t, 0, 1)[:, None] * s
    v = foot - c
    rho = np.hypot(v[:, 0], v[:, 1])
    ok = (t > 0) & (t < 1) & _angle_in(np.arctan2(v[:, 1], v[:, 0]), start_angle, sweep)
    d = np.where(ok & (rho >= radius), np.minimum(d, rho - radius), d)
    # intersections of the segment with the circle on the arc -> 0
    ac = a - c
    A = np.where(L2 > 0, L2, 1.0)
    B = 2 * np.einsum("ij,ij->i", ac, s)
    C = np.einsum("ij,ij->i", ac, ac) - radius * radius
    disc = B * B - 4 * A * C
    has = (disc >= 0) & (L2 > 0)
    sq = np.sqrt(np.where(has, disc, 0.0))
    for sign in (-1.0, 1.0):
        u = (-B + sign * sq) / (2 * A)
        q = a + u[:, None] * s
        w = q - c
        hit = has & (u >= 0) & (u <= 1) & _angle_in(np.arctan2(w[:, 1], w[:, 0]), start_angle, sweep)
        d = np.where(hit, 0.0, d)
    return d


def elements_clearance_m(
    elements: Sequence, seg_a: NDArray, seg_b: NDArray, tree: shapely.STRtree, reach_m: float
) -> float:
    """Least distance (m) from the path elements to the segments within ``reach_m`` of them.

    Returns ``inf`` when no segment lies within the reach of any element's bounding box.
    """
    best = math.inf
    for el in elements:
        if hasattr(el, "sweep_rad"):
            cx, cy = el.center_m
            rr = el.radius_m + reach_m
            box = shapely.box(cx - rr, cy - rr, cx + rr, cy + rr)
        else:
            (x0, y0), (x1, y1) = el.start_m, el.end_m
            box = shapely.box(min(x0, x1) - reach_m, min(y0, y1) - reach_m,
                              max(x0, x1) + reach_m, max(y0, y1) + reach_m)
        idx = tree.query(box)
        if idx.size == 0:
            continue
        a, b = seg_a[idx], seg_b[idx]
        if hasattr(el, "sweep_rad"):
            d = arc_segments_distance(el.center_m, el.radius_m, el.start_angle_rad, el.sweep_rad, a, b)
        else:
            d = segment_segments_distance(el.start_m, el.end_m, a, b)
        best = min(best, float(d.min()))
    return best
