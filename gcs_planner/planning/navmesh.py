"""Navigation mesh: constrained Delaunay triangulation of free space with local clearance refinement.

Free space is the area of interest minus the obstacles.  Its boundary rings become the
constraints of a CDT (``pythoncdt``, MPL-2.0; see :mod:`gcs_planner.planning.cdt`); triangles
outside the area and inside obstacles are dropped.  The Local Clearance Triangulation refinement
(Kallmann, SCA 2010 / TOG 2014; re-derived here, see :mod:`gcs_planner.planning.clearance`)
splits constrained segments at the points that disturb a traversal and inserts them by
re-triangulating only the cavities they open (one full CDT per build), until no traversal is
disturbed (or a round limit is reached, in which case the remaining disturbances are folded into
the corner widths).

The area boundary is treated as a wall: paths keep the clearance radius from it as well as from
the obstacles.  Everything is ENU metres.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

from gcs_planner.checkpoints import checkpoint
from gcs_planner.errors import InputError
from gcs_planner.planning.cdt import constrained_edges, insert_split_points, triangulate
from gcs_planner.planning.clearance import (
    corner_widths_local,
    find_disturbances,
)
from gcs_planner.planning.grid import GridIndex
from gcs_planner.planning.search import MeshTables
from gcs_planner.planning.verify import point_segment_distances

__all__ = ["NavMesh"]

log = logging.getLogger(__name__)

def _ring_coords(ring) -> NDArray[np.float64]:
    xy = np.asarray(ring.coords, dtype=np.float64)[:, :2]
    return xy[:-1] if len(xy) > 1 and np.array_equal(xy[0], xy[-1]) else xy


def _all_inside(area: Polygon, arr: NDArray) -> bool:
    """True if every geometry of ``arr`` lies in the interior of ``area``."""
    b = shapely.bounds(arr)
    x0, y0, x1, y1 = area.bounds
    inside_box = bool(np.all((b[:, 0] > x0) & (b[:, 1] > y0) & (b[:, 2] < x1) & (b[:, 3] < y1)))
    if inside_box and len(area.exterior.coords) == 5 and area.area == (x1 - x0) * (y1 - y0):
        return True  # an axis-aligned rectangle: the boxes decide
    if not inside_box:
        return False
    shapely.prepare(area)
    return bool(np.all(shapely.contains_properly(area, arr)))


def _free_space_rings(
    area: Polygon, obstacles: Sequence[Polygon]
) -> tuple[NDArray[np.float64], NDArray[np.int64], bool]:
    """Boundary rings of ``area`` minus ``obstacles``: stacked vertices (open rings), lengths,
    and whether they are simple (the area's exterior first, then disjoint obstacles strictly
    inside it, each ring bounding one region on its own)."""
    arr = np.array(obstacles, dtype=object)
    if arr.size:
        arr = arr[~shapely.is_empty(arr)]
    rings: list[NDArray[np.float64]] = []
    if arr.size:
        simple = not area.interiors and _all_inside(area, arr)
        if simple:
            a, b = shapely.STRtree(arr).query(arr, predicate="intersects")
            simple = bool(np.all(a == b))
        if simple:
            if np.any(shapely.get_num_interior_rings(arr)):
                arr_rings = shapely.get_exterior_ring(arr)
            else:  # the coordinates of a polygon without holes are its exterior's
                arr_rings = arr
            coords, idx = shapely.get_coordinates(arr_rings, return_index=True)
            last = np.ones(idx.size, bool)
            last[:-1] = idx[1:] != idx[:-1]  # closing coordinate of each ring
            outer = _ring_coords(area.exterior)
            lengths = np.concatenate([[len(outer)], np.bincount(idx[~last])])
            return np.concatenate([outer, coords[~last]]), lengths, True
        free = area.difference(shapely.union_all(arr))
    else:
        free = area
    for poly in getattr(free, "geoms", [free]):
        if poly.geom_type != "Polygon" or poly.is_empty:
            continue
        rings.append(_ring_coords(poly.exterior))
        rings.extend(_ring_coords(r) for r in poly.interiors)
    rings = [r for r in rings if len(r) >= 3]
    return np.concatenate(rings), np.array([len(r) for r in rings], dtype=np.int64), False


def _rings_to_constraints(
    V: NDArray[np.float64], lens: NDArray[np.int64], max_edge_m: float | None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices and edges (index pairs) of stacked rings, long edges split into equal pieces."""
    keep = lens >= 3
    if not np.all(keep):
        V = V[np.repeat(keep, lens)]
        lens = lens[keep]
    ring_id = np.repeat(np.arange(lens.size), lens)
    first = np.cumsum(lens) - lens
    nxt = np.arange(V.shape[0]) + 1
    nxt[first + lens - 1] = first
    L = np.hypot(*(V[nxt] - V).T)
    if max_edge_m is None:
        max_edge_m = 4.0 * float(np.median(L)) if L.size else np.inf
    pieces = np.maximum(1, np.ceil(L / max_edge_m).astype(np.int64))
    if np.any(pieces > 1):
        # insert pieces - 1 points after each vertex, keep ring order
        j = np.arange(int(pieces.sum())) - np.repeat(np.cumsum(pieces) - pieces, pieces)
        src = np.repeat(np.arange(V.shape[0]), pieces)
        f = (j / pieces[src])[:, None]
        V = V[src] + f * (V[nxt[src]] - V[src])
        ring_id = ring_id[src]
        lens = np.bincount(ring_id, minlength=lens.size)
        first = np.cumsum(lens) - lens
        nxt = np.arange(V.shape[0]) + 1
        nxt[first + lens - 1] = first
    E = np.column_stack([np.arange(V.shape[0]), nxt])
    return V, E


