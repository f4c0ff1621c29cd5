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
import shapely
from numpy.typing import NDArray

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
    P = vertices_m[triangles]  # (T, 3, 2)
    width = np.empty(triangles.shape, dtype=np.float64)
    edge_len = np.hypot(*(np.roll(P, -1, axis=1) - P).transpose(2, 0, 1))  # edge i: v_i -> v_i+1
    for k in range(3):
        c = P[:, k]
        a = P[:, (k + 1) % 3]
        b = P[:, (k + 2) % 3]
        w = np.minimum(edge_len[:, k], edge_len[:, (k + 2) % 3])
        opp = constrained[:, (k + 1) % 3]
        if np.any(opp):
            dcs = point_segment_distance(c[opp], a[opp], b[opp])
            w[opp] = np.minimum(w[opp], dcs)
        width[:, k] = w
    return width


def find_disturbances(
    vertices_m: NDArray[np.float64],
    triangles: NDArray[np.int64],
    constrained: NDArray[np.bool_],
    width_local: NDArray[np.float64],
    seg_a: NDArray[np.float64],
    seg_b: NDArray[np.float64],
    seg_tree: shapely.STRtree,
    triangle_mask: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Find the nearest constraint point beyond the opposite edge of each corner, if closer.

    Parameters
    ----------
    vertices_m, triangles, constrained, width_local
        The mesh (ENU m) and its local corner widths (:func:`corner_widths_local`).
    seg_a, seg_b : ndarray (S, 2)
        Constrained segments (ENU m), the geometries of ``seg_tree`` in the same order.
    seg_tree : shapely.STRtree
        Spatial index over those segments as LineStrings.
    triangle_mask : ndarray (T,) bool, optional
        Only examine these triangles.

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
    P = vertices_m[triangles]
    c = P[tri_idx, corner_idx]
    b = P[tri_idx, (corner_idx + 1) % 3]  # first CCW neighbour of c
    a = P[tri_idx, (corner_idx + 2) % 3]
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
    lo_xy = R.min(axis=1)
    hi_xy = R.max(axis=1)
    boxes = shapely.box(lo_xy[:, 0], lo_xy[:, 1], hi_xy[:, 0], hi_xy[:, 1])
    qi, si = seg_tree.query(boxes)  # envelope test only; the clipping below is exact
    if qi.size == 0:
        return empty
    cc, bb, aa, mm = c[qi], b[qi], a[qi], m[qi]
    p0, p1 = seg_a[si], seg_b[si]
    d = p1 - p0
    lo = np.zeros(qi.size)
    hi = np.ones(qi.size)
    scale = np.maximum(mm, 1.0)

    def clip(f0: NDArray[np.float64], f1: NDArray[np.float64]) -> None:
        # keep u in [0, 1] with f0 + u (f1 - f0) >= -eps
        tol = -_REL_EPS * scale * scale
        df = f1 - f0
        with np.errstate(divide="ignore", invalid="ignore"):
            ucross = (tol - f0) / df
        inc = df > 0
        dec = df < 0
        np.maximum(lo, np.where(inc, ucross, -np.inf), out=lo)
        np.minimum(hi, np.where(dec, ucross, np.inf), out=hi)
        bad = (df == 0) & (f0 < tol)
        hi[bad] = -1.0

    def cross(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    e1 = bb - cc
    e2 = aa - cc
    clip(cross(e1, p0 - cc), cross(e1, p1 - cc))  # CCW of ray c->b
    clip(cross(p0 - cc, e2), cross(p1 - cc, e2))  # CW of ray c->a
    sdir = aa - bb
    clip(-cross(sdir, p0 - bb), -cross(sdir, p1 - bb))  # beyond s (c is left of b->a)
    ok = lo <= hi
    L2 = np.einsum("ij,ij->i", d, d)
    u = np.einsum("ij,ij->i", cc - p0, d) / np.where(L2 > 0, L2, 1.0)
    u = np.clip(u, lo, hi)
    q = p0 + u[:, None] * d
    dist = np.hypot(*(q - cc).T)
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
