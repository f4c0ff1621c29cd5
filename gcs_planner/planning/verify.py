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

__all__ = [
    "SegmentTable",
    "arc_segments_distance",
    "elements_clearance_m",
    "path_clearance_m",
    "segment_segments_distance",
]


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


# ---------------------------------------------------------------- fast path (column form)

class SegmentTable:
    """The constrained segments in column form with their boxes, for :func:`path_clearance_m`.

    Built once per mesh.  Small sets are scanned whole (one vectorised box test); large ones are
    searched through ``grid`` (a :class:`~gcs_planner.planning.grid.GridIndex` over the rows).
    """

    #: above this many element-segment box tests, candidates come from the grid
    SCAN_LIMIT = 24_000

    def __init__(self, seg_a: NDArray, seg_b: NDArray, grid: GridIndex) -> None:
        self.a = np.ascontiguousarray(seg_a, dtype=np.float64)
        self.b = np.ascontiguousarray(seg_b, dtype=np.float64)
        self.ax, self.ay = self.a[:, 0].copy(), self.a[:, 1].copy()
        self.bx, self.by = self.b[:, 0].copy(), self.b[:, 1].copy()
        self.lox = np.minimum(self.ax, self.bx)
        self.loy = np.minimum(self.ay, self.by)
        self.hix = np.maximum(self.ax, self.bx)
        self.hiy = np.maximum(self.ay, self.by)
        self.cols = np.stack([self.ax, self.ay, self.bx, self.by])  # (4, S)
        self.grid = grid
        self.n = int(self.ax.size)

    def scan(self, lo: NDArray, hi: NDArray) -> tuple[NDArray, NDArray]:
        """(box row, segment) pairs whose boxes overlap, by one vectorised test of all pairs."""
        hit = ((self.lox <= hi[:, :1]) & (self.hix >= lo[:, :1])
               & (self.loy <= hi[:, 1:]) & (self.hiy >= lo[:, 1:]))
        return np.nonzero(hit)


_LINE_ROWS = np.array([[0, 2, 4, 6], [1, 3, 5, 7], [4, 4, 0, 0], [5, 5, 1, 1], [6, 6, 2, 2],
                       [7, 7, 3, 3]])
_ZERO_ONE = np.array([[0.0], [1.0]])
_MINUS_PLUS = np.array([[-1.0], [1.0]])


def point_segment_distances(px, py, ax, ay, bx, by):
    """Point-segment distances (m), column arrays (any broadcastable shapes)."""
    dx = bx - ax
    dy = by - ay
    L2 = dx * dx + dy * dy
    wx = px - ax
    wy = py - ay
    t = (wx * dx + wy * dy) / np.where(L2 > 0.0, L2, 1.0)
    np.maximum(t, 0.0, out=t)
    np.minimum(t, 1.0, out=t)
    return np.hypot(wx - t * dx, wy - t * dy)


def path_clearance_m(elements: Sequence, table: SegmentTable, reach_m: float) -> float:
    """Least distance (m) from path elements to the segments of ``table`` (exact below ``reach_m``).

    Pairs (element, segment) whose boxes, widened by ``reach_m``, do not overlap are at least
    ``reach_m`` apart and are skipped; every other pair is measured exactly (closed form, as
    :func:`segment_segments_distance` and :func:`arc_segments_distance`).  The result
    is the exact least distance when that is below ``reach_m``, otherwise a value >= ``reach_m``
    (``inf`` when no segment is near); 0.0 as soon as a line crosses a segment or a segment
    crosses an arc.
    """
    lines = []
    arcs = []
    for el in elements:
        if hasattr(el, "sweep_rad"):
            arcs.append((*el.center_m, el.radius_m, el.start_angle_rad, el.sweep_rad))
        else:
            lines.append((*el.start_m, *el.end_m))
    nl = len(lines)
    na = len(arcs)
    if table.n == 0 or nl + na == 0:
        return math.inf
    # element boxes widened by the reach: lines by their end points, arcs by their circle
    lo = np.empty((nl + na, 2))
    hi = np.empty((nl + na, 2))
    Lm = Am = None
    if nl:
        Lm = np.array(lines)
        np.minimum(Lm[:, :2], Lm[:, 2:], out=lo[:nl])
        np.maximum(Lm[:, :2], Lm[:, 2:], out=hi[:nl])
    if na:
        Am = np.array(arcs)
        np.subtract(Am[:, :2], Am[:, 2:3], out=lo[nl:])
        np.add(Am[:, :2], Am[:, 2:3], out=hi[nl:])
    lo -= reach_m
    hi += reach_m
    if (nl + na) * table.n <= table.SCAN_LIMIT:
        ei, si = table.scan(lo, hi)
    else:
        ei, si = _grid_pairs(Lm, lo, hi, nl, table.grid, reach_m)
    if si.size == 0:
        return math.inf
    best = math.inf
    n_line = int(np.searchsorted(ei, nl))  # pairs come sorted by element: lines first
    if n_line:
        # rows p0x, p0y, p1x, p1y (line), ax, ay, bx, by (segment); the four point-segment
        # distances in one call: p0, p1 to the segment; a, b to the line
        M = np.concatenate((Lm[ei[:n_line]].T, table.cols[:, si[:n_line]]))
        X, Y, AX, AY, BX, BY = M[_LINE_ROWS]
        best = float(point_segment_distances(X, Y, AX, AY, BX, BY).min())
        # proper crossings: the end points of each on opposite sides of the other
        side = ((BX - AX) * (Y - AY) - (BY - AY) * (X - AX))  # rows: p0|s, p1|s, a|line, b|line
        if np.any((side[0] * side[1] < 0) & (side[2] * side[3] < 0)):
            return 0.0
    if n_line < ei.size:
        A = Am[ei[n_line:] - nl].T  # cx, cy, R, a0, sweep
        best = min(best, _arc_seg_min(A, table.cols[:, si[n_line:]]))
    return best