def _segment_grid(seg_a: NDArray[np.float64], seg_b: NDArray[np.float64]) -> GridIndex:
    """Grid over the segments' boxes, cells twice the median segment length."""
    seg_len = np.hypot(*(seg_b - seg_a).T)
    cell = 2.0 * float(np.median(seg_len)) if seg_len.size else 1.0
    return GridIndex(np.minimum(seg_a, seg_b), np.maximum(seg_a, seg_b), max(cell, 1e-6))


def _split_edges(
    fixed: NDArray[np.int64], ds: NDArray[np.int64], n_vert: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Constraint edges after splitting rows ``ds`` of ``fixed`` at new vertices.

    ``ds`` (sorted, one entry per new point, in order along each row) gives the row each new
    vertex ``n_vert + i`` splits.  Returns the new edges (the unsplit rows in order, then each
    split row's chain of pieces) and the new row of every old row (-1 where split).
    """
    n = ds.size
    first = np.ones(n, bool)
    first[1:] = ds[1:] != ds[:-1]
    last = np.ones(n, bool)
    last[:-1] = ds[1:] != ds[:-1]
    group = np.cumsum(first) - 1
    new_idx = n_vert + np.arange(n, dtype=np.int64)
    pieces = np.empty((n + int(last.sum()), 2), np.int64)
    pos = np.arange(n) + group
    prev = np.empty(n, np.int64)
    prev[1:] = new_idx[:-1]
    prev[first] = fixed[ds[first], 0]
    pieces[pos, 0] = prev
    pieces[pos, 1] = new_idx
    close = pos[last] + 1
    pieces[close, 0] = new_idx[last]
    pieces[close, 1] = fixed[ds[last], 1]
    is_split = np.zeros(fixed.shape[0], bool)
    is_split[ds] = True
    row_map = np.where(is_split, -1, np.cumsum(~is_split) - 1)
    return np.concatenate([fixed[~is_split], pieces]), row_map


@dataclass(frozen=True, eq=False)
class NavMesh:
    """A refined CDT of free space (ENU metres) answering clearance queries for any radius.

    Attributes
    ----------
    vertices_m : ndarray (V, 2)
        Vertex positions, ENU m.
    triangles : ndarray (T, 3) int
        Vertex indices, counter-clockwise.  Edge ``i`` joins vertices ``i`` and ``(i + 1) % 3``.
    neighbors : ndarray (T, 3) int
        Triangle across edge ``i`` or -1 (outside free space).
    constrained : ndarray (T, 3) bool
        Edge ``i`` lies on an obstacle or the area boundary.
    width_m : ndarray (T, 3)
        Corner width: a disk of radius ``r`` traverses triangle ``t`` around its vertex ``k`` iff
        ``width_m[t, k] >= 2 r``.
    segments_m : ndarray (S, 2, 2)
        The constrained segments (obstacle and area boundaries, split by the refinement).
    area, obstacles
        The original geometry; clearance is always measured against it.
    build_time_s, refinement_rounds, steiner_points
        Build statistics.
    """

    vertices_m: NDArray[np.float64]
    triangles: NDArray[np.int64]
    neighbors: NDArray[np.int64]
    constrained: NDArray[np.bool_]
    width_m: NDArray[np.float64]
    segments_m: NDArray[np.float64]
    area: Polygon
    obstacles: tuple[Polygon, ...]
    build_time_s: float
    refinement_rounds: int
    steiner_points: int
    residual_disturbances: int
    _cache: dict = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ build
    @classmethod
    def build(
        cls,
        area: Polygon,
        obstacles: Sequence[Polygon],
        *,
        max_rounds: int = 1,
        max_edge_m: float | None = None,
    ) -> NavMesh:
        """Triangulate ``area`` minus ``obstacles`` and refine it to a local clearance triangulation.

        Parameters
        ----------
        area : shapely.Polygon
            Area of interest, ENU m.  Its boundary is a wall for the planner.
        obstacles : sequence of shapely.Polygon
            Obstacle footprints, ENU m (valid; overlapping ones and ones crossing the area
            boundary are handled by a boolean difference).
        max_rounds : int
            Refinement rounds (detect disturbances, split the blocking constrained segments,
            insert the split points into their cavities, re-check the new triangles).  The
            disturbances left after the last round (a handful per 10K segments after one
            round) are folded into the corner widths, so the clearance test is exact whatever
            the number of rounds.
        max_edge_m : float, optional
            Boundary edges longer than this are split (Steiner points on the boundary) so that
            no sliver triangle spans a long wall; default 4 x the median boundary edge length.
        """
        t0 = time.perf_counter()
        if not isinstance(area, Polygon) or area.is_empty or not area.is_valid:
            raise InputError(f"area must be a valid non-empty shapely Polygon, got {area!r:.80}")
        obstacles = tuple(obstacles)
        for i, o in enumerate(obstacles):
            if not isinstance(o, Polygon):
                raise InputError(f"obstacles[{i}] must be a shapely Polygon, got {type(o).__name__}")
        checkpoint("free-space rings")
        V, lens, simple = _free_space_rings(area, obstacles)
        checkpoint("constraint edges")
        V, E = _rings_to_constraints(V, lens, max_edge_m)
        # merge duplicate coordinates (rings touching at a vertex, repeated ring points)
        key = np.sort(np.ascontiguousarray(V).view(np.complex128).ravel())
        dup = key[1:] == key[:-1]
        if np.any(dup):
            V, inv = np.unique(V, axis=0, return_inverse=True)
            E = inv.reshape(-1)[E]
            E = E[E[:, 0] != E[:, 1]]
            E = np.unique(np.sort(E, axis=1), axis=0)
        n_orig = V.shape[0]

        rounds = 0
        checkpoint("triangulation")
        Vm, tri, nb = triangulate(V, E, rings_simple=simple and not np.any(dup))
        checkpoint("corner widths")
        fixed = E
        eseg = constrained_edges(tri, fixed, Vm.shape[0], nb)
        cons = eseg >= 0
        width = corner_widths_local(Vm, tri, cons)
        todo = None  # triangles to check for disturbances (None: all)
        # disturbances that could not be split: (triangle, corner vertex, distance)
        res_t = np.zeros(0, np.int64)
        res_vert = np.zeros(0, np.int64)
        res_dist = np.zeros(0)
        while True:
            checkpoint(f"clearance refinement round {rounds}")
            seg_a, seg_b = Vm[fixed[:, 0]], Vm[fixed[:, 1]]
            # a grid join of all triangles at first; a grid lookup for the few re-checked ones
            seg_grid = None if todo is None else _segment_grid(seg_a, seg_b)
            dt, dk, ds, du, dd = find_disturbances(
                Vm, tri, cons, width, seg_a, seg_b, triangle_mask=todo, neighbors=nb,
                segment_grid=seg_grid,
            )
            seg_len = np.hypot(*(seg_b[ds] - seg_a[ds]).T)
            eps = np.maximum(1e-3, 1e-6 * seg_len) / np.maximum(seg_len, 1e-300)
            split = (du > eps) & (du < 1.0 - eps)
            if rounds >= max_rounds:
                split[:] = False
            # unsplittable disturbances stay in the widths
            res_t = np.concatenate([res_t, dt[~split]])
            res_vert = np.concatenate([res_vert, tri[dt[~split], dk[~split]]])
            res_dist = np.concatenate([res_dist, dd[~split]])
            if not np.any(split):
                break
            rounds += 1
            again = np.unique(dt[split])
            ds, du, eps = ds[split], du[split], eps[split]
            order = np.lexsort((du, ds))
            ds, du, eps = ds[order], du[order], eps[order]
            uniq = np.ones(ds.size, bool)
            uniq[1:] = (ds[1:] != ds[:-1]) | (du[1:] - du[:-1] > eps[1:])
            ds, du = ds[uniq], du[uniq]
            new_pts = seg_a[ds] + du[:, None] * (seg_b[ds] - seg_a[ds])
            new_fixed, row_map = _split_edges(fixed, ds, Vm.shape[0])
            log.debug("LCT round %d: %d disturbances, %d split points", rounds, dt.size, ds.size)
            out = insert_split_points(Vm, tri, nb, eseg, fixed, ds, new_pts, new_fixed)
            if out is None:  # fall back to a whole new triangulation, every triangle re-checked
                Vm = np.concatenate([Vm, new_pts])
                Vm, tri, nb = triangulate(Vm, new_fixed)
                fixed = new_fixed
                eseg = constrained_edges(tri, fixed, Vm.shape[0], nb)
                cons = eseg >= 0
                width = corner_widths_local(Vm, tri, cons)
                todo = None
                res_t = res_t[:0]
                res_vert = res_vert[:0]
                res_dist = res_dist[:0]
                continue
            Vm, tri2, nb, kept, n_kept = out
            new_tri = tri2[n_kept:]
            eseg_new = constrained_edges(new_tri, new_fixed, Vm.shape[0])
            ek = eseg[kept >= 0]
            eseg = np.concatenate([np.where(ek >= 0, row_map[np.maximum(ek, 0)], -1), eseg_new])
            cons = eseg >= 0
            width = np.concatenate([width[kept >= 0],
                                    corner_widths_local(Vm, new_tri, cons[n_kept:])])
            tri, fixed = tri2, new_fixed
            # re-check the new triangles and the kept ones whose disturbance was split
            todo = np.zeros(tri.shape[0], bool)
            todo[n_kept:] = True
            todo[kept[again][kept[again] >= 0]] = True
            alive = kept[res_t] >= 0
            res_t, res_vert, res_dist = kept[res_t[alive]], res_vert[alive], res_dist[alive]
        # fold the unsplittable disturbances of surviving triangles into the widths
        n_res = int(res_t.size)
        if n_res:
            corner = np.argmax(tri[res_t] == res_vert[:, None], axis=1)
            np.minimum.at(width, (res_t, corner), res_dist)
        mesh = cls(
            vertices_m=Vm,
            triangles=tri,
            neighbors=nb,
            constrained=cons,
            width_m=width,
            segments_m=np.stack([seg_a, seg_b], axis=1),
            area=area,
            obstacles=obstacles,
            build_time_s=0.0,
            refinement_rounds=rounds,
            steiner_points=int(Vm.shape[0] - n_orig),
            residual_disturbances=n_res,
        )
        mesh._prepare_locator(seg_grid)
        mesh._cache["tables"] = MeshTables(mesh)
        object.__setattr__(mesh, "build_time_s", time.perf_counter() - t0)
        log.info(
            "navmesh: %d triangles, %d constrained segments, %d Steiner points, %d rounds, %.3f s",
            tri.shape[0], fixed.shape[0], mesh.steiner_points, rounds, mesh.build_time_s,
        )
        return mesh

    # ------------------------------------------------------------------ queries
    @property
    def n_triangles(self) -> int:
        """Number of free-space triangles."""
        return int(self.triangles.shape[0])

    @property
    def segment_grid(self) -> GridIndex:
        """Grid index over the constrained segments (rows of ``segments_m``)."""
        return self._cache["seg_grid"]

    def _prepare_locator(self, seg_grid: GridIndex | None = None) -> None:
        P = self.vertices_m[self.triangles]
        lo = np.minimum(np.minimum(P[:, 0], P[:, 1]), P[:, 2])
        hi = np.maximum(np.maximum(P[:, 0], P[:, 1]), P[:, 2])
        ext = hi - lo
        cell = float(np.median(np.maximum(ext[:, 0], ext[:, 1]))) if lo.shape[0] else 1.0
        self._cache["tri_grid"] = GridIndex(lo, hi, max(cell, 1e-6))
        P.setflags(write=False)
        self._cache["tri_vertices"] = P  # the corridor's triangle corners (read-only views)
        S = self.segments_m
        self._cache["seg_grid"] = seg_grid or _segment_grid(S[:, 0], S[:, 1])
        self._cache["seg_cols"] = np.ascontiguousarray(S.reshape(-1, 4).T)  # ax, ay, bx, by

    def locate(self, xy_m: Sequence[float]) -> int:
        """Index of a triangle containing point ``xy_m`` (ENU m), or -1 if none does."""
        x, y = float(xy_m[0]), float(xy_m[1])
        cand = self._cache["tri_grid"].query_point(x, y)
        if cand.size == 0:
            return -1
        tb = self._cache["tables"]
        tri, vx, vy = tb.tri, tb.x, tb.y
        best_t = -1
        best_m = -math.inf
        for t in cand.tolist():
            i, j, k = tri[3 * t], tri[3 * t + 1], tri[3 * t + 2]
            ax, ay, bx, by, cx, cy = vx[i], vy[i], vx[j], vy[j], vx[k], vy[k]
            s1 = (bx - ax) * (y - ay) - (by - ay) * (x - ax)
            s2 = (cx - bx) * (y - by) - (cy - by) * (x - bx)
            s3 = (ax - cx) * (y - cy) - (ay - cy) * (x - cx)
            scale = abs(s1) + abs(s2) + abs(s3) + 1e-300
            tol = -1e-12 * scale
            if s1 >= tol and s2 >= tol and s3 >= tol:
                # prefer the triangle where the point is most interior
                m = min(s1, s2, s3) / scale
                if m > best_m:
                    best_t, best_m = t, m
        return best_t

    def obstacle_distance_m(self, xy_m: Sequence[float], search_m: float | None = None) -> float:
        """Distance (m) from a point to the nearest constrained segment (obstacle or boundary).

        With ``search_m``, only segments within that distance are considered (``inf`` if none).
        """
        x, y = float(xy_m[0]), float(xy_m[1])
        grid: GridIndex = self._cache["seg_grid"]
        S = self.segments_m
        if S.shape[0] == 0:
            return float("inf")
        reach = grid.cell_m if search_m is None else float(search_m)
        while True:
            c = grid.cell_m
            ox, oy = float(grid.origin[0]), float(grid.origin[1])
            ids = grid.query_cells(math.floor((x - reach - ox) / c), math.floor((y - reach - oy) / c),
                                   math.floor((x + reach - ox) / c), math.floor((y + reach - oy) / c))
            dmin = float("inf")
            if ids.size:
                ax, ay, bx, by = self._cache["seg_cols"][:, ids]
                dmin = float(point_segment_distances(x, y, ax, ay, bx, by).min())
            if dmin <= reach or search_m is not None:
                return dmin if dmin <= reach else float("inf")
            lo, hi = S.reshape(-1, 2).min(axis=0), S.reshape(-1, 2).max(axis=0)
            if reach >= float(np.hypot(*np.maximum(np.abs(lo - (x, y)), np.abs(hi - (x, y))))):
                return dmin
            reach *= 2.0
