"""Exact clearance of path elements against segments (obstacle and area boundaries).

Used by the planner to check every path before returning it, and by the tests.  Distances are
exact (closed form for segment–segment and arc–segment), ENU metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.grid import GridIndex

__all__ = ["arc_segments_distance", "elements_clearance_m", "segment_segments_distance"]


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _pt_segs(p: NDArray, a: NDArray, b: NDArray) -> NDArray:
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.einsum("ij,ij->i", p - a, d) / np.where(L2 > 0, L2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[:, None] * d
    return np.hypot(p[:, 0] - q[:, 0], p[:, 1] - q[:, 1])


def segment_segments_distance(p0, p1, a: NDArray, b: NDArray) -> NDArray:
    """Distances (m) between segments ``p0[i]``–``p1[i]`` and ``a[i]``–``b[i]`` (broadcast)."""
    n = a.shape[0]
    P0 = np.broadcast_to(np.asarray(p0, float), (n, 2))
    P1 = np.broadcast_to(np.asarray(p1, float), (n, 2))
    d = np.minimum(np.minimum(_pt_segs(P0, a, b), _pt_segs(P1, a, b)),
                   np.minimum(_pt_segs(a, P0, P1), _pt_segs(b, P0, P1)))
    r = P1 - P0
    s = b - a
    d1 = _cross(r, a - P0)
    d2 = _cross(r, b - P0)
    d3 = _cross(s, P0 - a)
    d4 = _cross(s, P1 - a)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    d[crossing] = 0.0
    return d


def _angle_in(phi: NDArray, start: NDArray, sweep: NDArray) -> NDArray:
    """True where polar angle ``phi`` lies on the arc [start, start + sweep] (sweep signed)."""
    rel = np.where(sweep >= 0, np.mod(phi - start, 2 * math.pi), np.mod(start - phi, 2 * math.pi))
    return rel <= np.abs(sweep) + 1e-12


def arc_segments_distance(center, radius, start_angle, sweep, a: NDArray, b: NDArray) -> NDArray:
    """Distances (m) from arcs to segments ``a[i]``–``b[i]`` (exact; arc parameters broadcast)."""
    n = a.shape[0]
    c = np.broadcast_to(np.asarray(center, float), (n, 2))
    radius = np.broadcast_to(np.asarray(radius, float), (n,))
    start_angle = np.broadcast_to(np.asarray(start_angle, float), (n,))
    sweep = np.broadcast_to(np.asarray(sweep, float), (n,))
    e0 = c + radius[:, None] * np.column_stack([np.cos(start_angle), np.sin(start_angle)])
    end = start_angle + sweep
    e1 = c + radius[:, None] * np.column_stack([np.cos(end), np.sin(end)])
    d = np.minimum(_pt_segs(e0, a, b), _pt_segs(e1, a, b))
    for p in (a, b):
        v = p - c
        rho = np.hypot(v[:, 0], v[:, 1])
        inside = _angle_in(np.arctan2(v[:, 1], v[:, 0]), start_angle, sweep)
        d = np.where(inside, np.minimum(d, np.abs(rho - radius)), d)
    s = b - a
    L2 = np.einsum("ij,ij->i", s, s)
    t = np.einsum("ij,ij->i", c - a, s) / np.where(L2 > 0, L2, 1.0)
    foot = a + np.clip(t, 0, 1)[:, None] * s
    v = foot - c
    rho = np.hypot(v[:, 0], v[:, 1])
    ok = (t > 0) & (t < 1) & _angle_in(np.arctan2(v[:, 1], v[:, 0]), start_angle, sweep)
    d = np.where(ok & (rho >= radius), np.minimum(d, rho - radius), d)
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
    elements: Sequence, seg_a: NDArray, seg_b: NDArray, grid: GridIndex, reach_m: float
) -> float:
    """Least distance (m) from the path elements to the segments within ``reach_m`` of them.

    Returns ``inf`` when no segment lies within the reach of any element.  ``grid`` indexes
    the segments ``seg_a[i]``–``seg_b[i]`` (:class:`~gcs_planner.planning.grid.GridIndex`).
    """
    lines = [el for el in elements if not hasattr(el, "sweep_rad")]
    arcs = [el for el in elements if hasattr(el, "sweep_rad")]
    best = math.inf
    if lines:
        P = np.array([(*el.start_m, *el.end_m) for el in lines], float)
        # query by chunks of at most one grid cell so long lines meet few cells
        L = np.hypot(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
        n = np.maximum(1, np.ceil(L / grid.cell_m).astype(np.int64))
        row = np.repeat(np.arange(len(lines)), n)
        j = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        f0 = (j / n[row])[:, None]
        f1 = ((j + 1) / n[row])[:, None]
        a0 = P[row, :2] + f0 * (P[row, 2:] - P[row, :2])
        a1 = P[row, :2] + f1 * (P[row, 2:] - P[row, :2])
        qi, si = grid.query_boxes(np.minimum(a0, a1) - reach_m, np.maximum(a0, a1) + reach_m)
        if si.size:
            ei = row[qi]
            d = segment_segments_distance(P[ei, :2], P[ei, 2:], seg_a[si], seg_b[si])
            best = min(best, float(d.min()))
    if arcs:
        A = np.array([(*el.center_m, el.radius_m, el.start_angle_rad, el.sweep_rad) for el in arcs])
        rr = (A[:, 2] + reach_m)[:, None]
        qi, si = grid.query_boxes(A[:, :2] - rr, A[:, :2] + rr)
        if si.size:
            # a segment at least radius + reach from the centre is at least reach from the arc
            Ae = A[qi]
            dc = _pt_segs(Ae[:, :2], seg_a[si], seg_b[si])
            near = dc < Ae[:, 2] + reach_m
            if not np.all(near):
                best = min(best, float((dc[~near] - Ae[~near, 2]).min()))
            if np.any(near):
                Ae, sa, sb = Ae[near], seg_a[si[near]], seg_b[si[near]]
                # segments starting at the arc's centre (its own vertex): the distance is the
                # radius exactly when the arc stays behind the segment's start, i.e. when
                # max over the arc of (q - c) . u <= 0 with u along the segment; else it is less
                c = Ae[:, :2]
                at_a = np.all(sa == c, axis=1)
                at_b = np.all(sb == c, axis=1)
                own = at_a | at_b
                if np.any(own):
                    u = np.where(at_a[:, None], sb - sa, sa - sb)[own]
                    phi_u = np.arctan2(u[:, 1], u[:, 0])
                    a0, sw = Ae[own, 3], Ae[own, 4]
                    reach_u = _angle_in(phi_u, a0, sw)
                    ang = np.stack([a0, a0 + sw], axis=1)
                    un = u / np.hypot(u[:, 0], u[:, 1])[:, None]
                    dots = np.cos(ang) * un[:, :1] + np.sin(ang) * un[:, 1:]
                    behind = ~reach_u & np.all(dots <= 1e-12, axis=1)
                    if not np.all(behind):
                        o = np.nonzero(own)[0][~behind]
                        d = arc_segments_distance(c[o], Ae[o, 2], Ae[o, 3], Ae[o, 4], sa[o], sb[o])
                        best = min(best, float(d.min()))
                    else:
                        best = min(best, float(Ae[own, 2].min()))
                if not np.all(own):
                    o = ~own
                    d = arc_segments_distance(c[o], Ae[o, 2], Ae[o, 3], Ae[o, 4], sa[o], sb[o])
                    best = min(best, float(d.min()))
    return best
