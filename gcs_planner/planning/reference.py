"""Exact reference: shortest path with clearance r by a tangent visibility graph and Dijkstra.

The shortest path of a disk of radius ``r`` among polygons (area boundary as a wall) consists of
straight segments tangent to circles of radius ``r`` centred at the convex obstacle corners and of
arcs of those circles.  The graph holds every common tangent between two corner circles (and from
the start and goal to each circle) whose tangent points lie in the corner's normal cone and whose
segment keeps at least ``r`` from every boundary segment (exact GEOS distance), plus arcs between
the tangent points of one circle that stay inside the normal cone and clear of other obstacles.
Dijkstra (scipy) gives the length.  Independent of the mesh, the search and the funnel: it is the
yardstick the seed planner is measured against (and a lower bound for the optimal-control
solution at maximum speed).

Build cost grows with the square of the number of convex corners: use it on maps of a few
thousand segments at most.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import Polygon

from gcs_planner.errors import ConfigError, InputError, NoPathError

__all__ = ["ExactReference", "exact_shortest_length_m"]

_TOL_M = 1e-7
_ARC_SAMPLES = 24


def _signed_area(ring: NDArray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


class ExactReference:
    """Tangent visibility graph for one map and one radius; query many start/goal pairs.

    Parameters
    ----------
    obstacles : sequence of shapely.Polygon
        Obstacles, ENU m.
    area : shapely.Polygon
        Area of interest, ENU m (a wall, as in the planner).
    radius_m : float
        Clearance radius (m).
    """

    def __init__(self, obstacles: Sequence[Polygon], area: Polygon, radius_m: float) -> None:
        r = float(radius_m)
        if not (r > 0 and math.isfinite(r)):
            raise ConfigError(f"radius_m must be a positive finite number, got {radius_m!r}")
        self.radius_m = r
        obs = [o for o in obstacles if not o.is_empty]
        free = area.difference(shapely.union_all(obs)) if obs else area
        rings = []
        for poly in getattr(free, "geoms", [free]):
            if poly.geom_type != "Polygon" or poly.is_empty:
                continue
            poly = shapely.geometry.polygon.orient(poly, sign=1.0)  # free space on the left
            rings.append(np.asarray(poly.exterior.coords)[:-1])
            rings.extend(np.asarray(h.coords)[:-1] for h in poly.interiors)
        self.area = area
        segs, centers, e_in, e_out = [], [], [], []
        for ring in rings:
            ring = np.asarray(ring, float)
            nxt = np.roll(ring, -1, axis=0)
            prv = np.roll(ring, 1, axis=0)
            segs.append(np.stack([ring, nxt], axis=1))
            d_in = ring - prv
            d_out = nxt - ring
            turn = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
            scale = np.hypot(*d_in.T) * np.hypot(*d_out.T)
            convex = turn < -1e-12 * scale  # right turn with free space on the left
            centers.append(ring[convex])
            e_in.append(d_in[convex])
            e_out.append(d_out[convex])
        self.segments_m = np.concatenate(segs)
        self.centers_m = np.concatenate(centers) if centers else np.zeros((0, 2))
        self._e_in = np.concatenate(e_in) if e_in else np.zeros((0, 2))
        self._e_out = np.concatenate(e_out) if e_out else np.zeros((0, 2))
        self._boundary = shapely.multilinestrings(list(self.segments_m))
        shapely.prepare(self._boundary)
        self._seg_tree = shapely.STRtree(shapely.linestrings(self.segments_m))
        self._build_circle_tangents()

    # ---------------------------------------------------------------- geometry helpers
    def _in_cone(self, ci: NDArray, p: NDArray) -> NDArray:
        v = p - self.centers_m[ci]
        tol = -1e-9 * self.radius_m
        ein = self._e_in[ci] / np.hypot(*self._e_in[ci].T)[:, None]
        eout = self._e_out[ci] / np.hypot(*self._e_out[ci].T)[:, None]
        return (np.einsum("ij,ij->i", v, ein) >= tol) & (np.einsum("ij,ij->i", v, eout) <= -tol)

    def _clear(self, p0: NDArray, p1: NDArray) -> NDArray:
        """True where segment p0-p1 keeps >= r - tol from every boundary segment."""
        if p0.shape[0] == 0:
            return np.zeros(0, bool)
        lines = shapely.linestrings(np.stack([p0, p1], axis=1))
        return ~shapely.dwithin(lines, self._boundary, self.radius_m - _TOL_M)

    def _tangents(self, ca: NDArray, ka: NDArray, cb: NDArray, kb: NDArray):
        D = cb - ca
        k = kb - ka
        D2 = np.einsum("ij,ij->i", D, D)
        t2 = D2 - k * k
        ok = (t2 > 0) & (D2 > 0)
        t = np.sqrt(np.where(ok, t2, 0.0))
        D2s = np.where(ok, D2, 1.0)
        d = np.column_stack([(t * D[:, 0] + k * D[:, 1]) / D2s, (t * D[:, 1] - k * D[:, 0]) / D2s])
        left = np.column_stack([-d[:, 1], d[:, 0]])
        pa = ca - ka[:, None] * left
        pb = cb - kb[:, None] * left
        return ok, pa, pb, t

    def _build_circle_tangents(self) -> None:
        n = self.centers_m.shape[0]
        r = self.radius_m
        rows = []  # (circle a, sigma a, circle b, sigma b, pa, pb, length)
        if n >= 2:
            ia, ib = np.triu_indices(n, 1)
            for sa in (1.0, -1.0):
                for sb in (1.0, -1.0):
                    for a, b in ((ia, ib), (ib, ia)):
                        ca, cb = self.centers_m[a], self.centers_m[b]
                        ok, pa, pb, t = self._tangents(
                            ca, np.full(a.size, sa * r), cb, np.full(b.size, sb * r))
                        ok &= self._in_cone(a, pa) & self._in_cone(b, pb)
                        idx = np.nonzero(ok)[0]
                        clear = self._clear(pa[idx], pb[idx])
                        idx = idx[clear]
                        for q in idx.tolist():
                            rows.append((int(a[q]), sa, int(b[q]), sb, pa[q], pb[q], float(t[q])))
        self._circle_tangents = rows
        # obstacles close to each corner (other than its own two edges): arcs there need a check
        near = self._seg_tree.query(shapely.points(self.centers_m), predicate="dwithin",
                                    distance=2.0 * r)
        self._near: dict[int, NDArray] = {}
        if near.size:
            ci, si = near
            S = self.segments_m[si]
            c = self.centers_m[ci]
            own = np.all(np.isclose(S[:, 0], c), axis=1) | np.all(np.isclose(S[:, 1], c), axis=1)
            for c_i, s_i in zip(ci[~own].tolist(), si[~own].tolist(), strict=True):
                self._near.setdefault(c_i, []).append(s_i)

    def _arc_ok(self, ci: int, phi0: float, sweep: float) -> bool:
        segs = self._near.get(ci)
        if not segs:
            return True
        c = self.centers_m[ci]
        phi = phi0 + np.linspace(0.0, sweep, _ARC_SAMPLES)
        P = c + self.radius_m * np.column_stack([np.cos(phi), np.sin(phi)])
        S = self.segments_m[segs]
        a, b = S[:, 0][None], S[:, 1][None]
        d = b - a
        L2 = np.einsum("...i,...i->...", d, d)
        t = np.clip(np.einsum("...i,...i->...", P[:, None] - a, d) / L2, 0, 1)
        q = a + t[..., None] * d
        dist = np.hypot(*(P[:, None] - q).transpose(2, 0, 1))
        return bool(dist.min() >= self.radius_m - _TOL_M)

    # ---------------------------------------------------------------- query
    def shortest_length_m(self, start_xy_m: Sequence[float], goal_xy_m: Sequence[float]) -> float:
        """Length (m) of the shortest path with clearance r from start to goal.

        Raises
        ------
        InputError
            Start or goal closer than r to an obstacle or the area boundary, or outside.
        NoPathError
            No path exists with this clearance.
        """
        r = self.radius_m
        S = np.asarray(start_xy_m, float)
        G = np.asarray(goal_xy_m, float)
        for name, p in (("start", S), ("goal", G)):
            pt = shapely.Point(p)
            if not self.area.covers(pt):
                raise InputError(f"{name} {tuple(p)} is outside the area")
            d = shapely.distance(pt, self._boundary)
            if d < r:
                raise InputError(f"{name} {tuple(p)} is {d:.2f} m from the boundary (< {r:.2f} m)")
        if self._clear(S[None], G[None])[0]:
            return float(np.hypot(*(G - S)))
        n = self.centers_m.shape[0]
        # tangent points: each row (circle, sigma, point, kind) kind: 0 arrive, 1 leave
        pts_c, pts_s, pts_xy, pts_kind = [], [], [], []
        edges = []  # (u, v, w)

        def add_point(c, s, xy, kind):
            pts_c.append(c)
            pts_s.append(s)
            pts_xy.append(xy)
            pts_kind.append(kind)
            return len(pts_c) + 1  # node ids 0, 1 are start and goal

        for a, sa, b, sb, pa, pb, t in self._circle_tangents:
            u = add_point(a, sa, pa, 1)
            v = add_point(b, sb, pb, 0)
            edges.append((u, v, t))
        if n:
            ci = np.arange(n)
            for s in (1.0, -1.0):
                ks = np.full(n, s * r)
                z = np.zeros(n)
                ok, _, pb, t = self._tangents(np.broadcast_to(S, (n, 2)), z, self.centers_m, ks)
                ok &= self._in_cone(ci, pb)
                idx = np.nonzero(ok)[0]
                idx = idx[self._clear(np.broadcast_to(S, (idx.size, 2)), pb[idx])]
                for q in idx.tolist():
                    edges.append((0, add_point(q, s, pb[q], 0), float(t[q])))
                ok, pa, _, t = self._tangents(self.centers_m, ks, np.broadcast_to(G, (n, 2)), z)
                ok &= self._in_cone(ci, pa)
                idx = np.nonzero(ok)[0]
                idx = idx[self._clear(pa[idx], np.broadcast_to(G, (idx.size, 2)))]
                for q in idx.tolist():
                    edges.append((add_point(q, s, pa[q], 1), 1, float(t[q])))
        if not pts_c:
            raise NoPathError(f"no path with clearance {r:.2f} m", radius_m=r)
        pc = np.array(pts_c)
        ps = np.array(pts_s)
        pxy = np.array(pts_xy)
        pk = np.array(pts_kind)
        ang = np.arctan2(pxy[:, 1] - self.centers_m[pc, 1], pxy[:, 0] - self.centers_m[pc, 0])
        # arcs: arrive point -> leave point on the same circle and orientation, inside the cone
        order = np.lexsort((ps, pc))
        keys = pc[order] * 2 + (ps[order] > 0)
        cuts = np.flatnonzero(np.diff(keys)) + 1
        for grp in np.split(order, cuts):
            arr = grp[pk[grp] == 0]
            lev = grp[pk[grp] == 1]
            if arr.size == 0 or lev.size == 0:
                continue
            c = int(pc[grp[0]])
            s = float(ps[grp[0]])
            # normal cone: CCW from the outward normal of the outgoing edge to the incoming one's
            th1 = math.atan2(self._e_out[c, 0], -self._e_out[c, 1])
            th2 = math.atan2(self._e_in[c, 0], -self._e_in[c, 1])
            mid = th1 + 0.5 * (math.remainder(th2 - th1, 2 * math.pi) % (2 * math.pi))
            rho_a = np.remainder(ang[arr] - mid + math.pi, 2 * math.pi) - math.pi
            rho_l = np.remainder(ang[lev] - mid + math.pi, 2 * math.pi) - math.pi
            sweep = (rho_l[None, :] - rho_a[:, None]) * s
            good = sweep >= -1e-9
            ia, il = np.nonzero(good)
            for x, y in zip(ia.tolist(), il.tolist(), strict=True):
                sw = max(float(sweep[x, y]), 0.0)
                if sw > 0 and not self._arc_ok(c, float(ang[arr[x]]), s * sw):
                    continue
                edges.append((int(arr[x]) + 2, int(lev[y]) + 2, r * sw + 1e-15))
        if not edges:
            raise NoPathError(f"no path with clearance {r:.2f} m", radius_m=r)
        E = np.array(edges)
        N = len(pts_c) + 2
        M = coo_matrix((E[:, 2], (E[:, 0].astype(int), E[:, 1].astype(int))), shape=(N, N)).tocsr()
        dist = dijkstra(M, directed=True, indices=0)
        L = float(dist[1])
        if not math.isfinite(L):
            raise NoPathError(f"no path with clearance {r:.2f} m", radius_m=r)
        return L

def exact_shortest_length_m(
    obstacles: Sequence[Polygon],
    area: Polygon,
    start_xy_m: Sequence[float],
    goal_xy_m: Sequence[float],
    radius_m: float,
) -> float:
    """Exact shortest path length (m) with clearance ``radius_m`` (see :class:`ExactReference`)."""
    return ExactReference(obstacles, area, radius_m).shortest_length_m(start_xy_m, goal_xy_m)
