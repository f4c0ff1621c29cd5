"""Constrained Delaunay triangulation of free space (``pythoncdt``) and its local re-triangulation.

:func:`triangulate` builds the CDT of the boundary rings and keeps the free-space triangles.
When every ring bounds one obstacle (or the area) on its own, the triangles outside free space
are found with numpy from the rings' orientation instead of pythoncdt's depth flood fill.

:func:`insert_split_points` inserts points on constrained segments (the LCT refinement's split
points) into an existing free-space CDT by re-triangulating only the triangles whose
circumcircle contains a new point (the Bowyer-Watson cavities, which do not cross constrained
edges).  Outside the cavities the triangulation is unchanged, inside it is the CDT of the cavity
region, so the result is the CDT of the refined constraints (up to the choice among co-circular
diagonals).  Everything is ENU metres; edge ``i`` of a triangle joins its vertices ``i`` and
``(i + 1) % 3``.
"""

from __future__ import annotations

import numpy as np
import pythoncdt
from numpy.typing import NDArray

from gcs_planner.checkpoints import checkpoint

__all__ = ["constrained_edges", "insert_split_points", "triangulate"]

_NONE = pythoncdt.NO_NEIGHBOR


def _new_cdt() -> pythoncdt.Triangulation:
    return pythoncdt.Triangulation(
        pythoncdt.VertexInsertionOrder.AUTO, pythoncdt.IntersectingConstraintEdges.NOT_ALLOWED, 0.0
    )


def _finalized_arrays(cdt) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    Vout = cdt.vertices_array()
    Vout = np.column_stack([Vout["x"], Vout["y"]]).astype(np.float64)
    ta = cdt.triangles_array()
    tri = ta["vertices"].astype(np.int64)
    nb = ta["neighbors"].astype(np.int64)
    nb[nb == _NONE] = -1
    return Vout, tri, nb


