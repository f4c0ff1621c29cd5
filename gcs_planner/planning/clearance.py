"""Local clearance of triangle traversals and the disturbance search of the LCT refinement.

A *traversal* of a mesh triangle ``(c, b, a)`` (counter-clockwise) around its corner ``c`` enters
through one of the two edges at ``c`` and leaves through the other; the third edge ``s = ba``
lies across from ``c``.  A disk of radius ``r`` whose centre moves from edge ``ca`` to edge ``cb``
inside the triangle must cross every segment from ``c`` to an obstacle point ``p`` lying in the
wedge at ``c`` and visible from ``c``, so it needs ``|cp| >= 2 r`` for all of them (its centre
stays ``r`` away from ``c`` and from ``p``).  The *width* of the corner is the least such
``|cp|``:

* ``|ca|`` and ``|cb|`` (every mesh vertex lies on an obstacle or on the area boundary);
* ``dist(c, s)`` when ``s`` is constrained;
* otherwise the nearest constraint point beyond ``s`` inside the wedge (Kallmann's
  *disturbance*, SCA 2010 / TOG 2014).

The Local Clearance Triangulation removes disturbances by splitting the blocking constrained
segment at the closest point to ``c``: the new vertex then lies inside the circumcircle of the
triangle, which the constrained Delaunay triangulation therefore replaces.  After refinement the
width is local (``min(|ca|, |cb|, dist(c, s) if s is constrained)``); any disturbance left after
the last round is kept in the width array, so the test ``width >= 2 r`` is exact for every
radius with one mesh.

Frames and units: ENU metres throughout.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.grid import cell_keys, sort_pairs
from gcs_planner.planning.verify import point_segment_distances

__all__ = [
    "corner_widths_local",
    "find_disturbances",
    "point_segment_distance",
]

_REL_EPS = 1e-9


def point_segment_distance(
    p: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Euclidean distance (m) from points ``p`` (N, 2) to segments ``a``–``b`` (N, 2) each."""
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.einsum("ij,ij->i", p - a, d) / np.where(L2 > 0.0, L2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[:, None] * d
    return np.hypot(*(p - q).T)


def corner_widths_local(
    vertices_m: NDArray[np.float64],
    triangles: NDArray[np.int64],
    constrained: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """Local corner widths (m) of every triangle, shape (T, 3).

    ``width[t, k]`` belongs to the traversals around vertex ``k`` of triangle ``t``: the minimum
    of the two edge lengths at that corner and, when the opposite edge ``k + 1`` (edge ``i``
    joins vertices ``i`` and ``i + 1``) is constrained, the distance from the corner to it.
    """
    X = vertices_m[:, 0][triangles]  # (T, 3)
    Y = vertices_m[:, 1][triangles]
    width = np.empty(triangles.shape, dtype=np.float64)
    edge_len = np.hypot(np.roll(X, -1, axis=1) - X, np.roll(Y, -1, axis=1) - Y)  # v_i -> v_i+1
    for k in range(3):
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        w = np.minimum(edge_len[:, k], edge_len[:, k2])
        opp = np.nonzero(constrained[:, k1])[0]
        if opp.size:
            dcs = point_segment_distances(X[opp, k], Y[opp, k], X[opp, k1], Y[opp, k1], X[opp, k2], Y[opp, k2])
            w[opp] = np.minimum(w[opp], dcs)
        width[:, k] = w
    return width


def box_pairs(
    qlo: NDArray[np.float64], qhi: NDArray[np.float64], seg_a: NDArray[np.float64],
    seg_b: NDArray[np.float64],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pairs (query box, segment) whose bounding boxes may overlap (uniform-grid join).

    A superset of the true overlaps (cells, not boxes, are compared); exact tests follow.
    Long segments are indexed by pieces so that each covers few cells.
    """
    if qlo.shape[0] == 0 or seg_a.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    seg_len = np.hypot(*(seg_b - seg_a).T)
    ext = np.maximum(qhi - qlo, 0.0).max(axis=1)
    cell = float(max(np.median(seg_len), np.median(ext), 1e-6))
    # pieces of at most 2 cells per segment
    n_piece = np.maximum(1, np.ceil(seg_len / (2.0 * cell)).astype(np.int64))
    if int(n_piece.max()) == 1:
        sid = np.arange(seg_a.shape[0])
        pa, pb = seg_a, seg_b
    else:
        sid = np.repeat(np.arange(seg_a.shape[0]), n_piece)
        j = np.arange(int(n_piece.sum())) - np.repeat(np.cumsum(n_piece) - n_piece, n_piece)
        f0 = (j / n_piece[sid])[:, None]
        f1 = ((j + 1) / n_piece[sid])[:, None]
        d = seg_b[sid] - seg_a[sid]
        pa = seg_a[sid] + f0 * d
        pb = seg_a[sid] + f1 * d
    slo, shi = np.minimum(pa, pb), np.maximum(pa, pb)
    origin = np.minimum(qlo.min(axis=0), slo.min(axis=0))
    s_owner, s_key = cell_keys(slo, shi, origin, cell)
    s_key, s_owner = sort_pairs(s_key, s_owner, pa.shape[0])
    head = np.ones(s_key.size, bool)
    head[1:] = s_key[1:] != s_key[:-1]
    first = np.nonzero(head)[0]
    ukey = s_key[first]
    ustart = np.append(first, s_key.size)
    q_owner, q_key = cell_keys(qlo, qhi, origin, cell)
    pos = np.searchsorted(ukey, q_key)
    pos_c = np.minimum(pos, ukey.size - 1)
    found = ukey[pos_c] == q_key
    lo = ustart[pos_c]
    cnt = np.where(found, ustart[pos_c + 1] - lo, 0)
    qi = np.repeat(q_owner, cnt)
    ck = np.repeat(q_key, cnt)
    k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    pi = s_owner[np.repeat(lo, cnt) + k]
    # true box overlap, reported once: in the cell holding the overlap's lower corner
    # (column form: 1-D gathers are much cheaper than row gathers of (N, 2) arrays)
    ox, oy = float(origin[0]), float(origin[1])
    lx = np.maximum(np.ascontiguousarray(qlo[:, 0])[qi], np.ascontiguousarray(slo[:, 0])[pi])
    ly = np.maximum(np.ascontiguousarray(qlo[:, 1])[qi], np.ascontiguousarray(slo[:, 1])[pi])
    keep = lx <= np.minimum(np.ascontiguousarray(qhi[:, 0])[qi], np.ascontiguousarray(shi[:, 0])[pi])
    keep &= ly <= np.minimum(np.ascontiguousarray(qhi[:, 1])[qi], np.ascontiguousarray(shi[:, 1])[pi])
    ref = (np.floor((lx - ox) / cell).astype(np.int64) * np.int64(1 << 31)
           + np.floor((ly - oy) / cell).astype(np.int64))
    keep &= ref == ck
    return qi[keep], sid[pi[keep]]


def find_disturbances(
    vertices_m: NDArray[np.float64],
    triangles: NDArray[np.int64],
    constrained: NDArray[np.bool_],
    width_local: NDArray[np.float64],
    seg_a: NDArray[np.float64],
    seg_b: NDArray[np.float64],
    triangle_mask: NDArray[np.bool_] | None = None,
    neighbors: NDArray[np.int64] | None = None,
    segment_grid=None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Find the nearest constraint point beyond the opposite edge of each corner, if closer.

    Parameters
    ----------
    vertices_m, triangles, constrained, width_local
        The mesh (ENU m) and its local corner widths (:func:`corner_widths_local`).
    seg_a, seg_b : ndarray (S, 2)
        Constrained segments (ENU m).
    triangle_mask : ndarray (T,) bool, optional
        Only examine these triangles.
    neighbors : ndarray (T, 3) int, optional
        Triangle adjacency (edge ``i`` joins vertices ``i`` and ``i + 1``).  When given, corners
        whose disk ``(c, m)`` does not reach the two far edges of the triangle across ``s`` are
        skipped: the part of the disk beyond ``s`` then lies inside that triangle, which holds
        no constraint.
    segment_grid : GridIndex, optional
        A grid over the segments' boxes (:class:`~gcs_planner.planning.grid.GridIndex`); when
        given, candidate segments come from it instead of a fresh grid join.

    Returns
    -------
    tri, corner, segment : ndarray of int
        One row per disturbed corner: triangle index, corner index, segment index.
    u : ndarray of float
        Parameter of the nearest point on the segment (0 at ``seg_a``, 1 at ``seg_b``).
    dist_m : ndarray of float
        Distance from the corner vertex to that point (m), less than the local width.
    """
    T = triangles.shape[0]
    opp_free = ~constrained[:, [1, 2, 0]]  # corner k -> opposite edge k+1 unconstrained
    if triangle_mask is not None:
        opp_free &= triangle_mask[:, None]
    tri_idx, corner_idx = np.nonzero(opp_free)
    empty = (np.zeros(0, np.int64),) * 3 + (np.zeros(0), np.zeros(0))
    if tri_idx.size == 0 or T == 0:
        return empty
    if neighbors is not None:
        opp = (corner_idx + 1) % 3
        n = neighbors[tri_idx, opp]
        ok = n >= 0
        tri_idx, corner_idx, opp, n = tri_idx[ok], corner_idx[ok], opp[ok], n[ok]
        ti = triangles[tri_idx]
        ci = ti[np.arange(ti.shape[0]), corner_idx]
        bi = ti[np.arange(ti.shape[0]), opp]  # edge s runs b -> a in t
        ai = ti[:, 0] + ti[:, 1] + ti[:, 2] - ci - bi
        # apex of n: the vertex of n that is not on s
        tn = triangles[n]
        di = tn[:, 0] + tn[:, 1] + tn[:, 2] - ai - bi
        VX = np.ascontiguousarray(vertices_m[:, 0])
        VY = np.ascontiguousarray(vertices_m[:, 1])
        cx, cy, dx, dy = VX[ci], VY[ci], VX[di], VY[di]
        m = width_local[tri_idx, corner_idx]
        reach = np.minimum(point_segment_distances(cx, cy, VX[bi], VY[bi], dx, dy),
                           point_segment_distances(cx, cy, VX[ai], VY[ai], dx, dy))
        keep = reach < m * (1.0 - 1e-7)
        tri_idx, corner_idx = tri_idx[keep], corner_idx[keep]
        if tri_idx.size == 0:
            return empty
    ti = triangles[tri_idx]
    rows = np.arange(ti.shape[0])
    c = vertices_m[ti[rows, corner_idx]]
    b = vertices_m[ti[rows, (corner_idx + 1) % 3]]  # first CCW neighbour of c
    a = vertices_m[ti[rows, (corner_idx + 2) % 3]]
    m = width_local[tri_idx, corner_idx]
    # candidate segments: those meeting the cap of the disk (c, m) beyond the line of s, bounded
    # by the rectangle on the chord (the wedge and the cap both lie inside it)
    sd = a - b
    sl = np.hypot(sd[:, 0], sd[:, 1])
    t = sd / sl[:, None]
    nrm = np.column_stack([t[:, 1], -t[:, 0]])  # right of b->a: away from c
    h = np.einsum("ij,ij->i", b - c, nrm)
    foot = c + h[:, None] * nrm
    half = np.sqrt(np.maximum(m * m - h * h, 0.0)) * (1.0 + 1e-9) + 1e-9
    depth = np.maximum(m - h, 0.0) * (1.0 + 1e-9) + 1e-9
    r0 = foot - half[:, None] * t
    r1 = foot + half[:, None] * t
    r2 = r1 + depth[:, None] * nrm
    r3 = r0 + depth[:, None] * nrm
    R = np.stack([r0, r1, r2, r3], axis=1)
    if segment_grid is not None:
        qi, si = segment_grid.query_boxes(R.min(axis=1), R.max(axis=1))
    else:
        qi, si = box_pairs(R.min(axis=1), R.max(axis=1), seg_a, seg_b)
    if qi.size == 0:
        return empty
    # column form: 1-D gathers and arithmetic (much cheaper than rows of (N, 2) arrays)
    ccx, ccy = np.ascontiguousarray(c[:, 0])[qi], np.ascontiguousarray(c[:, 1])[qi]
    bbx, bby = np.ascontiguousarray(b[:, 0])[qi], np.ascontiguousarray(b[:, 1])[qi]
    aax, aay = np.ascontiguousarray(a[:, 0])[qi], np.ascontiguousarray(a[:, 1])[qi]
    mm = m[qi]
    p0x, p0y = np.ascontiguousarray(seg_a[:, 0])[si], np.ascontiguousarray(seg_a[:, 1])[si]
    p1x, p1y = np.ascontiguousarray(seg_b[:, 0])[si], np.ascontiguousarray(seg_b[:, 1])[si]
    dx, dy = p1x - p0x, p1y - p0y
    lo = np.zeros(qi.size)
    hi = np.ones(qi.size)
    scale = np.maximum(mm, 1.0)
    tol = -_REL_EPS * scale * scale

    def clip(f0: NDArray[np.float64], f1: NDArray[np.float64]) -> None:
        # keep u in [0, 1] with f0 + u (f1 - f0) >= -eps
        df = f1 - f0
        with np.errstate(divide="ignore", invalid="ignore"):
            ucross = (tol - f0) / df
        np.maximum(lo, np.where(df > 0, ucross, -np.inf), out=lo)
        np.minimum(hi, np.where(df < 0, ucross, np.inf), out=hi)
        hi[(df == 0) & (f0 < tol)] = -1.0

    w0x, w0y = p0x - ccx, p0y - ccy  # p0 - c
    w1x, w1y = p1x - ccx, p1y - ccy  # p1 - c
    e1x, e1y = bbx - ccx, bby - ccy
    e2x, e2y = aax - ccx, aay - ccy
    clip(e1x * w0y - e1y * w0x, e1x * w1y - e1y * w1x)  # CCW of ray c->b
    clip(w0x * e2y - w0y * e2x, w1x * e2y - w1y * e2x)  # CW of ray c->a
    sx, sy = aax - bbx, aay - bby
    clip(-(sx * (p0y - bby) - sy * (p0x - bbx)),
         -(sx * (p1y - bby) - sy * (p1x - bbx)))  # beyond s (c is left of b->a)
    ok = lo <= hi
    L2 = dx * dx + dy * dy
    u = (-w0x * dx - w0y * dy) / np.where(L2 > 0, L2, 1.0)
    u = np.minimum(np.maximum(u, lo), hi)
    dist = np.hypot(p0x + u * dx - ccx, p0y + u * dy - ccy)
    ok &= dist < mm * (1.0 - 1e-7)
    if not np.any(ok):
        return empty
    rows = np.nonzero(ok)[0]
    # keep the nearest candidate per corner
    key = qi[rows]
    order = np.lexsort((dist[rows], key))
    rows = rows[order]
    first = np.ones(rows.size, bool)
    first[1:] = key[order][1:] != key[order][:-1]
    rows = rows[first]
    return (
        tri_idx[qi[rows]].astype(np.int64),
        corner_idx[qi[rows]].astype(np.int64),
        si[rows].astype(np.int64),
        u[rows],
        dist[rows],
    )