def _arc_seg_min(A: NDArray, sg: NDArray) -> float:
    """Least distance (m) between arcs ``A`` (5, n: cx, cy, R, start, sweep) and segments
    ``sg`` (4, n: ax, ay, bx, by), one pair per column; 0.0 if any pair meets."""
    cx, cy, R, a0, sw = A
    # a vector w from the centre points at the arc when the angle between w and the arc's mid
    # direction u is at most half the sweep (+ 1e-12 rad, as :func:`_angle_in`)
    mid = a0 + 0.5 * sw
    ux, uy = np.cos(mid), np.sin(mid)
    half = 0.5 * np.abs(sw) + 1e-12
    ang = a0 + _ZERO_ONE * sw
    ex = cx + R * np.cos(ang)  # (2, n) arc end points
    ey = cy + R * np.sin(ang)
    d = point_segment_distances(ex, ey, sg[0], sg[1], sg[2], sg[3]).min(axis=0)
    acx, acy = sg[0] - cx, sg[1] - cy
    sx, sy = sg[2] - sg[0], sg[3] - sg[1]
    L2 = sx * sx + sy * sy
    Ls = np.where(L2 > 0, L2, 1.0)
    t = -(acx * sx + acy * sy) / Ls
    # vectors from the centre to a, b and the foot of the centre on the segment's line
    K = np.empty((3, t.size))
    K[0] = 0.0
    K[1] = 1.0
    K[2] = t
    wx = acx + K * sx
    wy = acy + K * sy
    rho = np.hypot(wx, wy)
    on = np.arctan2(np.abs(wx * uy - wy * ux), wx * ux + wy * uy) <= half
    # end points: |rho - R| when on the arc; the foot: rho - R when inside the segment, on the
    # arc and outside the circle (inside it, the segment meets the circle or the least
    # distance is at an end)
    on[2] &= (t > 0) & (t < 1) & (rho[2] >= R)
    if on.any():
        d = np.minimum(d, np.where(on, np.abs(rho - R), np.inf).min(axis=0))
    # the segment crossing the circle at a point of the arc: distance 0
    B = 2.0 * (acx * sx + acy * sy)
    C = acx * acx + acy * acy - R * R
    disc = B * B - 4.0 * Ls * C
    has = (disc >= 0) & (L2 > 0)
    if has.any():
        sq = np.sqrt(np.where(has, disc, 0.0))
        u = (_MINUS_PLUS * sq - B) / (2.0 * Ls)
        qx = acx + u * sx
        qy = acy + u * sy
        hit = (has & (u >= 0) & (u <= 1)
               & (np.arctan2(np.abs(qx * uy - qy * ux), qx * ux + qy * uy) <= half))
        if hit.any():
            return 0.0
    return float(d.min())


def _grid_pairs(Lm, lo, hi, nl: int, grid: GridIndex, reach_m: float):
    """(element, segment) candidate pairs from the grid; lines are queried by pieces of at most
    one cell so that a long line meets few cells."""
    parts_lo = [lo[nl:]]
    parts_hi = [hi[nl:]]
    rows = [np.arange(nl, lo.shape[0])]
    if nl:
        L = np.hypot(Lm[:, 2] - Lm[:, 0], Lm[:, 3] - Lm[:, 1])
        k = np.maximum(1, np.ceil(L / grid.cell_m).astype(np.int64))
        row = np.repeat(np.arange(nl), k)
        j = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
        f0 = (j / k[row])[:, None]
        f1 = ((j + 1) / k[row])[:, None]
        a0 = Lm[row, :2] + f0 * (Lm[row, 2:] - Lm[row, :2])
        a1 = Lm[row, :2] + f1 * (Lm[row, 2:] - Lm[row, :2])
        parts_lo.insert(0, np.minimum(a0, a1) - reach_m)
        parts_hi.insert(0, np.maximum(a0, a1) + reach_m)
        rows.insert(0, row)
    qi, si = grid.query_boxes(np.concatenate(parts_lo), np.concatenate(parts_hi))
    ei = np.concatenate(rows)[qi]
    # a line's pieces may meet the same segment more than once; sorted by element on return
    n_s = np.int64(int(si.max(initial=0)) + 1)
    key = np.unique(ei * n_s + si)
    return key // n_s, key % n_s