def triangulate(
    V: NDArray[np.float64], E: NDArray[np.int64], *, rings_simple: bool = False
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Free-space CDT of vertices ``V`` (N, 2) with constraint edges ``E`` (closed rings).

    With ``rings_simple``, ``E`` is ``(i, next(i))`` over rings stored one after the other, ring 0
    is the area's exterior (free space inside it), every other ring is an obstacle (free space
    outside it), and no two rings share a point.  A triangle is then outside free space exactly
    when it has a super-triangle vertex or its three vertices lie on one ring in the cyclic order
    that puts the triangle on the ring's non-free side.

    Returns
    -------
    vertices (N, 2), triangles (T, 3) counter-clockwise, neighbours (T, 3) (-1: none).
    """
    cdt = _new_cdt()
    cdt.insert_vertices(np.ascontiguousarray(V, dtype=np.float64))
    cdt.insert_edges(np.ascontiguousarray(E, dtype=np.uint32))
    if not rings_simple:
        cdt.erase_outer_triangles_and_holes()
        return _finalized_arrays(cdt)
    ta = cdt.triangles_array(copy=False)
    tri = ta["vertices"].astype(np.int64) - 3  # the super-triangle's vertices come first
    nb = ta["neighbors"].astype(np.int64)
    n = V.shape[0]
    brk = np.ones(n, np.int64)
    brk[0] = 0
    brk[1:] = E[1:, 0] != E[:-1, 1]  # a ring starts where the chain of edges breaks
    ring = np.cumsum(brk)
    x, y = V[:, 0], V[:, 1]
    twice_area = np.bincount(ring, x * y[E[:, 1]] - x[E[:, 1]] * y)
    keep = np.all(tri >= 0, axis=1)
    t = np.where(keep[:, None], tri, 0)
    r0 = ring[t[:, 0]]
    same = keep & (r0 == ring[t[:, 1]]) & (r0 == ring[t[:, 2]])
    idx = np.nonzero(same)[0]
    p = t[idx]  # vertex index = position along its ring
    desc = ((p[:, 1] < p[:, 0]).astype(np.int8) + (p[:, 2] < p[:, 1]) + (p[:, 0] < p[:, 2]))
    ring_order = desc == 1  # the triangle's CCW order runs along the ring
    rr = r0[idx]
    free_on_left = np.where(rr == 0, twice_area[rr] > 0, twice_area[rr] < 0)
    keep[idx[ring_order != free_on_left]] = False
    new_index = np.cumsum(keep) - 1
    tri = tri[keep]
    nb = nb[keep]
    ok = nb != _NONE
    nbc = np.where(ok, nb, 0)
    nb = np.where(ok & keep[nbc], new_index[nbc], -1)
    return np.asarray(V, dtype=np.float64), tri, nb


def constrained_edges(
    tri: NDArray[np.int64], fixed: NDArray[np.int64], n_vert: int,
    nb: NDArray[np.int64] | None = None,
) -> NDArray[np.int64]:
    """Row of ``fixed`` that each triangle edge lies on, or -1 (shape of ``tri``).

    With the neighbours ``nb`` of a free-space triangulation, only the edges without a
    neighbour are looked up (the constraints bound free space); if they do not account for
    every row of ``fixed`` exactly once, every edge is looked up.
    """
    out = np.full(tri.shape, -1, np.int64)
    if fixed.shape[0] == 0:
        return out
    n = np.int64(n_vert)
    fk = np.minimum(fixed[:, 0], fixed[:, 1]) * n + np.maximum(fixed[:, 0], fixed[:, 1])
    order = np.argsort(fk)
    keys = fk[order]
    b = np.roll(tri, -1, axis=1)
    if nb is not None:
        t, j = np.nonzero(nb < 0)
        u, v = tri[t, j], b[t, j]
        k = np.minimum(u, v) * n + np.maximum(u, v)
        pos = np.minimum(np.searchsorted(keys, k), keys.size - 1)
        row = np.where(keys[pos] == k, order[pos], -1)
        hit = row[row >= 0]
        if hit.size == fixed.shape[0] and np.bincount(hit, minlength=hit.size).max() == 1:
            out[t, j] = row
            return out
    k = np.minimum(tri, b) * n + np.maximum(tri, b)
    pos = np.minimum(np.searchsorted(keys, k), keys.size - 1)
    return np.where(keys[pos] == k, order[pos], -1)


def _incircle(P: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.bool_]:
    """True where point ``q[i]`` lies strictly inside the circumcircle of CCW triangle ``P[i]``."""
    d = P - q[:, None, :]
    a, b, c = d[:, 0], d[:, 1], d[:, 2]
    la = a[:, 0] ** 2 + a[:, 1] ** 2
    lb = b[:, 0] ** 2 + b[:, 1] ** 2
    lc = c[:, 0] ** 2 + c[:, 1] ** 2
    det = (la * (b[:, 0] * c[:, 1] - c[:, 0] * b[:, 1])
           + lb * (c[:, 0] * a[:, 1] - a[:, 0] * c[:, 1])
           + lc * (a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
    return det > 0.0


def insert_split_points(
    V: NDArray[np.float64],
    tri: NDArray[np.int64],
    nb: NDArray[np.int64],
    edge_seg: NDArray[np.int64],
    fixed: NDArray[np.int64],
    seg_of_point: NDArray[np.int64],
    new_pts: NDArray[np.float64],
    new_fixed: NDArray[np.int64],
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
           NDArray[np.int64]] | None:
    """Insert ``new_pts`` (on the constrained segments ``seg_of_point``) into a free-space CDT.

    Parameters
    ----------
    V, tri, nb
        The free-space CDT (vertices, CCW triangles, neighbours with -1 across constraints).
    edge_seg
        Row of ``fixed`` under each triangle edge, or -1 (:func:`constrained_edges`).
    fixed
        The constraint edges of ``tri``.
    seg_of_point, new_pts
        For each new point, the row of ``fixed`` it splits, and its position.  New point ``i``
        becomes vertex ``V.shape[0] + i``.
    new_fixed
        The constraint edges after the split (the split rows replaced by their pieces).

    Returns
    -------
    vertices, triangles, neighbours, kept, n_kept
        (or None if a split segment has no free-space triangle).  ``kept`` maps each old triangle to its index in the new arrays or -1 if it was
        re-triangulated; the first ``n_kept`` new triangles are the kept old ones, in order.
    """
    T = tri.shape[0]
    n_old = V.shape[0]
    V2 = np.concatenate([V, new_pts])
    # the triangle on the free side of each split segment
    e_t, e_j = np.nonzero(edge_seg >= 0)
    seg_tri = np.full(fixed.shape[0], -1, np.int64)
    seg_tri[edge_seg[e_t, e_j]] = e_t
    start = seg_tri[seg_of_point]
    if np.any(start < 0):  # a split segment without a free-space triangle: not a CDT of ours
        return None
    pid = np.arange(new_pts.shape[0])
    # Bowyer-Watson cavities, breadth first across unconstrained edges
    Tn = np.int64(T)
    seen = np.unique(pid * Tn + start)
    front_p, front_t = pid, start
    Ptri = V[tri]
    while front_p.size:
        checkpoint("inserting split points")
        cand_p = np.repeat(front_p, 3)
        cand_t = nb[front_t].reshape(-1)
        m = cand_t >= 0
        cand_p, cand_t = cand_p[m], cand_t[m]
        if cand_p.size == 0:
            break
        key = np.unique(cand_p * Tn + cand_t)
        key = key[~np.isin(key, seen, assume_unique=True)]
        cand_p, cand_t = key // Tn, key % Tn
        inside = _incircle(Ptri[cand_t], new_pts[cand_p])
        front_p, front_t = cand_p[inside], cand_t[inside]
        seen = np.union1d(seen, key[inside])
    in_region = np.zeros(T, bool)
    in_region[seen % Tn] = True
    reg = np.nonzero(in_region)[0]
    # region boundary: edges of region triangles whose other side is outside the region
    rt = tri[reg]
    rn = nb[reg]
    bnd = (rn < 0) | ~in_region[np.maximum(rn, 0)]
    bt, bj = np.nonzero(bnd)
    ea = rt[bt, bj]
    eb = rt[bt, (bj + 1) % 3]
    seg = edge_seg[reg[bt], bj]
    split_rows = np.zeros(fixed.shape[0], bool)
    split_rows[seg_of_point] = True
    whole = (seg < 0) | ~split_rows[np.maximum(seg, 0)]
    # split segments (all on the boundary: their free-side triangle is in the region) are
    # replaced by their pieces, the new_fixed rows that touch a new point
    piece = (new_fixed[:, 0] >= n_old) | (new_fixed[:, 1] >= n_old)
    bedges = np.concatenate([np.column_stack([ea[whole], eb[whole]]), new_fixed[piece]])
    verts = np.unique(np.concatenate([rt.reshape(-1), bedges.reshape(-1)]))
    local = np.searchsorted(verts, bedges)
    cdt = _new_cdt()
    cdt.insert_vertices(np.ascontiguousarray(V2[verts]))
    cdt.insert_edges(np.ascontiguousarray(local, dtype=np.uint32))
    cdt.erase_outer_triangles_and_holes()
    _, ltri, _ = _finalized_arrays(cdt)
    new_tri = verts[ltri]
    # stitch: kept old triangles first, then the cavity triangles
    keep = ~in_region
    n_kept = int(keep.sum())
    kept = np.where(keep, np.cumsum(keep) - 1, -1)
    tri2 = np.concatenate([tri[keep], new_tri])
    nbk = nb[keep]
    nb2 = np.concatenate([np.where(nbk >= 0, kept[np.maximum(nbk, 0)], -1),
                          np.full(new_tri.shape, -1, np.int64)])
    # re-link the half-edges around the cavities: new triangles' edges and kept edges that
    # faced a re-triangulated triangle
    redo = np.zeros(tri2.shape, bool)
    redo[:n_kept] = (nbk >= 0) & ~keep[np.maximum(nbk, 0)]
    redo[n_kept:] = True
    ht, hj = np.nonzero(redo)
    a = tri2[ht, hj]
    b = tri2[ht, (hj + 1) % 3]
    N2 = np.int64(V2.shape[0])
    hk = np.minimum(a, b) * N2 + np.maximum(a, b)
    order = np.argsort(hk, kind="stable")
    hk_s = hk[order]
    pair = np.nonzero(hk_s[1:] == hk_s[:-1])[0]
    i0, i1 = order[pair], order[pair + 1]
    nb2[ht[i0], hj[i0]] = ht[i1]
    nb2[ht[i1], hj[i1]] = ht[i0]
    return V2, tri2, nb2, kept, n_kept
