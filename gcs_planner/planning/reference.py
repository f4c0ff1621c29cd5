"""Exact reference: shortest path with clearance r by a tangent visibility graph and Dijkstra.

The shortest path of a disk of radius ``r`` among polygons (area boundary as a wall) consists of
straight segments tangent to circles of radius ``r`` centred at the convex obstacle corners and of
arcs of those circles.  The graph holds every common tangent between two corner circles (and from
the start and goal to each circle) whose tangent points lie in the corner's normal cone and whose
segment keeps at least ``r`` from every boundary segment (exact GEOS distance), plus arcs between
the tangent points of one circle that stay inside the normal cone and clear of other obstacles.
Dijkstra (:mod:`.shortest`) gives the length.  Independent of the mesh, the search and the funnel: it is the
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
from shapely.geometry import Polygon

from gcs_planner.checkpoints import checkpoint
from gcs_planner.errors import BudgetExceeded, ConfigError, InputError, NoPathError
from gcs_planner.planning.shortest import shortest_length

__all__ = ["ExactReference", "bounded_shortest_length_m", "exact_shortest_length_m"]

_TOL_M = 1e-7
_CIRCLE_SAMPLES = 1440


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
        ca_l, sa_l, cb_l, sb_l, pa_l, pb_l, t_l = [], [], [], [], [], [], []
        if n >= 2:
            # cheap angular pre-filter: a tangent's normals at both ends must lie in the
            # corners' normal cones; the exact tests below run on the survivors only
            th1 = np.arctan2(self._e_out[:, 0], -self._e_out[:, 1])
            th2 = np.arctan2(self._e_in[:, 0], -self._e_in[:, 1])
            half = 0.5 * np.mod(th2 - th1, 2 * math.pi)
            mid = th1 + half
            slack = 1e-6
            ia, ib = np.triu_indices(n, 1)
            D = self.centers_m[ib] - self.centers_m[ia]
            dist = np.hypot(D[:, 0], D[:, 1])
            ang_ab = np.arctan2(D[:, 1], D[:, 0])

            def in_window(theta, c):
                return np.abs(np.remainder(theta - mid[c] + math.pi, 2 * math.pi) - math.pi) \
                    <= half[c] + slack

            for sa in (1.0, -1.0):
                for sb in (1.0, -1.0):
                    checkpoint("exact reference, tangents")
                    k = (sb - sa) * r
                    possible = dist > abs(k)
                    turn = np.arcsin(np.clip(k / np.where(possible, dist, 1.0), -1.0, 1.0))
                    for a0, b0, ang in ((ia, ib, ang_ab), (ib, ia, ang_ab + math.pi)):
                        ang_d = ang - turn
                        na = ang_d + (1.5 * math.pi if sa > 0 else 0.5 * math.pi)
                        nb = ang_d + (1.5 * math.pi if sb > 0 else 0.5 * math.pi)
                        pre = np.nonzero(possible & in_window(na, a0) & in_window(nb, b0))[0]
                        a, b = a0[pre], b0[pre]
                        ok, pa, pb, t = self._tangents(
                            self.centers_m[a], np.full(a.size, sa * r),
                            self.centers_m[b], np.full(b.size, sb * r))
                        ok &= self._in_cone(a, pa) & self._in_cone(b, pb)
                        idx = np.nonzero(ok)[0]
                        idx = idx[self._clear(pa[idx], pb[idx])]
                        ca_l.append(a[idx])
                        cb_l.append(b[idx])
                        sa_l.append(np.full(idx.size, sa))
                        sb_l.append(np.full(idx.size, sb))
                        pa_l.append(pa[idx])
                        pb_l.append(pb[idx])
                        t_l.append(t[idx])
        def cat(x, shape):
            return np.concatenate(x) if x else np.zeros(shape)

        self._tan = (cat(ca_l, 0).astype(int), cat(sa_l, 0), cat(cb_l, 0).astype(int),
                     cat(sb_l, 0), cat(pa_l, (0, 2)), cat(pb_l, (0, 2)), cat(t_l, 0))
        # cone mid angle per corner (normal cone: CCW from the outgoing edge's outward normal)
        th1 = np.arctan2(self._e_out[:, 0], -self._e_out[:, 1])
        th2 = np.arctan2(self._e_in[:, 0], -self._e_in[:, 1])
        width = np.mod(th2 - th1, 2 * math.pi)
        self._cone_mid = th1 + 0.5 * width
        self._cone_th1 = th1
        self._cone_width = width
        # blocked samples of each corner circle (closer than r to another boundary segment),
        # computed lazily for the corners a query's arcs use (most corners carry no arc)
        self._blocked_cum = np.zeros((n, _CIRCLE_SAMPLES + 1), dtype=np.int32)
        self._blocked_done = np.zeros(n, bool)

    def _ensure_blocked(self, corners: NDArray) -> None:
        """Fill the blocked-sample table of ``corners``.  Arcs of the graph stay inside the
        corner's normal cone, so only the samples in the cone (and two either side) are tested:
        a nearly straight corner of a detailed footprint has a cone of a few degrees."""
        todo = np.unique(corners)
        todo = todo[~self._blocked_done[todo]]
        if todo.size == 0:
            return
        self._blocked_done[todo] = True
        r = self.radius_m
        m = _CIRCLE_SAMPLES
        near = self._seg_tree.query(shapely.points(self.centers_m[todo]), predicate="dwithin",
                                    distance=2.0 * r)
        if not near.size:
            return
        ci, si = todo[near[0]], near[1]
        S = self.segments_m[si]
        c = self.centers_m[ci]
        own = np.all(np.isclose(S[:, 0], c), axis=1) | np.all(np.isclose(S[:, 1], c), axis=1)
        ci, si = ci[~own], si[~own]
        w = 2 * math.pi / m
        th1, width = self._cone_th1, self._cone_width
        # all (corner, sample, segment) triples at once
        j0 = np.floor(np.mod(th1, 2 * math.pi) / w).astype(np.int64) - 2
        cnt = np.minimum(m, np.ceil(width / w).astype(np.int64) + 5)
        pair_cnt = cnt[ci]
        pc = np.repeat(ci, pair_cnt)
        ps = np.repeat(si, pair_cnt)
        j = np.arange(int(pair_cnt.sum())) - np.repeat(np.cumsum(pair_cnt) - pair_cnt, pair_cnt)
        sample = np.mod(j0[pc] + j, m)
        phi = (sample + 0.5) * w
        P = self.centers_m[pc] + r * np.column_stack([np.cos(phi), np.sin(phi)])
        a = self.segments_m[ps, 0]
        d = self.segments_m[ps, 1] - a
        L2 = np.einsum("ij,ij->i", d, d)
        t = np.clip(np.einsum("ij,ij->i", P - a, d) / np.where(L2 > 0, L2, 1.0), 0, 1)
        q = a + t[:, None] * d
        hit = np.hypot(P[:, 0] - q[:, 0], P[:, 1] - q[:, 1]) < r - _TOL_M
        blocked = np.zeros((todo.size, m), bool)
        row = np.searchsorted(todo, pc[hit])
        blocked[row, sample[hit]] = True
        self._blocked_cum[todo, 1:] = np.cumsum(blocked, axis=1)

    def _arcs_clear(self, c: NDArray, phi_a: NDArray, phi_b: NDArray, sigma: NDArray) -> NDArray:
        """True where the arc on circle c from angle phi_a to phi_b (direction sigma) is clear."""
        m = _CIRCLE_SAMPLES
        w = 2 * math.pi / m
        lo = np.where(sigma > 0, phi_a, phi_b)
        hi = np.where(sigma > 0, phi_b, phi_a)
        # samples with centre strictly inside (lo, hi), CCW, lo <= hi within one turn
        span = np.mod(hi - lo, 2 * math.pi)
        i0 = np.floor(np.mod(lo, 2 * math.pi) / w - 0.5).astype(int) + 1
        i1 = np.floor((np.mod(lo, 2 * math.pi) + span) / w - 0.5).astype(int)  # inclusive
        self._ensure_blocked(c)
        cum = self._blocked_cum[c]
        j0 = np.clip(i0, 0, m)
        j1 = np.clip(i1 + 1, 0, m)
        first = np.take_along_axis(cum, j1[:, None], 1)[:, 0] - np.take_along_axis(
            cum, np.minimum(j0, j1)[:, None], 1)[:, 0]
        wrap_hi = np.clip(i1 + 1 - m, 0, m)
        second = np.take_along_axis(cum, wrap_hi[:, None], 1)[:, 0]
        return (first + second) == 0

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
        ca, sa, cb, sb, pa, pb, tl = self._tan
        # points: circle, sigma, xy; tangent edges between point ids (start = 0, goal = 1)
        P_c = [ca, cb]
        P_s = [sa, sb]
        P_xy = [pa, pb]
        k = ca.size
        E_u = [2 + np.arange(k)]
        E_v = [2 + k + np.arange(k)]
        E_w = [tl]
        base = 2 + 2 * k
        if n:
            ci = np.arange(n)
            z = np.zeros(n)
            for s in (1.0, -1.0):
                ks = np.full(n, s * r)
                ok, _, q, t = self._tangents(np.broadcast_to(S, (n, 2)), z, self.centers_m, ks)
                ok &= self._in_cone(ci, q)
                idx = np.nonzero(ok)[0]
                idx = idx[self._clear(np.broadcast_to(S, (idx.size, 2)), q[idx])]
                P_c.append(idx)
                P_s.append(np.full(idx.size, s))
                P_xy.append(q[idx])
                E_u.append(np.zeros(idx.size, int))
                E_v.append(base + np.arange(idx.size))
                E_w.append(t[idx])
                base += idx.size
                ok, q, _, t = self._tangents(self.centers_m, ks, np.broadcast_to(G, (n, 2)), z)
                ok &= self._in_cone(ci, q)
                idx = np.nonzero(ok)[0]
                idx = idx[self._clear(q[idx], np.broadcast_to(G, (idx.size, 2)))]
                P_c.append(idx)
                P_s.append(np.full(idx.size, s))
                P_xy.append(q[idx])
                E_u.append(base + np.arange(idx.size))
                E_v.append(np.ones(idx.size, int))
                E_w.append(t[idx])
                base += idx.size
        pc = np.concatenate(P_c).astype(int)
        ps = np.concatenate(P_s)
        pxy = np.concatenate(P_xy).reshape(-1, 2)
        N = base
        if pc.size:
            # chains: along each (circle, sigma), consecutive points in the travel direction
            ang = np.arctan2(pxy[:, 1] - self.centers_m[pc, 1], pxy[:, 0] - self.centers_m[pc, 0])
            rho = np.remainder(ang - self._cone_mid[pc] + math.pi, 2 * math.pi) - math.pi
            key = pc * 2 + (ps > 0)
            order = np.lexsort((rho * ps, key))
            same = key[order][1:] == key[order][:-1]
            u = order[:-1][same]
            v = order[1:][same]
            sweep = np.abs(rho[v] - rho[u])
            ok = self._arcs_clear(pc[u], ang[u], ang[v], ps[u])
            E_u.append(u[ok] + 2)
            E_v.append(v[ok] + 2)
            E_w.append(r * sweep[ok] + 1e-12)
        eu = np.concatenate(E_u).astype(int)
        ev = np.concatenate(E_v).astype(int)
        ew = np.concatenate(E_w)
        if eu.size == 0:
            raise NoPathError(f"no path with clearance {r:.2f} m", radius_m=r)
        L = shortest_length(N, eu, ev, ew, 0, 1)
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


#: Largest number of obstacle corners the restricted reference builds its graph over.  Its cost
#: grows faster than their square (measured on one core: 250 corners 0.2-0.5 s, 1,000 corners
#: 8-15 s); past the budget the graph is built over the obstacles nearest the straight line only,
#: up to the budget: a relaxation, so the result is a lower bound of the exact length, recorded
#: as such (``proven_exact`` false).
REFERENCE_CORNER_BUDGET = 400


def _ellipse_polygon(start: NDArray, goal: NDArray, length_m: float, grow_m: float) -> Polygon:
    """A polygon containing {p : |p - start| + |p - goal| <= length_m} grown by ``grow_m``."""
    c = (start + goal) / 2.0
    d = goal - start
    focal = float(np.hypot(*d)) / 2.0
    a = max(length_m / 2.0, focal) + grow_m
    b = math.sqrt(max(a * a - focal * focal, 0.0)) + grow_m
    n = 64
    k = 1.0 / math.cos(math.pi / n)  # circumscribe: the polygon contains the ellipse
    th = np.arange(n) * (2 * math.pi / n)
    ang = math.atan2(d[1], d[0]) if focal > 0 else 0.0
    ca, sa = math.cos(ang), math.sin(ang)
    x, y = k * a * np.cos(th), k * b * np.sin(th)
    return Polygon(np.column_stack([c[0] + ca * x - sa * y, c[1] + sa * x + ca * y]))


def bounded_shortest_length_m(
    obstacles: Sequence[Polygon],
    area: Polygon,
    start_xy_m: Sequence[float],
    goal_xy_m: Sequence[float],
    radius_m: float,
    upper_bound_m: float | None = None,
    corner_budget: int = REFERENCE_CORNER_BUDGET,
    relax: bool = True,
) -> tuple[float, dict]:
    """Exact shortest clearance-r length, built only over the obstacles that can matter.

    Every path of length <= L lies in the ellipse with foci start and goal and major axis L.
    The tangent graph is built over the obstacles within r of that ellipse (a relaxation: fewer
    obstacles, so never longer than the true shortest path).  When the relaxed shortest length
    is <= L, its path lies in the ellipse, avoids every obstacle there, and is therefore a path
    of the whole map: the length is exact (proven).  Otherwise L grows (x 1.5) and it repeats.
    ``upper_bound_m`` (e.g. the seed's length, a valid clearance-r path) is the first L.

    Returns
    -------
    (length_m, info)
        ``info`` says how it was computed: obstacles used of all, corners, rounds, the final L.

    Raises
    ------
    NoPathError, InputError
        As :meth:`ExactReference.shortest_length_m`.

    Past ``corner_budget`` corners in the ellipse, the graph is built over the obstacles nearest
    the straight line start-goal, as many as fit the budget: fewer obstacles, so the length is a
    lower bound of the exact one (``info["proven_exact"]`` false, ``info["relaxed"]`` true).
    With ``relax=False`` it raises instead.

    Raises
    ------
    NoPathError, InputError
        As :meth:`ExactReference.shortest_length_m`.
    BudgetExceeded
        With ``relax=False``: the ellipse holds more corners than ``corner_budget``.
    """
    S = np.asarray(start_xy_m, float)
    G = np.asarray(goal_xy_m, float)
    straight = float(np.hypot(*(G - S)))
    L = float(upper_bound_m) * (1 + 1e-9) + 1e-6 if upper_bound_m else max(1.2 * straight, 1.0)
    arr = np.asarray(list(obstacles), dtype=object).reshape(-1)
    obs = arr[~shapely.is_empty(arr)].tolist() if arr.size else []
    tree = shapely.STRtree(obs) if obs else None
    r = float(radius_m)
    rounds = 0
    while True:
        rounds += 1
        checkpoint(f"exact reference, ellipse round {rounds}")
        region = _ellipse_polygon(S, G, L, r + 1e-3)
        idx = np.sort(tree.query(region, predicate="intersects")) if tree is not None else []
        kept = [obs[i] for i in idx]
        counts = np.array([_corners(o) for o in kept], dtype=int)
        corners = int(counts.sum())
        if corners > corner_budget and not relax:
            raise BudgetExceeded(
                f"exact reference skipped: {corners} obstacle corners within reach of the "
                f"route (ellipse of length {L:.0f} m) exceed the budget of {corner_budget}",
                stage="reference", size=corners, budget=corner_budget)
        if corners > corner_budget:
            return _relaxed_length_m(kept, counts, area, S, G, r, L, corner_budget, len(obs),
                                     corners, rounds)
        length = ExactReference(kept, area, r).shortest_length_m(S, G)
        everything = len(kept) == len(obs)
        if length <= L or everything:
            return length, {
                "method": "tangent visibility graph over the obstacles within r of the ellipse "
                          "|p - start| + |p - goal| <= L; exact because the path found is no "
                          "longer than L" if not everything or length <= L else
                          "tangent visibility graph over every obstacle",
                "proven_exact": True,
                "ellipse_length_m": L,
                "obstacles_used": len(kept),
                "obstacles_total": len(obs),
                "corners": corners,
                "rounds": rounds,
            }
        L = max(1.5 * L, length * (1 + 1e-9))


def _corners(poly: Polygon) -> int:
    return len(poly.exterior.coords) - 1 + sum(len(h.coords) - 1 for h in poly.interiors)


def _relaxed_length_m(kept: list, counts: NDArray, area: Polygon, S: NDArray, G: NDArray,
                      r: float, L: float, corner_budget: int, n_total: int, corners: int,
                      rounds: int) -> tuple[float, dict]:
    """Shortest clearance-r length over the obstacles nearest the segment start-goal, as many as
    fit ``corner_budget`` corners: a relaxation of the exact problem (a lower bound)."""
    line = shapely.LineString([S, G])
    order = np.argsort(shapely.distance(line, np.asarray(kept, dtype=object)), kind="stable")
    fits = np.cumsum(counts[order]) <= corner_budget
    subset = [kept[i] for i in order[fits]]
    length = ExactReference(subset, area, r).shortest_length_m(S, G)
    return length, {
        "method": f"tangent visibility graph over the {len(subset)} obstacles nearest the "
                  f"straight line start-goal ({int(counts[order[fits]].sum())} corners, the "
                  f"budget of {corner_budget}) of the {len(kept)} within r of the ellipse "
                  f"|p - start| + |p - goal| <= L ({corners} corners): a relaxation, so a "
                  "lower bound of the exact length",
        "proven_exact": False,
        "relaxed": True,
        "ellipse_length_m": L,
        "obstacles_used": len(subset),
        "obstacles_total": n_total,
        "corners": int(counts[order[fits]].sum()),
        "corners_in_ellipse": corners,
        "rounds": rounds,
    }
